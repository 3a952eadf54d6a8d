"""Input checks of an SI recording's units: stamps in seconds, rates in rad/s, specific force in m/s^2 with gravity.
A recording in other units is an InputError that names the likely unit; a corrupt isolated sample is found to be
skipped; a gyro in deg/s that reads under +/-2000 deg/s is told by the accelerometer (``deg_s_note``)."""
from __future__ import annotations

import math

import numpy as np

from . import quat
from .model import G, UNKNOWN_GAP_S, InputError, runs


# bounds of a measurement, beyond the full-scale range of any MEMS IMU (gyros to +/-20,000 deg/s = 349 rad/s,
# accelerometers to +/-400 g = 3923 m/s^2): an isolated sample beyond them is corrupt, and is skipped as a NaN sample
# is; more than MAX_CORRUPT_RUN in a row are a recording in other units (deg/s, mg), an error
GYR_LIMIT_RAD_S = 400.0
ACC_LIMIT_M_S2 = 4000.0
MAX_CORRUPT_RUN = 2
BEYOND_LIMITS = f"beyond {GYR_LIMIT_RAD_S:.0f} rad/s or {ACC_LIMIT_M_S2:.0f} m/s^2"
# most MEMS gyros read at most +/-2000 deg/s: a recording whose rates pass this most of the time (its 99th percentile)
# is noted as perhaps in deg/s (slower deg/s recordings are told from rad/s by the accelerometer: deg_s_note)
GYR_NOTE_RAD_S = math.radians(2000.0)
# a recording whose median step is longer than this would carry no rate at all (UNKNOWN_GAP_S): an IMU samples many
# times a second, so its stamps are not seconds
MAX_MEDIAN_STEP_S = UNKNOWN_GAP_S


def beyond_limits(gyr_rad_s, acc_m_s2) -> np.ndarray:
    """(N,) True where a sample (rows of (N, 3) arrays) has a rate beyond GYR_LIMIT_RAD_S or a specific force beyond
    ACC_LIMIT_M_S2 on any axis (NaN is not beyond)."""
    with np.errstate(invalid="ignore"):
        return (np.abs(gyr_rad_s) > GYR_LIMIT_RAD_S).any(axis=1) | (np.abs(acc_m_s2) > ACC_LIMIT_M_S2).any(axis=1)


def units_error(where: str, gyr_rad_s, acc_m_s2) -> InputError:
    """The error for samples beyond the limits in a row: which quantity, how large, and the likely unit."""
    g, a = float(np.nanmax(np.abs(gyr_rad_s))), float(np.nanmax(np.abs(acc_m_s2)))
    if g > GYR_LIMIT_RAD_S:
        return InputError(f"{where}: rates up to {g:.4g}, beyond any gyro's range in rad/s ({GYR_LIMIT_RAD_S:.0f}): "
                          f"the gyro columns must be rad/s (deg/s values look like this: --gyr-unit deg/s)")
    return InputError(f"{where}: specific force up to {a:.4g}, beyond any accelerometer's range in m/s^2 "
                      f"({ACC_LIMIT_M_S2:.0f}): the acc columns must be m/s^2 (mg values look like this)")


def corrupt_samples(gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, where: str, first_row: int = 0) -> np.ndarray:
    """(N,) True at the samples beyond the limits (beyond_limits), each to be skipped; an InputError (units_error)
    where more than MAX_CORRUPT_RUN follow one another (sample i is row first_row + i of where)."""
    beyond = beyond_limits(gyr_rad_s, acc_m_s2)
    starts, ends = runs(beyond)
    long = np.flatnonzero(ends - starts > MAX_CORRUPT_RUN)
    if long.size:
        i, j = starts[long[0]], ends[long[0]]
        raise units_error(f"{where}: rows {first_row + i}-{first_row + j - 1}", gyr_rad_s[i:j], acc_m_s2[i:j])
    return beyond


def check_si_units(t_s: np.ndarray, acc_m_s2: np.ndarray, where: str, gyr_rad_s: np.ndarray | None = None) -> None:
    """An InputError if an SI recording's stamps are not seconds (median step over MAX_MEDIAN_STEP_S: stamps in ms
    or us) or its specific force is not m/s^2 with gravity in it (median magnitude outside G/2..2G: in g, in mg, or
    a linear acceleration with gravity removed; the gyro columns' median magnitude inside it: the two swapped)."""
    step = float(np.median(np.diff(t_s)))
    if step > MAX_MEDIAN_STEP_S:
        raise InputError(f"{where}: median time step {step:.4g} s ({1 / step:.3g} Hz): t_s must be seconds (stamps in "
                         f"milliseconds or microseconds look like this: --time-unit ms, us or ns)")
    f = float(np.median(np.linalg.norm(acc_m_s2, axis=1)))
    if not G / 2 <= f <= 2 * G:
        w = None if gyr_rad_s is None else float(np.median(np.linalg.norm(gyr_rad_s, axis=1)))
        swapped = "" if w is None or not 0.9 * G <= w <= 1.1 * G else (
            f"; the gyro columns' median magnitude is {w:.2f}, gravity's: are they swapped with the acc columns?")
        raise InputError(f"{where}: median specific force {f:.2f} m/s^2, where gravity alone is {G:.2f}: the acc "
                         f"columns must be m/s^2 with gravity in them (in g: --acc-unit g){swapped}")


UNIT_WINDOW_S = 0.5  # the gyro's unit is told from the tilt changes over windows this long ...
UNIT_AVG_S = 0.1  # ... between quasi-static ends: the specific force averaged over this long within
UNIT_STILL_G_FRAC = 0.05  # this fraction of g, its spread under
UNIT_STILL_STD_M_S2 = 0.5
UNIT_MOVED_DEG = 2.0  # windows in which the tilt changes by more than this
UNIT_MIN_WINDOWS = 5
UNIT_MAX_WINDOWS = 2000
UNIT_RATIO = 0.25  # read as deg/s the rates miss by at most this fraction of their miss as rad/s (the ESE650, BROAD
# and simulated recordings: at least 0.71 in rad/s, and 0.12 with a wrong channel map or sign)
UNIT_EXPLAINED = 0.7  # ... and by at most this fraction of the tilt change: rates 57 times too large explain the
# rest of it, where rates that are not explain 1/57 of it at most (the same recordings in rad/s and with any wrong
# channel map or sign: 0.92 at least)


def _angle_deg(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angles (deg) between the unit vectors u and v (M, 3)."""
    return np.degrees(np.arccos(np.clip((u * v).sum(axis=1), -1.0, 1.0)))


def _window_rotations(t_s: np.ndarray, gyr_rad_s: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(M, 4) w, x, y, z: the body at sample a[m] from the body at b[m], each sample's rate held over the step after
    it."""
    dt = np.r_[np.diff(t_s), 0.0]
    k = a[:, None] + np.arange(int((b - a).max()))[None, :]
    use = k < b[:, None]
    k = np.minimum(k, len(t_s) - 1)
    q = quat.exp((gyr_rad_s[k] * (dt[k] * use)[..., None]).reshape(-1, 3)).reshape(len(a), -1, 4)
    while q.shape[1] > 1:  # pairwise products, in order
        if q.shape[1] % 2:
            q = np.concatenate([q, np.broadcast_to([1.0, 0.0, 0.0, 0.0], (len(a), 1, 4))], axis=1)
        q = quat.mul(q[:, 0::2].reshape(-1, 4), q[:, 1::2].reshape(-1, 4)).reshape(len(a), -1, 4)
    return q[:, 0]


def gyro_unit_misses(t_s: np.ndarray, gyr: np.ndarray, acc_m_s2: np.ndarray) -> dict | None:
    """How well the rates gyr (N, 3) carry the gravity direction across UNIT_WINDOW_S windows between quasi-static
    ends in which the tilt changes, read as rad/s and as deg/s: the median angle (deg) between the direction at a
    window's start and the one at its end carried back by the gyro's rotation ("rad/s", "deg/s"), the median tilt
    change ("tilt": the miss of no rotation at all) and the number of windows ("windows"); None for a recording whose
    tilt changes too little to tell."""
    n = len(t_s)
    step = int(round(UNIT_WINDOW_S * (n - 1) / (t_s[-1] - t_s[0]))) if n > 1 and t_s[-1] > t_s[0] else 0
    w = max(1, int(round(UNIT_AVG_S / UNIT_WINDOW_S * step / 2)))
    if step < 2 or n < step + 2 * w + 2:
        return None
    c1 = np.vstack([np.zeros(3), np.cumsum(acc_m_s2, axis=0)])
    c2 = np.r_[0.0, np.cumsum((acc_m_s2 ** 2).sum(axis=1))]
    mid = np.arange(w, n - w)
    mean = (c1[mid + w + 1] - c1[mid - w]) / (2 * w + 1)
    var = (c2[mid + w + 1] - c2[mid - w]) / (2 * w + 1) - (mean ** 2).sum(axis=1)
    f = np.linalg.norm(mean, axis=1)
    still = np.zeros(n, bool)
    still[mid] = (np.abs(f - G) < UNIT_STILL_G_FRAC * G) & (var < UNIT_STILL_STD_M_S2 ** 2)
    g_dir = np.zeros((n, 3))
    g_dir[mid] = mean / np.maximum(f, 1e-12)[:, None]
    a = np.flatnonzero(still[:-step] & still[step:])[::max(1, step // 4)]
    tilt = _angle_deg(g_dir[a], g_dir[a + step])
    moved = np.flatnonzero(tilt > UNIT_MOVED_DEG)
    if len(moved) < UNIT_MIN_WINDOWS:
        return None
    moved = moved[np.linspace(0, len(moved) - 1, min(len(moved), UNIT_MAX_WINDOWS)).astype(int)]
    a, b = a[moved], a[moved] + step
    out = {unit: float(np.median(_angle_deg(quat.rotate(_window_rotations(t_s, gyr * scale, a, b), g_dir[b]),
                                            g_dir[a])))
           for unit, scale in (("rad/s", 1.0), ("deg/s", math.pi / 180.0))}
    return {**out, "tilt": float(np.median(tilt[moved])), "windows": len(a)}


def deg_s_note(t_s: np.ndarray, gyr: np.ndarray, acc_m_s2: np.ndarray) -> tuple[str, ...]:
    """A fault line if the rates gyr (N, 3), said to be rad/s, carry the gravity direction across the specific
    force's tilt changes far better read as deg/s (gyro_unit_misses: UNIT_RATIO, UNIT_EXPLAINED)."""
    m = gyro_unit_misses(t_s, gyr, acc_m_s2)
    if m is None or not (m["deg/s"] < UNIT_RATIO * m["rad/s"] and m["deg/s"] < UNIT_EXPLAINED * m["tilt"]):
        return ()
    return (f"gyro rates match the accelerometer's tilt changes (median {m['tilt']:.2f} deg over {m['windows']} "
            f"windows of {UNIT_WINDOW_S:g} s) as deg/s (median miss {m['deg/s']:.2f} deg), not as rad/s "
            f"({m['rad/s']:.2f} deg): are they deg/s? (say so with --gyr-unit deg/s)",)
