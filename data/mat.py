"""MATLAB files: the ESE650 rig's raw IMU, Vicon and camera files, BROAD trials, and Vicon rotations as a truth
track. Every reader raises InputError with a one-line message naming the file and field."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import scipy.io

from . import quat
from .checks import deg_s_note
from .io import atomic_path
from .model import ImuSeq, InputError, RawImu, Recording, Track, Vicon, check_times, intervals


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


BROAD_KEYS = ("imu_gyr", "imu_acc", "opt_quat", "sampling_rate", "movement")
BROAD_TRIAL = re.compile(r"(\d+)_([A-Za-z0-9_]+)\.mat")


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
    if np.abs(norm - 1).max() > quat.UNIT_TOL:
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
