"""Clock offset between the IMU and Vicon from angular-rate magnitudes (cross-correlation)."""
from __future__ import annotations

import numpy as np

from orientrack.data import quat
from orientrack.data.model import ImuSeq, InputError, Track


def vicon_rate_rad_s(gt: Track, span: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Body angular rate (rad/s) between truth frames ``span`` apart, at the mid times."""
    q = gt.quat_wxyz
    rel = quat.mul(quat.conj(q[:-span]), q[span:])
    dt = gt.t_s[span:] - gt.t_s[:-span]
    return 0.5 * (gt.t_s[:-span] + gt.t_s[span:]), quat.log(rel) / dt[:, None]


def estimate_offset(imu: ImuSeq, gt: Track, max_lag_s: float = 0.5, grid_hz: float = 200.0,
                    where: str | None = None) -> float:
    """Offset (s) = truth clock minus IMU clock, maximising the correlation of |omega| from both. With ``where``
    (the truth's name for a message) an offset that cannot be told is an InputError, else it is 0: less than 5 s
    of overlap, or the best lag at the edge of +/- max_lag_s."""
    tv, wv = vicon_rate_rad_s(gt, span=3)
    keep = gt.t_s[3:] - gt.t_s[:-3] < 0.1  # no rates across dropouts
    tv, mv = tv[keep], np.linalg.norm(wv[keep], axis=1)
    mi = np.linalg.norm(imu.gyr_rad_s, axis=1)
    # each sample's rate belongs to the middle of the step it covers: [t_k, t_k+1] (start) or [t_k-1, t_k] (end)
    dt = np.diff(imu.t_s)
    if imu.sample_timing == "end":
        t_imu = imu.t_s - 0.5 * np.r_[dt[0], dt]
    else:
        t_imu = imu.t_s + 0.5 * np.r_[dt, dt[-1]]
    lo, hi = max(imu.t_s[0], tv[0] - max_lag_s) + max_lag_s, min(imu.t_s[-1], tv[-1] + max_lag_s) - max_lag_s
    if hi - lo < 5.0:
        if where:
            raise InputError(f"{where}: the truth and its recording overlap for {max(hi - lo, 0.0):.1f} s beyond the "
                             f"+/- {max_lag_s:g} s search: too little to estimate the truth's clock offset (5 s "
                             f"needed)")
        return 0.0
    g = np.arange(lo, hi, 1.0 / grid_hz)
    a = np.interp(g, t_imu, mi)
    a = a - a.mean()
    lags = np.arange(-int(max_lag_s * grid_hz), int(max_lag_s * grid_hz) + 1)
    c = np.empty(lags.size)
    for i, L in enumerate(lags):
        b = np.interp(g + L / grid_hz, tv, mv)
        b = b - b.mean()
        c[i] = np.dot(a, b) / (np.linalg.norm(a) * np.linalg.norm(b) + 1e-12)
    k = int(np.argmax(c))
    if where and k in (0, len(c) - 1):
        raise InputError(f"{where}: the truth's clock offset is at the edge of the search (+/- {max_lag_s:g} s): "
                         f"widen it (bench.truth_max_offset_s) or give the truth in the recording's clock")
    frac = 0.0
    if 0 < k < len(c) - 1:
        den = c[k - 1] - 2 * c[k] + c[k + 1]
        frac = 0.5 * (c[k - 1] - c[k + 1]) / den if den < 0 else 0.0
    return float((lags[k] + frac) / grid_hz)
