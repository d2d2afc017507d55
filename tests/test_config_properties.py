"""Properties of the config files from outside: malformed TOML and configs with wrong types never
produce a traceback.

Starting from every real file of ``configs/`` (rigs, robots, controllers, trajectories, fuzzy
maps), a mutant is made: a value replaced by one of another type (string, bool, list, table,
negative, NaN, ±inf, a huge integer, a date), a key deleted, an unknown key added, the text cut
short, bytes spliced in, or bytes at random. Loading it gives the config or a one-line
:class:`ConfigError` that names the file (a controller may also be refused with a
:class:`PairingError`); nothing else. The same holds for :class:`Table`'s accessors on any
value, and for ``load_toml`` on any bytes. Then the CLI: ``hil run``, ``hil emulate`` and
``hil simulate`` given such files print one line on stderr and exit 2.

The mutants live in a copy of ``configs/`` so that relative references (a robot's trajectory,
a controller's maps) resolve as they do for the real files. A few hundred examples by default,
10 000 with ``pytest -m long`` (``property_settings``).
"""

from __future__ import annotations

import copy
import datetime
import itertools
import math
import re
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any, Callable

import pytest
import tomli_w
from hypothesis import given
from hypothesis import strategies as st

from drivers.rig import load_rig
from hil.control import PairingError, load_controller
from hil.fuzzy.maps import load_map
from hil.trajectories import load_trajectory
from hil_common import CONFIG_DIR
from hil_common.config import ConfigError, Table, config_file, load_toml
from hil_common.robots import Robot, load_robot

#: The directories of ``configs/`` whose files are mutated (each read as :func:`loader` says).
KINDS = ("rigs", "robots", "controllers", "trajectories", "fuzzy")
_mutants = itertools.count()


@pytest.fixture(scope="module")
def tree(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A copy of ``configs/`` for the mutants to sit in."""
    root = tmp_path_factory.mktemp("configs")
    for kind in KINDS:
        shutil.copytree(CONFIG_DIR / kind, root / kind)
    return root


@pytest.fixture(scope="module")
def robots() -> dict[str, Robot]:
    return {name: load_robot(name) for name in ("scara", "cicese")}


def loader(kind: str, seed_text: str, robots: dict[str, Robot]) -> tuple[Callable[[Path], Any], tuple[type, ...]]:
    """How a file of ``kind`` is read, and the errors it may raise (a controller is bound to the
    robot its unmutated file names)."""
    if kind == "rigs":
        return load_rig, (ConfigError,)
    if kind == "robots":
        return load_robot, (ConfigError,)
    if kind == "trajectories":
        return load_trajectory, (ConfigError,)
    if kind == "fuzzy":
        return load_map, (ConfigError,)
    robot = robots[tomllib.loads(seed_text)["robot"]]
    return (lambda path: load_controller(path, robot)), (ConfigError, PairingError)


def seeds(kind: str) -> list[str]:
    return [path.read_text() for path in sorted((CONFIG_DIR / kind).glob("*.toml"))]


# -- mutants ----------------------------------------------------------------------------------------

_TEXT = st.text(alphabet=st.characters(exclude_categories=["Cs"]), max_size=12)
#: Values of every TOML type, the awkward ones most of all.
SCALARS = st.one_of(
    _TEXT,
    st.sampled_from(
        [
            "",
            " ",
            "a" * 300,
            "x\x00y",
            "line\nbreak",
            "../",
            "/",
            "scara",
            "cicese",
            "pd",
            "lockstep",
            "exact",
            "table",
            "trimf",
            "JT",
            "right",
            "../trajectories/kelly-joint.toml",
        ]
    ),
    st.booleans(),
    st.integers(),
    st.sampled_from([0, -1, 1, 2, 3, 127, 128, 2**24, 2**63 - 1, -(2**63), 10**400, -(10**400)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 5e-324, 1e308, -1e308, -1.0, 1e-300]),
    st.datetimes(),
    st.dates(),
    st.times(),
)
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(_TEXT, inner, max_size=3),
    max_leaves=8,
)
#: Numbers a loader must refuse or survive, and values of the other types in their place.
AWKWARD = st.sampled_from(
    [
        10**400,
        -(10**400),
        2**63,
        -(2**63) - 1,
        2**31,
        math.nan,
        math.inf,
        -math.inf,
        -1,
        -1.0,
        0,
        0.0,
        -0.0,
        5e-324,
        1e-300,
        1e308,
        -1e308,
        True,
        False,
        "1.0",
        "",
        "line\nbreak",
        [],
        {},
        [1.0],
        [math.nan, 1.0],
        [[1.0]],
        [10**400, 1.0],
        {"a": 1},
        datetime.date(2020, 1, 1),
    ]
)


def _slots(node: Any) -> list[tuple[Any, Any]]:
    """Every (container, key or index) of a parsed document, depth first."""
    slots: list[tuple[Any, Any]] = []
    items = node.items() if isinstance(node, dict) else enumerate(node) if isinstance(node, list) else ()
    for key, value in items:
        slots.append((node, key))
        slots.extend(_slots(value))
    return slots


def _tables(document: dict[str, Any]) -> list[dict[str, Any]]:
    """The document and every table in it."""
    return [document] + [container[key] for container, key in _slots(document) if isinstance(container[key], dict)]


@st.composite
def mutants(draw: st.DrawFn, text: str) -> bytes:
    """``text`` (a TOML file) broken in one to three ways, or at the byte level."""
    raw = text.encode()
    how = draw(st.sampled_from(["data"] * 6 + ["cut", "splice", "drop-line", "repeat-line", "bytes"]))
    if how == "cut":
        return raw[: draw(st.integers(0, len(raw)))]
    if how == "splice":
        at = draw(st.integers(0, len(raw)))
        return raw[:at] + draw(st.binary(min_size=1, max_size=8)) + raw[at + draw(st.integers(0, 4)) :]
    if how in ("drop-line", "repeat-line"):
        lines = text.splitlines(keepends=True)
        at = draw(st.integers(0, len(lines) - 1))
        lines[at : at + 1] = [] if how == "drop-line" else [lines[at], lines[at]]
        return "".join(lines).encode()
    if how == "bytes":
        return draw(st.binary(max_size=300))
    document = copy.deepcopy(tomllib.loads(text))
    for _ in range(draw(st.integers(1, 3))):
        op = draw(st.sampled_from(["replace", "awkward", "number", "number", "delete", "add"]))
        slots = _slots(document)
        numbers = [(c, k) for c, k in slots if isinstance(c[k], (int, float)) and not isinstance(c[k], bool)]
        if op == "add" or not slots:
            table = draw(st.sampled_from(_tables(document)))
            table[draw(_TEXT | st.sampled_from(["extra", "name_", "gains", "joint3"]))] = copy.deepcopy(draw(VALUES))
        elif op == "delete":
            container, key = draw(st.sampled_from(slots))
            del container[key]
        elif op == "number" and numbers:  # a number field given an awkward value
            container, key = draw(st.sampled_from(numbers))
            container[key] = copy.deepcopy(draw(AWKWARD))  # later mutations must not change the strategy's own
        else:
            container, key = draw(st.sampled_from(slots))
            container[key] = copy.deepcopy(draw(VALUES if op == "replace" else AWKWARD))
    try:
        return tomli_w.dumps(document).encode()
    except (TypeError, ValueError):  # a document TOML cannot express (e.g. a table inside an array of values)
        return raw[: draw(st.integers(0, len(raw)))]


def check_loads_or_refuses(load: Callable[[Path], Any], allowed: tuple[type, ...], path: Path) -> Any:
    """Load ``path``; the only errors allowed are ``allowed``, in one line naming the file."""
    try:
        return load(path)
    except allowed as error:
        message = str(error)
        assert "\n" not in message and "Traceback" not in message
        assert str(path) in message, message
        return None


def test_every_seed_file_loads(robots):
    # The mutations start from these: they must load to begin with.
    for kind in KINDS:
        for path in sorted((CONFIG_DIR / kind).glob("*.toml")):
            load, _ = loader(kind, path.read_text(), robots)
            assert load(path) is not None, path


@pytest.mark.parametrize("kind", KINDS)
def test_a_mutated_config_loads_or_is_refused_with_a_config_error(property_settings, tree, robots, kind):
    texts = seeds(kind)
    outcomes: set[str] = set()

    @property_settings
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        text = data.draw(st.sampled_from(texts))
        load, allowed = loader(kind, text, robots)
        path = tree / kind / f"mutant-{next(_mutants)}.toml"
        path.write_bytes(data.draw(mutants(text)))
        try:
            loaded = check_loads_or_refuses(load, allowed, path)
        finally:
            path.unlink()
        outcomes.add("loaded" if loaded is not None else "refused")

    check()
    assert outcomes == {"loaded", "refused"}  # the mutants reach past the first check, not only into it


def test_a_mutated_map_under_a_controller_loads_or_is_refused_with_a_config_error(
    property_settings, tree, robots, monkeypatch
):
    # A fuzzy-mapped controller reads its two map files and may tabulate them: a broken map (a
    # workspace too large to tabulate, rules that leave part of it uncovered) is the
    # controller file's error. Tabulated on a coarse grid here, to keep each example cheap.
    from hil.control import registry
    from hil.fuzzy import tabulated

    monkeypatch.setattr(registry, "tabulate", lambda fmap: tabulated.tabulate(fmap, 0.05, 0.005))
    controllers = {
        name: (CONFIG_DIR / "controllers" / f"{name}.toml").read_text() for name in ("pd-fm-accurate", "pd-fm-lowcost")
    }
    outcomes: set[str] = set()

    @property_settings
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        text = controllers[data.draw(st.sampled_from(sorted(controllers)))]
        key, representation = (
            data.draw(st.sampled_from(["jt", "bjinv"])),
            data.draw(st.sampled_from(["exact", "table"])),
        )
        original = re.search(rf'^{key} = "(.+?)"', text, re.M)[1]  # type: ignore[index]
        number = next(_mutants)
        map_path = tree / "fuzzy" / f"mutant-{number}.toml"
        map_path.write_bytes(data.draw(mutants((tree / "controllers" / original).read_text())))
        text = text.replace(f'{key} = "{original}"', f'{key} = "../fuzzy/{map_path.name}"')
        text = re.sub(rf"(?m)^{key}_representation = .*$", "", text) + f'\n{key}_representation = "{representation}"\n'
        path = tree / "controllers" / f"mutant-{number}.toml"
        path.write_text(text)
        try:
            loaded = check_loads_or_refuses(lambda p: load_controller(p, robots["scara"]), (ConfigError,), path)
        finally:
            path.unlink()
            map_path.unlink()
        outcomes.add("loaded" if loaded is not None else "refused")

    check()
    assert outcomes == {"loaded", "refused"}


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("angle_max_rad = 1.5707963267948966", "angle_max_rad = 1e300"),
        ("radius_max_m = 0.495", "radius_max_m = 1e6"),
    ],
    ids=["angle-span-overflows", "radius-span-too-large"],
)
def test_a_map_too_large_to_tabulate_is_a_config_error(tmp_path, robots, old, new):
    # Used to try to allocate the whole table (MemoryError, or the host's memory gone).
    shutil.copytree(CONFIG_DIR / "fuzzy", tmp_path / "fuzzy")
    shutil.copytree(CONFIG_DIR / "controllers", tmp_path / "controllers")
    bjinv = tmp_path / "fuzzy" / "bjinv_accurate_tables7-10.toml"
    assert bjinv.read_text().count(old) == 1
    bjinv.write_text(bjinv.read_text().replace(old, new))
    path = tmp_path / "controllers" / "pd-fm-accurate.toml"
    with pytest.raises(ConfigError, match=r"maps\.bjinv_representation: cannot tabulate .* would exceed 1000000 nodes"):
        load_controller(path, robots["scara"])


def test_a_sectorial_controller_that_cannot_be_compiled_is_a_config_error(tmp_path, robots):
    # Found by the long run: a support point 5e-324 above the last passes the checks (strictly
    # increasing from 0) but makes an infinite slope; compiling it raised GenerationError.
    text = (CONFIG_DIR / "controllers" / "sfc-ff.toml").read_text()
    old = "error_support_deg = [0, 6.518, 53.77, 125.5]"
    assert text.count(old) == 1
    path = tmp_path / "sfc.toml"
    path.write_text(text.replace(old, "error_support_deg = [0, 5e-324, 53.77, 125.5]"))
    with pytest.raises(ConfigError, match=r"sfc\.joint1: cannot generate the evaluator: .*non-finite"):
        load_controller(path, robots["cicese"])


# -- Table and load_toml on their own ---------------------------------------------------------------


def test_every_accessor_gives_a_value_or_a_config_error(property_settings, tmp_path):
    path = tmp_path / "any.toml"
    accessors: list[Callable[[Table], Any]] = [
        lambda t: t.number("k"),
        lambda t: t.number("k", positive=True),
        lambda t: t.number("k", 1.0, non_negative=True),
        lambda t: t.integer("k"),
        lambda t: t.integer("k", 3, minimum=1),
        lambda t: t.string("k"),
        lambda t: t.string("k", choices=["a", "b"]),
        lambda t: t.boolean("k"),
        lambda t: t.numbers("k"),
        lambda t: t.numbers("k", 2, positive=True),
        lambda t: t.number_rows("k"),
        lambda t: t.number_rows("k", 3),
        lambda t: t.strings("k"),
        lambda t: t.string_rows("k"),
        lambda t: t.table("k"),
        lambda t: t.table("k", optional=True),
        lambda t: t.tables("k"),
        lambda t: t.path_relative("k"),
        lambda t: t.finish(),
    ]

    @property_settings
    @given(value=VALUES, key=st.sampled_from(["k", "other", "line\nbreak"]))
    def check(value: Any, key: str) -> None:
        for access in accessors:
            table = Table({key: value}, path, prefix="top")
            try:
                access(table)
            except ConfigError as error:
                message = str(error)
                assert message.startswith(f"{path}: top.") and "\n" not in message

    check()


def test_load_toml_reads_any_bytes_or_raises_a_config_error(property_settings, tmp_path):
    @property_settings
    @given(
        contents=st.binary(max_size=200)
        | _TEXT.map(str.encode)
        | st.sampled_from(
            [b"a = " + b"9" * 5000, b"a = " + b"[" * 5000, b"a = " + b"{b = " * 3000, b"\xef\xbb\xbfa = 1"]
        )
    )
    def check(contents: bytes) -> None:
        path = tmp_path / f"any-{next(_mutants)}.toml"
        path.write_bytes(contents)
        try:
            table = load_toml(path)
        except ConfigError as error:
            assert str(error).startswith(f"{path}: ") and "\n" not in str(error)
        else:
            assert isinstance(table.data, dict)
        finally:
            path.unlink()

    check()


@pytest.mark.parametrize(
    ("contents", "message"),
    [
        (b"\xff\xfe", "invalid TOML: not UTF-8 text (byte 0)"),
        (b"a = " + b"9" * 5000, f"invalid TOML: an integer of more than {sys.get_int_max_str_digits()} digits"),
        (b"a = " + b"[" * 5000 + b"]" * 5000, "invalid TOML: arrays or tables nested too deeply"),
        (b"a = " + b"{b = " * 3000 + b"1" + b"}" * 3000, "invalid TOML: arrays or tables nested too deeply"),
    ],
    ids=["not-utf8", "integer-too-long", "arrays-too-deep", "tables-too-deep"],
)
def test_toml_beyond_the_parsers_limits_is_a_config_error(tmp_path, contents, message):
    path = tmp_path / "x.toml"
    path.write_bytes(contents)
    with pytest.raises(ConfigError) as raised:
        load_toml(path)
    assert str(raised.value) == f"{path}: {message}"


def test_a_path_the_system_refuses_is_a_config_error(tmp_path):
    for name in ("a" * 300 + ".toml", "nul\x00byte.toml"):
        with pytest.raises(ConfigError, match="cannot read"):
            load_toml(tmp_path / name)


def test_an_integer_beyond_the_float_range_is_a_config_error(tmp_path):
    table = Table({"k": 10**400, "ks": [1, -(10**400)]}, tmp_path / "x.toml")
    with pytest.raises(ConfigError, match=r"k: expected a finite number, got an integer of 1329 bits"):
        table.number("k")
    with pytest.raises(ConfigError, match=r"ks\[1\]: expected a finite number, got an integer of 1329 bits"):
        table.numbers("ks")


def test_an_error_naming_odd_keys_and_paths_stays_one_line(tmp_path):
    table = Table({"line\nbreak": 1}, tmp_path / "a\nb.toml")
    with pytest.raises(ConfigError) as raised:
        table.finish()
    assert str(raised.value) == f"{tmp_path}/a\\nb.toml: line\\nbreak: unknown key"


def test_any_name_resolves_to_a_path(property_settings):
    @property_settings
    @given(name=st.text(max_size=300) | st.just("a" * 5000))
    def check(name: str) -> None:
        for kind in KINDS:
            assert isinstance(config_file(kind, name), Path)

    check()


@pytest.mark.parametrize("field", ["robot", "trajectory"])
def test_a_too_long_name_in_a_file_is_a_config_error(tmp_path, field):
    # A name too long for the file system: Path.exists raises OSError (ENAMETOOLONG).
    name = "x" * 300
    if field == "robot":
        with pytest.raises(ConfigError, match="File name too long"):
            load_robot(name)
    else:
        robot = (CONFIG_DIR / "robots" / "scara.toml").read_text()
        path = tmp_path / "robot.toml"
        path.write_text(robot.replace('"../trajectories/bertol-wave.toml"', f'"{name}.toml"'))
        with pytest.raises(ConfigError, match="defaults.trajectory: no such file"):
            load_robot(path)


# -- the CLI: one line on stderr, exit 2 ----------------------------------------------------------

#: Ways to break a file, each as a function of its text.
BREAKS: dict[str, Callable[[str], bytes]] = {
    "not-utf8": lambda text: b"\xff" + text.encode(),
    "not-toml": lambda text: text.encode()[: len(text) // 2] + b"\n[[[",
    "huge-integer": lambda text: re.sub(
        r"(?m)^(\w+ *= *)-?\d[\d._eE+-]*", lambda m: m[1] + "9" * 400, text, count=1
    ).encode(),
    "nested-too-deep": lambda text: text.encode() + b"\nzz = " + b"[" * 3000 + b"]" * 3000,
    "odd-key": lambda text: text.encode() + b'\n"line\\nbreak" = 1\n',
    "wrong-type": lambda text: tomli_w.dumps(
        {**tomllib.loads(text), "name": [1, {"a": datetime.date(2020, 1, 1)}]}
    ).encode(),
}


def bad_file(tmp_path: Path, kind: str, seed: str, breaking: str) -> Path:
    path = tmp_path / kind / f"bad-{breaking}.toml"  # beside copies of its neighbours
    if not path.parent.exists():
        shutil.copytree(CONFIG_DIR / kind, path.parent)
    path.write_bytes(BREAKS[breaking]((CONFIG_DIR / kind / seed).read_text()))
    return path


def one_error_line(capsys: pytest.CaptureFixture[str], prog: str, path: Path) -> str:
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    assert len(lines) == 1 and "Traceback" not in captured.err, captured.err
    assert lines[0].startswith(f"{prog}: error: {path}: ") and "--debug" not in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize("breaking", sorted(BREAKS))
def test_hil_run_and_emulate_with_a_bad_rig_exit_2_in_one_line(tmp_path, capsys, breaking):
    from hil.cli import emulate, run

    path = bad_file(tmp_path, "rigs", "scara.toml", breaking)
    assert run.main(["--rig", str(path), "--can", "virtual:nobody", "--duration", "0.1"]) == 2
    one_error_line(capsys, "hil run", path)
    assert emulate.main(["--rig", str(path), "--no-zenoh", "--can", "virtual:nobody"]) == 2
    one_error_line(capsys, "hil emulate", path)


@pytest.mark.parametrize("breaking", sorted(BREAKS))
@pytest.mark.parametrize(
    ("option", "kind", "seed"),
    [
        ("--robot", "robots", "scara.toml"),
        ("--trajectory", "trajectories", "bertol-wave.toml"),
        ("--controller", "controllers", "pd.toml"),
    ],
)
def test_hil_simulate_with_a_bad_file_exits_2_in_one_line(tmp_path, capsys, option, kind, seed, breaking):
    from hil.cli import simulate

    path = bad_file(tmp_path, kind, seed, breaking)
    assert simulate.main([option, str(path), "--duration", "0.01"]) == 2
    one_error_line(capsys, "hil simulate", path)


def test_hil_emulate_as_a_process_with_a_bad_rig_exits_2_in_one_line(tmp_path):
    path = bad_file(tmp_path, "rigs", "scara.toml", "huge-integer")
    done = subprocess.run(
        [sys.executable, "-m", "hil", "emulate", "--rig", str(path), "--no-zenoh"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stderr.startswith(f"hil emulate: error: {path}: ")
