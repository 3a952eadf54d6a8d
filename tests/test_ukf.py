"""Kraft's UKF and the bias UKF as executable specs on simulated truth."""
import dataclasses

import numpy as np
import pytest

from orientrack import estimators
from conftest import SHORT, imu_from_truth, max_err_deg
from orientrack.data import quat
from orientrack.benchmarks import sim
from orientrack.data.model import ImuSeq
from orientrack.estimators import unscented as U


def _aligned_truth(track, truth):
    """Truth rotated by the constant initial yaw the estimator cannot know."""
    e0 = quat.mul(track.quat_wxyz[0], quat.conj(truth.quat_wxyz[0]))
    theta, _ = quat.twist_swing_z(e0)
    return quat.mul(quat.yaw_quat(np.full(len(truth.t_s), theta)), truth.quat_wxyz)


@pytest.fixture(scope="module")
def exact_truth():
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=0.0)
    return sim.simulate(spec, seed=11)[4]


@pytest.mark.parametrize("name", ["ukf", "ukf_bias"])
def test_noiseless_follows_truth(name, exact_truth):
    tr = estimators.make(name).run(imu_from_truth(exact_truth))
    assert max_err_deg(tr.quat_wxyz, _aligned_truth(tr, exact_truth)) < 0.1


def _noisy_si(seed=5):
    """SI samples with known white noise and bias walk, exact calibration, no linear acceleration."""
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=0.0, duration_s=30.0)
    truth = sim.simulate(spec, seed=seed)[4]
    rng = np.random.default_rng(seed)
    n = len(truth.t_s)
    sg, sa, rw = 0.01, 0.05, 0.002  # rad/s per sample, m/s^2 per sample, rad/s/sqrt(s)
    bias = np.cumsum(rng.normal(size=(n, 3)) * rw * np.sqrt(np.r_[0, np.diff(truth.t_s)])[:, None], axis=0)
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + bias + rng.normal(size=(n, 3)) * sg,
                 acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * sa)
    return imu, truth, dict(sg=sg, sa=sa, rw=rw)


def test_bias_ukf_nees_is_consistent():
    imu, truth, nz = _noisy_si()
    rate = imu.rate_hz
    p = {"gyr_noise_scale": 1.0, "bias_rw_rad_s2_sqrt_hz": nz["rw"], "acc_noise_m_s2": nz["sa"] * np.sqrt(100 / rate),
         "init_bias_std_rad_s": 0.01,
         # the filter's own model: the heading cap and the low-pass each depart from it
         "heading_std_cap_rad": None, "tau_acc_s": None}
    tr = estimators.make("ukf_bias", p).run(imu)
    gt = _aligned_truth(tr, truth)
    e = quat.log(quat.mul(tr.quat_wxyz, quat.conj(gt)))  # world-frame error rotation vector
    m = truth.t_s > truth.t_s[0] + 2.0
    nees = np.einsum("ni,nij,nj->n", e[m], np.linalg.inv(tr.cov_rad2[m]), e[m])
    # 3 degrees of freedom: the mean NEES of a consistent filter is about 3; we accept [1.5, 6]
    assert 1.5 < nees.mean() < 6.0, nees.mean()


def test_accelerometer_weight_to_zero_is_gyro_integration(exact_truth):
    imu = imu_from_truth(exact_truth)
    g = estimators.make("gyro").run(imu).quat_wxyz
    # with a tight initial covariance the sigma points stay close and the UT mean is the propagated mean
    ub = estimators.make("ukf_bias", {"acc_noise_m_s2": 1e9, "bias_rw_rad_s2_sqrt_hz": 1e-12,
                                      "init_bias_std_rad_s": 1e-9, "init_att_std_rad": 1e-6}).run(imu).quat_wxyz
    assert max_err_deg(ub, g) < 1e-4
    uk = estimators.make("ukf", {"acc_noise_m_s2": 1e9, "init_att_std_rad": 1e-6}).run(imu).quat_wxyz
    assert max_err_deg(uk, g) < 1e-4


def test_omega_state_equals_a_linear_kalman_filter(monkeypatch):
    """With the accelerometer off, Kraft's omega sub-state is a linear random walk observed by the gyro (a slow walk
    and a wide start, so that the gain is far from 1 and the filter's own dynamics show)."""
    from orientrack.estimators import ukf as ukf_module
    monkeypatch.setattr(ukf_module, "OMEGA_PROCESS_RAD_S2_SQRT_HZ", 2.0)
    monkeypatch.setattr(ukf_module, "INIT_RATE_STD_RAD_S", 0.3)
    rng = np.random.default_rng(0)
    n = 400
    t = np.cumsum(rng.uniform(0.008, 0.012, n))
    z = np.column_stack([np.sin(t), 0.3 * np.cos(2 * t), np.zeros(n)]) + rng.normal(scale=0.05, size=(n, 3))
    imu = ImuSeq(t_s=t, gyr_rad_s=z, acc_m_s2=np.tile([0, 0, 9.81], (n, 1)))
    p = estimators.make_params("ukf", {"acc_noise_m_s2": 1e9})
    est = estimators.estimator_class("ukf")(p)
    est.reset()
    r = 0.05 ** 2
    est.state["noise"][2] = r
    est._step(t, z, imu.acc_m_s2, np.ones(n, bool), np.ones(n, bool))
    w_ukf = est.rate_rad_s
    # scalar Kalman filter per axis
    x, P = np.zeros(3), np.full(3, 0.3 ** 2)
    out = np.empty((n, 3))
    for k in range(n):
        dt = 0.0 if k == 0 else t[k] - t[k - 1]
        P = P + 2.0 ** 2 * dt
        K = P / (P + r)
        x = x + K * (z[k] - x)
        P = (1 - K) * P
        out[k] = x
    assert np.allclose(w_ukf, out, atol=1e-6)


@pytest.mark.parametrize("scale,factor", [("n", 1.0), ("kraft", 2.0)])
def test_unscented_transform_reproduces_mean_and_covariance(scale, factor):
    rng = np.random.default_rng(1)
    A = rng.normal(size=(6, 6)) * 0.05
    P = A @ A.T + np.eye(6) * 1e-4
    q = quat.exp(np.array([0.3, -0.2, 1.1]))
    x = np.array([0.1, -0.2, 0.3])
    L = np.linalg.cholesky(P)
    Xq, Xx = np.empty((12, 4)), np.empty((12, 3))
    c = np.sqrt(6.0) if scale == "n" else np.sqrt(12.0)
    U.sigma_points(q, x, L, c, Xq, Xx)
    qbar, E = np.empty(4), np.empty((12, 3))
    U.quat_mean(Xq, q, False, 50, 1e-12, qbar, E)
    assert np.degrees(quat.angle(quat.mul(qbar, quat.conj(q)))) < 1e-8
    assert np.allclose(Xx.mean(axis=0), x)
    W = np.column_stack([E, Xx - Xx.mean(axis=0)])
    assert np.allclose(W.T @ W / 12, factor * P, atol=1e-12)


def test_eigen_mean_agrees_with_gradient_mean():
    rng = np.random.default_rng(2)
    Q = quat.normalize(quat.mul(quat.exp(rng.normal(scale=0.1, size=(12, 3))), np.array([0.9, 0.1, 0.3, 0.2])))
    a, b, E = np.empty(4), np.empty(4), np.empty((12, 3))
    U.quat_mean(Q, Q[0], False, 50, 1e-12, a, E)
    U.quat_mean(Q, Q[0], True, 50, 1e-12, b, E)
    assert np.degrees(quat.angle(quat.mul(a, quat.conj(b)))) < 0.05


def test_lost_positive_definiteness_names_the_sample():
    n = 50
    imu = ImuSeq(t_s=np.arange(n) * 0.01, gyr_rad_s=np.zeros((n, 3)), acc_m_s2=np.tile([0, 0, 9.81], (n, 1)))
    est = estimators.make("ukf_bias")
    est.initialise(imu)
    est.state["P"][:] = -1.0
    with pytest.raises(U.NumericalError, match="sample 1"):
        est._step(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2, np.ones(n, bool), np.ones(n, bool))


@pytest.mark.parametrize("rate", [50.0, 1000.0])
def test_same_defaults_work_at_other_rates(rate):
    spec = dataclasses.replace(SHORT, rate_hz=rate, duration_s=15.0, rest_windows=())
    truth = sim.simulate(dataclasses.replace(spec.clean(), lin_acc_m_s2=0.3), seed=4)[4]
    rng = np.random.default_rng(0)
    n = len(truth.t_s)
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + rng.normal(size=(n, 3)) * 0.0012 * np.sqrt(rate),
                 acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.004 * np.sqrt(rate))
    for name in ("ukf", "ukf_bias", "smoother", "smoother_fixed_lag"):
        tr = estimators.make(name).run(imu)
        gt = _aligned_truth(tr, truth)
        e = np.degrees(quat.angle(quat.mul(tr.quat_wxyz, quat.conj(gt))))
        assert np.sqrt(np.mean(e ** 2)) < 1.5, (name, rate, np.sqrt(np.mean(e ** 2)))


@pytest.mark.parametrize("n", range(1, 10))
def test_real_data_seed_ukfs_within_one_degree_of_offline_vqf(shared_root, n):
    """A per-dataset rule with the seed (datasheet) calibration: neither UKF is worse than offline VQF
    by more than 1 deg, in inclination or total."""
    if "vqf_offline" not in estimators.available():
        pytest.skip("vqf not installed")
    from orientrack.benchmarks.metrics import score
    from orientrack.calibration import model as cm, pipeline
    from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
    from orientrack.data.roots import DataRoot
    root = DataRoot(shared_root)
    imu = pipeline.calibrate_raw(read_imu_raw(root.imu_path(n)), cm.SEED)
    gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
    s = {e: score(estimators.make(e).run(imu), gt)[0] for e in ("ukf", "ukf_bias", "vqf_offline")}
    for e in ("ukf", "ukf_bias"):
        assert s[e].inclination_rmse_deg < s["vqf_offline"].inclination_rmse_deg + 1.0, (e, s[e], s["vqf_offline"])
        assert s[e].total_rmse_deg < s["vqf_offline"].total_rmse_deg + 1.0, (e, s[e], s["vqf_offline"])


def test_kernel_configuration_is_packed_by_name():
    """Each kernel slot is named once: packing with a slot missing or an unknown one is an error, and the vector
    follows the kernel's order."""
    from orientrack.estimators import ukf as U, ukf_bias as UB
    values = {k: i for i, k in enumerate(UB.BIAS_SLOTS)}
    assert list(U.pack(UB.BIAS_SLOTS, **values)) == list(range(len(UB.BIAS_SLOTS)))
    assert UB.BI_TAU_ACC == UB.BIAS_SLOTS.index("tau_acc") and U.KR_TAU_ACC == U.KRAFT_SLOTS.index("tau_acc")
    with pytest.raises(ValueError, match="missing"):
        U.pack(UB.BIAS_SLOTS, **{k: 0 for k in UB.BIAS_SLOTS[1:]})
    with pytest.raises(ValueError, match="unknown"):
        U.pack(U.KRAFT_SLOTS, **{k: 0 for k in U.KRAFT_SLOTS}, typo=1)


def test_spread_gate_on_a_still_constant_input_changes_nothing():
    """The spread gate scales R_acc by 1 + v / gate^2, v the specific force's mean squared deviation from its
    world-frame low-pass: a constant specific force with no rotation has v = 0, so the gate changes nothing (bit for
    bit), and the kernel's state keeps v at 0 (to rounding, as the filter's tilt settles)."""
    n = 400
    t = 1e9 + np.arange(n) / 100.0
    acc = np.tile([0.3, -0.2, 9.79], (n, 1))
    imu = ImuSeq(t_s=t, gyr_rad_s=np.zeros((n, 3)), acc_m_s2=acc, sample_timing="start")
    for name in ("ukf", "ukf_bias"):
        on = estimators.make(name, {"acc_spread_gate_m_s2": 2.0})
        a = on.run(imu)
        b = estimators.make(name, {"acc_spread_gate_m_s2": None}).run(imu)
        assert np.array_equal(a.quat_wxyz, b.quat_wxyz), name
        lp = on.state["tprev" if name == "ukf" else "tw"][-5:]
        assert lp[3] < 1e-12 and lp[4] == 0.0 and np.allclose(lp[:3], [0.0, 0.0, np.linalg.norm(acc[0])], atol=1e-6), \
            (name, lp)


@pytest.mark.parametrize("name", ["ukf", "ukf_bias"])
def test_spread_gate_keeps_linear_acceleration_out_of_the_tilt(name):
    """3 m/s^2 RMS of linear acceleration (hand-held) while turning: with the spread gate the low-passed direction
    is trusted less while the specific force changes, and the tilt error is smaller than without it (same
    accelerometer noise; measured: ukf 1.30 against 2.22 deg, ukf_bias 3.19 against 4.85)."""
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=3.0, duration_s=30.0)
    truth = sim.simulate(spec, seed=4)[4]
    rng = np.random.default_rng(2)
    n = len(truth.t_s)
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + rng.normal(size=(n, 3)) * 0.003,
                 acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.05)
    err = {}
    for gate in (2.0, None):
        tr = estimators.make(name, {"acc_spread_gate_m_s2": gate}).run(imu)
        _, incl = quat.twist_swing_z(quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz)))
        err[gate] = float(np.degrees(np.sqrt(np.mean(incl[tr.t_s > tr.t_s[0] + 2.0] ** 2))))
    assert err[2.0] < 0.8 * err[None], err


def test_relevel_turns_the_specific_force_up_about_a_horizontal_axis():
    """kernels.relevel: afterwards the specific force points to world up, and the correction is a rotation about a
    world-horizontal axis (the heading is kept); straight down, half a turn; a zero force, nothing."""
    from orientrack.estimators import kernels as K
    rng = np.random.default_rng(3)
    for _ in range(50):
        q = quat.normalize(rng.normal(size=4))
        acc = rng.normal(size=3) * 5.0
        r = q.copy()
        K.relevel(r, acc)
        up = quat.rotate(r, acc)
        assert np.allclose(up / np.linalg.norm(up), [0.0, 0.0, 1.0], atol=1e-12)
        d = quat.mul(r, quat.conj(q))  # world-frame correction
        assert abs(d[3]) < 1e-12
    q = np.array([1.0, 0.0, 0.0, 0.0])
    r = q.copy()
    K.relevel(r, np.array([0.0, 0.0, -9.8]))
    assert np.allclose(quat.rotate(r, np.array([0.0, 0.0, -9.8])), [0.0, 0.0, 9.8], atol=1e-12)
    r = q.copy()
    K.relevel(r, np.zeros(3))
    assert np.array_equal(r, q)
