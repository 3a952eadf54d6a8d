"""The factor-graph pieces both smoothers share: their params, the keyframe layout, the gyro-bias chain, the
measured gravity direction and its sigma, the still-window test and the per-sample output between keyframes.

- Keyframes every ``key_dt_s`` (rate independent; the batch smoother's every ``unknown_rate_key_dt_s`` over runs of
  samples without gyro rate, where only the accelerometer sees the rotation), a gyro bias per ``BIAS_DT_S`` segment
  with a random-walk chain and a prior at the rest-window bias (else BIAS_PRIOR_STD_RAD_S).
- The fixed lag's keyframes are Rot3 (``interval_factors``): an AHRSFactor between consecutive keyframes from the
  preintegrated bias-corrected gyro; where the gyro carries no information (frozen samples) a BetweenFactorRot3 that
  holds the orientation, its uncertainty grown by ``unknown_rate_rad_sqrt_s`` about the world-horizontal axes only
  (the accelerometer can correct tilt; nothing can correct yaw, so it is held, as in the UKFs). The batch
  smoother's are NavStates linked by preintegrated IMU factors (estimators/velocity.py).
- A gravity-direction factor at every keyframe (world z up against the measured specific-force direction) with a
  Cauchy loss and a sigma (``acc_sigma_rad``) inflated by how far |acc| is from the rest magnitude and by how much
  the specific force moves (linear acceleration, shaking); windows with saturated samples get no factor.
- A prior that fixes the tilt from the rest window and anchors the yaw's gauge (the batch smoother's
  ``init_yaw_std_rad``, the fixed lag's INIT_YAW_STD_RAD).
- Zero rotation between keyframes inside a still window (``still_window_mask``: gyro and specific force steady for
  STILL_MIN_S), which is where the gyro bias about the vertical becomes observable.
Output at every IMU stamp: forward integration from keyframe i and backward from keyframe i+1 with the segment's
bias, blended linearly in time (continuous at keyframes); optionally the keyframe marginals rotated into the world
frame. All gtsam calls are in estimators/gtsam_adapter.py.
"""
from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from orientrack.data import quat
from orientrack.data.model import ImuSeq, runs
from . import kernels as K
from .base import Params, initial_mask, initial_statistics, resolve_scale_std, scaled_gyro_density2

jit = K.jit

# rad/s/sqrt(Hz): the lowest gyro density the smoothers' factors take (a near-noiseless gyro makes the gyro factors so
# stiff against the weak yaw prior that iSAM2 and gtsam.Marginals find the system indeterminate)
SMOOTHER_GYR_FLOOR = 1e-3
BIAS_DT_S = 2.0  # length of one gyro-bias segment (a constant bias per segment), s
INIT_TILT_STD_RAD = 0.05  # prior std of the initial tilt, rad
# still windows: where the gyro's and the specific force's STILL_BLOCK_S block means stay within STILL_GYR_DEV_RAD_S
# and STILL_ACC_DEV_M_S2 of their mean for STILL_MIN_S, and the mean rate within STILL_GYR_MEAN_RAD_S of the initial
# bias, the keyframe intervals get a zero-rotation factor of sigma STILL_RATE_STD_RAD_S per second (rest_factors)
STILL_MIN_S = 1.5
STILL_BLOCK_S = 0.1
STILL_GYR_DEV_RAD_S = 0.02
STILL_GYR_MEAN_RAD_S = 0.01
STILL_ACC_DEV_M_S2 = 0.2
STILL_RATE_STD_RAD_S = 1e-3
REST_VEL_STD_M_S = 0.01  # velocity model: zero velocity inside still windows and in the initial rest, m/s
ACC_NOISE_M_S2_SQRT_HZ = 0.003  # velocity model: accelerometer density when the initial window is not at rest
ACC_BIAS_PRIOR_STD_M_S2 = 0.003  # velocity model: prior std of the accelerometer bias, m/s^2
ACC_BIAS_RW_M_S3_SQRT_HZ = 0.0001  # ... and its random walk, m/s^3/sqrt(Hz)
MAX_ITER = 50  # the batch smoother: Levenberg-Marquardt iterations at most
REL_TOL = 1e-5  # ... and it stops when the error falls by less than this fraction
BIAS_PRIOR_STD_RAD_S = 0.01  # prior std of the first gyro bias when the initial window is not at rest, rad/s
ROBUST_LOSS = "cauchy"  # the gravity-direction factors' robust loss (its threshold: robust_k)


@dataclasses.dataclass(frozen=True)
class GraphParams(Params):
    """What the batch and the fixed-lag smoother share: keyframes, gyro, bias, gravity-direction and rest factors.
    Each field: meaning, unit; its default is the value here unless the estimator's params class sets its own. The
    reports behind the defaults: benchmarks/studies/reports/README.md."""
    # the initial window (tilt, bias and gyro noise from it when it is at rest; a shorter rest at the start: its
    # at-rest head, base.initial_mask), s
    init_s: float = 1.0
    key_dt_s: float = 0.4  # keyframe spacing, s
    gyr_noise_rad_s_sqrt_hz: float = 0.0012  # gyro white-noise density when the initial window is not at rest
    gyr_noise_scale: float = 10.0  # the gyro density measured at rest times this (scale-factor error in motion)
    bias_rw_rad_s2_sqrt_hz: float = 0.00001  # gyro-bias random walk between segments, rad/s^2/sqrt(Hz)
    acc_sigma_rad: float = 0.1  # sigma of one keyframe's gravity-direction factor when |a| = g and steady, rad
    acc_gate_m_s2: float = 0.8  # that sigma times sqrt(1 + (d / gate)^2 + (spread / gate)^2), d = |a| - g, m/s^2
    robust_k: float = 4.0  # the Cauchy loss of the gravity-direction factors: its threshold, in sigmas
    unknown_rate_rad_sqrt_s: float = 1.0  # tilt random walk over time without gyro rate, rad/sqrt(s)
    gyr_scale_std: float | None = None  # relative gyro scale uncertainty; None: the calibration's, else the class's
    rest_factors: bool = True  # zero-rotation factors inside still windows (STILL_MIN_S and the thresholds)
    output_cov: bool = False  # also output the world-frame attitude covariance, rad^2
    # what the gyro scale uncertainty widens (fixed per estimator): "each" axis by its own rate, "all" by |omega|
    GYR_SCALE_AXES: typing.ClassVar[str] = "each"
    POSITIVE = ("init_s", "key_dt_s", "gyr_noise_rad_s_sqrt_hz", "gyr_noise_scale", "bias_rw_rad_s2_sqrt_hz",
                "acc_sigma_rad", "acc_gate_m_s2", "robust_k", "unknown_rate_rad_sqrt_s")
    NONNEGATIVE = ("gyr_scale_std",)


# ------------------------------------------------------------------ compiled helpers

@jit
def _slerp(a, b, u, out):
    inv = np.empty(4)
    rel = np.empty(4)
    v = np.empty(3)
    dq = np.empty(4)
    K.qconj(a, inv)
    K.qmul(inv, b, rel)
    K.qlog(rel, v)
    K.qexp(v[0] * u, v[1] * u, v[2] * u, dq)
    K.qmul(a, dq, out)
    K.qnormalize(out)


@jit
def blend_between_keys(t, gyr, valid, key_idx, key_q, seg_bias, out):
    """Forward from keyframe i, backward from keyframe i+1 (bias of interval i), blended linearly in time;
    a sample without rate (valid False) holds the orientation over its step."""
    fw = np.empty(4)
    bw = np.empty(4)
    dq = np.empty(4)
    tmp = np.empty(4)
    nk = key_idx.shape[0]
    for i in range(nk - 1):
        a = key_idx[i]
        b = key_idx[i + 1]
        m = b - a
        F = np.empty((m + 1, 4))
        B = np.empty((m + 1, 4))
        fw[:] = key_q[i]
        F[0] = fw
        for s in range(a, b):
            if valid[s]:
                K.strapdown_step(fw, gyr[s, 0] - seg_bias[i, 0], gyr[s, 1] - seg_bias[i, 1],
                                 gyr[s, 2] - seg_bias[i, 2], t[s + 1] - t[s], dq, tmp, False)
            F[s + 1 - a] = fw
        bw[:] = key_q[i + 1]
        B[m] = bw
        for s in range(b - 1, a - 1, -1):
            if valid[s]:
                K.strapdown_step(bw, -(gyr[s, 0] - seg_bias[i, 0]), -(gyr[s, 1] - seg_bias[i, 1]),
                                 -(gyr[s, 2] - seg_bias[i, 2]), t[s + 1] - t[s], dq, tmp, False)
            B[s - a] = bw
        span = t[b] - t[a]
        for s in range(a, b + 1):
            u = (t[s] - t[a]) / span
            _slerp(F[s - a], B[s - a], u, out[s])


@jit
def _mean_in_frame(inv, rel, acc, mean):
    """Rotate each acc[s] by inv * rel[s] (into one frame), write their mean into mean (3,), return the RMS
    spread of the rotated samples about it."""
    m = acc.shape[0]
    buf = np.empty((m, 3))
    r = np.empty(4)
    for s in range(m):
        K.qmul(inv, rel[s], r)
        # r * a * r^-1
        w, x, y, z = r[0], r[1], r[2], r[3]
        ax, ay, az = acc[s, 0], acc[s, 1], acc[s, 2]
        tx = 2.0 * (y * az - z * ay)
        ty = 2.0 * (z * ax - x * az)
        tz = 2.0 * (x * ay - y * ax)
        buf[s, 0] = ax + w * tx + (y * tz - z * ty)
        buf[s, 1] = ay + w * ty + (z * tx - x * tz)
        buf[s, 2] = az + w * tz + (x * ty - y * tx)
    for j in range(3):
        mean[j] = buf[:, j].mean()
    ss = 0.0
    for s in range(m):
        for j in range(3):
            d = buf[s, j] - mean[j]
            ss += d * d
    return math.sqrt(ss / m)


@jit
def keyframe_acc(t, acc, q_dr, key_idx, half):
    """Mean specific force around each keyframe (samples within half[i] of keyframe i) in its body frame (using
    dead-reckoned relative rotations) and the RMS spread of the rotated samples about the mean."""
    nk = key_idx.shape[0]
    n = t.shape[0]
    mean = np.zeros((nk, 3))
    spread = np.zeros(nk)
    inv = np.empty(4)
    for i in range(nk):
        c = key_idx[i]
        lo = max(0, c - half[i])
        hi = min(n - 1, c + half[i])
        K.qconj(q_dr[c], inv)
        spread[i] = _mean_in_frame(inv, q_dr[lo:hi + 1], acc[lo:hi + 1], mean[i])
    return mean, spread


@jit
def trailing_acc(t, gyr, acc, valid, bias):
    """Specific force of samples 0..m-1 rotated into the frame of sample m-1 (relative rotations from the
    bias-corrected gyro, zero-order hold, samples without rate held): (mean (3,), RMS spread about it)."""
    m = t.shape[0]
    b = np.empty((m, 3))
    for s in range(m):
        b[s] = bias
    rel = K.tilt_corrected_init(t, gyr, np.zeros((m, 3)), b, valid, np.array([1.0, 0.0, 0.0, 0.0]), 0.0)
    inv = np.empty(4)
    K.qconj(rel[m - 1], inv)
    mean = np.zeros(3)
    spread = _mean_in_frame(inv, rel, acc, mean)
    return mean, spread


# ------------------------------------------------------------------ graph construction

@dataclasses.dataclass
class Layout:
    key_idx: np.ndarray  # sample index of each keyframe
    seg_of_interval: np.ndarray  # bias segment of each keyframe interval
    n_seg: int
    dense: np.ndarray | None = None  # (n_key,) bool: keyframes of the denser spacing (None: none)
    dense_step: int = 0  # the denser spacing, samples


def spaced_keys(a: int, b: int, k: int) -> np.ndarray:
    """Sample indices from a to b (both included) k apart, a remainder shorter than half a spacing joining the last
    interval (so it spans 0.5 to 1.5 k, unless b - a itself is under k: then it is the one interval), since a factor
    over a sample or two is so stiff against the rest that gtsam's marginals can find the system indeterminate."""
    idx = np.arange(a, b, k)
    if len(idx) > 1 and b - idx[-1] < k // 2:
        idx[-1] = b
        return idx
    return np.r_[idx, b]


def keyframe_layout(t: np.ndarray, key_dt: float, bias_dt: float, unknown: np.ndarray | None = None,
                    dense_dt: float | None = None) -> Layout:
    """Keyframes every key_dt (s), and every dense_dt over each run of samples without gyro rate (``unknown`` (N,)
    True where the rate is unknown) that spans at least dense_dt, where only the accelerometer sees the rotation:
    such a span runs from the sample before the run to the sample after it, spans less than half a dense spacing
    apart (or from either end of the recording) join, and between them the regular keyframes start again at each
    span's end. Every stretch is spaced by spaced_keys, so no interval is shorter than half the dense spacing (a
    factor over a sample or two is too stiff for gtsam's marginals); a shorter run stays inside a regular interval
    (its samples hold the orientation). A bias segment every bias_dt."""
    rate = (len(t) - 1) / (t[-1] - t[0])
    k = max(1, int(round(key_dt * rate)))
    last = len(t) - 1
    dense, kd, spans = None, 0, []
    if dense_dt is not None and unknown is not None and unknown.any():
        kd = max(1, int(round(dense_dt * rate)))
        for a, b in zip(*runs(unknown)):
            a, b = max(0, a - 1), min(last, b)
            if a < kd // 2:
                a = 0
            if last - b < kd // 2:
                b = last
            if spans and a - spans[-1][1] < kd // 2:
                a = spans.pop()[0]
            spans.append((a, b))
        spans = [(a, b) for a, b in spans if b - a >= kd]
    if not spans:
        idx = spaced_keys(0, last, k)
    else:
        ends = [0] + [e for span in spans for e in span] + [last]
        gaps = [spaced_keys(a, b, k) for a, b in zip(ends[::2], ends[1::2]) if b > a]
        idx = np.unique(np.concatenate(gaps + [spaced_keys(a, b, kd) for a, b in spans]))
        inside = np.zeros(len(t), bool)
        for a, b in spans:
            inside[a:b + 1] = True
        dense = inside[idx]
    seg = np.floor((t[idx[:-1]] - t[0]) / bias_dt).astype(int)
    return Layout(key_idx=idx.astype(np.int64), seg_of_interval=seg, n_seg=int(seg.max()) + 1 if len(seg) else 1,
                   dense=dense, dense_step=kd)


def acc_sigmas(p: GraphParams, mean_acc, spread, g_rest):
    na = np.linalg.norm(mean_acc, axis=1)
    d = (na - g_rest) / p.acc_gate_m_s2
    s = spread / p.acc_gate_m_s2
    return p.acc_sigma_rad * np.sqrt(1.0 + d * d + s * s), na


def interval_factors(ga, g, p: GraphParams, gyr_density: float, kappa: float, b0: np.ndarray, gyr: np.ndarray,
                     dts: np.ndarray, valid: np.ndarray, i: int, seg: int, q_i: np.ndarray):
    """Add the factor between keyframes i and i+1 from the gyro samples held over dts (bias segment seg):
    an AHRSFactor, or where any sample carries no rate a BetweenFactorRot3 that holds the orientation with an
    uncertainty growing with the unknown time about the world-horizontal axes only (tilt is observable from the
    accelerometer, yaw is not: it is held), q_i being keyframe i's current estimate. Returns the preintegration
    (bias b0)."""
    # samples without rate hold the orientation (zero bias-corrected rate) in the mean
    gyr, d2 = scaled_gyro_density2(gyr_density, kappa, b0, gyr, valid, p.GYR_SCALE_AXES)
    pim = ga.preintegrate(ga.ahrs_params(np.sqrt(d2)), b0, gyr, dts)
    if valid.all():
        g.ahrs(i, i + 1, seg, pim)
    else:
        dq, _, cov = ga.pim_delta(pim)
        R = quat.to_matrix(q_i)
        horiz = p.unknown_rate_rad_sqrt_s ** 2 * dts[~valid].sum() * np.diag([1.0, 1.0, 0.0])
        g.between_rot(i, i + 1, dq, cov=cov + R.T @ horiz @ R)
    return pim


def rest_window_blocks(p: GraphParams) -> int:
    """Blocks in one still window (STILL_MIN_S of STILL_BLOCK_S blocks)."""
    return max(3, int(round(STILL_MIN_S / STILL_BLOCK_S)))


def rest_blocks(cnt, gyr_sum, acc_sum, bad, b0, p: GraphParams) -> np.ndarray:
    """Which of consecutive STILL_BLOCK_S blocks (sample count, summed gyro and specific force (n, 3), any sample
    without rate) lie inside a still window: rest_window_blocks consecutive blocks, none empty or with a sample
    without rate, whose block means of the gyro and of the specific force stay within STILL_GYR_DEV_RAD_S /
    STILL_ACC_DEV_M_S2 of the window's mean, with the window's mean rate within STILL_GYR_MEAN_RAD_S of b0. A
    window's first and last block are left out (at the edge of a rest the rig already, or still, turns slowly).
    Causal: a window is judged from its own blocks, so a stream can apply this to its newest blocks."""
    cnt = np.asarray(cnt, float)
    nb, w = len(cnt), rest_window_blocks(p)
    if nb < w:
        return np.zeros(nb, bool)
    c = np.maximum(cnt, 1.0)[:, None]
    gm, am = np.asarray(gyr_sum, float) / c, np.asarray(acc_sum, float) / c
    return _still_blocks(cnt, gm, am, np.asarray(bad, bool), np.asarray(b0, float), w, STILL_GYR_DEV_RAD_S,
                         STILL_ACC_DEV_M_S2, STILL_GYR_MEAN_RAD_S)


@K.jit
def _still_blocks(cnt, gm, am, bad, b0, w, gyr_dev, acc_dev, gyr_mean):
    """rest_blocks on block means gm, am (nb, 3): the blocks inside a still window, windows of w blocks."""
    nb = len(cnt)
    cover = np.zeros(nb + 1, np.int64)
    gmean = np.empty(3)
    amean = np.empty(3)
    for k in range(nb - w + 1):
        tot = 0.0
        ok = True
        for j in range(k, k + w):
            tot += cnt[j]
            ok = ok and cnt[j] > 0 and not bad[j]
        if not ok:
            continue
        tot = max(tot, 1.0)
        for i in range(3):
            sg = 0.0
            sa = 0.0
            for j in range(k, k + w):
                sg += gm[j, i] * cnt[j]
                sa += am[j, i] * cnt[j]
            gmean[i] = sg / tot
            amean[i] = sa / tot
        for i in range(3):
            ok = ok and abs(gmean[i] - b0[i]) < gyr_mean
            for j in range(k, k + w):
                ok = ok and abs(gm[j, i] - gmean[i]) < gyr_dev and abs(am[j, i] - amean[i]) < acc_dev
        if ok:
            cover[k + 1] += 1
            cover[k + w - 1] -= 1
    return np.cumsum(cover[:nb]) > 0


def rest_block_index(t, p: GraphParams, t_origin: float):
    """Block of each stamp, counted from t_origin."""
    return np.floor((np.asarray(t, float) - t_origin) / STILL_BLOCK_S + 1e-9).astype(np.int64)


def still_window_mask(t, gyr, acc, valid, b0, p: GraphParams, t_origin: float) -> np.ndarray:
    """Samples inside a still window (``rest_blocks``), blocks counted from t_origin."""
    n = len(t)
    if n == 0:
        return np.zeros(0, bool)
    blk = rest_block_index(t, p, t_origin)
    blk -= blk[0]
    nb = int(blk[-1]) + 1
    sums = [np.stack([np.bincount(blk, weights=x[:, j], minlength=nb) for j in range(3)], axis=1)
            for x in (np.asarray(gyr, float), np.asarray(acc, float))]
    bad = np.bincount(blk, weights=(~np.asarray(valid, bool)).astype(float), minlength=nb) > 0
    return rest_blocks(np.bincount(blk, minlength=nb), sums[0], sums[1], bad, b0, p)[blk]


def rest_interval_factor(g, p: GraphParams, i: int, span_s: float) -> None:
    """Keyframes i and i+1 inside a still window: no rotation between them (sigma STILL_RATE_STD_RAD_S per
    second)."""
    g.between_rot(i, i + 1, np.array([1.0, 0.0, 0.0, 0.0]), sigma=max(STILL_RATE_STD_RAD_S * span_s, 1e-9))


def bias_links(g, p: GraphParams, seg_from: int, seg_to: int) -> None:
    """Random-walk links between consecutive gyro-bias segments seg_from .. seg_to."""
    sigma = p.bias_rw_rad_s2_sqrt_hz * math.sqrt(BIAS_DT_S)
    for j in range(seg_from, seg_to):
        g.between_bias(j, j + 1, sigma)


BIAS_PRIOR_FLOOR = 1e-4  # rad/s: below any MEMS gyro's bias stability over minutes


def bias_prior_std(p: GraphParams, imu: ImuSeq, density) -> float:
    """Std (rad/s) of the prior on the first gyro-bias segment: with the initial window
    at rest (density known), the standard error of its mean rate, density / sqrt(window length), floored;
    otherwise the a-priori BIAS_PRIOR_STD_RAD_S."""
    if density is None:
        return BIAS_PRIOR_STD_RAD_S
    m, _ = initial_mask(imu, p.init_s)
    span = float(imu.t_s[m][-1] - imu.t_s[0]) + 1.0 / imu.rate_hz
    return max(density / math.sqrt(span), BIAS_PRIOR_FLOOR)


def keyframe_outputs(t, gyr_held, valid_held, L: "Layout", key_q, seg_b, covs=None):
    """Per-sample outputs of a keyframe solution: orientations blended between keys (rates held over each step),
    each interval's gyro bias, and with covs ((n_key, 3, 3), body tangent space) the world-frame covariance of the
    keyframe at or after each sample. Returns (quat (N, 4), bias (N, 3), cov (N, 3, 3) or None)."""
    k_idx = L.key_idx
    nk = len(k_idx)
    interval_b = seg_b[L.seg_of_interval]
    out = np.empty((len(t), 4))
    bias = np.empty((len(t), 3))
    for i in range(nk - 1):
        bias[k_idx[i]:k_idx[i + 1] + 1] = interval_b[i]
    blend_between_keys(t, np.ascontiguousarray(gyr_held), valid_held, k_idx, key_q, np.ascontiguousarray(interval_b),
                       out)
    cov = None
    if covs is not None:
        nearest = np.clip(np.searchsorted(k_idx, np.arange(len(t)), side="left"), 0, nk - 1)
        R = quat.to_matrix(key_q)
        cov = np.einsum("nij,njk,nlk->nil", R, covs, R)[nearest]
    return out, bias, cov


class GraphBuilder:
    """What the batch smoother's graph is built from, over one recording: the keyframe layout, the initial values,
    the gyro density and scale uncertainty, each keyframe's measured gravity direction and its sigma, and the
    still-window mask (the fixed lag computes the same from its buffered samples with the module's functions)."""

    def __init__(self, p: GraphParams, imu: ImuSeq, q0: np.ndarray, b0: np.ndarray,
                 default_scale_std: float = 0.02):
        self.p = p
        self.t = imu.t_s
        self.gyr = imu.gyr_rad_s
        self.valid = imu.gyr_valid_or_all()
        self.sat = imu.saturated if imu.saturated is not None else np.zeros(len(imu), bool)
        dens, self.g_rest = initial_statistics(imu, p.init_s)
        self.bias_prior_std = bias_prior_std(p, imu, dens)
        self.gyr_density = (dens * p.gyr_noise_scale) if dens is not None else p.gyr_noise_rad_s_sqrt_hz
        # floor: a near-noiseless gyro makes the AHRS factors so stiff against the weak yaw prior that iSAM2
        # and gtsam.Marginals report an indeterminate system (seen at 2e-4 rad/s/sqrt(Hz))
        self.gyr_density = max(self.gyr_density, SMOOTHER_GYR_FLOOR)
        self.kappa = resolve_scale_std(p.gyr_scale_std, imu.gyr_scale_std, default_scale_std)
        self.L = keyframe_layout(self.t, p.key_dt_s, BIAS_DT_S, ~self.valid, p.unknown_rate_key_dt_s)
        bias = np.broadcast_to(b0, (len(imu), 3)).copy()
        self.q_dr = K.dead_reckon(self.t, self.gyr, bias, q0)  # local rotations for averaging the accelerometer
        self.q_init = K.tilt_corrected_init(self.t, self.gyr, imu.acc_m_s2, bias, np.ones(len(imu), np.bool_), q0, 1.0)
        k = self.L.key_idx
        half = np.full(len(k), max(1, int(np.median(np.diff(k))) // 2) if len(k) > 1 else 1, np.int64)
        # a dense keyframe averages over its own spacing, and each of its factors weighs its share of a regular one
        self.widen = np.ones(len(k))
        if self.L.dense is not None:
            half[self.L.dense] = max(1, self.L.dense_step // 2)
            self.widen[self.L.dense] = math.sqrt(p.key_dt_s / p.unknown_rate_key_dt_s)
        self.mean_acc, self.spread = keyframe_acc(self.t, imu.acc_m_s2, self.q_dr, k, half)
        self.acc_sigma, self.acc_norm = acc_sigmas(p, self.mean_acc, self.spread, self.g_rest)
        self.acc_sigma = self.acc_sigma * self.widen
        self.half = half
        self.rest = (still_window_mask(self.t, self.gyr, imu.acc_m_s2, self.valid, b0, p, self.t[0]) if p.rest_factors
                     else np.zeros(len(imu), bool))

    def gravity_direction(self, i: int):
        """Keyframe i's measured gravity direction (body frame) and its sigma (rad), or None where a sample nearby
        is saturated or there is no specific force."""
        c = self.L.key_idx[i]
        lo, hi = max(0, c - self.half[i]), min(len(self.t) - 1, c + self.half[i])
        if self.sat[lo:hi + 1].any() or self.acc_norm[i] < 1e-6:
            return None
        return self.mean_acc[i] / self.acc_norm[i], float(self.acc_sigma[i])
