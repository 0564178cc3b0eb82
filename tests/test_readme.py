"""The README: the two commands first, its Python snippet runs as written, its commands exist,
its links resolve, and it stays a front page (about 150 lines; the guide is in ``docs/``)."""

from __future__ import annotations

import re
from pathlib import Path

from test_docs import cli_commands, python_blocks, run_block

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TEXT = README.read_text()
#: The issue asks for about 150 lines; beyond this the README is turning into the guide again.
MAX_LINES = 170


def test_readme_starts_with_the_two_commands():
    head = TEXT.split("## ")[0]
    assert re.search(r"^make demo", head, flags=re.M) and re.search(r"^make test", head, flags=re.M)


def test_readme_is_a_front_page():
    assert len(TEXT.splitlines()) <= MAX_LINES


def test_readme_snippet_runs(tmp_path, monkeypatch):
    (block,) = python_blocks(TEXT)
    monkeypatch.chdir(tmp_path)  # the snippet writes calibrated.urdf in the working folder
    namespace = run_block(block, README)
    assert (tmp_path / "calibrated.urdf").is_file()
    # the snippet's own claims: 60 identifiable parameters, a calibration at the noise floor
    assert namespace["minimal"].n == 60
    assert namespace["result"].rms_position < 3e-5  # 10 um noise per axis: rms about 1e-5
    assert namespace["fk"].closure_residual < 1e-10  # the solver's tolerance is 1e-12


def test_readme_cli_commands_are_subcommands_of_prru_pin():
    used = set(re.findall(r"^prru-pin (\w[\w-]*)", TEXT, flags=re.M))
    assert used and used <= cli_commands(), used - cli_commands()


def test_readme_links_resolve():
    targets = re.findall(r"\]\(([^)#:]+)\)", TEXT)  # relative links (no URL scheme)
    assert targets
    missing = [t for t in targets if not (ROOT / t).exists()]
    assert missing == []
