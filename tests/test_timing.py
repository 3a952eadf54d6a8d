"""Sample timing: which interval a sample's rate covers, made explicit per recording (ImuSeq.sample_timing) and
honoured by every estimator (docs/conventions.md)."""
import dataclasses

import numpy as np
import pytest

from orientrack import estimators
from orientrack.benchmarks.metrics import score
from orientrack.data import quat
from orientrack.benchmarks import sim
from orientrack.data.model import ImuSeq, InputError, Track

FAST = dataclasses.replace(sim.SimSpec().clean(), duration_s=12.0, rate_hz=285.714, rest_start_s=2.0,
                           rest_windows=(), max_rate_rad_s=12.0, rate_bandwidth_hz=2.0, lin_acc_m_s2=0.0)


@pytest.fixture(scope="module")
def fast_rotation():
    """Fast rotation (up to 12 rad/s at 286 Hz), noiseless samples: the simulator's rate k is the mean over
    [t_k, t_k+1]."""
    truth = sim.simulate(FAST, seed=11)[4]
    return truth


def _as(truth, timing: str) -> ImuSeq:
    """The same motion sampled as an IMU of either convention: an end-timed sample k carries the rate over the
    interval that ends at t_k, which is the simulator's rate k - 1."""
    w = truth.gyr_rad_s if timing == "start" else np.concatenate([truth.gyr_rad_s[:1], truth.gyr_rad_s[:-1]])
    return ImuSeq(t_s=truth.t_s, gyr_rad_s=w, acc_m_s2=truth.acc_m_s2, sample_timing=timing)


def test_gyro_integration_is_exact_under_either_convention(fast_rotation):
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    for timing in ("start", "end"):
        tr = estimators.make("gyro").run(_as(fast_rotation, timing))
        e = quat.angle(quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz)))
        e -= e[0]  # the initial tilt comes from the accelerometer
        assert np.degrees(np.abs(e).max()) < 0.05, timing


@pytest.mark.parametrize("name", ["gyro", "ukf", "ukf_bias", "smoother", "smoother_fixed_lag"])
def test_declared_timing_is_honoured(fast_rotation, name):
    """End-timed samples read as zero-order hold lag the motion by one sample: on fast rotation that is degrees;
    read as what they are, the estimate follows the truth."""
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    end = _as(fast_rotation, "end")
    right = score(estimators.make(name).run(end), truth)[0]
    wrong = score(estimators.make(name).run(dataclasses.replace(end, sample_timing="start")), truth)[0]
    assert right.total_rmse_deg < 0.5 * wrong.total_rmse_deg, (right, wrong)
    assert wrong.total_rmse_deg > 0.5


def test_kraft_order_is_kept_where_asked(fast_rotation):
    """ukf with plain=True keeps Kraft's order on an end-timed recording: it propagates with the previous omega, the
    one-sample lag the end-timed step removes."""
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    end = _as(fast_rotation, "end")
    timed = score(estimators.make("ukf").run(end), truth)[0]
    for values in ({"plain": True},):
        kraft = score(estimators.make("ukf", values).run(end), truth)[0]
        assert timed.total_rmse_deg < 0.5 * kraft.total_rmse_deg, (values, timed, kraft)


@pytest.mark.parametrize("name", ["vqf", "vqf_offline", "fusion", "madgwick", "mahony"])
def test_peers_read_a_start_timed_recording_one_sample_later(fast_rotation, name):
    """The peers integrate each sample over the period before it: a start-timed recording reaches them with its rates
    one sample later, so the same motion sampled either way gives them the same track, where the start-timed rates
    read as they are lead the motion by one sample."""
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    start, end = _as(fast_rotation, "start"), _as(fast_rotation, "end")
    # imufusion's start-up wants 3 s at rest, which this motion has not: it starts from the initial window instead
    values = {"startup": False} if name == "fusion" else None
    a, b = estimators.make(name, values).run(start), estimators.make(name, values).run(end)
    assert np.allclose(np.abs(np.sum(a.quat_wxyz * b.quat_wxyz, axis=1)), 1.0, atol=1e-9)
    right = score(a, truth)[0]
    wrong = score(estimators.make(name, values).run(dataclasses.replace(start, sample_timing="end")), truth)[0]
    assert right.total_rmse_deg < 0.5 * wrong.total_rmse_deg, (right, wrong)
    if name != "vqf_offline":  # a stream initialised with the recording reads it the same way
        est = estimators.make(name, values)
        est.initialise(start)
        q = np.array([est.update(t, g, acc) for t, g, acc in zip(start.t_s, start.gyr_rad_s, start.acc_m_s2)])
        assert np.allclose(np.abs(np.sum(q * a.quat_wxyz, axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", ["gyro", "ukf", "ukf_bias"])
def test_streaming_follows_the_initialised_timing(fast_rotation, name):
    """update() after initialise() integrates as run() does, for an end-timed recording."""
    imu = _as(fast_rotation, "end")
    batch = estimators.make(name).run(imu)
    est = estimators.make(name)
    est.initialise(imu.select(imu.t_s <= imu.t_s[0] + est.params.init_s))
    q = np.array([est.update(t, g, a) for t, g, a in zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2)])
    assert np.allclose(np.abs(np.sum(q * batch.quat_wxyz, axis=1)), 1.0, atol=1e-12)


def test_unknown_timing_is_an_error():
    with pytest.raises(InputError, match="sample_timing"):
        ImuSeq(t_s=np.arange(3.0), gyr_rad_s=np.zeros((3, 3)), acc_m_s2=np.ones((3, 3)), sample_timing="middle")


@pytest.fixture(scope="module")
def violent():
    """Fast rotation (up to 10 rad/s) with large linear acceleration (6 m/s^2 RMS), 286 Hz, 60 s: gyro noise and a
    bias random walk, so plain integration drifts; the fusion must not add error on top."""
    return sim.violent_si(lin_acc_m_s2=6.0)


@pytest.mark.parametrize("name", ["ukf", "ukf_bias", "smoother", "smoother_fixed_lag"])
def test_fusion_is_never_worse_than_the_gyro_alone(violent, name):
    """The floor for every fusing estimator: no worse than plain integration with the rest bias (gyro)."""
    imu, truth = violent
    floor = score(estimators.make("gyro").run(imu), truth)[0]
    s = score(estimators.make(name).run(imu), truth)[0]
    assert floor.total_rmse_deg > 1.0  # the gyro alone does drift here
    assert s.total_rmse_deg <= floor.total_rmse_deg, (s, floor)


def test_gyro_holds_the_orientation_where_the_rate_is_unknown():
    """A frozen spell (gyr_valid False) holds the orientation, batch and streamed alike, whatever the frozen
    channels read and whatever the rest bias is (it is not integrated as -bias over the spell)."""
    rate, n = 100.0, 600
    t = np.arange(n) / rate
    gyr = np.tile([0.0, 0.0, 0.5], (n, 1))
    gyr[:150] = [0.0, 0.0, 0.01]  # the initial rest: a bias of 0.01 rad/s about z
    spell = (t >= 3.0) & (t < 4.0)
    gyr[spell] = [1.5, -2.0, 3.0]  # what a frozen sensor reports
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    imu = ImuSeq(t_s=t, gyr_rad_s=gyr, acc_m_s2=acc, gyr_valid=~spell, sample_timing="end")
    batch = estimators.make("gyro").run(imu).quat_wxyz
    est = estimators.make("gyro")
    est.initialise(imu.select(t <= 1.0))
    streamed = np.array([est.update(tk, g, a, gyr_valid=bool(v)) for tk, g, a, v in zip(t, gyr, acc, ~spell)])
    assert np.allclose(np.abs(np.sum(batch * streamed, axis=1)), 1.0, atol=1e-12)
    inside = np.flatnonzero(spell)
    held = quat.angle(quat.mul(batch[inside], quat.conj(batch[inside[0] - 1])))
    assert np.degrees(held.max()) < 1e-9  # no rotation at all inside the spell
    after = quat.angle(quat.mul(batch[inside[-1] + 51], quat.conj(batch[inside[-1]])))
    assert abs(after - 0.51 * 0.49) < 1e-6  # 51 samples of (0.5 - 0.01) rad/s again after it


@pytest.mark.parametrize("name", ["smoother", "smoother_fixed_lag"])
@pytest.mark.parametrize("key_dt", [0.1, 0.2, 0.4])
def test_keyframe_spacing_keeps_the_integration_exact(fast_rotation, name, key_dt):
    """Noiseless samples of fast rotation (a turn per 0.5 s): the smoothers follow the truth whatever the keyframe
    spacing, so the preintegration over a keyframe interval is as exact as stepping the samples one by one."""
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    tr = estimators.make(name, {"key_dt_s": key_dt}).run(_as(fast_rotation, "start"))
    err = quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz))  # world frame: the heading's gauge is a constant
    e = quat.angle(quat.mul(err, quat.conj(err[0])))
    assert np.degrees(e.max()) < 0.1, np.degrees(e.max())


def _spin_about_horizontal_axis(rate_hz=285.714, spin_rad_s=8.0, sub=16):
    """A sustained turn about a horizontal body axis (x, up to spin_rad_s, between rests) sampled by an IMU that
    averages each interval it covers: end-timed rates and specific forces (the mean over the interval that ends at
    each stamp, from sub sub-steps), and the truth at the stamps."""
    def ramp(s):  # the integral of the smooth step 3 s^2 - 2 s^3 from 0 to s (clipped to [0, 1])
        s = np.clip(s, 0.0, 1.0)
        return s ** 3 - s ** 4 / 2

    def angle(t):  # the rate's integral: 2 s rest, 1 s up, 12 s of spin, 1 s down, 2 s rest
        u = np.clip(t - 15.0, 0.0, 1.0)
        return spin_rad_s * (ramp(t - 2.0) + np.clip(t - 3.0, 0.0, 12.0) + u - ramp(u))

    dt = 1.0 / rate_hz
    t = np.arange(0.0, 18.0, dt)
    x = np.array([1.0, 0.0, 0.0])
    q = quat.exp(angle(t)[:, None] * x)
    gyr = np.r_[0.0, np.diff(angle(t)) / dt][:, None] * x  # the mean rate over each interval ending at a stamp
    ts = t[:, None] - dt + dt * (np.arange(sub) + 0.5) / sub  # sub-step midpoints of the interval before each stamp
    g_b = quat.rotate(quat.conj(quat.exp(angle(ts)[..., None] * x)), np.array([0.0, 0.0, 9.81]))
    imu = ImuSeq(t_s=t, gyr_rad_s=gyr, acc_m_s2=g_b.mean(axis=1), sample_timing="end")
    return imu, Track(t_s=t, quat_wxyz=q), spin_rad_s * dt


def test_velocity_model_takes_the_specific_force_where_its_sample_is():
    """An IMU that averages each interval measures the specific force of the interval's middle, where the velocity
    model's exact preintegration takes it: through a sustained turn the estimate's tilt about the turn's axis stays
    within 15 % of the turn over half a sample (0.8 deg at 8 rad/s and 286 Hz; the tilt that taking it at the
    interval's start or end would cost)."""
    imu, truth, step_rad = _spin_about_horizontal_axis()
    tr = estimators.make("smoother").run(imu)
    e = quat.log(quat.mul(tr.quat_wxyz, quat.conj(truth.quat_wxyz)))  # world frame
    spin = (truth.t_s > 6.0) & (truth.t_s < 14.0)
    tilt = float(np.degrees(np.mean(e[spin, 0])))  # about world x, the turn's axis
    assert abs(tilt) < 0.15 * np.degrees(step_rad / 2), tilt


def test_an_si_csv_states_a_start_timed_sensor(fast_rotation, tmp_path, capsys):
    """An SI CSV whose samples start their interval says so in a comment line before its header; track, a live
    stream and replay read it so, and the file without that line is read (as documented) as end-timed."""
    from orientrack.benchmarks import live, replay
    from orientrack.benchmarks.cli import track_main
    from orientrack.data.imu_csv import read_imu_csv, read_track, write_imu_csv, write_track
    start = _as(fast_rotation, "start")
    truth = Track(t_s=fast_rotation.t_s, quat_wxyz=fast_rotation.quat_wxyz)
    f, t = tmp_path / "start.csv", tmp_path / "truth.csv"
    write_imu_csv(f, start)
    write_track(t, truth)
    assert f.read_text().startswith("# sample_timing = start\nt_s,")
    back = read_imu_csv(f)
    assert back.sample_timing == "start" and np.allclose(back.gyr_rad_s, start.gyr_rad_s, atol=1e-9, rtol=0)
    want = estimators.make("ukf").run(start)
    assert track_main([str(f), "--estimator", "ukf", "--out", str(tmp_path / "a.csv"), "--truth", str(t)]) == 0
    assert "(sample_timing = start)" in capsys.readouterr().out
    got = read_track(tmp_path / "a.csv")
    assert np.allclose(np.abs(np.sum(got.quat_wxyz * want.quat_wxyz, axis=1)), 1.0, atol=1e-9)
    unstated = tmp_path / "unstated.csv"
    unstated.write_text(f.read_text().split("\n", 1)[1])
    assert read_imu_csv(unstated).sample_timing == "end"
    wrong = score(estimators.make("ukf").run(read_imu_csv(unstated)), truth)[0]
    assert score(got, truth)[0].total_rmse_deg < 0.5 * wrong.total_rmse_deg

    sent, rows = [], []
    replay.replay(back, sent.append, speed=1e9)
    assert sent[0].startswith("# sample_timing = start\nt_s,")
    live.stream(estimators.make("ukf"), "".join(sent).splitlines(), rows.append)
    q = np.loadtxt(rows[1:], delimiter=",")[:, 1:]
    assert np.allclose(np.abs(np.sum(q * want.quat_wxyz, axis=1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("preamble, message, live_message", [
    ("# sample_timing = middle\n", "line 1: sample_timing must be one of end, start, got 'middle'", "line 1: "),
    ("# recorded on a phone\n# sampel_timing = start\n", "line 2: unknown setting 'sampel_timing'", "line 2: "),
    ("# sample_timing = start\n# the end\n", "no header line after its 2 comment lines", "line 3 must be the header"),
])
def test_an_si_csv_comment_line_that_is_wrong_is_an_error(tmp_path, preamble, message, live_message):
    from orientrack.benchmarks import live
    from orientrack.data.imu_csv import read_imu_csv
    from orientrack.data.io import IMU_CSV_HEADER
    body = "" if "the end" in preamble else IMU_CSV_HEADER + "\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n"
    f = tmp_path / "r.csv"
    f.write_text(preamble + body)
    with pytest.raises(InputError, match=message.replace("(", r"\(").replace(")", r"\)")):
        read_imu_csv(f)
    with pytest.raises(InputError, match=live_message):
        live.stream(estimators.make("gyro"), (preamble + body).splitlines(), lambda s: None)
