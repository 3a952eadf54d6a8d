"""The GTSAM smoother: agreement with the UKF and truth, bias convergence, robustness to translation."""
import dataclasses

import numpy as np
import pytest

from orientrack import estimators
from orientrack.benchmarks.metrics import score
from conftest import SHORT, imu_from_truth, max_err_deg
from orientrack.data import quat
from orientrack.benchmarks import sim
from orientrack.data.model import ImuSeq, InputError, Track
from test_ukf import _aligned_truth


@pytest.fixture(scope="module")
def exact_truth():
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=0.0)
    return sim.simulate(spec, seed=11)[4]


def test_noiseless_ukf_and_smoother_agree_with_truth(exact_truth):
    imu = imu_from_truth(exact_truth)
    sm = estimators.make("smoother").run(imu)
    uk = estimators.make("ukf").run(imu)
    assert max_err_deg(sm.quat_wxyz, _aligned_truth(sm, exact_truth)) < 0.2
    assert max_err_deg(uk.quat_wxyz, _aligned_truth(uk, exact_truth)) < 0.2
    assert max_err_deg(sm.quat_wxyz, uk.quat_wxyz) < 0.2


def test_fixed_lag_is_causal(exact_truth):
    """Changing the future must not change any earlier filtered output of smoother_fixed_lag, nor any lagged
    row more than delay_s + 2 key_dt_s (+ one sample) before the change (the initial window aside)."""
    imu = imu_from_truth(exact_truth)
    a = estimators.make("smoother_fixed_lag", {"output": "filtered"}).run(imu)
    cut = len(imu) // 2
    acc = imu.acc_m_s2.copy()
    acc[cut:] += np.array([3.0, -2.0, 0.0])
    gyr = imu.gyr_rad_s.copy()
    gyr[cut:] += 0.3
    changed = ImuSeq(t_s=imu.t_s, gyr_rad_s=gyr, acc_m_s2=acc, sample_timing=imu.sample_timing)
    b = estimators.make("smoother_fixed_lag", {"output": "filtered"}).run(changed)
    assert np.array_equal(a.quat_wxyz[:cut], b.quat_wxyz[:cut])
    assert max_err_deg(a.quat_wxyz[cut + 1:], b.quat_wxyz[cut + 1:]) > 1.0  # and the change is seen after it
    p = estimators.make_params("smoother_fixed_lag")
    assert p.output == "lagged"  # the default
    la, lb = (estimators.make("smoother_fixed_lag").run(x) for x in (imu, changed))
    early = imu.t_s < imu.t_s[cut] - p.delay_s - 2 * p.key_dt_s - 0.011
    assert np.array_equal(la.quat_wxyz[early], lb.quat_wxyz[early])
    assert not np.array_equal(la.quat_wxyz[:cut], lb.quat_wxyz[:cut])  # rows within the delay see the change


def test_fixed_lag_lagged_output_approaches_the_batch_smoother(exact_truth):
    """With the whole lag as latency the fixed-lag estimate is close to the batch one on clean data; the
    filtered output is the noisier of the two but still follows truth."""
    imu = imu_from_truth(exact_truth)
    batch = estimators.make("smoother").run(imu)
    lagged = estimators.make("smoother_fixed_lag", {"output": "lagged", "delay_s": None}).run(imu)  # delay lag_s
    filtered = estimators.make("smoother_fixed_lag", {"output": "filtered"}).run(imu)
    assert max_err_deg(lagged.quat_wxyz, batch.quat_wxyz) < 0.2
    assert max_err_deg(filtered.quat_wxyz, _aligned_truth(filtered, exact_truth)) < 0.5
    with pytest.raises(InputError, match="delay_s"):
        estimators.make("smoother_fixed_lag", {"output": "lagged", "delay_s": 5.0}).run(imu)


@pytest.mark.parametrize("name", ["smoother", "smoother_fixed_lag"])
def test_bias_prior_is_the_rest_window_standard_error(name):
    """Starting at rest, the gyro-bias prior is the standard error of the window's mean rate (sigma / sqrt(N)
    for white noise of sigma per sample); starting in motion it is the a-priori BIAS_PRIOR_STD_RAD_S."""
    from orientrack.estimators.graph import BIAS_PRIOR_STD_RAD_S
    spec = dataclasses.replace(SHORT.clean(), duration_s=8.0)
    truth = sim.simulate(spec, seed=3)[4]
    n, sigma = len(truth.t_s), 0.02
    gyr = truth.gyr_rad_s + np.random.default_rng(2).normal(size=(n, 3)) * sigma
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=gyr, acc_m_s2=truth.acc_m_s2)
    est = estimators.make(name)
    n_win = int((imu.t_s <= imu.t_s[0] + est.params.init_s).sum())
    info = est.run(imu).info
    assert info["init_at_rest"] and info["bias_prior_std_rad_s"] == pytest.approx(sigma / np.sqrt(n_win), rel=0.15)
    moving = imu.select(imu.t_s > imu.t_s[0] + spec.rest_start_s + 0.5)
    info = estimators.make(name).run(moving).info
    assert not info["init_at_rest"] and info["bias_prior_std_rad_s"] == BIAS_PRIOR_STD_RAD_S


def test_smoother_bias_converges_to_the_true_bias():
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=0.2, duration_s=40.0)
    truth = sim.simulate(spec, seed=2)[4]
    n = len(truth.t_s)
    t_rel = truth.t_s - truth.t_s[0]
    b_true = np.outer(np.clip((t_rel - 4.0) / 10.0, 0, 1), np.radians([0.8, -0.6, 0.5]))  # ramps in after rest
    rng = np.random.default_rng(0)
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + b_true + rng.normal(size=(n, 3)) * 0.01,
                 acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.05)
    # the simulated gyro has exact scales; a bias ramping 14 mrad/s in 10 s needs a random walk that admits it
    # (the ESE650 default, 0.0004, allows 1.3 mrad/s in 10 s: late error 0.46 / 0.32 / 0.30 deg/s there)
    sm = estimators.make("smoother", {"gyr_scale_std": 0.0, "bias_rw_rad_s2_sqrt_hz": 0.0016}).run(imu)
    late = t_rel > 20.0
    err = np.degrees(np.abs(sm.bias_rad_s[late] - b_true[late])).mean(axis=0)
    assert np.all(err < 0.15), err
    g = estimators.make("gyro").run(imu)
    gt = Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz)
    assert score(sm, gt)[0].total_rmse_deg < 0.3 * score(g, gt)[0].total_rmse_deg


def _noisy(truth, gyr_bias=None, seed=0, gyr_density=0.001, acc_density=0.005):
    """SI samples from simulated truth with white noise of the given densities (per sqrt(Hz)) and an optional
    (N, 3) gyro bias."""
    rng = np.random.default_rng(seed)
    n = len(truth.t_s)
    rate = (n - 1) / (truth.t_s[-1] - truth.t_s[0])
    b = 0.0 if gyr_bias is None else gyr_bias
    return ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + b + rng.normal(size=(n, 3)) * gyr_density * np.sqrt(rate),
                  acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * acc_density * np.sqrt(rate))


@pytest.mark.parametrize("rate", [50.0, 1000.0])
def test_still_window_mask_finds_the_still_windows_and_nothing_in_motion(rate):
    """Rate independent (block means): the simulated rest windows are found at 50 and 1000 Hz, no sample turning
    faster than 0.05 rad/s is called still, and a frozen-gyro stretch is never still."""
    from orientrack.estimators.graph import still_window_mask
    from orientrack.estimators.smoother import SmootherParams
    spec = dataclasses.replace(SHORT.clean(), rate_hz=rate, duration_s=30.0, rest_windows=((12.0, 4.0),))
    truth = sim.simulate(spec, seed=4)[4]
    imu = _noisy(truth)
    valid = np.ones(len(imu), bool)
    t_rel = imu.t_s - imu.t_s[0]
    valid[(t_rel > 22.0) & (t_rel < 25.0)] = False
    m = still_window_mask(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2, valid, np.zeros(3), SmootherParams(), imu.t_s[0])
    for a, b in truth.rest_windows:
        inner = (imu.t_s > a + 0.2) & (imu.t_s < b - 0.2)
        assert m[inner].mean() > 0.9, (a - imu.t_s[0], m[inner].mean())
    assert not m[np.linalg.norm(truth.gyr_rad_s, axis=1) > 0.05].any()
    assert not m[~valid].any()


@pytest.mark.parametrize("name", ["smoother", "smoother_fixed_lag"])
def test_rest_factors_recover_a_bias_that_moved(name):
    """A z-gyro bias that changed after the initial window cannot be seen from the accelerometer while the rig is
    level, so the heading drifts. A later still window shows the rig not turning: its zero-rotation factors
    expose the bias, which corrects the heading (the fixed lag causally, from the rest seen so far) and holds it
    (measured: heading error late in the rest 0.64 -> 0.26 deg batch, 4.2 -> 1.6 fixed lag). The bias random walk
    is the fixed lag's 0.0016 for both: the batch default (1e-5, cross-corpus) cannot follow a 5.2 mrad/s step in
    seconds."""
    spec = dataclasses.replace(SHORT.clean(), duration_s=32.0, rest_windows=((18.0, 7.0),))
    truth = sim.simulate(spec, seed=6)[4]
    t_rel = truth.t_s - truth.t_s[0]
    imu = _noisy(truth, np.outer(t_rel > 5.0, np.radians([0.0, 0.0, 0.3])))
    _, b = truth.rest_windows[1]
    late = (truth.t_s > b - 1.0) & (truth.t_s < b - 0.2)
    err, drift = {}, {}
    for on in (True, False):
        filtered = {"output": "filtered"} if name == "smoother_fixed_lag" else {}  # the rest seen so far only
        tr = estimators.make(name, {"rest_factors": on, "bias_rw_rad_s2_sqrt_hz": 0.0016, **filtered}).run(imu)
        yaw, _ = quat.twist_swing_z(quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz)))
        yaw = np.degrees(np.unwrap(yaw))
        err[on] = abs(yaw[late].mean() - yaw[t_rel < 2.5].mean())  # the initial yaw gauge removed
        drift[on] = abs(yaw[late][-20:].mean() - yaw[late][:20].mean())
        if on:
            assert tr.info["rest_intervals"] > 0
    assert err[False] > 0.5 and err[True] < 0.6 * err[False], err
    assert drift[True] < 0.06, drift


@pytest.mark.parametrize("values", [{}, {"output": "filtered", "output_cov": True}, {"acc_spread_gate_m_s2": 3.0}])
def test_fixed_lag_compiled_loop_equals_the_per_sample_push(values):
    """run() steps the samples up to each keyframe in one compiled call (push_rows); pushing each sample alone (push,
    one row a call, so every state hand-over between Python and the kernel falls at a sample) gives the same
    filtered estimate, bias and lagged rows bit for bit, across a 0.7 s gap (empty rest blocks), jittered stamps,
    frozen-gyro spells and rest windows."""
    spec = dataclasses.replace(SHORT.clean(), duration_s=30.0, lin_acc_m_s2=0.5, rest_windows=((10.0, 4.0),))
    imu = _noisy(sim.simulate(spec, seed=9)[4], gyr_bias=np.radians([0.5, -0.3, 0.4]))
    t = imu.t_s + np.random.default_rng(2).uniform(-3e-3, 3e-3, len(imu))  # jittered stamps
    t[2000:] += 0.7
    ok = np.ones(len(t), bool)
    ok[700:730] = False
    ok[1250] = False  # inside the rest window
    imu = ImuSeq(t_s=t, sample_timing="end", gyr_rad_s=imu.gyr_rad_s, acc_m_s2=imu.acc_m_s2, gyr_valid=ok)
    fast = estimators.make("smoother_fixed_lag", values)
    fast.initialise(imu)
    q_fast, b_fast, c_fast = fast._step(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2, ok, None)
    slow = estimators.make("smoother_fixed_lag", values)
    slow.initialise(imu)
    e = slow._engine
    rows = list(zip(t.tolist(), *imu.gyr_rad_s.T.tolist(), *imu.acc_m_s2.T.tolist(), ok.tolist(), [True] * len(t)))
    q_slow, b_slow, c_slow = [], [], []
    for r in rows:
        q_slow.append(e.push(*r))
        b_slow.append(e.b)
        c_slow.append(e.cov_key)
    assert fast._engine.n_rest > 0 and fast._engine.nk == e.nk
    assert np.array_equal(q_fast, np.array(q_slow)) and np.array_equal(b_fast, np.array(b_slow))
    if c_fast is not None:
        assert np.array_equal(c_fast, np.array(c_slow))
    if fast.params.output == "lagged":
        lf, ls = fast.lagged_rows(finish=True), slow.lagged_rows(finish=True)
        assert len(lf.t_s) == len(t) and np.array_equal(lf.t_s, ls.t_s)
        assert np.array_equal(lf.quat_wxyz, ls.quat_wxyz) and np.array_equal(lf.bias_rad_s, ls.bias_rad_s)


def test_fixed_lag_spread_is_the_low_passed_squared_deviation():
    """The fixed lag's per-sample step keeps, beside the world-frame low-pass of the specific force, its mean squared
    deviation from that low-pass (what acc_spread_gate_m_s2 widens the gravity direction by) and the share of
    saturated samples in it (what SATURATED_SIGMA_GAIN widens it by), both with the same gain: without rotation the
    recursions written out in numpy, restarted by a sample without rate."""
    from orientrack.estimators import kernels as K
    rng = np.random.default_rng(4)
    n, dt, tau = 400, 0.01, 0.5
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(size=(n, 3)) * 2.0
    valid = np.ones(n)
    valid[150] = 0.0
    acc_valid = np.ones(n)
    acc_valid[[100, 151, 300, 301, 302]] = 0.0  # saturated: one before the restart, its first sample, three after
    rows = np.column_stack([np.arange(n) * dt, np.zeros((n, 3)), acc, valid, acc_valid])
    q, lp, lpb = np.array([1.0, 0, 0, 0]), np.r_[np.full(4, np.nan), 0.0], np.full(3, np.nan)
    out_q = np.empty((n, 4))
    j, code, _ = K.fixed_lag_advance(rows, 1, rows[0], q, np.zeros(3), lp, lpb, True, True, tau, 1e9, 0.0, False,
                                     0.0, 0.1, np.zeros((2, 9)), out_q)
    assert (j, code) == (n, 0)
    m, v, s, gain = np.full(3, np.nan), np.nan, 0.0, 1.0 - np.exp(-dt / tau)
    for k in range(1, n):
        if not valid[k]:
            m, v = np.full(3, np.nan), np.nan
            continue
        sat = float(acc_valid[k] == 0)
        s = sat if np.isnan(m[0]) else s + gain * (sat - s)
        m = acc[k].copy() if np.isnan(m[0]) else m + gain * (acc[k] - m)
        d2 = float(np.sum((acc[k] - m) ** 2))
        v = d2 if np.isnan(v) else v + gain * (d2 - v)
    assert np.allclose(lp[:3], m) and lp[3] == pytest.approx(v, rel=1e-12) and 6.0 < v < 20.0  # 3 axes of 2^2
    assert lp[4] == pytest.approx(s, rel=1e-12) and 0.01 < s < 0.1


def test_fixed_lag_finds_the_batch_rest_intervals_causally():
    """The fixed lag applies the batch smoother's rest test to running sums of its newest blocks: the still time it
    gives zero-rotation factors to matches the batch smoother's within one keyframe interval per rest window."""
    from orientrack.estimators.graph import still_window_mask
    from orientrack.estimators.smoother import SmootherParams
    spec = dataclasses.replace(SHORT.clean(), duration_s=32.0, rest_windows=((12.0, 4.0), (22.0, 5.0)))
    imu = _noisy(sim.simulate(spec, seed=9)[4])
    m = still_window_mask(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2, np.ones(len(imu), bool), imu.gyr_rad_s[:100].mean(axis=0),
                  SmootherParams(), imu.t_s[0])
    still_s = float(np.sum(np.diff(imu.t_s)[m[:-1] & m[1:]]))
    fl = estimators.make("smoother_fixed_lag")
    tr = fl.run(imu)
    fl_s = tr.info["rest_intervals"] * fl.params.key_dt_s
    assert still_s > 8.0  # initial rest and both windows found
    assert abs(fl_s - still_s) < 3 * 2 * fl.params.key_dt_s + 0.05, (fl_s, still_s)


def _translating(lin_rms, sustained, seed=8):
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=lin_rms, sustained_acc_m_s2=sustained, duration_s=40.0,
                               rest_windows=())
    truth = sim.simulate(spec, seed=seed)[4]
    rng = np.random.default_rng(1)
    n = len(truth.t_s)
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s + rng.normal(size=(n, 3)) * 0.01,
                 acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.05)
    lin = np.linalg.norm(quat.rotate(truth.quat_wxyz, truth.acc_m_s2) - [0, 0, 9.80665], axis=1)
    return imu, Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz), lin


def test_hand_held_translation_keeps_the_error_small():
    """3 m/s^2 RMS of oscillating linear acceleration (walking, hand-held): the smoother stays within a degree."""
    imu, gt, lin = _translating(3.0, 0.0)
    assert np.sqrt(np.mean(lin ** 2)) > 2.5
    s = score(estimators.make("smoother").run(imu), gt)[0]
    assert s.inclination_rmse_deg < 1.0 and s.total_rmse_deg < 2.0, s


# a cart: priors that let it travel, gravity-direction factors of no weight (sigma 1e3 rad)
CART = {"acc_sigma_rad": 1e3, "vel_prior_std_m_s": 30.0, "pos_prior_std_m": 1000.0, "gyr_noise_scale": 1.0}


def test_sustained_translation_with_the_velocity_model():
    """A cart accelerating at 2 m/s^2 (held 2-5 s, 70% of the time) tilts apparent gravity by 11.5 deg. The velocity
    model integrates the acceleration instead of reading it as tilt: with priors that let it travel (a cart, not the
    default hand-held belief of staying within pos_prior_std_m and vel_prior_std_m_s) and the gyro at its measured
    density, it keeps under half of the gravity-direction model's inclination error (the fixed lag, exact gyro
    scales; measured: 0.66 vs 2.73 deg). With the default hand-held priors it is still well under the
    gravity-direction model (measured: 1.49 deg; the cart reaches 7 m/s, the default's estimate 5 m/s)."""
    imu, gt, lin = _translating(0.3, 2.0)
    assert np.mean(lin > 1.5) > 0.3
    attitude = score(estimators.make("smoother_fixed_lag", {"gyr_scale_std": 0.0}).run(imu), gt)[0]
    cart = estimators.make("smoother", CART).run(imu)
    s = score(cart, gt)[0]
    assert cart.info["max_speed_m_s"] > 3.0
    assert s.inclination_rmse_deg < 1.0 and s.inclination_rmse_deg < 0.5 * attitude.inclination_rmse_deg, (s, attitude)
    default = score(estimators.make("smoother").run(imu), gt)[0]
    assert default.inclination_rmse_deg < 0.7 * attitude.inclination_rmse_deg, (default, attitude)


@pytest.mark.parametrize("name, output", [("smoother", None), ("smoother_fixed_lag", "lagged"),
                                          ("smoother_fixed_lag", "filtered")])
def test_output_covariance_from_marginals(exact_truth, name, output):
    """World-frame marginals: positive definite, and yaw (world z, seen by no accelerometer) the least certain.
    The batch smoother's yaw is weakly anchored, so it is uncertain throughout; the fixed-lag smoother's yaw is
    fixed at the start (the gauge), so its uncertainty grows from there while the tilt stays bounded."""
    tr = estimators.make(name, {"output_cov": True, **({"output": output} if output else {})}).run(
        imu_from_truth(exact_truth))
    ev = np.linalg.eigvalsh(tr.cov_rad2)
    assert tr.cov_rad2.shape == (len(tr), 3, 3) and np.all(ev > 0)
    c = tr.cov_rad2
    tilt = np.maximum(c[:, 0, 0], c[:, 1, 1])
    late = tr.t_s > tr.t_s[0] + 2.0
    if name == "smoother":
        assert np.all(c[late, 2, 2] > 4 * tilt[late])
    else:
        k2 = int(np.searchsorted(tr.t_s, tr.t_s[0] + 2.0))
        # yaw grows from the gauge and ends the least certain (measured: 5.3 x the tilt variance, whose low-passed
        # accelerometer factors are weak)
        assert c[-1, 2, 2] > 4 * c[k2, 2, 2] and c[-1, 2, 2] > 2 * tilt[-1]
        # tilt: larger in motion than at rest (the scale uncertainty), but no growth through the motion
        t_rel = tr.t_s - tr.t_s[0]
        first, second = (t_rel > 4.0) & (t_rel < 12.0), t_rel >= 12.0
        assert tilt[second].max() < 1.5 * tilt[first].max()


@pytest.mark.parametrize("n", range(1, 10))
def test_real_data_ukf_and_smoother_agree_and_beat_gyro(shared_root, n):
    from orientrack.calibration import model as cm, pipeline, select
    from orientrack.calibration.clock import estimate_offset
    from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
    from orientrack.data.roots import DataRoot
    root = DataRoot(shared_root)
    calib = cm.RigCalibration.from_toml(select.RIG_FILE)
    imu = pipeline.calibrate_raw(read_imu_raw(root.imu_path(n)), calib)
    gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
    off = estimate_offset(imu, gt)
    tracks = {e: estimators.make(e).run(imu) for e in ("gyro", "ukf", "smoother")}
    s = {e: score(tr, gt, clock_offset_s=off)[0] for e, tr in tracks.items()}
    for e in ("ukf", "smoother"):
        assert s[e].total_rmse_deg < s["gyro"].total_rmse_deg, (e, s[e], s["gyro"])
        assert s[e].inclination_rmse_deg < s["gyro"].inclination_rmse_deg
    # agreement between the two: inclination of the relative rotation (heading offsets differ freely)
    rel = quat.mul(tracks["ukf"].quat_wxyz, quat.conj(tracks["smoother"].quat_wxyz))
    _, incl = quat.twist_swing_z(rel)
    assert np.degrees(np.sqrt(np.mean(incl ** 2))) < 2.5


@pytest.mark.parametrize("extra", [{"output": "filtered"}, {"output": "lagged", "delay_s": 0.5}])
def test_fixed_lag_live_memory_is_bounded_without_the_log(extra):
    """Streaming with keep_log=False keeps only the window: the Python memory held after 240 s of data is what it
    was after 60 s (within 40 kB, about 2 bytes a sample: the log alone would add 72 bytes a sample, 1.3 MB here;
    the first minute settles lazy caches of numpy and gtsam's wrappers, and what earlier tests left allocated moves
    the figure by tens of kB), and saving the state says why it cannot. The lagged output, its
    rows taken as they finish, is bounded too."""
    import gc
    import tracemalloc
    spec = dataclasses.replace(SHORT, duration_s=242.0, rest_windows=())
    imu = imu_from_truth(sim.simulate(spec, seed=5)[4])
    est = estimators.make("smoother_fixed_lag", {"keep_log": False, **extra})
    est.initialise(imu)
    rows = list(zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2))
    n60 = int(np.searchsorted(imu.t_s, imu.t_s[0] + 60.0))
    lagged = extra["output"] == "lagged"

    def feed(part):
        for r in part:
            est.update(*r)
            if lagged:
                est.lagged_rows()

    tracemalloc.start()
    feed(rows[:n60])
    gc.collect()  # live memory, not garbage that a later collection would free
    at60 = tracemalloc.get_traced_memory()[0]
    feed(rows[n60:])
    gc.collect()
    at240 = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert at240 - at60 < 40e3, (at60, at240)
    with pytest.raises(InputError, match="keep_log"):
        est.get_state()


@pytest.mark.parametrize("rate", [50.0, 100.0, 1000.0])
@pytest.mark.parametrize("output", ["lagged", "filtered"])
def test_fixed_lag_keeps_the_exact_gyro_heading(rate, output):
    """Exact gyro, accelerometer with 0.3 m/s^2 linear acceleration: the accelerometer can only pull tilt, so
    both outputs' yaw must stay with the gyro's (which is exact here)."""
    spec = dataclasses.replace(SHORT, rate_hz=rate, duration_s=15.0, rest_windows=())
    truth = sim.simulate(dataclasses.replace(spec.clean(), lin_acc_m_s2=0.3), seed=4)[4]
    imu = ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=truth.gyr_rad_s, acc_m_s2=truth.acc_m_s2)
    tr = estimators.make("smoother_fixed_lag", {"output": output}).run(imu)
    yaw, _ = quat.twist_swing_z(quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz)))
    yaw = np.degrees(np.unwrap(yaw))
    assert np.abs(yaw - yaw[0]).max() < 0.3, np.abs(yaw - yaw[0]).max()


def _lag_stream(est, imu, start=0, stop=None):
    """Feed samples start..stop through update(), taking the finished lagged rows after each: (t, q, stamp of
    the sample whose update finished each row)."""
    out_t, out_q, when = [], [], []
    for k in range(start, len(imu) if stop is None else stop):
        est.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k])
        t, q, _, _ = est.lagged_rows()
        out_t += list(t)
        out_q += list(q)
        when += [imu.t_s[k]] * len(t)
    return out_t, out_q, when


def test_fixed_lag_lagged_output_streams_as_run_gives_it():
    """output="lagged" through update(): every row arrives within delay_s + 2 key_dt_s (+ one sample) of its
    stamp, in order, once each, and the rows equal run()'s; a state saved mid-stream resumes without repeating
    or losing a row."""
    spec = dataclasses.replace(SHORT, duration_s=14.0, gyro_freeze=((6.0, 0.8),))
    imu = imu_from_truth(sim.simulate(spec, seed=6)[4])
    p = {"output": "lagged", "delay_s": 0.3}
    assert len(estimators.make("smoother_fixed_lag", p).lagged_rows()[0]) == 0  # nothing fed yet: no rows
    with pytest.raises(InputError, match="needs output"):
        estimators.make("smoother_fixed_lag", {"output": "filtered"}).lagged_rows()
    ref = estimators.make("smoother_fixed_lag", p).run(imu)
    est = estimators.make("smoother_fixed_lag", p)
    est.initialise(imu)
    t, q, when = _lag_stream(est, imu)
    t_end, q_end, _, _ = est.lagged_rows(finish=True)
    assert len(t) > 0.9 * len(imu)
    latency = np.array(when) - np.array(t)
    assert latency.max() <= 0.3 + 2 * 0.05 + 0.011 and latency.min() >= 0.3 - 0.011, (latency.min(), latency.max())
    assert np.array_equal(np.r_[t, t_end], imu.t_s)
    assert np.allclose(np.vstack([q, q_end]), ref.quat_wxyz, atol=1e-12, rtol=0)  # update() == run() to 1 ulp
    with pytest.raises(InputError, match="finished"):
        est.update(imu.t_s[-1] + 0.01, np.zeros(3), [0, 0, 9.8])
    # save mid-stream (some finished rows not yet taken), restore into a fresh estimator, continue
    a = estimators.make("smoother_fixed_lag", p)
    a.initialise(imu)
    half = len(imu) // 2
    t1, q1, _ = _lag_stream(a, imu, 0, half)
    for k in range(half, half + 6):  # > key_dt_s of samples: a keyframe finishes rows that stay untaken
        a.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k])
    b = estimators.make("smoother_fixed_lag", p)
    b.set_state(a.get_state())
    t2, q2, _, _ = b.lagged_rows()
    assert len(t2) > 0
    t3, q3, _ = _lag_stream(b, imu, half + 6)
    t4, q4, _, _ = b.lagged_rows(finish=True)
    assert np.array_equal(np.r_[t1, t2, t3, t4], imu.t_s)
    assert np.allclose(np.vstack([x for x in (q1, q2, q3, q4) if len(x)]), ref.quat_wxyz, atol=1e-12, rtol=0)


def test_gyro_scale_uncertainty_widens_only_the_axis_that_turns():
    """A relative scale error kappa per gyro axis: an interval turning at omega about body z only is kappa omega
    less certain about z (density squared density^2 + kappa^2 omega^2) and exactly as certain as at rest about x
    and y (axes="all" widens every axis by the whole rate); samples without rate are held at the bias."""
    from orientrack.estimators.base import scaled_gyro_density2
    b0 = np.array([0.01, -0.02, 0.03])
    w = np.tile(b0 + [0.0, 0.0, 3.0], (10, 1))
    ok = np.ones(10, bool)
    ok[4] = False
    held, d2 = scaled_gyro_density2(0.002, 0.05, b0, w, ok)
    assert np.array_equal(held[4], b0) and np.array_equal(held[3], w[3])
    assert np.allclose(d2, [0.002 ** 2, 0.002 ** 2, 0.002 ** 2 + 0.05 ** 2 * 9.0 * 0.9], rtol=1e-12)
    assert np.allclose(scaled_gyro_density2(0.002, 0.0, b0, w, ok)[1], 0.002 ** 2)
    every = scaled_gyro_density2(0.002, 0.05, b0, w, ok, axes="all")[1]  # the whole rate on every axis
    assert np.allclose(every, 0.002 ** 2 + 0.05 ** 2 * 9.0 * 0.9, rtol=1e-12)


def _z_scaled_recording(z_scale: float):
    """40 s of noiseless turning and tilting (no linear acceleration), the body-z gyro reading z_scale times the rate:
    (imu, truth)."""
    spec = dataclasses.replace(SHORT.clean(), lin_acc_m_s2=0.0, duration_s=40.0)
    truth = sim.simulate(spec, seed=3)[4]
    imu = imu_from_truth(truth)
    return dataclasses.replace(imu, gyr_rad_s=imu.gyr_rad_s * np.array([1.0, 1.0, z_scale])), truth


def test_keyframe_layout_is_denser_where_the_gyro_has_no_rate():
    from orientrack.estimators.graph import keyframe_layout
    t = np.arange(1001) / 100.0
    unknown = (t >= 4.0) & (t < 5.5)
    reg = keyframe_layout(t, 0.4, 2.0)
    assert reg.dense is None and np.array_equal(reg.key_idx, np.arange(0, 1001, 40))
    assert keyframe_layout(t, 0.4, 2.0, np.zeros_like(unknown), 0.1).dense is None  # no unknown rate: unchanged
    L = keyframe_layout(t, 0.4, 2.0, unknown, 0.1)
    a, b = 399, 550  # the sample before the run and the one after it
    inside = (L.key_idx >= a) & (L.key_idx <= b)
    assert np.array_equal(L.dense, inside)
    # every 10 samples, the remainder of 1 joining the last interval
    assert np.array_equal(L.key_idx[inside], np.r_[np.arange(a, 540, 10), b])
    # the regular keyframes before the span, and every 40 samples from its end (the remainder of 10 joining the last)
    assert np.array_equal(L.key_idx[~inside], np.r_[np.arange(0, a, 40), np.arange(590, 951, 40), 1000])
    assert len(L.seg_of_interval) == len(L.key_idx) - 1 and L.n_seg == 5


def test_keyframe_layout_has_no_interval_under_half_its_spacing():
    """Random runs without gyro rate (lengths 1-60 samples, gaps 1-200): every keyframe interval is at least half
    the dense spacing, one over unknown rates at most 1.5 of it and any other at most 1.5 regular spacings; the
    first and last samples are keyframes, and a run shorter than the dense spacing gets no keyframes of its own."""
    from orientrack.estimators.graph import keyframe_layout
    rng = np.random.default_rng(4)
    t = np.arange(3001) / 100.0
    for _ in range(40):
        unknown, runs = np.zeros(len(t), bool), []
        i = int(rng.integers(0, 100))
        while i < len(t):
            n = int(rng.integers(1, 61))
            unknown[i:i + n] = True
            runs.append((i - 1, min(i + n, len(t) - 1)))
            i += n + int(rng.integers(1, 201))
        L = keyframe_layout(t, 0.4, 2.0, unknown, 0.1)
        d = np.diff(L.key_idx)
        assert L.key_idx[0] == 0 and L.key_idx[-1] == len(t) - 1
        assert d.min() >= 5 and d.max() <= 60, (d.min(), d.max())
        for a, b in runs:
            if b - a >= 10:  # a run as long as the dense spacing: dense keyframes all over it
                k = L.key_idx[(L.key_idx >= a) & (L.key_idx <= b)]
                assert np.diff(k).max() <= 15 and k[0] - a <= 15 and b - k[-1] <= 15
    short = np.zeros(len(t), bool)
    short[500:505] = True  # 5 samples: a span of 6, under the dense spacing
    assert keyframe_layout(t, 0.4, 2.0, short, 0.1).dense is None


def test_a_remainder_under_half_a_keyframe_spacing_joins_the_last_interval(exact_truth):
    """A recording that ends a sample or two after a regular keyframe: the last interval takes the remainder (one
    over a single sample made gtsam's marginals find the system indeterminate), and the covariance is there."""
    from orientrack.estimators.graph import keyframe_layout
    t = np.arange(1002) / 100.0
    assert np.array_equal(keyframe_layout(t, 0.4, 2.0).key_idx, np.r_[np.arange(0, 1000, 40), 1001])
    t2 = np.arange(1021) / 100.0  # a remainder of half a spacing is an interval of its own
    assert np.array_equal(keyframe_layout(t2, 0.4, 2.0).key_idx, np.r_[np.arange(0, 1001, 40), 1020])
    imu = imu_from_truth(exact_truth)
    k = int(round(0.4 * imu.rate_hz))
    cut = imu.select(np.arange(len(imu)) < (len(imu) // k - 1) * k + 2)
    tr = estimators.make("smoother", {"output_cov": True}).run(cut)
    assert tr.cov_rad2.shape == (len(cut), 3, 3) and np.all(np.linalg.eigvalsh(tr.cov_rad2) > 0)


def test_denser_keyframes_where_the_gyro_has_no_rate_keep_the_tilt():
    """The gyro reads nothing for 3 s while the rig turns (a frozen gyro): the accelerometer alone sees the tilt
    there, and keyframes every 0.2 s use more of it than the regular 0.4 s ones; a recording whose gyro always has a
    rate is solved as without them."""
    spec = dataclasses.replace(SHORT, lin_acc_m_s2=0.2)
    truth = sim.simulate(spec, seed=4)[4]
    imu0 = imu_from_truth(truth)
    t = imu0.t_s - imu0.t_s[0]
    frozen = (t >= 6.0) & (t < 9.0)
    imu = dataclasses.replace(imu0, gyr_rad_s=np.where(frozen[:, None], 0.0, imu0.gyr_rad_s), gyr_valid=~frozen)
    gt = Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz, name="truth")
    incl = {}
    for dt in (None, 0.2):
        tr = estimators.make("smoother", {"unknown_rate_key_dt_s": dt}).run(imu)
        _, err = score(tr, gt, skip_s=0.0)
        in_run = (err["t_s"] - imu.t_s[0] >= 6.0) & (err["t_s"] - imu.t_s[0] < 9.0)
        incl[dt] = np.degrees(np.sqrt(np.mean(err["inclination"][in_run] ** 2)))
    assert incl[0.2] < 0.6 * incl[None], incl
    a = estimators.make("smoother", {"unknown_rate_key_dt_s": 0.2}).run(imu0)
    b = estimators.make("smoother", {"unknown_rate_key_dt_s": None}).run(imu0)
    assert np.array_equal(a.quat_wxyz, b.quat_wxyz)


def test_real_data_smoother_keeps_the_tilt_through_a_knock_without_gyro_rate(shared_root):
    """ESE650 10 (no Vicon): the gyro freezes at 26.4-28.4 s while the rig is set down (the specific force jumps up
    to 36 m/s^2) and then rests. Without the rotation the specific force's world direction is unknown, so the IMU
    factors there weigh its moving part less: the smoother's tilt stays within 1.5 deg RMS of the fixed lag's over
    26-28.5 s (0.78 measured; 4.5, with a 19 deg excursion, when the IMU factors took it at full weight) and within
    0.6 deg over the whole recording (0.36)."""
    from orientrack.calibration import model as cm, pipeline, select
    from orientrack.data.mat import read_imu_raw
    from orientrack.data.roots import DataRoot
    root = DataRoot(shared_root)
    imu = pipeline.calibrate_raw(read_imu_raw(root.imu_path(10)), cm.RigCalibration.from_toml(select.RIG_FILE))
    assert not imu.gyr_valid_or_all().all()
    sm, fl = (estimators.make(e).run(imu) for e in ("smoother", "smoother_fixed_lag"))
    _, incl = quat.twist_swing_z(quat.mul(sm.quat_wxyz, quat.conj(fl.quat_wxyz)))
    t = imu.t_s - imu.t_s[0]
    spell, after_init = (t > 26.0) & (t < 28.5), t > 2.0
    rms = {k: float(np.degrees(np.sqrt(np.mean(incl[m] ** 2)))) for k, m in (("spell", spell), ("all", after_init))}
    assert rms["spell"] < 1.5 and rms["all"] < 0.6, rms
