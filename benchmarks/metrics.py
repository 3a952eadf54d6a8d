"""Scoring an orientation track against ground truth (pure functions).

Error quaternion in the world frame: e = q_est * q_gt^-1, decomposed as e = Tz(theta) * S with Tz a
rotation about world z (the heading error) and S about a horizontal axis (its angle is the inclination
error). A 6-axis estimate cannot know absolute yaw, so a constant heading offset psi is removed first:
psi is the least-squares constant fitted to the wrapped heading errors theta over the scoring window
(start from their circular mean, then Gauss-Newton on the wrapped residuals until it settles).
Corrected error: e' = Tz(-psi) * e. Reported: inclination RMSE (|S|), heading RMSE (theta - psi),
total RMSE (angle of e'), and roll/pitch/yaw RMSE (ZYX Euler differences of the corrected estimate).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from orientrack.data import quat
from orientrack.data.model import TRUTH_MAX_GAP_S, UNKNOWN_GAP_S, InputError, Track, in_truth


@dataclass(frozen=True)
class Scores:
    n_matched: int
    window_s: tuple
    heading_offset_deg: float
    inclination_rmse_deg: float
    heading_rmse_deg: float
    total_rmse_deg: float
    roll_rmse_deg: float
    pitch_rmse_deg: float
    yaw_rmse_deg: float

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Matched:
    t_s: np.ndarray
    q_est: np.ndarray
    q_gt: np.ndarray
    index: np.ndarray  # indices into the estimate track


def match(est: Track, gt: Track, skip_s: float = 2.0, clock_offset_s: float = 0.0, max_gap_s: float = TRUTH_MAX_GAP_S,
          window_s: tuple | None = None, sample_mask: np.ndarray | None = None) -> Matched:
    """Ground truth slerped to the estimate's times, never extrapolated, never across dropouts.

    clock_offset_s: ground-truth clock minus IMU clock (gt stamps are shifted back by it).
    skip_s: seconds skipped after the start of the estimate (the initial rest).
    max_gap_s: estimate samples inside a ground-truth gap longer than this are excluded.
    window_s: optional absolute (start, end) in the IMU clock; overrides skip_s.
    sample_mask: optional (N,) bool over the estimate's samples, the recording's own scoring mask (BROAD's
      movement phase); overrides skip_s and window_s. A sample on a truth stamp is scored whatever gap follows it.
    """
    tg = gt.t_s - clock_offset_s
    t = est.t_s
    if sample_mask is not None:
        sample_mask = np.asarray(sample_mask, bool)
        if sample_mask.shape != t.shape:
            raise InputError(f"{est.name or 'estimate'}: scoring mask has {sample_mask.size} entries for {t.size} "
                             "samples")
        j = np.clip(np.searchsorted(tg, t), 0, len(tg) - 1)
        m = sample_mask & (in_truth(tg, t, max_gap_s) | (tg[j] == t))
    else:
        lo, hi = (t[0] + skip_s, np.inf) if window_s is None else window_s
        m = in_truth(tg, t, max_gap_s) & (t >= lo) & (t <= hi)
    idx = np.flatnonzero(m)
    if idx.size == 0:
        where = f"{est.name or 'estimate'} and {gt.name or 'ground truth'}"
        step = float(np.median(np.diff(tg))) if len(tg) > 1 else math.inf
        if t[-1] >= tg[0] and t[0] <= tg[-1] and step > max_gap_s:
            units = " (or, that far apart, its stamps are not seconds)" if step > UNKNOWN_GAP_S else ""
            raise InputError(f"{where}: the truth's frames are {step:.3f} s apart (median), more than the "
                             f"{max_gap_s:g} s gap that is slerped across, so no sample is scored: raise it "
                             f"(bench.max_gap_s; score and track: --max-gap-s){units}")
        scored = ("the scoring mask's samples" if sample_mask is not None else
                  f"scored from {lo:.3f} s, {skip_s:g} s skipped" if window_s is None else
                  f"scored window {lo:.3f}..{hi:.3f} s")
        raise InputError(f"{where}: no overlapping time range "
                         f"(estimate {t[0]:.3f}..{t[-1]:.3f} s, {scored}, truth {tg[0]:.3f}..{tg[-1]:.3f} s)")
    q_gt = quat.slerp(tg, gt.quat_wxyz, t[idx])
    return Matched(t_s=t[idx], q_est=est.quat_wxyz[idx], q_gt=q_gt, index=idx)


def fit_heading_offset(theta: np.ndarray) -> float:
    """Least-squares constant for wrapped angles theta (rad)."""
    psi = float(np.arctan2(np.mean(np.sin(theta)), np.mean(np.cos(theta))))
    for _ in range(20):
        step = float(np.mean(quat.wrap(theta - psi)))
        psi = float(quat.wrap(psi + step))
        if abs(step) < 1e-12:
            break
    return psi


def errors(q_est: np.ndarray, q_gt: np.ndarray, heading_offset_rad: float | None = None) -> dict:
    """Per-sample errors (rad): inclination, heading, total, roll, pitch, yaw; and the offset used."""
    e = quat.mul(q_est, quat.conj(q_gt))
    theta, incl = quat.twist_swing_z(e)
    psi = fit_heading_offset(theta) if heading_offset_rad is None else heading_offset_rad
    e_corr = quat.mul(quat.yaw_quat(-psi), e)
    q_corr = quat.mul(quat.yaw_quat(-psi), q_est)
    d_rpy = quat.wrap(quat.to_euler_zyx(q_corr) - quat.to_euler_zyx(q_gt))
    return {"heading_offset": psi, "inclination": incl, "heading": quat.wrap(theta - psi),
            "total": quat.angle(e_corr), "roll": d_rpy[:, 0], "pitch": d_rpy[:, 1], "yaw": d_rpy[:, 2]}


def rms_deg(x: np.ndarray) -> float:
    return float(np.degrees(np.sqrt(np.mean(np.square(x)))))


def score_matched(mt: Matched) -> tuple[Scores, dict]:
    err = errors(mt.q_est, mt.q_gt)
    s = Scores(n_matched=int(mt.t_s.size), window_s=(float(mt.t_s[0]), float(mt.t_s[-1])),
               heading_offset_deg=float(np.degrees(err["heading_offset"])),
               inclination_rmse_deg=rms_deg(err["inclination"]), heading_rmse_deg=rms_deg(err["heading"]),
               total_rmse_deg=rms_deg(err["total"]), roll_rmse_deg=rms_deg(err["roll"]),
               pitch_rmse_deg=rms_deg(err["pitch"]), yaw_rmse_deg=rms_deg(err["yaw"]))
    return s, err


def score(est: Track, gt: Track, **match_kw) -> tuple[Scores, dict]:
    """Scores of ``est`` against ``gt`` plus the per-sample errors (rad) and matched times."""
    mt = match(est, gt, **match_kw)
    s, err = score_matched(mt)
    err["t_s"] = mt.t_s
    err["q_gt"] = mt.q_gt
    return s, err


def score_tracks(est: Track, gt: Track, skip_s: float = 0.0, max_gap_s: float = TRUTH_MAX_GAP_S,
                 where: str = "", keep: bool = False) -> dict:
    """``score`` for two tracks in one clock, as the ``score`` command reports it: RMSEs (deg), samples scored,
    heading offset, and how many track stamps fall outside the truth's span (not scored); with ``keep`` also
    ``score``'s Scores and per-sample errors (keys "scores", "errors")."""
    t = est.t_s
    outside = int(np.sum((t < gt.t_s[0]) | (t > gt.t_s[-1])))
    if outside == len(t):
        raise InputError(f"{where or est.name}: no overlap in time (track {t[0]:.3f}..{t[-1]:.3f} s, truth "
                         f"{gt.t_s[0]:.3f}..{gt.t_s[-1]:.3f} s)")
    s, errs = score(est, gt, skip_s=skip_s, max_gap_s=max_gap_s)
    out = {"incl_rmse_deg": s.inclination_rmse_deg, "heading_rmse_deg": s.heading_rmse_deg,
           "total_rmse_deg": s.total_rmse_deg, "n_scored": s.n_matched, "heading_offset_deg": s.heading_offset_deg,
           "n_outside_truth": outside, "t_truth_s": [float(gt.t_s[0]), float(gt.t_s[-1])]}
    hint = truth_convention_hint(est, gt, s.total_rmse_deg, skip_s=skip_s, max_gap_s=max_gap_s)
    if hint:
        out["hint"] = hint
    return {**out, "scores": s, "errors": errs} if keep else out


# a truth scored this badly is read in the two other conventions users' files most often follow
HINT_ABOVE_DEG = 20.0


def truth_convention_hint(est: Track, gt: Track, total_deg: float, **score_kw) -> str:
    """"" unless the truth scores over HINT_ABOVE_DEG (total_deg, as ``score(est, gt, **score_kw)`` scores it) and,
    read as the other quaternion order (x, y, z, w in the qw, qx, qy, qz columns) or as the inverse rotation (world
    to sensor), scores under a quarter of that: then a line that says which and how well."""
    if not total_deg > HINT_ABOVE_DEG:
        return ""
    readings = (("with its quaternions read as x, y, z, w", gt.quat_wxyz[:, [3, 0, 1, 2]]),
                ("read as world to sensor (inverted)", quat.conj(gt.quat_wxyz)))
    for what, q in readings:
        alt = score(est, Track(t_s=gt.t_s, quat_wxyz=q, name=gt.name), **score_kw)[0]
        if alt.total_rmse_deg < total_deg / 4:
            return (f"the truth scores {total_deg:.1f} deg total; {what}, it scores {alt.total_rmse_deg:.2f}: one "
                    f"of the two is in another convention (both must be sensor to world, w first; TUM files: qx qy qz "
                    f"qw)")
    return ""
