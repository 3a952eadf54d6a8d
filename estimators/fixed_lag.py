"""``smoother_fixed_lag``: the online, streaming counterpart of the batch smoother (gtsam's iSAM2 fixed-lag
smoother over the same factors).

Samples arrive one at a time (``update``); ``run`` is the same loop. A keyframe is declared once
``key_dt_s`` has passed since the previous one (rate independent). At a keyframe the interval's factors
enter the fixed-lag smoother: an AHRSFactor from the preintegrated gyro (or a BetweenFactorRot3 with grown
uncertainty where the gyro carried no rate), the bias random-walk link when a new ``BIAS_DT_S`` segment starts, an
AttitudeFactorRot3 from the specific force low-passed in the estimated world frame (or the interval's trailing
mean), and zero-rotation factors for the recent intervals that its newest rest blocks show inside a still window
(the batch smoother's ``rest_blocks`` test on running block sums of what has been seen). Between keyframes the
output is the latest keyframe estimate carried forward by bias-corrected gyro integration, so every output uses
only samples up to it.

Two outputs of the same loop. ``output="lagged"`` (the default: the fixed-lag smoothed estimate) takes each
keyframe's estimate ``delay_s`` (default 0.1 s; None: the whole lag_s) after its stamp and blends between keyframes
like the batch smoother. ``output="filtered"`` is the filtered estimate above (each sample's, from the samples up
to it: no latency). Streaming: ``update`` always returns the filtered estimate and ``lagged_rows()`` hands out the
lagged rows finished since its last call (a sample's row is finished between delay_s and delay_s + 2 key_dt_s after
it; ``lagged_rows(finish=True)`` ends the stream); ``run`` is the same loop and returns the chosen output.
``output_cov``: world-frame marginal covariances; filtered: the latest keyframe's, held until the next; lagged:
the keyframe's marginal when its estimate is taken (delay_s after it), for the samples up to it from the
previous keyframe (as the batch smoother).
The saved state is the input log since initialisation (iSAM2 cannot be copied; 72 bytes a sample, off with
``keep_log=False``); ``set_state`` replays it, which reproduces the estimator exactly.
"""
from __future__ import annotations

import dataclasses
import time
from typing import NamedTuple

import numpy as np

from orientrack.data.model import G, ImuSeq, InputError, Track
from .base import Estimator, initial_window, resolve_scale_std, initial_statistics
from .fixed_lag_engine import Engine, InputLog
from .graph import BIAS_PRIOR_STD_RAD_S, STILL_BLOCK_S, STILL_MIN_S, GraphParams, bias_prior_std


@dataclasses.dataclass(frozen=True)
class FixedLagParams(GraphParams):
    """The fixed-lag smoother: GraphParams with its own defaults (it corrects more often and with less weight per
    correction than the batch smoother), the iSAM2 window, its outputs and the specific-force low-pass."""
    acc_sigma_rad: float = 1.0
    bias_rw_rad_s2_sqrt_hz: float = 0.0016
    acc_gate_m_s2: float = 1.6
    robust_k: float = 2.0
    key_dt_s: float = 0.05
    unknown_rate_rad_sqrt_s: float = 5.0  # without the future, a frozen-gyro spell's tilt comes from the accelerometer
    lag_s: float = 3.0  # the fixed-lag window, s
    # "lagged" (each row delay_s to delay_s + 2 key_dt_s after its sample) or "filtered" (each sample's estimate from
    # the samples up to it: no latency)
    output: str = "lagged"
    delay_s: float | None = 0.1  # delay of the lagged output, s (<= lag_s); None: the whole lag_s
    # each keyframe's gravity direction is the specific force low-passed with this time constant in the estimated
    # world frame, s (linear acceleration averages out, gravity does not); None: the mean since the last keyframe
    tau_acc_s: float | None = 1.0
    # each keyframe's gravity-direction sigma times sqrt(1 + d2 / this^2), d2 the low-passed specific force's mean
    # squared deviation from its low-pass (m^2/s^4), m/s^2; None: off
    acc_spread_gate_m_s2: float | None = 11.0
    keep_log: bool = True  # keep the input log (72 bytes a sample) so that get_state()/set_state() work
    POSITIVE = GraphParams.POSITIVE + ("lag_s", "tau_acc_s", "acc_spread_gate_m_s2")
    NONNEGATIVE = GraphParams.NONNEGATIVE + ("delay_s",)
    CHOICES = {"output": ("lagged", "filtered")}

    def check(self):
        super().check()
        if self.rest_factors and STILL_MIN_S + 2 * STILL_BLOCK_S + self.key_dt_s >= self.lag_s:
            raise InputError(f"{type(self).__name__}: a still window ({STILL_MIN_S} s + 2 blocks of {STILL_BLOCK_S} s + "
                             f"key_dt_s) must fit inside lag_s ({self.lag_s}), or set rest_factors=false")
        if self.delay_s is not None and self.delay_s > self.lag_s:
            raise InputError(f"{type(self).__name__}: delay_s ({self.delay_s}) must not exceed lag_s ({self.lag_s})")


class LaggedRows(NamedTuple):
    t_s: np.ndarray
    quat_wxyz: np.ndarray
    bias_rad_s: np.ndarray
    cov_rad2: np.ndarray | None


class FixedLagSmoother(Estimator):
    """Online fixed-lag smoother (iSAM2), streaming: update() returns the filtered estimate (samples up to it);
    run() returns the lagged rows (default) or those."""

    name = "smoother_fixed_lag"
    Params = FixedLagParams
    streaming = True
    default_gyr_scale_std = 0.087  # relative gyro scale uncertainty (per axis) when neither params nor calibration say
    _collect: list | None = None  # run() with the lagged output: the rows taken so far

    def _init_state(self, q0, b0, density=None, g_rest=G, kappa_stated=None, bias_std=None, end_timed=True):
        p = self.params
        dens = density * p.gyr_noise_scale if density is not None else p.gyr_noise_rad_s_sqrt_hz
        kappa = resolve_scale_std(p.gyr_scale_std, kappa_stated, self.default_gyr_scale_std)
        init = {"q0": np.asarray(q0, float).copy(), "b0": np.asarray(b0, float).copy(), "gyr_density": float(dens),
                "g_rest": float(g_rest), "kappa": float(kappa),
                "bias_std": float(BIAS_PRIOR_STD_RAD_S if bias_std is None else bias_std), "end_timed": end_timed}
        self._engine = self._new_engine(init)
        return {"init": init, "log": InputLog() if p.keep_log else None}

    def _new_engine(self, init: dict) -> Engine:
        return Engine(self.params, init["q0"], init["b0"], init["gyr_density"], init["g_rest"], init["kappa"],
                       init["bias_std"], init["end_timed"])

    def initialise(self, imu: ImuSeq) -> dict:
        p = self.params
        q0, b0, at_rest = initial_window(imu, p.init_s)
        dens, g = initial_statistics(imu, p.init_s)
        self.state = self._init_state(q0, b0, dens, g, imu.gyr_scale_std, bias_prior_std(p, imu, dens),
                                      imu.sample_timing == "end")
        info = {"init_at_rest": at_rest, "init_bias_rad_s": b0.tolist(),
                "gyr_density_rad_s_sqrt_hz": self._engine.gyr_density, "bias_prior_std_rad_s": self._engine.bias_std}
        return info

    def lagged_rows(self, finish: bool = False) -> LaggedRows:
        """output="lagged": the rows finished since the last call, oldest first, as LaggedRows (t_s (k,), quat_wxyz
        (k, 4), bias_rad_s (k, 3), cov_rad2 (k, 3, 3) world frame, or None without output_cov); a sample's row is
        finished between delay_s and delay_s + 2 key_dt_s after it. Rows not taken accumulate. finish=True ends
        the stream (no more update()) and returns every remaining row."""
        if self.params.output != "lagged":
            raise InputError('smoother_fixed_lag: lagged_rows() needs output="lagged"')
        if not self.state:  # as update(): an estimator never initialised starts from identity
            self.reset()
        e = self._engine
        if finish:
            e.finish()
            self.state["finished"] = True
        rows = e.take()
        self.state["lag_taken"] = self.state.get("lag_taken", 0) + len(rows)
        cov = (np.array([r[3] for r in rows]).reshape(-1, 3, 3)) if self.params.output_cov else None
        if not rows:
            return LaggedRows(np.empty(0), np.empty((0, 4)), np.empty((0, 3)), cov)
        return LaggedRows(np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                          np.array([r[2] for r in rows]), cov)

    def get_state(self) -> dict:
        if self.state and self.state["log"] is None:
            raise InputError("smoother_fixed_lag: keep_log is off, so its state cannot be saved")
        return super().get_state()

    def set_state(self, state: dict) -> None:
        init, log = state["init"], state["log"]
        self.state = {"init": dict(init), "log": InputLog() if log is not None else None}
        if "prev_rate" in state:
            self.state["prev_rate"] = np.array(state["prev_rate"], float)
        self._engine = self._new_engine(init)
        if log is not None and len(log):
            self._feed(log.rows().tolist(), log.rows())
            self.state["t_last_s"] = float(log.rows()[-1, 0])
        if state.get("finished"):
            self._engine.finish()
            self.state["finished"] = True
        taken = int(state.get("lag_taken", 0))  # rows handed out before the save are not handed out again
        self._engine.out_rows = self._engine.out_rows[taken:]
        self.state["lag_taken"] = taken

    def _feed(self, rows: list, arr: np.ndarray):
        """Push rows (t, gyr xyz, acc xyz, gyr_valid, acc_valid; arr: the same as an (n, 9) float array);
        orientation, bias and covariance in use at each."""
        n = len(rows)
        out_q, out_b = np.empty((n, 4)), np.empty((n, 3))
        out_c = np.empty((n, 3, 3)) if self.params.output_cov else None
        e = self._engine
        collect = self._collect
        k, take_at = 0, 4096
        while k < n:
            b, c = e.b, e.cov_key
            nxt = e.push_rows(arr, rows, k, out_q)
            out_b[k:nxt - 1] = b  # the last row pushed may have closed a keyframe: the new estimate's from it
            out_b[nxt - 1] = e.b
            if out_c is not None:
                out_c[k:nxt - 1] = c
                out_c[nxt - 1] = e.cov_key
            k = nxt
            if collect is not None and k >= take_at:  # run(): lagged rows into arrays as they finish
                collect.append(self.lagged_rows())
                take_at += 4096
        if self.state["log"] is not None:
            self.state["log"].extend(arr)
        return out_q, out_b, out_c

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid):
        n = len(t_s)
        av = np.ones(n, bool) if acc_valid is None else np.asarray(acc_valid, bool)
        cols = (np.asarray(t_s, float), *np.asarray(gyr, float).T, *np.asarray(acc, float).T,
                np.asarray(gyr_valid, bool), av)
        rows = list(zip(*(c.tolist() for c in cols)))
        return self._feed(rows, np.column_stack(cols).astype(float))

    def run(self, imu: ImuSeq) -> Track:
        t0 = time.perf_counter()
        lagged = self.params.output == "lagged"
        self._collect = [] if lagged else None
        try:
            track = super().run(imu)
        finally:
            parts, self._collect = self._collect, None
        e = self._engine
        info = track.info
        info.update(keyframes=e.nk, lag_s=self.params.lag_s, output=self.params.output, rest_intervals=e.n_rest)
        if lagged:  # the same loop's lagged rows, taken as it goes as a live caller would
            parts.append(self.lagged_rows(finish=True))
            t, q, b = (np.concatenate([getattr(x, f) for x in parts]) for f in ("t_s", "quat_wxyz", "bias_rad_s"))
            cov = np.concatenate([x.cov_rad2 for x in parts]) if self.params.output_cov else None
            if len(t) != len(imu) or not np.array_equal(t, imu.t_s):
                raise AssertionError(f"smoother_fixed_lag: {len(t)} lagged rows for {len(imu)} samples")
            track = Track(t_s=t, quat_wxyz=q, name=self.name, bias_rad_s=b, cov_rad2=cov, info=info)
        info["run_s"] = time.perf_counter() - t0
        return track
