"""The batch smoother's graph, the velocity motion model: NavState keyframes (orientation, position, velocity) linked by gtsam's
preintegrated IMU factors, gravity along world -z, and a weak belief that the sensor does not travel far.

Why: the specific force is gravity plus linear acceleration. Gating or down-weighting accelerometer samples treats
the linear acceleration as noise and turns sustained acceleration into tilt. Here the accelerometer is integrated
into velocity and position; a weak prior at every keyframe that the sensor stays within ``pos_prior_std_m`` of
where it started and moves slower than ``vel_prior_std_m_s`` means that over seconds the world-frame specific force
must average to gravity, which is what makes the tilt observable through translation. Rest intervals (the same
still-window test as the gravity-direction model) add zero velocity and zero rotation, which is where the gyro bias
becomes observable.

Sample timing: each sample's rate and specific force apply to the interval its recording's ``sample_timing`` says
(an SI recording's sample covers the interval that ends at its stamp; docs/conventions.md). The exact
preintegration holds each body-frame specific force over its interval as it turns, which takes it at the interval's
middle (a sample that averages its interval).

Graph (all gtsam calls through estimators/gtsam_adapter.py):
- Pose3 x_i and velocity v_i every ``key_dt_s`` (every ``unknown_rate_key_dt_s`` over runs of samples without gyro
  rate, where the keyframe priors and gravity-direction factors widen to keep their weight per second); one 6-D IMU
  bias per ``BIAS_DT_S`` segment with random-walk links;
- an IMU factor between consecutive keyframes (preintegrated exactly, whatever the interval's rotation:
  gtsam_adapter); samples without rate hold the orientation (bias-corrected rate zero) and the interval's gyro
  density grows with ``unknown_rate_rad_sqrt_s`` over their time, and a body axis's with CLIPPED_RATE_RAD_SQRT_S
  over the time its rate is clipped (``ImuSeq.gyr_clipped``); over saturated samples (a clipped specific force)
  its accelerometer density grows so that the interval's velocity change may be off by ``saturated_acc_m_s2``
  times their time; over samples without rate the rotation that takes the specific force into the world frame is
  unknown, so the density also grows as the gravity-direction sigma does with the specific force's spread about
  the keyframes (times sqrt(1 + (spread / acc_gate_m_s2)^2), the larger of the interval's two keyframes);
- priors: the initial tilt and a weak yaw, position zero, the initial rest's velocity (zero) and bias;
- at every keyframe a position prior (``pos_prior_std_m``) and a velocity prior (``vel_prior_std_m_s``) about zero;
- inside still windows: zero rotation between keyframes and zero velocity (``REST_VEL_STD_M_S``).
Output at every IMU stamp: the keyframe orientations blended between keys with the segment's gyro bias.
"""
from __future__ import annotations

import math
import time

import numpy as np

from orientrack.data.model import ImuSeq, Track
from . import gtsam_adapter as ga
from .base import held_over_step, initial_mask, scaled_gyro_density2, white_noise_density
from .graph import (ACC_BIAS_PRIOR_STD_M_S2, ACC_BIAS_RW_M_S3_SQRT_HZ, ACC_NOISE_M_S2_SQRT_HZ, BIAS_DT_S,
                    INIT_TILT_STD_RAD, MAX_ITER, REL_TOL, REST_VEL_STD_M_S, ROBUST_LOSS, STILL_RATE_STD_RAD_S,
                    GraphBuilder, keyframe_outputs)

ACC_DENSITY_FLOOR = 1e-3  # m/s^2/sqrt(Hz): a perfectly quiet rest window must not make the accelerometer exact
SCALE_ERROR_TIME_S = 1.0  # a stated accelerometer scale error counts as white noise correlated over this time
# random walk about a body axis while its rate is clipped (the rate read is less than the turn), rad/sqrt(s)
CLIPPED_RATE_RAD_SQRT_S = 0.1


def acc_density(p, imu: ImuSeq, at_rest: bool, g_rest: float) -> float:
    """The velocity model's accelerometer white-noise density, m/s^2/sqrt(Hz): the initial rest window's (else
    ACC_NOISE_M_S2_SQRT_HZ) times acc_noise_scale, widened by a stated scale error (m/s^2 over ~1 s)."""
    dens_acc = white_noise_density(imu.acc_m_s2[initial_mask(imu, p.init_s)[0]], imu.rate_hz, ACC_DENSITY_FLOOR)
    acc_d = max((dens_acc if dens_acc is not None and at_rest else ACC_NOISE_M_S2_SQRT_HZ) * p.acc_noise_scale,
                ACC_DENSITY_FLOOR)
    if imu.acc_scale_std:  # a scale error s moves the specific force by up to s g as the
        # sensor turns (over ~1 s)
        acc_d = math.sqrt(acc_d ** 2 + (imu.acc_scale_std * g_rest) ** 2 * SCALE_ERROR_TIME_S)
    return acc_d


def imu_bias_link(g, p, j: int) -> None:
    """The random walk of the IMU bias (accelerometer and gyro) from segment j to j + 1, BIAS_DT_S apart."""
    g.between_imu_bias(j, j + 1, ACC_BIAS_RW_M_S3_SQRT_HZ * math.sqrt(BIAS_DT_S),
                       p.bias_rw_rad_s2_sqrt_hz * math.sqrt(BIAS_DT_S))


def interval_gyro(gyr_density: float, kappa: float, unknown_rate: float, b0, w, ok, dts, axes: str,
                  clipped=None, clipped_rate: float = 0.0):
    """base.scaled_gyro_density2 of one keyframe interval's rates (each held over dts (m,) s), the density squared
    per axis also widened by unknown_rate (rad/sqrt(s)) over the time without rate, and per body axis by clipped_rate
    (rad/sqrt(s)) over the time that axis's rate is clipped (clipped (m, 3) bool, or None)."""
    w, d2 = scaled_gyro_density2(gyr_density, kappa, b0, w, ok, axes)
    if not ok.all():
        d2 += unknown_rate ** 2 * float(dts[~ok].sum() / dts.sum())
    if clipped is not None and clipped.any():
        d2 = d2 + clipped_rate ** 2 * (dts[:, None] * (clipped & ok[:, None])).sum(axis=0) / dts.sum()
    return w, d2


def interval_acc_density(acc_d: float, saturated_acc: float, sat, dts) -> float:
    """One keyframe interval's accelerometer density (m/s^2/sqrt(Hz)): acc_d, widened where samples are saturated
    (sat (m,), each held over dts (m,) s) so that the interval's velocity change may be off by saturated_acc (m/s^2)
    times their time: a clipped specific force reads less than the sensor felt, by an unknown amount."""
    if not sat.any():
        return acc_d
    t_sat = float(dts[sat].sum())
    return math.sqrt(acc_d ** 2 + (saturated_acc * t_sat) ** 2 / float(dts.sum()))


class ImuFactors:
    """Preintegrated IMU factors between keyframes. The preintegration parameters of the last gyro and accelerometer
    densities are reused while they repeat (no scale uncertainty, nothing saturated)."""

    def __init__(self, g_mag: float, acc_d: float):
        self.g_mag, self.acc_d = g_mag, acc_d
        self._key, self._params = None, None

    def params(self, d2: np.ndarray, acc_d: float | None = None):
        """Preintegration parameters for the gyro density squared d2 per axis and the accelerometer density acc_d
        (None: the recording's)."""
        acc_d = self.acc_d if acc_d is None else acc_d
        key = (*d2.tolist(), acc_d)
        if key != self._key:
            self._key, self._params = key, ga.imu_params(self.g_mag, acc_d, np.sqrt(d2))
        return self._params

    def add(self, g, i: int, seg: int, bias_hat, acc, gyr, dts, d2: np.ndarray, acc_d: float | None = None):
        """The IMU factor from keyframe i to i + 1 (bias segment seg) over samples (acc, gyr) held for dts, the gyro
        density squared d2 per axis, the accelerometer density acc_d (None: the recording's)."""
        g.imu(i, i + 1, seg, ga.preintegrate_imu(self.params(d2, acc_d), bias_hat, acc, gyr, dts))


def nav_priors(g, p, q0, b0, at_rest: bool, bias_std: float) -> None:
    """The first keyframe: the initial tilt and a weak yaw at position zero, the initial rest's velocity (zero),
    the accelerometer bias about zero and the gyro bias about b0 (bias_std rad/s)."""
    zero3 = np.zeros(3)
    g.prior_pose(0, q0, zero3, np.array([INIT_TILT_STD_RAD, INIT_TILT_STD_RAD, p.init_yaw_std_rad]),
                 p.pos_prior_std_m)
    g.prior_velocity(0, zero3, REST_VEL_STD_M_S if at_rest else p.vel_prior_std_m_s)
    g.prior_imu_bias(0, zero3, b0, ACC_BIAS_PRIOR_STD_M_S2, bias_std)


def keyframe_priors(g, p, i: int, widen: float = 1.0) -> None:
    """Keyframe i stays within pos_prior_std_m of the start and moves slower than vel_prior_std_m_s (both times
    widen)."""
    zero3 = np.zeros(3)
    g.prior_position(i, zero3, p.pos_prior_std_m * widen)
    g.prior_velocity(i, zero3, p.vel_prior_std_m_s * widen)


def rest_nav_factors(g, p, i: int, span_s: float) -> None:
    """Keyframes i and i + 1 (span_s apart) inside a still window: no rotation between them, zero velocity."""
    g.between_rotation_only(i, i + 1, max(STILL_RATE_STD_RAD_S * span_s, 1e-9))
    g.prior_velocity(i + 1, np.zeros(3), REST_VEL_STD_M_S)


def run_velocity(p, name: str, imu: ImuSeq, q0: np.ndarray, b0: np.ndarray, at_rest: bool, gb: GraphBuilder) -> Track:
    """The batch smoother (params ``p``, its track named ``name``); ``gb`` holds the recording's layout, initial
    values, densities, gravity directions and rest mask."""
    return VelocityGraph(p, name, imu, q0, b0, at_rest, gb).solve()


class VelocityGraph:
    """The velocity model's graph over one recording (run_velocity): optimize() solves it, track() turns a solution
    into the per-sample track."""

    def __init__(self, p, name: str, imu: ImuSeq, q0: np.ndarray, b0: np.ndarray, at_rest: bool, gb: GraphBuilder):
        self.p = p
        self.name, self.gb, self.at_rest = name, gb, at_rest
        self.t0 = time.perf_counter()
        t, gyr, acc = imu.t_s, imu.gyr_rad_s, imu.acc_m_s2
        valid = gb.valid
        L = gb.L
        k_idx = L.key_idx
        nk = len(k_idx)
        g = self.g = ga.NavGraph()
        acc_d = self.acc_d = acc_density(p, imu, at_rest, gb.g_rest)
        zero3 = np.zeros(3)
        nav_priors(g, p, q0, b0, at_rest, gb.bias_prior_std)
        for j in range(L.n_seg):
            g.insert_imu_bias(j, zero3, b0)
            if j > 0:
                imu_bias_link(g, p, j - 1)
        for i in range(nk):
            g.insert_nav(i, gb.q_init[k_idx[i]], zero3, zero3)
            if i > 0:
                keyframe_priors(g, p, i, float(gb.widen[i]))
            m = gb.gravity_direction(i)
            if m is not None:
                g.attitude_pose(i, m[0], m[1], ROBUST_LOSS, p.robust_k)
        self.bias_hat = ga.imu_bias(zero3, b0)
        self.imu_factors = ImuFactors(gb.g_rest, acc_d)
        self.n_rest = 0
        rest = gb.rest
        self.t = t
        # k over [t_k, t_k+1]
        self.gyr_h, self.acc_h, self.valid_h, sat_h = held_over_step(imu.sample_timing, gyr, acc, valid, gb.sat)
        clip_h = None if imu.gyr_clipped is None else held_over_step(imu.sample_timing, imu.gyr_clipped)[0]
        for i in range(nk - 1):
            a, b = int(k_idx[i]), int(k_idx[i + 1])
            dts = np.diff(t[a:b + 1])
            w, d2 = interval_gyro(gb.gyr_density, gb.kappa, p.unknown_rate_rad_sqrt_s, b0, self.gyr_h[a:b],
                                  self.valid_h[a:b], dts, p.GYR_SCALE_AXES,
                                  None if clip_h is None else clip_h[a:b], CLIPPED_RATE_RAD_SQRT_S)
            seg = int(L.seg_of_interval[i])
            acc_i = interval_acc_density(acc_d, p.saturated_acc_m_s2, sat_h[a:b], dts)
            if not self.valid_h[a:b].all():  # the rotation is unknown: so is the moving specific force's direction
                acc_i *= math.sqrt(1.0 + (max(gb.spread[i], gb.spread[i + 1]) / p.acc_gate_m_s2) ** 2)
            self.imu_factors.add(g, i, seg, self.bias_hat, self.acc_h[a:b], w, dts, d2, acc_i)
            if p.rest_factors and rest[a:b + 1].all():
                rest_nav_factors(g, p, i, float(t[b] - t[a]))
                self.n_rest += 1
        self.t_build = time.perf_counter() - self.t0

    def optimize(self):
        """(solution values, iterations, final error), from the initial values."""
        return self.g.optimize(MAX_ITER, REL_TOL)

    def track(self, res, iters: int, err: float, run_s: float) -> Track:
        """The per-sample track of solution ``res``."""
        p, gb, g = self.p, self.gb, self.g
        L = gb.L
        nk = len(L.key_idx)
        key_q = ga.pose_rots_of(res, nk)
        acc_b, gyr_b = ga.imu_biases_of(res, L.n_seg)
        covs = ga.marginal_pose_rot_covs(g, res, nk) if p.output_cov else None
        out, bias, cov = keyframe_outputs(self.t, self.gyr_h, self.valid_h, L, key_q, gyr_b, covs)
        vel = ga.velocities_of(res, nk)
        info = {"motion_model": "velocity", "keyframes": nk, "bias_segments": L.n_seg, "iterations": iters,
                "final_error": err, "build_s": self.t_build, "run_s": run_s, "init_at_rest": self.at_rest,
                "gyr_density_rad_s_sqrt_hz": gb.gyr_density, "acc_density_m_s2_sqrt_hz": self.acc_d,
                "bias_prior_std_rad_s": gb.bias_prior_std, "factors": int(g.graph.size()),
                "rest_intervals": self.n_rest, "acc_bias_m_s2": acc_b[-1].tolist(),
                "max_speed_m_s": float(np.linalg.norm(vel, axis=1).max())}
        return Track(t_s=self.t.copy(), quat_wxyz=out, name=self.name, bias_rad_s=bias, cov_rad2=cov, info=info)

    def solve(self) -> Track:
        """Optimise from the initial values; the per-sample track."""
        res, iters, err = self.optimize()
        return self.track(res, iters, err, time.perf_counter() - self.t0)
