"""An SI recording's gyro correction, learned from recordings of the same IMU without truth.

The batch smoother's gyro-matrix profile (``data/configs/smoother_matrix.toml``) fits each recording's symmetric
correction S (three scales, three axis couplings) from the recording alone: body rates ``gyr_rad_s`` become
``S @ gyr_rad_s``. One IMU's recordings share its gyro, so the mean of their fits (``combine``) corrects every
estimator's input, the online ones included, on recordings that were not fitted. Stored as a small TOML file::

    gyr_matrix = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]   # S, corrected = S @ measured

    [source]
    recordings = "..."
"""
from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orientrack import data
from orientrack.data.model import ImuSeq, InputError
from .model import parse_toml, read_toml_text

PROFILE = Path(data.__file__).parent / "configs" / "smoother_matrix.toml"
MAX_CORRECTION = 0.2  # largest |S - I| entry accepted: channel order, signs and units belong to the recording


@dataclass(frozen=True)
class SiGyroCalibration:
    gyr_matrix: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    source: dict = field(default_factory=dict, compare=False)

    def __post_init__(self):
        check_matrix(self.gyr_matrix, "gyr_matrix")

    @property
    def matrix(self) -> np.ndarray:
        return np.asarray(self.gyr_matrix, dtype=float)

    def apply(self, imu: ImuSeq) -> ImuSeq:
        """The recording with its body rates corrected (rad/s, body frame); accelerometer and stamps unchanged."""
        return dataclasses.replace(imu, gyr_rad_s=imu.gyr_rad_s @ self.matrix.T)

    def info(self) -> dict:
        """What a run's info.json records of the correction."""
        return {"gyr_matrix": self.matrix.tolist()}

    def to_toml(self) -> str:
        rows = ", ".join("[" + ", ".join(repr(float(x)) for x in r) + "]" for r in self.matrix)
        lines = [f"gyr_matrix = [{rows}]", "", "[source]"]
        lines += [f'{k} = "{str(v).replace(chr(34), chr(39))}"' for k, v in self.source.items()]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, path) -> "SiGyroCalibration":
        return cls.from_toml_text(read_toml_text(path, "gyro calibration"), str(path))

    @classmethod
    def from_toml_text(cls, text: str, where: str = "gyro calibration") -> "SiGyroCalibration":
        d = parse_toml(text, where)
        for k in d:
            if k not in cls.__dataclass_fields__:
                hint = (" (a raw-count rig calibration from calibrate fit: SI recordings take an SI gyro calibration "
                        "from calibrate gyro)") if k.startswith(("acc_", "gyr_")) else ""
                raise InputError(f"{where}: unknown gyro calibration key '{k}'{hint}")
        if "gyr_matrix" not in d:
            raise InputError(f"{where}: no gyr_matrix (the 3x3 correction, corrected rates = gyr_matrix @ measured)")
        src = d.get("source", {})
        if not isinstance(src, dict):
            raise InputError(f"{where}: source must be a table")
        m = check_matrix(d["gyr_matrix"], f"{where}: gyr_matrix")
        return cls(gyr_matrix=_matrix_tuple(m), source=src)


CAUSAL_FIRST_RAD = 25.0  # a causal correction's first refit once the recording has turned this far (rad); then at
# each doubling (docs/results.md, "The gyro corrected from its own past")
CAUSAL_BIAS_S = 1.0  # the turned angle's bias: the mean rate over the recording's first second


@dataclass(frozen=True)
class CausalGyroCorrection:
    """A recording's gyro corrected from its own past only: from t_from_s on (each piece until the next), by the fit
    of the recording's samples before an earlier instant (``causal_fits``); the gyro as recorded before the first
    piece."""
    pieces: tuple = ()  # ((t_from_s, S as a 3x3 tuple), ...), t_from_s increasing, on the recording's clock

    def __post_init__(self):
        t = [p[0] for p in self.pieces]
        if any(b <= a for a, b in zip(t, t[1:])):
            raise InputError(f"causal gyro correction: piece start times must increase, got {t}")
        for t_from, m in self.pieces:
            check_matrix(m, f"causal gyro correction from {t_from:.3f} s")

    @property
    def matrix(self) -> np.ndarray:
        """The last piece's correction (the identity without pieces)."""
        return np.asarray(self.pieces[-1][1], dtype=float) if self.pieces else np.eye(3)

    def apply(self, imu: ImuSeq) -> ImuSeq:
        """The recording with each sample's body rate corrected by the piece it falls in (rad/s, body frame)."""
        gyr = imu.gyr_rad_s.copy()
        starts = [p[0] for p in self.pieces] + [np.inf]
        for (t_from, m), t_to in zip(self.pieces, starts[1:]):
            sel = (imu.t_s >= t_from) & (imu.t_s < t_to)
            gyr[sel] = imu.gyr_rad_s[sel] @ np.asarray(m, dtype=float).T
        return dataclasses.replace(imu, gyr_rad_s=gyr)

    def info(self) -> dict:
        return {"gyr_matrices": [{"from_s": float(t), "matrix": np.asarray(m, dtype=float).tolist()}
                                 for t, m in self.pieces]}


class TurnTrigger:
    """When a causal refit is due, sample by sample: ``push`` each sample's stamp (s) and body rate (rad/s) in time
    order; True at the first sample by which the recording has turned first_rad * 2^k rad (k = 0, 1, ...): the sum
    of |omega - bias| over each step, the step's rate its end sample's, the bias the mean rate over the first
    ``CAUSAL_BIAS_S`` (at least 2 samples). No refit falls inside that first second."""

    def __init__(self, first_rad: float = CAUSAL_FIRST_RAD):
        if not first_rad > 0:
            raise InputError(f"causal gyro correction: first_rad must be > 0, got {first_rad!r}")
        self.next_rad = float(first_rad)
        self.turned_rad = 0.0
        self._head: list = []  # (t_s, rate) of the first second, until the bias is known
        self._bias = None
        self._last = None  # the previous sample's stamp

    def push(self, t_s: float, gyr_rad_s) -> bool:
        w = [float(x) for x in gyr_rad_s]
        if self._bias is None:
            if not self._head or t_s < self._head[0][0] + CAUSAL_BIAS_S or len(self._head) < 2:
                self._head.append((t_s, w))
                return False
            self._bias = [sum(h[1][i] for h in self._head) / len(self._head) for i in range(3)]
            for (t0, _), (t1, w1) in zip(self._head, self._head[1:]):
                self.turned_rad += self._step(t1 - t0, w1)
            self._last, self._head = self._head[-1][0], []
        self.turned_rad += self._step(t_s - self._last, w)
        self._last = t_s
        if self.turned_rad < self.next_rad:
            return False
        while self.next_rad <= self.turned_rad:
            self.next_rad *= 2.0
        return True

    def _step(self, dt_s: float, w: list) -> float:
        b = self._bias
        return math.sqrt((w[0] - b[0]) ** 2 + (w[1] - b[1]) ** 2 + (w[2] - b[2]) ** 2) * dt_s


def fit_past(past: ImuSeq) -> tuple:
    """The gyro correction (a 3x3 tuple) fitted on a recording's past, its rest found again on the past alone (a
    still spell's test looks a little ahead); a picklable job for a worker process."""
    from .faults import rest_mask
    past = dataclasses.replace(past, rest=rest_mask(past.t_s, past.gyr_rad_s, past.acc_m_s2,
                                                    exclude=~past.gyr_valid_or_all()))
    return _matrix_tuple(fit_recording(past))


def warm_up_fit() -> None:
    """fit_past on 3 s of a still-tilted turn about the vertical (100 Hz): a worker process that runs it first has
    the solver's modules and compiled kernels loaded before its first refit is due."""
    t = np.arange(300) / 100.0
    fit_past(ImuSeq(t_s=t, gyr_rad_s=np.tile([0.0, 0.0, 1.0], (300, 1)), acc_m_s2=np.tile([0.0, 0.0, 9.81], (300, 1)),
                    name="warm-up"))


def causal_fits(imu: ImuSeq, first_rad: float = CAUSAL_FIRST_RAD, delay_s: float = 0.0) -> CausalGyroCorrection:
    """The recording's causal gyro correction: at each sample at which ``TurnTrigger`` says a refit is due, the gyro
    matrix is fitted (``fit_recording``, no truth) on the samples before it, and corrects the samples from delay_s
    after it to the next piece. What tells a fit anything is rotation, so the refits follow it rather than the clock;
    nothing after an instant reaches the samples before it (``CausalRefitter`` is the same, live)."""
    delay_s = _check_delay(delay_s)
    trig = TurnTrigger(first_rad)
    t_last = float(imu.t_s[-1])
    pieces = []
    for j, (t, w) in enumerate(zip(imu.t_s.tolist(), imu.gyr_rad_s.tolist())):
        if not trig.push(t, w):
            continue
        if t + delay_s > t_last:
            break
        pieces.append((t + delay_s, fit_past(imu.select(np.arange(len(imu)) < j))))
    return CausalGyroCorrection(pieces=tuple(pieces))


class CausalRefitter:
    """``causal_fits`` as the samples arrive (live): ``push`` each sample (t_s, body rate rad/s, specific force
    m/s^2) in time order and get its rate corrected by the piece in force at t_s. A due refit is handed to
    ``submit(fit_past, past) -> future`` (a worker process's, so the stream goes on while it solves; None: solved at
    once), and its correction is in force from delay_s after the sample that started it; a sample that falls due
    before its fit is done waits for it, so the corrections are causal_fits' whatever the machine's speed.
    ``sample_timing`` is the stream's (``ImuSeq.sample_timing``), which each fit of the past is given."""

    def __init__(self, first_rad: float = CAUSAL_FIRST_RAD, delay_s: float = 0.0, submit=None,
                 sample_timing: str = "end"):
        self.delay_s = _check_delay(delay_s)
        self.sample_timing = sample_timing
        self._trig = TurnTrigger(first_rad)
        self._submit = submit
        self._rows = np.empty((1024, 7))  # t_s, gyr_rad_s, acc_m_s2 of the samples so far (the first _n rows)
        self._n = 0
        self._pending: list = []  # (t_from_s, future or matrix), t_from_s increasing
        self.pieces: list = []  # the pieces in force so far
        self._m = None
        self.waited_s = 0.0  # time spent waiting for fits that were due

    def push(self, t_s: float, gyr_rad_s, acc_m_s2) -> list:
        if self._trig.push(t_s, gyr_rad_s):
            a = self._rows[:self._n]
            past = ImuSeq(t_s=a[:, 0].copy(), gyr_rad_s=a[:, 1:4].copy(), acc_m_s2=a[:, 4:7].copy(), name="causal",
                          sample_timing=self.sample_timing)
            self._pending.append((t_s + self.delay_s,
                                  fit_past(past) if self._submit is None else self._submit(fit_past, past)))
        if self._n == len(self._rows):
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        self._rows[self._n] = (t_s, *gyr_rad_s, *acc_m_s2)
        self._n += 1
        while self._pending and self._pending[0][0] <= t_s:
            t_from, fut = self._pending.pop(0)
            if not isinstance(fut, tuple):
                t0 = time.perf_counter()
                fut = fut.result()
                self.waited_s += time.perf_counter() - t0
            self.pieces.append((t_from, fut))
            self._m = np.asarray(fut, dtype=float)
        return list(gyr_rad_s) if self._m is None else (self._m @ np.asarray(gyr_rad_s, dtype=float)).tolist()

    def correction(self) -> CausalGyroCorrection:
        """The pieces in force so far (refits not yet due are not among them)."""
        return CausalGyroCorrection(pieces=tuple(self.pieces))


def refits_text(k: int, delay_s: float, first_rad: float | None = None) -> str:
    """How a causal correction was made, for a printed line: k refits (at each doubling of the turn from first_rad
    when given), each in force delay_s after its instant when delayed."""
    return (f"{k} refit{'' if k == 1 else 's'}"
            + (f", at each doubling of its turn from {first_rad:g} rad" if first_rad is not None else "")
            + (f", each in force {delay_s:g} s after its instant" if delay_s else ""))


def _check_delay(delay_s) -> float:
    if not (isinstance(delay_s, (int, float)) and not isinstance(delay_s, bool) and delay_s >= 0
            and math.isfinite(delay_s)):
        raise InputError(f"causal gyro correction: delay_s must be a number >= 0 (s), got {delay_s!r}")
    return float(delay_s)


def causal_fit_file(path, first_rad: float = CAUSAL_FIRST_RAD, delay_s: float = 0.0) -> CausalGyroCorrection:
    """causal_fits of the SI recording at path (a picklable job for a process pool, and a picklable result)."""
    return causal_fits(read_si(path), first_rad, delay_s)


def _matrix_tuple(m) -> tuple:
    """A 3x3 matrix as a tuple of row tuples of floats (a frozen dataclass's field)."""
    return tuple(tuple(float(x) for x in row) for row in m)


def check_matrix(m, where: str) -> np.ndarray:
    """A 3x3 finite matrix within MAX_CORRECTION of the identity, else a one-line InputError."""
    try:
        a = np.asarray(m, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{where}: must be 3 rows of 3 numbers") from None
    if a.shape != (3, 3):
        raise InputError(f"{where}: must be 3 rows of 3 numbers, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InputError(f"{where}: has a value that is not finite")
    off = float(np.abs(a - np.eye(3)).max())
    if off > MAX_CORRECTION:
        raise InputError(f"{where}: an entry differs from the identity by {off:.3g} (at most {MAX_CORRECTION}: a "
                         f"correction of scales and axis couplings, not of channel order, signs or units)")
    return a


def profile_params() -> dict:
    """The batch smoother's parameters that fit a recording's gyro matrix (the committed profile's)."""
    from orientrack import estimators
    return estimators.load_config(str(PROFILE))["estimators"]["smoother"]


def fit_recording(imu: ImuSeq) -> np.ndarray:
    """One recording's fitted correction S (3x3, corrected = S @ measured), from the recording alone."""
    from orientrack import estimators
    return np.asarray(estimators.make("smoother", profile_params()).run(imu).info["gyr_scale_fit"], dtype=float)


def entries(m) -> np.ndarray:
    """S - I as the six entries xx, yy, zz, xy, xz, yz (S symmetric; velocity.SYM_ENTRIES' order)."""
    from orientrack.estimators.velocity import SYM_ENTRIES
    a = np.asarray(m, dtype=float) - np.eye(3)
    return np.array([a[i, j] for i, j in SYM_ENTRIES])


def combine(fits: dict, source: dict | None = None) -> SiGyroCalibration:
    """The IMU's correction from its recordings' fits {name: S}: their mean, each recording weighted alike (a
    recording whose rotation tells little has a fit near the identity, its prior's, and pulls the mean towards it),
    with the spread of the recordings' entries (in %) in the source."""
    from orientrack.estimators.velocity import SYM_ENTRIES
    if not fits:
        raise InputError("gyro calibration: no recordings to combine")
    mats = np.array([np.asarray(m, dtype=float) for m in fits.values()])
    spread = 100.0 * np.array([entries(m) for m in mats]).std(axis=0)
    names = ["xyz"[i] + "xyz"[j] for i, j in SYM_ENTRIES]
    src = {**(source or {}), "recordings": ", ".join(map(str, fits)), "n_recordings": len(fits),
           "entry_spread_pct": ", ".join(f"{n} {v:.2f}" for n, v in zip(names, spread))}
    return SiGyroCalibration(gyr_matrix=_matrix_tuple(mats.mean(axis=0)), source=src)


def correction_pct(m) -> list[float]:
    """S - I as the six entries xx, yy, zz, xy, xz, yz in percent (S symmetric)."""
    return (100.0 * entries(m)).tolist()


def read_si(path) -> ImuSeq:
    """An SI recording as the estimators see it (gaps bridged, rest found): a BROAD trial .mat or an SI CSV."""
    from orientrack.data.io import mat_kind, read_broad, read_imu_csv
    from . import pipeline
    p = Path(path)
    if p.suffix == ".mat":
        if mat_kind(p) != "broad":
            raise InputError(f"{p}: raw counts, not an SI recording (a raw rig's gyro is calibrated against Vicon "
                             f"by calibrate fit)")
        return pipeline.repair_si(read_broad(p).imu)
    if p.suffix == ".csv":
        return pipeline.repair_si(read_imu_csv(p))
    raise InputError(f"{p}: an SI recording is a BROAD trial .mat or an SI .csv")


def fit_file(path) -> list:
    """fit_recording of the SI recording at path, as nested lists (a picklable job for a process pool)."""
    return fit_recording(read_si(path)).tolist()


def turned_rad(imu: ImuSeq) -> float:
    """How far a recording turns: the integral of |omega - rest bias| over it (rad), the bias from its first
    samples' mean (what tells a fit anything: a recording that hardly turns has a fit near the identity)."""
    return float(np.sum(_turned_steps(imu, max(2, min(len(imu) // 10, int(imu.rate_hz))))))


def _turned_steps(imu: ImuSeq, n_bias: int) -> np.ndarray:
    """|omega - bias| dt over each step (rad), the bias the mean of the first n_bias samples."""
    w = imu.gyr_rad_s[1:] - imu.gyr_rad_s[:n_bias].mean(axis=0)
    return np.linalg.norm(w, axis=1) * np.diff(imu.t_s)
