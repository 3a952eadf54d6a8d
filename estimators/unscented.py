"""The unscented core both UKFs share (``ukf``, ``ukf_bias``): Cholesky factors, sigma points, the quaternion
mean, moments, Kalman updates, the process covariance and the gravity-direction measurement, compiled with numba.

Error rotation vectors are taken on the right (body frame) everywhere: sigma points q * exp(w), errors
log(qbar^-1 * q_i), update q = qbar * exp(dx). (Kraft writes the errors as q_i * qbar^-1 while drawing
sigma points on the right; using one side keeps the covariance meaningful.) Time steps come from the
stamps.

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
import math

import numpy as np

from . import kernels as K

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
def correct_state(qbar, xbar, dx, dq, q, x):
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
def world_cov(q, P, out):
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
