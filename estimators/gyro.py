"""Plain gyro integration: the floor every fusing estimator must beat."""
from __future__ import annotations

import dataclasses

import numpy as np

from . import kernels as K
from .base import Estimator, Params


@dataclasses.dataclass(frozen=True)
class GyroParams(Params):
    init_s: float = 1.0  # initial window: tilt from the mean specific force, bias from the mean rate at rest, s
    use_rest_bias: bool = True  # subtract the initial window's mean rate when it is at rest
    POSITIVE = ("init_s",)


class GyroIntegrator(Estimator):
    """Strapdown integration of (gyr - rest bias) from an accelerometer tilt; yaw starts at zero."""

    name = "gyro"
    Params = GyroParams

    def _init_state(self, q0, b0):
        b = b0 if self.params.use_rest_bias else np.zeros(3)
        return {"q": q0.copy(), "b": b.copy(), "tw": np.array([np.nan, 0.0, 0.0, 0.0, 1.0]), "end_timed": True}

    def initialise(self, imu):
        info = super().initialise(imu)
        self.state["end_timed"] = imu.sample_timing == "end"
        return info

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        # a sample without rate (frozen, saturated, a long gap) holds the orientation over its step, whatever it reads
        s = self.state
        q = K.gyro_integrate(np.ascontiguousarray(t_s), np.ascontiguousarray(gyr),
                             np.ascontiguousarray(gyr_valid, dtype=np.bool_), s["q"], s["b"], s["tw"],
                             bool(s.get("end_timed", True)))
        return q, np.broadcast_to(s["b"], (len(t_s), 3)).copy(), None
