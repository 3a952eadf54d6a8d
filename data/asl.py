"""ASL / EuRoC / TUM-VI dataset folders: ``mav0/imu0/data.csv`` (``#timestamp [ns],w_RS_S_x [rad s^-1], ...,
a_RS_S_z [m s^-2]``) and its truth, ``mav0/state_groundtruth_estimate0/data.csv`` (the body frame's pose,
``q_RS_w, q_RS_x, q_RS_y, q_RS_z`` after the position) or else a pose CSV of ``vicon0`` or ``mocap0``.

The truth is the orientation of the frame it was recorded for, not the IMU's. Each sensor's ``sensor.yaml`` gives
its extrinsics ``T_BS`` (sensor S in the body frame B): the IMU's orientation in the world is
``R_WB @ R_BS(imu0)`` for the body's ground truth, and ``R_WV @ R_BS(vicon0)^T @ R_BS(imu0)`` for a motion-capture
marker frame V. A ``sensor.yaml`` that is missing leaves that sensor's frame taken as the body's, and the track's
``info["assumed"]`` says so."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from . import quat
from .io import read_text
from .model import ImuSeq, InputError, Track, check_times
from .table import TableSpec, read_table_imu

IMU_SPEC = TableSpec(time=0, gyr=(1, 2, 3), acc=(4, 5, 6), time_unit="ns", delimiter=",")
TRUTH_SENSORS = ("state_groundtruth_estimate0", "vicon0", "mocap0")  # in this order of preference


def mav0(path) -> Path | None:
    """The ``mav0`` folder of an ASL dataset given as the folder itself, its parent, or its ``imu0`` (or
    ``imu0/data.csv``); None if path is none of these."""
    p = Path(path)
    if p.is_file() and p.name == "data.csv":
        p = p.parent
    for cand in (p, p / "mav0", p.parent):
        if (cand / "imu0" / "data.csv").is_file():
            return cand
    return None


def is_asl(path) -> bool:
    return mav0(path) is not None


def rotation_bs(sensor_dir: Path) -> np.ndarray | None:
    """R_BS (3, 3) from a sensor folder's sensor.yaml ``T_BS`` (4 x 4, row-major ``data: [...]``), or None."""
    y = sensor_dir / "sensor.yaml"
    if not y.is_file():
        return None
    m = re.search(r"T_BS\s*:.*?data\s*:\s*\[([^\]]*)\]", read_text(y), re.S)
    if m is None:
        raise InputError(f"{y}: no T_BS with 16 numbers (cols: 4, rows: 4, data: [...])")
    try:
        T = np.array([float(v) for v in m.group(1).replace("\n", " ").split(",") if v.strip()])
    except ValueError:
        raise InputError(f"{y}: T_BS data is not 16 numbers") from None
    if T.size != 16:
        raise InputError(f"{y}: T_BS data holds {T.size} numbers, not 16")
    R = T.reshape(4, 4)[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4):
        raise InputError(f"{y}: T_BS's rotation part is not a rotation")
    return R


def read_asl_imu(path, name: str | None = None) -> ImuSeq:
    """The IMU samples (imu0/data.csv) of an ASL dataset: ns stamps, rad/s, m/s^2."""
    m = mav0(path)
    if m is None:
        raise InputError(f"{path}: not an ASL/EuRoC folder (no mav0/imu0/data.csv)")
    return read_table_imu(m / "imu0" / "data.csv", IMU_SPEC, name=name or m.parent.name or "mav0")


def _pose_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, quat_wxyz) of an ASL pose CSV: ns stamps, the position's 3 columns, then q w, x, y, z."""
    lines = read_text(path).splitlines()
    body = [ln for ln in lines[1:] if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise InputError(f"{path}: no pose rows")
    try:
        a = np.loadtxt(body, delimiter=",", ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: unreadable row ({str(e).splitlines()[0][:100]})") from None
    if a.shape[1] < 8:
        raise InputError(f"{path}: rows have {a.shape[1]} columns; a pose CSV has a stamp, p x y z, q w x y z")
    t = a[:, 0] * 1e-9
    check_times(t, str(path))
    q = a[:, 4:8]
    n = np.linalg.norm(q, axis=1)
    if not np.all(np.abs(n - 1.0) < quat.UNIT_TOL):
        i = int(np.argmax(np.abs(n - 1.0)))
        raise InputError(f"{path}: row {i + 2}'s quaternion has norm {n[i]:.4g}, not 1 (columns 5-8 must be "
                         f"q w, x, y, z)")
    return t, quat.normalize(q)


def read_asl_truth(path) -> Track:
    """The truth of an ASL dataset (its folder) or a pose CSV, as the IMU's orientation in the world
    (sensor to world), with ``info["assumed"]`` naming each frame taken without a sensor.yaml."""
    p = Path(path)
    m = mav0(p)
    if m is None and p.is_file():  # a pose CSV beside its sensor.yaml, in a mav0 folder or not
        csv, sensor, m = p, p.parent, mav0(p.parent.parent)
    elif m is not None:
        found = [m / s for s in TRUTH_SENSORS if (m / s / "data.csv").is_file()]
        if not found:
            raise InputError(f"{m}: no truth ({', '.join(s + '/data.csv' for s in TRUTH_SENSORS)})")
        sensor = found[0]
        csv = sensor / "data.csv"
    else:
        raise InputError(f"{p}: not an ASL/EuRoC folder or pose CSV")
    t, q = _pose_csv(csv)
    assumed = []
    R_bi = None if m is None else rotation_bs(m / "imu0")
    if R_bi is None:
        assumed.append("no imu0/sensor.yaml: the IMU frame taken as the body frame")
        R_bi = np.eye(3)
    if sensor.name == "state_groundtruth_estimate0":
        R_bt = np.eye(3)  # the body frame's own pose
    else:
        R_bt = rotation_bs(sensor)
        if R_bt is None:
            assumed.append(f"no {sensor.name}/sensor.yaml: its frame taken as the body frame")
            R_bt = np.eye(3)
    q_ti = quat.from_matrix(R_bt.T @ R_bi)  # the IMU in the truth's frame
    q_wi = quat.mul(q, np.broadcast_to(q_ti, q.shape))
    return Track(t_s=t, quat_wxyz=quat.normalize(q_wi), name=csv.parent.name,
                 info={"truth_file": str(csv), "assumed": assumed})


class AslRoot:
    """A folder of ASL datasets for bench: each sub-folder holding a ``mav0`` (numbered 1, 2, ... in name order),
    with its truth if it has one."""

    kind = "si"  # read and scored as a folder of SI recordings with their truth
    WHAT = "ASL datasets"

    def __init__(self, root):
        self.root = Path(root)
        self.cam_dir = self.root / "cam"
        self._sets = [d for d in sorted(self.root.iterdir()) if d.is_dir() and (d / "mav0" / "imu0").is_dir()]
        if not self._sets:
            raise InputError(f"{self.root}: no ASL datasets (sub-folders with mav0/imu0/data.csv)")
        self.meta = {}

    @classmethod
    def recognise(cls, root) -> bool:
        root = Path(root)
        return root.is_dir() and any((d / "mav0" / "imu0" / "data.csv").is_file() for d in root.iterdir()
                                     if d.is_dir())

    def datasets(self) -> list[int]:
        return list(range(1, len(self._sets) + 1))

    def trial_path(self, n: int) -> Path:
        return self._sets[n - 1] / "mav0" / "imu0" / "data.csv"

    imu_path = trial_path

    def name(self, n: int) -> str:
        return self._sets[n - 1].name

    def groups(self, n: int) -> list[str]:
        return []

    def cam_path(self, n: int) -> Path:
        return self.cam_dir / f"cam{n}.mat"

    def has_vicon(self, n: int) -> bool:
        return False

    def truth_path(self, n: int) -> Path | None:
        m = self._sets[n - 1] / "mav0"
        return m if any((m / s / "data.csv").is_file() for s in TRUTH_SENSORS) else None
