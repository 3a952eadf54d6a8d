"""``ukf_bias``: x = (q_wb, gyro bias b), gyro as control input q * exp((gyr - b) dt), bias a random walk,
accelerometer as the only measurement.

Its unscented pieces are estimators/unscented.py's; its params share UkfCommonParams with ``ukf``
(estimators/ukf.py).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from orientrack.data.model import G
from . import kernels as K
from .unscented import (cap_heading_variance, correct_state, gravity_measurement, kalman_update_partial,
                        measurement_moments, pack, process_covariance, unknown_step, unscented_predict, work_buffers,
                        world_cov)
from .ukf import UkfBase, UkfCommonParams

jit = K.jit


@dataclasses.dataclass(frozen=True)
class UkfBiasParams(UkfCommonParams):
    """The bias filter: UkfCommonParams with its own defaults, and the bias model. The attitude's process noise is
    the gyro's white noise (times gyr_noise_scale when measured at rest)."""
    acc_noise_m_s2: float = 4.8
    heading_std_cap_rad: float | None = 0.05
    saturated_sigma_gain: float | None = 30.0
    gyr_noise_scale: float = 3.0  # the gyro density measured at rest times this (scale-factor error in motion)
    bias_rw_rad_s2_sqrt_hz: float = 0.0016  # gyro-bias random walk, rad/s^2/sqrt(Hz)
    init_bias_std_rad_s: float = 0.01  # initial bias error std, rad/s
    POSITIVE = UkfCommonParams.POSITIVE + ("gyr_noise_scale",)
    NONNEGATIVE = UkfCommonParams.NONNEGATIVE + ("bias_rw_rad_s2_sqrt_hz", "init_bias_std_rad_s")


BIAS_SLOTS = ("q_proc2", "b_proc2", "r_acc", "gate", "g_rest", "eigen", "mean_iter", "mean_tol", "want_cov",
              "sigma_scale", "unknown2", "kappa2", "end_timed", "heading_cap2",
              "tau_acc", "spread_gate", "sat_gain")
(BI_Q_PROC2, BI_B_PROC2, BI_R_ACC, BI_GATE, BI_G_REST, BI_EIGEN, BI_MEAN_ITER, BI_MEAN_TOL, BI_WANT_COV, BI_SIGMA_SCALE,
 BI_UNKNOWN2, BI_KAPPA2, BI_END_TIMED, BI_HEADING_CAP2, BI_TAU_ACC,
 BI_SPREAD_GATE, BI_SAT_GAIN) = range(len(BIAS_SLOTS))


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
            n_free = P.shape[0]
            if not kalman_update_partial(wk.Pxz, wk.Pzz, wk.innov, P, wk.dx, wk.Lv, wk.Kg, n_free):
                return k
            correct_state(wk.qbar, wk.xbar, wk.dx, wk.dq, q, b)
        tw[0] = t[k]
        K.hold_rate(tw, gyr, gv, k)
        out_q[k] = q
        for i in range(3):
            out_b[k, i] = b[i]
        if want_cov:
            world_cov(q, P, out_cov[k])
    return -1


class UkfBias(UkfBase):
    """UKF with gyro bias in the state and the gyro as control input."""

    name = "ukf_bias"
    Params = UkfBiasParams
    default_gyr_scale_std = 0.02  # relative gyro scale uncertainty when neither the params nor the calibration say

    def _noise(self, rate_hz, dens, g):
        p = self.params
        d = dens * p.gyr_noise_scale if dens is not None else p.gyr_noise_rad_s_sqrt_hz
        return pack(BIAS_SLOTS, **self._common_slots(rate_hz, g), q_proc2=d * d,
                    b_proc2=p.bias_rw_rad_s2_sqrt_hz ** 2, end_timed=getattr(self, "_end_timed", True),
)

    def _init_state(self, q0, b0):
        p = self.params
        diag = [p.init_att_std_rad ** 2] * 3 + [p.init_bias_std_rad_s ** 2] * 3
        return {"q": q0.copy(), "b": b0.copy(), "P": np.diag(diag),
                "tw": np.array([np.nan, 0.0, 0.0, 0.0, 1.0, np.nan, np.nan, np.nan, np.nan, 0.0]),
                "noise": self._noise(100.0, None, G)}

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        return self._run_kernel(ukf_bias, "b", "tw", t_s, gyr, acc, gyr_valid, acc_valid)
