"""Every subcommand's arguments with invalid values (issue 12): each is refused before any work
starts with exit status 2 and one line on stderr that names the argument (and, for a number, its
range), nothing on stdout, no traceback, no hang.

:data:`ROWS` is the table: an argv after ``hil`` and the words the line must hold. ``{tmp}`` is
a fresh directory and ``{tmp}/file`` a regular file in it. Each row runs in-process through
:func:`hil.cli.main` under a 20-s alarm; a few run as processes too (exit status of the process,
and a closed stdout).
"""

from __future__ import annotations

import math
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import FrameType

import pytest
from hypothesis import given
from hypothesis import strategies as st

from drivers.transport import socketcan_available
from hil.cli import main

ROOT = Path(__file__).resolve().parents[2]

#: Longest a refused argument may take to be refused [s] (imports and config loading included).
ROW_TIMEOUT_S = 20.0

DURATION = "(0, 600] s"
P = pytest.param

ROWS = [
    # -- hil cmd -----------------------------------------------------------------------------------
    *(
        P(["cmd", "stop", "--timeout", v], ("--timeout", "(0, 600] s"), id=f"cmd-timeout-{v}")
        for v in ("0", "-1", "nan", "inf", "601", "1e9", "x")
    ),
    *(P(["cmd", "stop", "--wait", v], ("--wait", "(0, 60] s"), id=f"cmd-wait-{v}") for v in ("0", "-1", "nan", "61")),
    P(["cmd", "stop", "--zenoh-endpoint", "garbage"], ("--zenoh-endpoint",), id="cmd-endpoint"),
    # -- hil simulate --------------------------------------------------------------------------
    *(
        P(["simulate", "--duration", v], ("--duration", DURATION), id=f"simulate-duration-{v}")
        for v in ("inf", "nan", "-1", "0", "601", "1e7", "1e400", "ten", "")
    ),
    P(["simulate", "--duration=-inf"], ("--duration", DURATION), id="simulate-duration--inf"),
    *(
        P(["simulate", "--period", v], ("--period", "[0.0001, 0.1] s"), id=f"simulate-period-{v}")
        for v in ("0", "-0.001", "nan", "inf", "1", "1e-9", "x")
    ),
    *(
        P(["simulate", "--substeps", v], ("--substeps", "1..100"), id=f"simulate-substeps-{v}")
        for v in ("0", "-1", "101", "1.5", "nan", "x")
    ),
    P(["simulate", "--period", "0.0001", "--duration", "100"], ("1000000 cycles", "600000"), id="simulate-cycles"),
    P(["simulate", "--plot", "/nonexistent-dir/x.png"], ("--plot", "does not exist"), id="simulate-plot-missing-dir"),
    P(["simulate", "--plot", "{tmp}/x.jpg"], ("--plot", ".png, .pdf or .svg"), id="simulate-plot-suffix"),
    P(["simulate", "--plot", "{tmp}/x"], ("--plot", ".png, .pdf or .svg"), id="simulate-plot-no-suffix"),
    P(["simulate", "--plot", "{tmp}/file/x.png"], ("--plot", "is not a directory"), id="simulate-plot-parent-file"),
    P(["simulate", "--start", "nan,0"], ("finite", "nan,0"), id="simulate-start-nan"),
    P(["simulate", "--start", "1e400,0"], ("finite",), id="simulate-start-overflow"),
    P(["simulate", "--start", "sideways"], ("on-trajectory, hanging or Q1,Q2",), id="simulate-start-word"),
    P(["simulate", "--robot", "no-such-robot"], ("no-such-robot.toml", "no such file"), id="simulate-robot"),
    P(["simulate", "--robot", "{tmp}"], ("{tmp}",), id="simulate-robot-dir"),
    P(["simulate", "--controller", "no-such-law"], ("no-such-law",), id="simulate-controller"),
    P(["simulate", "--trajectory", "no-such-path"], ("no-such-path.toml", "no such file"), id="simulate-trajectory"),
    # -- hil tune --------------------------------------------------------------------------------
    *(
        P(
            [
                "tune",
                "--robot",
                "cicese",
                "--controller",
                "pd-ff",
                "--space",
                str(ROOT / "configs/tune/pd-ff-cicese.toml"),
                option,
                v,
            ],
            (option, w),
            id=f"tune{option}-{v}",
        )
        for option, v, w in (
            ("--population", "0", "2..10000"),
            ("--population", "-3", "2..10000"),
            ("--generations", "0", "1..10000"),
            ("--generations", "x", "1..10000"),
            ("--workers", "0", "1..256"),
            ("--seed", "-1", "0..4294967295"),
            ("--objective", "speed", "unknown objective 'speed'"),
            ("--dask", "localhost:8786", "tcp://HOST:PORT"),
            ("--duration", "0", DURATION),
            ("--resume", "{tmp}/none.pkl", "no such file"),
        )
    ),
    P(
        ["tune", "--robot", "cicese", "--controller", "pd-ff", "--space", "{tmp}/none.toml"],
        ("--space", "no such file"),
        id="tune-space-missing",
    ),
    P(
        ["tune", "--robot", "cicese", "--controller", "pd-ff", "--space", "{tmp}/file"],
        ("file", "invalid TOML"),
        id="tune-space-not-toml",
    ),
    P(
        [
            "tune",
            "--robot",
            "cicese",
            "--controller",
            "no-such-law",
            "--space",
            str(ROOT / "configs/tune/pd-ff-cicese.toml"),
        ],
        ("no-such-law",),
        id="tune-controller",
    ),
    P(["tune", "--controller", "pd-ff"], ("required",), id="tune-required"),
    # -- hil run ---------------------------------------------------------------------------------
    *(
        P(["run", "--can", "virtual:x", "--duration", v], ("--duration", DURATION), id=f"run-duration-{v}")
        for v in ("inf", "nan", "-1", "0", "601")
    ),
    P(
        ["run", "--can", "virtual:x", "--duration", "0.0001"],
        ("--duration", "control period (0.001 s)"),
        id="run-duration-below-period",
    ),
    *(
        P(["run", "--can", v, "--duration", "1"], w, id=f"run-can-{v}")
        for v, w in (
            ("foo:bar", ("'foo:bar'", "unknown CAN interface")),
            ("novalue", ("--can", "INTERFACE:CHANNEL")),
            (":x", ("--can", "INTERFACE:CHANNEL")),
        )
    ),
    P(["run", "--rig", "no-such-rig"], ("no-such-rig.toml",), id="run-rig"),
    P(["run", "--can", "virtual:x", "--controller", "no-such-law"], ("no-such-law",), id="run-controller"),
    # -- hil serve -------------------------------------------------------------------------------
    *(
        P(["serve", "--in-process", "--start", "--duration", v], ("--duration", DURATION), id=f"serve-duration-{v}")
        for v in ("nan", "inf", "601", "0", "-1")
    ),
    P(
        ["serve", "--can", "virtual:x", "--duration", "0.0001"],
        ("--duration", "control period"),
        id="serve-duration-below-period",
    ),
    P(["serve", "--can", "foo:bar"], ("'foo'",), id="serve-can"),
    P(["serve", "--state-encoding", "xml"], ("--state-encoding", "invalid choice"), id="serve-state-encoding"),
    P(
        ["serve", "--can", "virtual:x", "--zenoh-endpoint", "garbage"],
        ("--zenoh-endpoint", "PROTOCOL/HOST:PORT"),
        id="serve-zenoh-endpoint",
    ),
    P(
        ["serve", "--can", "virtual:x", "--zenoh-config", "{tmp}/none.json5"],
        ("none.json5", "no such"),
        id="serve-zenoh-config",
    ),
    # -- hil demo --------------------------------------------------------------------------------
    *(
        P(["demo", "--in-process", "--no-record", "--duration", v], ("--duration", DURATION), id=f"demo-duration-{v}")
        for v in ("-1", "nan", "inf", "0", "601")
    ),
    P(
        ["demo", "--in-process", "--no-record", "--duration", "0.0001"],
        ("--duration", "control period"),
        id="demo-duration-below-period",
    ),
    P(["demo", "--can", "novalue", "--duration", "1"], ("--can", "INTERFACE:CHANNEL"), id="demo-can"),
    P(["demo", "--in-process", "--out", "{tmp}/file/run"], ("--out", "is a file"), id="demo-out-under-file"),
    P(["demo", "--in-process", "--out", "{tmp}/file"], ("--out", "is not a directory"), id="demo-out-file"),
    P(
        ["demo", "--in-process", "--zenoh-endpoint", "garbage"],
        ("--zenoh-endpoint", "port 0..65535"),
        id="demo-zenoh-endpoint",
    ),
    P(
        ["demo", "--in-process", "--zenoh-endpoint", "tcp/127.0.0.1:70000"],
        ("--zenoh-endpoint", "port 0..65535"),
        id="demo-zenoh-port",
    ),
    P(
        ["demo", "--in-process", "--zenoh-config", "{tmp}/none.json5"],
        ("--zenoh-config", "no such file"),
        id="demo-zenoh-config",
    ),
    # -- hil emulate -----------------------------------------------------------------------------
    P(["emulate", "--no-zenoh"], ("--rig", "required"), id="emulate-no-rig"),
    P(["emulate", "--rig", "scara", "--no-zenoh", "--can", "foo:bar"], ("'foo'",), id="emulate-can"),
    P(["emulate", "--rig", "scara", "--no-zenoh", "--start", "nan,0"], ("finite",), id="emulate-start"),
    P(
        ["emulate", "--rig", "scara", "--no-zenoh", "--faults", "{tmp}/none.toml"],
        ("none.toml", "no such file"),
        id="emulate-faults-file",
    ),
    P(["emulate", "--rig", "scara", "--no-zenoh", "--fault", "nope"], ("--fault 'nope'",), id="emulate-fault"),
    P(
        ["emulate", "--rig", "scara", "--no-zenoh", "--fault", "encoder-freeze:joint=1,at_s=nan"],
        ("at_s",),
        id="emulate-fault-nan",
    ),
    # -- hil bus-load ----------------------------------------------------------------------------
    *(
        P(["bus-load", "--rig", "scara", "--max-load", v], ("--max-load", "(0, 100]"), id=f"bus-load-max-{v}")
        for v in ("0", "-5", "150", "nan", "inf")
    ),
    P(["bus-load", "--rig", "scara", "--max-load", "half"], ("--max-load",), id="bus-load-max-word"),
    P(["bus-load"], ("--rig", "required"), id="bus-load-no-rig"),
    # -- hil fit-maps ----------------------------------------------------------------------------
    *(
        P(["fit-maps", "--preset", "paper-jt", "--quiet", "--mfs", v], ("--mfs", "1..10"), id=f"fit-maps-mfs-{v}")
        for v in ("1000", "0", "11", "-2")
    ),
    *(
        P(
            ["fit-maps", "--preset", "paper-jt", "--quiet", "--epochs", v],
            ("--epochs", "0..100000"),
            id=f"fit-maps-epochs-{v}",
        )
        for v in ("-1", "100001", "1e9", "x")
    ),
    *(
        P(["fit-maps", "--preset", "paper-jt", "--quiet", "--step", v], ("--step", "(0, 1]"), id=f"fit-maps-step-{v}")
        for v in ("0", "nan", "inf", "2", "-0.1")
    ),
    *(
        P(
            ["fit-maps", "--preset", "paper-jt", "--quiet", "--seed", v],
            ("--seed", "0..4294967295"),
            id=f"fit-maps-seed-{v}",
        )
        for v in ("-1", "4294967296", "1.5")
    ),
    *(
        P(
            ["fit-maps", "--preset", "paper-jt", "--quiet", "--grid-spacing", v],
            ("--grid-spacing", "[0.001, 0.1] m"),
            id=f"fit-maps-grid-{v}",
        )
        for v in ("0", "1e-9", "nan", "1", "inf")
    ),
    *(
        P(["fit-maps", "--preset", "paper-jt", "--quiet", option, v], (option, w), id=f"fit-maps{option}-{v}")
        for option, v, w in (
            ("--angle-min", "nan", "[-3.14159, 3.14159] rad"),
            ("--angle-max", "4", "rad"),
            ("--radius-min", "0", "(0, 10] m"),
            ("--radius-max", "inf", "(0, 10] m"),
        )
    ),
    *(
        P(["fit-maps", "--preset", "paper-jt", "--quiet", "--train", v], ("--train", w), id=f"fit-maps-train-{v}")
        for v, w in (
            ("random:0", "1..200000"),
            ("random:10000000", "1..200000"),
            ("random:1e9", "random:N"),
            ("polar:1x5", "at least 2"),
            ("polar:1000x1000", "200000"),
            ("polar:3", "polar:NAxNR"),
            ("grid:0", "[0.001, 0.1] m"),
            ("grid:nan", "[0.001, 0.1] m"),
            ("hexagons", "expected"),
        )
    ),
    P(
        [
            "fit-maps",
            "--preset",
            "paper-jt",
            "--quiet",
            "--angle-min",
            "-3",
            "--angle-max",
            "3",
            "--radius-min",
            "0.01",
            "--radius-max",
            "0.49",
            "--grid-spacing",
            "0.001",
        ],
        ("about 720000 points", "200000"),
        id="fit-maps-grid-size",
    ),
    P(
        ["fit-maps", "--preset", "paper-jt", "--quiet", "--out", "/nonexistent-dir/m.toml"],
        ("--out", "does not exist"),
        id="fit-maps-out-missing-dir",
    ),
    P(
        ["fit-maps", "--preset", "paper-jt", "--quiet", "--out", "{tmp}/m.txt"],
        ("--out", ".toml"),
        id="fit-maps-out-suffix",
    ),
    P(
        ["fit-maps", "--preset", "paper-jt", "--quiet", "--out", "{tmp}"],
        ("--out", "is a directory"),
        id="fit-maps-out-dir",
    ),
    P(["fit-maps", "--check", "{tmp}/none.toml"], ("--check", "no such file"), id="fit-maps-check-missing"),
    P(["fit-maps", "--check", "{tmp}"], ("--check", "not a file"), id="fit-maps-check-dir"),
    # -- hil monitor -----------------------------------------------------------------------------
    *(
        P(["monitor", "--rate", v], ("--rate", "(0, 50] Hz"), id=f"monitor-rate-{v}")
        for v in ("0", "-1", "51", "nan", "inf")
    ),
    *(
        P(["monitor", "--duration", v], ("--duration", "(0, 86400] s"), id=f"monitor-duration-{v}")
        for v in ("0", "-1", "nan", "inf", "86401")
    ),
    *(
        P(["monitor", "--ring", v], ("--ring", "16..65536 samples"), id=f"monitor-ring-{v}")
        for v in ("0", "15", "65537", "1000000000000", "4.5")
    ),
    P(["monitor", "--rig", "a*"], ("rig name",), id="monitor-rig"),
    P(["monitor", "--zenoh-endpoint", "nowhere"], ("--zenoh-endpoint", "PROTOCOL/HOST:PORT"), id="monitor-endpoint"),
    # -- hil record ------------------------------------------------------------------------------
    *(
        P(["record", "{tmp}/r.mcap", "--duration", v], ("--duration", "(0, 86400] s"), id=f"record-duration-{v}")
        for v in ("0", "-1", "nan", "inf", "86401")
    ),
    *(
        P(["record", "{tmp}/r.mcap", "--until-run-end", "--grace", v], ("--grace", "[0, 60] s"), id=f"record-grace-{v}")
        for v in ("-1", "nan", "inf", "61")
    ),
    P(["record", "/nonexistent-dir/r.mcap"], ("OUT.mcap", "does not exist"), id="record-out-missing-dir"),
    P(["record", "{tmp}"], ("OUT.mcap", "is a directory"), id="record-out-dir"),
    P(["record", "{tmp}/file/r.mcap"], ("OUT.mcap", "is not a directory"), id="record-out-parent-file"),
    P(["record", "{tmp}/r.mcap", "--can", "foo:bar"], ("'foo:bar'", "unknown CAN interface"), id="record-can"),
    P(["record"], ("OUT.mcap", "required"), id="record-no-out"),
    # -- hil report ------------------------------------------------------------------------------
    P(["report"], ("give a recording",), id="report-nothing"),
    P(["report", "{tmp}/none.mcap"], ("none.mcap", "no such file"), id="report-missing"),
    P(["report", "{tmp}/file"], ("not an MCAP file",), id="report-not-mcap"),
    P(["report", "--compare", "{tmp}/none.mcap"], ("none.mcap", "no such file"), id="report-compare-missing"),
    P(["report", "{tmp}/none.mcap", "--out", "{tmp}/file/out"], ("--out", "is a file"), id="report-out-under-file"),
    P(["report", "{tmp}/none.mcap", "--out", "{tmp}/file"], ("--out", "is not a directory"), id="report-out-file"),
    # -- hil router ------------------------------------------------------------------------------
    *(
        P(["router", "--listen", v], ("--listen", "PROTOCOL/HOST:PORT", "port 0..65535"), id=f"router-listen-{v}")
        for v in ("garbage", "tcp/127.0.0.1:70000", "tcp/127.0.0.1", "http/127.0.0.1:80", "tcp/:7447", "")
    ),
    P(
        ["router", "--make-deployment", "{tmp}/file/bench"],
        ("--make-deployment", "is a file"),
        id="router-deployment-under-file",
    ),
    P(
        ["router", "--make-deployment", "{tmp}/file"],
        ("--make-deployment", "is not a directory"),
        id="router-deployment-file",
    ),
    P(
        ["router", "--make-deployment", "{tmp}/bench", "--listen", "tcp/127.0.0.1:7447"],
        ("tls/HOST:PORT",),
        id="router-deployment-not-tls",
    ),
    P(["router", "--zenoh-config", "{tmp}/none.json5"], ("none.json5", "no such"), id="router-zenoh-config"),
    # -- hil faults run --------------------------------------------------------------------------
    P(["faults", "run", "--can", "foo:bar", "1"], ("--can", "'foo'"), id="faults-can-unknown"),
    P(["faults", "run", "--can", "nocolon", "1"], ("--can", "INTERFACE:CHANNEL"), id="faults-can-form"),
    P(["faults", "run", "--can", "virtual:x", "1"], ("--can", "socketcan:CHANNEL"), id="faults-can-virtual"),
    P(
        ["faults", "run", "--can", "socketcan:vcan9", "1"],
        ("--can", "no CAN channel vcan9"),
        id="faults-can-missing",
        marks=pytest.mark.skipif(socketcan_available("vcan9"), reason="this host has vcan9"),
    ),
    P(
        ["faults", "run", "--rig", str(ROOT / "tests/faults/rigs/cicese-no-safety.toml"), "1"],
        ("cicese-no-safety.toml", "no [safety] table"),
        id="faults-rig",
    ),
    P(
        ["faults", "run", "--rig", str(ROOT / "tests/faults/rigs/other-robot-rig.toml"), "1"],
        ("other-robot-rig.toml", "robot 'cicese-payload'", "scara and cicese"),
        id="faults-rig-robot",
    ),
    P(["faults", "run", "--rig", "nosuch", "1"], ("nosuch.toml", "no such file"), id="faults-rig-missing"),
    P(["faults", "run", "99"], ("99",), id="faults-scenario"),
    P(["faults"], ("required",), id="faults-no-action"),
    # -- hil fault-proxy -------------------------------------------------------------------------
    P(
        ["fault-proxy", "--controller-side", "virtual:a", "--drive-side", "virtual:b", "--rig", "nosuch"],
        ("nosuch.toml", "no such file"),
        id="fault-proxy-rig",
    ),
    # -- hil drives ------------------------------------------------------------------------------
    P(["drives", "scan", "--can", "nope"], ("--can", "INTERFACE:CHANNEL"), id="drives-scan-can"),
    *(
        P(
            ["drives", "scan", "--can", "virtual:x", "--listen", v],
            ("--listen", "(0, 60]"),
            id=f"drives-scan-listen-{v}",
        )
        for v in ("-1", "0", "61", "nan")
    ),
    P(
        ["drives", "scan", "--can", "virtual:x", "--protocol", "moteus"],
        ("--protocol", "moteus"),
        id="drives-scan-protocol",
    ),
    P(["drives", "dbc", "--rig", "nosuch"], ("nosuch.toml", "no such file"), id="drives-dbc-rig"),
    P(["drives"], ("ACTION", "required", "scan, dbc"), id="drives-no-action"),
    P(["drives", "fly"], ("'fly'", "scan, dbc"), id="drives-unknown-action"),
    *(
        P(
            ["fault-proxy", "--controller-side", "virtual:a", "--drive-side", "virtual:b", "--seed", v],
            ("--seed", "0..4294967295"),
            id=f"fault-proxy-seed-{v}",
        )
        for v in ("-1", "4294967296", "x")
    ),
    P(
        ["fault-proxy", "--controller-side", "vcan0", "--drive-side", "virtual:b"],
        ("--controller-side",),
        id="fault-proxy-side-form",
    ),
    P(
        ["fault-proxy", "--controller-side", "virtual:a", "--drive-side", "virtual:a"],
        ("loop",),
        id="fault-proxy-same-sides",
    ),
    P(
        ["fault-proxy", "--controller-side", "virtual:a", "--drive-side", "virtual:b", "--faults", "{tmp}/none.toml"],
        ("none.toml",),
        id="fault-proxy-faults-file",
    ),
    P(
        ["fault-proxy", "--controller-side", "virtual:a", "--drive-side", "virtual:b", "--fault", "drop:p=2"],
        ("drop:p=2", "at most 1"),
        id="fault-proxy-fault",
    ),
    # -- hil bench -------------------------------------------------------------------------------
    *(
        P(["bench", "controllers", "--no-write", option, v], (option, w), id=f"bench{option}-{v}")
        for option, v, w in (
            ("--batches", "0", "1..100000"),
            ("--batches", "-1", "1..100000"),
            ("--batches", "100001", "1..100000"),
            ("--batches", "x", "1..100000"),
            ("--cases", "0", "1..10000"),
            ("--cases", "10001", "1..10000"),
            ("--repeats", "0", "1..100"),
            ("--repeats", "101", "1..100"),
        )
    ),
    P(["bench", "controllers", "--out", "{tmp}/file/results"], ("--out", "is a file"), id="bench-out-under-file"),
    P(["bench", "nothing"], ("invalid choice",), id="bench-suite"),
]


@contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`TimeoutError` in the main thread after ``seconds`` [s] (a hang fails the row)."""

    def expire(signum: int, frame: FrameType | None) -> None:
        raise TimeoutError(f"no answer within {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        signal.signal(signal.SIGALRM, previous)


def _fill(argv: list[str], tmp_path: Path) -> list[str]:
    (tmp_path / "file").write_text("not a directory, not a recording\n")
    return [arg.replace("{tmp}", str(tmp_path)) for arg in argv]


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run ``hil argv`` in-process; assert exit 2, nothing on stdout, one line on stderr; the line."""
    with time_limit(ROW_TIMEOUT_S):
        status = main(argv)
    out, err = capsys.readouterr()
    assert status == 2, err
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"hil {argv[0]}") and ": error: " in lines[0], lines[0]
    assert "Traceback" not in err
    return lines[0]


def test_the_table_covers_every_subcommand() -> None:
    from hil.cli import SUBCOMMANDS

    walked = {row.values[0][0] for row in ROWS}
    assert walked == set(SUBCOMMANDS)
    print(f"argument table: {len(ROWS)} rows over {len(walked)} subcommands")


@pytest.mark.parametrize(("argv", "words"), ROWS)
def test_an_invalid_argument_is_refused_in_one_line_with_exit_2(
    argv: list[str], words: tuple[str, ...], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line = _refused(_fill(argv, tmp_path), capsys)
    for word in words:
        assert word.replace("{tmp}", str(tmp_path)) in line, line


# Numbers out of range, drawn: every option of this list refuses every value outside its interval.
NUMBERS = [
    (["simulate"], "--duration", 0.0, 600.0, True),
    (["serve", "--in-process"], "--duration", 0.0, 600.0, True),
    (["run"], "--duration", 0.0, 600.0, True),
    (["simulate"], "--period", 1e-4, 0.1, False),
    (["monitor"], "--rate", 0.0, 50.0, True),
    (["monitor"], "--duration", 0.0, 86400.0, True),
    (["bus-load", "--rig", "scara"], "--max-load", 0.0, 100.0, True),
    (["fit-maps", "--preset", "paper-jt"], "--grid-spacing", 1e-3, 0.1, False),
    (["fit-maps", "--preset", "paper-jt"], "--step", 0.0, 1.0, True),
]


def test_any_number_out_of_range_is_refused(
    property_settings, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    @property_settings
    @given(which=st.sampled_from(NUMBERS), value=st.floats(allow_nan=True, allow_infinity=True))
    def check(which: tuple[list[str], str, float, float, bool], value: float) -> None:
        prefix, option, low, high, low_open = which
        if math.isfinite(value) and (low < value if low_open else low <= value) and value <= high:
            return
        capsys.readouterr()
        line = _refused([*prefix, f"{option}={value!r}"], capsys)  # -1e+16 alone looks like an option
        assert option in line and f"{low:g}, {high:g}]" in line, line

    check()


def _hil(*args: str, **kwargs: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hil", *args], cwd=ROOT, capture_output=True, text=True, timeout=60, **kwargs
    )  # type: ignore[call-overload]


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--duration", "inf"],
        ["monitor", "--ring", "1000000000000"],
        ["router", "--listen", "garbage"],
        ["fit-maps", "--mfs", "1000", "--matrix", "JT"],
    ],
    ids=" ".join,
)
def test_as_a_process_the_status_is_2_and_the_error_one_line(argv: list[str]) -> None:
    done = _hil(*argv)
    assert done.returncode == 2, done.stderr
    assert done.stdout == "" and len(done.stderr.splitlines()) == 1, done.stderr


def test_a_reader_that_goes_away_ends_quietly() -> None:
    """``hil … | head``: stdout closed before the command writes: status 128 + SIGPIPE, nothing on stderr."""
    process = subprocess.Popen(
        [sys.executable, "-m", "hil", "bus-load", "--rig", "scara"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert process.stdout is not None
    process.stdout.close()  # before the interpreter has even imported hil
    try:
        _, err = process.communicate(timeout=60)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 128 + signal.SIGPIPE, err
    assert err == ""


def test_plot_into_a_directory_prints_the_file_it_wrote(tmp_path: Path) -> None:
    done = _hil("simulate", "--controller", "pd", "--duration", "0.2", "--plot", str(tmp_path))
    assert done.returncode == 0, done.stderr
    written = tmp_path / "simulate-scara-pd.png"
    assert written.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert done.stdout.splitlines()[-1] == f"figure: {written}"
