"""What the docs-page tests share: the pages, their relative links and headings (GitHub's anchor
slugs), the ``hil …`` command lines of a Markdown page, and the real parser that takes each (so a
page's commands are checked against the CLI as it is).

A command line on a page is either an *example*, which must parse with the real parser as
written, or a *synopsis* (``hil cmd VERB [KEY=VALUE …]``: brackets, ``A|B`` alternatives, ``…``
or an upper-case placeholder such as ``NAME``, ``S`` or ``OUT.mcap``), of which only the
subcommand and every ``--option`` it names must exist in the parser."""

from __future__ import annotations

import argparse
import importlib
import re
import shlex
import unicodedata
from pathlib import Path

from hil.cli import SUBCOMMANDS

ROOT = Path(__file__).resolve().parents[1]

#: Shell words after which a line is no longer the ``hil`` command (a pipe, a redirection, a
#: background job, a second command).
SHELL_OPERATORS = frozenset(("|", "||", "&", "&&", ";", ">", ">>", "<", "2>", "2>&1"))

#: A placeholder word of a synopsis: upper case (``NAME``, ``S``, ``KIND:key=value``, ``B.mcap``).
PLACEHOLDER = re.compile(r"(--[\w-]+=)?[A-Z][A-Z0-9_]*([.:,=/+].*)?")

#: A Markdown inline link ``[text](target)`` (images too); the target ends at a space or ``)``.
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def pages() -> list[Path]:
    """README.md and every Markdown page under docs/."""
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def prose(text: str) -> str:
    """The page without its fenced code blocks and inline code spans (where links are not links)."""
    kept, in_block = [], False
    for line in text.splitlines():
        if line.startswith("```"):
            in_block = not in_block
            continue
        if not in_block:
            kept.append(re.sub(r"`[^`]*`", "", line))
    return "\n".join(kept)


def slug(heading: str) -> str:
    """GitHub's anchor of a heading (github-slugger): the rendered text lower-cased, every
    character but letters, digits, marks, ``-``, ``_`` and spaces dropped, spaces made ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link renders as its text
    text = text.replace("`", "").strip().lower()
    kept = [ch for ch in text if ch in "-_ " or unicodedata.category(ch)[0] in "LNM"]
    return "".join(kept).replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every heading's anchor on the page; a repeated slug gets ``-1``, ``-2`` … as on GitHub."""
    found: set[str] = set()
    seen: dict[str, int] = {}
    in_block = False
    for line in text.splitlines():
        if line.startswith("```"):
            in_block = not in_block
            continue
        match = None if in_block else re.match(r"#{1,6} +(.*?) *#* *$", line)
        if match:
            base = slug(match.group(1))
            n = seen.get(base, 0)
            seen[base] = n + 1
            found.add(base if n == 0 else f"{base}-{n}")
    return found


def broken_links(page: Path, text: str | None = None) -> list[str]:
    """The relative links of ``page`` (its ``text``, read from the file unless given) that lead
    nowhere: a file or directory that does not exist, or an ``#anchor`` no heading of that file has."""
    text = page.read_text(encoding="utf-8") if text is None else text
    problems = []
    for target in LINK.findall(prose(text)):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: — not ours to check
            continue
        path_part, _, anchor = target.partition("#")
        if not path_part:  # an anchor of this page
            if anchor not in anchors(text):
                problems.append(f"{page.name}: {target}: no heading #{anchor} on this page")
            continue
        dest = (page.parent / path_part).resolve()
        if not dest.exists():
            problems.append(f"{page.name}: {target}: no such file")
        elif anchor and (dest.is_dir() or anchor not in anchors(dest.read_text(encoding="utf-8"))):
            problems.append(f"{page.name}: {target}: no heading #{anchor} in {dest.name}")
    return problems


#: Code blocks whose lines are shell: a block in another language (```text for a picture or a
#: program's output, ```toml, ```python) holds no command line.
SHELL_BLOCKS = frozenset(("", "bash", "sh", "shell", "console"))


def _logical_lines(text: str) -> list[tuple[bool, str]]:
    """(in a code block, line) of the page's prose and shell blocks, a code block's
    ``\\``-continued lines joined."""
    out: list[tuple[bool, str]] = []
    in_block, skip, pending = False, False, ""
    for line in text.splitlines():
        if line.startswith("```"):
            in_block, pending = not in_block, ""
            skip = in_block and line[3:].strip() not in SHELL_BLOCKS
            continue
        if skip:
            continue
        if in_block and line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        out.append((in_block, pending + line))
        pending = ""
    return out


def command_lines(text: str) -> list[str]:
    """Every ``hil WORD …`` line of the page's code blocks and code spans (known subcommand or
    not), comments, a leading ``sudo`` and anything after a shell operator stripped; prose or
    output with an odd quote, or a second word with a colon (``hil cmd: …``), is no command."""
    found = []
    for in_block, line in _logical_lines(text):
        for candidate in [line] if in_block else re.findall(r"`([^`]+)`", line):
            try:
                words = shlex.split(candidate, comments=True)
            except ValueError:
                continue
            if words[:1] == ["sudo"]:
                words = words[1:]
            for i, word in enumerate(words):
                if word in SHELL_OPERATORS:
                    words = words[:i]
                    break
            if len(words) >= 2 and words[0] == "hil" and re.fullmatch(r"[a-z][a-z-]*", words[1]):
                found.append(shlex.join(words))
    return found


def commands(text: str) -> list[str]:
    """The ``hil …`` lines of the page whose subcommand exists (see :func:`command_lines`)."""
    return [c for c in command_lines(text) if shlex.split(c)[1] in SUBCOMMANDS]


def parser_of(words: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The parser that takes ``words`` (after ``hil``) and the arguments left for it."""
    module = importlib.import_module(SUBCOMMANDS[words[0]][0])
    rest = words[1:]
    if hasattr(module, "action_parser"):  # a group: hil drives ACTION
        assert rest and rest[0] in module.ACTIONS, f"no action {rest[:1]} of hil {words[0]}"
        return module.action_parser(rest[0]), rest[1:]
    return module.build_parser(), rest


def is_synopsis(words: list[str]) -> bool:
    """Whether the words (after ``hil``) are a synopsis rather than a runnable example: brackets,
    alternatives, an ellipsis, a shell glob or a placeholder anywhere."""
    return any(set(w) & set("[]|…*") or "..." in w or PLACEHOLDER.fullmatch(w) for w in words[1:])


def is_mention(words: list[str]) -> bool:
    """Whether the words (after ``hil``) only name a subcommand (and a ``hil drives`` action) and
    options, as prose does (``hil emulate --fault``), with no value to run them with."""
    module = importlib.import_module(SUBCOMMANDS[words[0]][0]) if words[0] in SUBCOMMANDS else None
    rest = words[2:] if module is not None and hasattr(module, "action_parser") else words[1:]
    return all(w.startswith("--") for w in rest)


def scratch_tree(scratch: Path, commands: list[str]) -> None:
    """A working directory for parsing the pages' examples: the repository's top-level entries
    linked into ``scratch``, and the directories the pages' own earlier steps make (``runs/``,
    ``bench/``: the parent of every relative path an example names that is not there)."""
    for entry in ROOT.iterdir():
        if not (scratch / entry.name).exists():
            (scratch / entry.name).symlink_to(entry)
    for command in commands:
        for word in shlex.split(command)[2:]:
            value = word.split("=", 1)[-1]
            if "/" in value and not value.startswith(("/", "-")) and ":" not in value:
                parent = (scratch / value).parent
                if not parent.exists():
                    parent.mkdir(parents=True)


def _options(parser: argparse.ArgumentParser, words: list[str]) -> set[str]:
    """The option strings ``parser`` takes, and those of the sub-parser ``words`` choose (``hil
    faults run``)."""
    found: set[str] = set()
    for action in parser._actions:
        found.update(action.option_strings)
        if isinstance(action, argparse._SubParsersAction):
            for word in words:
                if word in action.choices:
                    found |= _options(action.choices[word], words)
    return found


def named_options(words: list[str]) -> list[str]:
    """The ``--options`` a synopsis names: ``[--a\\|--b]`` is both, ``--[no-]x`` is ``--x`` and
    ``--no-x``, ``--x=V`` is ``--x``."""
    found = []
    for word in words:
        word = re.sub(r"--\[no-\]([\w-]+)", r"--\1|--no-\1", word)
        for piece in re.split(r"[|\[\]()]", word):
            piece = piece.split("=")[0]
            if re.fullmatch(r"--[a-z][\w-]*", piece):
                found.append(piece)
    return found


def command_problem(command: str) -> str | None:
    """Why the page's ``command`` does not stand with the real CLI, or None: an unknown
    subcommand (or ``hil drives`` action); an example its parser refuses; a synopsis naming an
    option its parser does not have."""
    words = shlex.split(command)[1:]
    if words[0] not in SUBCOMMANDS:
        return f"{command!r}: no subcommand {words[0]!r}"
    if is_synopsis(words) or is_mention(words):
        module = importlib.import_module(SUBCOMMANDS[words[0]][0])
        if hasattr(module, "action_parser") and len(words) > 1 and not PLACEHOLDER.fullmatch(words[1]):
            if words[1] not in module.ACTIONS:
                return f"{command!r}: no action {words[1]!r} of hil {words[0]}"
            known = _options(module.action_parser(words[1]), words)
        elif hasattr(module, "action_parser"):
            return None  # hil drives ACTION: the actions have their own lines
        else:
            known = _options(module.build_parser(), words)
        unknown = [o for o in named_options(words) if o not in known]
        return f"{command!r}: hil {words[0]} has no option {', '.join(unknown)}" if unknown else None
    try:
        parser, args = parser_of(words)
    except AssertionError as error:
        return f"{command!r}: {error}"
    try:
        parser.parse_args(args)
    except SystemExit as stop:  # argparse refused it (and printed why on stderr)
        return f"{command!r} does not parse (exit {stop.code})"
    return None
