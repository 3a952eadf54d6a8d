"""The data model used everywhere: IMU sequences and orientation tracks (see docs/conventions.md)."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np


class InputError(ValueError):
    """Bad user input. The message is one line that names what is wrong, where, and how to fix it."""


def check_times(t_s: np.ndarray, where: str) -> np.ndarray:
    t = np.asarray(t_s, dtype=float).ravel()
    if t.size < 2:
        raise InputError(f"{where}: needs at least 2 time stamps, got {t.size}")
    if not np.all(np.isfinite(t)):
        i = int(np.flatnonzero(~np.isfinite(t))[0])
        raise InputError(f"{where}: time stamp {i} is not finite")
    d = np.diff(t)
    if np.any(d == 0):
        i = int(np.flatnonzero(d == 0)[0])
        raise InputError(f"{where}: duplicated time stamp at sample {i + 1} (t={t[i + 1]:.6f} s)")
    if np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0])
        raise InputError(f"{where}: time stamps go backwards at sample {i + 1} ({t[i]:.6f} -> {t[i + 1]:.6f} s)")
    return t


def runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of True in a (N,) bool mask as (starts, ends): run r covers indices starts[r] to ends[r] - 1."""
    d = np.flatnonzero(np.diff(np.r_[0, np.asarray(mask, np.int8), 0]))
    return d[::2], d[1::2]


def intervals(mask: np.ndarray, t_s: np.ndarray) -> list[tuple[float, float]]:
    """Runs of True as (t_start, t_end)."""
    starts, ends = runs(mask)
    return [(float(t_s[a]), float(t_s[b - 1])) for a, b in zip(starts, ends)]


G = 9.80665  # standard gravity, m/s^2
TRUTH_MAX_GAP_S = 0.05  # truth stamps further apart than this are a dropout: nothing is interpolated across it
# no gyro sample's rate holds over a step longer than this: the rotation over it is unknown (calibration.pipeline's
# bridge_gaps marks the sample that would hold over it; the streaming estimators' steps, and the batch smoother
# through estimators.base.long_steps_unknown, treat it so whatever the flags; the peers do not)
UNKNOWN_GAP_S = 1.0


def in_truth(t_truth: np.ndarray, t: np.ndarray, max_gap_s: float = TRUTH_MAX_GAP_S) -> np.ndarray:
    """Which stamps t lie within the truth stamps' span and not inside a gap between truth stamps longer than
    max_gap_s (where interpolated truth would be made up)."""
    i = np.clip(np.searchsorted(t_truth, t, side="right") - 1, 0, len(t_truth) - 2)
    return (t >= t_truth[0]) & (t <= t_truth[-1]) & (t_truth[i + 1] - t_truth[i] <= max_gap_s)


def _check_array(a, shape_tail: tuple, n: int, what: str, where: str) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.ndim != 1 + len(shape_tail) or a.shape[0] != n or a.shape[1:] != shape_tail:
        raise InputError(f"{where}: {what} has shape {a.shape}, expected ({n}, {', '.join(map(str, shape_tail))})")
    return a


SAMPLE_TIMINGS = ("end", "start")


@dataclass(frozen=True)
class ImuSeq:
    """Calibrated IMU samples.

    t_s: (N,) strictly increasing seconds. gyr_rad_s: (N, 3) body angular rate, rad/s.
    acc_m_s2: (N, 3) body specific force, m/s^2 (points up at rest: about +9.81 on the upward body axis).
    saturated: optional (N,) bool, samples whose specific force is unusable as it reads: any raw channel at the ADC
      limits, or an SI accelerometer channel at its clipping level (calibration.pipeline.repair_si).
    gyr_valid: optional (N,) bool, False where the gyro carries no rate information (frozen channels); the
      rate stored there is zero and estimators that understand the flag treat the rate as unknown.
    rest: optional (N,) bool, samples inside detected rest intervals.
    gyr_clipped: optional (N, 3) bool, gyro channels at their clipping level (an SI recording,
      calibration.pipeline.repair_si): the rate there is at least what it reads, by an unknown amount.
    faults: human-readable descriptions of faults found while loading (gaps, skipped NaN samples, ...).
    """

    t_s: np.ndarray
    gyr_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    name: str = ""
    saturated: np.ndarray | None = None
    faults: tuple = ()
    gyr_valid: np.ndarray | None = None
    rest: np.ndarray | None = None
    gyr_clipped: np.ndarray | None = None
    gyr_scale_std: float | None = None  # relative gyro scale uncertainty stated by the calibration
    acc_scale_std: float | None = None  # relative accelerometer scale uncertainty stated by the calibration
    # which interval sample k's rate (and specific force) covers: "end" = (t_k-1, t_k], the interval that ends at its
    # stamp (an SI recording: most IMUs average the interval before the stamp); "start" = [t_k, t_k+1) (zero-order
    # hold, stated by a rig calibration whose samples are taken at the start of the step)
    sample_timing: str = "end"

    def __post_init__(self):
        where = self.name or "imu"
        if self.sample_timing not in SAMPLE_TIMINGS:
            raise InputError(f"{where}: sample_timing must be one of {', '.join(SAMPLE_TIMINGS)}, got "
                             f"{self.sample_timing!r}")
        t = check_times(self.t_s, where)
        object.__setattr__(self, "t_s", t)
        for attr in ("gyr_rad_s", "acc_m_s2"):
            a = _check_array(getattr(self, attr), (3,), t.size, attr, where)
            if not np.all(np.isfinite(a)):
                i = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
                raise InputError(f"{where}: {attr} sample {i} is NaN or inf")
            object.__setattr__(self, attr, a)
        for attr in ("saturated", "gyr_valid", "rest"):
            v = getattr(self, attr)
            if v is not None:
                v = np.asarray(v, dtype=bool).ravel()
                if v.size != t.size:
                    raise InputError(f"{where}: {attr} flags have {v.size} entries for {t.size} samples")
                object.__setattr__(self, attr, v)
        if self.gyr_clipped is not None:
            v = np.asarray(self.gyr_clipped, dtype=bool)
            if v.shape != (t.size, 3):
                raise InputError(f"{where}: gyr_clipped flags have shape {v.shape}, expected ({t.size}, 3)")
            object.__setattr__(self, "gyr_clipped", v)

    def __len__(self) -> int:
        return self.t_s.size

    @property
    def rate_hz(self) -> float:
        """Mean sample rate (the median step is not the rate on jittery stamps)."""
        return (self.t_s.size - 1) / (self.t_s[-1] - self.t_s[0])

    def select(self, mask: np.ndarray) -> "ImuSeq":
        flags = {a: (None if getattr(self, a) is None else getattr(self, a)[mask])
                 for a in ("saturated", "gyr_valid", "rest", "gyr_clipped")}
        return replace(self, t_s=self.t_s[mask], gyr_rad_s=self.gyr_rad_s[mask], acc_m_s2=self.acc_m_s2[mask],
                       **flags)

    def gyr_valid_or_all(self) -> np.ndarray:
        return np.ones(len(self), bool) if self.gyr_valid is None else self.gyr_valid


@dataclass(frozen=True)
class Track:
    """Orientation track: quat_wxyz (N, 4) rotates body vectors into the world frame (world z up).

    Optional per-sample gyro bias bias_rad_s (N, 3) and orientation covariance cov_rad2 (N, 3, 3) of the
    world-frame error rotation vector.
    """

    t_s: np.ndarray
    quat_wxyz: np.ndarray
    name: str = ""
    bias_rad_s: np.ndarray | None = None
    cov_rad2: np.ndarray | None = None
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        where = self.name or "track"
        t = check_times(self.t_s, where)
        object.__setattr__(self, "t_s", t)
        q = _check_array(self.quat_wxyz, (4,), t.size, "quat_wxyz", where)
        if not np.all(np.isfinite(q)):
            i = int(np.flatnonzero(~np.isfinite(q).all(axis=1))[0])
            raise InputError(f"{where}: quaternion {i} is NaN or inf")
        n = np.linalg.norm(q, axis=1)
        if np.any(n < 1e-6):
            raise InputError(f"{where}: quaternion {int(np.argmin(n))} has zero norm")
        object.__setattr__(self, "quat_wxyz", q / n[:, None])
        if self.bias_rad_s is not None:
            object.__setattr__(self, "bias_rad_s", _check_array(self.bias_rad_s, (3,), t.size, "bias_rad_s", where))
        if self.cov_rad2 is not None:
            object.__setattr__(self, "cov_rad2", _check_array(self.cov_rad2, (3, 3), t.size, "cov_rad2", where))

    def __len__(self) -> int:
        return self.t_s.size

    def in_imu_clock(self, clock_offset_s: float, name: str | None = None) -> "Track":
        """This truth with its stamps moved into the IMU clock, t - clock_offset_s (clock_offset_s: its clock minus
        the IMU clock, docs/conventions.md); the offset is kept in info."""
        return Track(t_s=self.t_s - clock_offset_s, quat_wxyz=self.quat_wxyz, name=self.name if name is None else name,
                     info={**self.info, "clock_offset_s": clock_offset_s})


@dataclass(frozen=True)
class Recording:
    """An SI recording with its truth in the IMU clock: imu, truth (or None), score_mask (N,) bool over the IMU
    samples that a score may use (None: every sample the truth covers), and facts about the file (info)."""

    imu: ImuSeq
    truth: Track | None = None
    score_mask: np.ndarray | None = None
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class RawImu:
    """Raw ESE650 IMU recording: vals (6, N) ADC counts in the file's row order, t_s (N,)."""

    t_s: np.ndarray
    vals: np.ndarray
    name: str = ""


@dataclass(frozen=True)
class Vicon:
    """Vicon recording as stored: t_s (M,) stamps (jittery), R_wb (M, 3, 3), NaN where the frame was lost."""

    t_s: np.ndarray
    R_wb: np.ndarray
    name: str = ""
