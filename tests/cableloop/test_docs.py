"""The user documentation against the product: the README's size and commands, every
command's --help, the generated reference pages, no development history in the tree."""

from __future__ import annotations

import re
import shlex
import subprocess

import pytest

from cableloop.app import docs
from cableloop.cli import COMMANDS, build_parser, main
from tests.conftest import ROOT

README = (ROOT / "README.md").read_text()


def _readme_commands() -> list[list[str]]:
    out = []
    for block in re.findall(r"```sh\n(.*?)```", README, re.S):
        for line in block.splitlines():
            line = line.split("  #")[0].strip()
            if line.startswith("cableloop "):
                out.append(shlex.split(line)[1:])
    return out


def test_readme_is_user_documentation_sized():
    assert len(README.encode()) <= 12 * 1024
    assert "…" not in README and "../shared" not in README


def test_readme_links_exist():
    for target in re.findall(r"\]\(([^)#]+)\)", README):
        if not target.startswith("http"):
            assert (ROOT / target).exists(), target


@pytest.mark.parametrize("argv", _readme_commands(), ids=lambda a: " ".join(a)[:60])
def test_every_readme_command_is_a_valid_invocation(argv):
    """Each example parses with the real parser (options exist, required ones are given)."""
    try:
        build_parser().parse_args(argv)
    except SystemExit as e:  # --version exits 0 after printing
        assert e.code == 0 and argv == ["--version"]


def test_readme_examples_cover_every_command():
    used = {a[0] for a in _readme_commands() if a and not a[0].startswith("-")}
    assert used == {c.name for c in COMMANDS}


def _subcommands() -> list[list[str]]:
    out = [[c.name] for c in COMMANDS]
    out += [["analyze", a] for a in ("limits", "modes", "report")]
    out += [["can", a] for a in ("busload", "monitor", "decode", "replay", "gen-c")]
    return out


@pytest.mark.parametrize("argv", _subcommands(), ids=" ".join)
def test_every_command_has_help_and_json(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    text = capsys.readouterr().out
    assert e.value.code == 0 and "usage: cableloop" in text
    if argv not in (["analyze"], ["can"]):
        assert "--json" in text


def test_version(capsys):
    from cableloop import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"cableloop {__version__}"


def test_readme_refusal_example_is_exit_3_with_one_json_object(capsys):
    import json

    assert main(["hil", str(ROOT / "configs/planar.toml"), "--omega", "30", "--dry-run", "--json"]) == 3
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out["ok"] is False and out["exit_code"] == 3 and out["omega_max"] < 30 and "omega_max" in out["error"]


def test_generated_reference_pages_are_current():
    assert docs.main(["--root", str(ROOT), "--check"]) == 0


def test_generated_pages_follow_their_source(monkeypatch):
    """Change the source, and the page it generates changes (one source, not a copy)."""
    from cableloop.mechanism import closed_forms

    monkeypatch.setitem(closed_forms.VERDICTS, "planar centre omega_max", "TESTWORD")
    assert "TESTWORD" in docs.paper_findings()
    assert "enable_timeout" in docs.config_reference() and "`2`" in docs.config_reference()


def test_no_development_history_in_the_tree():
    r = subprocess.run(["git", "grep", "-n", "-i", "-E", r"session [0-9]|session-[0-9]|sessions [0-9]"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.stdout == "", r.stdout
