"""The vcan tests on a real kernel CAN stack, in a VM, when this host's kernel has none.

Where vcan0 exists the ``vcan`` tests run directly and this one skips. Where it does not (this
project's CI machines: no CAN in their kernel), it boots a Debian kernel with the can, can-raw
and vcan modules under QEMU software emulation (``tests/vcan_vm.sh``) and runs them there.
Set ``HIL_SKIP_VM=1`` to leave it out of a quick local run.
"""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.transport import socketcan_available

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent


def _why_not() -> str | None:
    if os.environ.get("HIL_SKIP_VM"):
        return "HIL_SKIP_VM is set"
    if socketcan_available(os.environ.get("HIL_VCAN", "vcan0")):
        return "this host has vcan0: the vcan tests run directly"
    missing = [tool for tool in ("qemu-system-x86_64", "busybox") if shutil.which(tool) is None]
    missing += [] if (VENV_BIN / "vng").exists() else ["vng (virtme-ng)"]
    missing += [] if glob.glob("/boot/vmlinuz-*") else ["/boot/vmlinuz-* (linux-image-amd64)"]
    if missing:
        return f"missing {', '.join(missing)}: `bash tests/vcan_vm.sh --install` (root) installs them"
    return None


@pytest.mark.skipif(_why_not() is not None, reason=_why_not() or "")
def test_vcan_tests_pass_in_a_vm():
    # The VM's own limit: the closed-loop runs, the three protocols' two-process runs and the
    # kernel-SYNC run, and the process fault scenarios 1 and 3 on each protocol's rig (six runs of
    # four processes under software emulation, 12 minutes alone on this host's 2 cores): about
    # 25 minutes on an idle host, 40 at load 4, with room for a busier one.
    env = dict(os.environ, PATH=f"{VENV_BIN}:{os.environ.get('PATH', '')}", VCAN_VM_TIMEOUT="3600")
    done = subprocess.run(
        ["bash", str(REPO / "tests" / "vcan_vm.sh")], cwd=REPO, env=env, capture_output=True, text=True, timeout=3900
    )
    tail = "\n".join((done.stdout + done.stderr).splitlines()[-40:])
    print(tail)
    assert done.returncode == 0, tail
    assert " passed" in tail and "skipped" not in tail, tail  # the tests ran, none skipped
