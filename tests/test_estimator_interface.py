"""The estimator interface: batch equals streaming, state save/restore, registry and params."""
import numpy as np
import pytest

import estimators
from data.io import DataRoot, read_imu_raw
from data.model import InputError
from calibration import model as cm, pipeline

STREAMING = ["gyro", "ukf", "ukf_bias", "smoother_fixed_lag", "vqf", "fusion"]


@pytest.fixture(scope="module")
def imu(sim_root):
    return pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)


@pytest.mark.parametrize("name", STREAMING)
def test_streaming_equals_batch(name, imu):
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    est = estimators.make(name)
    batch = est.run(imu)
    s = estimators.make(name)
    if name == "vqf":  # VQF needs its sample period up front: take it from the batch run
        s.reset()
        s.state.update(ts=batch.info["sample_period_s"], filter=s._make(batch.info["sample_period_s"]))
    else:
        s.initialise(imu)  # the initialisation run() does, then the streaming loop
    q = np.array([s.update(t, g, a) for t, g, a in zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2)])
    assert np.allclose(np.abs(np.sum(q * batch.quat_wxyz, axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", ["gyro", "ukf", "ukf_bias", "smoother_fixed_lag"])
def test_state_save_restore_mid_sequence(name, imu):
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    full = estimators.make(name).run(imu).quat_wxyz
    half = len(imu) // 2
    a = estimators.make(name)
    a.initialise(imu)
    for k in range(half):
        a.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k])
    saved = a.get_state()
    b = estimators.make(name)
    b.set_state(saved)
    rest = np.array([b.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k]) for k in range(half, len(imu))])
    assert np.allclose(np.abs(np.sum(rest * full[half:], axis=1)), 1.0, atol=1e-12)


def test_registry_errors():
    with pytest.raises(InputError, match="unknown estimator 'nope'"):
        estimators.make("nope")
    with pytest.raises(InputError, match="unknown parameter 'bogus'"):
        estimators.make("gyro", {"bogus": 1})
    with pytest.raises(InputError, match="must be float"):
        estimators.make("gyro", {"init_s": "abc"})


def test_params_are_frozen():
    p = estimators.make_params("gyro")
    with pytest.raises(Exception):
        p.init_s = 3.0
