"""Fit a rig calibration (per-axis offset, sensitivity and a small misalignment) against Vicon.

Accelerometer: raw_acc (counts) = off + A @ up_b, with up_b = R_wb^T e_z from Vicon at the IMU stamps;
a robust (Huber, IRLS) linear least squares over all training samples, linear acceleration being the
outliers. Gyro, in two steps: (1) the mean raw rate over windows of 5 Vicon frames (offset from each
recording's rest window removed) = A_g @ omega_b, omega_b from the Vicon rotation across the window; robust
least squares. The regressor there is a differenced Vicon rotation, so its errors bias the gains low
(errors in variables), which step (2) removes.
(2) ``refine_gyro``: the calibrated gyro integrated over ``gyr_window_s`` windows must reproduce the Vicon
rotation across each window; Gauss-Newton on a 3x3 correction of A_g with a gyro-bias offset per recording,
Huber-weighted. Vicon enters only the residual, so its noise does not bias the gains.
The IMU-Vicon clock offset of each recording is estimated first (calibration.clock) with the seed
calibration. The result is expressed in the RigCalibration model: value = M @ (sign * (raw - off) / sens).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from orientrack.data import quat
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot
from orientrack.data.model import TRUTH_MAX_GAP_S, InputError, in_truth
from . import model
from .clock import estimate_offset
from .pipeline import calibrate_raw


@dataclass
class FitReport:
    calib: model.RigCalibration
    acc_rms_counts: np.ndarray
    gyr_rms_counts: np.ndarray
    n_acc: int
    n_gyr: int
    clock_offsets_s: dict


def huber_lstsq(X: np.ndarray, y: np.ndarray, k: float = 1.345, iters: int = 20) -> np.ndarray:
    """Huber-weighted least squares y ~ X b by iteratively reweighted least squares."""
    b = np.linalg.lstsq(X, y, rcond=None)[0]
    for _ in range(iters):
        r = y - X @ b
        s = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-12
        u = np.abs(r) / (k * s)
        w = np.where(u <= 1, 1.0, 1.0 / u)
        sw = np.sqrt(w)
        b_new = np.linalg.lstsq(X * sw[:, None], y * sw, rcond=None)[0]
        if np.allclose(b_new, b, rtol=1e-10, atol=1e-12):
            b = b_new
            break
        b = b_new
    return b


def _samples(root: DataRoot, n: int, base: model.RigCalibration):
    raw = read_imu_raw(root.imu_path(n))
    gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
    imu = calibrate_raw(raw, base)
    off = estimate_offset(imu, gt)
    tg = gt.t_s - off
    m = (raw.t_s > tg[0] + 0.5) & (raw.t_s < tg[-1] - 0.5)
    m &= in_truth(tg, raw.t_s)  # not across a truth dropout or a dropped glitch
    q = quat.slerp(tg, gt.quat_wxyz, raw.t_s[m])
    up_b = quat.rotate(quat.conj(q), [0.0, 0.0, 1.0])
    acc_raw = raw.vals[list(base.acc_rows)][:, m].T
    # gyro: windows of 5 truth frames without dropouts
    rest = model.initial_rest_samples(raw, base.rest_s)
    g_raw = raw.vals[list(base.gyr_rows)].T - raw.vals[list(base.gyr_rows)][:, rest].mean(axis=1)
    span = 5
    starts = np.arange(0, len(tg) - span, span)
    ta, tb = tg[starts], tg[starts + span]
    ok = (tb - ta) < span * 0.015
    ok &= (ta > raw.t_s[0]) & (tb < raw.t_s[-1])
    ta, tb, st = ta[ok], tb[ok], starts[ok]
    rel = quat.mul(quat.conj(gt.quat_wxyz[st]), gt.quat_wxyz[st + span])
    w_b = quat.log(rel) / (tb - ta)[:, None]
    # mean raw rate over [ta, tb] by integrating the (zero-order-held) samples
    cum = np.vstack([np.zeros(3), np.cumsum(g_raw[:-1] * np.diff(raw.t_s)[:, None], axis=0)])
    ia = np.interp(ta, raw.t_s, np.arange(len(raw.t_s)))
    ib = np.interp(tb, raw.t_s, np.arange(len(raw.t_s)))
    Ia = np.column_stack([np.interp(ia, np.arange(len(cum)), cum[:, i]) for i in range(3)])
    Ib = np.column_stack([np.interp(ib, np.arange(len(cum)), cum[:, i]) for i in range(3)])
    g_mean = (Ib - Ia) / (tb - ta)[:, None]
    sat = model.saturation_flags(raw) | ~imu.gyr_valid_or_all()  # saturated or frozen: no rate information
    sat_w = np.array([sat[(raw.t_s >= a) & (raw.t_s <= b)].any() for a, b in zip(ta, tb)])
    acc_ok = ~model.saturation_flags(raw)[m]
    return acc_raw[acc_ok], up_b[acc_ok], g_mean[~sat_w], w_b[~sat_w], off, (raw, gt)


def _rotation_windows(imu, gt, off: float, window_s: float):
    """Windows [a, b] (sample indices) of about window_s that the gyro covers with rate (no frozen, saturated
    or missing samples) and Vicon covers without dropouts (> 50 ms), after the first second; and the Vicon
    orientation at the IMU stamps (clock offset applied)."""
    t = imu.t_s
    tv = gt.t_s - off
    k = max(2, int(round(window_s * imu.rate_hz)))
    bad = ~imu.gyr_valid_or_all()
    if imu.saturated is not None:
        bad = bad | imu.saturated
    bad_cum = np.r_[0, np.cumsum(bad)]
    big_gap = np.diff(tv) > TRUTH_MAX_GAP_S
    rows = []
    for a in range(0, len(t) - k, k):
        b = a + k
        if t[a] < max(t[0] + 1.0, tv[0]) or t[b] > tv[-1]:
            continue
        if bad_cum[b + 1] - bad_cum[a] > 0:
            continue
        ia, ib = np.searchsorted(tv, t[a]), np.searchsorted(tv, t[b])
        if big_gap[max(0, ia - 1):min(len(big_gap), ib + 1)].any():
            continue
        rows.append((a, b))
    q_v = quat.slerp(tv, gt.quat_wxyz, np.clip(t, tv[0], tv[-1]))
    return rows, q_v


def _window_system(imu, rows, q_v):
    """Per window: the rotation residual r = log(R_g^T R_v) (rad, end frame) between the integrated gyro R_g and
    Vicon R_v, and its Jacobians with respect to a correction C of the rate (omega -> (I + C) omega, C row-major)
    and to a bias offset (omega -> omega + db): d r = J_C vec(C) + J_b db."""
    from orientrack.estimators.kernels import dead_reckon
    t, g = imu.t_s, imu.gyr_rad_s
    R = quat.to_matrix(dead_reckon(t, g, np.zeros_like(g), np.array([1.0, 0.0, 0.0, 0.0])))
    JC, Jb, r = [], [], []
    for a, b in rows:
        dt = np.diff(t[a:b + 1])
        Rk = np.einsum("ji,kjl->kil", R[a], R[a + 1:b + 1])  # sample k+1 relative to the window start
        Rb = Rk[-1]
        M = np.einsum("ji,kjl->kil", Rb, Rk)  # R_b^T R_{k+1}: a rate perturbation at k seen in the end frame
        JC.append(np.einsum("kij,kl,k->ijl", M, g[a:b], dt).reshape(3, 9))
        Jb.append(np.einsum("kij,k->ij", M, dt))
        rel_v = quat.mul(quat.conj(q_v[a]), q_v[b])
        r.append(quat.log(quat.mul(quat.conj(quat.from_matrix(Rb)), rel_v)[None])[0])
    return JC, Jb, r


def refine_gyro(recs: list, calib_of, Ag: np.ndarray, window_s: float = 1.0, iters: int = 3):
    """Refine the gyro model raw - off = Ag @ omega so that the integrated gyro reproduces Vicon's rotation over
    window_s windows of every recording in recs ((raw, gt, clock offset s) each); calib_of(Ag) is the
    RigCalibration for a given Ag. Returns (Ag, RMS window residual before, after; deg)."""
    from .pipeline import calibrate_raw
    rms = []
    windows = [None] * len(recs)  # stamps, rate validity and saturation do not depend on the gains: once
    for it in range(iters + 1):
        calib = calib_of(Ag)
        Js, ys = [], []
        for d, (raw, gt, off) in enumerate(recs):
            imu = calibrate_raw(raw, calib)
            if windows[d] is None:
                windows[d] = _rotation_windows(imu, gt, off, window_s)
            JC, Jb, r = _window_system(imu, *windows[d])
            for jc, jb, rr in zip(JC, Jb, r):
                J = np.zeros((3, 9 + 3 * len(recs)))
                J[:, :9] = jc
                J[:, 9 + 3 * d:12 + 3 * d] = jb
                Js.append(J)
                ys.append(rr)
        if not ys:
            raise InputError("calibration fit: no gyro window with rate and Vicon coverage to refine the gyro on")
        A, y = np.vstack(Js), np.concatenate(ys)
        rms.append(float(np.degrees(np.sqrt(np.mean(y ** 2)))))
        if it == iters:
            break
        x = huber_lstsq(A, y)
        C = x[:9].reshape(3, 3)
        Ag = Ag @ np.linalg.inv(np.eye(3) + C)
    return Ag, rms[0], rms[-1]


def fit(root: DataRoot, datasets: list[int], base: model.RigCalibration = model.SEED,
        report: bool = False, refine: bool = True, gyr_window_s: float = 1.0):
    """Fit on ``datasets`` (each must have Vicon). Returns a RigCalibration (or a FitReport). refine=False stops
    after the window-rate gyro fit (step 1 of the module docstring)."""
    if not datasets:
        raise InputError("calibration fit needs at least one dataset with Vicon")
    for n in datasets:
        if not root.has_vicon(n):
            raise InputError(f"{root.vicon_path(n)}: no Vicon file; datasets without truth cannot be used to fit")
    A_raw, UP, G_raw, W, offs, recs = [], [], [], [], {}, []
    for n in datasets:
        a, u, g, w, off, (raw, gt) = _samples(root, n, base)
        recs.append((raw, gt, off))
        A_raw.append(a)
        UP.append(u)
        G_raw.append(g)
        W.append(w)
        offs[n] = off
    A_raw, UP, G_raw, W = map(np.vstack, (A_raw, UP, G_raw, W))
    X = np.column_stack([UP, np.ones(len(UP))])
    Aa = np.empty((3, 3))
    off_a = np.empty(3)
    res_a = np.empty(3)
    for i in range(3):
        b = huber_lstsq(X, A_raw[:, i])
        Aa[i], off_a[i] = b[:3], b[3]
        res_a[i] = np.sqrt(np.median((A_raw[:, i] - X @ b) ** 2))
    Ag = np.empty((3, 3))
    res_g = np.empty(3)
    for i in range(3):
        b = huber_lstsq(W, G_raw[:, i])
        Ag[i] = b
        res_g[i] = np.sqrt(np.median((G_raw[:, i] - W @ b) ** 2))

    def to_model(A, signs):
        # raw - off = A @ value  =>  value = A^-1 (raw - off) = M @ (sign * (raw - off) / sens)
        C = np.linalg.inv(A)
        sens = np.asarray(signs) / np.diag(C)
        if np.any(sens <= 0):
            raise InputError("calibration fit: a fitted sensitivity has the wrong sign (channel map broken?)")
        M = C @ np.diag(sens * np.asarray(signs))
        return tuple(float(x) for x in sens), tuple(tuple(float(x) for x in r) for r in M)

    acc_sens, acc_M = to_model(Aa, base.acc_signs)

    def calib_of(A):
        gyr_sens, gyr_M = to_model(A, base.gyr_signs)
        return replace(base, name=f"fit-{'-'.join(map(str, datasets))}", acc_counts_per_g=acc_sens,
                       gyr_counts_per_rad_s=gyr_sens, acc_offset_counts=tuple(float(x) for x in off_a),
                       acc_misalignment=acc_M, gyr_misalignment=gyr_M, gyr_bias_from_rest=True, gyr_scale_std=0.0,
                       acc_scale_std=0.0)

    source = {"method": "robust least squares against Vicon (calibration/fit.py)",
              "datasets": ",".join(map(str, datasets)),
              "acc_residual_counts": ", ".join(f"{x:.2f}" for x in res_a),
              "gyr_residual_counts": ", ".join(f"{x:.2f}" for x in res_g),
              "clock_offsets_ms": ", ".join(f"{k}:{v * 1e3:.1f}" for k, v in offs.items()),
              "gyr_offset": "from each recording's rest window"}
    if refine:
        Ag, before, after = refine_gyro(recs, calib_of, Ag, gyr_window_s)
        source["gyr_refined"] = (f"integrated over {gyr_window_s:g} s windows; RMS window rotation residual "
                                 f"{before:.3f} -> {after:.3f} deg")
    calib = replace(calib_of(Ag), source=source)
    if report:
        return FitReport(calib, res_a, res_g, len(A_raw), len(G_raw), offs)
    return calib
