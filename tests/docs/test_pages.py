"""README.md and every page under docs/: each relative link leads to a file (and its ``#anchor`` to
a heading of that file, by GitHub's slug rules), and each ``hil …`` command line stands with the
real command-line parser (examples parse as written; synopses name only options that exist, see
``tests/doc_pages.py``). The README stays a front page: at most 250 lines, a runnable example of
every subcommand, and the test command ``.ci/run`` runs."""

from __future__ import annotations

import shlex

import pytest
from doc_pages import (
    ROOT,
    anchors,
    broken_links,
    command_lines,
    command_problem,
    is_mention,
    is_synopsis,
    pages,
    scratch_tree,
    slug,
)

from hil.cli import SUBCOMMANDS

PAGES = pages()
README = ROOT / "README.md"
COMMANDS = sorted({(page.relative_to(ROOT).as_posix(), c) for page in PAGES for c in command_lines(page.read_text())})


def test_the_pages_are_the_readers_questions() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in PAGES}
    assert {
        "README.md",
        "docs/drives.md",
        "docs/zenoh.md",
        "docs/safety.md",
        "docs/deployment.md",
        "docs/papers.md",
        "docs/benchmarks.md",
        "docs/architecture.md",
        "docs/laws.md",
        "docs/batch.md",
        "docs/tuning.md",
    } <= names


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page) -> None:
    assert broken_links(page) == []


@pytest.fixture(scope="module")
def scratch(tmp_path_factory):
    directory = tmp_path_factory.mktemp("pages")
    scratch_tree(directory, [c for _, c in COMMANDS])
    return directory


@pytest.mark.parametrize("page, command", COMMANDS)
def test_every_command_line_stands_with_the_parser(page: str, command: str, scratch, monkeypatch) -> None:
    monkeypatch.chdir(scratch)
    problem = command_problem(command)
    assert problem is None, f"{page}: {problem}"


def test_the_readme_is_a_front_page() -> None:
    assert len(README.read_text().splitlines()) <= 250


def test_the_readme_runs_an_example_of_every_subcommand() -> None:
    examples = [shlex.split(c)[1:] for c in command_lines(README.read_text())]
    runnable = {words[0] for words in examples if not (is_synopsis(words) or is_mention(words))}
    assert runnable == set(SUBCOMMANDS)


def test_the_readme_gives_the_test_command_ci_runs() -> None:
    ci_command = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    quiet_install = ci_command.replace("pip install -q ", "pip install ")  # CI keeps pip quiet, no more
    assert f"```bash\n{quiet_install}\n```" in README.read_text()


def test_issue_tags_are_gone_from_headings() -> None:
    for page in PAGES:
        headings = [line for line in page.read_text().splitlines() if line.startswith("#")]
        assert not [h for h in headings if "(issue [" in h or "issues [" in h], page


# -- the checks can fail ----------------------------------------------------------------


def test_slugs_follow_githubs_rules() -> None:
    assert (
        slug("Over the bus — `hil bench lockstep`, `hil bus-load`") == "over-the-bus--hil-bench-lockstep-hil-bus-load"
    )
    assert (
        slug("An authenticated bench (TLS, passwords, access control)")
        == "an-authenticated-bench-tls-passwords-access-control"
    )
    assert (
        slug("Frames (`drivers/hil_drive.dbc`, the one source of truth)")
        == "frames-drivershil_drivedbc-the-one-source-of-truth"
    )
    assert anchors("# A\n## A\n```\n# not a heading\n```\n") == {"a", "a-1"}


def test_a_broken_link_would_be_caught(tmp_path) -> None:
    (tmp_path / "other.md").write_text("# Some heading\n")
    page = tmp_path / "page.md"
    text = (
        "# Here\n[fine](other.md#some-heading) [fine](#here) [web](https://example.org/x)\n"
        "[gone](missing.md) [no anchor](other.md#nothing-like-it) [no local](#nowhere)\n"
        "`[in code](missing.md)` is no link\n"
    )
    assert len(broken_links(page, text)) == 3


@pytest.mark.parametrize(
    "command",
    [
        "hil run --rig scara --no-such-option",  # an example its parser refuses
        "hil run --duration -3",  # a value out of range
        "hil smulate --robot scara",  # a subcommand that does not exist
        "hil run [--rig NAME] [--no-such-option]",  # a synopsis naming an option that does not exist
        "hil serve [--realtime|--lockstpe]",  # … one of its alternatives
        "hil drives scna --rig scara",  # a hil drives action that does not exist
        "hil faults run [N|NAME …] [--lits]",  # an option of a sub-parser
    ],
)
def test_a_wrong_command_would_be_caught(command: str) -> None:
    assert command_problem(command) is not None


@pytest.mark.parametrize(
    "command",
    [
        "hil run --rig scara --duration 2",
        "hil serve [--realtime|--lockstep] [--[no-]lock-memory]",
        "hil faults run [N|NAME …] [--list] [--json]",
        "hil drives scan --rig scara --watch 5",
    ],
)
def test_a_right_command_passes(command: str) -> None:
    assert command_problem(command) is None


def test_command_lines_of_a_page() -> None:
    text = (
        "```sh\nsudo hil emulate --rig scara &   # background\nhil fault-proxy --controller-side a:b \\\n"
        "    --drive-side c:d\nhil cmd: an error line\n```\nsee `hil report runs/x.mcap | head` and `hil.laws`\n"
    )
    assert command_lines(text) == [
        "hil emulate --rig scara",
        "hil fault-proxy --controller-side a:b --drive-side c:d",
        "hil report runs/x.mcap",
    ]
