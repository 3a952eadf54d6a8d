"""Each convention of docs/conventions.md, as an executable check."""
import numpy as np

from orientrack.data import quat
from orientrack.data.model import ImuSeq
from orientrack.estimators.gyro import GyroIntegrator
from conftest import imu_from_truth


def test_quaternion_order_and_rotation():
    q = quat.exp(np.array([0, 0, np.pi / 2]))  # +90 deg about z, (w, x, y, z)
    assert np.allclose(q, [np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    assert np.allclose(quat.rotate(q, [1.0, 0, 0]), [0, 1.0, 0])  # active: x -> y


def test_R_wb_maps_body_to_world():
    rng = np.random.default_rng(0)
    q = quat.normalize(rng.normal(size=(20, 4)))
    v_b = rng.normal(size=(20, 3))
    R_wb = quat.to_matrix(q)
    assert np.allclose(np.einsum("nij,nj->ni", R_wb, v_b), quat.rotate(q, v_b))
    assert np.allclose(np.abs(np.sum(quat.from_matrix(R_wb) * q, axis=1)), 1.0)


def test_hamilton_product_composes_rotations():
    a = quat.exp(np.array([0.3, -0.2, 0.5]))
    b = quat.exp(np.array([-0.1, 0.4, 0.2]))
    v = np.array([0.2, 0.7, -0.4])
    assert np.allclose(quat.rotate(quat.mul(a, b), v), quat.rotate(a, quat.rotate(b, v)))


def test_specific_force_points_up_at_rest(clean_sim):
    rest = clean_sim.t_s < clean_sim.t_s[0] + 2.0
    f_w = quat.rotate(clean_sim.quat_wxyz[rest], clean_sim.acc_m_s2[rest])
    assert np.allclose(f_w, [0, 0, 9.80665], atol=1e-9)


def test_tilt_from_acc_and_zero_yaw():
    q_true = quat.from_euler_zyx(np.array([0.3, -0.2, 0.0]))
    f_b = quat.rotate(quat.conj(q_true), [0, 0, 9.81])
    q = quat.tilt_from_acc(f_b)
    assert np.allclose(quat.rotate(q, f_b), [0, 0, 9.81])
    # same tilt as the truth (zero inclination error) and no twist about world z
    theta, incl = quat.twist_swing_z(quat.mul(q, quat.conj(q_true)))
    assert abs(incl) < 1e-9
    assert abs(quat.twist_swing_z(q)[0]) < 1e-12


def test_positive_body_z_rate_increases_yaw():
    n = 101
    t = np.linspace(0, 1, n)
    gyr = np.tile([0, 0, 0.5], (n, 1))
    acc = np.tile([0, 0, 9.81], (n, 1))
    tr = GyroIntegrator().run(ImuSeq(t, gyr, acc))
    assert np.isclose(quat.to_euler_zyx(tr.quat_wxyz[-1])[2], 0.5, atol=1e-9)


def _aligned_error_deg(q_est, q_true):
    """Angle (deg) of each estimate against the truth after aligning the first sample (the estimator's initial yaw
    and tilt are its own)."""
    align = quat.mul(q_true[0], quat.conj(q_est[0]))
    return np.degrees(quat.angle(quat.mul(quat.mul(align, q_est), quat.conj(q_true))))


def _gyro(imu, coning=True):
    est = GyroIntegrator(init_s=0.01)
    est.coning = coning
    return est.run(imu).quat_wxyz


def test_gyro_integration_follows_the_simulators_continuous_truth(clean_sim):
    """The simulator's rate samples are interval means of a continuous rate: the coning-corrected integration
    follows its truth to 1e-3 deg over 20 s, the zero-order hold alone drifts further."""
    imu = imu_from_truth(clean_sim)
    assert _aligned_error_deg(_gyro(imu), clean_sim.quat_wxyz).max() < 1e-3
    assert _aligned_error_deg(_gyro(imu, coning=False), clean_sim.quat_wxyz).max() > 3e-3


def _coning_motion(rate_hz: float, beta_rad: float = 0.2, f_hz: float = 4.0, duration_s: float = 10.0):
    """Classical coning: q(t) = (cos b/2, sin b/2 cos Wt, sin b/2 sin Wt, 0), the body z axis circling at half-angle
    b; rate samples the mean body rate over [t_k, t_k+1] (64-point midpoint rule), start-timed; (ImuSeq, q(t))."""
    om = 2 * np.pi * f_hz

    def q(t):
        return np.stack([np.full_like(t, np.cos(beta_rad / 2)), np.sin(beta_rad / 2) * np.cos(om * t),
                         np.sin(beta_rad / 2) * np.sin(om * t), 0 * t], axis=-1)

    def body_rate(t):  # omega = 2 q* dq/dt
        dq = np.stack([0 * t, -np.sin(beta_rad / 2) * om * np.sin(om * t),
                       np.sin(beta_rad / 2) * om * np.cos(om * t), 0 * t], axis=-1)
        return 2 * quat.mul(quat.conj(q(t)), dq)[:, 1:]

    t = np.arange(int(duration_s * rate_hz) + 1) / rate_hz
    mid = t[:-1, None] + (np.arange(64) + 0.5)[None, :] / 64 / rate_hz
    w = body_rate(mid.ravel()).reshape(len(t) - 1, 64, 3).mean(axis=1)
    w = np.vstack([w, w[-1:]])
    acc = quat.rotate(quat.conj(q(t)), np.array([0.0, 0.0, 9.81]))
    return ImuSeq(t_s=t, gyr_rad_s=w, acc_m_s2=acc, sample_timing="start"), q(t)


def test_coning_motion_integrates_to_third_order():
    """Coning at 4 Hz: the zero-order hold of each sample drifts by degrees and its error falls as the square of the
    step; with the coning term it falls at least as the cube (2.5x the rate: 15.6x less error)."""
    err = {}
    for rate in (40.0, 100.0):
        imu, q_true = _coning_motion(rate)
        err[rate] = (_aligned_error_deg(_gyro(imu), q_true)[-1], _aligned_error_deg(_gyro(imu, False), q_true)[-1])
    assert err[100.0][0] < 0.1 < 2.0 < err[100.0][1]
    assert err[40.0][0] / err[100.0][0] > 2.5 ** 3
    assert 2.5 ** 1.5 < err[40.0][1] / err[100.0][1] < 2.5 ** 2.5


def test_slerp_never_extrapolates():
    import pytest
    with pytest.raises(ValueError):
        quat.slerp(np.array([0.0, 1.0]), np.array([[1.0, 0, 0, 0]] * 2), np.array([1.5]))
