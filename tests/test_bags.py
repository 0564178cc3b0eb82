"""Tests of :mod:`prru_pin.formats.bags`: ROS 2 bags written with rosbags from a simulated run of
the shipped 3-PRRU import to the poses they recorded, and calibrate as well as the simulated CSV."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("rosbags", reason="the recorders extra (rosbags) is not installed")

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from prru_pin import calibration as cal
from prru_pin.exceptions import (
    InvalidValueError,
    OutputExistsError,
    RecordingError,
)
from prru_pin.formats.bags import import_bag, write_recording_csv
from prru_pin.formats.measurements import read_measurements, write_measurements
from prru_pin.kinematics import solve_forward_kinematics_batch
from prru_pin.measures import PointMeasurement

TS = get_typestore(Stores.ROS2_HUMBLE)
T = TS.types
#: The recording's clock: seconds since 1970 of its first sample (stamps as a driver writes them).
EPOCH = 1_766_000_000
RATE_JOINTS, RATE_MEASURE = 100.0, 120.0  # [Hz]
#: The tracker's clock is this far behind the controller's [s] (its stamps are later).
OFFSET = 0.004
NOISE_JOINTS = 5e-6  # encoder noise per sample [m]
NOISE_POSITION, NOISE_ORIENTATION = 10e-6, 20e-6  # the tracker's, per sample [m], [rad]
TOPICS = {"pose": "/tracker/pose", "point": "/tracker/point"}


# ---------------------------------------------------------------------- a simulated recording
def _timeline(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(n,) start and (n,) end [s] of each still dwell; moves between them."""
    dwell = rng.uniform(0.8, 1.2, n)
    move = rng.uniform(0.6, 1.0, n)
    start = np.concatenate([[0.0], np.cumsum(dwell + move)[:-1]])
    return start, start + dwell


def _joint_path(t: np.ndarray, acts: np.ndarray, start: np.ndarray, end: np.ndarray):
    """(N, n_act) actuators at times t: still at pose k, a cosine-profile joint move to k + 1."""
    k = np.clip(np.searchsorted(start, t, side="right") - 1, 0, len(acts) - 1)
    nxt = np.minimum(k + 1, len(acts) - 1)
    span = np.where(nxt > k, start[nxt] - end[k], 1.0)
    u = np.clip((t - end[k]) / span, 0.0, 1.0)
    s = 0.5 * (1.0 - np.cos(np.pi * u))
    return acts[k] + s[:, None] * (acts[nxt] - acts[k])


def _readings(sim: cal.Simulation, q: np.ndarray, kind, rng) -> np.ndarray:
    """(N, width) noisy readings of the true robot at actuators q."""
    fks = solve_forward_kinematics_batch(sim.truth, q)
    clean = [kind.predict(sim.device_M_base * fk.oMplatform) for fk in fks]
    return np.array([kind.add_noise(v, rng, NOISE_POSITION, NOISE_ORIENTATION) for v in clean])


def _stamp(t: float):
    ns = round((EPOCH + t) * 1e9)
    return T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)


def _header(t: float, frame: str = "tracker"):
    return T["std_msgs/msg/Header"](stamp=_stamp(t), frame_id=frame)


def _joint_state(t, names, q):
    empty = np.zeros(0)
    return T["sensor_msgs/msg/JointState"](
        header=_header(t, ""), name=list(names), position=np.asarray(q), velocity=empty,
        effort=empty,
    )  # fmt: skip


def _pose(p, quat):
    g = "geometry_msgs/msg/"
    return T[g + "Pose"](
        position=T[g + "Point"](x=p[0], y=p[1], z=p[2]),
        orientation=T[g + "Quaternion"](x=quat[0], y=quat[1], z=quat[2], w=quat[3]),
    )


def _transform(t, v, child):
    g = "geometry_msgs/msg/"
    tf = T[g + "Transform"](
        translation=T[g + "Vector3"](x=v[0], y=v[1], z=v[2]),
        rotation=T[g + "Quaternion"](x=v[3], y=v[4], z=v[5], w=v[6]),
    )
    return T[g + "TransformStamped"](header=_header(t), child_frame_id=child, transform=tf)


def _message(msgtype: str, t: float, v: np.ndarray):
    """A measurement message of a type at stamp t [s] with reading v (7 or 3 values)."""
    g = "geometry_msgs/msg/"
    if msgtype == "PoseStamped":
        return T[g + msgtype](header=_header(t), pose=_pose(v[:3], v[3:]))
    if msgtype == "PoseWithCovarianceStamped":
        pose = T[g + "PoseWithCovariance"](pose=_pose(v[:3], v[3:]), covariance=np.zeros(36))
        return T[g + msgtype](header=_header(t), pose=pose)
    if msgtype == "TransformStamped":
        return _transform(t, v, "platform")
    if msgtype == "TFMessage":  # the platform and a second tracked body in one message
        other = np.r_[v[:3] + 0.5, v[3:]]
        transforms = [_transform(t, v, "platform"), _transform(t, other, "tool_rack")]
        return T["tf2_msgs/msg/TFMessage"](transforms=transforms)
    return T[g + "PointStamped"](header=_header(t), point=T[g + "Point"](x=v[0], y=v[1], z=v[2]))


def _full_type(msgtype: str) -> str:
    return ("tf2_msgs/msg/" if msgtype == "TFMessage" else "geometry_msgs/msg/") + msgtype


def write_bag(path: Path, topics: dict, storage=StoragePlugin.SQLITE3) -> Path:
    """A bag of topic -> (message type, [(receive time [s], message)]), written in receive order."""
    items = []
    with Writer(path, version=9, storage_plugin=storage) as writer:
        for topic, (msgtype, messages) in topics.items():
            connection = writer.add_connection(topic, msgtype, typestore=TS)
            items += [(t, topic, msgtype, connection, m) for t, m in messages]
        for t, _, msgtype, connection, msg in sorted(items, key=lambda x: (x[0], x[1])):
            writer.write(connection, round((EPOCH + t) * 1e9), TS.serialize_cdr(msg, msgtype))
    return path


def _recording(clm, sim, seed: int, msgtypes=("PoseStamped",), offset=OFFSET) -> dict:
    """The topics of a time-continuous run through the simulation's poses: JointState at 100 Hz
    on the controller's clock, each measurement type at 120 Hz stamped on the tracker's clock
    (``offset`` s later), received 1-3 ms after their stamps."""
    rng = np.random.default_rng(seed)
    acts = sim.measurements.actuators
    start, end = _timeline(len(acts), rng)
    stop = end[-1]
    tj = np.arange(0.0, stop, 1 / RATE_JOINTS)
    qj = _joint_path(tj, acts, start, end) + rng.normal(0, NOISE_JOINTS, (len(tj), acts.shape[1]))
    topics = {
        "/joint_states": (
            "sensor_msgs/msg/JointState",
            [
                (
                    t + rng.uniform(1e-3, 3e-3),
                    _joint_state(t, [*clm.actuated_joints, "gripper"], [*q, 0.0]),
                )
                for t, q in zip(tj, qj, strict=True)
            ],
        )
    }
    tm = np.arange(0.013, stop, 1 / RATE_MEASURE)  # true times of the tracker's samples
    q_at = _joint_path(tm, acts, start, end)
    for msgtype in msgtypes:
        kind = PointMeasurement() if msgtype == "PointStamped" else sim.measurements.kind
        values = _readings(sim, q_at, kind, rng)
        topic = "/tracker/point" if msgtype == "PointStamped" else f"/tracker/{msgtype.lower()}"
        topics[topic] = (
            _full_type(msgtype),
            [
                (t + offset + rng.uniform(1e-3, 3e-3), _message(msgtype, t + offset, v))
                for t, v in zip(tm, values, strict=True)
            ],
        )
    return topics


# --------------------------------------------------------------------------------- the tests
@pytest.fixture(scope="module")
def sim(clm) -> cal.Simulation:
    """30 poses of a true 3-PRRU (1 mm / 1 mrad placement errors) seen by a tracker."""
    return cal.simulate(clm, 30, seed=3)


@pytest.fixture(scope="module")
def bag(clm, sim, tmp_path_factory) -> Path:
    return write_bag(tmp_path_factory.mktemp("bag") / "run", _recording(clm, sim, seed=5))


def _check_recovered(imported, truth, n_min: int, oriented: bool = True) -> None:
    """The rows are the simulated poses to the noise of their means: 5 sigma of a mean of at
    least n_min samples (the importer's error is the averaging noise alone)."""
    meas = imported.measurements
    assert meas.n == truth.n
    scale = 5 / math.sqrt(n_min)
    np.testing.assert_allclose(meas.actuators, truth.actuators, rtol=0, atol=scale * NOISE_JOINTS)
    np.testing.assert_allclose(
        meas.values[:, :3], truth.values[:, :3], rtol=0, atol=scale * NOISE_POSITION
    )
    if oriented:
        for got, want in zip(meas.values, truth.values, strict=True):
            dR = (
                pin.Quaternion(*want[[6, 3, 4, 5]]).matrix().T
                @ pin.Quaternion(*got[[6, 3, 4, 5]]).matrix()
            )
            assert np.linalg.norm(pin.log3(dR)) < scale * NOISE_ORIENTATION * math.sqrt(3)


def test_bag_poses_are_the_simulated_ones(clm, sim, bag):
    imported = import_bag(bag, clm, measure_topic="/tracker/posestamped")
    # 0.8 s dwells at 100 Hz (joints) and 120 Hz (tracker), less the settling within the threshold
    assert imported.samples.min() >= 60
    _check_recovered(imported, sim.truth_measurements, int(imported.samples.min()))
    # the lag of the tracker's clock: the motion-matched estimate within 2 ms of the truth
    # (measured +4.8 ms for 4 ms: the platform's speed is not the joints' times a constant)
    assert abs(imported.lag - OFFSET) < 2e-3, imported.lag
    assert f"{imported.lag * 1e3:+.2f} ms" in imported.summary
    assert "ignored: gripper" in imported.summary
    doc = imported.to_dict()
    assert doc["rows"] == sim.measurements.n and doc["lag_s"] == imported.lag
    assert doc["kind"] == imported.measurements.kind.name and doc["inputs"] == [str(bag)]
    assert np.all(np.diff(imported.intervals, axis=1) >= 0.5)


def test_imported_bag_calibrates_as_well_as_the_simulated_csv(clm, sim, bag, tmp_path):
    """Both files calibrate (level full); held-out mean position error over 30 other poses of
    the true robot: the import's at most half the simulated CSV's (one reading per row), its
    rows being means of >= 82 samples (measured 1.04 um against 5.53 um)."""
    imported = import_bag(bag, clm, measure_topic="/tracker/posestamped")
    from_bag = read_measurements(write_recording_csv(imported, tmp_path / "bag.csv"), clm)
    from_sim = read_measurements(write_measurements(tmp_path / "sim.csv", sim.measurements), clm)
    assert any("t_start" in note for note in from_bag.notes)  # the extra columns: not used
    held = cal.simulate(
        clm, 30, seed=11, truth=sim.truth, device_M_base=sim.device_M_base,
        params_true=sim.params_true,
    )  # fmt: skip
    errors = {}
    for name, meas in (("bag", from_bag), ("sim", from_sim)):
        res = cal.calibrate(clm, meas, level="full")
        assert res.fit.converged
        errors[name] = (
            cal.pose_errors(res.model, held.truth_measurements, res.device_M_base)
            .summary()
            .mean_position
        )
    assert errors["bag"] <= 0.5 * errors["sim"], errors


MSGTYPES = (
    "PoseStamped",
    "PoseWithCovarianceStamped",
    "TransformStamped",
    "TFMessage",
    "PointStamped",
)


@pytest.fixture(scope="module")
def small(clm) -> cal.Simulation:
    return cal.simulate(clm, 6, seed=8)


@pytest.fixture(scope="module")
def every_type(clm, small, tmp_path_factory) -> Path:
    """A bag with one topic of each measurement type, and topics the importer refuses."""
    topics = _recording(clm, small, seed=9, msgtypes=MSGTYPES)
    late = _recording(clm, small, seed=9, offset=0.2)["/tracker/posestamped"]
    renamed = [
        (t, _joint_state(t, [f"arm/{n}" for n in m.name], m.position))
        for t, m in topics["/joint_states"][1]
    ]
    string = T["std_msgs/msg/String"](data="hello")
    topics |= {
        "/late/pose": late,
        "/renamed/joint_states": ("sensor_msgs/msg/JointState", renamed),
        "/chatter": ("std_msgs/msg/String", [(0.5, string)]),
    }
    return write_bag(tmp_path_factory.mktemp("types") / "run", topics)


@pytest.mark.parametrize(
    ("msgtype", "frame"),
    [
        ("PoseStamped", None),
        ("PoseWithCovarianceStamped", None),
        ("TransformStamped", None),
        ("TFMessage", "platform"),
        ("PointStamped", None),
    ],
    ids=["pose", "pose-covariance", "transform", "tf-child-frame", "point"],
)
def test_every_measurement_type(clm, small, every_type, msgtype, frame):
    topic = "/tracker/point" if msgtype == "PointStamped" else f"/tracker/{msgtype.lower()}"
    imported = import_bag(every_type, clm, measure_topic=topic, frame=frame)
    oriented = msgtype != "PointStamped"
    truth = small.truth_measurements
    if not oriented:  # the point kind reads the measured frame's origin: the pose's position
        truth = cal.simulate(
            clm, actuators=truth.actuators, truth=small.truth, measure=PointMeasurement(),
            device_M_base=small.device_M_base,
        ).truth_measurements  # fmt: skip
    assert isinstance(imported.measurements.kind, type(truth.kind))
    _check_recovered(imported, truth, int(imported.samples.min()), oriented)
    if frame:
        assert "other child frames ignored: tool_rack" in imported.summary


def test_mcap_storage(clm, small, tmp_path):
    path = write_bag(tmp_path / "run", _recording(clm, small, seed=9), StoragePlugin.MCAP)
    assert (path / "run.mcap").is_file()
    imported = import_bag(path, clm, measure_topic="/tracker/posestamped")
    _check_recovered(imported, small.truth_measurements, int(imported.samples.min()))


@pytest.mark.parametrize(
    ("options", "error", "match"),
    [
        (
            {"measure_topic": "/tracker/pose"},
            RecordingError,
            r"no topic '/tracker/pose' \(closest: .*\); the bag's topics: /chatter "
            r"\(std_msgs/msg/String\), ",
        ),
        (
            {"measure_topic": "/chatter"},
            RecordingError,
            r"topic '/chatter' holds std_msgs/msg/String messages; expected "
            r"geometry_msgs/msg/PoseStamped, ",
        ),
        (
            {"measure_topic": "/tracker/tfmessage"},
            RecordingError,
            r"several child frames \(platform, tool_rack\): choose one",
        ),
        (
            {"measure_topic": "/tracker/tfmessage", "frame": "tool0"},
            RecordingError,
            r"no transform of child frame 'tool0'; its child frames: platform, tool_rack",
        ),
        (
            {"measure_topic": "/tracker/posestamped", "frame": "platform"},
            InvalidValueError,
            r"frame = 'platform' is invalid; expected None: .* names no child frame",
        ),
        (
            {"measure_topic": "/tracker/posestamped", "joints_topic": "/renamed/joint_states"},
            RecordingError,
            r"'limb1_p' is missing \(closest name in the bag: 'arm/limb1_p', ",
        ),
        (
            {"measure_topic": "/late/pose"},
            RecordingError,
            # 200 ms found within 5 ms
            r"clock is \+(19[5-9]|20[0-4])\.\d ms behind the joints' .* max_offset = 50 ms",
        ),
        (
            {"measure_topic": "/tracker/posestamped", "position_threshold": 1e-6},
            RecordingError,
            r"no still window: .*position 1e-06 m.*; longest still stretch: joints \d\.\d+ s",
        ),
        (
            {"measure_topic": "/tracker/posestamped", "min_duration": -1.0},
            InvalidValueError,
            r"min_duration = -1.0 is invalid; expected a finite value > 0",
        ),
    ],
    ids=[
        "missing-topic",
        "unknown-type",
        "tf-without-frame",
        "tf-unknown-frame",
        "frame-of-a-pose",
        "missing-actuator",
        "clock-offset",
        "no-still-window",
        "bad-duration",
    ],
)
def test_refusals(clm, every_type, options, error, match):
    with pytest.raises(error, match=match):
        import_bag(every_type, clm, **options)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda p: p / "absent", r"absent: no such file or folder"),
        (lambda p: (p / "notes.txt").write_text("hello") and p / "notes.txt", r"not a ROS bag"),
        (lambda p: p, r"not a ROS bag rosbags can read"),
    ],
    ids=["missing", "text-file", "folder-without-metadata"],
)
def test_not_a_bag(clm, tmp_path, make, match):
    with pytest.raises(RecordingError, match=match):
        import_bag(make(tmp_path), clm, measure_topic="/tracker/pose")


def test_the_csv_is_never_written_over_or_partly(clm, every_type, tmp_path):
    out = tmp_path / "poses.csv"
    out.write_text("kept\n")
    imported = import_bag(every_type, clm, measure_topic="/tracker/posestamped")
    with pytest.raises(OutputExistsError, match=r"poses.csv exists"):
        write_recording_csv(imported, out)
    assert out.read_text() == "kept\n"
    with pytest.raises(RecordingError):  # a refused import leaves nothing behind
        import_bag(every_type, clm, measure_topic="/chatter")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["poses.csv"]
    write_recording_csv(imported, out, force=True)
    assert read_measurements(out, clm).n == imported.measurements.n


def test_unstamped_messages_use_the_receive_times(clm, small, tmp_path):
    """A driver that leaves header stamps at zero: the bag's receive times (the stamps plus 1-3
    ms of transport) are used, noted, and the rows still come back."""
    topics = _recording(clm, small, seed=9)
    msgtype, messages = topics["/tracker/posestamped"]
    unstamped = []
    for received, msg in messages:
        pose = msg.pose
        values = [pose.position.x, pose.position.y, pose.position.z]
        values += [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
        unstamped.append((received, _message("PoseStamped", -EPOCH, np.array(values))))
    topics["/tracker/posestamped"] = (msgtype, unstamped)
    imported = import_bag(
        write_bag(tmp_path / "run", topics), clm, measure_topic="/tracker/posestamped"
    )
    assert "/tracker/posestamped: messages without header stamps" in imported.summary
    _check_recovered(imported, small.truth_measurements, int(imported.samples.min()))
    # the offset plus the mean transport delay (2 ms), within the estimate's 2 ms (measured
    # +6.1 ms)
    assert abs(imported.lag - (OFFSET + 2e-3)) < 2e-3, imported.lag
