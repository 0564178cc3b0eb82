"""The README's Python snippets run as written, and its commands exist."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"
BLOCKS = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_readme_has_a_python_snippet():
    assert BLOCKS, "README.md lost its usage snippet"


@pytest.mark.parametrize("code", BLOCKS, ids=[f"block{i}" for i in range(len(BLOCKS))])
def test_readme_snippet_runs(code, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the snippet writes calibrated.urdf in the working folder
    namespace: dict = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert (tmp_path / "calibrated.urdf").is_file()
    # the snippet's own claims: 60 identifiable parameters, a calibration at the noise floor
    assert namespace["minimal"].n == 60
    assert namespace["result"].rms_position < 3e-5  # 10 um noise per axis: rms about 1e-5


def test_readme_starts_with_the_two_commands():
    head = README.read_text().split("## Usage")[0]
    assert re.search(r"^make demo", head, flags=re.M) and re.search(r"^make test", head, flags=re.M)


def test_readme_cli_commands_are_subcommands_of_prru_pin():
    from prru_pin.cli import _parser

    sub = next(a for a in _parser()._actions if a.dest == "command")
    used = set(re.findall(r"^prru-pin (\w[\w-]*)", README.read_text(), flags=re.M))
    assert used and used <= set(sub.choices), used - set(sub.choices)
