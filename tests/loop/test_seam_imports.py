"""The loop and the service see the drives only through the seam (``drivers/interface.py``):
no module of theirs imports a protocol's module, directly or by name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from drivers.registry import PROTOCOLS

ROOT = Path(__file__).resolve().parents[2]

#: The protocol modules: hil-drive's flat modules and the packages of the others.
PROTOCOL_MODULES = (
    "drivers.protocol",
    "drivers.client",
    "drivers.crc",
    "drivers.hil_drive_bus",
    "drivers.busload",
    "drivers.cia402",
    "drivers.odrive",
    "drivers.hil_drive_emulated",
    "drivers.hil_drive_device",
)


def imports_of(path: Path) -> set[str]:
    """Every module ``path`` imports (``import a.b`` and ``from a.b import c`` give ``a.b``)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


@pytest.mark.parametrize(
    "path",
    sorted((ROOT / "hil/loop").glob("*.py")) + sorted((ROOT / "hil/service").glob("*.py")),
    ids=lambda p: str(p.relative_to(ROOT)),
)
def test_the_loop_and_the_service_import_no_protocol_module(path: Path) -> None:
    offending = {
        name
        for name in imports_of(path)
        if any(name == module or name.startswith(module + ".") for module in PROTOCOL_MODULES)
    }
    assert not offending, f"{path.relative_to(ROOT)} imports {sorted(offending)}"


def test_every_registered_protocol_module_is_in_the_list() -> None:
    for entry in PROTOCOLS.values():
        for target in (entry.controller, entry.emulated):
            module = target.partition(":")[0]
            assert any(module == m or module.startswith(m + ".") for m in PROTOCOL_MODULES), module


def test_the_check_sees_an_import(tmp_path: Path) -> None:
    sample = tmp_path / "sample.py"
    sample.write_text("from drivers.client import DriveClient\nimport drivers.cia402.codec\n")
    assert imports_of(sample) == {"drivers.client", "drivers.cia402.codec"}
