"""One entry for every IMU input and truth a user has: ``read_imu`` and ``read_truth`` recognise a path's format
(an SI CSV, a CSV of its own layout with a TableSpec, a ROS bag, an ASL/EuRoC folder, a BROAD trial) and take
numpy arrays or a pandas DataFrame too. Raw-count rigs (ESE650) need their calibration: ``calibration.pipeline``."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from . import asl, bag
from .imu_csv import read_imu_csv, read_track
from .mat import mat_kind, read_broad
from .model import ImuSeq, InputError, Track
from .table import TableSpec, imu_from_arrays, imu_from_frame, read_table_imu


def kind_of(path) -> str:
    """"bag", "asl", "broad", "raw" (an ESE650 .mat of counts) or "csv" for an IMU input path."""
    p = Path(path)
    if bag.is_bag(p):
        return "bag"
    if asl.is_asl(p):
        return "asl"
    if p.suffix == ".mat":
        return "broad" if mat_kind(p) == "broad" else "raw"
    if p.suffix in (".csv", ".txt", ".tsv", ".dat") or p.is_file():
        return "csv"
    raise InputError(f"{p}: not found, or not an IMU input (an SI CSV, a CSV with --time/--gyr/--acc, a ROS bag, "
                     f"an ASL/EuRoC folder, a BROAD trial .mat or an ESE650 .mat)")


def read_imu(source, spec: TableSpec | dict | None = None, topic: str | None = None, **arrays) -> ImuSeq:
    """The IMU samples of ``source`` in seconds, rad/s and m/s^2, as read (no repair: calibration.pipeline.repair_si).

    source: a path (its format recognised by ``kind_of``; ``spec`` for a CSV in its own layout, ``topic`` for a bag),
    a pandas DataFrame (its columns named by ``spec``), or None with ``gyr=``, ``acc=`` (N, 3) and ``t=`` or
    ``rate_hz=`` (and the units as ``imu_from_arrays`` takes them)."""
    if isinstance(spec, dict):
        spec = TableSpec.from_dict(spec)
    if source is None:
        return imu_from_arrays(**arrays)
    if hasattr(source, "columns") and hasattr(source, "to_numpy"):
        return imu_from_frame(source, spec or TableSpec())
    if isinstance(source, np.ndarray):
        raise InputError("read_imu: pass arrays as gyr=..., acc=..., t=... (or a DataFrame)")
    kind = kind_of(source)
    if topic is not None and kind != "bag":
        raise InputError(f"{source}: a topic is for a ROS bag")
    if spec is not None and not spec.is_si() and kind != "csv":
        raise InputError(f"{source}: a column and unit description is for a CSV; a {kind} input says its own")
    if kind == "bag":
        return bag.read_bag_imu(source, topic)
    if kind == "asl":
        return asl.read_asl_imu(source)
    if kind == "broad":
        return read_broad(source).imu
    if kind == "raw":
        raise InputError(f"{source}: raw counts of the ESE650 rig: calibrate them (track does, with its rig file)")
    if spec is None or spec.is_si():
        return read_imu_csv(source)
    return read_table_imu(source, spec)


def read_truth(source, topic: str | None = None) -> Track:
    """A truth track (sensor to world) from a TUM or ``t_s,qw,qx,qy,qz`` CSV file, a ROS bag's pose topic, or an
    ASL/EuRoC folder or pose CSV (its sensor.yaml extrinsics applied)."""
    p = Path(source)
    if bag.is_bag(p):
        return bag.read_bag_truth(p, topic)
    if topic is not None:
        raise InputError(f"{p}: a truth topic is for a ROS bag")
    if asl.is_asl(p) or (p.is_file() and p.suffix == ".csv" and _asl_pose_csv(p)):
        return asl.read_asl_truth(p)
    return read_track(p, strict_unit=True)


def _asl_pose_csv(p: Path) -> bool:
    with open(p, errors="replace") as f:
        first = f.readline()
    return first.lstrip("\ufeff").startswith("#timestamp")
