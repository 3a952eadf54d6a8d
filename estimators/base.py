"""The estimator interface: frozen params, streaming ``update``, batch ``run`` defined as the same loop.

An estimator keeps its whole state in ``self.state`` (a dict of numpy arrays) so it can be saved and
restored (``get_state`` / ``set_state``). ``run(imu)`` initialises from the first ``init_s`` seconds
(tilt from the mean specific force, gyro bias from the mean rate when the window is at rest) and then
feeds every sample through ``_step`` -- the very function ``update`` calls for one sample.
"""
from __future__ import annotations

import copy
import dataclasses
import math
import time
import types
import typing

import numpy as np

from orientrack.data import quat
from orientrack.data.config import check_type
from orientrack.data.model import UNKNOWN_GAP_S, G, ImuSeq, InputError, Track
from . import kernels as K

GYR_DENSITY_FLOOR = 1e-5  # rad/s/sqrt(Hz)


class Params:
    """Base of the frozen params dataclasses: every value is checked when the dataclass is made.

    A field's type comes from its annotation (``float | None``: None is a mode the field's comment names); class
    attributes POSITIVE (> 0 where not None), NONNEGATIVE (>= 0) and CHOICES ({field: allowed values}) state the
    ranges, and ``check`` the rules between fields. A bad value is an InputError that names the field."""

    POSITIVE: typing.ClassVar[tuple] = ()
    NONNEGATIVE: typing.ClassVar[tuple] = ()
    CHOICES: typing.ClassVar[dict] = {}

    def __post_init__(self):
        hints = typing.get_type_hints(type(self))
        what = type(self).__name__
        for f in dataclasses.fields(self):
            want, optional = hints[f.name], False
            if isinstance(want, types.UnionType):
                args = [a for a in typing.get_args(want) if a is not type(None)]
                want, optional = args[0], len(args) < len(typing.get_args(want))
            v = check_type(getattr(self, f.name), want, f"{what}.{f.name}", optional)
            object.__setattr__(self, f.name, v)
            if v is None:
                continue
            if f.name in self.POSITIVE and not v > 0:
                raise InputError(f"{what}.{f.name}: must be > 0, got {v!r}")
            if f.name in self.NONNEGATIVE and not v >= 0:
                raise InputError(f"{what}.{f.name}: must be >= 0, got {v!r}")
            if f.name in self.CHOICES and v not in self.CHOICES[f.name]:
                raise InputError(f"{what}.{f.name}: must be one of {', '.join(map(str, self.CHOICES[f.name]))}, "
                                 f"got {v!r}")
        self.check()

    def check(self) -> None:
        """Rules between fields (InputError); the ranges of single fields are POSITIVE, NONNEGATIVE, CHOICES."""


@dataclasses.dataclass(frozen=True)
class InitParams(Params):
    init_s: float = 1.0  # initial window for tilt (and gyro bias when at rest: base.initial_mask), s
    POSITIVE = ("init_s",)


# the shortest head of a recording that initial_window takes as its rest, and the head a moving start's tilt is from, s
REST_HEAD_MIN_S = 0.5


def _gyro_at_rest(gyr: np.ndarray, blk: np.ndarray, max_gyr_dev_rad_s: float) -> bool:
    """The rest test of initial_window on rates gyr (m, 3) in blocks blk (m,) of block_s each."""
    counts = np.bincount(blk)
    sums = np.stack([np.bincount(blk, weights=gyr[:, j]) for j in range(3)], axis=1)
    means = sums[counts > 0] / counts[counts > 0, None]
    return bool(len(gyr) >= 5 and np.abs(means - gyr.mean(axis=0)).max() < max_gyr_dev_rad_s
                and np.linalg.norm(gyr.mean(axis=0)) < 0.1)


def initial_mask(imu: ImuSeq, init_s: float, max_gyr_dev_rad_s: float = 0.05, block_s: float = 0.05):
    """(mask (N,) bool of the initial window's samples, at_rest): the first init_s seconds if they are at rest; else
    the longest head of whole block_s blocks, at least REST_HEAD_MIN_S long, that is (a recording whose rest is
    shorter than init_s keeps it); else, not at rest, the first REST_HEAD_MIN_S seconds (at most init_s): the mean
    of a moving specific force strays from the starting tilt the longer it runs.

    At rest: the gyro's block_s means stay within max_gyr_dev_rad_s of the window mean (means over a fixed
    time, so the test does not tighten as per-sample noise grows with the sample rate) and the mean is small.
    """
    m = imu.t_s <= imu.t_s[0] + init_s
    if m.sum() < 1:
        m[0] = True
    gyr = imu.gyr_rad_s[m]
    blk = np.floor((imu.t_s[m] - imu.t_s[0]) / block_s).astype(int)
    if _gyro_at_rest(gyr, blk, max_gyr_dev_rad_s):
        return m, True
    shortest = int(math.ceil(REST_HEAD_MIN_S / block_s - 1e-9))
    for k in range(int(blk[-1]), shortest - 1, -1):  # heads of k whole blocks, the longest first
        head = blk < k
        if _gyro_at_rest(gyr[head], blk[head], max_gyr_dev_rad_s):
            out = np.zeros(len(imu), bool)
            out[np.flatnonzero(m)[head]] = True
            return out, True
    return imu.t_s <= imu.t_s[0] + min(init_s, REST_HEAD_MIN_S), False


def initial_window(imu: ImuSeq, init_s: float, max_gyr_dev_rad_s: float = 0.05, block_s: float = 0.05):
    """(q0_wxyz with zero yaw, gyro bias rad/s or zeros, at_rest) from the initial window (initial_mask): the tilt
    from its mean specific force, the bias from its mean rate when it is at rest."""
    m, at_rest = initial_mask(imu, init_s, max_gyr_dev_rad_s, block_s)
    acc = imu.acc_m_s2[m].mean(axis=0)
    if np.linalg.norm(acc) < 1e-6:
        raise InputError(f"{imu.name}: zero specific force in the initial window; cannot find the tilt")
    bias = imu.gyr_rad_s[m].mean(axis=0) if at_rest else np.zeros(3)
    return quat.tilt_from_acc(acc), bias, at_rest


def resolve_scale_std(param: float | None, stated: float | None, default: float) -> float:
    """Relative gyro scale uncertainty: the parameter if given, else what the calibration states (if > 0),
    else the estimator's default (its class's default_gyr_scale_std)."""
    if param is not None:
        return float(param)
    if stated is not None and stated > 0:
        return float(stated)
    return float(default)


def scaled_gyro_density2(gyr_density: float, kappa: float, b0, w, ok, axes: str = "each"):
    """A keyframe interval's rates w (m, 3) rad/s with the samples without rate (ok False) held at the bias b0,
    and its gyro density squared per body axis ((3,), (rad/s)^2/Hz): gyr_density squared plus the relative scale
    uncertainty kappa squared times the mean squared bias-corrected rate, axes="each": about that axis (a scale
    error per axis: the rotation about an axis is less certain the faster it turns about it, and no less certain
    about the others), axes="all": the whole rate on every axis."""
    if not ok.all():
        w = np.where(ok[:, None], w, b0)
    if kappa <= 0:
        return w, np.full(3, gyr_density ** 2)
    if axes == "each":
        return w, gyr_density ** 2 + kappa ** 2 * ((w - b0) ** 2).mean(axis=0)
    s2 = ((w - b0) ** 2).sum(axis=1)
    return w, np.full(3, gyr_density ** 2 + kappa ** 2 * float(s2.sum() / len(s2)))  # np.mean's arithmetic


def white_noise_density(x: np.ndarray, rate_hz: float, floor: float) -> float | None:
    """White-noise density (unit/sqrt(Hz)) of samples x (N, 3) taken at rest: the per-axis std averaged over the
    axes, over sqrt(rate); None when there are fewer than 20 samples. At least floor: a perfectly quiet (simulated)
    rest window must not make the sensor an exact measurement."""
    if len(x) < 20:
        return None
    return max(float(x.std(axis=0).mean() / math.sqrt(rate_hz)), floor)


def initial_statistics(imu: ImuSeq, init_s: float):
    """(gyro white-noise density rad/s/sqrt(Hz) or None, specific-force magnitude m/s^2) of the initial window.

    Both come from the data only when the window is at rest (and, for the density, holds 20+ samples);
    otherwise the density is None and the magnitude is standard gravity.
    """
    m, at_rest = initial_mask(imu, init_s)
    if not at_rest:
        return None, G
    g = float(np.linalg.norm(imu.acc_m_s2[m].mean(axis=0)))
    return white_noise_density(imu.gyr_rad_s[m], imu.rate_hz, GYR_DENSITY_FLOOR), g


def end_timed(x: np.ndarray) -> np.ndarray:
    """Per-sample values re-indexed so that entry k holds over [t_k, t_k+1]: sample k+1's, as a sample covers the
    interval that ends at its stamp (the last entry repeats the last sample; it holds over nothing)."""
    return np.concatenate([x[1:], x[-1:]], axis=0)


def held_over_step(timing: str, *per_sample: np.ndarray) -> tuple:
    """Per-sample arrays re-indexed so that entry k is the value held over [t_k, t_k+1] under the sample-timing
    convention: "end" (a sample covers the interval that ends at its stamp) or "start" (the interval that starts at
    it: zero-order hold, as they are)."""
    return tuple(end_timed(x) for x in per_sample) if timing == "end" else per_sample


def known_steps(t_s: np.ndarray, valid_held: np.ndarray) -> np.ndarray:
    """Flags re-indexed by held_over_step (entry k: the rate over [t_k, t_k+1] is known) with every step longer than
    UNKNOWN_GAP_S unknown, whatever its sample's flag."""
    out = np.array(valid_held, bool)
    out[:-1] &= np.diff(t_s) <= UNKNOWN_GAP_S
    return out


def long_steps_unknown(imu: ImuSeq) -> ImuSeq:
    """imu with the sample that holds over each step longer than UNKNOWN_GAP_S marked without rate (the one after
    the step if the recording is end-timed, the one before it if start-timed), as bridge_gaps marks it."""
    long = np.flatnonzero(np.diff(imu.t_s) > UNKNOWN_GAP_S)
    if long.size == 0:
        return imu
    valid = imu.gyr_valid_or_all().copy()
    valid[long + 1 if imu.sample_timing == "end" else long] = False
    return dataclasses.replace(imu, gyr_valid=valid)


def coning_corrected(t_s: np.ndarray, gyr_rad_s: np.ndarray, valid: np.ndarray, prev: np.ndarray) -> np.ndarray:
    """The rates (N, 3) rad/s whose constant-rate rotation over each step is the second-order rotation of two
    consecutive rate samples: w_k + h / 12 * w_k-1 x w_k, h the shorter of the two steps before t_k (the coning term
    of strapdown integration: the rotation vector of a rate that turns between samples, which zero-order hold of each
    sample drops; h is the previous sample's step under either sample timing when the sampling is regular, and the
    shorter one leaves a bridged gap's held rate out of it). The term is zero where either sample has no rate or
    a step is longer than UNKNOWN_GAP_S. prev (6,) = [t_k-2, t_k-1, w_x, w_y, w_z, valid] of the two samples
    before t_s[0] (times NaN: none; no_previous_rate()), updated in place for the next call."""
    out = np.empty((len(t_s), 3))
    K.coning_rates(np.ascontiguousarray(t_s, dtype=float), np.ascontiguousarray(gyr_rad_s, dtype=float),
                   np.ascontiguousarray(valid, dtype=np.bool_), prev, out)
    return out


def no_previous_rate() -> np.ndarray:
    """coning_corrected's prev before the first sample."""
    return np.array([np.nan, np.nan, 0.0, 0.0, 0.0, 0.0])


class Estimator:
    """Base class. Subclasses set ``name``, ``Params`` and implement ``_init_state`` and ``_step``. ``_step`` gets
    coning-corrected rates (coning_corrected) when ``coning`` is set (the peers get their input as read)."""

    name = "base"
    Params = InitParams
    streaming = True
    coning = True

    def __init__(self, params=None, **overrides):
        p = params if params is not None else self.Params()
        if overrides:
            p = dataclasses.replace(p, **overrides)
        self.params = p
        self.state: dict = {}

    # --- state
    def reset(self, quat_wxyz=None, gyr_bias_rad_s=None) -> None:
        q = np.array([1.0, 0, 0, 0]) if quat_wxyz is None else quat.normalize(np.asarray(quat_wxyz, float))
        b = np.zeros(3) if gyr_bias_rad_s is None else np.asarray(gyr_bias_rad_s, float)
        self.state = self._init_state(q, b)

    def get_state(self) -> dict:
        return copy.deepcopy(self.state)

    def set_state(self, state: dict) -> None:
        self.state = copy.deepcopy(state)

    # --- the loop
    def update(self, t_s: float, gyr_rad_s, acc_m_s2, gyr_valid: bool = True, acc_valid: bool = True) -> np.ndarray:
        """Process one sample; returns quat_wxyz (body -> world) at t_s.

        gyr_valid=False: the gyro sample carries no rate information over the step it covers (frozen or
        saturated channel; which step: the recording's ``sample_timing`` given to ``initialise``); a step longer than
        ``data.model.UNKNOWN_GAP_S`` has none whatever the flag. acc_valid=False: the specific force is unusable
        (saturated channel).
        """
        if not self.state:
            self.reset()
        t, gyr, acc = self._checked_sample(t_s, gyr_rad_s, acc_m_s2)
        valid = np.array([bool(gyr_valid)])
        q, _, _ = self._step(t, self._rates(t, gyr, valid), acc, valid, np.array([bool(acc_valid)]))
        self.state["t_last_s"] = float(t[0])
        return q[0]

    def _checked_sample(self, t_s, gyr_rad_s, acc_m_s2):
        """One streamed sample as (1,) and (1, 3) arrays, or an InputError saying what is wrong with it."""
        try:
            t = float(t_s)
            gyr = np.asarray(gyr_rad_s, float).reshape(1, 3)
            acc = np.asarray(acc_m_s2, float).reshape(1, 3)
        except (TypeError, ValueError):
            raise InputError(f"{self.name}: update() needs a time stamp and two 3-vectors, got t={t_s!r}, "
                             f"gyr={gyr_rad_s!r}, acc={acc_m_s2!r}") from None
        if not (np.isfinite(t) and np.isfinite(gyr).all() and np.isfinite(acc).all()):
            raise InputError(f"{self.name}: non-finite sample at t={t_s!r} (gyr {gyr[0].tolist()}, "
                             f"acc {acc[0].tolist()}); drop it or mark it invalid")
        last = self.state.get("t_last_s")
        if last is not None and not t > last:
            raise InputError(f"{self.name}: sample at t={t:.6f} s is not after the previous one (t={last:.6f} s)")
        return np.array([t]), gyr, acc

    def initialise(self, imu: ImuSeq) -> dict:
        q0, b0, at_rest = initial_window(imu, self.params.init_s)
        self.reset(q0, b0)
        return {"init_at_rest": at_rest, "init_bias_rad_s": b0.tolist()}

    def run(self, imu: ImuSeq) -> Track:
        info = self.initialise(imu)
        t0 = time.perf_counter()
        acc_valid = np.ones(len(imu), bool) if imu.saturated is None else ~imu.saturated
        valid = imu.gyr_valid_or_all()
        q, bias, cov = self._step(imu.t_s, self._rates(imu.t_s, imu.gyr_rad_s, valid), imu.acc_m_s2, valid, acc_valid)
        info["run_s"] = time.perf_counter() - t0
        return Track(t_s=imu.t_s.copy(), quat_wxyz=q, name=self.name, bias_rad_s=bias, cov_rad2=cov, info=info)

    def _rates(self, t_s, gyr, valid) -> np.ndarray:
        """The rates _step integrates: coning-corrected (the previous raw sample kept in state["prev_rate"])."""
        if not self.coning:
            return gyr
        prev = self.state.setdefault("prev_rate", no_previous_rate())
        return coning_corrected(t_s, gyr, valid, prev)

    # --- to implement
    def _init_state(self, q0: np.ndarray, b0: np.ndarray) -> dict:
        raise NotImplementedError

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid):
        """Process samples in order; return (quat (N,4), bias (N,3) or None, cov (N,3,3) or None)."""
        raise NotImplementedError
