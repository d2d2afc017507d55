#!/usr/bin/env bash
# Run the tests that need a real kernel SocketCAN stack (pytest marker `vcan`) inside a VM
# booted with virtme-ng under QEMU software emulation (no KVM needed), with a vcan0 interface.
#
#   bash tests/vcan_vm.sh [--install] [pytest args...]
#
# --install   first install what the VM needs (as root): the Debian packages below with
#             apt-get, and virtme-ng into the project's .venv. Without it nothing is installed.
# pytest args are passed on after `-m "vcan and not slow" -p no:cacheprovider -q` (a later -m wins). With none, the test files
#             tests/**/test_vcan*.py are run (collecting all of tests/ inside the emulated VM
#             costs a minute or more, since Python runs ~50x slower there).
#
# The VM sees the host's filesystem read-only (writable overlays on /tmp, /var, /etc, ... that
# vanish with the VM), runs the repo's .venv/bin/python from the same path, and exports
# HIL_VCAN=vcan0. The script exits with pytest's status (124 on timeout, 2 if the VM gave no
# status). Environment: VCAN_VM_TIMEOUT (seconds, default 600), VCAN_VM_MEMORY (default 2G),
# VCAN_VM_CPUS (default 2), VCAN_VM_KERNEL (default: newest /boot/vmlinuz-*).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DEB_PACKAGES=(qemu-system-x86 linux-image-amd64 busybox-static kmod iproute2 udev)
TIMEOUT_S="${VCAN_VM_TIMEOUT:-600}"
START_NS=$(date +%s%N)

elapsed() { awk -v a="$START_NS" -v b="$(date +%s%N)" 'BEGIN { printf "%.1f", (b - a) / 1e9 }'; }
die() { echo "vcan_vm: $*" >&2; exit 2; }

if [[ "${1:-}" == "--install" ]]; then
    shift
    [[ $(id -u) == 0 ]] || die "--install needs root (apt-get)"
    echo "vcan_vm: installing ${DEB_PACKAGES[*]} and virtme-ng"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${DEB_PACKAGES[@]}" >/dev/null
    "$REPO/.venv/bin/python" -m pip install -q virtme-ng
fi

PY="$REPO/.venv/bin/python"
[[ -x "$PY" ]] || die "no $PY (create the project's venv first)"
# vng runs virtme-run etc. by name: they must be on PATH.
export PATH="$REPO/.venv/bin:$PATH"
command -v vng >/dev/null || die "virtme-ng is not installed in .venv (use --install)"
command -v qemu-system-x86_64 >/dev/null || die "qemu-system-x86_64 missing (use --install)"
command -v busybox >/dev/null || die "busybox missing (use --install)"

KERNEL="${VCAN_VM_KERNEL:-$(ls /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1)}"
[[ -n "$KERNEL" && -r "$KERNEL" ]] || die "no readable /boot/vmlinuz-* (use --install)"
KVER="${KERNEL#/boot/vmlinuz-}"
[[ -d "/lib/modules/$KVER" ]] || die "no /lib/modules/$KVER for $KERNEL (vcan module needed)"

if [[ $# -eq 0 ]]; then
    mapfile -t defaults < <(cd "$REPO" && find tests -name 'test_vcan*.py' | sort)
    [[ ${#defaults[@]} -gt 0 ]] || die "no tests/**/test_vcan*.py found"
    set -- "${defaults[@]}"
fi

# The command run in the guest, in a file under the host's /tmp (the guest sees it).
WORK="$(mktemp -d /tmp/vcan_vm.XXXXXX)"
trap 'rm -rf "$WORK"' EXIT
LOG="$WORK/console.log"
{
    echo 'set -u'
    echo 'echo "vcan_vm: guest up after $(cut -d" " -f1 /proc/uptime) s (guest uptime)"'
    echo 'modprobe vcan && ip link add dev vcan0 type vcan && ip link set up vcan0 \'
    echo '    || { echo "vcan_vm: could not set up vcan0"; echo "VCAN_VM_STATUS=3"; exit 3; }'
    echo 'ip link set up lo  # Zenoh sessions of the service tests run over 127.0.0.1'
    echo 'export HIL_VCAN=vcan0 HIL_IN_VM=1 PYTHONDONTWRITEBYTECODE=1 HOME=/tmp XDG_CACHE_HOME=/tmp/.cache'
    echo 'export MPLCONFIGDIR=/tmp/.mpl PYTHONUNBUFFERED=1'
    printf 'cd %q || exit 3\n' "$REPO"
    printf '%q -m pytest -m %q -p no:cacheprovider -q' "$PY" 'vcan and not slow'
    printf ' %q' "$@"
    echo
    echo 'rc=$?'
    echo 'echo "VCAN_VM_STATUS=$rc"'
    echo 'exit $rc'
} > "$WORK/inner.sh"

echo "vcan_vm: booting $KERNEL (TCG, no KVM; timeout ${TIMEOUT_S}s)"
set +e
timeout --kill-after=15 "$TIMEOUT_S" \
    vng --run "$KERNEL" --disable-kvm --user root \
        --memory "${VCAN_VM_MEMORY:-2G}" --cpus "${VCAN_VM_CPUS:-2}" \
        --cwd "$REPO" --exec "bash $WORK/inner.sh" </dev/null 2>&1 | tee "$LOG"
vng_rc=${PIPESTATUS[0]}
set -e

# pytest's status as printed by the guest; vng's own exit status is only a fallback.
status=$(tr -d '\r' < "$LOG" | sed -n 's/^VCAN_VM_STATUS=\([0-9]\+\)$/\1/p' | tail -n 1)
if [[ $vng_rc == 124 || $vng_rc == 137 ]]; then
    echo "vcan_vm: TIMEOUT after ${TIMEOUT_S}s" >&2
    status=124
elif [[ -z "$status" ]]; then
    echo "vcan_vm: the VM reported no status (vng exit $vng_rc)" >&2
    status=$(( vng_rc == 0 ? 2 : vng_rc ))
fi
echo "vcan_vm: exit $status, elapsed $(elapsed) s"
exit "$status"
