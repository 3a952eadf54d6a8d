"""How the gyro reads in motion against at rest, measured against the truth: a diagnostic behind docs/results.md.

For each BROAD trial the recording is cut into windows of ``--window-s``. In each, the gyro's own rotation (each
sample's rate over the interval its sample timing gives it, no bias removed) is compared with the truth's: the
rotation between them over the window's length is the gyro's mean error in the body frame at the window's start,
rad/s. Windows wholly outside the movement mask give the rest error (the bias every estimator measures at rest).
Windows wholly inside it are fitted as error = b + M w (w the window's mean rate; M the scale and misalignment
between the gyro's and the truth's frames), and b minus the rest error is the bias change in motion, in the body
frame and about the world vertical (what drives a 6-axis heading); M's diagonal is the gyro's scale error against
the truth per body axis (positive: it reads high), and from the symmetric part of its off-diagonal the coupling of
the gyro's axes. Printed beside them: the sample-by-sample
integration's commutation (coning) term in motion, (1/12) w_k-1 x w_k dt, about the world vertical, and the
smoother's own estimate of the change (its bias track in motion minus at rest) at each
``--bias-rw``.
The truth is used throughout: a measurement of the data, not a method.

``--bound`` adds a second table: what the measured errors cost each estimator. Each trial is scored three times,
its gyro as recorded, with M undone about the rest error, and with the bias change in motion removed as well
(where the movement mask says the rig moves); a bound on what a gyro calibration could give, not a method (M and
the change are fitted to the trial's own truth).

    python -m orientrack.benchmarks.studies.motion_bias --data-root ../shared/data/broad [--datasets 1,4,32] [--bound]
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from orientrack import estimators
from orientrack.data import quat
from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from orientrack.data.roots import open_root
from orientrack.data.model import ImuSeq, InputError, Track
from orientrack.estimators.base import held_over_step
from orientrack.estimators.kernels import dead_reckon
from ..evaluate import evaluate, load_broad

MIN_WINDOWS = 3  # windows of each kind a trial needs for its figures
# the estimators --bound scores, and the gyros it scores them on
BOUND_ESTIMATORS = (("smoother", {}, "smoother"), ("vqf_offline", {}, "vqf_offline"))
BOUND_GYROS = (("as recorded", False, False), ("M undone", True, False), ("M and the change undone", True, True))


@dataclasses.dataclass(frozen=True)
class MotionBias:
    """One recording's measurement (rad/s; body frame unless named vertical): the rest error, the bias change in motion
    (b - rest, and about the world vertical), M's diagonal (the gyro's relative scale error against the truth, per
    body axis) and the symmetric part of its off-diagonal (xy, xz, yz: the axes' coupling, which a rotation between
    the gyro's and the truth's frames does not give), the coning term about the vertical, and the windows used."""

    rest_rad_s: np.ndarray
    change_rad_s: np.ndarray
    matrix: np.ndarray  # M (3, 3): error = change + M w in motion, w the rate with the rest error removed
    scale_error: np.ndarray
    coupling: np.ndarray
    change_vertical_rad_s: float
    coning_vertical_rad_s: float
    n_rest: int
    n_motion: int


def truth_at(imu: ImuSeq, truth: Track) -> np.ndarray:
    """The truth's quaternion at each IMU stamp it has an exact row for, NaN elsewhere (BROAD's truth shares the IMU
    clock)."""
    q = np.full((len(imu), 4), np.nan)
    i = np.searchsorted(imu.t_s, truth.t_s)
    ok = (i < len(imu)) & (imu.t_s[np.minimum(i, len(imu) - 1)] == truth.t_s)
    q[i[ok]] = truth.quat_wxyz[ok]
    return q


def _windows(imu: ImuSeq, q_truth: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
    """First and last sample index of each window of ``window`` steps with truth at both ends."""
    s = np.arange(0, len(imu) - window, window)
    e = s + window
    ok = np.isfinite(q_truth[s, 0]) & np.isfinite(q_truth[e, 0])
    return s[ok], e[ok]


def window_errors(imu: ImuSeq, q_truth: np.ndarray, s: np.ndarray, e: np.ndarray, bias_rad_s: np.ndarray,
                  regressors: bool = True):
    """The gyro's error over each window s -> e, integrated with ``bias_rad_s`` removed: the rotation vector (rad, body
    frame at s) of its rotation over the window times the truth's inverse; and (``regressors``, else None, None) its
    regressors to first order, the error being sum_k R_sk (c + M w_k) dt_k over the window's steps k (R_sk the
    rotation from sample k's frame to s's, w_k the step's rate): (W, 3, 3) for c and (W, 3, 3, 3) for M (row, M's
    row, M's column)."""
    gyr, = held_over_step(imu.sample_timing, imu.gyr_rad_s)
    gyr = np.ascontiguousarray(gyr)
    d = dead_reckon(imu.t_s, gyr, np.broadcast_to(bias_rad_s, gyr.shape).copy(), np.array([1.0, 0.0, 0.0, 0.0]))
    gyro_rel = quat.mul(quat.conj(d[s]), d[e])
    truth_rel = quat.mul(quat.conj(q_truth[s]), q_truth[e])
    err = quat.log(quat.mul(gyro_rel, quat.conj(truth_rel)))
    if not regressors:
        return err, None, None
    R = quat.to_matrix(d)
    dt = np.diff(imu.t_s)
    w = gyr[:-1] - bias_rad_s
    P = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(R[:-1] * dt[:, None, None], axis=0)])
    Q = np.concatenate([np.zeros((1, 3, 3, 3)),
                        np.cumsum(R[:-1, :, :, None] * (w * dt[:, None])[:, None, None, :], axis=0)])
    Rs_T = np.transpose(R[s], (0, 2, 1))
    A = Rs_T @ (P[e] - P[s])
    B = np.einsum("wij,wjab->wiab", Rs_T, Q[e] - Q[s])
    return err, A, B


def coning_rad_s(imu: ImuSeq) -> np.ndarray:
    """(N, 3) the commutation term of integrating sample by sample, (1/12) w_k-1 x w_k dt_k, rad/s, body frame (zero
    for the first sample)."""
    w = imu.gyr_rad_s
    out = np.zeros_like(w)
    out[1:] = np.cross(w[:-1], w[1:]) * np.diff(imu.t_s)[:, None] / 12.0
    return out


def motion_bias(imu: ImuSeq, truth: Track, moving: np.ndarray, window_s: float) -> MotionBias:
    """The measurement above for one recording; ``moving`` (N,) the samples in motion (BROAD's movement mask)."""
    q = truth_at(imu, truth)
    window = max(2, int(round(window_s * imu.rate_hz)))
    s, e = _windows(imu, q, window)
    moved = np.r_[0, np.cumsum(moving)]
    frac = (moved[e + 1] - moved[s]) / (e + 1 - s)
    rest, motion = frac == 0, frac == 1
    if rest.sum() < MIN_WINDOWS or motion.sum() < MIN_WINDOWS:
        raise InputError(f"{imu.name}: {int(rest.sum())} rest and {int(motion.sum())} motion windows of "
                         f"{window_s:g} s with truth at both ends; need {MIN_WINDOWS} of each")
    err, _, _ = window_errors(imu, q, s[rest], e[rest], np.zeros(3), regressors=False)
    rest_err = (err / (imu.t_s[e[rest]] - imu.t_s[s[rest]])[:, None]).mean(axis=0)
    err, A, B = window_errors(imu, q, s[motion], e[motion], rest_err)
    X = np.concatenate([A, B.reshape(len(A), 3, 9)], axis=2).reshape(-1, 12)
    coef = np.linalg.lstsq(X, err.reshape(-1), rcond=None)[0]
    change, M = coef[:3], coef[3:].reshape(3, 3)
    ok = moving & np.isfinite(q[:, 0])
    Rt = quat.to_matrix(q[ok])
    cw = np.einsum("nij,nj->ni", Rt, coning_rad_s(imu)[ok])
    sym = 0.5 * (M + M.T)
    return MotionBias(rest_rad_s=rest_err, change_rad_s=change, matrix=M, scale_error=np.diag(M).copy(),
                      coupling=np.array([sym[0, 1], sym[0, 2], sym[1, 2]]),
                      change_vertical_rad_s=float(np.mean(Rt[:, 2, :] @ change)),
                      coning_vertical_rad_s=float(cw[:, 2].mean()), n_rest=int(rest.sum()),
                      n_motion=int(motion.sum()))


def corrected_imu(imu: ImuSeq, m: MotionBias, moving: np.ndarray, matrix: bool = True,
                  change: bool = True) -> ImuSeq:
    """The recording with the gyro errors ``m`` measures undone: rest + (I - M)(gyr - rest) (``matrix``), minus the
    bias change where ``moving`` (``change``)."""
    gyr = imu.gyr_rad_s
    if matrix:
        gyr = m.rest_rad_s + (gyr - m.rest_rad_s) @ (np.eye(3) - m.matrix).T
    if change:
        gyr = gyr - np.outer(moving, m.change_rad_s)
    return dataclasses.replace(imu, gyr_rad_s=np.ascontiguousarray(gyr))


def bound_scores(ds, m: MotionBias) -> np.ndarray:
    """(gyros, estimators, 2): inclination and total RMSE (deg) of each of BOUND_ESTIMATORS on each of BOUND_GYROS
    of dataset ``ds`` (scored as ``bench`` scores BROAD)."""
    out = np.empty((len(BOUND_GYROS), len(BOUND_ESTIMATORS), 2))
    for i, (_, matrix, change) in enumerate(BOUND_GYROS):
        imu = corrected_imu(ds.imu, m, ds.score_mask, matrix, change)
        for j, (name, values, _) in enumerate(BOUND_ESTIMATORS):
            r = evaluate(name, imu, ds.gt, params=estimators.make_params(name, values), warm=False,
                         score_mask=ds.score_mask)
            out[i, j] = r.scores.inclination_rmse_deg, r.scores.total_rmse_deg
    return out


def smoother_change(imu: ImuSeq, moving: np.ndarray, values: dict) -> np.ndarray:
    """The smoother's bias track (rad/s, body) in motion minus at rest, with parameters ``values``."""
    b = estimators.make("smoother", values).run(imu).bias_rad_s
    return b[moving].mean(axis=0) - b[~moving].mean(axis=0)


def _deg(v) -> str:
    return ", ".join(f"{x:+.3f}" for x in np.degrees(v))


@guarded(prog="motion_bias")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.motion_bias", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True, help="a folder of BROAD trials")
    ap.add_argument("--datasets", default=None, help="trial numbers, e.g. 1-12 or 1,4,32 (default: every one)")
    ap.add_argument("--window-s", type=float, default=2.0)
    ap.add_argument("--bias-rw", default="1e-5,3e-4",
                    help="the smoother's bias_rw_rad_s2_sqrt_hz values to show its own estimate at ('' for none)")
    ap.add_argument("--bound", action="store_true",
                    help="also score the estimators with the measured gyro errors undone (a second table)")
    a = ap.parse_args(argv)
    if not (np.isfinite(a.window_s) and a.window_s > 0):
        raise InputError(f"--window-s must be a positive number of seconds, got {a.window_s}")
    try:
        rws = [float(v) for v in a.bias_rw.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--bias-rw must be numbers separated by commas, got {a.bias_rw!r}") from None
    for rw in rws:
        estimators.make_params("smoother", {"bias_rw_rad_s2_sqrt_hz": rw}, "--bias-rw")
    root = open_root(a.data_root)
    if root.kind != "broad":
        raise InputError(f"{a.data_root}: not a folder of BROAD trials (motion_bias reads BROAD's movement mask)")
    ns = parse_datasets(a.datasets, "--datasets") if a.datasets else root.datasets()
    unknown = [n for n in ns if n not in root.datasets()]
    if unknown:
        raise InputError(f"--datasets: {unknown} not in {a.data_root}")
    print(f"Gyro error against the truth, {a.window_s:g} s windows, deg/s (body x, y, z unless vertical)\n")
    cols = ["trial", "windows rest / motion", "rest error", "change in motion", "change about the vertical",
            "coning about the vertical", "scale error %", "coupling % (xy, xz, yz)"] + [f"smoother's change, bias rw {rw:g}" for rw in rws]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    vert, bounds = [], {}
    for n in ns:
        ds = load_broad(root, n)
        try:
            m = motion_bias(ds.imu, ds.gt, ds.score_mask, a.window_s)
        except InputError as e:  # too short a rest or motion for the windows: the other trials still count
            print(f"| {n} | n/a: {str(e).split(': ', 1)[-1]} |" + " |" * (len(cols) - 2), flush=True)
            continue
        vert.append(m.change_vertical_rad_s)
        if a.bound:
            bounds[n] = bound_scores(ds, m)
        cells = [str(n), f"{m.n_rest} / {m.n_motion}", _deg(m.rest_rad_s), _deg(m.change_rad_s),
                 f"{np.degrees(m.change_vertical_rad_s):+.3f}", f"{np.degrees(m.coning_vertical_rad_s):+.4f}",
                 ", ".join(f"{x * 100:+.2f}" for x in m.scale_error), ", ".join(f"{x * 100:+.2f}" for x in m.coupling)]
        cells += [_deg(smoother_change(ds.imu, ds.score_mask, {"bias_rw_rad_s2_sqrt_hz": rw})) for rw in rws]
        print("| " + " | ".join(cells) + " |", flush=True)
    if vert:
        print(f"\nmean |change about the vertical| over {len(vert)} trials: {np.degrees(np.mean(np.abs(vert))):.3f} "
              "deg/s")
    if bounds:
        _print_bounds(bounds)
    return 0


def _print_bounds(bounds: dict) -> None:
    """The --bound table: per trial and over the trials, inclination / total deg of each estimator on each gyro."""
    print("\nWith the measured gyro errors undone (a bound: fitted to each trial's truth), inclination / total deg\n")
    cols = ["trial"] + [f"{est}, {gyro}" for gyro, _, _ in BOUND_GYROS for _, _, est in BOUND_ESTIMATORS]
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))

    def cells(v):
        return [f"{x[0]:.2f} / {x[1]:.2f}" for x in v.reshape(-1, 2)]
    for n, v in bounds.items():
        print("| " + " | ".join([str(n)] + cells(v)) + " |")
    mean = np.mean(list(bounds.values()), axis=0)
    print("| " + " | ".join([f"**mean of {len(bounds)}**"] + [f"**{c}**" for c in cells(mean)]) + " |")


if __name__ == "__main__":
    sys.exit(main())
