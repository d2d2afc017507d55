"""Every ``hil …`` command line of ``docs/bring-up.md`` parses with the real command-line
parser: the subcommand exists, and its parser (and the action's, for ``hil drives``) takes the
arguments without an error. Lines of shell code blocks and inline code spans alike."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest
from doc_pages import commands, parser_of

PAGE = Path(__file__).resolve().parents[2] / "docs" / "bring-up.md"


COMMANDS = commands(PAGE.read_text())


def test_the_page_has_the_commands_of_each_step() -> None:
    firsts = {" ".join(shlex.split(c)[:3]) for c in COMMANDS}
    assert {"hil drives scan", "hil run --rig", "hil emulate --rig"} <= firsts
    assert any("--watch" in c for c in COMMANDS) and any("--realtime" in c for c in COMMANDS)
    assert len(COMMANDS) >= 8


@pytest.mark.parametrize("command", COMMANDS)
def test_every_command_parses(command: str) -> None:
    parser, args = parser_of(shlex.split(command)[1:])
    try:
        parser.parse_args(args)
    except SystemExit as stop:  # argparse refused it (and printed why)
        pytest.fail(f"{command!r} does not parse (exit {stop.code})")


def test_a_wrong_command_would_be_caught() -> None:
    parser, args = parser_of(["drives", "scan", "--watch", "-1"])
    with pytest.raises(SystemExit):
        parser.parse_args(args)
