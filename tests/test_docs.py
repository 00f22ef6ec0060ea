"""The documentation against the code it describes (issue 17 item 5).

docs/cli.md must name every command and every flag the CLI accepts (read from the typer app, not
from a list kept here), the README stays a user's guide of at most 250 lines that keeps the two
set-up commands, and every relative link of README.md and docs/*.md names a file that exists.
"""
from __future__ import annotations

import re
from pathlib import Path

import typer.main

from service.cli import app

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _commands(cmd, prefix: tuple[str, ...] = ()):
    """(command words, its option strings) for every leaf command of the typer app."""
    if hasattr(cmd, "commands"):
        for name, sub in cmd.commands.items():
            yield from _commands(sub, (*prefix, name))
        return
    opts = [o for p in cmd.params if p.param_type_name == "option" and p.name != "help"
            for o in (*p.opts, *p.secondary_opts)]
    yield prefix, opts


def _section(text: str, words: tuple[str, ...]) -> str:
    """The text of docs/cli.md's '### `stiffplan WORDS`' section (up to the next heading)."""
    head = re.escape(f"### `stiffplan {' '.join(words)}`")
    m = re.search(rf"^{head}\n(.*?)(?=^#|\Z)", text, re.M | re.S)
    assert m, f"docs/cli.md has no section for `stiffplan {' '.join(words)}`"
    return m.group(1)


def test_cli_md_lists_every_command_and_flag():
    text = (DOCS / "cli.md").read_text()
    leaves = list(_commands(typer.main.get_command(app)))
    assert len(leaves) >= 9  # plan, stiffness, check-robot, simulate, axis, serve, submit, cache x3
    missing = [f"{' '.join(words)} {opt}" for words, opts in leaves
               for opt in opts if f"`{opt}`" not in _section(text, words)]
    assert not missing, f"flags missing from docs/cli.md: {missing}"


def test_cli_md_names_no_flag_the_cli_lacks():
    text = (DOCS / "cli.md").read_text()
    for words, opts in _commands(typer.main.get_command(app)):
        documented = set(re.findall(r"`(--[a-z0-9-]+)`", _section(text, words)))
        assert documented <= set(opts), (words, documented - set(opts))


def test_readme_is_a_short_guide_with_the_two_setup_commands():
    text = (ROOT / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    assert "make demo" in text and "make test" in text and ".ci/test-deps" in text
    make = (ROOT / "Makefile").read_text()
    demo = re.search(r"^demo:.*\n\t\$\(BIN\)/(stiffplan .*)$", make, re.M)
    assert demo and f"`{demo.group(1)}`" in text  # the README says what make demo runs


def test_relative_links_name_existing_files():
    for page in [ROOT / "README.md", ROOT / "DESIGN.md", *DOCS.glob("*.md")]:
        for target in re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text()):
            assert (page.parent / target).exists(), f"{page.name}: link to missing {target}"
