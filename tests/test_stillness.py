"""Tests of :mod:`prru_pin.formats.stillness`: the stillness rule, orientation signals, quaternion
means, the lag between two streams and their common windows."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest

from prru_pin.exceptions import InvalidValueError
from prru_pin.formats.stillness import (
    common_windows,
    mean_quaternion,
    motion_lag,
    orientation_signal,
    still_windows,
    stillness,
)


def _brute_windows(t, x, tol, min_duration):
    """The rule of the module doc, literally: longest still stretch first, O(N^2)."""
    n = len(t)
    taken = np.zeros(n, dtype=bool)
    out = []
    while True:
        best = None
        for i in range(n):
            if taken[i]:
                continue
            j = i
            while j < n and not taken[j]:
                w = x[i : j + 1]
                if np.isnan(w).any() or (np.ptp(w, axis=0) > tol).any():
                    break
                j += 1
            if j > i and (best is None or t[j - 1] - t[i] > best[2]):
                best = (i, j, t[j - 1] - t[i])
        if best is None or best[2] < min_duration:
            return sorted(out)
        out.append(best[:2])
        taken[best[0] : best[1]] = True


@pytest.mark.parametrize("seed", [0, 1, 2, 3], ids=["seed0", "seed1", "seed2", "seed3"])
def test_windows_follow_the_rule_exactly(seed):
    """Random walks with pauses and missing samples: the windows are those of the rule."""
    rng = np.random.default_rng(seed)
    n = 240
    t = np.cumsum(rng.uniform(0.005, 0.015, n))
    steps = rng.normal(0, 1, (n, 2)) * (rng.uniform(size=(n, 1)) < 0.15)
    x = np.cumsum(steps, axis=0) + rng.normal(0, 0.05, (n, 2))
    x[rng.integers(0, n, 3), 1] = np.nan
    tol = np.array([0.4, 0.3])
    got = still_windows(t, [(x[:, :1], tol[0]), (x[:, 1], tol[1])], min_duration=0.1)
    assert got == _brute_windows(t, x, tol, 0.1)
    assert got  # the walk pauses: some windows exist


def test_plateaus_with_noise_and_a_gap():
    """Four 1 s plateaus joined by 0.5 s ramps, 1 um noise; a missing sample splits plateau 3."""
    rng = np.random.default_rng(5)
    t = np.arange(0, 6.0, 0.01)
    level = np.interp(t, [0, 1, 1.5, 2.5, 3, 4, 4.5, 5.5], [0, 0, 1e-3, 1e-3, 2e-3, 2e-3, 0, 0])
    x = level + rng.normal(0, 1e-6, len(t))
    x[int(np.searchsorted(t, 3.7))] = np.nan  # plateau 3 (3 .. 4 s): parts 0.7 s and 0.3 s
    result = stillness(t, [(x, 1e-5)], min_duration=0.5)
    spans = [(t[i], t[j - 1]) for i, j in result.windows]
    assert len(spans) == 4
    # each window inside its plateau (the ramps move 2 um per sample: 1e-5 admits 5 samples)
    for (start, stop), (low, high) in zip(
        spans, [(0, 1), (1.5, 2.5), (3, 3.7), (4.5, 6)], strict=True
    ):
        assert low - 0.06 <= start and stop <= high + 0.06
    assert spans[2][1] < 3.7  # the gap shortened plateau 3 to its longer part
    assert result.longest == pytest.approx(1.49, abs=0.05)  # the last plateau, 4.5 .. 5.99 s


def test_no_window_reports_the_longest_stretch():
    t = np.arange(0, 2.0, 0.01)
    result = stillness(t, [(np.sin(t), 0.05)], min_duration=1.0)
    assert result.windows == ()
    # sin is flattest around its peak at pi/2: a range of 0.05 is 2 arccos(0.95) = 0.635 s wide
    assert result.longest == pytest.approx(0.63, abs=0.011)  # the 0.01 s grid
    np.testing.assert_allclose(result.longest_at, [1.253, 1.889], atol=0.011)


@pytest.mark.parametrize("theta", [1e-4, 1e-2, 0.15], ids=["0.1mrad", "10mrad", "0.15rad"])
def test_orientation_signal_distance_is_the_angle(theta):
    rng = np.random.default_rng(6)
    R0 = pin.exp3(rng.normal(0, 1, 3))
    axis = rng.normal(0, 1, 3)
    R1 = R0 @ pin.exp3(theta * axis / np.linalg.norm(axis))
    q0 = pin.Quaternion(R0).coeffs()
    q1 = -pin.Quaternion(R1).coeffs()  # the other sign: the signal makes it continuous
    signal = orientation_signal(np.array([q0, q1]))
    distance = np.linalg.norm(signal[1] - signal[0])
    assert distance == pytest.approx(4 * math.sin(theta / 4), rel=1e-12)
    # 4 sin(theta / 4) is theta to theta^2 / 96 relative: 2.3e-4 at 0.15 rad
    assert distance == pytest.approx(theta, rel=theta**2 / 90)


def test_mean_quaternion_ignores_signs():
    """Rotations by +-delta about three axes around a mean, signs random: the mean comes back;
    the plain average of the quaternions as given does not."""
    rng = np.random.default_rng(7)
    mean = pin.exp3(rng.normal(0, 1, 3))
    quats = []
    for axis in np.eye(3):
        for sign in (1, -1):
            q = pin.Quaternion(mean @ pin.exp3(sign * 0.01 * axis)).coeffs()
            quats.append(q * rng.choice([-1, 1]))
    got = pin.Quaternion(*mean_quaternion(np.array(quats))[[3, 0, 1, 2]]).matrix()
    # the symmetric set's mean is exact to rounding (1e-15) and the eigen solve's (1e-13)
    assert np.linalg.norm(pin.log3(mean.T @ got)) < 1e-12
    naive = np.mean(quats, axis=0)
    assert abs(np.linalg.norm(naive) - 1) > 0.1  # the signs cancel: not a rotation at all


def _moves(t, shift=0.0):
    """A scalar that rests, moves by 1 in 0.4 s (cosine profile), rests, ... every 1.5 s."""
    phase = np.mod(t - shift, 1.5)
    count = np.floor((t - shift) / 1.5)
    u = np.clip((phase - 1.0) / 0.4, 0, 1)
    return count + 0.5 * (1 - np.cos(np.pi * u))


@pytest.mark.parametrize("lag", [0.007, -0.012, 0.0], ids=["late", "early", "none"])
def test_motion_lag(lag):
    """Streams at 100 Hz and 120 Hz of one motion, b's clock ``lag`` behind: found within
    0.5 ms (the grid is 1 ms, refined by a parabola)."""
    rng = np.random.default_rng(8)
    ta = np.arange(0, 12, 0.01)
    tb = np.arange(0.004, 12, 1 / 120)
    a = _moves(ta) + rng.normal(0, 1e-4, len(ta))
    b = 2 * _moves(tb, shift=lag) + rng.normal(0, 1e-4, len(tb))  # other units: same lag
    found = motion_lag(ta, [(a, 1e-2)], tb, [(b, 1e-2)], search=0.5)
    assert abs(found - lag) < 5e-4, found


def test_motion_lag_without_motion_or_overlap():
    t = np.arange(0, 5, 0.01)
    still = np.zeros(len(t))
    assert math.isnan(motion_lag(t, [(still, 1.0)], t, [(still, 1.0)], search=0.5))
    far = t + 100.0  # no shared time
    assert math.isnan(motion_lag(t, [(_moves(t), 1.0)], far, [(_moves(far), 1.0)], search=0.5))


def test_common_windows_one_per_window_of_a():
    t = np.arange(0, 10, 0.1)
    a = [(0, 30), (50, 90)]  # 0 .. 2.9 s, 5 .. 8.9 s
    b = [(5, 20), (21, 28), (52, 60), (62, 95)]
    # a's first window overlaps b's 0.5 .. 1.9 and 2.1 .. 2.7: the longer one; its second
    # 5.2 .. 5.9 and 6.2 .. 8.9: the longer one
    got = common_windows(t, a, t, b, min_duration=0.5)
    np.testing.assert_allclose(got, [(0.5, 1.9), (6.2, 8.9)], rtol=0, atol=1e-12)
    assert common_windows(t, a, t, b, min_duration=3.0) == []


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: still_windows([0, 2, 1], [([0, 0, 0], 1.0)]), r"non-decreasing times"),
        (lambda: still_windows([0, 1, 2], [([0, 0], 1.0)]), r"signal 0 .* \(3, k\) values"),
        (lambda: still_windows([0, 1], [([0, 0], 0.0)]), r"threshold of signal 0 = 0.0"),
        (lambda: still_windows([0, 1], []), r"at least one \(values, threshold\) signal"),
        (lambda: still_windows([0, 1], [([0, 0], 1.0)], -1), r"min_duration = -1"),
        (lambda: mean_quaternion(np.zeros((0, 4))), r"\(n >= 1, 4\) finite xyzw"),
        (lambda: orientation_signal(np.zeros((2, 3))), r"\(N, 4\) quaternions xyzw"),
        (lambda: motion_lag([0, 1], [([0, 0], 1)], [0, 1], [([0, 0], 1)], 0), r"search = 0"),
    ],
    ids=[
        "times-back",
        "signal-length",
        "zero-threshold",
        "no-signal",
        "negative-duration",
        "no-quaternion",
        "not-quaternions",
        "zero-search",
    ],
)
def test_refusals(call, match):
    with pytest.raises(InvalidValueError, match=match):
        call()
