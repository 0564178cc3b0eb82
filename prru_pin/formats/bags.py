"""ROS 2 bags to the measurement CSV: static poses found where the robot stood still.

:func:`import_bag` reads a bag (a rosbag2 folder or file, sqlite3 or mcap storage; whatever
`rosbags <https://gitlab.com/ternaris/rosbags>`_ reads, ROS 1 bags included; the ``recorders``
extra) with two topics:

- the joints: ``sensor_msgs/msg/JointState``, joints by name, mapped to the model's actuated
  joints (other names ignored and noted; a message without every actuator skipped and counted);
- the measurement, in the device frame: ``geometry_msgs/msg/PoseStamped``,
  ``PoseWithCovarianceStamped`` or ``TransformStamped`` (a pose), ``tf2_msgs/msg/TFMessage`` (a
  topic such as ``/tf``: the transforms whose child frame is ``frame``), or ``PointStamped`` (one
  point, the ``position`` kind).

Times are the messages' header stamps (the sensors' clocks); a topic whose stamps are zero (an
unstamped driver) uses the bag's receive times, with a note. The two clocks are aligned by the
lag that best matches the two streams' motion (:func:`prru_pin.formats.stillness.motion_lag`,
searched within ``max(10 max_offset, 1 s)``); a lag beyond ``max_offset`` is refused with its
figure.

Each still window of the joints (:mod:`prru_pin.formats.stillness`: every joint within
:data:`~prru_pin.formats.stillness.STILL_JOINTS` peak to peak) that overlaps a still window of the
measurement (position within :data:`~prru_pin.formats.stillness.STILL_POSITION`, orientation within
:data:`~prru_pin.formats.stillness.STILL_ORIENTATION`) for at least ``min_duration`` becomes one
row: the mean of the joints and of the measurement over the overlap (the orientation by
:func:`prru_pin.formats.stillness.mean_quaternion`). Every refusal is one :class:`RecordingError`
line, raised before anything is written; :func:`write_recording_csv` writes the rows (all or
nothing).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import InvalidValueError, RecordingError
from ..measures import MeasurementKind, Measurements, PointMeasurement, PoseMeasurement
from ..model import ClosedLoopModel
from ..outputs import PathLike, write_outputs
from .measurements import measurements_csv
from .reduction import close_matches
from .stillness import (
    MIN_DURATION,
    STILL_JOINTS,
    STILL_ORIENTATION,
    STILL_POSITION,
    Signal,
    Stillness,
    common_windows,
    in_interval,
    mean_quaternion,
    motion_lag,
    orientation_signal,
    stillness,
)

JOINT_STATE = "sensor_msgs/msg/JointState"
#: Message types of the measurement topic -> whether they carry an orientation (a pose).
MEASURE_TYPES = {
    "geometry_msgs/msg/PoseStamped": True,
    "geometry_msgs/msg/PoseWithCovarianceStamped": True,
    "geometry_msgs/msg/TransformStamped": True,
    "tf2_msgs/msg/TFMessage": True,
    "geometry_msgs/msg/PointStamped": False,
}
#: Default largest clock offset between the two topics [s]: a few ms is normal (driver latency,
#: NTP-synchronised PCs); 50 ms is a tenth of the shortest still window by default, beyond which a
#: window's edges would mix moving samples in.
MAX_OFFSET = 0.05
#: The lag search spans this many times ``max_offset`` (at least :data:`_MIN_SEARCH`), so that a
#: lag beyond the bound is measured, not clipped, before it is refused.
_SEARCH_FACTOR = 10.0
_MIN_SEARCH = 1.0  # [s]


@dataclass(frozen=True)
class RecordingImport:
    """Measurements imported from a recording (a bag, or a C3D file with a joint CSV).

    Attributes:
        measurements: one row per still window, SI units, actuators in ``clm.actuated_joints``
            order; ``notes`` say what was read, skipped and measured.
        intervals: (m, 2) [s] each row's window (first, last time) on the joints' clock.
        samples: (m, 2) the joint samples and measurement samples averaged into each row.
        lag: the measurement's clock behind the joints' [s] (its times minus the lag are on the
            joints' clock); NaN when the streams do not move enough to measure it (taken 0).
        inputs: the files read (no output may be one of them).
    """

    measurements: Measurements
    intervals: np.ndarray
    samples: np.ndarray
    lag: float
    inputs: tuple[str, ...]

    @property
    def summary(self) -> str:
        """One line per note of the import."""
        return "\n".join(self.measurements.notes)

    def to_dict(self) -> dict[str, object]:
        """The import as JSON-ready values (``--json``): rows, kind, lag [s], windows [s], the
        samples averaged, the inputs and the notes."""
        return {
            "rows": self.measurements.n,
            "kind": self.measurements.kind.name,
            "lag_s": None if math.isnan(self.lag) else self.lag,
            "windows_s": self.intervals.tolist(),
            "samples": self.samples.tolist(),
            "inputs": list(self.inputs),
            "notes": list(self.measurements.notes),
        }

    def csv_text(self) -> str:
        """The measurement CSV (:func:`prru_pin.formats.measurements.measurements_csv`) with four
        more columns, noted as not used when read: ``t_start``, ``t_stop`` [s] (``intervals``),
        ``joint_samples``, ``measure_samples`` (``samples``)."""
        return measurements_csv(
            self.measurements,
            extra_columns={
                "t_start": self.intervals[:, 0],
                "t_stop": self.intervals[:, 1],
                "joint_samples": self.samples[:, 0],
                "measure_samples": self.samples[:, 1],
            },
        )


def write_recording_csv(imported: RecordingImport, path: PathLike, *, force: bool = False) -> Path:
    """Write an import's measurement CSV (:meth:`RecordingImport.csv_text`) through
    :func:`prru_pin.outputs.write_outputs`: atomically, never onto the recording itself.

    Raises:
        OutputExistsError: the file exists and ``force`` is false.
        OutputPathError: a refused path (one of the inputs, a folder, a device, no folder).
    """
    if not isinstance(imported, RecordingImport):
        raise InvalidValueError("imported", type(imported).__name__, "a RecordingImport")
    return write_outputs({path: imported.csv_text()}, force=force, inputs=imported.inputs)[0]


# ---------------------------------------------------------------------------------- bag reading
@dataclass(frozen=True)
class _Stream:
    times: np.ndarray  # (N,) int64 [ns], sorted
    values: np.ndarray  # (N, k)
    notes: tuple[str, ...]


def _open(bag: PathLike) -> Any:
    """An open rosbags AnyReader; its import and opening errors as RecordingError."""
    source = str(bag)
    try:
        from rosbags.highlevel import AnyReader, AnyReaderError
        from rosbags.typesys import Stores, get_typestore
    except ImportError as exc:
        raise RecordingError(
            source, f"reading ROS bags needs rosbags: pip install 'prru-pin[recorders]' ({exc})"
        ) from exc
    path = Path(bag)
    if not path.exists():
        raise RecordingError(source, "no such file or folder")
    # bags recorded without type definitions (sqlite3 before Iron) decode with Humble's types
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except (AnyReaderError, OSError, KeyError, ValueError) as exc:
        raise RecordingError(source, f"not a ROS bag rosbags can read ({exc})") from exc
    return reader


def bag_topics(bag: PathLike) -> dict[str, str]:
    """The topics of a bag with their message types (``/joint_states`` -> JointState's type).

    Raises:
        RecordingError: not a bag rosbags reads, or rosbags missing.
    """
    reader = _open(bag)
    try:
        return {name: str(info.msgtype) for name, info in reader.topics.items()}
    finally:
        reader.close()


def _topics_text(topics: dict[str, str]) -> str:
    return ", ".join(f"{name} ({kind})" for name, kind in sorted(topics.items())) or "none"


def _check_topic(topic: str, wanted: Sequence[str], topics: dict[str, str], source: str) -> str:
    if topic not in topics:
        close = close_matches(topic, sorted(topics))
        hint = f" (closest: {', '.join(close)})" if close else ""
        raise RecordingError(
            source, f"no topic {topic!r}{hint}; the bag's topics: {_topics_text(topics)}"
        )
    if topics[topic] not in wanted:
        raise RecordingError(
            source,
            f"topic {topic!r} holds {topics[topic]} messages; expected {', '.join(wanted)}",
        )
    return topics[topic]


def _messages(reader: Any, topic: str) -> Iterator[tuple[int, Any]]:
    """(receive time [ns], message) of a topic, in receive order."""
    connections = [c for c in reader.connections if c.topic == topic]
    for connection, received, raw in reader.messages(connections=connections):
        yield received, reader.deserialize(raw, connection.msgtype)


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)


def _times(stamps: list[int], received: list[int], topic: str) -> tuple[np.ndarray, list[str]]:
    """(N,) [ns] the header stamps, or the receive times when a stamp is zero; the note."""
    if all(stamps):
        return np.array(stamps, dtype=np.int64), []
    return np.array(received, dtype=np.int64), [
        f"{topic}: messages without header stamps; their receive times are used"
    ]


def _read_joints(reader: Any, topic: str, joints: Sequence[str], source: str) -> _Stream:
    """The actuators' positions (N, n_act) [m or rad] at their times [ns]."""
    stamps, received, rows, seen = [], [], [], set()
    skipped = 0
    for t, msg in _messages(reader, topic):
        by_name = dict(zip(msg.name, np.asarray(msg.position, dtype=float), strict=False))
        seen.update(msg.name)
        if not all(j in by_name for j in joints):
            skipped += 1
            continue
        stamps.append(_stamp(msg.header))
        received.append(t)
        rows.append([by_name[j] for j in joints])
    if not rows:
        missing = next((j for j in joints if j not in seen), joints[0])
        close = close_matches(missing, sorted(seen - set(joints)))
        raise RecordingError(
            source,
            f"{topic} has no message with every actuated joint of the model "
            f"({', '.join(joints)}): {missing!r} is missing"
            + (f" (closest name in the bag: {', '.join(map(repr, close))})" if close else "")
            + f"; the bag's joint names: {', '.join(sorted(seen)) or 'none'}",
        )
    times, notes = _times(stamps, received, topic)
    order = np.argsort(times, kind="stable")
    others = sorted(seen - set(joints))
    if others:
        notes.append(f"{topic}: joints not actuated in the model, ignored: {', '.join(others)}")
    if skipped:
        notes.append(f"{topic}: {skipped} message(s) without every actuator, skipped")
    return _Stream(times[order], np.array(rows)[order], tuple(notes))


def _poses_of(msg: Any, msgtype: str) -> Iterator[tuple[Any, str, Any, Any]]:
    """(header, child frame, translation, rotation or None) of each reading in a message."""
    if msgtype.endswith("/TFMessage"):
        for tf in msg.transforms:
            yield tf.header, tf.child_frame_id, tf.transform.translation, tf.transform.rotation
    elif msgtype.endswith("/TransformStamped"):
        yield msg.header, msg.child_frame_id, msg.transform.translation, msg.transform.rotation
    elif msgtype.endswith("/PoseWithCovarianceStamped"):
        yield msg.header, "", msg.pose.pose.position, msg.pose.pose.orientation
    elif msgtype.endswith("/PoseStamped"):
        yield msg.header, "", msg.pose.position, msg.pose.orientation
    else:  # PointStamped
        yield msg.header, "", msg.point, None


def _collect(
    reader: Any, topic: str, msgtype: str
) -> dict[str, list[tuple[int, int, str, list[float]]]]:
    """Readings by child frame ("" for messages without one): (stamp, receive time [ns], parent
    frame, values)."""
    by_child: dict[str, list[tuple[int, int, str, list[float]]]] = {}
    for t, msg in _messages(reader, topic):
        for header, child, p, r in _poses_of(msg, msgtype):
            values = [p.x, p.y, p.z] + ([] if r is None else [r.x, r.y, r.z, r.w])
            by_child.setdefault(child, []).append((_stamp(header), t, header.frame_id, values))
    return by_child


def _read_measure(reader: Any, topic: str, msgtype: str, frame: str | None, source: str) -> _Stream:
    """The readings (N, 7) poses or (N, 3) points at their times [ns]."""
    has_child = msgtype.endswith(("/TFMessage", "/TransformStamped"))
    if frame is not None and not has_child:
        raise InvalidValueError(
            "frame", frame, f"None: {topic} holds {msgtype}, which names no child frame"
        )
    by_child = _collect(reader, topic, msgtype)
    if frame is None and len(by_child) > 1:
        raise RecordingError(
            source,
            f"{topic} holds the transforms of several child frames "
            f"({', '.join(sorted(by_child))}): choose one (frame=..., --frame)",
        )
    child = frame if frame is not None else next(iter(by_child), "")
    rows = by_child.get(child, [])
    if not rows:
        frames = ", ".join(sorted(by_child)) or "none"
        what = f"no transform of child frame {frame!r}" if frame else "no message"
        raise RecordingError(source, f"{topic} has {what}; its child frames: {frames}")
    parents = sorted({parent for _, _, parent, _ in rows})
    if len(parents) > 1:
        raise RecordingError(
            source,
            f"{topic}: the readings of {child or 'the topic'} are in several frames "
            f"({', '.join(parents)}); a calibration needs one device frame",
        )
    times, notes = _times([r[0] for r in rows], [r[1] for r in rows], topic)
    order = np.argsort(times, kind="stable")  # /tf messages may arrive out of stamp order
    values = np.array([r[3] for r in rows])[order]
    others = sorted(set(by_child) - {child})
    notes.append(
        f"{topic}: {msgtype}"
        + (f", child frame {child!r}" if child else "")
        + f", in frame {parents[0]!r}"
        + (f" (other child frames ignored: {', '.join(others)})" if others else "")
    )
    return _Stream(times[order], values, tuple(notes))


# --------------------------------------------------------------------------------- the windows
def _check_thresholds(**values: float) -> None:
    for name, value in values.items():
        if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
            raise InvalidValueError(name, value, "a finite value > 0")


def _no_window(
    source: str, what: str, joints: Stillness, measure: Stillness, thresholds: str, min_duration
) -> RecordingError:
    def longest(s: Stillness) -> str:
        return f"{s.longest:.3g} s (t = {s.longest_at[0]:.3f} .. {s.longest_at[1]:.3f} s)"

    return RecordingError(
        source,
        f"no still window: {what} (thresholds, peak to peak: {thresholds}; at least "
        f"{min_duration:g} s); longest still stretch: joints {longest(joints)}, "
        f"{len(joints.windows)} window(s); measurement {longest(measure)}, "
        f"{len(measure.windows)} window(s)",
    )


def join_streams(
    t_joints: np.ndarray,
    joint_signals: Sequence[Signal],
    t_measure: np.ndarray,
    measure_signals: Sequence[Signal],
    *,
    min_duration: float,
    max_offset: float,
    source: str,
    thresholds: str,
) -> tuple[list[tuple[float, float]], float, list[str]]:
    """The common still windows of two streams [s, joints' clock], the lag [s] and the notes.

    The lag of the measurement's clock (:func:`prru_pin.formats.stillness.motion_lag`) is searched
    within ``max(10 max_offset, 1 s)`` and refused beyond ``max_offset``; when the streams do not
    move enough to show it, it is NaN and taken 0 (noted). Each still window of the joints gives at
    most one interval, its longest overlap with a still window of the measurement
    (:func:`prru_pin.formats.stillness.common_windows`).

    Args:
        t_joints: (N_j,) joint sample times [s].
        joint_signals: the joints' signals and thresholds
            (:func:`prru_pin.formats.stillness.stillness`).
        t_measure: (N_m,) measurement sample times [s, its own clock].
        measure_signals: the measurement's signals and thresholds.
        min_duration: shortest common window [s].
        max_offset: largest accepted lag [s].
        source: the recording, for the messages.
        thresholds: the thresholds as the messages show them.

    Returns:
        The intervals ``(start, stop)`` [s, joints' clock] in time order, the lag [s] (NaN: not
        measured), and the notes.

    Raises:
        RecordingError: a lag beyond ``max_offset``, or no common still window (the thresholds
            and each stream's longest still stretch in the message).
    """
    search = max(_SEARCH_FACTOR * max_offset, _MIN_SEARCH)
    lag = motion_lag(t_joints, joint_signals, t_measure, measure_signals, search)
    notes = []
    if math.isnan(lag):
        notes.append("clock offset between the streams not measured (too little motion): 0 s")
    elif abs(lag) > max_offset:
        raise RecordingError(
            source,
            f"the measurement's clock is {lag * 1e3:+.1f} ms behind the joints' (motion matched "
            f"within +-{search:g} s), more than max_offset = {max_offset * 1e3:g} ms: "
            "synchronise the clocks, or raise max_offset (--max-offset) if it is real",
        )
    else:
        notes.append(f"clock offset of the measurement behind the joints: {lag * 1e3:+.2f} ms")
    shift = 0.0 if math.isnan(lag) else lag
    joints = stillness(t_joints, joint_signals, min_duration)
    measure = stillness(t_measure - shift, measure_signals, min_duration)
    common = common_windows(
        t_joints, joints.windows, t_measure - shift, measure.windows, min_duration
    )
    if not common:
        what = "the joints and the measurement are never still together"
        raise _no_window(source, what, joints, measure, thresholds, min_duration)
    notes.append(
        f"{len(joints.windows)} still window(s) of the joints, {len(measure.windows)} of the "
        f"measurement, {len(common)} in common, one row each (thresholds, peak to peak: "
        f"{thresholds}; at least {min_duration:g} s)"
    )
    if len(common) < len(joints.windows):
        notes.append(
            f"{len(joints.windows) - len(common)} still window(s) of the joints without a "
            "measurement still as long (moving, or missing samples): no row"
        )
    return common, lag, notes


def _pose_rows(
    stream: _Stream, windows: Sequence[tuple[float, float]], shift: float, oriented: bool
) -> tuple[np.ndarray, np.ndarray]:
    """(m, width) mean readings over the windows, (m,) samples averaged."""
    rows, counts = [], []
    for window in windows:
        inside = in_interval(stream.times - shift, window)
        chunk = stream.values[inside]
        mean = chunk[:, :3].mean(axis=0)
        if oriented:
            mean = np.r_[mean, mean_quaternion(chunk[:, 3:7])]
        rows.append(mean)
        counts.append(int(inside.sum()))
    return np.array(rows), np.array(counts)


def import_bag(
    bag: PathLike,
    clm: ClosedLoopModel,
    *,
    joints_topic: str = "/joint_states",
    measure_topic: str,
    frame: str | None = None,
    joint_threshold: float = STILL_JOINTS,
    position_threshold: float = STILL_POSITION,
    orientation_threshold: float = STILL_ORIENTATION,
    min_duration: float = MIN_DURATION,
    max_offset: float = MAX_OFFSET,
) -> RecordingImport:
    """Static poses of a ROS 2 bag as measurements (module doc).

    Args:
        bag: the bag (a rosbag2 folder, its ``.db3`` / ``.mcap`` file, or a ROS 1 ``.bag``).
        clm: the model; its ``actuated_joints`` are looked up by name in the JointState messages.
        joints_topic: the ``sensor_msgs/msg/JointState`` topic.
        measure_topic: the measurement topic (:data:`MEASURE_TYPES`).
        frame: the child frame of a TFMessage or TransformStamped topic; None: its only one.
        joint_threshold: largest peak-to-peak range of every joint in a still window [m or rad].
        position_threshold: the same of each measured coordinate [m].
        orientation_threshold: the same of the orientation [rad]
            (:mod:`prru_pin.formats.stillness`).
        min_duration: shortest still window, common to both streams [s].
        max_offset: largest accepted clock offset between the topics [s].

    Returns:
        The import: its measurements of the pose (or ``position``) kind, the windows, the lag.

    Raises:
        RecordingError: not a bag, a missing topic (the bag's topics and types listed), a
            message type it does not read, an actuator no message names (the closest name
            given), several or no child frames, readings in several frames, a clock offset
            beyond ``max_offset``, no common still window (thresholds and longest stretches).
        InvalidValueError: a threshold, ``min_duration`` or ``max_offset`` that is not a finite
            value > 0, or a ``frame`` for a topic without child frames.
    """
    _check_thresholds(
        joint_threshold=joint_threshold,
        position_threshold=position_threshold,
        orientation_threshold=orientation_threshold,
        min_duration=min_duration,
        max_offset=max_offset,
    )
    source = str(bag)
    reader = _open(bag)
    try:
        topics = {name: str(info.msgtype) for name, info in reader.topics.items()}
        _check_topic(joints_topic, [JOINT_STATE], topics, source)
        msgtype = _check_topic(measure_topic, list(MEASURE_TYPES), topics, source)
        joints = _read_joints(reader, joints_topic, clm.actuated_joints, source)
        measure = _read_measure(reader, measure_topic, msgtype, frame, source)
    finally:
        reader.close()
    # one reference for both clocks, subtracted in integer ns: a float of seconds since 1970
    # resolves only 2.4e-7 s
    t0 = joints.times[0]
    tj, tm = (joints.times - t0) * 1e-9, (measure.times - t0) * 1e-9
    oriented = MEASURE_TYPES[msgtype]
    joint_signals = [(joints.values[:, j], joint_threshold) for j in range(joints.values.shape[1])]
    measure_signals: list[Signal] = [(measure.values[:, :3], position_threshold)]
    text = f"joints {joint_threshold:g}, position {position_threshold:g} m"
    if oriented:
        measure_signals.append((orientation_signal(measure.values[:, 3:7]), orientation_threshold))
        text += f", orientation {orientation_threshold:g} rad"
    windows, lag, notes = join_streams(
        tj, joint_signals, tm, measure_signals,
        min_duration=min_duration, max_offset=max_offset, source=source, thresholds=text,
    )  # fmt: skip
    shift = 0.0 if math.isnan(lag) else lag
    stream = _Stream(tm, measure.values, ())
    values, measure_counts = _pose_rows(stream, windows, shift, oriented)
    joint_counts = [int(in_interval(tj, w).sum()) for w in windows]
    actuators = np.array([joints.values[in_interval(tj, w)].mean(axis=0) for w in windows])
    kind: MeasurementKind = PoseMeasurement() if oriented else PointMeasurement()
    notes = [*joints.notes, *measure.notes, *notes, "times: seconds from the first joint sample"]
    meas = Measurements(actuators, values, kind, source, notes=tuple(notes))
    return RecordingImport(
        meas,
        np.array(windows),
        np.column_stack([joint_counts, measure_counts]),
        lag,
        (source,),
    )


__all__ = [
    "JOINT_STATE",
    "MAX_OFFSET",
    "MEASURE_TYPES",
    "RecordingImport",
    "bag_topics",
    "import_bag",
    "join_streams",
    "write_recording_csv",
]
