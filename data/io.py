"""Readers and writers: ESE650 .mat files, BROAD trials, the SI IMU CSV, and TUM / CSV tracks.

Every reader raises InputError with a one-line message naming the file and field on bad input.
Every writer writes atomically (temporary file in the same folder, then rename).
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import scipy.io

from . import quat
from .model import (G, SAMPLE_TIMINGS, UNKNOWN_GAP_S, ImuSeq, InputError, RawImu, Recording, Track, Vicon, check_times,
                    intervals, runs)

IMU_CSV_HEADER = "t_s,gyr_x_rad_s,gyr_y_rad_s,gyr_z_rad_s,acc_x_m_s2,acc_y_m_s2,acc_z_m_s2"
TRACK_CSV_HEADER = "t_s,qw,qx,qy,qz"


# ---------------------------------------------------------------- atomic output

def _claim(path: str | os.PathLike, overwrite: bool, hint: str) -> Path:
    """``path`` as a Path whose parent exists; InputError if it exists and may not be overwritten."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError(f"{path}: exists already ({hint})")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = True):
    """Yield a temporary path beside ``path``; on success rename it onto ``path``, on error remove it."""
    path = _claim(path, overwrite, "pass --force to overwrite")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(tmp)
        raise


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, overwrite: bool = False):
    """Yield a temporary folder beside ``path``; on success rename it to ``path``. Never half-written."""
    path = _claim(path, overwrite, "choose another --out or pass --force")
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        yield tmp
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_text(path, text: str, overwrite: bool = True) -> None:
    with atomic_path(path, overwrite) as tmp:
        tmp.write_text(text)


# ---------------------------------------------------------------- .mat

def load_mat(path: str | os.PathLike, keys: tuple[str, ...]) -> dict:
    """Load a MATLAB file and return the requested variables; InputError on anything unreadable."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: file is empty")
    try:
        d = scipy.io.loadmat(str(path))
    except NotImplementedError:  # MATLAB v7.3 files are HDF5
        raise InputError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as e:  # scipy raises many types on corrupt input
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise InputError(f"{path}: not a readable .mat file ({msg})") from None
    found = sorted(k for k in d if not k.startswith("__"))
    for k in keys:
        if k not in d:
            raise InputError(f"{path}: missing variable '{k}' (found: {', '.join(found) or 'none'})")
    return {k: d[k] for k in keys}


def _times_from(ts, n_expected: int | None, path) -> np.ndarray:
    ts = np.asarray(ts)
    if ts.dtype.kind not in "fiu" or ts.ndim != 2 or 1 not in ts.shape:
        raise InputError(f"{path}: 'ts' has shape {ts.shape} and dtype {ts.dtype}, expected a numeric 1xN row")
    t = ts.astype(float).ravel()
    if n_expected is not None and t.size != n_expected:
        raise InputError(f"{path}: 'ts' has {t.size} stamps but the data has {n_expected} samples")
    return t


def read_imu_raw(path) -> RawImu:
    """ESE650 imuRawN.mat: vals 6xN raw 10-bit ADC counts, ts 1xN unix seconds."""
    d = load_mat(path, ("vals", "ts"))
    v = np.asarray(d["vals"])
    if v.dtype.kind not in "fiu" or v.ndim != 2 or v.shape[0] != 6:
        raise InputError(f"{path}: 'vals' has shape {v.shape} and dtype {v.dtype}, expected 6xN ADC counts")
    if v.shape[1] < 2:
        raise InputError(f"{path}: 'vals' has {v.shape[1]} samples, need at least 2")
    t = _times_from(d["ts"], v.shape[1], path)
    check_times(t, f"{path}: ts")
    return RawImu(t_s=t, vals=v.astype(float), name=Path(path).stem)


def read_vicon(path) -> Vicon:
    """ESE650 viconRotN.mat: rots 3x3xM world-from-body rotations (NaN frames allowed), ts 1xM."""
    d = load_mat(path, ("rots", "ts"))
    r = np.asarray(d["rots"])
    if r.dtype.kind not in "fiu" or r.ndim != 3 or r.shape[:2] != (3, 3):
        raise InputError(f"{path}: 'rots' has shape {r.shape}, expected 3x3xM rotation matrices")
    t = _times_from(d["ts"], r.shape[2], path)
    check_times(t, f"{path}: ts")
    R = np.transpose(r.astype(float), (2, 0, 1))
    ok = np.isfinite(R).all(axis=(1, 2))
    if ok.sum() < 2:
        raise InputError(f"{path}: fewer than 2 finite Vicon frames")
    dev = np.abs(np.einsum("nij,nkj->nik", R[ok], R[ok]) - np.eye(3)).max()
    if dev > 1e-3:
        raise InputError(f"{path}: 'rots' are not rotation matrices (|R R^T - I| up to {dev:.3g})")
    return Vicon(t_s=t, R_wb=R, name=Path(path).stem)


def read_cam(path):
    """ESE650 camN.mat: cam 240x320x3xK uint8, ts 1xK. Returns (frames (K, H, W, 3) uint8, t_s (K,))."""
    d = load_mat(path, ("cam", "ts"))
    c = np.asarray(d["cam"])
    if c.ndim != 4 or c.shape[2] != 3 or c.dtype != np.uint8:
        raise InputError(f"{path}: 'cam' has shape {c.shape} and dtype {c.dtype}, expected HxWx3xK uint8")
    t = _times_from(d["ts"], c.shape[3], path)
    check_times(t, f"{path}: ts")
    return np.ascontiguousarray(np.transpose(c, (3, 0, 1, 2))), t


def write_cam(path, frames: np.ndarray, t_s: np.ndarray) -> None:
    frames = np.asarray(frames, dtype=np.uint8)
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"cam": np.transpose(frames, (1, 2, 3, 0)),
                                    "ts": np.asarray(t_s, float).reshape(1, -1)}, do_compression=True)


def write_imu_raw(path, vals: np.ndarray, t_s: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"vals": np.asarray(vals).astype(np.uint16),
                                    "ts": np.asarray(t_s, float).reshape(1, -1)})


def write_vicon(path, R_wb: np.ndarray, t_s: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"rots": np.transpose(np.asarray(R_wb, float), (1, 2, 0)),
                                    "ts": np.asarray(t_s, float).reshape(1, -1)})


# ---------------------------------------------------------------- data root

class DataRoot:
    """A folder laid out as imu/imuRawN.mat, vicon/viconRotN.mat, cam/camN.mat."""

    kind = "ese650"

    def __init__(self, root, cam_dir=None):
        self.root = Path(root)
        if not (self.root / "imu").is_dir():
            raise InputError(f"{self.root}: not a data root (expected a folder 'imu/' with imuRawN.mat files, BROAD "
                             f"trials NN_name.mat or SI recordings NN_name.csv)")
        self.cam_dir = Path(cam_dir) if cam_dir else self.root / "cam"

    def datasets(self) -> list[int]:
        out = []
        for p in (self.root / "imu").glob("imuRaw*.mat"):
            m = re.fullmatch(r"imuRaw(\d+)\.mat", p.name)
            if m:
                out.append(int(m.group(1)))
        if not out:
            raise InputError(f"{self.root / 'imu'}: no imuRawN.mat files")
        return sorted(out)

    def imu_path(self, n: int) -> Path:
        return self.root / "imu" / f"imuRaw{n}.mat"

    def vicon_path(self, n: int) -> Path:
        return self.root / "vicon" / f"viconRot{n}.mat"

    def cam_path(self, n: int) -> Path:
        return self.cam_dir / f"cam{n}.mat"

    def has_vicon(self, n: int) -> bool:
        return self.vicon_path(n).is_file()


# ---------------------------------------------------------------- BROAD

BROAD_KEYS = ("imu_gyr", "imu_acc", "opt_quat", "sampling_rate", "movement")
BROAD_TRIAL = re.compile(r"(\d+)_([A-Za-z0-9_]+)\.mat")
UNIT_TOL = 1e-3  # |norm - 1| allowed for a quaternion read from a file


def read_broad(path) -> Recording:
    """One BROAD trial (``NN_name.mat``): SI IMU samples, optical truth at the IMU stamps, the movement mask.

    ``imu_gyr`` / ``imu_acc`` (N, 3) rad/s and m/s^2, ``opt_quat`` (N, 4) w, x, y, z sensor to world (ENU, z up),
    NaN rows where the markers were lost, ``sampling_rate`` Hz, ``movement`` (N,) the scoring mask. Stamps are
    k / sampling_rate. NaN IMU samples are dropped (and the truth and mask with them) and counted in ``faults``;
    NaN truth rows are left out of the truth track and so never scored.
    """
    path = Path(path)
    d = load_mat(path, BROAD_KEYS)
    arrays = {}
    for k, cols in (("imu_gyr", 3), ("imu_acc", 3), ("opt_quat", 4)):
        a = np.asarray(d[k])
        if a.dtype.kind not in "fiu" or a.ndim != 2 or a.shape[1] != cols:
            raise InputError(f"{path}: '{k}' has shape {a.shape} and dtype {a.dtype}, expected Nx{cols} numbers")
        arrays[k] = a.astype(float)
    mv = np.asarray(d["movement"])
    if mv.dtype.kind not in "biuf" or mv.ndim > 2 or (mv.ndim == 2 and 1 not in mv.shape):
        raise InputError(f"{path}: 'movement' has shape {mv.shape} and dtype {mv.dtype}, expected an Nx1 mask")
    mv = mv.ravel()
    n = arrays["imu_gyr"].shape[0]
    for k, a in (("imu_acc", arrays["imu_acc"]), ("opt_quat", arrays["opt_quat"]), ("movement", mv)):
        if len(a) != n:
            raise InputError(f"{path}: '{k}' has {len(a)} rows but 'imu_gyr' has {n}")
    if n < 2:
        raise InputError(f"{path}: {n} samples, need at least 2")
    rate = np.asarray(d["sampling_rate"], dtype=float).ravel() if np.asarray(d["sampling_rate"]).dtype.kind in "fiu" \
        else np.array([np.nan])
    if rate.size != 1 or not np.isfinite(rate[0]) or rate[0] <= 0:
        raise InputError(f"{path}: 'sampling_rate' must be one positive number of Hz, got {rate.tolist()}")
    if np.any(~np.isfinite(mv)) or np.any((mv != 0) & (mv != 1)):
        raise InputError(f"{path}: 'movement' must hold only 0 and 1")
    move = mv.astype(bool)
    t = np.arange(n) / rate[0]
    gyr, acc, q = arrays["imu_gyr"], arrays["imu_acc"], arrays["opt_quat"]
    faults = []
    bad_imu = ~(np.isfinite(gyr).all(axis=1) & np.isfinite(acc).all(axis=1))
    if bad_imu.any():
        if bad_imu.mean() > 0.5 or (~bad_imu).sum() < 2:
            raise InputError(f"{path}: {int(bad_imu.sum())} of {n} IMU samples are NaN or inf")
        faults.append(f"{int(bad_imu.sum())} NaN/inf IMU samples skipped")
    ok_q = np.isfinite(q).all(axis=1)
    if not ok_q.any():
        raise InputError(f"{path}: 'opt_quat' is NaN in every row: no truth")
    norm = np.linalg.norm(q[ok_q], axis=1)
    if np.abs(norm - 1).max() > UNIT_TOL:
        i = int(np.flatnonzero(ok_q)[np.argmax(np.abs(norm - 1))])
        raise InputError(f"{path}: 'opt_quat' row {i} is not a unit quaternion (norm {norm.max():.4g})")
    keep = ~bad_imu
    move_k = move & keep
    if not move_k.any():
        raise InputError(f"{path}: 'movement' marks no sample: nothing to score")
    scored = move_k & ok_q
    if not scored.any():
        raise InputError(f"{path}: no movement sample has truth ('opt_quat' is NaN wherever 'movement' is 1)")
    faults += deg_s_note(t[keep], gyr[keep], acc[keep])
    imu = ImuSeq(t_s=t[keep], gyr_rad_s=gyr[keep], acc_m_s2=acc[keep], name=path.stem, faults=tuple(faults))
    truth_rows = ok_q & keep
    truth = Track(t_s=t[truth_rows], quat_wxyz=quat.make_continuous(q[truth_rows]), name=f"{path.stem} truth")
    info = {"truth_nan_rows": int((~ok_q).sum()), "truth_nan_in_movement": int((move & ~ok_q).sum()),
            "imu_nan_samples": int(bad_imu.sum()), "movement_samples": int(move_k.sum()),
            "scored_samples": int(scored.sum()), "rate_hz": float(rate[0])}
    return Recording(imu=imu, truth=truth, score_mask=scored[keep], info=info)


class _NumberedFolder:
    """A folder of numbered recordings (``NN_name`` + the kind's suffix), with an optional ``trials.json`` that
    lists each recording's groups (by its stem)."""

    kind = ""
    PATTERN: re.Pattern
    WHAT = ""

    def __init__(self, root):
        self.root = Path(root)
        self.cam_dir = self.root / "cam"
        self._trials = {}
        for p in sorted(self.root.iterdir()):
            m = self.PATTERN.fullmatch(p.name)
            if m and p.is_file():
                n = int(m.group(1))
                if n in self._trials:
                    raise InputError(f"{self.root}: two recordings numbered {n} ({self._trials[n].name}, {p.name})")
                self._trials[n] = p
        if not self._trials:
            raise InputError(f"{self.root}: no {self.WHAT}")
        self.meta = {}
        meta = self.root / "trials.json"
        if meta.is_file():
            try:
                self.meta = json.loads(meta.read_text()).get("trials", {})
            except (json.JSONDecodeError, UnicodeDecodeError, AttributeError) as e:
                raise InputError(f"{meta}: not a readable trials.json ({type(e).__name__})") from None

    @classmethod
    def recognise(cls, root) -> bool:
        root = Path(root)
        return root.is_dir() and not (root / "imu").is_dir() and any(
            cls.PATTERN.fullmatch(p.name) for p in root.iterdir())

    def datasets(self) -> list[int]:
        return sorted(self._trials)

    def trial_path(self, n: int) -> Path:
        return self._trials[n]

    def imu_path(self, n: int) -> Path:
        return self._trials[n]

    def name(self, n: int) -> str:
        return self._trials[n].stem

    def groups(self, n: int) -> list[str]:
        return list(self.meta.get(self.name(n), {}).get("groups", []))

    def cam_path(self, n: int) -> Path:
        return self.cam_dir / f"cam{n}.mat"

    def has_vicon(self, n: int) -> bool:
        return False


class BroadRoot(_NumberedFolder):
    """A folder of BROAD trials (``NN_name.mat``, optional ``trials.json`` with each trial's groups)."""

    kind = "broad"
    PATTERN = BROAD_TRIAL
    WHAT = "BROAD trials (NN_name.mat files)"


SI_RECORDING = re.compile(r"(\d+)_([A-Za-z0-9_-]+)\.csv")
SI_TRUTH_SUFFIXES = (".truth.csv", ".truth.tum")


class SiRoot(_NumberedFolder):
    """A folder of a user's SI recordings: ``NN_name.csv`` (SI IMU CSV, any rate), each with its truth, if any,
    beside it as ``NN_name.truth.csv`` (``t_s,qw,qx,qy,qz``) or ``NN_name.truth.tum``, sensor to world, in the
    recording's clock; optional ``trials.json`` as for BROAD."""

    kind = "si"
    PATTERN = SI_RECORDING
    WHAT = "SI recordings (NN_name.csv files)"

    def truth_path(self, n: int) -> Path | None:
        """Recording n's truth file, or None."""
        stem = self._trials[n].with_suffix("")
        found = [p for p in (Path(f"{stem}{s}") for s in SI_TRUTH_SUFFIXES) if p.is_file()]
        if len(found) > 1:
            raise InputError(f"{self.root}: recording {n} has two truth files ({found[0].name}, {found[1].name})")
        return found[0] if found else None


SI_ROOT_KINDS = (BroadRoot.kind, SiRoot.kind)  # the roots whose recordings are SI (no calibration to SI units)


def mat_kind(path) -> str:
    """"broad" for a BROAD trial (imu_gyr, imu_acc, ...), "ese650" for a raw imuRawN.mat (vals, ts)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        names = {v[0] for v in scipy.io.whosmat(str(path))}
    except NotImplementedError:
        raise InputError(f"{path}: MATLAB v7.3 (HDF5) files are not supported; save with -v7") from None
    except Exception as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise InputError(f"{path}: not a readable .mat file ({msg})") from None
    if "imu_gyr" in names or "imu_acc" in names:
        return "broad"
    return "ese650"


def open_root(root, cam_dir=None):
    """The data root at ``root``, recognised by its content: ESE650 layout (imu/, vicon/), BROAD trials or SI
    recordings with their truth files."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"{root}: data root not found")
    for kind in (BroadRoot, SiRoot):
        if kind.recognise(root):
            return kind(root)
    return DataRoot(root, cam_dir)


# ---------------------------------------------------------------- CSV / TUM

def _read_text(path: Path) -> str:
    if not path.is_file():
        raise InputError(f"{path}: file not found")
    try:
        return path.read_text(encoding="utf-8-sig")  # a byte-order mark (spreadsheet exports) is not text
    except (UnicodeDecodeError, OSError) as e:
        raise InputError(f"{path}: cannot read as text ({type(e).__name__})") from None


def _read_table(path, header: str, ncol: int, lines: list | None = None) -> np.ndarray:
    """The numeric rows of a CSV table at path whose first line (of ``lines``, default the file's) is ``header``."""
    path = Path(path)
    lines = _read_text(path).splitlines() if lines is None else lines
    if not lines:
        raise InputError(f"{path}: file is empty")
    got = lines[0].strip().replace(" ", "")
    if got != header:
        raise InputError(f"{path}: header is '{lines[0].strip()[:80]}', expected '{header}'")
    body = [ln for ln in lines[1:] if ln.strip()]
    if not body:
        raise InputError(f"{path}: no data rows after the header")
    try:
        a = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: unreadable row ({str(e).splitlines()[0][:100]})") from None
    if a.shape[1] != ncol:
        raise InputError(f"{path}: rows have {a.shape[1]} columns, expected {ncol}")
    return a


_SETTING_LINE = re.compile(r"#\s*([A-Za-z_]\w*)\s*=\s*(.*)$")


def imu_csv_preamble(lines, where: str) -> tuple[str, str | None, int]:
    """An SI CSV's lines up to its header: ``(sample_timing, header line or None, the header's line number)``.

    Lines before the header that start with ``#`` are comments; one of the form ``# sample_timing = start`` (or
    ``end``, the default) states which interval each sample covers (``ImuSeq.sample_timing``). Any other
    ``# name = value`` comment is an error, so that a misspelt setting is not taken for a remark."""
    timing, lineno = "end", 0
    for line in lines:
        lineno += 1
        if lineno == 1:
            line = line.lstrip("\ufeff")  # a byte-order mark read as text (a stream; files drop it on decoding)
        s = line.strip()
        if not s.startswith("#"):
            return timing, line, lineno
        m = _SETTING_LINE.match(s)
        if m is None:
            continue
        key, value = m.group(1), m.group(2).strip().strip("\"'")
        if key != "sample_timing":
            raise InputError(f"{where}: line {lineno}: unknown setting {key!r} (an SI CSV's comment lines set only "
                             f"sample_timing)")
        if value not in SAMPLE_TIMINGS:
            raise InputError(f"{where}: line {lineno}: sample_timing must be one of {', '.join(SAMPLE_TIMINGS)}, "
                             f"got {value!r}")
        timing = value
    return timing, None, lineno


# bounds of a measurement, beyond the full-scale range of any MEMS IMU (gyros to +/-20,000 deg/s = 349 rad/s,
# accelerometers to +/-400 g = 3923 m/s^2): an isolated sample beyond them is corrupt, and is skipped as a NaN sample
# is; more than MAX_CORRUPT_RUN in a row are a recording in other units (deg/s, mg), an error
GYR_LIMIT_RAD_S = 400.0
ACC_LIMIT_M_S2 = 4000.0
MAX_CORRUPT_RUN = 2
BEYOND_LIMITS = f"beyond {GYR_LIMIT_RAD_S:.0f} rad/s or {ACC_LIMIT_M_S2:.0f} m/s^2"
# most MEMS gyros read at most +/-2000 deg/s: a recording whose rates pass this most of the time (its 99th percentile)
# is noted as perhaps in deg/s (slower deg/s recordings are told from rad/s by the accelerometer: deg_s_note)
GYR_NOTE_RAD_S = math.radians(2000.0)
# a recording whose median step is longer than this would carry no rate at all (UNKNOWN_GAP_S): an IMU samples many
# times a second, so its stamps are not seconds
MAX_MEDIAN_STEP_S = UNKNOWN_GAP_S


def beyond_limits(gyr_rad_s, acc_m_s2) -> np.ndarray:
    """(N,) True where a sample (rows of (N, 3) arrays) has a rate beyond GYR_LIMIT_RAD_S or a specific force beyond
    ACC_LIMIT_M_S2 on any axis (NaN is not beyond)."""
    with np.errstate(invalid="ignore"):
        return (np.abs(gyr_rad_s) > GYR_LIMIT_RAD_S).any(axis=1) | (np.abs(acc_m_s2) > ACC_LIMIT_M_S2).any(axis=1)


def units_error(where: str, gyr_rad_s, acc_m_s2) -> InputError:
    """The error for samples beyond the limits in a row: which quantity, how large, and the likely unit."""
    g, a = float(np.nanmax(np.abs(gyr_rad_s))), float(np.nanmax(np.abs(acc_m_s2)))
    if g > GYR_LIMIT_RAD_S:
        return InputError(f"{where}: rates up to {g:.4g}, beyond any gyro's range in rad/s ({GYR_LIMIT_RAD_S:.0f}): "
                          f"the gyro columns must be rad/s (deg/s values look like this)")
    return InputError(f"{where}: specific force up to {a:.4g}, beyond any accelerometer's range in m/s^2 "
                      f"({ACC_LIMIT_M_S2:.0f}): the acc columns must be m/s^2 (mg values look like this)")


def corrupt_samples(gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, where: str, first_row: int = 0) -> np.ndarray:
    """(N,) True at the samples beyond the limits (beyond_limits), each to be skipped; an InputError (units_error)
    where more than MAX_CORRUPT_RUN follow one another (sample i is row first_row + i of where)."""
    beyond = beyond_limits(gyr_rad_s, acc_m_s2)
    starts, ends = runs(beyond)
    long = np.flatnonzero(ends - starts > MAX_CORRUPT_RUN)
    if long.size:
        i, j = starts[long[0]], ends[long[0]]
        raise units_error(f"{where}: rows {first_row + i}-{first_row + j - 1}", gyr_rad_s[i:j], acc_m_s2[i:j])
    return beyond


def check_si_units(t_s: np.ndarray, acc_m_s2: np.ndarray, where: str, gyr_rad_s: np.ndarray | None = None) -> None:
    """An InputError if an SI recording's stamps are not seconds (median step over MAX_MEDIAN_STEP_S: stamps in ms
    or us) or its specific force is not m/s^2 with gravity in it (median magnitude outside G/2..2G: in g, in mg, or
    a linear acceleration with gravity removed; the gyro columns' median magnitude inside it: the two swapped)."""
    step = float(np.median(np.diff(t_s)))
    if step > MAX_MEDIAN_STEP_S:
        raise InputError(f"{where}: median time step {step:.4g} s ({1 / step:.3g} Hz): t_s must be seconds (stamps in "
                         f"milliseconds or microseconds look like this)")
    f = float(np.median(np.linalg.norm(acc_m_s2, axis=1)))
    if not G / 2 <= f <= 2 * G:
        w = None if gyr_rad_s is None else float(np.median(np.linalg.norm(gyr_rad_s, axis=1)))
        swapped = "" if w is None or not 0.9 * G <= w <= 1.1 * G else (
            f"; the gyro columns' median magnitude is {w:.2f}, gravity's: are they swapped with the acc columns?")
        raise InputError(f"{where}: median specific force {f:.2f} m/s^2, where gravity alone is {G:.2f}: the acc "
                         f"columns must be m/s^2 with gravity in them (in g, multiply by {G}){swapped}")


UNIT_WINDOW_S = 0.5  # the gyro's unit is told from the tilt changes over windows this long ...
UNIT_AVG_S = 0.1  # ... between quasi-static ends: the specific force averaged over this long within
UNIT_STILL_G_FRAC = 0.05  # this fraction of g, its spread under
UNIT_STILL_STD_M_S2 = 0.5
UNIT_MOVED_DEG = 2.0  # windows in which the tilt changes by more than this
UNIT_MIN_WINDOWS = 5
UNIT_MAX_WINDOWS = 2000
UNIT_RATIO = 0.25  # read as deg/s the rates miss by at most this fraction of their miss as rad/s (the ESE650, BROAD
# and simulated recordings: at least 0.71 in rad/s, and 0.12 with a wrong channel map or sign)
UNIT_EXPLAINED = 0.7  # ... and by at most this fraction of the tilt change: rates 57 times too large explain the
# rest of it, where rates that are not explain 1/57 of it at most (the same recordings in rad/s and with any wrong
# channel map or sign: 0.92 at least)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angles (deg) between the unit vectors u and v (M, 3)."""
    return np.degrees(np.arccos(np.clip((u * v).sum(axis=1), -1.0, 1.0)))


def _window_rotations(t_s: np.ndarray, gyr_rad_s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 4) w, x, y, z: the body at sample a[m] from the body at b[m], each sample's rate held over the step after
    it."""
    dt = np.r_[np.diff(t_s), 0.0]
    k = a[:, None] + np.arange(int((b - a).max()))[None, :]
    use = k < b[:, None]
    k = np.minimum(k, len(t_s) - 1)
    q = quat.exp((gyr_rad_s[k] * (dt[k] * use)[..., None]).reshape(-1, 3)).reshape(len(a), -1, 4)
    while q.shape[1] > 1:  # pairwise products, in order
        if q.shape[1] % 2:
            q = np.concatenate([q, np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(a), 1, 4))], axis=1)
        q = quat.mul(q[:, 0::2].reshape(-1, 4), q[:, 1::2].reshape(-1, 4)).reshape(len(a), -1, 4)
    return q[:, 0]


def gyro_unit_misses(t_s: np.ndarray, gyr: np.ndarray, acc_m_s2: np.ndarray) -> dict | None:
    """How well the rates gyr (N, 3) carry the gravity direction across UNIT_WINDOW_S windows between quasi-static
    ends in which the tilt changes, read as rad/s and as deg/s: the median angle (deg) between the direction at a
    window's start and the one at its end carried back by the gyro's rotation ("rad/s", "deg/s"), the median tilt
    change ("tilt": the miss of no rotation at all) and the number of windows ("windows"); None for a recording whose
    tilt changes too little to tell."""
    n = len(t_s)
    step = int(round(UNIT_WINDOW_S * (n - 1) / (t_s[-1] - t_s[0]))) if n > 1 and t_s[-1] > t_s[0] else 0
    w = max(1, int(round(UNIT_AVG_S / UNIT_WINDOW_S * step / 2)))
    if step < 2 or n < step + 2 * w + 2:
        return None
    c1 = np.vstack([np.zeros(3), np.cumsum(acc_m_s2, axis=0)])
    c2 = np.r_[0.0, np.cumsum((acc_m_s2 ** 2).sum(axis=1))]
    mid = np.arange(w, n - w)
    mean = (c1[mid + w + 1] - c1[mid - w]) / (2 * w + 1)
    var = (c2[mid + w + 1] - c2[mid - w]) / (2 * w + 1) - (mean ** 2).sum(axis=1)
    f = np.linalg.norm(mean, axis=1)
    still = np.zeros(n, bool)
    still[mid] = (np.abs(f - G) < UNIT_STILL_G_FRAC * G) & (var < UNIT_STILL_STD_M_S2 ** 2)
    g_dir = np.zeros((n, 3))
    g_dir[mid] = mean / np.maximum(f, 1e-12)[:, None]
    a = np.flatnonzero(still[:-step] & still[step:])[::max(1, step // 4)]
    tilt = _angle_deg(g_dir[a], g_dir[a + step])
    moved = np.flatnonzero(tilt > UNIT_MOVED_DEG)
    if len(moved) < UNIT_MIN_WINDOWS:
        return None
    moved = moved[np.linspace(0, len(moved) - 1, min(len(moved), UNIT_MAX_WINDOWS)).astype(int)]
    a, b = a[moved], a[moved] + step
    out = {unit: float(np.median(_angle_deg(quat.rotate(_window_rotations(t_s, gyr * scale, a, b), g_dir[b]),
                                            g_dir[a])))
           for unit, scale in (("rad/s", 1.0), ("deg/s", math.pi / 180.0))}
    return {**out, "tilt": float(np.median(tilt[moved])), "windows": len(a)}


def deg_s_note(t_s: np.ndarray, gyr: np.ndarray, acc_m_s2: np.ndarray) -> tuple[str, ...]:
    """A fault line if the rates gyr (N, 3), said to be rad/s, carry the gravity direction across the specific
    force's tilt changes far better read as deg/s (gyro_unit_misses: UNIT_RATIO, UNIT_EXPLAINED)."""
    m = gyro_unit_misses(t_s, gyr, acc_m_s2)
    if m is None or not (m["deg/s"] < UNIT_RATIO * m["rad/s"] and m["deg/s"] < UNIT_EXPLAINED * m["tilt"]):
        return ()
    return (f"gyro rates match the accelerometer's tilt changes (median {m['tilt']:.2f} deg over {m['windows']} "
            f"windows of {UNIT_WINDOW_S:g} s) as deg/s (median miss {m['deg/s']:.2f} deg), not as rad/s "
            f"({m['rad/s']:.2f} deg): are they deg/s?",)


def read_imu_csv(path, name: str | None = None) -> ImuSeq:
    """SI IMU CSV with header t_s,gyr_x_rad_s,...,acc_z_m_s2 (any rate), after optional comment lines
    (``imu_csv_preamble``: ``# sample_timing = start`` for a sensor whose samples start their interval)."""
    lines = _read_text(Path(path)).splitlines()
    timing, header, at = imu_csv_preamble(lines, str(path))
    if header is None and at:
        raise InputError(f"{path}: no header line after its {at} comment line{'' if at == 1 else 's'}")
    a = _read_table(path, IMU_CSV_HEADER, 7, lines[at - 1:] if at else lines)
    if not np.isfinite(a[:, 0]).all():
        raise InputError(f"{path}: row {int(np.flatnonzero(~np.isfinite(a[:, 0]))[0]) + at + 1} has no valid time "
                         f"stamp")
    check_times(a[:, 0], str(path))
    nan = ~np.isfinite(a[:, 1:]).all(axis=1)
    beyond = corrupt_samples(a[:, 1:4], a[:, 4:7], str(path), first_row=at + 1)
    bad = nan | beyond
    faults = ()
    if bad.any():  # isolated bad samples are skipped, and said so
        if bad.mean() > 0.5 or (~bad).sum() < 2:
            raise InputError(f"{path}: {int(bad.sum())} of {len(a)} rows have NaN or inf values or values "
                             f"{BEYOND_LIMITS}")
        faults = tuple(f"{int(m.sum())} {what} skipped" for m, what in (
            (nan, "NaN/inf samples"), (beyond, f"samples {BEYOND_LIMITS} (corrupt)")) if m.any())
        a = a[~bad]
    check_si_units(a[:, 0], a[:, 4:7], str(path), a[:, 1:4])
    fast = float(np.percentile(np.linalg.norm(a[:, 1:4], axis=1), 99))
    if fast > GYR_NOTE_RAD_S:
        faults += (f"gyro rates reach {fast:.0f} rad/s (99th percentile), beyond most gyros' +/-2000 deg/s "
                   f"({GYR_NOTE_RAD_S:.1f} rad/s): are they deg/s?",)
    else:
        faults += deg_s_note(a[:, 0], a[:, 1:4], a[:, 4:7])
    return ImuSeq(t_s=a[:, 0], gyr_rad_s=a[:, 1:4], acc_m_s2=a[:, 4:7], name=name or Path(path).stem, faults=faults,
                  sample_timing=timing)


def imu_csv_text(imu: ImuSeq) -> str:
    """The recording as SI CSV text: ``# sample_timing = start`` if its samples start their interval, the header
    line, then one line per sample."""
    a = np.column_stack([imu.t_s, imu.gyr_rad_s, imu.acc_m_s2])
    buf = io.StringIO()
    if imu.sample_timing != "end":
        buf.write(f"# sample_timing = {imu.sample_timing}\n")
    np.savetxt(buf, a, delimiter=",", fmt="%.9f", header=IMU_CSV_HEADER, comments="")
    return buf.getvalue()


def write_imu_csv(path, imu: ImuSeq) -> None:
    write_text(path, imu_csv_text(imu))


def write_track(path, track: Track, overwrite: bool = True) -> None:
    """Write a track as TUM (``t tx ty tz qx qy qz qw``, zero translation) or CSV (``t_s,qw,qx,qy,qz``)."""
    path = Path(path)
    q = track.quat_wxyz
    buf = io.StringIO()
    if path.suffix == ".tum":
        a = np.column_stack([track.t_s, np.zeros((len(q), 3)), q[:, 1:], q[:, :1]])
        np.savetxt(buf, a, fmt="%.9f", delimiter=" ")
    elif path.suffix == ".csv":
        np.savetxt(buf, np.column_stack([track.t_s, q]), fmt="%.9f", delimiter=",", header=TRACK_CSV_HEADER,
                   comments="")
    else:
        raise InputError(f"{path}: output must end in .tum or .csv")
    write_text(path, buf.getvalue(), overwrite=overwrite)


def read_track(path, strict_unit: bool = False) -> Track:
    """A TUM (``t tx ty tz qx qy qz qw``) or CSV (``t_s,qw,qx,qy,qz``) track. With ``strict_unit`` a quaternion
    whose norm is off 1 by more than UNIT_TOL is an error (else every quaternion is normalised)."""
    path = Path(path)
    if path.suffix == ".csv":
        a = _read_table(path, TRACK_CSV_HEADER, 5)
        t, q = a[:, 0], a[:, 1:5]
    elif path.suffix == ".tum":
        rows = [ln for ln in _read_text(path).splitlines() if ln.strip() and not ln.startswith("#")]
        if not rows:
            raise InputError(f"{path}: no TUM rows")
        try:
            a = np.loadtxt(io.StringIO("\n".join(rows)), ndmin=2)
        except ValueError as e:
            raise InputError(f"{path}: unreadable TUM row ({str(e).splitlines()[0][:100]})") from None
        if a.size == 0 or a.shape[1] != 8:
            raise InputError(f"{path}: TUM rows need 8 columns 't tx ty tz qx qy qz qw'")
        t, q = a[:, 0], np.column_stack([a[:, 7], a[:, 4:7]])
    else:
        raise InputError(f"{path}: track files must end in .tum or .csv")
    if len(t) < 2:
        raise InputError(f"{path}: {len(t)} row(s), need at least 2")
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise InputError(f"{path}: quaternion in row {int(np.flatnonzero(bad)[0]) + 1} is NaN or inf")
    if strict_unit:
        off = np.abs(np.linalg.norm(q, axis=1) - 1.0)
        if off.max() > UNIT_TOL:
            i = int(np.argmax(off))
            raise InputError(f"{path}: quaternion in row {i + 1} is not a unit quaternion (norm "
                             f"{np.linalg.norm(q[i]):.4g})")
    check_times(t, str(path))
    return Track(t_s=t, quat_wxyz=q, name=path.stem)


MAX_TRUTH_RATE_RAD_S = float(np.radians(1000.0))  # faster than a hand-held rig turns; ESE650 1-9 peak at 570 deg/s
MAX_GLITCH_S = 1.0


def truth_glitches(t_s: np.ndarray, quat_wxyz: np.ndarray, max_rate_rad_s: float = MAX_TRUTH_RATE_RAD_S,
                   max_glitch_s: float = MAX_GLITCH_S) -> tuple[np.ndarray, np.ndarray]:
    """Frames of a motion-capture track that sit on a displaced stretch (a marker swap: the track jumps away
    and back). A jump is a frame step faster than max_rate_rad_s; the frames between two jumps at most
    max_glitch_s apart are flagged. Returns (flagged mask per frame, jump indices i: step from frame i to i+1).
    A jump with no return within max_glitch_s flags nothing: which side is right cannot be told."""
    n = len(t_s)
    bad = np.zeros(n, bool)
    if n < 2:
        return bad, np.zeros(0, int)
    ang = quat.angle(quat.mul(quat.conj(quat_wxyz[:-1]), quat_wxyz[1:]))
    dt = np.maximum(np.diff(t_s), 1e-9)
    jumps = np.flatnonzero(ang / dt > max_rate_rad_s)
    for a, b in zip(jumps[:-1], jumps[1:]):
        if t_s[b] - t_s[a + 1] <= max_glitch_s:
            bad[a + 1:b + 1] = True
    return bad, jumps


def vicon_track(vic: Vicon, regularise: bool = True, max_rate_rad_s: float = MAX_TRUTH_RATE_RAD_S,
                max_glitch_s: float = MAX_GLITCH_S) -> tuple[Track, dict]:
    """Ground truth as a Track: NaN frames and displaced stretches (``truth_glitches``) dropped, stamps optionally
    regularised to the frame clock.

    Vicon frames are regular while their stamps jitter by several ms; a robust linear fit of stamp against
    frame index gives the frame times. Returns the track and info (period, jitter, NaN frames, glitches).
    """
    t = vic.t_s
    k = np.arange(t.size, dtype=float)
    info = {"frames": int(t.size)}
    if regularise:
        p = np.polyfit(k, t, 1)
        for _ in range(3):  # reweight away outlying stamps
            r = t - np.polyval(p, k)
            s = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-6
            w = np.abs(r) < 4 * s
            p = np.polyfit(k[w], t[w], 1)
        tr = np.polyval(p, k)
        info.update(period_s=float(p[0]), stamp_jitter_ms=float(np.std(t - tr) * 1e3))
        t = tr
    ok = np.isfinite(vic.R_wb).all(axis=(1, 2))
    info["nan_frames"] = int((~ok).sum())
    t = t[ok]
    q = quat.make_continuous(quat.from_matrix(vic.R_wb[ok]))
    bad, jumps = truth_glitches(t, q, max_rate_rad_s, max_glitch_s)
    info["jumps"] = int(jumps.size)
    info["glitch_frames"] = int(bad.sum())
    if bad.any():
        info["glitch_intervals_s"] = [(round(a, 3), round(b, 3)) for a, b in intervals(bad, t - t[0])]
    return Track(t_s=t[~bad], quat_wxyz=q[~bad], name=vic.name), info
