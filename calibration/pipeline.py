"""From a raw recording to a calibrated ImuSeq, recording every fault found on the way.

Faults handled (each is listed in ``ImuSeq.faults`` and so in every run's info):
- NaN / inf samples: dropped (an error when more than half the samples are bad);
- gaps (steps longer than 3x the median step): a cubic through up to four samples on each side is
  integrated across the gap in sub-steps, and the held rate of the gap step becomes the rotation vector of
  that rotation over its length (trapezoid when fewer samples exist) instead of the last sample;
  gaps longer than ``UNKNOWN_GAP_S`` carry no rate information (gyr_valid = False over them);
- saturated ADC counts: flagged; a saturated gyro channel makes the rate unknown (gyr_valid = False), a
  saturated accelerometer channel makes the estimators skip that sample's gravity direction, the batch
  smoother widen the IMU factor over it (``saturated_acc_m_s2``), and the fixed lag and the filters weigh their
  low-passed gravity direction down while it holds saturated samples;
- frozen gyro (calibration.faults): rate unknown;
- a one-sample spike (calibration.faults.spike_mask: a glitch, far off its neighbours' line while the samples around
  stay on theirs) of the rate or the specific force: replaced by the line through its neighbours (``despike``);
- SI recordings: a channel clipped at its full scale (calibration.faults.clipped_mask). A clipped specific force is
  reconstructed (``declip``) and flagged saturated, so that the estimators also widen or skip it; a clipped rate
  is noted, kept (the rotation over it is underestimated) and
  flagged (``ImuSeq.gyr_clipped``: the smoother's velocity model widens the rotation about a clipped axis).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from orientrack.data import quat
from orientrack.data.model import UNKNOWN_GAP_S, ImuSeq, InputError, RawImu, intervals, runs
from . import faults as F
from . import model


def drop_bad_samples(raw: RawImu) -> tuple[RawImu, list[str]]:
    bad = ~np.isfinite(raw.vals).all(axis=0)
    if not bad.any():
        return raw, []
    if bad.mean() > 0.5:
        raise InputError(f"{raw.name}: {int(bad.sum())} of {bad.size} samples are NaN or inf")
    keep = ~bad
    if keep.sum() < 10:
        raise InputError(f"{raw.name}: fewer than 10 finite samples")
    return RawImu(t_s=raw.t_s[keep], vals=raw.vals[:, keep], name=raw.name), \
        [f"{int(bad.sum())} NaN/inf samples skipped"]


def calibrate_raw(raw: RawImu, calib: model.RigCalibration = model.SEED, repair: bool = True,
                  refresh_bias: bool = False) -> ImuSeq:
    """Apply ``calib`` to ``raw``, then (``repair``) handle the faults listed in the module docstring.

    With ``refresh_bias`` the gyro bias is re-measured in every rest interval and interpolated linearly
    in time between them.
    """
    raw, found = drop_bad_samples(raw)
    imu = model.apply(raw, calib)
    sat_rows = (raw.vals <= 0) | (raw.vals >= model.ADC_MAX)
    if imu.saturated.any():
        rows = np.flatnonzero(sat_rows.any(axis=1))
        found.append(f"saturated ADC counts in {int(imu.saturated.sum())} samples (raw rows {rows.tolist()})")
    if not repair:
        return replace(imu, faults=tuple(found))
    gyr = imu.gyr_rad_s.copy()
    valid = ~sat_rows[list(calib.gyr_rows)].any(axis=0)
    g_counts = raw.vals[list(calib.gyr_rows)].T
    level = g_counts[model.initial_rest_samples(raw, calib.rest_s)].mean(axis=0)
    frozen = F.frozen_gyro_mask(raw.t_s, g_counts, level)
    if frozen.any():
        spans = intervals(frozen, raw.t_s - raw.t_s[0])
        found.append(f"frozen gyro in {int(frozen.sum())} samples: " +
                     ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in spans) + " (rate treated as unknown)")
        valid &= ~frozen
    gyr, acc, spike_notes = remove_spikes(raw.t_s, gyr, imu.acc_m_s2, valid, ~imu.saturated)
    found += spike_notes
    gyr, valid, gap_note = bridge_gaps(raw.t_s, gyr, valid, imu.sample_timing)
    found += gap_note
    gyr[~valid] = 0.0
    rest = F.quiet_mask(raw.t_s, gyr, acc, exclude=~valid)
    if refresh_bias and rest.any():
        spans = intervals(rest, raw.t_s)
        tc = np.array([(a + b) / 2 for a, b in spans])
        bias = np.array([gyr[(raw.t_s >= a) & (raw.t_s <= b)].mean(axis=0) for a, b in spans])
        track = np.column_stack([np.interp(raw.t_s, tc, bias[:, i]) for i in range(3)])
        gyr = np.where(valid[:, None], gyr - track, 0.0)
        found.append(f"gyro bias refreshed in {len(spans)} rest intervals")
    return replace(imu, gyr_rad_s=gyr, acc_m_s2=acc, gyr_valid=valid, rest=rest, faults=tuple(found))


def bridge_gaps(t_s: np.ndarray, gyr: np.ndarray, valid: np.ndarray, sample_timing: str):
    """Interpolated mean rate across gaps; none over gaps longer than UNKNOWN_GAP_S. The rate over the gap
    [t_k, t_k+1] is sample k's for a "start"-timed recording and sample k+1's for an "end"-timed one
    (ImuSeq.sample_timing). Returns (gyr, valid, notes)."""
    dt = np.diff(t_s)
    med = np.median(dt)
    gap = np.flatnonzero(dt > 3 * med)
    if gap.size == 0:
        return gyr, valid, []
    gyr_in = gyr
    gyr = gyr.copy()
    valid = valid.copy()
    long = dt[gap] > UNKNOWN_GAP_S
    from scipy.interpolate import CubicSpline
    n = len(t_s)
    end = sample_timing == "end"
    # where each sample says the rate is: its stamp (read there and held), or the middle of the step it averages
    at_s = t_s - 0.5 * med if end else t_s
    for k in gap:
        j = k + 1 if end else k  # the sample that holds over the gap
        if dt[k] > UNKNOWN_GAP_S:
            valid[j] = False
        elif valid[k] and valid[k + 1]:
            # mean rate over the gap from a cubic through up to 4 valid samples on each side
            idx = np.r_[np.arange(max(0, k - 3), k + 1), np.arange(k + 1, min(n, k + 5))]
            idx = idx[valid[idx]]
            if len(idx) >= 4:
                # integrate the interpolated rate in sub-steps (each at its start, or its middle, as the samples
                # are); the held rate is the equivalent rotation vector of the whole gap, so one step over the
                # gap reproduces that rotation
                cs = CubicSpline(at_s[idx], gyr_in[idx], axis=0)
                m = max(2, int(np.ceil(dt[k] / med)))
                h = dt[k] / m
                dq = quat.exp(cs(t_s[k] + (np.arange(m) + 0.5 * end) * h) * h)
                q = np.array([1.0, 0.0, 0.0, 0.0])
                for d in dq:
                    q = quat.mul(q, d)
                gyr[j] = quat.log(q) / dt[k]
            else:
                gyr[j] = 0.5 * (gyr_in[k] + gyr_in[k + 1])
    lost = dt[gap].sum() - med * gap.size
    note = f"{gap.size} gaps in the IMU stream ({lost:.2f} s missing, longest {dt[gap].max():.2f} s)"
    if long.any():
        note += f"; {int(long.sum())} longer than {UNKNOWN_GAP_S:.0f} s carry no rate"
    return gyr, valid, [note]


DECLIP_CAP = 3.0  # a reconstructed clipped value stays within this many times its clipping level


def declip(t_s: np.ndarray, x: np.ndarray, clipped: np.ndarray, cap: float = DECLIP_CAP) -> np.ndarray:
    """x (N, C) with each run of clipped samples (clipped (N, C)) of a channel replaced by a cubic through up to 4
    unclipped samples on each side, kept beyond the clipping level (the sensor felt at least that) and within cap
    times it; a run with fewer than 4 such samples keeps the level."""
    from scipy.interpolate import CubicSpline
    out = x.copy()
    for c in range(x.shape[1]):
        m = clipped[:, c]
        for a, b in zip(*runs(m)):
            idx = np.r_[np.arange(max(0, a - 4), a), np.arange(b, min(len(t_s), b + 4))]
            idx = idx[~m[idx]]
            if len(idx) < 4:
                continue
            level = x[a, c]
            r = np.sign(level) * CubicSpline(t_s[idx], x[idx, c])(t_s[a:b])  # along the level's sign
            out[a:b, c] = np.sign(level) * np.clip(r, abs(level), cap * abs(level))
    return out


def despike(t_s: np.ndarray, x: np.ndarray, spikes: np.ndarray) -> np.ndarray:
    """x (N, C) with each sample flagged in spikes (N,) (faults.spike_mask: never the first or last, never side by
    side) replaced by the line through its two neighbours at its stamp (t_s (N,) s)."""
    out = x.copy()
    out[spikes] = F.neighbours_line(t_s, x)[spikes[1:-1]]
    return out


def spikes_note(t_s: np.ndarray, x: np.ndarray, fixed: np.ndarray, spikes: np.ndarray, what: str,
                unit: str) -> list[str]:
    """One fault line for a sensor's spikes (x as read, fixed after despike), none if it has none."""
    k = np.flatnonzero(spikes)
    if not k.size:
        return []
    off = float(np.linalg.norm(x[k] - fixed[k], axis=1).max())
    at = ", ".join(f"{t_s[i] - t_s[0]:.2f}" for i in k[:5]) + (", ..." if k.size > 5 else "")
    return [f"{what} spikes in {k.size} samples (at {at} s; up to {off:.4g} {unit} off their neighbours' line): "
            f"each replaced by that line"]


def remove_spikes(t_s: np.ndarray, gyr: np.ndarray, acc: np.ndarray, gyr_ok=None, acc_ok=None):
    """The rates (N, 3) rad/s and specific forces (N, 3) m/s^2 with their one-sample spikes replaced (despike;
    only samples that are ok (N,) and have ok neighbours are tested), and the fault lines for them."""
    out, notes = [], []
    for x, ok, floor, what, unit in ((gyr, gyr_ok, F.SPIKE_GYR_FLOOR_RAD_S, "gyro", "rad/s"),
                                     (acc, acc_ok, F.SPIKE_ACC_FLOOR_M_S2, "accelerometer", "m/s^2")):
        m = F.spike_mask(t_s, x, floor, ok)
        fixed = despike(t_s, x, m) if m.any() else x
        out.append(fixed)
        notes += spikes_note(t_s, x, fixed, m, what, unit)
    return out[0], out[1], notes


def clipping_note(mask: np.ndarray, found: list, what: str, unit: str, then: str) -> list[str]:
    """One fault line for a sensor's clipped channels (clipped_mask's mask and levels), none if it has none."""
    if not found:
        return []
    levels = ", ".join(f"{'xyz'[c]} at {v:+.2f}" for c, v, _ in found)
    return [f"{what} clipped in {int(mask.any(axis=1).sum())} samples ({levels} {unit}: its full scale?): {then}"]


def repair_si(imu: ImuSeq, clipping: bool = True, spikes: bool = True) -> ImuSeq:
    """Fault handling for already calibrated SI input (no raw counts): one-sample spikes replaced (``spikes``),
    clipped channels found (``clipping``; the specific force reconstructed and flagged saturated), gaps bridged,
    rest intervals found."""
    gyr, acc, notes = imu.gyr_rad_s, imu.acc_m_s2, []
    if spikes:
        gyr, acc, notes = remove_spikes(imu.t_s, gyr, acc, imu.gyr_valid, None if imu.saturated is None else
                                        ~imu.saturated)
    none = (np.zeros(acc.shape, bool), [])
    acc_clip, acc_found = F.clipped_mask(acc, F.ACC_CLIP_FLOOR_M_S2) if clipping else none
    gyr_clip, gyr_found = F.clipped_mask(gyr, F.GYR_CLIP_FLOOR_RAD_S) if clipping else none
    notes += clipping_note(acc_clip, acc_found, "accelerometer", "m/s^2", "reconstructed there and weighted as "
                           "saturated")
    notes += clipping_note(gyr_clip, gyr_found, "gyro", "rad/s", "the rotation there is underestimated (a wider "
                           "range would avoid it), and the smoother weights those rates less")
    sat, gyr_clipped = imu.saturated, imu.gyr_clipped
    if acc_found:
        acc = declip(imu.t_s, acc, acc_clip)
        sat = acc_clip.any(axis=1) | (False if sat is None else sat)
    if gyr_found:
        gyr_clipped = gyr_clip | (False if gyr_clipped is None else gyr_clipped)
    valid = imu.gyr_valid_or_all()
    gyr, valid, gap_notes = bridge_gaps(imu.t_s, gyr, valid, imu.sample_timing)
    gyr = np.where(valid[:, None], gyr, 0.0)
    rest = F.quiet_mask(imu.t_s, gyr, acc, exclude=~valid)
    return replace(imu, gyr_rad_s=gyr, acc_m_s2=acc, saturated=sat, gyr_valid=valid, rest=rest,
                   gyr_clipped=gyr_clipped, faults=tuple(imu.faults) + tuple(notes) + tuple(gap_notes))


def read_si(path, spec=None, topic: str | None = None) -> ImuSeq:
    """An SI recording as the estimators see it (gaps bridged, rest found): any input data.inputs.read_imu reads
    (an SI CSV, a CSV described by ``spec``, a ROS bag's ``topic``, an ASL folder, a BROAD trial)."""
    from orientrack.data.inputs import kind_of, read_imu
    if kind_of(path) == "raw":
        raise InputError(f"{path}: raw counts, not an SI recording (a raw rig is calibrated with its rig file)")
    return repair_si(read_imu(path, spec, topic))
