"""The console entry point's BLAS threads: one per process unless asked, set before numpy loads."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from prru_pin._entry import THREAD_VARIABLES, limit_blas_threads, threads_option


@pytest.mark.parametrize(
    ("argv", "threads"),
    [
        (["info"], None),
        (["--threads", "4", "info"], 4),
        (["--debug", "--threads=2", "fk", "0"], 2),
        (["info", "--threads", "4"], None),  # after the command: not the global option
        (["--threads", "0", "info"], None),  # refused by the parser, not set here
        (["--threads", "many", "info"], None),
        (["--threads"], None),
    ],
    ids=["absent", "given", "equals-after-debug", "after-command", "zero", "word", "no-value"],
)
def test_threads_option(argv, threads):
    assert threads_option(argv) == threads


@pytest.mark.parametrize(
    ("argv", "before", "after"),
    [
        ([], {}, ["1", "1", "1"]),
        (["--threads", "3"], {}, ["3", "3", "3"]),
        ([], {"OMP_NUM_THREADS": "2"}, [None, "2", None]),
        (["--threads", "4"], {"MKL_NUM_THREADS": "2"}, ["4", "4", "4"]),
        ([], {"OPENBLAS_NUM_THREADS": ""}, ["1", "1", "1"]),  # empty: not a setting
    ],
    ids=["default-one", "asked", "user-omp-kept", "option-over-user", "empty-is-unset"],
)
def test_limit_blas_threads(argv, before, after):
    environ = dict(before)
    limit_blas_threads([*argv, "info"], environ)
    assert [environ.get(name) for name in THREAD_VARIABLES] == after


# The child records the thread variables at the moment numpy is first imported (a meta path
# finder sees the import before numpy's BLAS loads), then runs the entry point.
_PROBE = """
import contextlib, io, os, sys
THREADS = {names!r}
class Probe:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy" and "numpy" not in seen:
            seen["numpy"] = [os.environ.get(v) for v in THREADS]
        return None
seen = {{}}
sys.meta_path.insert(0, Probe())
from prru_pin._entry import main
with contextlib.redirect_stdout(io.StringIO()):
    code = main(sys.argv[1:])
print(code, seen.get("numpy"))
"""


@pytest.mark.slow
@pytest.mark.parametrize(
    ("argv", "user", "seen"),
    [
        (["--version"], {}, "['1', '1', '1']"),
        (["--threads", "3", "--version"], {}, "['3', '3', '3']"),
        (["--version"], {"OMP_NUM_THREADS": "2"}, "[None, '2', None]"),
    ],
    ids=["one-per-process", "threads-option", "user-setting-respected"],
)
def test_the_threads_are_set_before_numpy_is_imported(argv, user, seen):
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARIABLES}
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE.format(names=THREAD_VARIABLES), *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**env, **user},
        check=True,
    )
    assert proc.stdout.splitlines()[-1] == f"0 {seen}", proc.stdout + proc.stderr
