"""What the docs-page tests share: the ``hil …`` command lines of a Markdown page, and the real
parser that takes each (so a page's commands are checked against the CLI as it is)."""

from __future__ import annotations

import argparse
import importlib
import re
import shlex

from hil.cli import SUBCOMMANDS


def commands(text: str) -> list[str]:
    """The ``hil …`` lines of the page's code blocks and code spans, comments (and a leading
    ``sudo``) stripped; prose or output with an odd quote is no command."""
    found = []
    in_block = False
    for line in text.splitlines():
        if line.startswith("```"):
            in_block = not in_block
            continue
        for candidate in [line] if in_block else re.findall(r"`([^`]+)`", line):
            try:
                words = shlex.split(candidate, comments=True)
            except ValueError:
                continue
            if words[:1] == ["sudo"]:
                words = words[1:]
            if len(words) >= 2 and words[0] == "hil" and words[1] in SUBCOMMANDS:
                found.append(shlex.join(words))
    return found


def parser_of(words: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The parser that takes ``words`` (after ``hil``) and the arguments left for it."""
    module = importlib.import_module(SUBCOMMANDS[words[0]][0])
    rest = words[1:]
    if hasattr(module, "action_parser"):  # a group: hil drives ACTION
        assert rest and rest[0] in module.ACTIONS, f"no action {rest[:1]} of hil {words[0]}"
        return module.action_parser(rest[0]), rest[1:]
    return module.build_parser(), rest
