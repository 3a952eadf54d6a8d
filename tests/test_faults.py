"""Recoverable faults on simulated data: dropped bursts, NaN samples, a saturated axis."""
import dataclasses

import numpy as np
import pytest
import scipy.io

from orientrack import estimators
from orientrack.benchmarks.metrics import score
from orientrack.calibration import faults as F, model as cm, pipeline
from conftest import SHORT
from orientrack.benchmarks import sim
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot
from orientrack.data.model import ImuSeq, Track
from orientrack.estimators.base import end_timed


@pytest.fixture(scope="module")
def clean_and_faulty(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    spec = dataclasses.replace(SHORT, duration_s=40.0, rest_windows=((20.0, 2.0),))
    sim.generate(root, n_datasets=1, seed=31, spec=spec)
    dr = DataRoot(root)
    raw = read_imu_raw(dr.imu_path(1))
    # 5 % dropped in 50-300 ms bursts, 1 % NaN samples, accelerometer x saturating when it points down
    bad = sim.corrupt_raw(raw, drop=True, nans=True, sat=True, seed=0)
    p = root / "faulty.mat"
    scipy.io.savemat(p, {"vals": bad.vals, "ts": bad.t_s[None]})  # through the .mat reader, NaNs and all
    gt, _ = vicon_track(read_vicon(dr.vicon_path(1)))
    return raw, read_imu_raw(p), gt, 1 - len(bad.t_s) / len(raw.t_s)


def test_faults_are_found_and_listed(clean_and_faulty):
    _, faulty, _, frac = clean_and_faulty
    assert 0.05 <= frac < 0.07
    imu = pipeline.calibrate_raw(faulty, cm.SEED)
    text = "; ".join(imu.faults)
    assert "NaN/inf samples skipped" in text and "gaps in the IMU stream" in text and "saturated ADC" in text
    assert 0.02 < imu.saturated.mean() < 0.3


def test_smoother_degrades_by_less_than_a_quarter(clean_and_faulty):
    raw, faulty, gt, _ = clean_and_faulty
    res = {}
    for name, r in (("clean", raw), ("faulty", faulty)):
        imu = pipeline.calibrate_raw(r, cm.SEED)
        tr = estimators.make("smoother").run(imu)
        res[name] = score(tr, gt, clock_offset_s=sim.SimSpec().vicon_clock_offset_s)[0]
    assert res["faulty"].total_rmse_deg < 1.25 * res["clean"].total_rmse_deg, res


@pytest.mark.parametrize("timing", ["start", "end"])
def test_gap_is_bridged_with_the_interpolated_mean_rate(timing):
    """A gap [t_99, t_100] gets the mean of the rate interpolated across it, on the sample that holds over it: 99 if
    each sample is read at its stamp and held ("start"), 100 if each averages the step that ends at its stamp
    ("end"; the rate then lies half a step before the stamp)."""
    n = 200
    t = np.arange(n) * 0.01
    t[100:] += 0.2  # a 0.2 s gap
    w = np.column_stack([np.zeros(n), np.zeros(n), 0.5 + 0.3 * t])  # a ramp, which the cubic follows exactly
    imu = ImuSeq(t_s=t, gyr_rad_s=w, acc_m_s2=np.tile([0, 0, 9.81], (n, 1)), sample_timing=timing)
    rep = pipeline.repair_si(imu)
    # the mean of the true rate over the 0.21 s step, in 21 sub-steps of 10 ms: each at its start for a
    # start-timed ramp (the rate at t is the sample's), and for an end-timed one 0.5 + 0.3 (t + 5 ms) at its middle
    ahead = 0.0 if timing == "start" else 0.01
    expect = np.mean(0.5 + 0.3 * (t[99] + ahead + np.arange(21) * 0.01))
    k = 99 if timing == "start" else 100
    assert rep.gyr_rad_s[k, 2] == pytest.approx(expect, rel=1e-9) and rep.gyr_valid.all()
    assert np.array_equal(np.delete(rep.gyr_rad_s, k, axis=0), np.delete(w, k, axis=0))
    assert any("1 gaps" in f for f in rep.faults)


@pytest.mark.parametrize("timing", ["start", "end"])
def test_long_gap_has_no_rate_and_the_filters_survive_it(timing):
    n = 400
    t = np.arange(n) * 0.01
    t[200:] += 3.0
    imu = ImuSeq(t_s=t, gyr_rad_s=np.tile([0.0, 0.0, 0.3], (n, 1)), acc_m_s2=np.tile([0, 0, 9.81], (n, 1)),
                 sample_timing=timing)
    rep = pipeline.repair_si(imu)
    assert np.flatnonzero(~rep.gyr_valid).tolist() == [199 if timing == "start" else 200]
    for name in ("gyro", "ukf", "ukf_bias", "smoother", "smoother_fixed_lag"):
        tr = estimators.make(name).run(rep)
        assert np.isfinite(tr.quat_wxyz).all(), name


@pytest.mark.parametrize("timing", ["start", "end"])
def test_dropped_bursts_in_fast_rotation_cost_the_gyro_almost_nothing(timing):
    """Noiseless samples of 30 s of BROAD-like rotation (up to 4 rad/s), 0.1 s dropped every 2.4 s: with the gaps
    bridged on the sample the recording's timing says holds over them, plain integration stays within 0.05 deg of
    the truth (0.01 without gaps; the end-timed recording's gaps bridged on the sample before them give 2 deg)."""
    spec = dataclasses.replace(sim.BROAD_SPEC, duration_s=30.0)
    s = sim.simulate_si(spec, seed=5, noiseless=True)
    gyr = s.gyr_rad_s if timing == "end" else s.truth.gyr_rad_s  # the simulator's rate k: the mean over [t_k, t_k+1]
    keep = np.ones(len(s.t_s), bool)
    for i in range(1200, len(s.t_s) - 300, 700):
        keep[i:i + 30] = False
    imu = ImuSeq(t_s=s.t_s[keep], gyr_rad_s=gyr[keep], acc_m_s2=s.acc_m_s2[keep], sample_timing=timing)
    rep = pipeline.repair_si(imu)
    assert any("11 gaps" in f for f in rep.faults)
    ok = np.isfinite(s.truth_quat_wxyz).all(axis=1) & s.movement
    truth = Track(t_s=s.t_s[ok], quat_wxyz=s.truth_quat_wxyz[ok])
    assert score(estimators.make("gyro").run(rep), truth)[0].total_rmse_deg < 0.05


def _two_dropouts(timing: str):
    """40 s of BROAD-like rotation (up to 4 rad/s, 286 Hz) with two 3 s dropouts, as a recording of the given sample
    timing (not repaired), and its truth."""
    s = sim.simulate_si(dataclasses.replace(sim.BROAD_SPEC, duration_s=40.0), seed=4)
    # start-timed: each step's sample at its start, as a zero-order hold of the same samples
    gyr = s.gyr_rad_s if timing == "end" else end_timed(s.gyr_rad_s)
    keep = np.ones(len(s.t_s), bool)
    for a in (3000, 7000):
        keep[a:a + 850] = False
    ok = np.isfinite(s.truth_quat_wxyz).all(axis=1) & s.movement & keep
    return (ImuSeq(t_s=s.t_s[keep], gyr_rad_s=gyr[keep], acc_m_s2=s.acc_m_s2[keep], sample_timing=timing),
            Track(t_s=s.t_s[ok], quat_wxyz=s.truth_quat_wxyz[ok]))


@pytest.mark.parametrize("timing", ["start", "end"])
def test_the_filters_relevel_after_a_long_gap_in_fast_rotation(timing):
    """Over each 3 s dropout the rotation is unknown, more than a filter's Gaussian can hold, so ukf and ukf_bias
    relevel to the specific force after it (heading kept) and keep their inclination within 3 deg RMSE (1.4-1.5;
    relevelling nothing, ukf scored 14 deg and ukf_bias lost positive-definiteness). The fixed lag relevels its
    next keyframe's starting estimate, takes that keyframe's gravity from the samples after the gap and restarts its
    low-pass when the keyframe corrects the tilt by more than 2 deg (1.3; without these, 10.7 end-timed)."""
    imu, truth = _two_dropouts(timing)
    rep = pipeline.repair_si(imu)
    assert (~rep.gyr_valid).sum() == 2
    for name in ("ukf", "ukf_bias", "smoother_fixed_lag"):
        assert score(estimators.make(name).run(rep), truth)[0].inclination_rmse_deg < 3.0, name


@pytest.mark.parametrize("timing", ["start", "end"])
def test_a_live_stream_knows_a_long_gap_has_no_rate(timing):
    """Streamed live (no gap bridging), a step longer than UNKNOWN_GAP_S has no rate in every estimator's step, of
    either timing, as in the repaired recording: gyro, ukf, ukf_bias and the fixed lag score as on that recording
    within 0.05 deg, and so does the unrepaired recording run in one batch (streamed start-timed with the rate
    before each gap held over it, ukf scored 10.6 deg inclination against 1.49, the fixed lag 7.1 against 1.31;
    unrepaired end-timed, gyro 72 deg and the fixed lag 107)."""
    from orientrack.benchmarks import live
    from orientrack.data.imu_csv import imu_csv_text
    imu, truth = _two_dropouts(timing)
    for name in ("gyro", "ukf", "ukf_bias", "smoother_fixed_lag"):
        rows = []
        live.stream(estimators.make(name), imu_csv_text(imu).splitlines(), rows.append)
        a = np.loadtxt(rows[1:], delimiter=",")
        got = score(Track(t_s=a[:, 0], quat_wxyz=a[:, 1:]), truth)[0].inclination_rmse_deg
        want = score(estimators.make(name).run(pipeline.repair_si(imu)), truth)[0].inclination_rmse_deg
        raw = score(estimators.make(name).run(imu), truth)[0].inclination_rmse_deg
        assert got == pytest.approx(want, abs=0.05) and raw == pytest.approx(want, abs=0.05), (name, got, raw, want)


@pytest.mark.parametrize("timing", ["start", "end"])
def test_the_batch_smoother_knows_a_long_gap_has_no_rate_unrepaired(timing):
    """Given the recording with its two 3 s dropouts as it is (not repaired), the smoother marks the sample that
    would hold over each as without rate (estimators.base.long_steps_unknown) and scores the repaired recording's
    inclination within 0.05 deg (0.45 and 0.57; holding the rate over the gaps, 9.7 and 13.3)."""
    imu, truth = _two_dropouts(timing)
    got = score(estimators.make("smoother").run(imu), truth)[0].inclination_rmse_deg
    want = score(estimators.make("smoother").run(pipeline.repair_si(imu)), truth)[0].inclination_rmse_deg
    assert got == pytest.approx(want, abs=0.05), (got, want)


def test_a_clipped_channel_is_found_at_its_extreme_and_nowhere_else():
    """A channel clipped at +/-2 g sits at its largest and smallest value in runs of samples: both levels are found,
    on exactly the clipped samples; a constant gravity channel (below the floor of any full scale), a peak held by
    one pair of samples (the most any BROAD trial's channel holds its extreme) and a gyro channel that never clips
    are not."""
    t = np.arange(3000) / 286.0
    true = np.column_stack([25.0 * np.sin(2 * np.pi * 0.5 * t), np.full_like(t, 9.81), 30.0 * np.sin(2 * np.pi * 0.3 * t)])
    acc = np.round(true, 4)
    acc[:, 0] = np.clip(acc[:, 0], -19.6, 19.6)
    acc[1000:1002, 2] = acc[:, 2].max() + 1.0
    mask, found = F.clipped_mask(acc, F.ACC_CLIP_FLOOR_M_S2)
    assert [(c, v) for c, v, _ in found] == [(0, 19.6), (0, -19.6)]
    assert np.array_equal(mask[:, 0], np.abs(true[:, 0]) >= 19.6) and not mask[:, 1:].any()
    assert F.clipped_mask(np.round(true[:, 2:] / 5.0, 4), F.GYR_CLIP_FLOOR_RAD_S)[1] == []


def test_declip_puts_a_clipped_peak_back_beyond_its_level():
    """Each clipped run becomes the cubic through the unclipped samples around it: at least the level (the sensor
    felt that much), at most DECLIP_CAP times it, and much nearer the true peak than the level is."""
    t = np.arange(3000) / 286.0
    true = 25.0 * np.sin(2 * np.pi * 0.5 * t)[:, None]
    clipped = np.clip(true, -19.6, 19.6)
    mask = np.abs(true) >= 19.6
    got = pipeline.declip(t, clipped, mask)
    assert np.array_equal(got[~mask], clipped[~mask])
    assert (np.abs(got[mask]) >= 19.6).all() and (np.abs(got[mask]) <= pipeline.DECLIP_CAP * 19.6).all()
    err_level, err_got = np.abs(clipped - true)[mask].max(), np.abs(got - true)[mask].max()
    assert err_level > 5.0 and err_got < 0.2 * err_level, (err_level, err_got)


def test_a_one_sample_glitch_is_found_and_a_ringing_shock_is_not():
    """spike_mask flags a sample far off its neighbours' line while the samples around stay on theirs: a 300 m/s^2
    glitch in fast motion, at 286 and at 100 Hz; not a shock of that size that rings over 6 samples (as BROAD's taps
    do), two glitches side by side, a glitch whose neighbour is not ok, or noise. A 5 rad/s glitch of the rate in
    3 rad/s motion is found too."""
    for rate in (286.0, 100.0):
        rng = np.random.default_rng(1)
        t = np.arange(3000) / rate
        acc = np.column_stack([20 * np.sin(2 * np.pi * 1.5 * t), 15 * np.cos(2 * np.pi * 2 * t), np.full_like(t, 9.81)])
        acc += rng.normal(scale=0.05, size=acc.shape)
        acc[1000, 2] += 300.0
        acc[2000:2006, 1] += 300.0 * np.exp(-np.arange(6) / 2) * (-1.0) ** np.arange(6)
        acc[2500:2502, 0] += 300.0
        acc[1500, 0] += 300.0
        ok = np.ones(len(t), bool)
        ok[1501] = False
        assert np.flatnonzero(F.spike_mask(t, acc, F.SPIKE_ACC_FLOOR_M_S2, ok)).tolist() == [1000]
        gyr = 3.0 * np.column_stack([np.sin(2 * np.pi * t), np.cos(2 * np.pi * 0.7 * t), np.zeros_like(t)])
        gyr += rng.normal(scale=0.01, size=gyr.shape)
        assert not F.spike_mask(t, gyr, F.SPIKE_GYR_FLOOR_RAD_S).any()
        gyr[700, 0] += 5.0
        assert np.flatnonzero(F.spike_mask(t, gyr, F.SPIKE_GYR_FLOOR_RAD_S)).tolist() == [700]


def test_despike_puts_a_glitch_on_its_neighbours_line():
    """On uneven stamps a glitch in a signal linear in time goes back to the line exactly; nothing else moves."""
    rng = np.random.default_rng(2)
    t = np.cumsum(np.r_[0.0, rng.uniform(0.002, 0.005, 99)])
    x = np.column_stack([1.0 + 3.0 * t, -2.0 * t, np.full_like(t, 9.81)])
    y = x.copy()
    y[40] += [500.0, -300.0, 100.0]
    m = np.zeros(len(t), bool)
    m[40] = True
    np.testing.assert_allclose(pipeline.despike(t, y, m), x, atol=1e-12)


def test_glitches_are_noted_replaced_and_cost_the_estimators_nothing():
    """One glitch of the specific force (3900 m/s^2, 15 s in) and one of the rate (50 rad/s, 25 s in) in the fast
    motion of sim.violent_si: repair_si notes each and puts it back within the noise (0.05 m/s^2, 0.007 rad/s); every
    estimator then scores the clean recording's total, where the glitches as they read cost the smoother 2.1 times
    its total (2.80 deg against 1.32) and the gyro alone 3.5 times (7.24 against 2.04)."""
    imu, truth = sim.violent_si()
    acc, gyr = imu.acc_m_s2.copy(), imu.gyr_rad_s.copy()
    k_acc, k_gyr = np.searchsorted(imu.t_s, imu.t_s[0] + np.array([15.0, 25.0]))
    acc[k_acc] += [0.0, 0.0, 3900.0]
    gyr[k_gyr] += [50.0, 0.0, 0.0]
    bad = dataclasses.replace(imu, acc_m_s2=acc, gyr_rad_s=gyr)
    rep, kept = pipeline.repair_si(bad), pipeline.repair_si(bad, spikes=False)
    assert [f for f in rep.faults if "spikes" in f] == [
        "gyro spikes in 1 samples (at 25.00 s; up to 50 rad/s off their neighbours' line): each replaced by that line",
        "accelerometer spikes in 1 samples (at 15.00 s; up to 3900 m/s^2 off their neighbours' line): each replaced by "
        "that line"]
    assert not any("spikes" in f for f in kept.faults + pipeline.repair_si(imu).faults)
    assert np.abs(rep.acc_m_s2 - imu.acc_m_s2).max() < 0.2 and np.abs(rep.gyr_rad_s - imu.gyr_rad_s).max() < 0.02
    for name in ("gyro", "smoother"):
        clean, got, as_read = (score(estimators.make(name).run(x), truth)[0].total_rmse_deg for x in (imu, rep, kept))
        assert got == pytest.approx(clean, abs=0.01) and as_read > 2 * clean, (name, clean, got, as_read)


def test_a_stream_s_spikes_are_replaced_as_the_whole_recording_s():
    """faults.SpikeWatch, sample by sample, replaces exactly the samples spike_mask finds in the whole recording and
    as despike does: spikes at its second and second-last samples, two within SPIKE_CONTEXT of each other (neither is
    found: each is in the other's context), two side by side (neither found), on uneven stamps; each sample leaves
    SPIKE_CONTEXT + 2 samples after it arrives."""
    rng = np.random.default_rng(5)
    n = 400
    t = np.cumsum(rng.uniform(0.003, 0.004, n))
    gyr = np.column_stack([np.sin(3 * t), np.cos(2 * t), t]) + rng.normal(scale=0.01, size=(n, 3))
    acc = np.column_stack([np.sin(t), np.zeros(n), np.full(n, 9.81)]) + rng.normal(scale=0.05, size=(n, 3))
    for k in (1, 100, 103, 200, 201, n - 2):
        acc[k, 2] += 500.0
    for k in (1, 150, 300):
        gyr[k, 0] += 40.0
    watch, out, lag = F.SpikeWatch(), [], []
    for k in range(n):
        got = watch.push(t[k], gyr[k], acc[k], k)
        lag += [k - p for *_, p in got]
        out += got
    out += watch.finish()
    assert set(lag) == {F.SPIKE_CONTEXT + 2} and [p for *_, p in out] == list(range(n))
    for j, (x, floor) in enumerate(((gyr, F.SPIKE_GYR_FLOOR_RAD_S), (acc, F.SPIKE_ACC_FLOOR_M_S2))):
        m = F.spike_mask(t, x, floor)
        np.testing.assert_array_equal(np.array([o[1 + j] for o in out]), pipeline.despike(t, x, m))
        assert watch.found[j] == m.sum()
    assert np.flatnonzero(F.spike_mask(t, acc, F.SPIKE_ACC_FLOOR_M_S2)).tolist() == [1, n - 2]
    assert np.flatnonzero(F.spike_mask(t, gyr, F.SPIKE_GYR_FLOOR_RAD_S)).tolist() == [1, 150, 300]


def test_a_live_stream_with_despike_tracks_the_repaired_recording():
    """track --live --despike: one glitch of each sensor in sim.violent_si streamed through ukf gives the rows that
    the recording with its glitches replaced (pipeline.remove_spikes) gives streamed without it (to the 9 decimals
    its CSV holds the replaced values to), and counts them; without despike the glitches stay (1.51 deg total clean,
    2.33 kept)."""
    from orientrack.benchmarks import live
    from orientrack.data.imu_csv import imu_csv_text
    imu, truth = sim.violent_si()
    acc, gyr = imu.acc_m_s2.copy(), imu.gyr_rad_s.copy()
    k_acc, k_gyr = np.searchsorted(imu.t_s, imu.t_s[0] + np.array([15.0, 25.0]))
    acc[k_acc] += [0.0, 0.0, 3900.0]
    gyr[k_gyr] += [50.0, 0.0, 0.0]
    acc, gyr = np.round(acc, 9), np.round(gyr, 9)  # as the CSV holds them
    bad = dataclasses.replace(imu, acc_m_s2=acc, gyr_rad_s=gyr)
    gyr_fixed, acc_fixed, _ = pipeline.remove_spikes(bad.t_s, gyr, acc)
    fixed = dataclasses.replace(imu, acc_m_s2=acc_fixed, gyr_rad_s=gyr_fixed)
    rows, want, kept = [], [], []
    counts = live.stream(estimators.make("ukf"), imu_csv_text(bad).splitlines(), rows.append, despike=True)
    assert (counts["gyr_spikes"], counts["acc_spikes"]) == (1, 1)
    live.stream(estimators.make("ukf"), imu_csv_text(fixed).splitlines(), want.append)
    got, exp = (np.loadtxt(r[1:], delimiter=",") for r in (rows, want))
    assert np.array_equal(got[:, 0], exp[:, 0]) and np.abs(got[:, 1:] - exp[:, 1:]).max() < 1e-7
    live.stream(estimators.make("ukf"), imu_csv_text(bad).splitlines(), kept.append)
    totals = [score(Track(t_s=a[:, 0], quat_wxyz=a[:, 1:]), truth)[0].total_rmse_deg
              for a in (got, np.loadtxt(kept[1:], delimiter=","))]
    assert totals[1] > 1.3 * totals[0], totals


def test_track_live_despike_counts_the_spikes_and_is_refused_without_live(tmp_path, capsys):
    """track --live --despike says how many rates and specific forces it put on their neighbours' line; --despike
    without --live is a one-line error, exit 2 (a whole recording's spikes are always replaced)."""
    from orientrack.benchmarks.cli import track_main
    from orientrack.data.imu_csv import write_imu_csv
    imu, _ = sim.violent_si()
    acc = imu.acc_m_s2.copy()
    acc[3000] += [0.0, 0.0, 1500.0]
    write_imu_csv(tmp_path / "g.csv", dataclasses.replace(imu, acc_m_s2=acc))
    assert track_main([str(tmp_path / "g.csv"), "--live", "--despike", "--estimator", "gyro", "--out", "-"]) == 0
    assert "; 1 samples with the specific force a one-sample spike (put on its neighbours' line)" in \
        capsys.readouterr().err
    assert track_main([str(tmp_path / "g.csv"), "--despike", "--estimator", "gyro", "--out",
                       str(tmp_path / "g.tum")]) == 2
    err = capsys.readouterr().err
    assert "--despike is for --live" in err and err.count("\n") == 1 and not (tmp_path / "g.tum").exists()


def test_a_raw_recording_s_glitch_is_replaced(clean_and_faulty):
    """A gyro count 300 off in one sample of a raw recording (about 5 rad/s) is noted by calibrate_raw and replaced;
    the clean recording has no such note."""
    raw = clean_and_faulty[0]
    assert not any("spikes" in f for f in pipeline.calibrate_raw(raw, cm.SEED).faults)
    vals = raw.vals.copy()
    vals[cm.SEED.gyr_rows[0], 1500] += 300
    imu = pipeline.calibrate_raw(dataclasses.replace(raw, vals=vals), cm.SEED)
    (note,) = [f for f in imu.faults if "spikes" in f]
    assert note.startswith("gyro spikes in 1 samples (at ")
    clean = pipeline.calibrate_raw(raw, cm.SEED)
    assert np.abs(imu.gyr_rad_s - clean.gyr_rad_s).max() < 0.1


@pytest.fixture(scope="module")
def clipped_translation():
    """sim.violent_si with 15 m/s^2 RMS of linear acceleration, as recorded and with its accelerometer clipped at
    +/-2 g (16 % of the samples), and the truth."""
    imu, truth = sim.violent_si(lin_acc_m_s2=15.0, acc_decimals=3)
    return imu, dataclasses.replace(imu, acc_m_s2=np.clip(imu.acc_m_s2, -19.6, 19.6)), truth


def test_a_clipped_accelerometer_is_noted_reconstructed_and_weighted_as_saturated(clipped_translation):
    """Repaired, the clipped recording says which channels are clipped where, and flags those samples saturated;
    the unclipped one has no such note. The smoother's velocity model widens its IMU factors over them
    (saturated_acc_m_s2): it scores the unclipped recording's total within 10 % (1.50 against 1.61), better than
    integrating the clipped specific force as it reads (1.64); ukf skips those samples and weighs its low-passed
    gravity direction down while they are in it (1.97 against 1.82; as read 1.92, without the weighting 1.79)."""
    imu, clipped, truth = clipped_translation
    assert not any("clipped" in f for f in pipeline.repair_si(imu).faults)
    rep = pipeline.repair_si(clipped)
    (note,) = [f for f in rep.faults if "clipped" in f]
    assert note.startswith(f"accelerometer clipped in {int(rep.saturated.sum())} samples (x at +19.60, x at -19.60,")
    assert 0.1 < rep.saturated.mean() < 0.25
    for name in ("smoother", "ukf"):
        clean = score(estimators.make(name).run(imu), truth)[0].total_rmse_deg
        got = score(estimators.make(name).run(rep), truth)[0].total_rmse_deg
        raw = score(estimators.make(name).run(clipped), truth)[0].total_rmse_deg
        # the smoother repaired beats it as read; ukf as read is worse than on the unclipped recording
        assert got < 1.1 * clean and raw > (got if name == "smoother" else clean), (name, got, clean, raw)


def test_the_fixed_lag_weighs_down_gravity_while_its_low_pass_holds_saturated_samples(clipped_translation,
                                                                                       monkeypatch):
    """The fixed lag's gravity direction is its specific force low-passed over seconds: a reconstructed clipped
    sample biases it long after the sample. Weighted down by the saturated share of the low-pass
    (SATURATED_SIGMA_GAIN), the repaired clipped recording scores under the gyro alone (1.84 against 2.04 deg
    total; without the weighting 2.96, unclipped 2.50); with nothing saturated the weighting changes nothing."""
    imu, clipped, truth = clipped_translation
    from orientrack.estimators import fixed_lag_engine
    rep = pipeline.repair_si(clipped)
    short = imu.select(imu.t_s < imu.t_s[0] + 12.0)
    on, a = (estimators.make("smoother_fixed_lag").run(x) for x in (rep, short))
    monkeypatch.setattr(fixed_lag_engine, "SATURATED_SIGMA_GAIN", 0.0)
    off, b = (estimators.make("smoother_fixed_lag").run(x) for x in (rep, short))
    got, without = (score(tr, truth)[0].total_rmse_deg for tr in (on, off))
    gyro = score(estimators.make("gyro").run(rep), truth)[0].total_rmse_deg
    assert got < gyro and got < 0.75 * without, (got, gyro, without)
    assert np.array_equal(a.quat_wxyz, b.quat_wxyz)


def test_track_says_an_si_csv_is_clipped(clipped_translation, tmp_path, capsys):
    """track on an SI CSV whose accelerometer is clipped names the sensor, the samples and the levels on its line;
    track --live counts the samples it found clipped."""
    from orientrack.benchmarks.cli import track_main
    from orientrack.data.imu_csv import write_imu_csv
    _, clipped, _ = clipped_translation
    write_imu_csv(tmp_path / "c.csv", clipped)
    assert track_main([str(tmp_path / "c.csv"), "--estimator", "gyro", "--out", str(tmp_path / "c.tum")]) == 0
    line = capsys.readouterr().out
    assert "; faults: accelerometer clipped in " in line and "z at -19.60 m/s^2: its full scale?)" in line, line
    assert track_main([str(tmp_path / "c.csv"), "--live", "--estimator", "gyro", "--out", "-"]) == 0
    assert "samples with the accelerometer clipped at its full scale (weighted as saturated)" in capsys.readouterr().err


def test_a_live_stream_flags_a_clipped_specific_force_once_its_level_is_known(clipped_translation):
    """Streamed, a sample is called clipped from the one at which its level has held CLIP_MIN_SAMPLES samples in
    runs (faults.ClipWatch): every sample so called is one clipped_mask finds in the whole recording, and at most
    that many per level are missed. Flagged invalid (not reconstructed: that needs the samples after it), the
    clipped specific force costs the fixed lag less than as read (1.91 against 2.85 total; unclipped 2.50)."""
    from orientrack.benchmarks import live
    from orientrack.data.imu_csv import imu_csv_text
    _, clipped, truth = clipped_translation
    mask, found = F.clipped_mask(clipped.acc_m_s2, F.ACC_CLIP_FLOOR_M_S2)
    watch = F.ClipWatch(F.ACC_CLIP_FLOOR_M_S2)
    called = np.array([watch.push(a) for a in clipped.acc_m_s2])
    batch = mask.any(axis=1)
    assert not (called & ~batch).any() and batch.sum() - called.sum() <= len(found) * F.CLIP_MIN_SAMPLES
    rows = []
    counts = live.stream(estimators.make("smoother_fixed_lag"), imu_csv_text(clipped).splitlines(), rows.append)
    assert counts["acc_clipped"] == called.sum() and counts["gyr_clipped"] == 0
    a = np.loadtxt(rows[1:], delimiter=",")
    got = score(Track(t_s=a[:, 0], quat_wxyz=a[:, 1:]), truth)[0].total_rmse_deg
    as_read = score(estimators.make("smoother_fixed_lag").run(clipped), truth)[0].total_rmse_deg
    assert got < as_read, (got, as_read)


def test_a_clipped_gyro_is_noted_flagged_and_weighted_by_the_smoother(monkeypatch):
    """A gyro clipped at +/-6 rad/s (sim.violent_si: 16 % of the samples) keeps its rates, gets a note and per-axis
    flags (ImuSeq.gyr_clipped); the smoother's velocity model lets the rotation about a clipped axis random-walk
    (CLIPPED_RATE_RAD_SQRT_S), so that the accelerometer can correct the tilt: 5.02 deg inclination against 7.99
    with the walk off (the gyro alone: 38 deg total)."""
    imu, truth = sim.violent_si(lin_acc_m_s2=6.0)
    rep = pipeline.repair_si(dataclasses.replace(imu, gyr_rad_s=np.clip(np.round(imu.gyr_rad_s, 4), -6.0, 6.0)))
    (note,) = [f for f in rep.faults if "clipped" in f]
    assert note.startswith(f"gyro clipped in {int(rep.gyr_clipped.any(axis=1).sum())} samples (x at -6.00, y at +6.00")
    assert np.array_equal(rep.gyr_clipped, np.abs(np.round(imu.gyr_rad_s, 4)) >= 6.0)
    assert rep.saturated is None and np.array_equal(rep.gyr_rad_s, np.clip(np.round(imu.gyr_rad_s, 4), -6.0, 6.0))
    from orientrack.estimators import velocity
    walk = score(estimators.make("smoother").run(rep), truth)[0].inclination_rmse_deg
    monkeypatch.setattr(velocity, "CLIPPED_RATE_RAD_SQRT_S", 1e-9)
    off = score(estimators.make("smoother").run(rep), truth)[0].inclination_rmse_deg
    assert walk < 0.75 * off, (walk, off)
