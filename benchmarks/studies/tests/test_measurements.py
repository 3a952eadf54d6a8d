"""The measurement studies behind docs/results.md: each runs on simulated data and says what it measures."""

import cv2
import numpy as np
import pytest

from orientrack import estimators
from orientrack.data import quat
from orientrack.panorama.render import procedural_texture
from orientrack.data.imu_csv import write_track
from orientrack.data.model import Track


def test_motion_bias_recovers_a_bias_change_and_scale_errors():
    from orientrack.benchmarks.studies.motion_bias import motion_bias
    s, b, c = np.array([0.002, -0.003, 0.004]), np.array([0.01, -0.02, 0.005]), np.array([0.002, -0.001, 0.0015])
    imu, truth, moving = _motion_bias_recording(s, b, c)
    m = motion_bias(imu, truth, moving, 2.0)
    np.testing.assert_allclose(m.rest_rad_s, b, atol=1e-6)
    np.testing.assert_allclose(m.change_rad_s, c, atol=5e-5)
    np.testing.assert_allclose(m.scale_error, s, atol=3e-4)
    assert m.n_rest >= 8 and m.n_motion >= 15
    # coupled axes: found as such, the scales as before
    k = np.array([0.003, -0.002, 0.0025])
    mk = motion_bias(*_motion_bias_recording(s, b, c, coupling=k), 2.0)
    np.testing.assert_allclose(mk.coupling, k, atol=3e-4)
    np.testing.assert_allclose(mk.scale_error, s, atol=3e-4)
    assert np.abs(m.coupling).max() < 3e-4
    # without any change or scale error there is none to find, whatever the rest bias
    m0 = motion_bias(*_motion_bias_recording(np.zeros(3), b, np.zeros(3)), 2.0)
    assert np.abs(m0.change_rad_s).max() < 2e-5 and np.abs(m0.scale_error).max() < 2e-4
    assert np.abs(m0.coupling).max() < 2e-4
    assert abs(m0.coning_vertical_rad_s) < 1e-3


def test_motion_bias_correction_undoes_the_measured_errors():
    """The gyro with M and the bias change undone reads the true rate plus the rest bias: integrated, it follows the
    truth where the recorded gyro drifts."""
    from orientrack.benchmarks.studies.motion_bias import corrected_imu, motion_bias
    b = np.array([0.01, -0.02, 0.005])
    imu, truth, moving = _motion_bias_recording([0.004, -0.003, 0.005], b, [0.002, -0.001, 0.0015],
                                                coupling=(0.003, -0.002, 0.0025))
    m = motion_bias(imu, truth, moving, 2.0)
    clean, _, _ = _motion_bias_recording(np.zeros(3), b, np.zeros(3))
    fixed = corrected_imu(imu, m, moving)
    assert np.abs(imu.gyr_rad_s - clean.gyr_rad_s).max() > 5e-3
    assert np.abs(fixed.gyr_rad_s - clean.gyr_rad_s).max() < 5e-4
    only_m = corrected_imu(imu, m, moving, change=False)
    np.testing.assert_allclose(only_m.gyr_rad_s - fixed.gyr_rad_s, np.outer(moving, m.change_rad_s), atol=1e-12)
    np.testing.assert_array_equal(corrected_imu(imu, m, moving, False, False).gyr_rad_s, imu.gyr_rad_s)


def test_motion_bias_cli_on_broad_trials(broad_sim, sim_root, capsys):
    from orientrack.benchmarks.studies import motion_bias
    args = ["--data-root", str(broad_sim), "--datasets", "1", "--bias-rw", "1e-5"]
    assert motion_bias.main([*args, "--window-s", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "| 1 | " in out and "smoother's change, bias rw 1e-05" in out and "n/a" not in out
    assert "With the measured gyro errors undone" not in out
    assert motion_bias.main([*args, "--window-s", "0.5", "--bound"]) == 0
    out = capsys.readouterr().out.split("With the measured gyro errors undone")[1]
    assert "vqf_offline, M and the change undone" in out and "**mean of 1**" in out
    row = next(line for line in out.splitlines() if line.startswith("| 1 | "))
    cells = [c.split(" / ") for c in row.strip("| ").split(" | ")[1:]]
    assert len(cells) == 6 and all(0.0 <= float(x) < 20.0 for c in cells for x in c)
    assert motion_bias.main(args) == 0  # 2 s windows: too few at rest in the simulated trial, said in its row
    assert "| 1 | n/a: 2 rest and 7 motion windows of 2 s" in capsys.readouterr().out
    for bad, msg in ((["--window-s", "0"], "--window-s"), (["--bias-rw", "x"], "--bias-rw"),
                     (["--datasets", "9"], "--datasets")):
        assert motion_bias.main(["--data-root", str(broad_sim), *bad]) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err
    assert motion_bias.main(["--data-root", str(sim_root)]) == 2
    assert "not a folder of BROAD trials" in capsys.readouterr().err


def test_truth_lag_splits_inclination_into_slow_and_fast_parts():
    """A world-frame tilt error of 0.5 deg held constant plus 0.3 deg swinging at 5 Hz about another horizontal
    axis splits into 0.5 deg slow and 0.3 / sqrt(2) fast, whatever the truth does meanwhile."""
    from orientrack.benchmarks.studies import truth_lag
    from orientrack.data import quat
    t = np.arange(0, 20, 0.005)
    q_gt = quat.exp(np.stack([np.sin(1.3 * t), 0.5 * np.cos(0.7 * t), 2.0 * np.sin(0.2 * t)], axis=1))
    a = np.radians(0.5) * np.ones_like(t)
    b = np.radians(0.3) * np.sin(2 * np.pi * 5 * t)
    e_w = quat.exp(np.stack([a, b, np.zeros_like(t)], axis=1))
    est = Track(t_s=t, quat_wxyz=quat.mul(e_w, q_gt), name="est")
    truth = Track(t_s=t, quat_wxyz=q_gt, name="truth")
    slow, fast = truth_lag.inclination_bands(est, truth, 0.0, 2.0)
    assert slow == pytest.approx(0.5, abs=0.005) and fast == pytest.approx(0.3 / np.sqrt(2), abs=0.005)
    incl = truth_lag.shifted_scores(est, truth, [0.0])[0][0]
    assert incl ** 2 == pytest.approx(slow ** 2 + fast ** 2, rel=0.01)


def test_truth_lag_finds_a_track_half_a_sample_late(tmp_path, capsys):
    """A track that is the truth half a sample late scores best paired with the truth half a sample earlier; the
    command reads a bench folder's runs and says what is wrong with a bad one in one line."""
    from orientrack.benchmarks.studies import truth_lag
    from orientrack.data import quat
    t = np.arange(0, 20, 0.01)
    w = np.stack([np.sin(3 * t), np.cos(2 * t), 0.5 * np.sin(5 * t)], axis=1) * 3.0
    q = [np.array([1.0, 0, 0, 0])]
    for k in range(len(t) - 1):
        q.append(quat.mul(q[-1], quat.exp(w[k] * 0.01)))
    q = np.array(q)
    truth = Track(t_s=t, quat_wxyz=q, name="truth")
    late = Track(t_s=t, quat_wxyz=quat.slerp(t, q, np.clip(t - 0.005, 0, None)), name="late")
    scores = truth_lag.shifted_scores(late, truth, [-0.5, 0.0, 0.5, 1.0])
    assert int(np.argmin([s[1] for s in scores])) == 2 and scores[2][1] < 0.05 * scores[1][1]  # slerped twice
    for n, track in ((1, late), (2, truth)):
        d = tmp_path / "run" / "runs" / f"{n}-est"
        d.mkdir(parents=True)
        write_track(d / "track.tum", track)
        write_track(d / "truth.tum", truth)
    assert truth_lag.main([str(tmp_path / "run"), "--shifts", "0,0.5"]) == 0
    out = capsys.readouterr().out
    assert "| est |" in out and "1: +0.5, 2: +0" in out and "slow (averaged over 2 s) / fast" in out
    for bad, msg in (([str(tmp_path / "run"), "--shifts", "x"], "--shifts"),
                     ([str(tmp_path / "run"), "--estimators", "nope"], "--estimators"),
                     ([str(tmp_path / "run"), "--slow-s", "0"], "--slow-s"),
                     ([str(tmp_path)], "no runs/N-EST")):
        assert truth_lag.main(bad) == 2
        err = capsys.readouterr().err
        assert msg in err and "Traceback" not in err


def test_clipping_benchmark_smoke(capsys):
    """The clipping benchmark behind docs/results.md runs on its simulated recording: a row as recorded and, per full
    scale, one as read, one repaired and (--live) one streamed; bad full scales are a one-line error, exit 2."""
    from orientrack.benchmarks.studies import clipping
    assert clipping.main(["--estimators", "gyro", "--acc-full-scale-g", "2", "--gyr-full-scale-dps", "300",
                          "--live"]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| simulated")]
    assert [r.split(" | ")[3] for r in rows] == ["as recorded", "as read", "repaired", "live", "repaired (as read)",
                                                 "no rate"]
    assert clipping.main(["--acc-full-scale-g", "-1"]) == 2
    assert "--acc-full-scale-g" in capsys.readouterr().err


def test_gyro_units_benchmark_smoke(tmp_path, capsys):
    """The gyro-unit benchmark behind docs/results.md runs on its simulated recordings: no recording in rad/s, nor
    with a wrong channel map or sign, is noted as deg/s, and some in deg/s are; a folder without recordings is a
    one-line error, exit 2."""
    from orientrack.benchmarks.studies import gyro_units
    assert gyro_units.main([]) == 0
    rows = {r.split(" | ")[0][2:]: r.split(" | ") for r in capsys.readouterr().out.splitlines() if r.startswith("| rad")
            or r.startswith("| deg")}
    assert rows["rad/s"][1:3] == ["5", "0"] and rows["rad/s, a wrong channel map or sign"][1:3] == ["235", "0"]
    assert int(rows["deg/s"][2]) >= 1
    assert gyro_units.main(["--data-root", str(tmp_path)]) == 2
    assert "--data-root" in capsys.readouterr().err


def test_spells_diagnostic_smoke(tmp_path, capsys):
    """The frozen-gyro diagnostic behind docs/results.md runs on simulated data with a spell: one row for it, the
    acc-only window among those asked for; a bad window list is a one-line error, exit 2."""
    from orientrack.benchmarks.studies import spells
    from orientrack.benchmarks import sim
    spec = sim.SimSpec(duration_s=20.0, rest_windows=((12.0, 1.5),), gyro_freeze=((8.0, 1.0),))
    root = sim.generate(tmp_path / "sim", n_datasets=2, seed=3, spec=spec)
    assert spells.main(["--data-root", str(root), "--datasets", "1", "--windows", "0.05,0.2"]) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| 1 |")]
    assert len(rows) == 2 and rows[0].count("%") == 5 and ("(w 0.05)" in rows[0] or "(w 0.2)" in rows[0]), rows
    steps = rows[1].strip("| ").split(" | ")[1:]  # the heading step across the spell, one per output
    assert len(steps) == 5 and all(np.isfinite(float(x)) for x in steps), rows
    assert spells.main(["--data-root", str(root), "--windows", "0,1"]) == 2
    assert "--windows" in capsys.readouterr().err


def test_acc_only_tilt_is_the_trailing_mean_direction():
    from orientrack.benchmarks.studies.spells import acc_only_tilt
    from orientrack.data import quat
    rng = np.random.default_rng(2)
    t = np.arange(40) * 0.01
    acc = rng.normal(size=(40, 3)) + [0.0, 0.0, 9.8]
    q = acc_only_tilt(t, acc, 0.025)  # the trailing 0.025 s holds this sample and the two before it
    for k in (0, 1, 2, 17, 39):
        m = acc[max(0, k - 2):k + 1].mean(axis=0)
        up_b = quat.rotate(quat.conj(q[k]), np.array([0.0, 0.0, 1.0]))  # world up seen in the body frame
        assert np.allclose(up_b, m / np.linalg.norm(m), atol=1e-12)


def test_heading_step_is_the_jump_across_the_spell():
    from orientrack.benchmarks.studies.spells import heading_step
    t = np.arange(0, 10, 0.01)
    h = np.radians(np.where(t < 5.0, 1.0, -2.5) + 0.1 * np.sin(40 * np.pi * t))  # noise averages out in 1 s
    assert heading_step(t, h, 4.0, 5.5) == pytest.approx(-3.5, abs=0.01)
    assert np.isnan(heading_step(t, h, 0.05, 1.0))  # nothing scored before it


def test_speed_smoke_with_parameter_variants(capsys):
    """benchmarks.speed times one estimator in two settings side by side ('name[key=value;...]', values as TOML or
    plain strings); an unknown parameter is a one-line error, exit 2."""
    from orientrack.benchmarks.studies import speed
    assert estimators.split_entries('gyro,a[x=1,2;y="b"],c') == ["gyro", 'a[x=1,2;y="b"]', "c"]
    assert estimators.parse_entry('smoother_fixed_lag[output=filtered;delay_s=0.5]') == (
        "smoother_fixed_lag", {"output": "filtered", "delay_s": 0.5})
    assert speed.main(["--duration-s", "3", "--repeat", "1", "--no-memory",
                       "--estimators", 'gyro,ukf,ukf[acc_noise_m_s2=2.4]']) == 0
    rows = [r for r in capsys.readouterr().out.splitlines() if r.startswith("| ukf")]
    assert [r.split(" | ")[0] for r in rows] == ["| ukf", "| ukf[acc_noise_m_s2=2.4]"]
    assert speed.main(["--estimators", "ukf[bogus=1]"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and err.count("\n") == 1


def test_rendered_stream_cache_key_follows_its_inputs():
    """panorama_report renders a stream again when the trajectory, texture or frame rate it followed changed
    (a cleaned Vicon track must not be scored against frames rendered along the old one)."""
    from orientrack.benchmarks.studies.panorama_report import render_key
    t = np.arange(50) * 0.01
    q = quat.exp(np.outer(t, [0.0, 0.0, 1.0]))
    tex = procedural_texture(64, 32)
    k = render_key(Track(t_s=t, quat_wxyz=q), tex, 15.0)
    assert k == render_key(Track(t_s=t.copy(), quat_wxyz=q.copy()), tex.copy(), 15.0)
    q2 = q.copy()
    q2[20] = quat.mul(q[20], quat.exp(np.radians([15.0, 0.0, 0.0])))
    tex2 = tex.copy()
    tex2[0, 0] = 255 - tex2[0, 0]
    others = {render_key(Track(t_s=t, quat_wxyz=q2), tex, 15.0), render_key(Track(t_s=t + 0.02, quat_wxyz=q), tex, 15.0),
              render_key(Track(t_s=t, quat_wxyz=q), tex2, 15.0), render_key(Track(t_s=t, quat_wxyz=q), tex, 10.0)}
    assert k not in others and len(others) == 4


@pytest.mark.parametrize("args, msg", [(["--datasets", "0"], "--datasets"), (["--png-datasets", "x"], "--png-datasets"),
                                       (["--texture", "nope.jpg"], "nope.jpg: no such file"),
                                       (["--estimators", "ukf,smoother[nope=1]"], "unknown parameter 'nope'"),
                                       (["--png-estimators", "gyro"], "--png-estimators")])
def test_panorama_report_bad_arguments_exit_2_one_line(sim_root, tmp_path, capsys, args, msg):
    from orientrack.benchmarks.studies.panorama_report import main
    tex = tmp_path / "t.png"
    cv2.imwrite(str(tex), procedural_texture(64, 32))
    rc = main(["--data-root", str(sim_root), "--texture", str(tex), "--out", str(tmp_path / "p.md"),
               "--cam-dir", str(tmp_path / "cam"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and msg in err and err.count("\n") == 1, err
    assert not (tmp_path / "p.md").exists()


def _motion_bias_recording(scale_err, b_rest, change, rate_hz=200.0, seed=3, coupling=(0.0, 0.0, 0.0)):
    """60 s: rest, 40 s of smooth three-axis turning, rest. The truth integrates the true rate exactly (each sample
    over the interval that ends at it); the gyro reads (I + M) times it, M with diagonal scale_err and the symmetric
    off-diagonal coupling (xy, xz, yz), plus b_rest, plus change while moving."""
    from orientrack.data.model import ImuSeq
    from orientrack.estimators.base import end_timed
    from orientrack.estimators.kernels import dead_reckon
    rng = np.random.default_rng(seed)
    t = np.arange(int(60 * rate_hz) + 1) / rate_hz
    moving = (t > 10.0) & (t < 50.0)
    env = np.clip(np.minimum(t - 10.0, 50.0 - t), 0.0, 1.0)
    f, ph = rng.uniform(0.1, 0.6, (3, 3)), rng.uniform(0, 2 * np.pi, (3, 3))
    w = np.stack([np.sin(2 * np.pi * f[a] * t[:, None] + ph[a]).sum(axis=1) for a in range(3)], axis=1) * 0.6
    w *= env[:, None]
    q = dead_reckon(t, np.ascontiguousarray(end_timed(w)), np.zeros_like(w), np.array([1.0, 0.0, 0.0, 0.0]))
    cxy, cxz, cyz = coupling
    M = np.diag(np.asarray(scale_err, float)) + np.array([[0.0, cxy, cxz], [cxy, 0.0, cyz], [cxz, cyz, 0.0]])
    gyr = w @ (np.eye(3) + M).T + np.asarray(b_rest) + np.outer(moving, change)
    acc = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    imu = ImuSeq(t_s=t, gyr_rad_s=gyr, acc_m_s2=acc, name="motion_bias_sim")
    return imu, Track(t_s=t, quat_wxyz=q, name="truth"), moving


def test_block_mean_averages_each_block_at_its_last_stamp():
    from orientrack.benchmarks.studies.low_rate import block_mean
    from orientrack.data.model import ImuSeq
    t = np.arange(10) * 0.01
    imu = ImuSeq(t_s=t, gyr_rad_s=np.column_stack([t, -t, 2 * t]), acc_m_s2=np.tile([0.0, 0.0, 9.81], (10, 1)))
    mask = np.ones(10, bool)
    mask[4] = False
    low, m = block_mean(imu, mask, 3)  # 3 blocks, the 10th sample dropped
    assert np.allclose(low.t_s, [0.02, 0.05, 0.08])
    assert np.allclose(low.gyr_rad_s[:, 0], [0.01, 0.04, 0.07]) and np.allclose(low.gyr_rad_s[:, 2], [0.02, 0.08, 0.14])
    assert m.tolist() == [True, False, True] and low.sample_timing == "end"


def test_low_rate_study_smoke(broad_sim, sim_root, tmp_path, capsys):
    """Every row at each rate and on the ESE650-format root, our estimators also by zero-order hold alone, scored
    against vqf_offline."""
    from orientrack.benchmarks.studies import low_rate
    out = tmp_path / "low.md"
    assert low_rate.main(["--broad", str(broad_sim), "--ese650", str(sim_root), "--factors", "1,4", "--estimators",
                          "gyro", "--jobs", "1", "--out", str(out)]) == 0
    md = out.read_text()
    assert "| gyro zoh |" in md and "| vqf_offline | " in md and "BROAD 71.4 Hz" in md and "ESE650:" in md
    assert "vqf_offline zoh" not in md  # a peer runs as read only
    row = next(r for r in md.splitlines() if r.startswith("| vqf_offline |"))
    assert row.count("1.000 / 1.000") == 3  # the reference's cost is 1 on each set
    assert low_rate.main(["--broad", str(broad_sim), "--factors", "0"]) == 2
    assert "--factors" in capsys.readouterr().err
