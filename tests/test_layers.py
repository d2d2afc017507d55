"""The layers point one way: the import-linter contracts in ``pyproject.toml`` are kept, and they can
fail (so a kept contract means something).

The packages, top to bottom: ``hil`` (controller side and CLI) → ``plant_emulator`` → ``drivers`` →
``hil_common`` (config tables, robot files, arm models, fault specifications: what all three share).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil", "plant_emulator", "drivers", "hil_common")

importlinter_cli = pytest.importorskip("importlinter.cli")
grimp = pytest.importorskip("grimp")


def lint(config: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """Run ``lint-imports`` on ``config``; its exit status and its report."""
    status = importlinter_cli.lint_imports(config_filename=str(config), no_cache=True, no_logo=True)
    return status, capsys.readouterr().out


def test_the_contracts_in_pyproject_are_kept(capsys):
    status, report = lint(ROOT / "pyproject.toml", capsys)
    assert status == 0, report
    assert "0 broken" in report


def test_a_broken_contract_is_reported(tmp_path, capsys):
    # The same packages with the layers upside down: every real edge between them breaks it.
    config = tmp_path / "upside-down.toml"
    config.write_text(
        "[tool.importlinter]\n"
        f"root_packages = {list(PACKAGES)!r}\n"
        "[[tool.importlinter.contracts]]\n"
        'name = "upside down"\n'
        'type = "layers"\n'
        f"layers = {list(reversed(PACKAGES))!r}\n"
    )
    status, report = lint(config, capsys)
    assert status == 1, report
    assert "upside down BROKEN" in report
    assert "drivers.rig -> hil_common.config" in report


@pytest.fixture(scope="module")
def graph() -> "grimp.ImportGraph":
    built = grimp.build_graph(*PACKAGES)
    # `python -m plant_emulator` is `hil emulate`: the one ignored import of the contracts.
    built.remove_import(importer="plant_emulator.__main__", imported="hil.cli.emulate")
    return built


#: The back-edges issue 15 found on main, each now gone, directly and through any chain.
REMOVED = [
    ("drivers", "hil"),  # drivers/rig.py -> hil.config
    ("drivers", "plant_emulator"),
    ("plant_emulator", "hil"),  # -> hil.config, hil.faults.spec, hil.cli
    ("hil_common", "hil"),
    ("hil_common", "plant_emulator"),
    ("hil_common", "drivers"),
    ("hil.laws", "plant_emulator"),  # the laws took their arm model from the emulator
    ("hil.control", "plant_emulator"),
    ("hil.loop", "hil.benchmarks"),  # hil.benchmarks.machine
    ("hil.loop", "hil.sim"),  # hil.sim.start, .metrics, .simulate (Run, summarise)
    ("hil.telemetry", "hil.service"),  # messages <-> supervisor was a cycle
    ("hil.faults", "hil.cli"),  # hil.cli.parent_watch
    ("hil.faults", "hil.benchmarks"),
    ("hil.recording", "hil.benchmarks"),
    ("hil.benchmarks", "hil.cli"),  # UsageError
]


@pytest.mark.parametrize(("importer", "imported"), REMOVED, ids=[f"{a}->{b}" for a, b in REMOVED])
def test_a_removed_back_edge_stays_removed(graph, importer, imported):
    chain = graph.find_shortest_chain(importer=importer, imported=imported, as_packages=True)
    assert chain is None, " -> ".join(chain or ())


def test_the_shared_leaf_and_the_drive_side_load_without_hil():
    # What import-linter cannot see (a dynamic import) shows here: nothing of hil gets loaded.
    code = (
        "import sys\n"
        "import hil_common.config, hil_common.fault_spec, hil_common.robots, hil_common.models\n"
        "import drivers.registry, drivers.rig, plant_emulator.emulator, plant_emulator.cohosted\n"
        "loaded = sorted(m for m in sys.modules if m == 'hil' or m.startswith('hil.'))\n"
        "print(' '.join(loaded))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == ""


def test_every_hil_subpackage_is_in_a_layer():
    # A new subpackage must take its place in the "hil" contract, not sit outside every layer.
    import pkgutil
    import tomllib

    import hil

    contracts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]
    layers = next(c for c in contracts if c["id"] == "hil")["layers"]
    named = {name.strip() for layer in layers for name in layer.split("|")}
    children = {m.name for m in pkgutil.iter_modules(hil.__path__)} - {"__main__"}
    assert children == named


def test_the_protocol_registry_names_only_drivers_modules():
    # drivers.registry imports each protocol's modules by name, out of import-linter's sight: the
    # names must stay inside drivers (hil-drive's emulated side was plant_emulator.hil_drive).
    import dataclasses

    from drivers.registry import PROTOCOLS

    named = [
        value
        for protocol in PROTOCOLS.values()
        for value in dataclasses.asdict(protocol).values()
        if isinstance(value, str) and ":" in value
    ]
    assert len(named) >= 3 * len(PROTOCOLS)
    assert [name for name in named if not name.startswith("drivers.")] == []
