"""``smoother``: the batch GTSAM factor-graph smoother over a whole recording (acausal).

NavState keyframes linked by preintegrated IMU factors (estimators/velocity.py describes the graph), with the
gravity-direction, bias and rest pieces both smoothers share (estimators/graph.py). All gtsam calls go through
estimators/gtsam_adapter.py.
"""
from __future__ import annotations

import dataclasses
import typing

from orientrack.data.model import ImuSeq, InputError, Track
from .base import Estimator, coning_corrected, initial_window, long_steps_unknown, no_previous_rate
from .graph import GraphBuilder, GraphParams
from .velocity import run_velocity


@dataclasses.dataclass(frozen=True)
class SmootherParams(GraphParams):
    """The batch smoother: GraphParams (their defaults, its own gyro noise scale) and the velocity model's
    accelerometer, travel, heading gauge and keyframes where the gyro has no rate."""
    gyr_noise_scale: float = 2.0  # the gyro density measured at rest times this
    acc_sigma_rad: float = 0.01  # sigma of one keyframe's gravity-direction factor when |a| = g and steady, rad
    # keyframe spacing over a run of samples without gyro rate, s (None: key_dt_s there too), where only the
    # accelerometer sees the rotation; the gravity-direction factors and keyframe priors there widen by
    # sqrt(key_dt_s / this), so that their weight per second stays that of the regular keyframes
    unknown_rate_key_dt_s: float | None = 0.2
    acc_noise_scale: float = 10.0  # the accelerometer density measured at rest times this (lever arm, vibration)
    saturated_acc_m_s2: float = 3.0  # how far a saturated specific-force sample may be off, for as long as it is held
    init_yaw_std_rad: float = 1.0  # prior std of the initial heading (the world yaw's gauge), rad
    pos_prior_std_m: float = 10.0  # at every keyframe: the sensor stays within this of where it started, m
    vel_prior_std_m_s: float = 3.0  # at every keyframe: the sensor moves slower than this, m/s
    GYR_SCALE_AXES: typing.ClassVar[str] = "all"  # the gyro scale uncertainty widens every axis by |omega|
    POSITIVE = GraphParams.POSITIVE + ("init_yaw_std_rad", "unknown_rate_key_dt_s", "acc_noise_scale",
                                       "saturated_acc_m_s2", "pos_prior_std_m", "vel_prior_std_m_s")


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

    def run(self, imu: ImuSeq) -> Track:
        imu = long_steps_unknown(imu)
        q0, b0, at_rest = initial_window(imu, self.params.init_s)
        if self.coning:
            imu = dataclasses.replace(imu, gyr_rad_s=coning_corrected(imu.t_s, imu.gyr_rad_s, imu.gyr_valid_or_all(),
                                                                      no_previous_rate()))
        gb = GraphBuilder(self.params, imu, q0, b0, self.default_gyr_scale_std)
        return run_velocity(self.params, self.name, imu, q0, b0, at_rest, gb)
