"""The commands the README and the docs show are commands flexarm has: every ``flexarm …`` line of their fenced
blocks names an existing command, options that command takes, and example files that exist."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import typer

from flexarm.cli import app

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _split(text: str) -> list[str]:
    try:
        return shlex.split(text)
    except ValueError:  # an unbalanced quote in prose
        return text.split()


def _commands(page: Path) -> list[tuple[int, list[str]]]:
    """(line number, argv) of every ``flexarm`` command of the page: in fenced and indented blocks (continuations
    joined) and in inline code spans."""
    out, fenced, buf, start = [], False, "", 0
    for n, line in enumerate(page.read_text().splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced and not buf and not line.startswith("    "):
            for span in re.findall(r"`(flexarm [^`]+)`", line):
                out.append((n, _split(span)[1:]))
            continue
        text = line.split("  #")[0].split(" # ")[0].strip()
        if buf:
            buf += " " + text
        elif text.startswith("flexarm ") or text == "flexarm":
            buf, start = text, n
        else:
            continue
        if buf.endswith("\\"):
            buf = buf[:-1]
            continue
        out.append((start, _split(buf)[1:]))
        buf = ""
    return out


CASES = [(p, n, argv) for p in PAGES for n, argv in _commands(p)]


def test_the_pages_show_commands():
    assert len(CASES) > 60 and {p.name for p, _, _ in CASES} >= {"README.md", "control.md", "sweeps.md"}


@pytest.mark.parametrize("page, line, argv", CASES, ids=[f"{p.name}:{n}" for p, n, _ in CASES])
def test_a_documented_command_exists_with_its_options_and_files(page, line, argv):
    group = typer.main.get_command(app)
    if not argv or argv[0].startswith("-"):  # flexarm --help, --version
        assert all(a in ("--help", "--version") for a in argv), argv
        return
    cmd = group.commands.get(argv[0])
    assert cmd is not None, f"{page.name}:{line}: no command {argv[0]!r}"
    options = {o for p in cmd.params for o in (*p.opts, *p.secondary_opts) if o.startswith("-")} | {"--help"}
    for a in argv[1:]:
        a = a.strip("[]")
        if a.startswith("-") and not re.fullmatch(r"-\d.*", a):
            name = a.split("=", 1)[0]
            assert name in options, f"{page.name}:{line}: `flexarm {argv[0]}` has no option {name}"
        elif a.startswith("examples/"):
            assert (ROOT / a).exists(), f"{page.name}:{line}: {a} does not exist"


def test_the_check_catches_a_wrong_option_and_a_missing_example(tmp_path):
    page = tmp_path / "page.md"
    page.write_text("Run `flexarm simulate examples/nope.toml --quiet` or\n\n```\nflexarm sweep a.toml \\\n"
                    "    --varry x=1:2:3\n```\n")
    (n1, a1), (n2, a2) = _commands(page)
    assert (n1, a1) == (1, ["simulate", "examples/nope.toml", "--quiet"]) and a2 == ["sweep", "a.toml", "--varry",
                                                                                      "x=1:2:3"]
    with pytest.raises(AssertionError, match="examples/nope.toml does not exist"):
        test_a_documented_command_exists_with_its_options_and_files(page, n1, a1)
    with pytest.raises(AssertionError, match="has no option --varry"):
        test_a_documented_command_exists_with_its_options_and_files(page, n2, a2)
