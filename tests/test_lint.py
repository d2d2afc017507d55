"""The tree is lint-clean and formatted (ruff, with the rule set of ``pyproject.toml``), and no
function in the packages is longer than :data:`MAX_FUNCTION_LINES`; each check can fail."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil", "hil_common", "drivers", "plant_emulator")

#: The longest a function in the packages may be, docstring and comments included [lines].
MAX_FUNCTION_LINES = 80


def ruff(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    """``ruff`` as this interpreter's module, its output captured."""
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=cwd, capture_output=True, text=True, check=False)


def test_ruff_check_passes() -> None:
    done = ruff("check", "--no-cache", ".")
    assert done.returncode == 0, done.stdout + done.stderr


def test_ruff_format_leaves_every_file_as_it_is() -> None:
    done = ruff("format", "--check", "--no-cache", ".")
    assert done.returncode == 0, done.stdout + done.stderr


def test_the_rules_catch_a_long_function_and_a_bad_format(tmp_path: Path) -> None:
    # The project's rule set, on a file with 60 statements in one function, spaced badly.
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    body = "".join(f"    x{i} = {i}\n" for i in range(60))
    (tmp_path / "long.py").write_text(f"def long( ):\n{body}    return x0\n")
    check = ruff("check", "--no-cache", "long.py", cwd=tmp_path)
    assert check.returncode == 1 and "PLR0915" in check.stdout, check.stdout
    assert ruff("format", "--check", "--no-cache", "long.py", cwd=tmp_path).returncode == 1


def function_lengths(path: Path) -> list[tuple[int, str]]:
    """(lines, "file:line name") of every function and method in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    return [
        (node.end_lineno - node.lineno + 1, f"{path.relative_to(ROOT)}:{node.lineno} {node.name}")
        for node in ast.walk(tree)
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno is not None
    ]


def test_no_function_in_the_packages_is_longer_than_the_limit() -> None:
    lengths = [
        entry for package in PACKAGES for path in (ROOT / package).rglob("*.py") for entry in function_lengths(path)
    ]
    assert len(lengths) > 1000  # the walk found the packages
    too_long = sorted((entry for entry in lengths if entry[0] > MAX_FUNCTION_LINES), reverse=True)
    assert not too_long, "\n".join(f"{lines} lines: {where}" for lines, where in too_long)
