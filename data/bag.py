"""ROS bags, ROS 1 (``.bag``) and ROS 2 (a rosbag2 folder or an ``.mcap`` file), read and written with ``rosbags``
(the optional extra ``[ros]``): ``sensor_msgs/Imu`` samples in, a truth from ``geometry_msgs/PoseStamped``,
``nav_msgs/Odometry`` or a ``sensor_msgs/Imu`` orientation, and a track out as ``geometry_msgs/PoseStamped``."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from . import quat
from .imu_csv import si_samples
from .model import ImuSeq, InputError, Track, check_times

IMU_TYPE = "sensor_msgs/msg/Imu"
POSE_TYPES = ("geometry_msgs/msg/PoseStamped", "nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseWithCovarianceStamped")
TRACK_TOPIC = "/orientrack/pose"


def _rosbags():
    try:
        import rosbags.highlevel  # noqa: F401
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError("reading ROS bags needs the rosbags package: pip install -e .[ros]") from None
    return rosbags.highlevel.AnyReader, get_typestore(Stores.ROS2_HUMBLE)


def is_bag(path) -> bool:
    """A ROS 1 .bag, an .mcap file, or a rosbag2 folder (with its metadata.yaml)."""
    p = Path(path)
    return p.suffix in (".bag", ".mcap") or (p.is_dir() and (p / "metadata.yaml").is_file())


def _open(path):
    AnyReader, ts = _rosbags()
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: file not found")
    try:
        r = AnyReader([p], default_typestore=ts)
        r.open()
    except Exception as e:  # rosbags' own errors: a file that is not a bag, a broken index, ...
        raise InputError(f"{p}: not a readable ROS bag ({str(e).splitlines()[0][:100] or type(e).__name__})") from None
    return r


def topics(path) -> list[tuple[str, str, int]]:
    """(topic, message type, message count) of every topic in the bag."""
    r = _open(path)
    try:
        return [(c.topic, c.msgtype, c.msgcount) for c in r.connections]
    finally:
        r.close()


def _choose(path, conns, types: tuple, topic: str | None, what: str, flag: str):
    """The connections of the topic to read: ``topic`` (which must be of one of types), else the only such one."""
    listing = ", ".join(f"{c.topic} ({c.msgtype})" for c in conns) or "none"
    if topic is not None:
        got = [c for c in conns if c.topic == topic]
        if not got:
            raise InputError(f"{path}: no topic {topic} (topics: {listing})")
        if got[0].msgtype not in types:
            raise InputError(f"{path}: topic {topic} is {got[0].msgtype}, not {' or '.join(types)}")
        return got
    cands = sorted({c.topic for c in conns if c.msgtype in types})
    if not cands:
        raise InputError(f"{path}: no {what} topic ({' or '.join(types)}; topics: {listing})")
    if len(cands) > 1:
        raise InputError(f"{path}: {len(cands)} {what} topics ({', '.join(cands)}): choose one with {flag}")
    return [c for c in conns if c.topic == cands[0]]


def _stamp(header) -> float:
    return float(header.stamp.sec) + float(header.stamp.nanosec) * 1e-9


def read_bag_imu(path, topic: str | None = None, name: str | None = None) -> ImuSeq:
    """The sensor_msgs/Imu samples of ``topic`` (the only Imu topic when None): header stamps, angular velocity
    (rad/s), linear acceleration (m/s^2, gravity in it), in stamp order."""
    r = _open(path)
    try:
        conns = _choose(path, r.connections, (IMU_TYPE,), topic, "sensor_msgs/Imu", "--topic")
        rows = []
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            w, a = m.angular_velocity, m.linear_acceleration
            rows.append((_stamp(m.header), w.x, w.y, w.z, a.x, a.y, a.z))
    finally:
        r.close()
    if len(rows) < 2:
        raise InputError(f"{path}: topic {conns[0].topic} holds {len(rows)} message(s)")
    a = np.array(rows, float)
    a = a[np.argsort(a[:, 0], kind="stable")]
    return si_samples(a[:, 0], a[:, 1:4], a[:, 4:7], f"{path} {conns[0].topic}", name or Path(path).stem, "end", 1)


def read_bag_truth(path, topic: str | None = None) -> Track:
    """A truth track from ``topic``: PoseStamped, Odometry or PoseWithCovarianceStamped poses' orientations, or an
    Imu topic's orientation (sensor to world; the only pose topic when None)."""
    r = _open(path)
    try:
        conns = _choose(path, r.connections, POSE_TYPES + (IMU_TYPE,) if topic else POSE_TYPES, topic, "pose",
                        "--truth-topic")
        rows = []
        for c, _, raw in r.messages(connections=conns):
            m = r.deserialize(raw, c.msgtype)
            if c.msgtype == IMU_TYPE:
                o = m.orientation
            elif c.msgtype == "geometry_msgs/msg/PoseStamped":
                o = m.pose.orientation
            else:  # Odometry, PoseWithCovarianceStamped: a pose with covariance
                o = m.pose.pose.orientation
            rows.append((_stamp(m.header), o.w, o.x, o.y, o.z))
    finally:
        r.close()
    if not rows:
        raise InputError(f"{path}: topic {conns[0].topic} holds no messages")
    a = np.array(rows, float)
    a = a[np.argsort(a[:, 0], kind="stable")]
    n = np.linalg.norm(a[:, 1:], axis=1)
    if not np.all(np.abs(n - 1.0) < quat.UNIT_TOL):
        raise InputError(f"{path} {conns[0].topic}: orientations are not unit quaternions (norm {n.min():.4g} to "
                         f"{n.max():.4g}; an Imu topic without orientation has all zeros)")
    check_times(a[:, 0], f"{path} {conns[0].topic}")
    return Track(t_s=a[:, 0], quat_wxyz=quat.normalize(a[:, 1:]), name=conns[0].topic,
                 info={"truth_file": str(path), "topic": conns[0].topic})


def write_bag_track(path, track: Track, topic: str = TRACK_TOPIC, frame_id: str = "world",
                    overwrite: bool = False) -> None:
    """The track as geometry_msgs/PoseStamped messages (zero position) on ``topic``: a ROS 1 .bag, or a rosbag2
    folder with an .mcap storage for any other path. Written beside its final place and renamed there."""
    _rosbags()
    from rosbags.typesys import Stores, get_typestore
    p = Path(path)
    if p.exists() and not overwrite:
        raise InputError(f"{p}: exists already (pass --force to overwrite)")
    tmp = p.with_name(f".{p.name}.{os.getpid()}.tmp{p.suffix}")
    ros1 = p.suffix == ".bag"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    msgtype = "geometry_msgs/msg/PoseStamped"
    try:
        if ros1:
            from rosbags.rosbag1 import Writer
            w = Writer(tmp)
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer
            w = Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP)
        with w:
            conn = w.add_connection(topic, msgtype, typestore=ts)
            for k, (t, q) in enumerate(zip(track.t_s, track.quat_wxyz)):
                ns = int(round(float(t) * 1e9))
                stamp = T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
                head = T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id, **({"seq": k} if ros1 else {}))
                pose = T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                    orientation=T["geometry_msgs/msg/Quaternion"](w=float(q[0]), x=float(q[1]), y=float(q[2]),
                                                                  z=float(q[3])))
                msg = T[msgtype](header=head, pose=pose)
                data = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
                w.write(conn, max(ns, 0), data)
        _remove(p)
        tmp.rename(p)
    except BaseException:
        _remove(tmp)
        raise


def _remove(p: Path) -> None:
    """A written bag: a ROS 1 file or a rosbag2 folder."""
    if p.is_dir():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists():
        p.unlink()
