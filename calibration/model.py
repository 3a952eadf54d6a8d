"""Rig calibration model: raw ADC counts -> SI units in the body frame.

For each sensor s in (acc, gyr) and body axis i in (x, y, z):

    u_i = sign_i * (raw[row_i] - offset_i) / sensitivity_i          (g for acc, rad/s for gyr)
    value = M @ u                                                   (M: misalignment, identity by default)

acc_m_s2 = G * value_acc (specific force, +g on the upward axis at rest), gyr_rad_s = value_gyr.
An offset given as None is taken from the rest window at the start of the recording (the seed procedure).
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from orientrack.data.model import G, ImuSeq, InputError, RawImu

ADC_MAX = 1023
VREF_V = 3.3
COUNTS_PER_V = ADC_MAX / VREF_V

# ESE650 rig, established against Vicon (tests/test_channel_map.py): raw rows 0..5 are
# acc x, acc y, acc z, gyr z, gyr x, gyr y; acc x and acc y are inverted.
ESE650_ACC_ROWS = (0, 1, 2)
ESE650_ACC_SIGNS = (-1.0, -1.0, 1.0)
ESE650_GYR_ROWS = (4, 5, 3)
ESE650_GYR_SIGNS = (1.0, 1.0, 1.0)

# Datasheets: ADXL335 300 mV/g (typ. at 3 V); LPR530AL / LY530ALH 3.33 mV/(deg/s) on the 4x outputs.
DATASHEET_ACC_COUNTS_PER_G = 0.300 * COUNTS_PER_V
DATASHEET_GYR_COUNTS_PER_RAD_S = 3.33e-3 * COUNTS_PER_V * 180.0 / np.pi


def read_toml_text(path, what: str) -> str:
    """The text of a ``what`` file (e.g. "calibration"); a one-line InputError if it is missing or unreadable."""
    path = Path(path)
    try:
        return path.read_text()
    except FileNotFoundError:
        raise InputError(f"{path}: {what} file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: unreadable {what} file ({type(e).__name__})") from None


def parse_toml(text: str, where: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{where}: not valid TOML ({e})") from None


@dataclass(frozen=True)
class RigCalibration:
    name: str = "ese650-seed"
    acc_rows: tuple = ESE650_ACC_ROWS
    acc_signs: tuple = ESE650_ACC_SIGNS
    gyr_rows: tuple = ESE650_GYR_ROWS
    gyr_signs: tuple = ESE650_GYR_SIGNS
    acc_counts_per_g: tuple = (DATASHEET_ACC_COUNTS_PER_G,) * 3
    gyr_counts_per_rad_s: tuple = (DATASHEET_GYR_COUNTS_PER_RAD_S,) * 3
    acc_offset_counts: tuple | None = None
    gyr_offset_counts: tuple | None = None
    acc_misalignment: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    gyr_misalignment: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    gyr_bias_from_rest: bool = True
    rest_s: float = 2.0
    # relative gyro scale uncertainty every estimator must assume (0: none stated, each uses its own default);
    # a fitted rig states none, the datasheet seed states its tolerance (SEED below)
    gyr_scale_std: float = 0.0
    # relative accelerometer scale uncertainty (0: none stated); the seed states its datasheet tolerance
    acc_scale_std: float = 0.0
    # which interval a sample's rate covers (ImuSeq.sample_timing): the ESE650 rig's ADC samples hold over the step
    # after their stamp, "start"
    sample_timing: str = "start"
    source: dict = field(default_factory=dict, compare=False)

    def to_toml(self) -> str:
        def fmt(v):
            if isinstance(v, str):
                return '"' + v.replace('"', "'") + '"'
            if isinstance(v, bool):
                return "true" if v else "false"
            if isinstance(v, (tuple, list)):
                return "[" + ", ".join(fmt(x) for x in v) + "]"
            return repr(float(v)) if isinstance(v, float) else str(v)

        lines = []
        for k in self.__dataclass_fields__:
            if k == "source":
                continue
            v = getattr(self, k)
            if v is not None:
                lines.append(f"{k} = {fmt(v)}")
        lines.append("\n[source]")
        lines += [f"{k} = {fmt(str(v))}" for k, v in self.source.items()]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, path) -> "RigCalibration":
        return cls.from_toml_text(read_toml_text(path, "calibration"), str(path))

    @classmethod
    def from_toml_text(cls, text: str, where: str = "calibration") -> "RigCalibration":
        d = parse_toml(text, where)
        known = set(cls.__dataclass_fields__)
        for k in d:
            if k not in known:
                raise InputError(f"{where}: unknown calibration key '{k}'")
        kw = {k: (tuple(tuple(r) if isinstance(r, list) else r for r in v) if isinstance(v, list) else v)
              for k, v in d.items()}
        try:
            return cls(**kw)
        except TypeError as e:
            raise InputError(f"{where}: bad calibration ({e})") from None


def saturation_flags(raw: RawImu) -> np.ndarray:
    """(N,) True where any channel sits at the ADC limits."""
    return ((raw.vals <= 0) | (raw.vals >= ADC_MAX)).any(axis=0)


def initial_rest_samples(raw: RawImu, rest_s: float) -> np.ndarray:
    """(N,) True on the samples of the first rest_s seconds, where a raw recording is taken to be at rest (its
    offsets and gravity level are measured there; ``check_rest`` refuses a window that moved)."""
    m = raw.t_s <= raw.t_s[0] + rest_s
    if m.sum() < 10:
        raise InputError(f"{raw.name}: the first {rest_s} s hold {int(m.sum())} samples, too few for a rest window")
    return m


def check_rest(raw: RawImu, m: np.ndarray, calib: RigCalibration, max_gyr_std_counts: float = 2.5,
               max_gyr_span_rad_s: float = 0.1) -> None:
    """Fail clearly when the device moved inside the assumed rest window."""
    g = raw.vals[list(calib.gyr_rows)][:, m]
    std = g.std(axis=1)
    span = (g.max(axis=1) - g.min(axis=1)) / np.asarray(calib.gyr_counts_per_rad_s)
    if np.any(std > max_gyr_std_counts) or np.any(span > max_gyr_span_rad_s):
        i = int(np.argmax(std))
        raise InputError(
            f"{raw.name}: not at rest during the first {calib.rest_s} s (gyro {'xyz'[i]} std {std[i]:.1f} counts, "
            f"span up to {span.max():.3f} rad/s); give offsets in a rig calibration instead")


def apply(raw: RawImu, calib: RigCalibration = RigCalibration()) -> ImuSeq:
    """Raw counts -> ImuSeq (SI, body frame). Offsets left as None are taken from the rest window."""
    acc_c = raw.vals[list(calib.acc_rows)]
    gyr_c = raw.vals[list(calib.gyr_rows)]
    need_rest = calib.acc_offset_counts is None or (calib.gyr_offset_counts is None or calib.gyr_bias_from_rest)
    m = None
    if need_rest:
        m = initial_rest_samples(raw, calib.rest_s)
        check_rest(raw, m, calib)
    acc_s = np.asarray(calib.acc_signs)[:, None]
    gyr_s = np.asarray(calib.gyr_signs)[:, None]
    acc_k = np.asarray(calib.acc_counts_per_g)[:, None]
    gyr_k = np.asarray(calib.gyr_counts_per_rad_s)[:, None]
    if calib.acc_offset_counts is None:
        # seed: level at rest, so x, y read 0 g and z reads +1 g
        off = acc_c[:, m].mean(axis=1)
        off[2] -= acc_s[2, 0] * acc_k[2, 0]
    else:
        off = np.asarray(calib.acc_offset_counts, float)
    acc = np.asarray(calib.acc_misalignment) @ (acc_s * (acc_c - off[:, None]) / acc_k) * G
    if calib.gyr_offset_counts is None or calib.gyr_bias_from_rest:
        goff = gyr_c[:, m].mean(axis=1)
    else:
        goff = np.asarray(calib.gyr_offset_counts, float)
    gyr = np.asarray(calib.gyr_misalignment) @ (gyr_s * (gyr_c - goff[:, None]) / gyr_k)
    return ImuSeq(t_s=raw.t_s, gyr_rad_s=gyr.T, acc_m_s2=acc.T, name=raw.name, saturated=saturation_flags(raw),
                  gyr_scale_std=calib.gyr_scale_std, acc_scale_std=calib.acc_scale_std,
                  sample_timing=calib.sample_timing)


def raw_from_si(gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, calib: RigCalibration, acc_offset_counts,
                gyr_offset_counts) -> np.ndarray:
    """Inverse of apply (without quantisation): SI body-frame samples (N, 3) -> raw counts (6, N) float."""
    vals = np.zeros((6, len(gyr_rad_s)))
    u_acc = np.linalg.solve(np.asarray(calib.acc_misalignment), (acc_m_s2 / G).T)
    u_gyr = np.linalg.solve(np.asarray(calib.gyr_misalignment), gyr_rad_s.T)
    for i in range(3):
        vals[calib.acc_rows[i]] = acc_offset_counts[i] + calib.acc_signs[i] * calib.acc_counts_per_g[i] * u_acc[i]
        vals[calib.gyr_rows[i]] = gyr_offset_counts[i] + calib.gyr_signs[i] * calib.gyr_counts_per_rad_s[i] * u_gyr[i]
    return vals


# The datasheet sensitivities are only known to about 10 % (the fitted rig's gyro scales differ from them by
# +9 %, +5 % and -4 %, its accelerometer scales by +12 %): the seed states that, so the estimators widen their
# rotation uncertainty with the rate and the velocity model trusts the specific force less
SEED = RigCalibration(gyr_scale_std=0.1, acc_scale_std=0.1)

