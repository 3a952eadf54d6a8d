"""``smoother``: the batch GTSAM factor-graph smoother over a whole recording (acausal).

Its factors are estimators/graph.py's (the module docstring there describes the graph); with ``motion_model =
"velocity"`` (the default) the keyframes carry velocity and position and the accelerometer enters through
preintegrated IMU factors (estimators/velocity.py). All gtsam calls go through estimators/gtsam_adapter.py.
"""
from __future__ import annotations

import dataclasses
import time

from orientrack.data.model import ImuSeq, InputError, Track
from .base import Estimator, held_over_step, initial_window, long_steps_unknown
from .graph import MAX_ITER, REL_TOL, GraphBuilder, GraphParams, bias_links, keyframe_outputs
from .velocity import run_velocity


@dataclasses.dataclass(frozen=True)
class SmootherParams(GraphParams):
    """The batch smoother: GraphParams (their defaults) with its own gyro noise and keyframes where the gyro has no
    rate."""
    gyr_noise_scale: float = 2.0  # the gyro density measured at rest times this
    gyr_scale_axes: str = "all"  # the gyro scale uncertainty widens every axis by |omega|
    # keyframe spacing over a run of samples without gyro rate, s (None: key_dt_s there too), where only the
    # accelerometer sees the rotation; the gravity-direction factors and keyframe priors there widen by
    # sqrt(key_dt_s / this), so that their weight per second stays that of the regular keyframes
    unknown_rate_key_dt_s: float | None = 0.2
    # the instant of each specific-force sample inside the interval the sample covers (its sample_timing), as a
    # fraction of the interval: 0.5 its middle (a sample that averages its interval), 1 its end, 0 its start
    acc_instant_frac: float = 0.5
    POSITIVE = GraphParams.POSITIVE + ("unknown_rate_key_dt_s",)
    NONNEGATIVE = GraphParams.NONNEGATIVE + ("acc_instant_frac",)

    def check(self):
        super().check()
        if not self.acc_instant_frac <= 1.0:
            raise InputError(f"{type(self).__name__}.acc_instant_frac: a fraction of the sample's interval in [0, 1], "
                             f"got {self.acc_instant_frac!r}")


class Smoother(Estimator):
    """Batch factor-graph smoother over the whole recording (acausal)."""

    name = "smoother"
    Params = SmootherParams
    streaming = False
    default_gyr_scale_std = 0.0015  # relative gyro scale uncertainty when neither the params nor the calibration say

    def _init_state(self, q0, b0):
        return {}

    def update(self, t_s, gyr_rad_s, acc_m_s2, gyr_valid=True, acc_valid=True):
        raise InputError("smoother is a batch method: use run() (smoother_fixed_lag runs online)")

    def _prepare(self, imu: ImuSeq):
        """(start time, q0, b0, initial window at rest, graph builder)."""
        t0 = time.perf_counter()
        q0, b0, at_rest = initial_window(imu, self.params.init_s)
        return t0, q0, b0, at_rest, GraphBuilder(self.params, imu, q0, b0, self.default_gyr_scale_std)

    def run(self, imu: ImuSeq) -> Track:
        p = self.params
        imu = long_steps_unknown(imu)
        if p.motion_model == "attitude" and imu.sample_timing == "end":
            # the gravity-direction graph holds each sample over the step after it
            gyr_h, acc_h, valid_h = held_over_step("end", imu.gyr_rad_s, imu.acc_m_s2, imu.gyr_valid_or_all())
            imu = dataclasses.replace(imu, gyr_rad_s=gyr_h, acc_m_s2=acc_h, gyr_valid=valid_h, sample_timing="start")
        return self._solve(imu, *self._prepare(imu))

    def _solve(self, imu: ImuSeq, t0, q0, b0, at_rest, gb) -> Track:
        p = self.params
        if p.motion_model == "velocity":
            return run_velocity(p, self.name, imu, q0, b0, at_rest, gb)
        g = gb.ga.Graph()
        L = gb.L
        nk = len(L.key_idx)
        gb.priors(g)
        bias_links(g, p, 0, L.n_seg - 1)
        for j in range(L.n_seg):
            g.insert_bias(j, b0)
        for i in range(nk):
            g.insert_rot(i, gb.q_init[L.key_idx[i]])
            gb.attitude(g, i)
        n_rest = 0
        for i in range(nk - 1):
            gb.interval(g, i)
            n_rest += gb.rest_interval(g, i)
        t_build = time.perf_counter() - t0
        res, iters, err = g.optimize(MAX_ITER, REL_TOL)
        key_q = gb.ga.rots_of(res, nk)
        covs = gb.ga.marginal_rot_covs(g, res, nk) if p.output_cov else None
        out, bias, cov = keyframe_outputs(imu.t_s, imu.gyr_rad_s, gb.valid, L, key_q, gb.ga.biases_of(res, L.n_seg),
                                          covs)
        info = {"keyframes": nk, "bias_segments": L.n_seg, "iterations": iters, "final_error": err,
                "build_s": t_build, "run_s": time.perf_counter() - t0, "init_at_rest": at_rest,
                "gyr_density_rad_s_sqrt_hz": gb.gyr_density, "bias_prior_std_rad_s": gb.bias_prior_std,
                "factors": int(g.graph.size()), "rest_intervals": n_rest}
        return Track(t_s=imu.t_s.copy(), quat_wxyz=out, name=self.name, bias_rad_s=bias, cov_rad2=cov, info=info)
