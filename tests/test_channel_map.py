"""The ESE650 channel order and signs, established on the real recordings against Vicon."""
import numpy as np
import pytest

from orientrack.calibration import model as cm
from orientrack.calibration import pipeline
from orientrack.calibration.clock import vicon_rate_rad_s
from orientrack.data import quat
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot


def _pooled(shared_root, datasets=range(1, 10)):
    """Calibrated samples and Vicon's gravity direction / body rate at the IMU times, pooled over datasets."""
    root = DataRoot(shared_root)
    acc, up, gyr, rate = [], [], [], []
    for n in datasets:
        imu = pipeline.calibrate_raw(read_imu_raw(root.imu_path(n)), cm.SEED)
        gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
        tv, wv = vicon_rate_rad_s(gt, span=5)
        m = (imu.t_s > tv[0] + 1) & (imu.t_s < tv[-1] - 1)
        q = quat.slerp(gt.t_s, gt.quat_wxyz, imu.t_s[m])
        acc.append(imu.acc_m_s2[m] / 9.80665)
        up.append(quat.rotate(quat.conj(q), [0, 0, 1.0]))
        gyr.append(imu.gyr_rad_s[m])
        rate.append(np.column_stack([np.interp(imu.t_s[m], tv, wv[:, i]) for i in range(3)]))
    return np.vstack(acc), np.vstack(up), np.vstack(gyr), np.vstack(rate)


def _fit(y, x):
    """Least-squares y ~ A x + c; returns A (3x3)."""
    X = np.column_stack([x, np.ones(len(x))])
    return np.linalg.lstsq(X, y, rcond=None)[0][:3].T


def test_gravity_and_rate_agree_with_vicon(shared_root):
    acc, up, gyr, rate = _pooled(shared_root)
    A = _fit(acc, up)  # measured specific force (g) against R_wb^T e_z from Vicon
    B = _fit(gyr, rate)  # measured rate against Vicon's body rate
    for M, what in ((A, "accelerometer"), (B, "gyro")):
        assert np.all(np.diag(M) > 0.7), f"{what}: diagonal {np.diag(M).round(2)} (wrong sign or order?)"
        off = np.abs(M - np.diag(np.diag(M))).max()
        assert off < 0.25, f"{what}: off-diagonal coupling {off:.2f} (wrong channel order?)"
    # specific force points up at rest: the angle to Vicon's up vector is small when not rotating
    static = np.linalg.norm(gyr, axis=1) < 0.1
    cosang = np.sum(acc[static] * up[static], axis=1) / np.linalg.norm(acc[static], axis=1)
    assert np.degrees(np.median(np.arccos(np.clip(cosang, -1, 1)))) < 8.0


def test_any_other_mapping_fits_worse(shared_root):
    """Swapping two gyro rows or flipping an accelerometer sign breaks the agreement."""
    root = DataRoot(shared_root)
    raw = read_imu_raw(root.imu_path(1))
    gt, _ = vicon_track(read_vicon(root.vicon_path(1)))
    tv, wv = vicon_rate_rad_s(gt, span=5)

    def rate_fit(calib):
        imu = pipeline.calibrate_raw(raw, calib)
        mm = (imu.t_s > tv[0] + 1) & (imu.t_s < tv[-1] - 1)
        return np.mean([np.corrcoef(imu.gyr_rad_s[mm, i], np.interp(imu.t_s[mm], tv, wv[:, i]))[0, 1]
                        for i in range(3)])

    from dataclasses import replace
    good = rate_fit(cm.SEED)
    assert good > rate_fit(replace(cm.SEED, gyr_rows=(3, 4, 5))) + 0.3
    assert good > rate_fit(replace(cm.SEED, gyr_signs=(-1.0, 1.0, 1.0))) + 0.3


def test_rest_window_is_checked(shared_root):
    from orientrack.data.model import InputError, RawImu
    raw = read_imu_raw(DataRoot(shared_root).imu_path(1))
    moving = RawImu(t_s=raw.t_s, vals=raw.vals.copy(), name="moved")
    moving.vals[3, :100] += np.linspace(0, 40, 100)
    with pytest.raises(InputError, match="not at rest"):
        cm.apply(moving, cm.SEED)
