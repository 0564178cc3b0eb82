"""Still windows of recorded streams: where a robot stood still, and the means over them.

A recorder (a ROS 2 bag, a motion-capture file) holds time-continuous streams: the robot moves
between poses and stands still at each. A calibration pose is a stretch where every stream stood
still, averaged over the stretch.

The stillness rule, exactly: samples ``i .. j - 1`` of a stream (times ``t``) are *still* when,
for every component of every signal, the peak-to-peak range ``max - min`` over those samples is
at most the signal's threshold (so every sample is within the threshold of the window's mean),
no sample of the stretch is missing (NaN), and ``t[j - 1] - t[i] >= min_duration``. The range is
monotone (a longer stretch never has a smaller one), so the longest still stretch from each start
is well defined. :func:`still_windows` takes them longest first, without overlap: the longest
still stretch of the stream is a window, then the longest one outside it (a stretch that runs into
a window ends where that window starts), and so on while they last ``min_duration``. Longest first
keeps a stop's settled samples together: a window begun on the last samples of the approach (still
within the threshold) would leave less of the threshold to the noise and end early.

Orientations are signals too: :func:`orientation_signal` turns unit quaternions into the doubled,
sign-continuous quaternion, whose Euclidean distance between two samples is ``4 sin(theta / 4)``
for a rotation ``theta`` between them (``theta`` to 1e-3 below 0.15 rad). A rotation of ``theta``
moves each of its four components by at most ``theta``, and a rotation of more than twice the
threshold moves at least one by more: the rule holds the orientation to the threshold within a
factor two.

Two streams on two clocks (joints from the controller, poses from a tracker) are aligned by
:func:`motion_lag` (the lag that best matches their motion) and joined by :func:`common_windows`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidValueError

#: Default joint threshold [m or rad]: encoders resolve 1e-6 .. 1e-5 and a robot holding a pose
#: servos within a few counts; 1e-4 is ten times a noisy encoder and far below any move.
STILL_JOINTS = 1e-4
#: Default position threshold of a laser tracker's readings [m]: 0.1 mm, ten times its 10 um noise
#: (the range of n samples of a noise sigma is about 6 sigma for n in 100 .. 1000).
STILL_POSITION = 1e-4
#: Default orientation threshold [rad]: 1 mrad, fifty times a tracker's 20 urad noise.
STILL_ORIENTATION = 1e-3
#: Default position threshold of motion-capture markers [m]: 0.5 mm, about ten times the
#: 30 .. 50 um noise of a camera system's markers.
STILL_MARKERS = 5e-4
#: Default shortest still window [s]: a robot settles within tenths of a second after a move; 0.5 s
#: averages 50 samples at 100 Hz.
MIN_DURATION = 0.5
#: Resolution of the lag search of :func:`motion_lag` [s]: the common grid both speeds are put on.
LAG_STEP = 1e-3
#: :func:`motion_lag` compresses speeds as ``log(1 + speed / (LAG_FLOOR median))``: nearly linear
#: up to a few times the median (the noise at rest, in a recording that rests most of the time),
#: logarithmic above. On the simulated runs of the tests, 3 keeps the lag within 2 ms both for a
#: tracker's low-noise poses and for noisy markers (1: 2.4 ms off on the markers; no compression:
#: 2.4 ms off on the poses).
LAG_FLOOR = 3.0

#: A signal with its threshold: (N, k) values (NaN: a missing sample) and the largest allowed
#: peak-to-peak range of each component, in the values' unit.
Signal = tuple[np.ndarray, float]


@dataclass(frozen=True)
class Stillness:
    """The still windows of one stream.

    Attributes:
        windows: half-open sample ranges ``(start, stop)`` of the windows, in time order.
        longest: the longest still stretch found [s] (also when shorter than the minimum).
        longest_at: its first and last sample times [s].
    """

    windows: tuple[tuple[int, int], ...]
    longest: float
    longest_at: tuple[float, float]


def _times(t: object) -> np.ndarray:
    times = np.asarray(t, dtype=float)
    if times.ndim != 1 or not np.isfinite(times).all() or np.any(np.diff(times) < 0):
        raise InvalidValueError(
            "t", f"array of shape {times.shape}", "(N,) finite, non-decreasing times [s]"
        )
    return times


def _stack(signals: Sequence[Signal], n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n, K) all components side by side and (K,) their thresholds."""
    columns, limits = [], []
    for k, (values, threshold) in enumerate(signals):
        x = np.asarray(values, dtype=float)
        x = x.reshape(n, -1) if x.ndim == 1 and len(x) == n else x
        if x.ndim != 2 or len(x) != n:
            raise InvalidValueError(
                f"signal {k}", f"array of shape {x.shape}", f"({n}, k) values, one row per time"
            )
        tol = float(threshold)
        if not tol > 0 or not np.isfinite(tol):
            raise InvalidValueError(f"threshold of signal {k}", threshold, "a finite value > 0")
        columns.append(x)
        limits += [tol] * x.shape[1]
    if not columns:
        raise InvalidValueError("signals", [], "at least one (values, threshold) signal")
    return np.hstack(columns), np.array(limits)


def _farthest_ends(x: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """(N,) for each start i the largest stop e such that x[i:e] is still (e == i: not even the
    sample itself, a missing one). Binary lifting over tables of maxima and minima of 2**k samples,
    one component at a time: O(N log N) per component."""
    n = len(x)
    ends = np.full(n, n)
    for c in range(x.shape[1]):
        col = x[:, c]
        highs, lows = [col], [col]
        while 2 ** len(highs) <= n:
            half = 2 ** (len(highs) - 1)
            highs.append(np.maximum(highs[-1][:-half], highs[-1][half:]))
            lows.append(np.minimum(lows[-1][:-half], lows[-1][half:]))
        pos = np.arange(n)
        high = np.full(n, -np.inf)
        low = np.full(n, np.inf)
        for level in range(len(highs) - 1, -1, -1):
            size = 2**level
            ok = pos + size <= n
            at = np.where(ok, pos, 0)  # the block [pos, pos + size) exists where ok
            # np.maximum propagates NaN: a block holding a missing sample never passes
            new_high = np.maximum(high, highs[level][at])
            new_low = np.minimum(low, lows[level][at])
            with np.errstate(invalid="ignore"):
                ok &= new_high - new_low <= tol[c]
            pos = np.where(ok, pos + size, pos)
            high = np.where(ok, new_high, high)
            low = np.where(ok, new_low, low)
        ends = np.minimum(ends, pos)
    return ends


def stillness(
    t: np.ndarray, signals: Sequence[Signal], min_duration: float = MIN_DURATION
) -> Stillness:
    """The still windows of a stream, by the rule of the module doc, and its longest still stretch.

    Args:
        t: (N,) sample times [s], non-decreasing.
        signals: ``(values, threshold)`` pairs: (N, k) values (or (N,)), NaN for a missing
            sample, and the largest peak-to-peak range [their unit] of each component.
        min_duration: shortest window [s] (first to last sample time).

    Returns:
        The windows and the longest still stretch.

    Raises:
        InvalidValueError: times that are not finite and non-decreasing, a signal of another
            length, a threshold or ``min_duration`` that is not finite and > 0.
    """
    times = _times(t)
    if not (float(min_duration) > 0 and np.isfinite(min_duration)):
        raise InvalidValueError("min_duration", min_duration, "a finite duration > 0 [s]")
    x, tol = _stack(signals, len(times))
    if not len(times):
        return Stillness((), 0.0, (float("nan"), float("nan")))
    ends = _farthest_ends(x, tol)
    starts = np.arange(len(times))
    free = np.ones(len(times), dtype=bool)  # samples in no chosen window
    limit = np.full(len(times), len(times))  # each start's first sample of a later window
    windows: list[tuple[int, int]] = []
    longest, longest_at = 0.0, (float(times[0]), float(times[0]))
    while True:
        stop = np.minimum(ends, limit)
        spans = np.where(free & (stop > starts), times[np.maximum(stop - 1, 0)] - times, -np.inf)
        i = int(np.argmax(spans))
        if not windows and spans[i] > 0:
            longest, longest_at = float(spans[i]), (float(times[i]), float(times[stop[i] - 1]))
        if spans[i] < min_duration:
            break
        windows.append((i, int(stop[i])))
        free[i : stop[i]] = False
        limit[:i] = np.minimum(limit[:i], i)
    return Stillness(tuple(sorted(windows)), longest, longest_at)


def still_windows(
    t: np.ndarray, signals: Sequence[Signal], min_duration: float = MIN_DURATION
) -> list[tuple[int, int]]:
    """The still windows of a stream as half-open sample ranges ``(start, stop)``
    (:func:`stillness`, whose arguments it takes)."""
    return list(stillness(t, signals, min_duration).windows)


def orientation_signal(quaternions: np.ndarray) -> np.ndarray:
    """(N, 4) the doubled unit quaternions, signs made continuous (each sample in the hemisphere
    of the one before), for the stillness rule (module doc).

    Args:
        quaternions: (N, 4) quaternions, scalar last (any norm > 0; NaN rows: missing samples).
    """
    q = np.array(quaternions, dtype=float)
    if q.ndim != 2 or q.shape[1:] != (4,):
        raise InvalidValueError("quaternions", f"shape {q.shape}", "(N, 4) quaternions xyzw")
    with np.errstate(invalid="ignore", divide="ignore"):  # a zero quaternion: NaN, missing
        q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[~np.isfinite(q).all(axis=1)] = np.nan
    previous = None
    for row in q:
        if np.isnan(row).any():
            continue
        if previous is not None and row @ previous < 0:
            row *= -1.0
        previous = row
    return 2.0 * q


def mean_quaternion(quaternions: np.ndarray) -> np.ndarray:
    """(4,) the mean rotation of unit quaternions, scalar last, ``w >= 0``: the eigenvector of the
    largest eigenvalue of ``sum q q^T`` (Markley et al., "Averaging quaternions", 2007), which
    minimises the sum of squared chordal distances of the rotation matrices and ignores the sign
    of each quaternion.

    Args:
        quaternions: (n, 4) quaternions, scalar last, n >= 1 (normalised first).
    """
    q = np.asarray(quaternions, dtype=float)
    if q.ndim != 2 or q.shape[1:] != (4,) or not len(q) or not np.isfinite(q).all():
        raise InvalidValueError("quaternions", f"shape {q.shape}", "(n >= 1, 4) finite xyzw")
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    _, vectors = np.linalg.eigh(q.T @ q)
    mean = vectors[:, -1]
    return mean if mean[3] >= 0 else -mean


def _speed(t: np.ndarray, x: np.ndarray, tol: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint times (N-1,) and speeds (N-1,) in thresholds per second, missing samples dropped."""
    keep = ~np.isnan(x).any(axis=1)
    t, x = t[keep], x[keep]
    dt = np.diff(t)
    ok = dt > 0
    speed = np.linalg.norm(np.diff(x, axis=0)[ok] / tol, axis=1) / dt[ok]
    return 0.5 * (t[1:] + t[:-1])[ok], speed


def motion_lag(
    t_a: np.ndarray,
    signals_a: Sequence[Signal],
    t_b: np.ndarray,
    signals_b: Sequence[Signal],
    search: float,
) -> float:
    """The lag [s] of stream b's clock behind stream a's: b's time of an event minus a's.

    Each stream's speed (the norm of its signals' rates, each in its thresholds per second) is
    compressed to ``log(1 + speed / (LAG_FLOOR median))`` (the median of its nonzero speeds;
    :data:`LAG_FLOOR`) and resampled on a grid of :data:`LAG_STEP`; the lag maximises the
    cross-correlation of the two (centred) within ``+-search``, refined by a parabola through the
    peak. Both streams see the same moves and stops, so their speeds rise and fall together. The
    platform's speed is not the joints' times a constant (the Jacobian varies along a move); the
    logarithm weighs the starts and stops, where it nearly is. Expect the lag to a millisecond or
    two (the tests' simulated runs of the 3-PRRU: within 1.8 ms), a small part of a still window.

    Args:
        t_a, t_b: (N_a,), (N_b,) sample times [s], non-decreasing.
        signals_a, signals_b: the streams' signals (:func:`stillness`).
        search: largest lag considered [s], > 0.

    Returns:
        The lag [s]; NaN when the streams share less than ``4 search`` of time (b must cover a's
        stretch at every lag) or do not move.

    Raises:
        InvalidValueError: bad times, signals or ``search``.
    """
    if not (float(search) > 0 and np.isfinite(search)):
        raise InvalidValueError("search", search, "a finite duration > 0 [s]")
    ta, tb = _times(t_a), _times(t_b)
    mid_a, speed_a = _speed(ta, *_stack(signals_a, len(ta)))
    mid_b, speed_b = _speed(tb, *_stack(signals_b, len(tb)))
    if len(mid_a) < 2 or len(mid_b) < 2:
        return float("nan")
    # a on the times where b is known at every lag: no padding, which would favour the lags
    # that overlap the recordings most
    steps = round(search / LAG_STEP)
    start = max(mid_a[0], mid_b[0] + steps * LAG_STEP)
    stop = min(mid_a[-1], mid_b[-1] - steps * LAG_STEP)
    if stop - start < 2 * search:
        return float("nan")
    grid = start + LAG_STEP * np.arange(int((stop - start) / LAG_STEP))
    wide = start + LAG_STEP * np.arange(-steps, len(grid) + steps)
    if not (speed_a.any() and speed_b.any()):
        return float("nan")
    # compressed (LAG_FLOOR): the rises and falls at the stops weigh more, where the platform's
    # speed is the joints' times a constant; the plain speed's peaks mid-move carry the
    # Jacobian's change along the move and bias the lag by milliseconds
    a = np.log1p(np.interp(grid, mid_a, speed_a) / (LAG_FLOOR * np.median(speed_a[speed_a > 0])))
    b = np.log1p(np.interp(wide, mid_b, speed_b) / (LAG_FLOOR * np.median(speed_b[speed_b > 0])))
    a, b = a - a.mean(), b - b.mean()  # b's constant then adds sum(a) = 0 at every lag
    if not (a.any() and b.any()):
        return float("nan")
    size = 1 << int(np.ceil(np.log2(len(wide) + len(grid))))
    corr = np.fft.irfft(np.conj(np.fft.rfft(a, size)) * np.fft.rfft(b, size), size)
    lags = corr[: 2 * steps + 1]  # sum_n a[n] b[n + k]: lag (k - steps) LAG_STEP
    k = int(np.argmax(lags))
    shift = 0.0
    if 0 < k < len(lags) - 1:
        left, mid, right = lags[k - 1], lags[k], lags[k + 1]
        curvature = left - 2 * mid + right
        shift = 0.5 * (left - right) / curvature if curvature < 0 else 0.0
    return float((k - steps + shift) * LAG_STEP)


def common_windows(
    t_a: np.ndarray,
    windows_a: Sequence[tuple[int, int]],
    t_b: np.ndarray,
    windows_b: Sequence[tuple[int, int]],
    min_duration: float = MIN_DURATION,
) -> list[tuple[float, float]]:
    """For each window of stream a, its longest overlap with a window of b [s, a's clock] when
    that lasts ``min_duration``, in time order: one interval per window of a at most (a window of
    b split by a missing sample gives its longer part). Give ``t_b`` on a's clock (minus the lag).

    Args:
        t_a, t_b: (N_a,), (N_b,) sample times [s].
        windows_a, windows_b: half-open sample ranges (:func:`still_windows`).
        min_duration: shortest overlap [s].
    """
    out = []
    for i, j in windows_a:
        overlaps = [
            (max(float(t_a[i]), float(t_b[k])), min(float(t_a[j - 1]), float(t_b[m - 1])))
            for k, m in windows_b
        ]
        best = max(overlaps, key=lambda w: w[1] - w[0], default=(0.0, -np.inf))
        if best[1] - best[0] >= min_duration:
            out.append(best)
    return out


def in_interval(t: np.ndarray, interval: tuple[float, float]) -> np.ndarray:
    """(N,) the samples of times ``t`` [s] inside a closed interval [s]."""
    times = np.asarray(t, dtype=float)
    return (times >= interval[0]) & (times <= interval[1])


__all__ = [
    "LAG_FLOOR",
    "LAG_STEP",
    "MIN_DURATION",
    "STILL_JOINTS",
    "STILL_MARKERS",
    "STILL_ORIENTATION",
    "STILL_POSITION",
    "Signal",
    "Stillness",
    "common_windows",
    "in_interval",
    "mean_quaternion",
    "motion_lag",
    "orientation_signal",
    "still_windows",
    "stillness",
]
