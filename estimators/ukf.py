"""Kraft's quaternion unscented Kalman filter (E. Kraft, Proc. 6th Int. Conf. Information Fusion, 2003).

``ukf`` (Kraft's own state): x = (q_wb, omega_b), 7 numbers, 6-dim error covariance. Per sample:
process noise added before the sigma points; 2n = 12 sigma points +-c L from a Cholesky factor L of
(P + Q dt), turned into quaternions through the rotation-vector exponential; process model
q * exp(omega dt); quaternion mean of the transformed points by Kraft's iterative gradient descent (at most
MEAN_ITER steps, down to MEAN_TOL_RAD); covariance from the error rotation vectors; measurement model =
gravity direction in the body frame (accelerometer) and omega (gyro); cross-covariance, gain, update.

Omega's process noise is added after the step (omega_{k+1} = omega_k + w), consistent with the zero-order hold of
docs/conventions.md (drawn into the sigma points, as Kraft draws it, it would also drive the rotation of the step
just taken, and the gyro update would pull the attitude one sample ahead). That is a start-timed recording's order (a sample's rate covers the
step after it). On an end-timed one (``ImuSeq.sample_timing``) the gyro sample measures the omega of the step
that ends at it, so ``ukf`` takes it first: omega's random walk over the step, the gyro as a linear measurement of
omega (with the attitude correlated to it), the attitude propagated with that omega, then the gravity direction
(``plain=True`` keeps Kraft's order).

Sigma points +-sqrt(n) L: their unscented transform reproduces P + Q exactly (Kraft's literal sqrt(2n) doubles an
unobserved state's variance every step).

``ukf_bias`` (estimators/ukf_bias.py) carries the gyro bias instead of omega; both filters' compiled pieces are in
estimators/unscented.py.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from orientrack.data.model import G
from . import kernels as K
from .base import Estimator, Params, resolve_scale_std, initial_statistics
from .unscented import (N_ERR, NumericalError, cap_heading_variance, correct_state, gravity_measurement, kalman_update,
                        measurement_moments, pack, process_covariance, unknown_step, unscented_predict, work_buffers,
                        world_cov)

jit = K.jit
jit_inline = K.jit_inline
MEAN_ITER = 20  # gradient steps of the quaternion mean at most
MEAN_TOL_RAD = 1e-9  # the mean stops when its step is below this, rad
# omega's process noise (Kraft's Q_w), the angular-acceleration density driving the omega state, rad/s^2/sqrt(Hz):
# the gyro observes omega every sample, so the filter follows the gyro whatever its value
OMEGA_PROCESS_RAD_S2_SQRT_HZ = 192.0
INIT_RATE_STD_RAD_S = 0.05  # initial omega error std, rad/s (the first gyro sample settles it)


@dataclasses.dataclass(frozen=True)
class UkfCommonParams(Params):
    """What both UKFs read: the initial window, the sigma points and quaternion mean, the gyro and accelerometer
    noise, and the two guards around Kraft's filter (the heading-variance cap and the specific-force low-pass)."""
    # initial window: tilt from its mean specific force, gyro noise (and bias) when at rest; a shorter rest at the
    # start: its at-rest head (base.initial_mask), s
    init_s: float = 2.0
    gyr_noise_rad_s_sqrt_hz: float = 0.0012  # gyro white-noise density, used when no rest window is found
    acc_noise_m_s2: float = 4.8  # accelerometer direction noise, at 100 Hz; scaled by sqrt(rate / 100 Hz)
    unknown_rate_rad_sqrt_s: float = 1.0  # tilt random walk over steps whose gyro sample is invalid, rad/sqrt(s)
    init_att_std_rad: float = 0.02  # initial attitude error std, rad
    gyr_scale_std: float | None = None  # relative gyro scale uncertainty; None: the calibration's, else the class's
    output_cov: bool = True  # output the world-frame attitude covariance, rad^2
    heading_std_cap_rad: float | None = 0.2  # the heading error's std is kept at most this, rad; None: unbounded
    tau_acc_s: float | None = 1.0  # low-pass of the specific force in the estimated world frame, s; None: per sample
    # R_acc *= 1 + v / gate^2, v (m^2/s^4) the specific force's mean squared deviation from its low-pass (same
    # tau_acc_s, world frame): the low-passed direction is trusted less while the specific force changes (linear
    # acceleration, a lever arm in fast rotation), m/s^2; None: off
    acc_spread_gate_m_s2: float | None = 2.0
    # R_acc *= (1 + this * s)^2, s the share of saturated samples (a clipped specific force, reconstructed or not) in
    # the low-pass (their indicator low-passed with tau_acc_s); None: off
    saturated_sigma_gain: float | None = 10.0
    POSITIVE = ("init_s", "gyr_noise_rad_s_sqrt_hz", "acc_noise_m_s2", "heading_std_cap_rad", "tau_acc_s",
                "acc_spread_gate_m_s2", "saturated_sigma_gain")
    NONNEGATIVE = ("unknown_rate_rad_sqrt_s", "init_att_std_rad", "gyr_scale_std")


@dataclasses.dataclass(frozen=True)
class UkfParams(UkfCommonParams):
    """Kraft's filter: UkfCommonParams and the attitude's process noise (omega's: OMEGA_PROCESS_RAD_S2_SQRT_HZ).
    plain=True is the paper's filter (no heading cap, no low-pass, no spread gate, Kraft's order of propagation and
    measurement)."""
    quat_process_rad_sqrt_hz: float = 0.012  # attitude random-walk density (Kraft's Q_q), rad/sqrt(Hz)
    plain: bool = False  # True: the paper's filter (no heading cap, low-pass, spread gate or saturation weighting)
    NONNEGATIVE = UkfCommonParams.NONNEGATIVE + ("quat_process_rad_sqrt_hz",)


KRAFT_SLOTS = ("q_proc2", "w_proc2", "r_gyr", "r_acc", "gate", "g_rest", "eigen", "mean_iter", "mean_tol", "want_cov",
               "sigma_scale", "w_before", "unknown2", "kappa2", "heading_cap2", "tau_acc", "end_timed", "spread_gate",
               "sat_gain")
(KR_Q_PROC2, KR_W_PROC2, KR_R_GYR, KR_R_ACC, KR_GATE, KR_G_REST, KR_EIGEN, KR_MEAN_ITER, KR_MEAN_TOL, KR_WANT_COV,
 KR_SIGMA_SCALE, KR_W_BEFORE, KR_UNKNOWN2, KR_KAPPA2, KR_HEADING_CAP2, KR_TAU_ACC, KR_END_TIMED, KR_SPREAD_GATE,
 KR_SAT_GAIN) = \
    range(len(KRAFT_SLOTS))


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
        correct_state(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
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
    correct_state(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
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
    correct_state(wk.qbar, wk.xbar, wk.dx, wk.dq, q, w)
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
            world_cov(q, P, out_cov[k])
    return -1


class UkfBase(Estimator):
    def _check_fail(self, k, t_s):
        if k >= 0:
            raise NumericalError(f"{self.name}: covariance not positive-definite at sample {k} "
                                 f"(t = {t_s[k]:.6f} s); check the noise parameters and the input")

    def initialise(self, imu):
        self._input_kappa = imu.gyr_scale_std
        self._end_timed = imu.sample_timing == "end"
        info = super().initialise(imu)
        dens, g = initial_statistics(imu, self.params.init_s)
        self.state["noise"] = self._noise(imu.rate_hz, dens, g)
        info["gyr_noise_rad_s_sqrt_hz"] = dens if dens is not None else self.params.gyr_noise_rad_s_sqrt_hz
        info["g_rest_m_s2"] = g
        return info

    n_err = N_ERR  # error-state dimension

    def _scale(self) -> float:
        return math.sqrt(self.n_err)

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
        return dict(r_acc=self._acc_var(rate_hz), gate=0.0, g_rest=g, eigen=False, mean_iter=MEAN_ITER,
                    mean_tol=MEAN_TOL_RAD, want_cov=p.output_cov, sigma_scale=self._scale(),
                    unknown2=p.unknown_rate_rad_sqrt_s ** 2, kappa2=self._kappa() ** 2,
                    heading_cap2=0.0 if plain or p.heading_std_cap_rad is None else p.heading_std_cap_rad ** 2,
                    tau_acc=0.0 if plain or p.tau_acc_s is None else p.tau_acc_s,
                    spread_gate=0.0 if plain or p.acc_spread_gate_m_s2 is None else p.acc_spread_gate_m_s2,
                    sat_gain=0.0 if plain or p.saturated_sigma_gain is None else p.saturated_sigma_gain)


class Ukf(UkfBase):
    """Kraft's UKF: state (q_wb, omega_b); measurements: accelerometer direction and gyro."""

    name = "ukf"
    Params = UkfParams
    default_gyr_scale_std = 0.01

    def _noise(self, rate_hz, dens, g):
        p = self.params
        d = dens if dens is not None else p.gyr_noise_rad_s_sqrt_hz
        return pack(KRAFT_SLOTS, **self._common_slots(rate_hz, g, plain=p.plain),
                    q_proc2=p.quat_process_rad_sqrt_hz ** 2, w_proc2=OMEGA_PROCESS_RAD_S2_SQRT_HZ ** 2,
                    r_gyr=d * d * rate_hz, w_before=False,
                    end_timed=not p.plain and getattr(self, "_end_timed", False))

    def _init_state(self, q0, b0):
        p = self.params
        P = np.diag([p.init_att_std_rad ** 2] * 3 + [INIT_RATE_STD_RAD_S ** 2] * 3)
        return {"q": q0.copy(), "w": np.zeros(3), "P": P,
                "tprev": np.array([np.nan, 1.0, np.nan, np.nan, np.nan, np.nan, 0.0]),
                "b0": b0.copy(), "noise": self._noise(100.0, None, G)}

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        b0 = self.state["b0"]
        # Kraft's state has no bias: the rest-window bias (if any) is removed from the measurement
        q, w, cov = self._run_kernel(ukf_kraft, "w", "tprev", t_s, gyr - b0, acc, gyr_valid, acc_valid)
        self.rate_rad_s = w  # the filtered body rate of the last call (Kraft's omega state)
        return q, np.broadcast_to(b0, (len(t_s), 3)).copy(), cov
