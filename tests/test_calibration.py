"""Calibration learned from data: fit recovery, the honesty rule, rest and frozen-gyro detection, clock offset."""
import dataclasses

import numpy as np
import pytest

from orientrack.calibration import fit as cfit
from orientrack.calibration import model as cm
from orientrack.calibration import pipeline, select
from orientrack.calibration.clock import estimate_offset
from conftest import SHORT
from orientrack.data.model import intervals
from orientrack.benchmarks import sim
from orientrack.data import quat
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot


@pytest.fixture(scope="module")
def fit_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("fit")
    # linear acceleration is what the robust fit has to see through; 0.1 m/s^2 RMS keeps its bias below the test
    # tolerance (with 0.5 m/s^2 the accelerometer misalignment comes out about 0.009 off)
    spec = dataclasses.replace(SHORT, duration_s=30.0, misalignment_rad=0.01, lin_acc_m_s2=0.1)
    sim.generate(root, n_datasets=3, seed=21, spec=spec)
    return root, spec


def test_fit_recovers_known_scales_offsets_and_misalignment(fit_root):
    root, spec = fit_root
    calib = cfit.fit(DataRoot(root), [1, 2, 3])
    truth = sim.load_truth(root, 1)
    assert np.allclose(calib.acc_counts_per_g, spec.acc_counts_per_g, rtol=0.005)
    assert np.allclose(calib.acc_offset_counts, spec.acc_offset_counts, atol=0.5)
    assert np.allclose(calib.gyr_counts_per_rad_s, spec.gyr_counts_per_rad_s, rtol=0.005)
    # both the simulator's and the model's misalignment matrices have a unit diagonal
    assert np.abs(np.asarray(calib.acc_misalignment) - truth.acc_misalignment).max() < 0.004
    assert np.abs(np.asarray(calib.gyr_misalignment) - truth.gyr_misalignment).max() < 0.002
    # and it beats the datasheet: calibrated specific force at rest is 1 g on every axis orientation
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(root).imu_path(2)), calib)
    assert abs(np.linalg.norm(imu.acc_m_s2[imu.rest], axis=1).mean() - 9.80665) < 0.05
    # a fitted rig's scales are learned: it states none of the datasheet seed's scale tolerances
    assert calib.gyr_scale_std == 0.0 and calib.acc_scale_std == 0.0
    assert imu.gyr_scale_std == 0.0 and imu.acc_scale_std == 0.0


def test_gyro_gains_survive_noisy_truth(tmp_path):
    """Vicon noise enters the window-rate fit's regressor and biases the gains low (errors in variables); the
    integrated-rotation refinement puts the truth only in the residual and recovers them."""
    spec = dataclasses.replace(SHORT, duration_s=30.0, misalignment_rad=0.01, lin_acc_m_s2=0.1,
                               vicon_noise_rad=0.005)
    sim.generate(tmp_path, n_datasets=3, seed=21, spec=spec)
    truth = sim.load_truth(tmp_path, 1)
    rel = {}
    for refine in (False, True):
        c = cfit.fit(DataRoot(tmp_path), [1, 2, 3], refine=refine)
        rel[refine] = np.asarray(c.gyr_counts_per_rad_s) / np.asarray(spec.gyr_counts_per_rad_s) - 1.0
    assert rel[False].max() < -0.02  # measured -3 to -5 %: the effect the refinement exists for
    assert np.abs(rel[True]).max() < 0.004  # measured 0.2 %
    assert np.abs(np.asarray(c.gyr_misalignment) - truth.gyr_misalignment).max() < 0.003
    assert "->" in c.source["gyr_refined"]


def test_rig_file_round_trips(tmp_path):
    c = cm.RigCalibration.from_toml(select.RIG_FILE)
    p = tmp_path / "r.toml"
    p.write_text(c.to_toml())
    assert cm.RigCalibration.from_toml(p) == c


def test_committed_rig_file_has_learned_values():
    c = cm.RigCalibration.from_toml(select.RIG_FILE)
    assert 100 < min(c.acc_counts_per_g) and max(c.acc_counts_per_g) < 108
    assert c.source["datasets"] == "1,2,3,4,5,6,7,8,9"


def test_honesty_rule_loo_never_fits_on_the_scored_dataset(fit_root, monkeypatch):
    root, _ = fit_root
    seen = []
    real_fit = cfit.fit

    def spy(r, datasets, *a, **k):
        seen.append(list(datasets))
        return real_fit(r, datasets, *a, **k)

    monkeypatch.setattr(cfit, "fit", spy)
    args = select.provider_args("loo", DataRoot(root), [1, 2, 3])
    for n in (1, 2, 3):
        assert n not in args["loo"][n]["trained_on"]
        calib_for, _ = select.provider_from_args("loo", DataRoot(root), **args)
        assert calib_for(n).source["datasets"] == ",".join(str(m) for m in (1, 2, 3) if m != n)
    assert all(len(s) == 2 for s in seen)


def test_rest_detection_finds_the_simulated_rest_windows(sim_root):
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)
    truth = sim.load_truth(sim_root, 1)
    found = intervals(imu.rest, imu.t_s)
    for a, b in truth.rest_windows:
        inside = [(x, y) for x, y in found if x < b and y > a]
        assert inside, f"rest window {a - imu.t_s[0]:.1f}-{b - imu.t_s[0]:.1f} s not found"
        overlap = sum(min(y, b) - max(x, a) for x, y in inside)
        assert overlap > 0.6 * (b - a)
    moving = ~np.any([(imu.t_s >= a - 0.5) & (imu.t_s <= b + 0.5) for a, b in truth.rest_windows], axis=0)
    assert imu.rest[moving].mean() < 0.05  # hardly any false rest while moving


def test_frozen_gyro_is_found_and_treated_as_unknown(tmp_path):
    spec = dataclasses.replace(SHORT, gyro_freeze=((8.0, 2.0),))
    sim.generate(tmp_path, n_datasets=1, seed=5, spec=spec)
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(tmp_path).imu_path(1)), cm.SEED)
    t = imu.t_s - imu.t_s[0]
    frozen = ~imu.gyr_valid
    assert frozen[(t > 8.1) & (t < 9.9)].all()
    assert not frozen[(t < 7.5) | (t > 10.5)].any()
    assert np.all(imu.gyr_rad_s[frozen] == 0.0)
    assert any("frozen gyro" in f for f in imu.faults)


def test_clock_offset_is_recovered(sim_root):
    root = DataRoot(sim_root)
    imu = pipeline.calibrate_raw(read_imu_raw(root.imu_path(1)), cm.SEED)
    gt, _ = vicon_track(read_vicon(root.vicon_path(1)))
    off = estimate_offset(imu, gt)
    assert off == pytest.approx(sim.SimSpec().vicon_clock_offset_s, abs=0.004)
    # the sign convention (truth clock minus IMU clock): the truth moved into the IMU clock is the simulated truth at
    # the IMU stamps; the opposite sign would be 2 x 15 ms late at up to 2.5 rad/s (about 4 deg)
    truth, g = sim.load_truth(root.root, 1), gt.in_imu_clock(off)
    m = (truth.t_s > g.t_s[0]) & (truth.t_s < g.t_s[-1])
    err = quat.log(quat.mul(quat.conj(truth.quat_wxyz[m]), quat.slerp(g.t_s, g.quat_wxyz, truth.t_s[m])))
    assert np.degrees(np.linalg.norm(err, axis=1)).max() < 1.0


def test_calibrate_fit_cli(fit_root, tmp_path, capsys):
    from orientrack.calibration.cli import calibrate_main
    root, _ = fit_root
    out = tmp_path / "rig.toml"
    assert calibrate_main(["fit", "--data-root", str(root), "--datasets", "1-3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "acc x" in text and "gyr z" in text and "clock offsets" in text
    assert cm.RigCalibration.from_toml(out).source["datasets"] == "1,2,3"
    assert calibrate_main(["fit", "--data-root", str(root), "--datasets", "1-3", "--out", str(out)]) == 2
