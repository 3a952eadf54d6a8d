"""Kraft's quaternion unscented Kalman filter (E. Kraft, Proc. 6th Int. Conf. Information Fusion, 2003).

``ukf`` (Kraft's own state): x = (q_wb, omega_b), 7 numbers, 6-dim error covariance. Per sample:
process noise added before the sigma points; 2n = 12 sigma points +-c L from a Cholesky factor L of
(P + Q dt), turned into quaternions through the rotation-vector exponential; process model
q * exp(omega dt); quaternion mean of the transformed points by Kraft's iterative gradient descent (or the
principal eigenvector of sum q q^T); covariance from the error rotation vectors; measurement model =
gravity direction in the body frame (accelerometer) and omega (gyro); cross-covariance, gain, update.

``ukf_bias``: x = (q_wb, gyro bias b), gyro as control input q * exp((gyr - b) dt), bias a random walk,
accelerometer as the only measurement.

Error rotation vectors are taken on the right (body frame) everywhere: sigma points q * exp(w), errors
log(qbar^-1 * q_i), update q = qbar * exp(dx). (Kraft writes the errors as q_i * qbar^-1 while drawing
sigma points on the right; using one side keeps the covariance meaningful.) Time steps come from the
stamps.

Omega's process noise: drawn into the sigma points (Kraft, ``omega_noise = "before"``) it also drives the
rotation of the step just taken, so the gyro update pulls the attitude one sample ahead (0.5 deg RMS on
noiseless simulated data); the default adds it after the step (omega_{k+1} = omega_k + w), consistent with
the zero-order hold of docs/conventions.md. That is a start-timed recording's order (a sample's rate covers the
step after it). On an end-timed one (``ImuSeq.sample_timing``) the gyro sample measures the omega of the step
that ends at it, so ``ukf`` takes it first: omega's random walk over the step, the gyro as a linear measurement of
omega (with the attitude correlated to it), the attitude propagated with that omega, then the gravity direction
(``sample_timing=False`` or ``plain=True`` keep Kraft's order).

Sigma scale: Kraft writes the points as the columns of +-sqrt(2n (P + Q)) with weights 1/(2n); that set
has covariance 2 (P + Q), so an unobserved state (the bias) doubles its variance every step and diverges.
The default scale is c = sqrt(n), whose unscented transform reproduces P + Q exactly (tested);
``sigma_scale = "kraft"`` selects the literal sqrt(2n). The accelerometer enters as a unit direction;
its noise is inflated when |acc| departs from the
rest-window magnitude (linear acceleration). Noise densities are continuous-time, so the same defaults
hold at 50-1000 Hz; the gyro white noise comes from the rest window when there is one.
"""
from __future__ import annotations

import collections
import dataclasses
import math

import numpy as np

from orientrack.data.model import G
from . import kernels as K
from .base import Estimator, Params, resolve_scale_std, rest_statistics

jit = K.jit
jit_inline = K.jit_inline
N_ERR = 6  # the error state of Kraft's filter and of ukf_bias
# a step without rate whose tilt random walk (unknown_rate_rad_sqrt_s^2 dt) exceeds LONG_UNKNOWN_TILT_VAR (rad^2,
# 0.32 rad std) is more than the filters' Gaussian can hold (its sigma points would wrap): the attitude is relevelled
# to the specific force (heading kept) and its tilt variance grows by RELEVELLED_TILT_VAR (0.1 rad std, one
# specific-force sample's direction in motion) instead
LONG_UNKNOWN_TILT_VAR = 0.1
RELEVELLED_TILT_VAR = 0.01


class NumericalError(RuntimeError):
    """The filter lost positive-definiteness; the message names the sample."""


@dataclasses.dataclass(frozen=True)
class UkfCommonParams(Params):
    """What both UKFs read: the initial window, the sigma points and quaternion mean, the gyro and accelerometer
    noise, and the two guards around Kraft's filter (the heading-variance cap and the specific-force low-pass)."""
    init_s: float = 1.0  # initial window: tilt from mean specific force, gyro noise (and bias) from rest, s
    sigma_scale: str = "n"  # "n": sqrt(n) (reproduces P + Q); "kraft": the paper's literal sqrt(2n)
    gyr_noise_rad_s_sqrt_hz: float = 0.0012  # gyro white-noise density, used when no rest window is found
    acc_noise_m_s2: float = 4.8  # accelerometer direction noise, at 100 Hz; scaled by sqrt(rate / 100 Hz)
    acc_gate_m_s2: float | None = None  # R_acc *= 1 + ((|acc| - g_rest) / gate)^2; None: no gate
    unknown_rate_rad_sqrt_s: float = 1.0  # tilt random walk over steps whose gyro sample is invalid, rad/sqrt(s)
    init_att_std_rad: float = 0.02  # initial attitude error std, rad
    mean: str = "gradient"  # quaternion mean: "gradient" (Kraft) or "eigen" (principal eigenvector)
    mean_iter: int = 20  # at most this many gradient steps of the quaternion mean
    mean_tol_rad: float = 1e-9  # the gradient mean stops when its step is below this, rad
    gyr_scale_std: float | None = None  # relative gyro scale uncertainty; None: the calibration's, else a tuned default
    output_cov: bool = True  # output the world-frame attitude covariance, rad^2
    heading_std_cap_rad: float | None = 0.2  # the heading error's std is kept at most this, rad; None: unbounded
    tau_acc_s: float | None = 1.0  # low-pass of the specific force in the estimated world frame, s; None: per sample
    # R_acc *= 1 + v / gate^2, v (m^2/s^4) the specific force's mean squared deviation from its low-pass (same
    # tau_acc_s, world frame): the low-passed direction is trusted less while the specific force changes (linear
    # acceleration, a lever arm in fast rotation); None: off. Leave-one-recording-out across ESE650 and BROAD with
    # acc_noise_m_s2 (docs/tuning/ukf_corpora_spread.md, ukf_bias_corpora_spread.md)
    acc_spread_gate_m_s2: float | None = 2.0
    # R_acc *= (1 + this * s)^2, s the share of saturated samples (a clipped specific force, reconstructed or not) in
    # the low-pass (their indicator low-passed with tau_acc_s): what they read is off by an unknown amount, and the
    # low-pass carries it for seconds; None: off. Chosen among 10, 30, 100 and 300 on clipped BROAD trials and a
    # simulated recording (docs/results.md, Clipped channels); nothing changes where no sample is saturated
    saturated_sigma_gain: float | None = 10.0
    POSITIVE = ("init_s", "gyr_noise_rad_s_sqrt_hz", "acc_noise_m_s2", "acc_gate_m_s2", "mean_iter", "mean_tol_rad",
                "heading_std_cap_rad", "tau_acc_s", "acc_spread_gate_m_s2", "saturated_sigma_gain")
    NONNEGATIVE = ("unknown_rate_rad_sqrt_s", "init_att_std_rad", "gyr_scale_std")
    CHOICES = {"sigma_scale": ("n", "kraft"), "mean": ("gradient", "eigen")}


@dataclasses.dataclass(frozen=True)
class UkfParams(UkfCommonParams):
    """omega_process and the scale uncertainty: leave-one-dataset-out tuning on ESE650 1-9 with the refined rig fit
    (docs/tuning/ukf_joint_edge.md); acc_noise, acc_gate, tau_acc_s and heading_std_cap_rad: leave-one-recording-out
    across ESE650 and BROAD (docs/tuning/ukf_corpora*.md); acc_spread_gate: the one point of its grid that keeps the
    filter above `gyro` on every recording and within 1 deg of offline VQF with the seed calibration
    (docs/tuning/ukf_corpora_spread.md: the cost alone prefers acc_noise 2.4, which breaks both). plain=True is the
    paper's filter exactly (no heading cap, no low-pass, no spread gate), for the cross-check tests."""
    omega_noise: str = "after"  # "after": omega's process noise enters after the step; "before": in the sigma points
    omega_process_rad_s2_sqrt_hz: float = 192.0  # angular-acceleration density driving omega (Kraft's Q_w)
    quat_process_rad_sqrt_hz: float = 0.0015  # small attitude process noise (Kraft's Q_q)
    init_rate_std_rad_s: float = 0.05  # initial omega error std, rad/s
    plain: bool = False
    # "end"-timed recordings (ImuSeq.sample_timing): the gyro sample measures omega over the step that ends at it,
    # before the step is propagated; False: Kraft's order (propagate with the previous omega, then measure) always.
    # Leave-one-recording-out across ESE650 and BROAD: docs/tuning/ukf_corpora_timing.md
    sample_timing: bool = True
    NONNEGATIVE = UkfCommonParams.NONNEGATIVE + ("omega_process_rad_s2_sqrt_hz", "quat_process_rad_sqrt_hz",
                                                 "init_rate_std_rad_s")
    CHOICES = {**UkfCommonParams.CHOICES, "omega_noise": ("after", "before")}


@dataclasses.dataclass(frozen=True)
class UkfBiasParams(UkfCommonParams):
    """bias_rw and the scale uncertainty: leave-one-dataset-out tuning with the refined rig fit
    (docs/tuning/ukf_bias_joint*.md; gyr_noise_scale from docs/tuning/ukf_bias.md); acc_noise, acc_gate, tau_acc_s,
    the spread gate and bias_learn_gyr_rad_s: leave-one-recording-out across ESE650 and BROAD
    (docs/tuning/ukf_bias_corpora*.md).
    The attitude's process noise is the gyro's white noise (times gyr_noise_scale when measured at rest)."""
    # with acc_spread_gate_m_s2 and the class's scale uncertainty (docs/tuning/ukf_bias_corpora_scale_noise*.md)
    acc_noise_m_s2: float = 4.8
    heading_std_cap_rad: float | None = 0.05
    saturated_sigma_gain: float | None = 30.0  # chosen as ukf's, on the same cases (docs/results.md, Clipped channels)
    gyr_noise_scale: float = 3.0  # multiplies the rest-window density (covers scale-factor error in motion)
    bias_rw_rad_s2_sqrt_hz: float = 0.0016  # gyro bias random walk
    # squared Mahalanobis distance of the accelerometer innovation beyond which its noise is inflated in proportion
    # (11.34: 99 % for 3 degrees of freedom); None: off
    innovation_gate: float | None = None
    # a learning gate: the bias is corrected only while |gyr - b| is below this (rad/s) and ||acc| - g| below
    # bias_learn_acc_m_s2; elsewhere only the attitude is (the bias a considered state); None: everywhere, its gain
    # set by the filter's covariance and the accelerometer weighted down by the spread gate while the specific force
    # changes. None is what leave-one-recording-out across ESE650 and BROAD chooses, and with the gate the filter
    # falls below `gyro` on BROAD 32 and 34 (docs/tuning/ukf_bias_corpora_learn_gate*.md)
    bias_learn_gyr_rad_s: float | None = None
    bias_learn_acc_m_s2: float = 0.5
    init_bias_std_rad_s: float = 0.01  # initial bias error std, rad/s
    POSITIVE = UkfCommonParams.POSITIVE + ("gyr_noise_scale", "innovation_gate", "bias_learn_gyr_rad_s",
                                           "bias_learn_acc_m_s2")
    NONNEGATIVE = UkfCommonParams.NONNEGATIVE + ("bias_rw_rad_s2_sqrt_hz", "init_bias_std_rad_s")


# ------------------------------------------------------------------ kernel configuration: one named slot each

KRAFT_SLOTS = ("q_proc2", "w_proc2", "r_gyr", "r_acc", "gate", "g_rest", "eigen", "mean_iter", "mean_tol", "want_cov",
               "sigma_scale", "w_before", "unknown2", "kappa2", "heading_cap2", "tau_acc", "end_timed", "spread_gate",
               "sat_gain")
BIAS_SLOTS = ("q_proc2", "b_proc2", "r_acc", "gate", "g_rest", "eigen", "mean_iter", "mean_tol", "want_cov",
              "sigma_scale", "unknown2", "kappa2", "end_timed", "maha2", "learn_gyr", "learn_acc", "heading_cap2",
              "tau_acc", "spread_gate", "sat_gain")
(KR_Q_PROC2, KR_W_PROC2, KR_R_GYR, KR_R_ACC, KR_GATE, KR_G_REST, KR_EIGEN, KR_MEAN_ITER, KR_MEAN_TOL, KR_WANT_COV,
 KR_SIGMA_SCALE, KR_W_BEFORE, KR_UNKNOWN2, KR_KAPPA2, KR_HEADING_CAP2, KR_TAU_ACC, KR_END_TIMED, KR_SPREAD_GATE,
 KR_SAT_GAIN) = \
    range(len(KRAFT_SLOTS))
(BI_Q_PROC2, BI_B_PROC2, BI_R_ACC, BI_GATE, BI_G_REST, BI_EIGEN, BI_MEAN_ITER, BI_MEAN_TOL, BI_WANT_COV, BI_SIGMA_SCALE,
 BI_UNKNOWN2, BI_KAPPA2, BI_END_TIMED, BI_MAHA2, BI_LEARN_GYR, BI_LEARN_ACC, BI_HEADING_CAP2, BI_TAU_ACC,
 BI_SPREAD_GATE, BI_SAT_GAIN) = range(len(BIAS_SLOTS))


def pack(slots: tuple, **values) -> np.ndarray:
    """The configuration vector of a kernel: every slot named once, in the kernel's order (floats; flags 0/1)."""
    if set(values) != set(slots):
        raise ValueError(f"kernel configuration: missing {sorted(set(slots) - set(values))}, "
                         f"unknown {sorted(set(values) - set(slots))}")
    return np.array([float(values[k]) for k in slots])


# ------------------------------------------------------------------ compiled pieces

@jit
def chol(A, L):
    """Lower Cholesky factor of a symmetric n x n matrix into L; False if not positive-definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            L[i, j] = 0.0
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not (s > 0.0):
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return True


@jit
def chol_solve_right(B, L, X):
    """X = B A^-1 for A = L L^T (B: m x n), row by row."""
    m, n = B.shape
    y = np.empty(n)
    for r in range(m):
        for i in range(n):  # solve L y = b
            s = B[r, i]
            for k in range(i):
                s -= L[i, k] * y[k]
            y[i] = s / L[i, i]
        for i in range(n - 1, -1, -1):  # solve L^T x = y
            s = y[i]
            for k in range(i + 1, n):
                s -= L[k, i] * X[r, k]
            X[r, i] = s / L[i, i]


@jit_inline
def sigma_points(q, x, L, scale, Xq, Xx):
    """2n sigma points q * exp(+-c L[0:3, col]), x +- c L[3:n, col] (n error dimensions, L n x n)."""
    dq = np.empty(4)
    n = L.shape[0]
    for s in range(2 * n):
        col = s % n
        sgn = scale if s < n else -scale
        K.qexp(sgn * L[0, col], sgn * L[1, col], sgn * L[2, col], dq)
        K.qmul(q, dq, Xq[s])
        for i in range(n - 3):
            Xx[s, i] = x[i] + sgn * L[3 + i, col]


@jit
def _symmetrize(P):
    n = P.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v


@jit_inline
def kalman_update(Pxz, Pzz, innov, P, dx, Lv, Kg):
    """Gain K = Pxz Pzz^-1, correction dx = K innov, P -= K Pxz^T (then symmetrised). False if Pzz is not PD.

    Lv (m, m) and Kg (n, m) are work buffers."""
    n, m = Pxz.shape
    if not chol(Pzz, Lv):
        return False
    chol_solve_right(Pxz, Lv, Kg)
    for i in range(n):
        a = 0.0
        for j in range(m):
            a += Kg[i, j] * innov[j]
        dx[i] = a
    for i in range(n):
        for j in range(n):
            a = 0.0
            for r in range(m):
                a += Kg[i, r] * Pxz[j, r]
            P[i, j] -= a
    _symmetrize(P)
    return True


@jit_inline
def kalman_update_partial(Pxz, Pzz, innov, P, dx, Lv, Kg, n_free):
    """Kalman update in which only the first n_free error states are corrected (the others are "considered":
    their gain rows are zero). P = P - K Pxz^T - Pxz K^T + K Pzz K^T holds for any gain. False if Pzz is not PD."""
    n, m = Pxz.shape
    if not chol(Pzz, Lv):
        return False
    chol_solve_right(Pxz, Lv, Kg)
    for i in range(n_free, n):
        for j in range(m):
            Kg[i, j] = 0.0
    for i in range(n):
        a = 0.0
        for j in range(m):
            a += Kg[i, j] * innov[j]
        dx[i] = a
    KP = np.empty((n, m))  # K Pzz
    for i in range(n):
        for j in range(m):
            a = 0.0
            for r in range(m):
                a += Kg[i, r] * Pzz[r, j]
            KP[i, j] = a
    for i in range(n):
        for j in range(n):
            a = 0.0
            for r in range(m):
                a += -Kg[i, r] * Pxz[j, r] - Pxz[i, r] * Kg[j, r] + KP[i, r] * Kg[j, r]
            P[i, j] += a
    _symmetrize(P)
    return True


@jit_inline
def cap_heading_variance(q, P, cap2):
    """Keep the variance of the attitude error about world up (heading: nothing observes it) at most cap2.

    The heading variance otherwise grows without bound; once its sigma points spread by radians, the gravity
    direction's nonlinearity correlates them with tilt and accelerometer updates turn the heading. The cap is a
    zero-innovation pseudo-measurement of the heading (a valid Kalman update of the whole P, which stays PD)."""
    n = P.shape[0]
    R = np.empty((3, 3))
    K.qmatrix(q, R)
    u = np.empty(3)
    for i in range(3):
        u[i] = R[2, i]  # world up in body coordinates
    Ph = np.zeros(n)
    for i in range(n):
        for j in range(3):
            Ph[i] += P[i, j] * u[j]
    s = Ph[0] * u[0] + Ph[1] * u[1] + Ph[2] * u[2]
    if not s > cap2:
        return
    r = cap2 * s / (s - cap2)
    for i in range(n):
        for j in range(n):
            P[i, j] -= Ph[i] * Ph[j] / (s + r)


@jit_inline
def mahalanobis2(innov, Pzz, Lv):
    """innov^T Pzz^-1 innov (Pzz symmetric positive-definite; Lv a work buffer); inf if it is not PD."""
    m = innov.shape[0]
    if not chol(Pzz, Lv):
        return np.inf
    y = np.empty(m)
    for i in range(m):
        a = innov[i]
        for k in range(i):
            a -= Lv[i, k] * y[k]
        y[i] = a / Lv[i, i]
    return float(np.sum(y * y))


@jit
def _sigma_mean(X, out):
    """out[i] = mean over the sigma points (rows) of X[:, i], for the first len(out) columns."""
    m = X.shape[0]
    for i in range(out.shape[0]):
        out[i] = 0.0
        for s in range(m):
            out[i] += X[s, i]
        out[i] /= m


@jit
def _sigma_cross(A, B, out):
    """out[i, j] = mean over the sigma points (rows) of A[s, i] * B[s, j]."""
    m = A.shape[0]
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            a = 0.0
            for s in range(m):
                a += A[s, i] * B[s, j]
            out[i, j] = a / m


@jit_inline
def predicted_moments(Yq, Yx, q0, use_eigen, iters, tol, qbar, E, xbar, Wp, P):
    """Mean (qbar, xbar) and covariance P of transformed sigma points; Wp gets their error vectors."""
    quat_mean(Yq, q0, use_eigen, iters, tol, qbar, E)
    _sigma_mean(Yx, xbar)
    for s in range(Yq.shape[0]):
        for i in range(3):
            Wp[s, i] = E[s, i]
        for i in range(Yx.shape[1]):
            Wp[s, 3 + i] = Yx[s, i] - xbar[i]
    _sigma_cross(Wp, Wp, P)


@jit_inline
def _correct(qbar, xbar, dx, dq, q, x):
    """Posterior state from the mean and the correction dx: q = qbar * exp(dx[0:3]), x = xbar + dx[3:]."""
    K.qexp(dx[0], dx[1], dx[2], dq)
    K.qmul(qbar, dq, q)
    K.qnormalize(q)
    for i in range(x.shape[0]):
        x[i] = xbar[i] + dx[3 + i]


@jit_inline
def measurement_moments(Z, Wp, zbar, Pzz, Pxz):
    """Mean zbar, covariance Pzz (no noise yet) and cross-covariance Pxz of predicted measurements Z (centred in place)."""
    m = Z.shape[1]
    _sigma_mean(Z, zbar)
    for s in range(Z.shape[0]):
        for i in range(m):
            Z[s, i] -= zbar[i]
    _sigma_cross(Z, Z, Pzz)
    _sigma_cross(Wp, Z, Pxz)


@jit
def quat_mean(Q, q0, use_eigen, max_iter, tol, qbar, E):
    """Mean of quaternions Q (m, 4) starting at q0 into qbar; body-frame errors log(qbar^-1 q_i) into E."""
    m = Q.shape[0]
    tmp = np.empty(4)
    inv = np.empty(4)
    dq = np.empty(4)
    e = np.empty(3)
    if use_eigen:
        M = np.zeros((4, 4))
        for i in range(m):
            for a in range(4):
                for b in range(4):
                    M[a, b] += Q[i, a] * Q[i, b]
        w, v = np.linalg.eigh(M)
        for a in range(4):
            qbar[a] = v[a, 3]
        if qbar[0] * q0[0] + qbar[1] * q0[1] + qbar[2] * q0[2] + qbar[3] * q0[3] < 0:
            for a in range(4):
                qbar[a] = -qbar[a]
    else:
        qbar[:] = q0
        for it in range(max_iter):
            mean = np.zeros(3)
            K.qconj(qbar, inv)
            for i in range(m):
                K.qmul(inv, Q[i], tmp)
                K.qlog(tmp, e)  # qlog takes the shorter arc: sign-consistent
                mean += e
            mean /= m
            K.qexp(mean[0], mean[1], mean[2], dq)
            K.qmul(qbar, dq, tmp)
            qbar[:] = tmp
            K.qnormalize(qbar)
            if math.sqrt(mean[0] ** 2 + mean[1] ** 2 + mean[2] ** 2) < tol:
                break
    K.qconj(qbar, inv)
    for i in range(m):
        K.qmul(inv, Q[i], tmp)
        K.qlog(tmp, e)
        E[i, 0] = e[0]
        E[i, 1] = e[1]
        E[i, 2] = e[2]


@jit_inline
def _acc_meas(acc, g_rest, r_acc, gate, z):
    """Unit specific-force direction into z[0:3]; returns the inflated variance for this sample."""
    na = math.sqrt(acc[0] ** 2 + acc[1] ** 2 + acc[2] ** 2)
    if na < 1e-9:
        z[0] = z[1] = z[2] = 0.0
        return 1e12
    z[0] = acc[0] / na
    z[1] = acc[1] / na
    z[2] = acc[2] / na
    r = r_acc
    if gate > 0.0:
        d = (na - g_rest) / gate
        r *= 1.0 + d * d
    return r


@jit
def _add_horizontal_noise(A, q, var):
    """A[0:3, 0:3] += R^T diag(var, var, 0) R: attitude noise about world-horizontal axes only (body error)."""
    R = np.empty((3, 3))
    K.qmatrix(q, R)
    for i in range(3):
        for j in range(3):
            A[i, j] += var * (R[0, i] * R[0, j] + R[1, i] * R[1, j])


@jit_inline
def unknown_step(q, acc, acc_valid, unknown2, dt):
    """A step without rate: (the tilt variance it adds, rad^2; the time over which the sigma points' own rates turn
    them, s). The variance is unknown2 dt (unknown2 in rad^2/s) over dt. Over a step so long that it exceeds
    LONG_UNKNOWN_TILT_VAR it is RELEVELLED_TILT_VAR after q is relevelled to the valid specific force acc (body,
    m/s^2), LONG_UNKNOWN_TILT_VAR if acc is not valid, and the sigma points are not turned (their spread in rate
    would correlate the attitude with a rate that did not hold over the step)."""
    v = unknown2 * dt
    if not v > LONG_UNKNOWN_TILT_VAR:
        return v, dt
    if not acc_valid:
        return LONG_UNKNOWN_TILT_VAR, 0.0
    K.relevel(q, acc)
    return RELEVELLED_TILT_VAR, 0.0


@jit
def _world_cov(q, P, out):
    """out = R(q) P[0:3,0:3] R(q)^T: body-frame attitude covariance expressed in the world frame."""
    R = np.empty((3, 3))
    K.qmatrix(q, R)
    for i in range(3):
        for j in range(3):
            s = 0.0
            for a in range(3):
                for b in range(3):
                    s += R[i, a] * P[a, b] * R[j, b]
            out[i, j] = s


# the work arrays of one UKF run, allocated once (not per step); m is the measurement's dimension, n the error state's
UkfWork = collections.namedtuple("UkfWork", (
    "A",  # (n, n) P + Q dt, the covariance the sigma points are drawn from
    "L",  # (n, n) its Cholesky factor
    "Xq",  # (2n, 4) sigma-point attitudes before the step
    "Yq",  # (2n, 4) sigma-point attitudes after the step
    "Yx",  # (2n, n - 3) sigma-point vector states (omega, or the gyro bias [and scale errors])
    "rate",  # (2n, 3) each sigma point's rate over the step, rad/s
    "rate_mean",  # (3,) the mean state's rate over the step, rad/s
    "Wp",  # (2n, n) sigma-point errors about the predicted mean
    "Z",  # (2n, m) predicted measurements
    "E",  # (2n, 3) attitude errors about the quaternion mean, rad
    "qbar",  # (4,) predicted mean attitude
    "q0",  # (4,) the previous mean propagated (start of the quaternion mean)
    "dq",  # (4,) a quaternion increment
    "g",  # (3,) world up in one sigma point's body frame
    "zm",  # (m,) the measurement
    "zbar",  # (m,) its predicted mean
    "Pzz",  # (m, m) innovation covariance
    "Pxz",  # (n, m) state-measurement cross covariance
    "Kg",  # (n, m) gain
    "Lv",  # (m, m) Cholesky factor of Pzz
    "innov",  # (m,) innovation
    "dx",  # (n,) correction
    "xbar",  # (n - 3,) predicted mean vector state
    "R_lp",  # (3, 3) rotation of the specific-force low-pass
    "acc_w",  # (3,) specific force in the estimated world frame
    "acc_use",  # (3,) the specific force whose direction is measured (low-passed or as sampled), body frame
    "up",  # (3,) world up, (0, 0, 1)
))


@jit
def work_buffers(m, n=N_ERR):
    """UkfWork for an m-dimensional measurement and an n-dimensional error state (attitude and n - 3 more)."""
    ns = 2 * n
    return UkfWork(np.empty((n, n)), np.empty((n, n)), np.empty((ns, 4)), np.empty((ns, 4)),
                   np.empty((ns, n - 3)), np.empty((ns, 3)), np.empty(3), np.empty((ns, n)), np.empty((ns, m)),
                   np.empty((ns, 3)), np.empty(4), np.empty(4), np.empty(4), np.empty(3), np.empty(m),
                   np.empty(m), np.empty((m, m)), np.empty((n, m)), np.empty((n, m)), np.empty((m, m)),
                   np.empty(m), np.empty(n), np.empty(n - 3), np.empty((3, 3)), np.empty(3), np.empty(3),
                   np.array([0.0, 0.0, 1.0]))


@jit_inline
def process_covariance(P, q, dt, q_proc2, x_proc2, kappa2, w2, rate_known, unknown_var, A):
    """A = P + Q dt. Q: attitude noise q_proc2 (rad^2/s), gyro-scale noise kappa2 w2 (w2 = |omega|^2) about
    world-horizontal axes, the tilt variance unknown_var (rad^2, ``unknown_step``) over a step without rate,
    vector-state noise x_proc2 ((rad/s)^2/s) on x[0:3]. Yaw gets no scale or unknown-rate noise: nothing observes
    it."""
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            A[i, j] = P[i, j]
    if kappa2 > 0.0:
        _add_horizontal_noise(A, q, kappa2 * w2 * dt)
    for i in range(3):
        A[i, i] += q_proc2 * dt
        A[3 + i, 3 + i] += x_proc2 * dt
    if not rate_known:
        _add_horizontal_noise(A, q, unknown_var)


@jit_inline
def _rate(gyr, x, control, out):
    """The rate (rad/s) a vector state x implies: control False, x is omega; else gyr - bias."""
    if not control:
        for i in range(3):
            out[i] = x[i]
        return
    for i in range(3):
        out[i] = gyr[i] - x[i]


@jit_inline
def unscented_predict(q, x, dt, control, gyr, scale, use_eigen, iters, tol, wk, P):
    """Sigma points of wk.A about (q, x) through q * exp(rate dt); predicted mean wk.qbar, wk.xbar, covariance P.

    control: x holds the gyro bias (and the scale errors) and gyr (rad/s) is the rate over the step; else x is omega.
    Each point's rate and the mean's: ``_rate``. False if wk.A is not positive-definite."""
    if not chol(wk.A, wk.L):
        return False
    sigma_points(q, x, wk.L, scale, wk.Xq, wk.Yx)
    for s in range(wk.Xq.shape[0]):
        _rate(gyr, wk.Yx[s], control, wk.rate[s])
        K.qexp(wk.rate[s, 0] * dt, wk.rate[s, 1] * dt, wk.rate[s, 2] * dt, wk.dq)
        K.qmul(wk.Xq[s], wk.dq, wk.Yq[s])
    _rate(gyr, x, control, wk.rate_mean)
    K.qexp(wk.rate_mean[0] * dt, wk.rate_mean[1] * dt, wk.rate_mean[2] * dt, wk.dq)
    K.qmul(q, wk.dq, wk.q0)
    predicted_moments(wk.Yq, wk.Yx, wk.q0, use_eigen, iters, tol, wk.qbar, wk.E, wk.xbar, wk.Wp, P)
    return True


@jit_inline
def gravity_measurement(acc, acc_valid, dt, rate_known, tau_acc, lp, g_rest, r_acc, gate, spread_gate, sat_gain, wk,
                        Z):
    """The measured gravity direction into wk.zm[0:3] (returns its variance) and each sigma point's predicted one
    into Z[:, 0:3] (wk.Z, or a 3-column measurement's own).

    The specific force acc (m/s^2, body) is low-passed in the estimated world frame with tau_acc (s; lp holds the
    world-frame state, restarted after a step without rate, when the frame the filter holds is not quasi-inertial;
    lp[3] the mean squared deviation from it, m^2/s^4, which spread_gate > 0 turns into a variance factor; lp[4] the
    share of saturated samples in it, which sat_gain > 0 turns into one); tau_acc <= 0 measures each sample's own
    direction. An invalid (saturated) accelerometer sample measures nothing."""
    for i in range(3):
        wk.acc_use[i] = acc[i]
    if tau_acc > 0.0 and not rate_known:
        lp[0] = np.nan
        lp[3] = np.nan
        lp[4] = 0.0
    elif tau_acc > 0.0:
        K.world_lowpass(wk.qbar, acc, not acc_valid, dt, tau_acc, lp, wk.R_lp, wk.acc_w, wk.acc_use)
    r_a = _acc_meas(wk.acc_use, g_rest, r_acc, gate, wk.zm)
    if spread_gate > 0.0 and tau_acc > 0.0 and not math.isnan(lp[3]):
        r_a *= 1.0 + lp[3] / (spread_gate * spread_gate)
    if sat_gain > 0.0 and tau_acc > 0.0 and lp[4] > 0.0:
        r_a *= (1.0 + sat_gain * lp[4]) ** 2
    if not acc_valid:
        r_a = 1e8
    for s in range(wk.Yq.shape[0]):
        K.rotate_inv(wk.Yq[s], wk.up, wk.g)
        for i in range(3):
            Z[s, i] = wk.g[i]
    return r_a


@jit_inline
def _forget_rate(w, P):
    """No rate information: omega is forgotten (zero, variance 1e-6 and no correlation)."""
    for i in range(3):
        w[i] = 0.0
        for j in range(P.shape[0]):
            P[3 + i, j] = 0.0
            P[j, 3 + i] = 0.0
        P[3 + i, 3 + i] = 1e-6


@jit_inline
def _kraft_end_step(k, dt, gyr, acc, gv, av, q, w, P, tprev, cfg, wk, wk3):
    """One step of Kraft's filter for a gyro whose sample k measures the rate of the step that ends at it: omega's
    random walk over the step, the gyro sample as a linear measurement of that omega, the attitude propagated with
    it, then the gravity direction. False if a covariance lost positive-definiteness."""
    wproc2, r_gyr = cfg[KR_W_PROC2], cfg[KR_R_GYR]
    step_valid = gv[k] and dt <= K.UNKNOWN_GAP_S
    if not step_valid:
        _forget_rate(w, P)
        unknown_var, dt_turn = unknown_step(q, acc[k], av[k], cfg[KR_UNKNOWN2], dt)
    else:
        unknown_var, dt_turn = 0.0, dt
        for i in range(3):
            P[3 + i, 3 + i] += wproc2 * dt
        for i in range(N_ERR):
            for j in range(3):
                wk3.Pxz[i, j] = P[i, 3 + j]
        for i in range(3):
            for j in range(3):
                wk3.Pzz[i, j] = P[3 + i, 3 + j]
            wk3.Pzz[i, i] += r_gyr
            wk3.innov[i] = gyr[k, i] - w[i]
        if not kalman_update(wk3.Pxz, wk3.Pzz, wk3.innov, P, wk.dx, wk3.Lv, wk3.Kg):
            return False
        for i in range(4):
            wk.qbar[i] = q[i]
        for i in range(3):
            wk.xbar[i] = w[i]
        _correct(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
    w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    process_covariance(P, q, dt, cfg[KR_Q_PROC2], 0.0, cfg[KR_KAPPA2], w2, step_valid, unknown_var, wk.A)
    if not unscented_predict(q, w, dt_turn, False, w, cfg[KR_SIGMA_SCALE], cfg[KR_EIGEN] > 0.5, int(cfg[KR_MEAN_ITER]),
                             cfg[KR_MEAN_TOL], wk, P):
        return False
    if cfg[KR_HEADING_CAP2] > 0.0:
        cap_heading_variance(wk.qbar, P, cfg[KR_HEADING_CAP2])
    r_a = gravity_measurement(acc[k], av[k], dt, step_valid, cfg[KR_TAU_ACC], tprev[2:7], cfg[KR_G_REST],
                              cfg[KR_R_ACC], cfg[KR_GATE], cfg[KR_SPREAD_GATE], cfg[KR_SAT_GAIN], wk, wk3.Z)
    measurement_moments(wk3.Z, wk.Wp, wk3.zbar, wk3.Pzz, wk3.Pxz)
    for i in range(3):
        wk3.Pzz[i, i] += r_a
        wk3.innov[i] = wk.zm[i] - wk3.zbar[i]
    if not kalman_update(wk3.Pxz, wk3.Pzz, wk3.innov, P, wk.dx, wk3.Lv, wk3.Kg):
        return False
    _correct(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
    return True


@jit_inline
def _kraft_step(k, dt, gyr, acc, gv, av, q, w, P, tprev, cfg, wk):
    """One step of Kraft's filter in his order: the attitude propagated with the previous omega (a zero-order hold
    of the previous sample's rate), then the gravity direction and the gyro sample as one measurement. False if a
    covariance lost positive-definiteness."""
    wproc2 = cfg[KR_W_PROC2]
    w_before = cfg[KR_W_BEFORE] > 0.5
    step_valid = tprev[1] > 0.5 and dt <= K.UNKNOWN_GAP_S  # the step from the previous sample (its rate held)
    tprev[1] = 1.0 if gv[k] else 0.0
    if not step_valid:
        # no rate information: assume no rotation, forget omega, let the tilt wander (the
        # accelerometer brings it back); yaw stays put since nothing can observe it
        _forget_rate(w, P)
        unknown_var, dt_turn = unknown_step(q, acc[k], av[k], cfg[KR_UNKNOWN2], dt)
    else:
        unknown_var, dt_turn = 0.0, dt
    # --- sigma points of P + Q dt, propagated through q * exp(w dt)
    w2 = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
    process_covariance(P, q, dt, cfg[KR_Q_PROC2], wproc2 if w_before and step_valid else 0.0, cfg[KR_KAPPA2], w2,
                       step_valid, unknown_var, wk.A)
    if not unscented_predict(q, w, dt_turn, False, w, cfg[KR_SIGMA_SCALE], cfg[KR_EIGEN] > 0.5, int(cfg[KR_MEAN_ITER]),
                             cfg[KR_MEAN_TOL], wk, P):
        return False
    wq = wproc2 * dt if step_valid else 0.0
    if not w_before:
        for i in range(3):
            P[3 + i, 3 + i] += wq
    if cfg[KR_HEADING_CAP2] > 0.0:
        cap_heading_variance(wk.qbar, P, cfg[KR_HEADING_CAP2])
    # --- measurement: gravity direction in the body frame, and omega
    r_a = gravity_measurement(acc[k], av[k], dt, step_valid, cfg[KR_TAU_ACC], tprev[2:7], cfg[KR_G_REST],
                              cfg[KR_R_ACC], cfg[KR_GATE], cfg[KR_SPREAD_GATE], cfg[KR_SAT_GAIN], wk, wk.Z)
    for i in range(3):
        wk.zm[3 + i] = gyr[k, i]
    for s in range(wk.Yq.shape[0]):
        for i in range(3):
            wk.Z[s, 3 + i] = wk.Yx[s, i]
    measurement_moments(wk.Z, wk.Wp, wk.zbar, wk.Pzz, wk.Pxz)
    for i in range(3):
        wk.Pzz[i, i] += r_a
        wk.Pzz[3 + i, 3 + i] += cfg[KR_R_GYR] if gv[k] else 1e8  # an invalid gyro sample is no measurement
        if not w_before:  # the noise added after the step is seen by the (linear) gyro measurement
            wk.Pzz[3 + i, 3 + i] += wq
            wk.Pxz[3 + i, 3 + i] += wq
    for i in range(6):
        wk.innov[i] = wk.zm[i] - wk.zbar[i]
    if not kalman_update(wk.Pxz, wk.Pzz, wk.innov, P, wk.dx, wk.Lv, wk.Kg):
        return False
    _correct(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
    return True


@jit
def ukf_kraft(t, gyr, acc, gv, av, q, w, P, tprev, cfg, out_q, out_w, out_cov):
    """Kraft's UKF over samples.

    cfg: the vector pack(KRAFT_SLOTS, ...) builds (one named slot each; w_before: omega's noise before the sigma
    points, Kraft's literal order, else after the step; end_timed: each step is _kraft_end_step, else
    _kraft_step).

    State arrays q (4), w (3), P (6, 6) and tprev = [t_prev, gyr_prev_valid, low-passed specific force (3, world
    frame), its mean squared deviation (m^2/s^4), its saturated share] are updated in place. Returns -1 on success
    or the index of the sample where P + Q lost positive-definiteness.
    """
    want_cov = cfg[KR_WANT_COV] > 0.5
    end = cfg[KR_END_TIMED] > 0.5  # a gyro sample measures the rate of the step that ends at it
    wk = work_buffers(6)
    wk3 = work_buffers(3)
    for k in range(t.shape[0]):
        dt = 0.0 if math.isnan(tprev[0]) else t[k] - tprev[0]
        tprev[0] = t[k]
        if end:
            ok = _kraft_end_step(k, dt, gyr, acc, gv, av, q, w, P, tprev, cfg, wk, wk3)
        else:
            ok = _kraft_step(k, dt, gyr, acc, gv, av, q, w, P, tprev, cfg, wk)
        if not ok:
            return k
        out_q[k] = q
        out_w[k] = w
        if want_cov:
            _world_cov(q, P, out_cov[k])
    return -1


@jit
def ukf_bias(t, gyr, acc, gv, av, q, b, P, tw, cfg, out_q, out_b, out_cov):
    """UKF with gyro bias: state (q, b), gyro as control input, accelerometer measurement.

    cfg: the vector pack(BIAS_SLOTS, ...) builds (one named slot each); tw = [t_prev, gyr_prev (3),
    gyr_prev_valid, low-passed specific force (3, world frame), its mean squared deviation (m^2/s^4), its saturated
    share]. Over a step
    whose gyro sample is invalid the rotation is unknown: no rotation is applied and the tilt variance grows with the
    unknown-rate density instead (yaw stays put: nothing observes it); after a long one the attitude is relevelled
    to the specific force (``unknown_step``).
    """
    n = t.shape[0]
    qproc2, bproc2, r_acc, gate, g_rest = cfg[BI_Q_PROC2], cfg[BI_B_PROC2], cfg[BI_R_ACC], cfg[BI_GATE], cfg[BI_G_REST]
    use_eigen = cfg[BI_EIGEN] > 0.5
    iters = int(cfg[BI_MEAN_ITER])
    tol = cfg[BI_MEAN_TOL]
    want_cov = cfg[BI_WANT_COV] > 0.5
    scale = cfg[BI_SIGMA_SCALE]
    unknown2 = cfg[BI_UNKNOWN2]
    kappa2 = cfg[BI_KAPPA2]
    end = cfg[BI_END_TIMED] > 0.5  # a sample's rate covers the step that ends at it (else the step that starts at it)
    maha2 = cfg[BI_MAHA2]  # innovation gate (squared Mahalanobis distance); beyond it R grows in proportion; <= 0: off
    learn_gyr = cfg[BI_LEARN_GYR]  # the bias is corrected only while |gyr - b| < learn_gyr (rad/s) ...
    learn_acc = cfg[BI_LEARN_ACC]  # ... and ||acc| - g_rest| < learn_acc (m/s^2); <= 0: always
    heading_cap2 = cfg[BI_HEADING_CAP2]  # the heading error variance is kept at most this (rad^2); <= 0: unbounded
    tau_acc = cfg[BI_TAU_ACC]  # > 0: the specific force is low-passed with this time constant (s) in the estimated world
    # frame before its direction is measured (linear acceleration averages out, gravity does not); tw[5:10] holds it
    wk = work_buffers(3, P.shape[0])
    for k in range(n):
        if end:
            K.hold_rate(tw, gyr, gv, k)
        if not math.isnan(tw[0]):
            dt = t[k] - tw[0]
            valid = tw[4] > 0.5 and dt <= K.UNKNOWN_GAP_S
            w2 = (tw[1] - b[0]) ** 2 + (tw[2] - b[1]) ** 2 + (tw[3] - b[2]) ** 2
            unknown_var, dt_turn = (0.0, dt) if valid else unknown_step(q, acc[k], av[k], unknown2, dt)
            process_covariance(P, q, dt, qproc2, bproc2, kappa2, w2, valid, unknown_var, wk.A)
            if not valid:  # rate unknown: rotate by nothing (sigma points still carry the bias)
                tw[1] = b[0]
                tw[2] = b[1]
                tw[3] = b[2]
            if not unscented_predict(q, b, dt_turn, True, tw[1:4], scale, use_eigen, iters, tol, wk, P):
                return k
            if heading_cap2 > 0.0:
                cap_heading_variance(wk.qbar, P, heading_cap2)
            # --- accelerometer update with the transformed sigma points
            r_a = gravity_measurement(acc[k], av[k], dt, valid, tau_acc, tw[5:10], g_rest, r_acc, gate,
                                       cfg[BI_SPREAD_GATE], cfg[BI_SAT_GAIN], wk, wk.Z)
            measurement_moments(wk.Z, wk.Wp, wk.zbar, wk.Pzz, wk.Pxz)
            for i in range(3):
                wk.Pzz[i, i] += r_a
            for i in range(3):
                wk.innov[i] = wk.zm[i] - wk.zbar[i]
            if maha2 > 0.0:
                d2 = mahalanobis2(wk.innov, wk.Pzz, wk.Lv)
                if d2 > maha2:  # an outlying direction (linear acceleration): trust it less, never drop it
                    extra = r_a * (d2 / maha2 - 1.0) if d2 < 1e12 else 1e8
                    for i in range(3):
                        wk.Pzz[i, i] += extra
            n_free = P.shape[0]
            if learn_gyr > 0.0:
                wb = math.sqrt((tw[1] - b[0]) ** 2 + (tw[2] - b[1]) ** 2 + (tw[3] - b[2]) ** 2)
                na = math.sqrt(acc[k, 0] ** 2 + acc[k, 1] ** 2 + acc[k, 2] ** 2)
                if not (wb < learn_gyr and abs(na - g_rest) < learn_acc):
                    n_free = 3  # the bias not observable enough here: keep it, correct the attitude only
            if not kalman_update_partial(wk.Pxz, wk.Pzz, wk.innov, P, wk.dx, wk.Lv, wk.Kg, n_free):
                return k
            _correct(wk.qbar, wk.xbar, wk.dx, wk.dq, q, b)
        tw[0] = t[k]
        K.hold_rate(tw, gyr, gv, k)
        out_q[k] = q
        for i in range(3):
            out_b[k, i] = b[i]
        if want_cov:
            _world_cov(q, P, out_cov[k])
    return -1


# ------------------------------------------------------------------ Python shells

class _UkfBase(Estimator):
    def _check_fail(self, k, t_s):
        if k >= 0:
            raise NumericalError(f"{self.name}: covariance not positive-definite at sample {k} "
                                 f"(t = {t_s[k]:.6f} s); check the noise parameters and the input")

    def initialise(self, imu):
        self._input_kappa = imu.gyr_scale_std
        self._end_timed = imu.sample_timing == "end"
        info = super().initialise(imu)
        dens, g = rest_statistics(imu, self.params.init_s)
        self.state["noise"] = self._noise(imu.rate_hz, dens, g)
        info["gyr_noise_rad_s_sqrt_hz"] = dens if dens is not None else self.params.gyr_noise_rad_s_sqrt_hz
        info["g_rest_m_s2"] = g
        return info

    n_err = N_ERR  # error-state dimension

    def _scale(self) -> float:
        return math.sqrt(self.n_err if self.params.sigma_scale == "n" else 2.0 * self.n_err)

    def _kappa(self) -> float:
        return resolve_scale_std(self.params.gyr_scale_std, self._input_kappa, self.default_gyr_scale_std)

    _input_kappa = None

    def _run_kernel(self, kernel, vec_key, work_key, t_s, gyr, acc, gyr_valid, acc_valid):
        """(quat (n, 4), the vector state (n, 3), world-frame attitude covariance (n, 3, 3) or None) from one kernel
        call over the samples, the state dict updated in place."""
        s = self.state
        n = len(t_s)
        out_q = np.empty((n, 4))
        out_x = np.empty((n, 3))
        out_cov = np.zeros((n, 3, 3)) if self.params.output_cov else np.zeros((1, 3, 3))
        av = np.ones(n, np.bool_) if acc_valid is None else np.ascontiguousarray(acc_valid, dtype=np.bool_)
        k = kernel(np.ascontiguousarray(t_s, dtype=float), np.ascontiguousarray(gyr), np.ascontiguousarray(acc),
                   np.ascontiguousarray(gyr_valid, dtype=np.bool_), av, s["q"], s[vec_key], s["P"], s[work_key],
                   s["noise"], out_q, out_x, out_cov)
        self._check_fail(k, t_s)
        return out_q, out_x, (out_cov if self.params.output_cov else None)

    def _acc_var(self, rate_hz: float) -> float:
        # direction noise (dimensionless) per sample, with a 100 Hz reference
        return (self.params.acc_noise_m_s2 / G) ** 2 * (rate_hz / 100.0)

    def _common_slots(self, rate_hz: float, g: float, plain: bool = False) -> dict:
        """The kernel slots both UKFs fill from UkfCommonParams (g: gravity at rest, m/s^2); plain: Kraft's filter
        without the heading cap and the low-pass."""
        p = self.params
        return dict(r_acc=self._acc_var(rate_hz), gate=p.acc_gate_m_s2 or 0.0, g_rest=g, eigen=p.mean == "eigen",
                    mean_iter=p.mean_iter, mean_tol=p.mean_tol_rad, want_cov=p.output_cov, sigma_scale=self._scale(),
                    unknown2=p.unknown_rate_rad_sqrt_s ** 2, kappa2=self._kappa() ** 2,
                    heading_cap2=0.0 if plain or p.heading_std_cap_rad is None else p.heading_std_cap_rad ** 2,
                    tau_acc=0.0 if plain or p.tau_acc_s is None else p.tau_acc_s,
                    spread_gate=0.0 if plain or p.acc_spread_gate_m_s2 is None else p.acc_spread_gate_m_s2,
                    sat_gain=0.0 if plain or p.saturated_sigma_gain is None else p.saturated_sigma_gain)


class Ukf(_UkfBase):
    """Kraft's UKF: state (q_wb, omega_b); measurements: accelerometer direction and gyro."""

    name = "ukf"
    Params = UkfParams
    default_gyr_scale_std = 0.01

    def _noise(self, rate_hz, dens, g):
        p = self.params
        d = dens if dens is not None else p.gyr_noise_rad_s_sqrt_hz
        return pack(KRAFT_SLOTS, **self._common_slots(rate_hz, g, plain=p.plain),
                    q_proc2=p.quat_process_rad_sqrt_hz ** 2, w_proc2=p.omega_process_rad_s2_sqrt_hz ** 2,
                    r_gyr=d * d * rate_hz, w_before=p.omega_noise == "before",
                    end_timed=p.sample_timing and not p.plain and getattr(self, "_end_timed", False))

    def _init_state(self, q0, b0):
        p = self.params
        P = np.diag([p.init_att_std_rad ** 2] * 3 + [p.init_rate_std_rad_s ** 2] * 3)
        return {"q": q0.copy(), "w": np.zeros(3), "P": P,
                "tprev": np.array([np.nan, 1.0, np.nan, np.nan, np.nan, np.nan, 0.0]),
                "b0": b0.copy(), "noise": self._noise(100.0, None, G)}

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        b0 = self.state["b0"]
        # Kraft's state has no bias: the rest-window bias (if any) is removed from the measurement
        q, w, cov = self._run_kernel(ukf_kraft, "w", "tprev", t_s, gyr - b0, acc, gyr_valid, acc_valid)
        self.rate_rad_s = w  # the filtered body rate of the last call (Kraft's omega state)
        return q, np.broadcast_to(b0, (len(t_s), 3)).copy(), cov


class UkfBias(_UkfBase):
    """UKF with gyro bias in the state and the gyro as control input."""

    name = "ukf_bias"
    Params = UkfBiasParams
    # leave-one-recording-out across the corpora with acc_noise_m_s2 (docs/tuning/ukf_bias_corpora_scale_noise*.md)
    default_gyr_scale_std = 0.02

    def _noise(self, rate_hz, dens, g):
        p = self.params
        d = dens * p.gyr_noise_scale if dens is not None else p.gyr_noise_rad_s_sqrt_hz
        return pack(BIAS_SLOTS, **self._common_slots(rate_hz, g), q_proc2=d * d,
                    b_proc2=p.bias_rw_rad_s2_sqrt_hz ** 2, end_timed=getattr(self, "_end_timed", True),
                    maha2=p.innovation_gate or 0.0, learn_gyr=p.bias_learn_gyr_rad_s or 0.0,
                    learn_acc=p.bias_learn_acc_m_s2)

    def _init_state(self, q0, b0):
        p = self.params
        diag = [p.init_att_std_rad ** 2] * 3 + [p.init_bias_std_rad_s ** 2] * 3
        return {"q": q0.copy(), "b": b0.copy(), "P": np.diag(diag),
                "tw": np.array([np.nan, 0.0, 0.0, 0.0, 1.0, np.nan, np.nan, np.nan, np.nan, 0.0]),
                "noise": self._noise(100.0, None, G)}

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        return self._run_kernel(ukf_bias, "b", "tw", t_s, gyr, acc, gyr_valid, acc_valid)
