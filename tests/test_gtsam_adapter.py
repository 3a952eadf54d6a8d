"""Every adapter call against the installed gtsam: a changed signature or convention fails here, loudly."""
import numpy as np
import pytest

from orientrack.data import quat
from orientrack.estimators import gtsam_adapter as ga


def test_version_is_supported():
    major, minor = map(int, ga.version().split(".")[:2])
    assert (major, minor) in ga.SUPPORTED, f"gtsam {ga.version()} not in {ga.SUPPORTED}: check the adapter"


def test_rot3_round_trip_keeps_w_first():
    q = quat.exp(np.array([0.3, -0.5, 0.9]))
    assert np.allclose(ga.quat_of(ga.rot3(q)), q)
    R = ga.rot3(q).matrix()
    assert np.allclose(R, quat.to_matrix(q))


def test_preintegration_is_zero_order_hold_with_density_covariance():
    p = ga.ahrs_params(0.01)
    w = np.tile([0.0, 0.0, 1.0], (10, 1))
    pim = ga.preintegrate(p, np.zeros(3), w, np.full(10, 0.01))
    dq, dt, cov = ga.pim_delta(pim)
    assert dt == pytest.approx(0.1)
    assert np.allclose(dq, quat.exp(np.array([0, 0, 0.1])), atol=1e-12)
    assert np.allclose(np.diag(cov), 0.01 ** 2 * 0.1, rtol=1e-6)  # density * time, not per sample


def test_small_graph_solves_to_the_measurements():
    """A prior, an AHRS factor and a gravity-direction factor: the fixed-lag smoother's estimate reproduces the
    prior's orientation and the preintegrated rotation after it, with a positive-definite marginal."""
    g = ga.Graph()
    q0 = quat.exp(np.array([0.05, -0.02, 0.0]))
    g.prior_rot(0, q0, np.array([0.01, 0.01, 1.0]))
    g.prior_bias(0, np.zeros(3), 0.01)
    p = ga.ahrs_params(0.001)
    w = np.tile([0.2, 0.0, 0.5], (10, 1))
    pim = ga.preintegrate(p, np.zeros(3), w, np.full(10, 0.01))
    g.ahrs(0, 1, 0, pim)
    expect = quat.mul(q0, ga.pim_delta(pim)[0])
    g.insert_rot(0, quat.mul(q0, quat.exp(np.array([0.002, 0.0, -0.003]))))
    g.insert_rot(1, quat.mul(expect, quat.exp(np.array([0.0, 0.003, 0.002]))))
    g.insert_bias(0, np.zeros(3))
    up_b = quat.rotate(quat.conj(q0), [0, 0, 1.0])
    g.attitude(0, up_b, 0.01, "cauchy", 2.0)
    fl = ga.FixedLag(10.0)
    fl.update(g, dict([ga.FixedLag.stamp_rot(0, 0.0), ga.FixedLag.stamp_rot(1, 0.1), ga.FixedLag.stamp_bias(0, 0.0)]))
    assert np.degrees(quat.angle(quat.mul(fl.rot(0), quat.conj(q0)))) < 0.01
    assert np.degrees(quat.angle(quat.mul(fl.rot(1), quat.conj(expect)))) < 0.01
    assert fl.bias(0).shape == (3,)
    assert np.all(np.linalg.eigvalsh(fl.rot_cov(1)) > 0)


def test_attitude_factor_direction_convention():
    """AttitudeFactorRot3 with nRef = world z up is satisfied by R_wb^T e_z = measured specific-force direction."""
    import gtsam
    q = quat.exp(np.array([0.4, 0.1, -0.3]))
    f = gtsam.AttitudeFactorRot3(ga.rot_key(0), gtsam.Unit3(np.array([0, 0, 1.0])),
                                 gtsam.noiseModel.Isotropic.Sigma(2, 1.0),
                                 gtsam.Unit3(quat.rotate(quat.conj(q), [0, 0, 1.0])))
    assert np.allclose(f.evaluateError(ga.rot3(q)), 0, atol=1e-12)


def test_fixed_lag_smoother_api():
    fl = ga.FixedLag(1.0)
    g = ga.Graph()
    g.prior_rot(0, [1, 0, 0, 0], np.full(3, 0.1))
    g.prior_bias(0, np.zeros(3), 0.01)
    g.insert_rot(0, [1, 0, 0, 0])
    g.insert_bias(0, np.zeros(3))
    fl.update(g, dict([ga.FixedLag.stamp_rot(0, 0.0), ga.FixedLag.stamp_bias(0, 0.0)]))
    assert np.allclose(fl.rot(0), [1, 0, 0, 0]) and np.allclose(fl.bias(0), 0)


def test_fixed_lag_relinearisation_settings_reach_isam2():
    """The relinearisation threshold, skip and partial check are set on the ISAM2 parameters (not silently
    ignored), the estimator's included."""
    import re
    from orientrack import estimators
    text = str(ga.FixedLag(1.0, relin_threshold=2.5e-3, relin_skip=3).smoother.params())
    assert float(re.search(r"relinearizeThreshold:\s*([0-9.e-]+)", text).group(1)) == 2.5e-3
    assert int(re.search(r"relinearizeSkip:\s*([0-9]+)", text).group(1)) == 3
    assert re.search(r"factorization:\s*QR", text)
    assert re.search(r"enablePartialRelinearizationCheck:\s*0", text)
    assert re.search(r"findUnusedFactorSlots:\s*1", text)
    est = estimators.make("smoother_fixed_lag")
    est.reset()
    assert re.search(r"enablePartialRelinearizationCheck:\s*1", str(est._engine.fl.smoother.params()))


def test_fixed_lag_factor_slots_stay_bounded():
    """Marginalised factors free their slots in iSAM2: after 60 s (1200 keyframes) its factor list holds about
    one lag's factors (3 s), not every factor ever added."""
    from orientrack import estimators
    from orientrack.benchmarks import sim
    est = estimators.make("smoother_fixed_lag")
    est.run(sim.steady_si(60.0, 100.0))
    factors = est._engine.fl.smoother.getFactors()
    assert est._engine.nk > 1000 and factors.size() < 2 * factors.nrFactors() < 1000, (factors.size(), factors.nrFactors())


def test_imu_preintegration_is_exact_over_a_fast_turn():
    """0.4 s of coning at up to 16 rad/s (most of a turn): the preintegrated rotation is the product of the steps'
    exponentials and the velocity and position those of the specific force held over each step."""
    n, dt = 114, 1 / 286
    k = np.arange(n)[:, None]
    w = 14.0 * np.c_[0.3 + 0.3 * np.sin(7 * k / 286), 0.5 + 0.3 * np.cos(5 * k / 286), np.full((n, 1), 0.8)]
    acc = np.tile([0.0, 0.0, 9.81], (n, 1)) + np.random.default_rng(0).normal(size=(n, 3))
    pim = ga.preintegrate_imu(ga.imu_params(9.81, 0.01, 0.001), ga.imu_bias(np.zeros(3), np.zeros(3)), acc, w,
                              np.full(n, dt))
    R, v, p, sub = np.eye(3), np.zeros(3), np.zeros(3), 50
    for wk, ak in zip(w, acc):  # each step in sub pieces: the rotation exact, the specific force rotating with it
        dR = quat.to_matrix(quat.exp(wk * dt / sub))
        for _ in range(sub):
            h = dt / sub
            f = R @ ak
            p, v, R = p + v * h + 0.5 * f * h * h, v + f * h, R @ dR
    ref = np.eye(3)
    for wk in w:
        ref = ref @ quat.to_matrix(quat.exp(wk * dt))
    assert np.allclose(pim.deltaRij().matrix(), ref, atol=1e-9)
    assert np.allclose(pim.deltaVij(), v, atol=1e-3)
    assert np.allclose(pim.deltaPij(), p, atol=1e-4)


