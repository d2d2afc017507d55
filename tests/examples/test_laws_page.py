"""``docs/laws.md``: every ``hil …`` command on the page parses with the real command-line parser
(as ``tests/docs/test_bring_up_commands.py`` checks the bring-up page), and the page's own law
and controller file, written to a directory as a newcomer would, load and simulate to the
numbers the page prints."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from doc_pages import commands, parser_of

from hil.cli.simulate import main as simulate_main

PAGE = Path(__file__).resolve().parents[2] / "docs" / "laws.md"
TEXT = PAGE.read_text()


COMMANDS = commands(TEXT)


def test_the_page_walks_from_simulate_to_a_recorded_run_and_a_comparison():
    firsts = {" ".join(shlex.split(c)[:2]) for c in COMMANDS}
    assert {"hil simulate", "hil demo", "hil report", "hil bench", "hil serve", "hil cmd"} <= firsts
    assert any("--compare" in c and c.startswith("hil simulate") for c in COMMANDS)
    assert any("--compare" in c and c.startswith("hil report") for c in COMMANDS)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_parses(command: str) -> None:
    parser, args = parser_of(shlex.split(command)[1:])
    try:
        parser.parse_args(args)
    except SystemExit as stop:
        pytest.fail(f"{command!r} does not parse (exit {stop.code})")


def blocks(text: str) -> list[tuple[int, str, str]]:
    """The page's fenced code blocks: (offset of the opening fence, language, content)."""
    found, offset, opened = [], 0, None
    for line in text.splitlines(keepends=True):
        if line.startswith("```"):
            if opened is None:
                opened = (offset, line[3:].strip(), offset + len(line))
            else:
                found.append((opened[0], opened[1], text[opened[2] : offset]))
                opened = None
        offset += len(line)
    return found


def block_after(marker: str, language: str) -> str:
    """The first ``language`` code block that opens after ``marker`` on the page."""
    start = TEXT.index(marker)
    return next(content for at, lang, content in blocks(TEXT) if at > start and lang == language)


def test_the_pages_law_simulates_to_the_pages_numbers(tmp_path, capsys):
    lab = tmp_path / "lab"
    lab.mkdir()
    (lab / "my_law.py").write_text(block_after("write `my_law.py`", "python"))
    (lab / "my-law.toml").write_text(block_after("the controller file `my-law.toml`", "toml"))
    assert simulate_main(["--robot", "cicese", "--controller", str(lab / "my-law.toml")]) == 0
    row = [line for line in capsys.readouterr().out.splitlines() if line.startswith("pd-g ")]
    printed = [
        line
        for line in block_after("hil simulate --robot cicese --controller lab/my-law.toml", "").splitlines()
        if line.startswith("pd-g ")
    ]
    assert len(row) == 1 and len(printed) == 1
    # every figure but the machine's (law µs, wall s)
    assert row[0].split()[:-2] == printed[0].split()[:-2]
