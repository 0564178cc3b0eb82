"""The benchmark's shared pieces (scripts/peers/shared.py, envs.py, the targets of benchmark.py).

Not timings: the target and result files round-trip, a peer's solutions are checked against
prru_pin's (a wrong one is flagged), a peer's environment state is reported, not guessed, and the
targets' verdicts follow their limits.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"
sys.path[:0] = [str(SCRIPTS), str(SCRIPTS / "peers")]

import benchmark  # noqa: E402
import envs  # noqa: E402
import shared  # noqa: E402


def _targets(tmp_path: Path) -> dict:
    """A small target file of a fake 'mechanism' whose solution is q = [a, 2a] (platform = q)."""
    warm = np.array([[0.001], [0.002], [0.003]])
    cold = np.array([[0.01], [0.02], [0.03]])

    def part(a):
        q = np.hstack([a, 2 * a])
        return {"targets": a, "q": q, "platform": np.hstack([q, np.zeros((len(a), 1))])}

    path = shared.write_targets(
        tmp_path / "t.json",
        urdf="<robot/>",
        joint_names=["p", "r"],
        actuated=["p"],
        closures=[["a", "b"]],
        measured_frame="b",
        q_home=np.zeros(2),
        tol=1e-12,
        repeat=1,
        warm={"warmup": warm[:1], **part(warm)},
        cold=part(cold),
    )
    return shared.read_targets(path)


def test_target_file_round_trips_arrays_and_refuses_another_format(tmp_path):
    t = _targets(tmp_path)
    assert t["warm"]["q"].shape == (3, 2) and t["q_home"].dtype == float
    np.testing.assert_array_equal(t["cold"]["q"][:, 1], 2 * t["cold"]["targets"][:, 0])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"format": "other/0"}))
    with pytest.raises(ValueError, match="format 'other/0'"):
        shared.read_targets(bad)
    with pytest.raises(ValueError, match=r"without \['cold'\]"):
        shared.write_targets(tmp_path / "x.json", urdf="", joint_names=[], actuated=[],
                             closures=[], q_home=[], warm={})  # fmt: skip


@pytest.mark.parametrize(
    ("error", "agrees"),
    [(0.0, True), (1e-6, False)],
    ids=["exact-peer-agrees", "peer-off-by-1um-flagged"],
)
def test_fk_rows_compare_a_peer_with_prru_pins_solutions(tmp_path, error, agrees):
    t = _targets(tmp_path)

    def solve(a, q_start):  # a peer whose solutions are off by ``error`` in the second joint
        return np.array([a[0], 2 * a[0] + error]), 2, True

    def check(q):
        return np.array([q[0], q[1], 0.0]), 0.0

    raw, warm, cold = shared.fk_rows(t, solve, check, lambda: None, "nothing", "fake")
    assert [r["name"] for r in (raw, warm, cold)] == ["raw_fk", "fk_warm", "fk_home"]
    assert raw["ratio_to_raw_fk"] == 1.0 and warm["samples"] == 3 and cold["samples"] == 3
    for r in (warm, cold):
        assert r["agrees"] is agrees
        assert r["max_q_deviation"] == pytest.approx(error, abs=1e-15)
        assert ("DISAGREE" in r["notes"]) is not agrees


def test_row_statistics_and_ratio():
    r = shared.row("x", [1.0, 2.0, 3.0, 4.0, 5.0], 0.5)
    assert (r["median"], r["p10"], r["p90"], r["ratio_to_raw_fk"]) == (3.0, 1.4, 4.6, 6.0)


def test_peer_environment_status_is_read_from_its_stamp_or_its_failure(tmp_path, monkeypatch):
    monkeypatch.setattr(envs, "ROOT", tmp_path)
    monkeypatch.setattr(envs, "OUT", tmp_path / "bench_out")
    assert envs.status("placo") == ("not installed", "run make bench-peers")

    def fail(cmd, timeout):
        raise RuntimeError("pip install placo==0.10.2 failed: no network")

    monkeypatch.setattr(envs, "_run", fail)
    assert envs.create("placo").startswith("install failed")
    assert envs.status("placo") == (
        "install failed",
        "pip install placo==0.10.2 failed: no network",
    )
    assert (tmp_path / "bench_out" / ".gitignore").read_text() == "*\n"
    stamp = tmp_path / ".venv-placo" / ".installed"
    stamp.parent.mkdir()
    stamp.write_text("placo==0.9.0\n")  # another pin: reinstalled, not taken as installed
    assert envs.status("placo")[0] == "install failed"
    stamp.write_text("placo==0.10.2\n")
    assert envs.status("placo") == ("installed", "placo==0.10.2")


def _figure(name, median, ratio):
    return {"name": name, "median": median, "ratio_to_raw_fk": ratio}


def test_targets_pass_at_their_limit_and_fail_beyond_with_the_factor():
    figs = [
        _figure("fk_warm", 20e-6, 40.0),
        _figure("fk_home", 60e-6, 120.0),
        _figure("calibrate_pose", 0.1, 2e5),
        _figure("id_jacobian", 50e-6, 100.0),
    ]
    ur10 = {
        "detail": "",
        "rows": [_figure("ur10 prru_pin", 0.05, 1), _figure("ur10 FIGAROH", 0.5, 1)],
    }
    verdicts = {t["target"]: t["verdict"] for t in benchmark.evaluate_targets(figs, ur10)}
    assert verdicts == {
        "fk_warm": "PASS",
        "fk_home": "FAIL (1.20x over)",
        "calibrate_pose": "PASS",
        "id_jacobian": "PASS",
        "ur10_vs_figaroh": "FAIL (2.00x short)",
    }
    missing = benchmark.evaluate_targets([], {"detail": "not installed: pip", "rows": []})
    assert {t["verdict"] for t in missing} == {"NOT RUN"}
    assert missing[-1]["why"] == "not installed: pip"


def test_fk_profile_prints_every_piece(capsys):
    """scripts/fk_profile.py (README, "Where the FK time goes") runs and prints each row with a
    time and a ratio to raw FK (a few calls: the figures themselves are not tested)."""
    import fk_profile

    fk_profile.main(["--calls", "20"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("3-PRRU") and lines[-1].startswith("iterations of the solve: 2")
    table = {line[:52].strip(): line[52:].split() for line in lines[1:-1]}
    assert len(table) == 9 and table["raw FK (pin.forwardKinematics)"][1] == "1.0"
    assert all(float(us) > 0 and float(ratio) > 0 for us, ratio in table.values())
