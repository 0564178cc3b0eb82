"""The one boundary every failure ends at (``prru_pin._boundary``, ``prru_pin._entry``).

In-process: the exit code and the one line of each kind of failure, ``--debug``, the deferral of
signals around the renames, the handlers a library caller gets for ``write_outputs``, and the lazy
package ``__init__``. In subprocesses (real signals, a real interpreter start-up): importing the
entry point imports no numpy, its handlers precede the CLI's imports, and SIGINT / SIGTERM sent
at seeded random moments of a ``prru-pin calibrate`` run end it with one line and exit 130 / 143,
leaving either no output or exactly the complete outputs, never a temporary file.
"""

from __future__ import annotations

import ast
import importlib
import json
import os
import re
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

import prru_pin
import prru_pin.cli as cli
import prru_pin.outputs as outputs
from prru_pin import _boundary as boundary
from prru_pin import calibration as cal
from prru_pin._boundary import Terminated
from prru_pin.formats.measurements import write_measurements

# the console script pip writes for `prru-pin = "prru_pin._entry:main"`, spelled out
ENTRY = "import sys; from prru_pin._entry import main; sys.exit(main())"
INTERNAL = "prru-pin: internal error (a bug, please report it): "
RERUN = "; rerun with --debug for the traceback"
#: The SigCgt bit of SIGTERM in /proc/PID/status: set once the entry point's handler is in place
#: (the interpreter catches SIGINT from its start, SIGTERM only when a handler is installed).
SIGTERM_CAUGHT = 1 << (signal.SIGTERM - 1)
#: Longest wait for a child's handlers [s]: the interpreter's start-up takes ~0.1 s.
READY_TIMEOUT = 30.0


def _line(pattern: str) -> str:
    return re.escape(pattern).replace("<>", ".*")


def _raises(exc: BaseException) -> Callable[[], int]:
    def body() -> int:
        raise exc

    return body


class _UnprintableError(Exception):
    def __str__(self) -> str:
        raise RuntimeError("no text")


GUARDED = [
    pytest.param(lambda: 3, 3, None, id="the-body's-code"),
    pytest.param(
        _raises(RuntimeError("state lost\n  second line")),
        70,
        _line(f"{INTERNAL}RuntimeError: state lost; second line{RERUN}"),
        id="runtime-error",
    ),
    pytest.param(
        _raises(np.linalg.LinAlgError("Singular matrix")),
        70,
        _line(f"{INTERNAL}numpy.linalg.LinAlgError: Singular matrix{RERUN}"),
        id="third-party-type-qualified",
    ),
    pytest.param(
        _raises(KeyError("limb9")), 70, _line(f"{INTERNAL}KeyError: 'limb9'{RERUN}"), id="key-error"
    ),
    pytest.param(
        _raises(RuntimeError()), 70, _line(f"{INTERNAL}RuntimeError{RERUN}"), id="no-text"
    ),
    pytest.param(
        _raises(RuntimeError("x" * 2000)),
        70,
        _line(f"{INTERNAL}RuntimeError: {'x' * 497}...{RERUN}"),
        id="long-message-cut",
    ),
    pytest.param(
        _raises(_UnprintableError()),
        70,
        _line(f"{INTERNAL}<>._UnprintableError: (its message cannot be printed){RERUN}"),
        id="unprintable-message",
    ),
    pytest.param(
        lambda: int(np.empty((10**8, 10**6)).size),  # 728 TiB: refused, never allocated
        71,
        _line("prru-pin: error: out of memory (Unable to allocate ")
        + r"\d.* TiB"
        + _line(
            " for an array with shape (100000000, 1000000) and data type float64); the run needs "
            "more memory than this machine gives it: fewer rows, a smaller model, or a machine "
            "with more memory"
        ),
        id="numpy-out-of-memory",
    ),
    pytest.param(
        _raises(MemoryError()),
        71,
        _line("prru-pin: error: out of memory (MemoryError); the run needs more memory than <>"),
        id="bare-memory-error",
    ),
    pytest.param(_raises(KeyboardInterrupt()), 130, _line("prru-pin: interrupted"), id="sigint"),
    pytest.param(_raises(Terminated()), 143, _line("prru-pin: terminated"), id="sigterm"),
]


@pytest.mark.parametrize(("body", "code", "line"), GUARDED)
def test_every_failure_ends_in_one_line_and_its_code(capsys, body, code, line):
    assert boundary.run_guarded(body) == code
    captured = capsys.readouterr()
    assert captured.out == ""
    if line is None:
        assert captured.err == ""
    else:
        lines = captured.err.splitlines()
        assert len(lines) == 1, captured.err
        assert re.fullmatch(line, lines[0]), lines[0]


def test_system_exit_and_other_base_exceptions_pass_through():
    with pytest.raises(SystemExit):
        boundary.run_guarded(_raises(SystemExit(5)))
    with pytest.raises(GeneratorExit):  # pytest's own outcomes are BaseExceptions too
        boundary.run_guarded(_raises(GeneratorExit()))


def test_debug_prints_the_traceback_above_the_line(capsys):
    def deep() -> int:
        raise RuntimeError("boom")

    assert boundary.run_guarded(deep, debug=True) == 70
    err = capsys.readouterr().err
    assert err.startswith("Traceback (most recent call last):"), err
    assert "in deep" in err
    assert err.splitlines()[-1] == f"{INTERNAL}RuntimeError: boom; the traceback is above"


@pytest.mark.parametrize(
    ("argv", "env", "rest", "debug"),
    [
        (["--debug", "info"], None, ["info"], True),
        (["info", "--debug"], None, ["info", "--debug"], False),  # global: before the command
        (["info"], "1", ["info"], True),
        (["info"], "0", ["info"], False),
        (["info"], "", ["info"], False),
        ([], None, [], False),
    ],
    ids=["option-first", "option-after-the-command", "env-1", "env-0", "env-empty", "no-args"],
)
def test_debug_option(monkeypatch, argv, env, rest, debug):
    if env is None:
        monkeypatch.delenv(boundary.DEBUG_VARIABLE, raising=False)
    else:
        monkeypatch.setenv(boundary.DEBUG_VARIABLE, env)
    assert boundary.debug_option(argv) == (rest, debug)


def test_cli_debug_shows_the_traceback_of_an_internal_error(capsys, monkeypatch):
    def broken(args):
        raise RuntimeError("unforeseen")

    monkeypatch.delenv(boundary.DEBUG_VARIABLE, raising=False)
    monkeypatch.setattr(cli, "cmd_info", broken)
    assert cli.main(["info"]) == 70
    assert capsys.readouterr().err == f"{INTERNAL}RuntimeError: unforeseen{RERUN}\n"
    assert cli.main(["--debug", "info"]) == 70
    err = capsys.readouterr().err
    assert "Traceback" in err and "in broken" in err
    assert err.splitlines()[-1] == f"{INTERNAL}RuntimeError: unforeseen; the traceback is above"


# ---------------------------------------------------------------------------------------------
# Signals in-process: the boundary's handlers installed for one test, the previous ones restored


@pytest.fixture()
def handlers() -> Iterator[None]:
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    boundary.install_signal_handlers()
    try:
        yield
    finally:
        for signum, handler in saved.items():
            signal.signal(signum, handler)


def _spin() -> None:
    """Bytecodes and calls: Python runs a pending handler within them."""
    for _ in range(1000):
        abs(-1)


@pytest.mark.parametrize(
    ("signum", "exc"),
    [(signal.SIGINT, KeyboardInterrupt), (signal.SIGTERM, Terminated)],
    ids=["sigint", "sigterm"],
)
def test_a_signal_raises_at_once_and_is_held_in_a_deferred_block(handlers, signum, exc):
    reached = []
    with pytest.raises(exc):
        signal.raise_signal(signum)
        _spin()
        reached.append("after the signal")
    assert reached == []  # raised at once outside a deferred block
    with pytest.raises(exc):
        with boundary.signals_deferred():
            signal.raise_signal(signum)
            _spin()
            reached.append("after the signal")
    assert reached == ["after the signal"]  # held until the block ended


def test_a_second_signal_while_stopping_is_dropped(handlers):
    with pytest.raises(KeyboardInterrupt):  # not Terminated: the first signal's exception wins
        with boundary.signals_deferred():
            signal.raise_signal(signal.SIGTERM)
            _spin()
            raise KeyboardInterrupt


def test_sigterm_during_the_renames_leaves_every_output_complete(handlers, tmp_path, monkeypatch):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    real = os.replace
    calls: list[str] = []

    def replace_after_a_signal(src, dst):
        if not calls:
            signal.raise_signal(signal.SIGTERM)
            _spin()
        calls.append(os.fspath(dst))
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace_after_a_signal)
    with pytest.raises(Terminated):
        outputs.write_outputs({a: "A\n", b: "B\n"}, force=False)
    assert calls == [str(a), str(b)]  # both renames ran before the signal was raised
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]
    assert (a.read_text(), b.read_text()) == ("A\n", "B\n")


def test_sigterm_while_writing_leaves_no_temporary_file(handlers, tmp_path, monkeypatch):
    real = os.fsync
    calls = {"n": 0}

    def fsync_then_signal(fd):
        real(fd)
        calls["n"] += 1
        if calls["n"] == 2:  # the second temporary file is written and flushed
            signal.raise_signal(signal.SIGTERM)
            _spin()

    monkeypatch.setattr(os, "fsync", fsync_then_signal)
    with pytest.raises(Terminated):
        outputs.write_outputs({tmp_path / "a": "A", tmp_path / "b": "B"}, force=False)
    assert list(tmp_path.iterdir()) == []


def test_write_outputs_restores_the_callers_handlers(tmp_path, monkeypatch):
    """A library caller without handlers: the boundary's are installed for the call only, and an
    exception that no real signal raised is no reason to end the process."""
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    seen = []

    def fsync_records(fd):
        seen.append(signal.getsignal(signal.SIGTERM))
        raise Terminated()

    monkeypatch.setattr(os, "fsync", fsync_records)
    with pytest.raises(Terminated):
        outputs.write_outputs({tmp_path / "a": "A"}, force=False)
    assert list(tmp_path.iterdir()) == []
    replaced = before[signal.SIGTERM] == signal.SIG_DFL
    assert (seen[0] is not before[signal.SIGTERM]) == replaced
    assert {s: signal.getsignal(s) for s in before} == before


_LIBRARY_SIGTERM = """
import os, signal, sys
from pathlib import Path
from prru_pin.outputs import write_outputs
signal.signal(signal.SIGTERM, signal.SIG_DFL)
real = os.fsync
def fsync_then_sigterm(fd):
    real(fd)
    signal.raise_signal(signal.SIGTERM)
    for _ in range(1000):
        abs(-1)
os.fsync = fsync_then_sigterm
folder = Path(sys.argv[1])
write_outputs({folder / "a.txt": "A", folder / "b.txt": "B"}, force=False)
print("not reached")
"""


def test_a_library_caller_without_handlers_is_still_ended_by_sigterm_after_the_cleanup(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", _LIBRARY_SIGTERM, str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == -signal.SIGTERM, proc.stderr  # SIGTERM's default: killed by it
    assert (proc.stdout, proc.stderr) == ("", "")
    assert list(tmp_path.iterdir()) == []


_AFTER_THE_WORK = """
import signal, sys, time
from prru_pin import _boundary
_boundary.install_signal_handlers()
code = _boundary.run_guarded(lambda: 0, last=True)
signal.raise_signal(getattr(signal, sys.argv[1]))
time.sleep(30)
"""


@pytest.mark.parametrize(
    ("name", "code", "line"),
    [("SIGINT", 130, "prru-pin: interrupted"), ("SIGTERM", 143, "prru-pin: terminated")],
    ids=["sigint", "sigterm"],
)
def test_a_signal_after_the_work_ends_the_process_at_once(name, code, line):
    start = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-c", _AFTER_THE_WORK, name], capture_output=True, text=True, timeout=60
    )
    assert (proc.returncode, proc.stderr) == (code, line + "\n")
    assert time.monotonic() - start < 20  # not after the 30 s sleep


# ---------------------------------------------------------------------------------------------
# The lazy package


def test_importing_the_entry_point_imports_nothing_heavy():
    probe = (
        "import sys, prru_pin._entry; "
        "print(','.join(sorted(m for m in sys.modules if m.split('.')[0] in "
        "('numpy', 'pinocchio', 'scipy', 'numba', 'prru_pin'))))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=60, check=True
    )
    loaded = proc.stdout.strip().split(",")
    # the old-path finder (_aliases) and the lazy names (_lazy) are standard library only, like
    # the boundary
    expected = ["prru_pin", "prru_pin._aliases", "prru_pin._boundary", "prru_pin._entry"]
    assert loaded == [*expected, "prru_pin._lazy", "prru_pin._version"]


_HOOK = """
import signal, sys
class Probe:
    def find_spec(self, name, path=None, target=None):
        if name == "numpy" and "numpy" not in seen:
            seen["numpy"] = signal.getsignal(signal.SIGTERM) not in (signal.SIG_DFL, None)
        return None
seen = {}
sys.meta_path.insert(0, Probe())
from prru_pin._entry import main
code = main(["info", "--json"])
print(code, seen)
"""


def test_the_handlers_are_installed_before_numpy_is_imported():
    proc = subprocess.run(
        [sys.executable, "-c", _HOOK], capture_output=True, text=True, timeout=120, check=True
    )
    assert proc.stdout.splitlines()[-1] == "0 {'numpy': True}", proc.stdout[-500:]


def test_every_public_name_resolves():
    for module, names in prru_pin._EXPORTS.items():
        for name in names:
            assert getattr(prru_pin, name) is getattr(
                importlib.import_module(f"prru_pin.{module}"), name
            )
    namespace: dict[str, object] = {}
    exec("from prru_pin import *", namespace)
    assert set(prru_pin.__all__) <= set(namespace)
    assert set(prru_pin.__all__) <= set(dir(prru_pin))
    assert prru_pin.kinematics.solve_closure is prru_pin.solve_closure  # a submodule too


def test_an_unknown_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="module 'prru_pin' has no attribute 'no_such_name'"):
        prru_pin.no_such_name  # noqa: B018 (the access is the test)
    assert not hasattr(prru_pin, "__no_such_dunder__")


def _type_checking_imports() -> dict[str, list[str]]:
    tree = ast.parse(Path(prru_pin.__file__).read_text(encoding="utf-8"))
    block = next(
        n for n in tree.body if isinstance(n, ast.If) and ast.unparse(n.test) == "TYPE_CHECKING"
    )
    return {
        node.module or "": [a.name for a in node.names]
        for node in block.body
        if isinstance(node, ast.ImportFrom)
    }


def test_the_lazy_table_the_type_checking_imports_and_all_agree():
    exports = {module: list(names) for module, names in prru_pin._EXPORTS.items()}
    assert _type_checking_imports() == exports
    flat = [name for names in exports.values() for name in names]
    assert sorted(flat) == sorted(prru_pin.__all__)
    assert len(set(flat)) == len(flat)


# ---------------------------------------------------------------------------------------------
# Real signals at random moments of a real run


@pytest.fixture(scope="module")
def poses_csv(clm, tmp_path_factory) -> Path:
    """12 simulated poses of the shipped 3-PRRU (seeded): a calibrate of ~2 s after imports."""
    path = tmp_path_factory.mktemp("boundary") / "poses.csv"
    # seed 1: a fit without warnings, so that stderr holds the signal's line only
    write_measurements(path, cal.simulate(clm, 12, seed=1).measurements)
    return path


def _ready(pid: int) -> bool:
    """The child's SIGTERM handler is in place (Linux: /proc/PID/status, SigCgt)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = next(line for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught.split()[1], 16) & SIGTERM_CAUGHT)


def _calibrate(csv: Path, out: Path) -> subprocess.Popen:
    argv = ["calibrate", csv, "--out", out / "c.urdf", "--report", out / "r.json"]
    argv += ["--level", "offsets"]  # one fit: the run stays short
    return subprocess.Popen(
        [sys.executable, "-c", ENTRY, *map(str, argv)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_ready(proc: subprocess.Popen) -> float:
    start = time.monotonic()
    while not _ready(proc.pid):
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - start < READY_TIMEOUT, "the entry point installed no handler"
        time.sleep(0.001)
    return time.monotonic()


def _complete(out: Path, keys: set[str]) -> None:
    """The folder holds exactly the two outputs, whole."""
    assert sorted(p.name for p in out.iterdir()) == ["c.urdf", "r.json"]
    assert ET.fromstring((out / "c.urdf").read_text()).tag == "robot"
    assert set(json.loads((out / "r.json").read_text())) == keys


LINES = {
    signal.SIGINT: (130, "prru-pin: interrupted\n"),
    signal.SIGTERM: (143, "prru-pin: terminated\n"),
}


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux's /proc")
def test_signals_at_random_moments_of_calibrate_leave_all_or_nothing(poses_csv, tmp_path):
    base = tmp_path / "base"
    base.mkdir()
    proc = _calibrate(poses_csv, base)
    ready = _wait_ready(proc)
    _, err = proc.communicate(timeout=120)
    work = time.monotonic() - ready  # handlers in place -> process gone
    assert (proc.returncode, err) == (0, "")
    keys = set(json.loads((base / "r.json").read_text()))
    _complete(base, keys)

    rng = np.random.default_rng(18)
    # 0 (just after the handlers, inside the imports) and seeded moments up to past the end
    delays = [0.0, *rng.uniform(0.0, 1.2 * work, size=2)]
    outcomes = []
    for k, (signum, delay) in enumerate(
        [(s, d) for s in (signal.SIGINT, signal.SIGTERM) for d in delays]
    ):
        out = tmp_path / f"run{k}"
        out.mkdir()
        proc = _calibrate(poses_csv, out)
        ready = _wait_ready(proc)
        time.sleep(max(0.0, ready + delay - time.monotonic()))
        alive = proc.poll() is None
        written = sorted(p.name for p in out.iterdir())  # what stood when the signal was sent
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
        outcomes.append((signal.Signals(signum).name, round(delay, 2), proc.returncode))
        assert "Traceback" not in err
        names = sorted(p.name for p in out.iterdir())
        assert not [n for n in names if n.endswith(".tmp")], names
        if proc.returncode == 0:  # it finished first; the signal met no Python code
            assert err == ""
            # alive at the send yet exit 0: only while the interpreter frees its modules, the
            # outputs written and the signals ignored (a swallowed signal would fail here)
            assert not alive or written == ["c.urdf", "r.json"], (delay, written)
            _complete(out, keys)
        else:
            assert (proc.returncode, err) == LINES[signum], (delay, err)
            if names:  # the signal came during or after the renames
                _complete(out, keys)
    assert any(rc != 0 for *_, rc in outcomes), outcomes  # the test interrupted something


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux's /proc")
def test_sigterm_before_the_interpreter_reaches_the_entry_point(poses_csv, tmp_path):
    """The one window the boundary cannot close: SIGTERM at once after the start meets the
    interpreter's default (killed by it, no line) or the handler (one line, 143); either way
    nothing is written."""
    proc = _calibrate(poses_csv, tmp_path)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert (proc.returncode, err) in ((-signal.SIGTERM, ""), (143, "prru-pin: terminated\n"))
    assert list(tmp_path.iterdir()) == []
