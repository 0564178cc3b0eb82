"""Monte Carlo studies and fleet calibration: ``prru_pin.studies``, ``prru-pin montecarlo`` and
``prru-pin calibrate-many``.

The claim under test: a study's ``trials.csv`` is the same whichever backend ran it (this
process, two local processes, a Dask ``LocalCluster`` reached through ``--scheduler``): the same
columns, rows and texts, and floats equal to :data:`CROSS_PROCESS_RTOL`, not to the bit (the
BLAS thread count differs between this process and the workers); the wall times are not in it
(they are in ``summary.json``). The study is small (2 robots, two noise levels
and one pose count, 40 training and 20 held-out poses: 6 trials of about half a second).
"""

from __future__ import annotations

import contextlib
import csv
import http.server
import io
import json
import math
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import distributed
import pytest

import prru_pin as pp
from prru_pin import calibration as cal
from prru_pin import studies
from prru_pin.cli import main
from prru_pin.exceptions import RegistrationError
from prru_pin.formats.measurements import write_measurements

# 2 robots x (2 noise levels + 1 pose count); the pose count's noise (10 um) is neither level.
STUDY = (
    "--trials", "2", "--seed", "5", "--noise-levels", "5e-6", "2e-5",
    "--pose-counts", "40", "--poses", "40", "--test-poses", "20",
)  # fmt: skip
N_TRIALS = 6
# Held-out mean position error bounds [m]: the CMC at 5-20 um noise and 40 poses stays well
# below 50 um (observed 3-15 um); an uncalibrated 3-PRRU is off by millimetres (observed 2-6 mm).
CMC_MAX = 5e-5
NOMINAL_MIN = 5e-4
# An unreachable scheduler fails after the 3 s connection timeout: 15 s leaves room for a slow CI.
UNREACHABLE_MAX_SECONDS = 15.0
# A scheduler that does not answer fails within CONNECT_SECONDS + 2 s: the bound ends the start
# at CONNECT_SECONDS and closing the client (its start cancelled, its loop thread stopped) takes
# milliseconds; the 2 s are room for a loaded machine's scheduling. An unbounded handshake never
# ends, so the margin still tells the two apart.
NO_ANSWER_MARGIN = 2.0
# The command in a new process: the interpreter start, the imports and the model load come on top
# of the bound (3-4 s observed on a loaded 2-core machine); a hang never ends, whatever the room.
STARTUP_SECONDS = 30.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# Agreement of one computation in two processes [relative]: the workers run BLAS on one thread,
# this process on as many as it has, and a threaded BLAS sums in another order (~1e-16 relative
# per operation; the fits' step tolerance of 1e-10 bounds where such differences can steer an
# iteration). 1e-9 is far above that and far below any change a real difference makes.
CROSS_PROCESS_RTOL = 1e-9
# The same for values near zero [m or rad, and their units]: 1e-9 of a millimetre-sized value.
CROSS_PROCESS_ATOL = 1e-12


def assert_same_values(got, expected, where: str = "") -> None:
    """Nested JSON-like values equal, numbers (and number texts, CSV cells) to the cross-process
    tolerance, everything else exactly."""
    if isinstance(expected, dict):
        assert isinstance(got, dict) and sorted(got) == sorted(expected), where
        for key in expected:
            assert_same_values(got[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert isinstance(got, list) and len(got) == len(expected), where
        for k, (g, e) in enumerate(zip(got, expected, strict=True)):
            assert_same_values(g, e, f"{where}[{k}]")
    elif (a := _number(got)) is not None and (b := _number(expected)) is not None:
        assert math.isclose(a, b, rel_tol=CROSS_PROCESS_RTOL, abs_tol=CROSS_PROCESS_ATOL) or (
            math.isnan(a) and math.isnan(b)
        ), f"{where}: {got!r} != {expected!r}"
    else:
        assert got == expected, where


def _number(value) -> float | None:
    """A number, or the number a CSV cell writes (not a bool, not other text), else None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, int | float):
        return float(value)
    try:
        return float(value) if isinstance(value, str) and value.strip() else None
    except ValueError:
        return None


def assert_same_csv(got: Path, expected: Path) -> None:
    assert_same_values(read_csv(got), read_csv(expected), got.name)


def run(capsys, *argv) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of the CLI run in-process."""
    rc = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return rc, captured.out, captured.err


def read_csv(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text(encoding="utf-8"))))


@pytest.fixture(scope="module")
def study_in_process(tmp_path_factory) -> Path:
    """The study run in this process (``--workers 1``): the reference outputs."""
    out = tmp_path_factory.mktemp("study") / "one"
    assert main(["montecarlo", *STUDY, "--out", str(out), "--json"]) == 0
    return out


@pytest.fixture(scope="module")
def scheduler():
    """A Dask cluster of two worker processes (one thread each); its scheduler's address."""
    cluster = distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    )
    try:
        yield cluster.scheduler_address
    finally:
        cluster.close()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def silent_server() -> Iterator[tuple[str, list]]:
    """A port that accepts connections and never answers (reads nothing, sends nothing): its
    address and the connections it accepted."""
    accepted: list[socket.socket] = []
    stop = threading.Event()
    with socket.create_server(("127.0.0.1", 0)) as listener:
        listener.settimeout(0.05)  # to see `stop` (a blocked accept ignores a close)

        def accept() -> None:
            while not stop.is_set():
                with contextlib.suppress(TimeoutError):
                    accepted.append(listener.accept()[0])

        thread = threading.Thread(target=accept, daemon=True)
        thread.start()
        try:
            yield f"tcp://127.0.0.1:{listener.getsockname()[1]}", accepted
        finally:
            stop.set()
            thread.join()
            for conn in accepted:
                conn.close()


@contextlib.contextmanager
def http_server() -> Iterator[tuple[str, list]]:
    """An HTTP server (it answers a Dask handshake with 400 Bad Request): its address as a Dask
    scheduler's and the log lines of the requests it received."""
    requests: list[str] = []

    class Handler(http.server.BaseHTTPRequestHandler):
        def log_message(self, fmt, *args):
            requests.append(fmt % args)  # kept, not printed on stderr

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{server.server_address[1]}", requests
    finally:
        server.shutdown()
        server.server_close()
        thread.join()


@contextlib.contextmanager
def no_server(address: str) -> Iterator[tuple[str, list]]:
    """An address that is not one: nothing to contact (a non-empty list: nothing to check)."""
    yield address, [address]


# ------------------------------------------------------------------------------------- montecarlo
def test_study_outputs(study_in_process):
    files = sorted(p.name for p in study_in_process.iterdir())
    assert files == sorted(
        ["trials.csv", "summary.json", "accuracy_vs_noise.png", "accuracy_vs_poses.png"]
    )
    for png in ("accuracy_vs_noise.png", "accuracy_vs_poses.png"):
        assert (study_in_process / png).read_bytes().startswith(PNG_MAGIC)
    rows = read_csv(study_in_process / "trials.csv")
    assert list(rows[0]) == list(studies.TRIAL_COLUMNS)  # no timing column
    assert [int(r["index"]) for r in rows] == list(range(N_TRIALS))
    assert [r["study"] for r in rows] == ["noise"] * 4 + ["poses"] * 2
    assert [float(r["noise_position"]) for r in rows] == [5e-6, 5e-6, 2e-5, 2e-5, 1e-5, 1e-5]
    assert {r["poses"] for r in rows} == {"40"} and {r["kind"] for r in rows} == {"pose"}
    seeds = studies.trial_seeds(5, 2)
    assert [int(r["seed"]) for r in rows] == seeds * 3  # the same robots at every level
    for r in rows:
        assert r["converged"] == "1" and r["error"] == ""
        assert float(r["cmc_mean_position"]) < CMC_MAX < NOMINAL_MIN
        assert float(r["cmc_mean_position"]) < float(r["conventional_mean_position"])
        assert float(r["nominal_mean_position"]) > NOMINAL_MIN
    summary = json.loads((study_in_process / "summary.json").read_text(encoding="utf-8"))
    assert summary["trials"] == N_TRIALS and summary["converged"] == N_TRIALS
    assert [e["noise_position"] for e in summary["noise"]] == [5e-6, 2e-5]
    assert [e["poses"] for e in summary["poses"]] == [40]
    cmc = [e["mean_position"]["cmc"] for e in summary["noise"]]
    assert all(s["p10"] <= s["median"] <= s["p90"] for s in cmc)
    assert cmc[0]["median"] < cmc[1]["median"]  # more noise, less accuracy
    per_trial = summary["timing"]["per_trial"]
    assert [t["index"] for t in per_trial] == list(range(N_TRIALS))
    assert all(t["cmc_seconds"] > 0 and t["conventional_seconds"] > 0 for t in per_trial)


def test_two_processes_give_the_same_csv(study_in_process, tmp_path):
    out = tmp_path / "two"
    assert main(["montecarlo", *STUDY, "--workers", "2", "--out", str(out), "--json"]) == 0
    assert_same_csv(out / "trials.csv", study_in_process / "trials.csv")


def test_dask_cluster_gives_the_same_csv(study_in_process, scheduler, tmp_path, capsys):
    out = tmp_path / "dask"
    rc, stdout, err = run(capsys, "montecarlo", *STUDY, "--scheduler", scheduler, "--out", out)
    assert rc == 0, err
    assert f"run on Dask scheduler {scheduler}" in stdout
    assert_same_csv(out / "trials.csv", study_in_process / "trials.csv")


def test_the_cross_process_comparison_can_fail():
    """The tolerance is relative 1e-9: a difference in the 8th digit, a text or a row fails."""
    assert_same_values([{"a": "1.0000000000000002", "b": "x"}], [{"a": "1.0", "b": "x"}])
    for got in ([{"a": "1.00000001", "b": "x"}], [{"a": "1.0", "b": "y"}], []):
        with pytest.raises(AssertionError):
            assert_same_values(got, [{"a": "1.0", "b": "x"}])


def test_dask_without_a_scheduler_starts_a_local_cluster():
    # the nanny limits BLAS to one thread per worker, as the local backend does for its processes
    got = studies.parallel_map(os.getenv, [("OPENBLAS_NUM_THREADS",)] * 2, backend="dask")
    assert got == ["1", "1"]


def test_outputs_are_not_replaced_without_force(study_in_process, capsys):
    before = (study_in_process / "trials.csv").read_bytes()
    rc, _, err = run(capsys, "montecarlo", *STUDY, "--out", study_in_process)
    assert rc == 2 and "exists; pass --force" in err
    assert (study_in_process / "trials.csv").read_bytes() == before


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (("--trials", "0"), "argument --trials: '0' is invalid; expected an integer >= 1"),
        (("--workers", "0"), "argument --workers: '0' is invalid; expected an integer >= 1"),
        (("--noise-levels", "-1e-05"), "argument --noise-levels: '-1e-05' is invalid"),
        (("--workers", "2", "--scheduler", "tcp://127.0.0.1:1"), "--workers = 2 is invalid"),
        (("--noise-levels", "1e-5", "1e-5"), "noise_levels = [1e-05, 1e-05] is invalid"),
    ],
)
def test_bad_numbers_are_refused(tmp_path, capsys, argv, message):
    out = tmp_path / "bad"
    rc, _, err = run(capsys, "montecarlo", *STUDY, *argv, "--out", out)
    assert rc == 2
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()  # refused before any work or folder


def test_out_must_be_a_folder(tmp_path, capsys):
    out = tmp_path / "a_file"
    out.write_text("keep me\n", encoding="utf-8")
    rc, _, err = run(capsys, "montecarlo", *STUDY, "--out", out)
    assert rc == 2 and "the files go into a folder" in err and err.count("\n") == 1
    assert out.read_text(encoding="utf-8") == "keep me\n"


def test_unreachable_scheduler_fails_fast(tmp_path, capsys):
    address = f"tcp://127.0.0.1:{free_port()}"  # nothing listens there
    t0 = time.perf_counter()
    rc, _, err = run(capsys, "montecarlo", *STUDY, "--scheduler", address, "--out", tmp_path / "x")
    assert time.perf_counter() - t0 < UNREACHABLE_MAX_SECONDS
    assert rc == 2 and err.count("\n") == 1, err
    assert f"scheduler = '{address}' is invalid" in err and "within 3s" in err
    assert not (tmp_path / "x").exists()


#: How long a test server's thread may take to record a contact the client already made [s].
CONTACT_RECORD_SECONDS = 10.0
NO_ANSWER = r"none answered: the connection was refused, or what listens does not speak Dask"


@pytest.mark.parametrize(
    ("server", "reason"),
    [
        (silent_server, NO_ANSWER),
        (http_server, NO_ANSWER),
        (lambda: no_server("nonsense"), r"ValueError: missing port number in address 'nonsense'"),
        (lambda: no_server("tcp://"), r"ValueError: missing port number in address ''"),
        (
            lambda: no_server("http://127.0.0.1:8786"),
            r"ValueError: unknown address scheme 'http' \(known schemes: \[.*'tcp'.*\]\)",
        ),
    ],
    ids=["accepts-never-answers", "http-server", "no-port", "empty", "http-scheme"],
)
def test_a_scheduler_that_does_not_answer_fails_within_the_timeout(server, reason):
    """Connect and handshake within CONNECT_SECONDS, one error naming the address and the
    timeout, and the client closed: no thread of it left (the old client's 'IO loop' thread
    stayed, to time out at interpreter exit with a traceback)."""
    with server() as (address, contacts):
        threads = set(threading.enumerate())
        expected = (
            rf"scheduler = '{re.escape(address)}' is invalid; expected the address of a running "
            rf"Dask scheduler \(tcp://HOST:PORT\) that connects and answers within 3s \({reason}\)"
        )
        t0 = time.perf_counter()
        with pytest.raises(pp.InvalidValueError) as info, studies.dask_client(address):
            pass
        elapsed = time.perf_counter() - t0
        assert re.fullmatch(expected, str(info.value)), str(info.value)
        assert elapsed < studies.CONNECT_SECONDS + NO_ANSWER_MARGIN, elapsed
        # the server was reached: the wait was its (missing) answer. The server's thread records
        # the contact itself, and may do so after the client gave up on a loaded machine: wait
        # for its record (not for the client)
        deadline = time.monotonic() + CONTACT_RECORD_SECONDS
        while not contacts and time.monotonic() < deadline:
            time.sleep(0.05)
        assert contacts
        # the HTTP server's own request threads (ThreadingHTTPServer) may still be ending: the
        # client's threads are the ones that must be gone
        left = [t.name for t in threading.enumerate() if t not in threads]
        assert [name for name in left if "process_request_thread" not in name] == []


@pytest.mark.parametrize(
    ("server", "reason"),
    [
        (silent_server, NO_ANSWER),
        (lambda: no_server("nonsense"), r"ValueError: missing port number in address 'nonsense'"),
    ],
    ids=["accepts-never-answers", "not-an-address"],
)
def test_the_command_ends_with_one_line_and_nothing_later(server, reason, tmp_path):
    """``prru-pin montecarlo --scheduler`` in its own process: one stderr line, in full (no
    progress bar before it, no client traceback at exit), exit 2, within the bound."""
    out = tmp_path / "x"
    with server() as (address, contacts):
        argv = [sys.executable, "-m", "prru_pin.cli", "montecarlo", *STUDY, "--scheduler"]
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}  # 2 cores shared: no BLAS threads
        done = subprocess.run(
            [*argv, address, "--out", str(out)],
            capture_output=True,
            text=True,
            env=env,
            timeout=studies.CONNECT_SECONDS + NO_ANSWER_MARGIN + STARTUP_SECONDS,
        )
        assert contacts
    line = (
        rf"prru-pin: error: scheduler = '{re.escape(address)}' is invalid; expected the address "
        rf"of a running Dask scheduler \(tcp://HOST:PORT\) that connects and answers within 3s "
        rf"\({reason}\)\n"
    )
    assert done.returncode == 2, done.stderr
    assert re.fullmatch(line, done.stderr), done.stderr
    assert done.stdout == ""
    assert not out.exists()


def test_missing_distributed_names_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(pp.InvalidValueError, match=r'pip install "prru_pin\[cluster\]"'):
        studies.parallel_map(print, [(1,)], backend="dask")
    rc, _, err = run(
        capsys, "montecarlo", *STUDY, "--scheduler", "tcp://127.0.0.1:1", "--out", tmp_path
    )
    assert rc == 2 and 'pip install "prru_pin[cluster]"' in err and err.count("\n") == 1


# ------------------------------------------------------------------------------------- library
def test_seeds_and_design():
    assert studies.trial_seeds(5, 3)[:2] == studies.trial_seeds(5, 2)  # more trials keep these
    assert studies.trial_seeds(5, 2) != studies.trial_seeds(6, 2)
    specs = studies.study_design(3, 0)
    levels = len(studies.NOISE_LEVELS) + len(studies.POSE_COUNTS)
    assert [s.index for s in specs] == list(range(3 * levels))
    assert all(
        math.isclose(s.noise_orientation, studies.ORIENTATION_PER_POSITION * s.noise_position)
        for s in specs
    )
    with pytest.raises(pp.InvalidValueError, match="trials = 0"):
        studies.study_design(0, 0)
    with pytest.raises(pp.InvalidValueError, match="kind = 'laser'"):
        studies.study_design(1, 0, kind="laser")
    with pytest.raises(pp.InvalidValueError, match="backend = 'mpi'"):
        studies.run_trials(specs[:1], backend="mpi")


def test_inprocess_backend_runs_in_this_process():
    assert studies.parallel_map(os.getpid, [()] * 3, backend="inprocess") == [os.getpid()] * 3
    with pytest.raises(pp.InvalidValueError, match="workers = 2 is invalid; expected 1 with the"):
        studies.parallel_map(os.getpid, [()], backend="inprocess", workers=2)
    with pytest.raises(pp.InvalidValueError, match="expected None with the inprocess backend"):
        studies.parallel_map(os.getpid, [()], backend="inprocess", scheduler="tcp://h:1")


class _Reversed(studies.Backend):
    """Runs the calls last first (in this process): the results still come back in order."""

    name = "test_reversed"

    def map(self, function, arguments, workers, scheduler, new_bar):
        with new_bar() as bar:
            done = [studies.outcome(function, args) for args in reversed(arguments)]
            bar.update(len(done))
        return done[::-1]


class _OtherLocal(_Reversed):
    name = "local"


def test_a_registered_backend_runs_the_calls():
    """The test removes its backend through the private registry (there is no public
    "unregister": backends register once, at import)."""
    assert studies.register_backend(_Reversed) is _Reversed
    try:
        assert "test_reversed" in studies.backends()
        assert studies.parallel_map(pow, [(2, 3), (3, 2)], backend="test_reversed") == [8, 9]
        spec = studies.TrialSpec(0, "own", 7, 1e-5, 2e-5, poses=20, kind="laser")
        with pytest.raises(pp.PrruError, match=r"trial 0 \(seed 7\): unknown measurement kind"):
            studies.run_trials([spec], backend="test_reversed")
    finally:
        del studies._backends._REGISTRY["test_reversed"]
    with pytest.raises(pp.InvalidValueError, match="backend = 'test_reversed' is invalid"):
        studies.parallel_map(pow, [(2, 3)], backend="test_reversed")


def test_a_backend_name_is_not_taken_silently():
    with pytest.raises(
        RegistrationError, match=r"'local' is prru_pin\.studies\._backends\.LocalBackend already"
    ):
        studies.register_backend(_OtherLocal)
    assert studies.parallel_map(os.getpid, [()], backend="local") == [os.getpid()]


def test_failures_of_a_trial(clm):
    source = studies.ModelSource.of(clm)
    # too few height readings for the CMC unknowns: the fit fails, the row records it
    spec = studies.TrialSpec(0, "own", 7, 1e-5, 2e-5, poses=20, kind="height", test_poses=5)
    (row,) = studies.run_trials([spec], source=source)
    assert row["converged"] == 0 and row["error"].startswith("cmc: ")
    assert math.isnan(row["cmc_mean_position"]) and math.isnan(row["conventional_mean_position"])
    # a simulation that cannot run stops the study, naming the trial
    bad = studies.TrialSpec(3, "own", 7, 1e-5, 2e-5, poses=20, kind="laser")
    with pytest.raises(pp.PrruError, match=r"trial 3 \(seed 7\): unknown measurement kind"):
        studies.run_trials([bad], source=source)


def test_a_mechanism_the_conventional_model_does_not_fit_is_no_failure(clm):
    """A 3-PRS (a library mechanism, no PRRU limbs): the CMC fit runs, the conventional one is
    not applicable (said once, by the study), and no trial counts as failed."""
    prs = pp.load_mechanism("3-PRS")
    assert studies.why_not_conventional(clm) is None
    assert "ideal PRRU design" in studies.why_not_conventional(prs)
    spec = studies.TrialSpec(0, "own", 5, 1e-5, 2e-5, poses=60, kind="pose", test_poses=10)
    (row,) = studies.run_trials([spec], source=studies.ModelSource.of(prs))
    assert row["error"] == "" and row["converged"] == 1
    assert math.isnan(row["conventional_mean_position"])
    assert row["cmc_mean_position"] < 0.1 * row["nominal_mean_position"]


# ------------------------------------------------------------------------------------- fleet
@pytest.fixture(scope="module")
def fleet_files(clm, tmp_path_factory) -> list[Path]:
    """Two simulated robots: pose readings, and one reflector's positions."""
    folder = tmp_path_factory.mktemp("fleet")
    pose = cal.simulate(clm, 40, seed=11)
    point = cal.simulate(clm, 40, seed=12, measure="position", reflector=studies.REFLECTOR)
    paths = [folder / "robot_a.csv", folder / "robot_b.csv"]
    write_measurements(paths[0], pose.measurements)
    write_measurements(paths[1], point.measurements)
    return paths


def test_calibrate_many(clm, fleet_files, tmp_path, capsys):
    out = tmp_path / "fleet_out"
    rc, stdout, err = run(capsys, "calibrate-many", *fleet_files, "--workers", "2", "--out", out)
    assert rc == 0, err
    assert "robot_a" in stdout and "training mean pos [um]" in stdout
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["fleet.csv", "robot_a.json", "robot_a.urdf", "robot_b.json", "robot_b.urdf"]
    )
    rows = read_csv(out / "fleet.csv")
    assert [r["robot"] for r in rows] == ["robot_a", "robot_b"]
    assert [r["kind"] for r in rows] == ["pose", "position"]
    assert [r["unknowns"] for r in rows] == ["60", "57"]
    assert all(r["rows"] == "40" and r["converged"] == "1" for r in rows)
    assert all(float(r["training_mean_position"]) < CMC_MAX for r in rows)
    # the schema of calibrate --report
    rc, _, err = run(
        capsys, "calibrate", fleet_files[0], "--out", tmp_path / "a.urdf",
        "--report", tmp_path / "a.json",
    )  # fmt: skip
    assert rc == 0, err
    single = json.loads((tmp_path / "a.json").read_text(encoding="utf-8"))
    report = json.loads((out / "robot_a.json").read_text(encoding="utf-8"))
    assert sorted(report) == sorted(single)
    assert report["urdf_out"] == str(out / "robot_a.urdf")
    # the same deterministic fit, in another process (to the cross-process tolerance)
    assert_same_values(report["parameters"], single["parameters"], "parameters")
    calibrated = pp.load_model(out / "robot_a.urdf")
    assert calibrated.actuated_joints == clm.actuated_joints


def test_calibrate_many_refusals(fleet_files, tmp_path, capsys):
    other = tmp_path / "again" / fleet_files[0].name
    other.parent.mkdir()
    other.write_bytes(fleet_files[0].read_bytes())
    rc, _, err = run(capsys, "calibrate-many", fleet_files[0], other, "--out", tmp_path / "o")
    assert rc == 2 and "CSV = ['robot_a'] is invalid" in err
    out = tmp_path / "existing"
    out.mkdir()
    (out / "fleet.csv").write_text("old\n", encoding="utf-8")
    rc, _, err = run(capsys, "calibrate-many", *fleet_files, "--out", out)
    assert rc == 2 and "fleet.csv exists; pass --force" in err
    assert sorted(p.name for p in out.iterdir()) == ["fleet.csv"]
    rc, _, err = run(capsys, "calibrate-many", *fleet_files, "--out", fleet_files[0])
    assert rc == 2 and "the files go into a folder" in err
