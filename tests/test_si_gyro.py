"""An SI IMU's gyro correction learned from its recordings without truth (calibration/si_gyro.py, ``calibrate
gyro``): recovered on simulated recordings that share a gyro matrix, applied identically by bench, track and live
tracking, never taken from the scored trial under leave-one-out (only from it under self, and only from its past
under causal), and bad files refused in one line."""
import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from orientrack.benchmarks.cli import bench_main, track_main
from orientrack.calibration import sim, si_gyro
from orientrack.calibration.cli import calibrate_main
from orientrack.data.io import open_root, read_broad, read_track, write_imu_csv
from orientrack.data.model import InputError

# the simulated IMU's gyro reads (I + M) times the rate: scales +1.0, -0.6, +1.2 %, xz coupling +0.4 %
M = np.array([[0.010, 0.0, 0.004], [0.0, -0.006, 0.0], [0.004, 0.0, 0.012]])


@pytest.fixture(scope="module")
def skewed(tmp_path_factory):
    """Three simulated BROAD trials of 60 s (noise, bias walk, linear acceleration, a still spell every 15 s) of one
    IMU whose gyro reads (I + M) w."""
    spec = dataclasses.replace(sim.BROAD_SPEC, duration_s=60.0, rest_windows=((15.0, 2.0), (30.0, 2.0), (45.0, 2.0)))
    return sim.generate_broad(tmp_path_factory.mktemp("skewed"), n_trials=3, seed=11, spec=spec,
                              gyr_matrix=np.eye(3) + M)


def test_calibrate_gyro_recovers_the_shared_matrix(skewed, tmp_path, capsys):
    """The mean of the three recordings' fits is closer to (I + M)^-1 than a single recording's fit is on average
    and removes more than half of the gyro's error (worst entry 1.2 %; each 60 s fit is shrunk towards the identity
    by its prior where its rotation tells little), and the file it writes reads back to the same matrix."""
    out = tmp_path / "gyro.toml"
    assert calibrate_main(["gyro", str(skewed), "--jobs", "2", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "3 SI recording(s)" in text and "mean:" in text and "note:" not in text
    cal = si_gyro.SiGyroCalibration.from_toml(out)
    want = np.linalg.inv(np.eye(3) + M)
    err = np.abs(cal.matrix - want).max()
    assert err < 0.5 * np.abs(np.eye(3) - want).max()
    one = [si_gyro.fit_file(p) for p in sorted(skewed.glob("*.mat"))]
    assert np.allclose(cal.matrix, np.mean(one, axis=0), atol=1e-15, rtol=0)
    assert np.mean([np.abs(np.asarray(f) - want).max() for f in one]) > err
    assert cal.source["n_recordings"] == "3" and "03_sim_slow_rotation.mat" in cal.source["recordings"]
    trial = str(open_root(skewed).trial_path(1))
    assert calibrate_main(["gyro", str(skewed), trial, "--out", str(out), "--force"]) == 0  # given twice: once
    assert "3 SI recording(s)" in capsys.readouterr().out
    assert np.array_equal(si_gyro.SiGyroCalibration.from_toml(out).matrix, cal.matrix)
    other = tmp_path / "other"
    other.mkdir()
    twin = other / Path(trial).name
    twin.write_bytes(Path(trial).read_bytes())
    assert calibrate_main(["gyro", trial, str(twin), "--out", str(tmp_path / "twins.toml")]) == 0
    text = capsys.readouterr().out  # two recordings of one name: each named by its path
    assert f"{Path(trial).resolve()}:" in text and f"{twin.resolve()}:" in text and "2 SI recording(s)" in text
    assert calibrate_main(["gyro", str(skewed), "--out", str(out)]) == 2  # never overwritten without --force
    assert "exists already" in capsys.readouterr().err
    # a recording that does not turn (its first second, at rest) says so, with a note, and has a fit at the identity
    still = tmp_path / "still.csv"
    imu = read_broad(open_root(skewed).trial_path(1)).imu
    write_imu_csv(still, imu.select(imu.t_s < imu.t_s[0] + 1.0))
    assert calibrate_main(["gyro", str(still), "--out", str(tmp_path / "still.toml")]) == 0
    text = capsys.readouterr().out
    assert "(turns 0 rad in all)" in text and "note: the recordings turn 0 rad in all, less than the 25 rad" in text
    assert np.abs(si_gyro.SiGyroCalibration.from_toml(tmp_path / "still.toml").matrix - np.eye(3)).max() < 1e-6


def test_bench_loo_corrects_each_trial_with_the_other_trials_fits_only(skewed, tmp_path):
    """--calibration loo on SI trials: trial k's gyro matrix is the mean of the other trials' fits only (k's own
    recording is not used), and the correction lowers the online estimators' mean error over the trials by a
    quarter or more."""
    fits = {n: si_gyro.fit_file(open_root(skewed).trial_path(n)) for n in (1, 2, 3)}
    runs = {}
    ests = ["ukf", "smoother_fixed_lag"]
    for kind in ("seed", "loo"):
        assert bench_main(["--all-datasets", "--data-root", str(skewed), "--calibration", kind, "--estimators",
                           ",".join(ests), "--no-plots", "--out", str(tmp_path / kind)]) == 0
        runs[kind] = json.loads((tmp_path / kind / "summary.json").read_text())["rows"]
    for seed_row, loo_row in zip(runs["seed"], runs["loo"]):
        n = loo_row["dataset"]
        want = np.mean([fits[m] for m in fits if m != n], axis=0)
        assert np.allclose(loo_row["info"]["gyr_matrix"], want, atol=1e-12, rtol=0)
        assert loo_row["info"]["calibration"] == "gyro corrected by the mean fit of the other 2 trials"
        assert seed_row["info"]["calibration"] == "none (SI recording)"
    for e in ests:
        mean = {k: np.mean([r["results"][e]["scores"]["total_rmse_deg"] for r in rows]) for k, rows in runs.items()}
        assert mean["loo"] < 0.75 * mean["seed"], (e, mean)


def _bench_refuses_raw(kind, tmp_path, capsys):
    """bench --calibration KIND on a raw folder: refused in one line, nothing written; the folder."""
    raw_root = sim.generate(tmp_path / "raw", n_datasets=1, seed=2)
    assert bench_main(["--all-datasets", "--data-root", str(raw_root), "--calibration", kind, "--estimators",
                       "gyro", "--no-plots", "--out", str(tmp_path / f"raw_{kind}")]) == 2
    err = capsys.readouterr().err
    assert f"calibration {kind} fits an SI recording's gyro" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / f"raw_{kind}").exists()
    return raw_root


def test_bench_self_corrects_each_trial_with_its_own_fit(skewed, tmp_path, capsys):
    """--calibration self on SI trials: trial k's gyro matrix is the fit of k's own recording (closer to the truth's
    inverse than the identity is, though shrunk by its prior on 60 s), and it lowers plain integration's mean error
    by a tenth or more; a raw folder is refused in one line."""
    fits = {n: si_gyro.fit_file(open_root(skewed).trial_path(n)) for n in (1, 3)}
    runs = {}
    for kind in ("seed", "self"):
        assert bench_main(["--datasets", "1,3", "--data-root", str(skewed), "--calibration", kind, "--estimators",
                           "gyro", "--no-plots", "--out", str(tmp_path / kind)]) == 0
        runs[kind] = json.loads((tmp_path / kind / "summary.json").read_text())
    assert "corrected by the fit of its own recording" in runs["self"]["title"]
    for row in runs["self"]["rows"]:
        assert np.array_equal(row["info"]["gyr_matrix"], fits[row["dataset"]])
        assert row["info"]["calibration"] == "gyro corrected by the fit of its own recording"
        want = np.linalg.inv(np.eye(3) + M)
        assert np.abs(np.asarray(fits[row["dataset"]]) - want).max() < np.abs(np.eye(3) - want).max()
    mean = {k: np.mean([r["results"]["gyro"]["scores"]["total_rmse_deg"] for r in s["rows"]]) for k, s in runs.items()}
    assert mean["self"] < 0.9 * mean["seed"], mean
    _bench_refuses_raw("self", tmp_path, capsys)


def test_causal_correction_is_fitted_on_the_past_only(skewed):
    """causal_fits: a refit at the first sample by which the recording has turned first_rad, 2 first_rad, 4 first_rad,
    ... (first_rad 10 here, inside the 60 s recording; the bias the mean rate of the first second), each fitted on
    the samples before that instant, so a change of the recording after the second refit leaves the first two as they
    were and moves the later ones; apply leaves the samples before the first refit as recorded and corrects each later
    sample by the piece it falls in; with a delay each piece is the same fit, in force that much later."""
    imu = si_gyro.read_si(open_root(skewed).trial_path(1))
    c = si_gyro.causal_fits(imu, first_rad=10.0)
    assert len(c.pieces) >= 3
    steps = si_gyro._turned_steps(imu, int(np.sum(imu.t_s < imu.t_s[0] + 1.0)))
    for k, (t, _) in enumerate(c.pieces):  # the first sample by which it has turned 10 * 2^k rad
        j = int(np.flatnonzero(imu.t_s == t)[0])
        assert steps[:j].sum() > 10.0 * 2 ** k - 1e-9 and steps[:j - 1].sum() < 10.0 * 2 ** k + 1e-9
    later = imu.t_s > c.pieces[1][0]
    bent = dataclasses.replace(imu, gyr_rad_s=np.where(later[:, None], imu.gyr_rad_s * 1.03, imu.gyr_rad_s))
    cb = si_gyro.causal_fits(bent, first_rad=10.0)
    assert cb.pieces[:2] == c.pieces[:2] and not np.allclose(cb.pieces[2][1], c.pieces[2][1])
    out = c.apply(imu)
    before = imu.t_s < c.pieces[0][0]
    assert np.array_equal(out.gyr_rad_s[before], imu.gyr_rad_s[before])
    ends = [p[0] for p in c.pieces[1:]] + [np.inf]
    for (t_from, m), t_to in zip(c.pieces, ends):
        sel = (imu.t_s >= t_from) & (imu.t_s < t_to)
        assert sel.any() and np.allclose(out.gyr_rad_s[sel], imu.gyr_rad_s[sel] @ np.asarray(m).T, atol=1e-15)
    assert np.array_equal(out.acc_m_s2, imu.acc_m_s2) and np.array_equal(out.t_s, imu.t_s)
    late = si_gyro.causal_fits(imu, first_rad=10.0, delay_s=3.0)
    assert late.pieces == tuple((t + 3.0, m) for t, m in c.pieces if t + 3.0 <= imu.t_s[-1])
    with pytest.raises(InputError, match="piece start times must increase"):
        si_gyro.CausalGyroCorrection(pieces=c.pieces[::-1])
    with pytest.raises(InputError, match="delay_s must be a number >= 0"):
        si_gyro.causal_fits(imu, delay_s=-1.0)


def test_live_refits_are_the_batch_ones(skewed):
    """CausalRefitter fed sample by sample (its fits handed to an executor, as live tracking does) corrects every
    sample exactly as causal_fits' correction of the whole recording does, with and without a delay."""
    import concurrent.futures as cf
    imu = si_gyro.read_si(open_root(skewed).trial_path(1))
    for delay in (0.0, 2.5):
        want = si_gyro.causal_fits(imu, first_rad=10.0, delay_s=delay)
        with cf.ThreadPoolExecutor(1) as ex:
            r = si_gyro.CausalRefitter(first_rad=10.0, delay_s=delay, submit=ex.submit)
            got = np.array([r.push(t, w, a) for t, w, a in zip(imu.t_s.tolist(), imu.gyr_rad_s.tolist(),
                                                                 imu.acc_m_s2.tolist())])
        assert r.correction().pieces == want.pieces and len(want.pieces) >= 3
        assert np.allclose(got, want.apply(imu).gyr_rad_s, atol=1e-15, rtol=0)


def test_bench_and_track_causal(skewed, tmp_path, capsys):
    """--calibration causal on SI trials: each trial's gyro corrected by fits of its own past, recorded in the run's
    info, the same correction track applies to the file; a raw folder, a raw recording and --live are refused in one
    line each."""
    assert bench_main(["--datasets", "1,3", "--data-root", str(skewed), "--calibration", "causal", "--estimators",
                       "gyro", "--out", str(tmp_path / "causal"), "--no-plots"]) == 0
    s = json.loads((tmp_path / "causal" / "summary.json").read_text())
    assert "corrected by fits of its own past" in s["title"]
    for row in s["rows"]:
        want = si_gyro.causal_fit_file(open_root(skewed).trial_path(row["dataset"]))
        got = row["info"]["gyr_matrices"]
        assert [g["from_s"] for g in got] == [t for t, _ in want.pieces] and len(got) >= 1
        assert np.array_equal([g["matrix"] for g in got], [m for _, m in want.pieces])
        assert row["info"]["calibration"] == (f"gyro corrected by fits of its own past ({len(got)} refit"
                                              f"{'' if len(got) == 1 else 's'}, at each doubling of its turn from "
                                              f"25 rad)")
    assert bench_main(["--datasets", "1", "--data-root", str(skewed), "--calibration", "causal", "--estimators",
                       "gyro", "--set", "bench.causal_first_rad=10", "--out", str(tmp_path / "c10"), "--no-plots"]) == 0
    row = json.loads((tmp_path / "c10" / "summary.json").read_text())["rows"][0]
    want = si_gyro.causal_fit_file(open_root(skewed).trial_path(1), first_rad=10.0)
    assert [g["from_s"] for g in row["info"]["gyr_matrices"]] == [t for t, _ in want.pieces]
    assert "from 10 rad" in row["info"]["calibration"]
    assert len(want.pieces) > len(si_gyro.causal_fit_file(open_root(skewed).trial_path(1)).pieces)  # one more doubling
    capsys.readouterr()
    assert bench_main(["--datasets", "1", "--data-root", str(skewed), "--calibration", "causal", "--estimators",
                       "gyro", "--set", "bench.causal_first_rad=0", "--out", str(tmp_path / "c0"), "--no-plots"]) == 2
    err = capsys.readouterr().err
    assert "causal_first_rad must be > 0, got 0" in err and len(err.strip().splitlines()) == 1
    trial = open_root(skewed).trial_path(1)
    capsys.readouterr()
    assert track_main([str(trial), "--estimator", "gyro", "--calibration", "causal", "--out",
                       str(tmp_path / "t.tum")]) == 0
    imu = si_gyro.read_si(trial)
    k = len(si_gyro.causal_fits(imu).pieces)
    assert f"gyro corrected from its own past ({k} refit" in capsys.readouterr().out
    from orientrack import estimators
    want = estimators.make("gyro").run(si_gyro.causal_fits(imu).apply(imu))
    got = read_track(tmp_path / "t.tum")
    assert np.allclose(np.abs(np.sum(got.quat_wxyz * want.quat_wxyz, axis=1)), 1.0, atol=1e-9)
    capsys.readouterr()
    raw_root = _bench_refuses_raw("causal", tmp_path, capsys)
    raw_file = str(next((raw_root / "imu").glob("*.mat")))
    for argv, msg in (([raw_file, "--out", str(tmp_path / "r.tum")], "raw recordings take seed or rig"),
                      ([str(trial), "--causal-delay-s", "-1", "--out", str(tmp_path / "d.tum")],
                       "--causal-delay-s -1.0: must be a number of seconds >= 0"),
                      ([str(trial), "--causal-delay-s", "2", "--calibration", "rig", "--out", str(tmp_path / "d.tum")],
                       "--causal-delay-s delays the refits of --calibration causal")):
        assert track_main(["--estimator", "gyro", "--calibration", "causal"] + argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "r.tum").exists() and not (tmp_path / "d.tum").exists()


def test_track_live_causal_is_the_file_run(skewed, tmp_path, capsys):
    """track --live --calibration causal (the refits solved in a worker process while the stream goes on) writes
    the track that the file run with the same delay writes, and says how many refits it made; bench's
    causal_delay_s puts each piece that much later."""
    imu = read_broad(open_root(skewed).trial_path(1)).imu
    write_imu_csv(tmp_path / "rec.csv", imu)
    opts = ["--estimator", "ukf", "--calibration", "causal", "--causal-delay-s", "2"]
    assert track_main([str(tmp_path / "rec.csv"), *opts, "--out", str(tmp_path / "file.csv")]) == 0
    k = len(si_gyro.causal_fits(si_gyro.read_si(tmp_path / "rec.csv"), delay_s=2.0).pieces)
    assert k >= 1
    note = f"gyro corrected from its own past ({k} refit{'' if k == 1 else 's'}, each in force 2 s after its instant"
    assert note in capsys.readouterr().out
    assert track_main([str(tmp_path / "rec.csv"), *opts, "--live", "--out", "-"]) == 0
    cap = capsys.readouterr()
    assert note in cap.err and "s waited)" in cap.err
    (tmp_path / "live.csv").write_text(cap.out)
    a, b = read_track(tmp_path / "file.csv"), read_track(tmp_path / "live.csv")
    assert np.allclose(a.quat_wxyz, b.quat_wxyz, atol=1e-8)
    assert track_main([str(tmp_path / "rec.csv"), "--estimator", "ukf", "--out", str(tmp_path / "none.csv")]) == 0
    assert not np.allclose(a.quat_wxyz, read_track(tmp_path / "none.csv").quat_wxyz, atol=1e-4)
    assert bench_main(["--datasets", "1", "--data-root", str(skewed), "--calibration", "causal", "--estimators",
                       "gyro", "--set", "bench.causal_delay_s=2", "--out", str(tmp_path / "b2"), "--no-plots"]) == 0
    row = json.loads((tmp_path / "b2" / "summary.json").read_text())["rows"][0]
    want = si_gyro.causal_fit_file(open_root(skewed).trial_path(1), delay_s=2.0)
    assert [g["from_s"] for g in row["info"]["gyr_matrices"]] == [t for t, _ in want.pieces]
    assert row["info"]["calibration"].endswith("from 25 rad, each in force 2 s after its instant)")


def test_bench_rig_applies_the_given_file_to_every_trial(skewed, tmp_path):
    """--calibration rig --rig-file FILE on SI trials: every trial's gyro is corrected by the file's matrix."""
    cal = si_gyro.SiGyroCalibration(gyr_matrix=tuple(map(tuple, np.linalg.inv(np.eye(3) + M))))
    f = tmp_path / "gyro.toml"
    f.write_text(cal.to_toml())
    assert bench_main(["--all-datasets", "--data-root", str(skewed), "--calibration", "rig", "--rig-file", str(f),
                       "--estimators", "gyro", "--no-plots", "--out", str(tmp_path / "rig")]) == 0
    s = json.loads((tmp_path / "rig" / "summary.json").read_text())
    assert f"gyro corrected by {f}" in s["title"]
    for row in s["rows"]:
        assert np.allclose(row["info"]["gyr_matrix"], cal.matrix, atol=1e-15, rtol=0)
        assert row["info"]["calibration"] == f"gyro corrected by {f}"


def test_track_batch_and_live_apply_the_same_correction(skewed, tmp_path, capsys):
    """track --rig-file on an SI CSV: the batch run equals the run on a CSV whose rates were corrected beforehand,
    and the live stream (update() per row) gives the filter the same corrected rates."""
    cal = si_gyro.SiGyroCalibration(gyr_matrix=tuple(map(tuple, np.linalg.inv(np.eye(3) + M))))
    (tmp_path / "gyro.toml").write_text(cal.to_toml())
    imu = read_broad(open_root(skewed).trial_path(1)).imu
    write_imu_csv(tmp_path / "rec.csv", imu)
    write_imu_csv(tmp_path / "fixed.csv", cal.apply(imu))
    assert track_main([str(tmp_path / "rec.csv"), "--estimator", "ukf", "--rig-file", str(tmp_path / "gyro.toml"),
                       "--out", str(tmp_path / "a.csv")]) == 0
    assert track_main([str(tmp_path / "fixed.csv"), "--estimator", "ukf", "--out", str(tmp_path / "b.csv")]) == 0
    assert track_main([str(tmp_path / "rec.csv"), "--estimator", "ukf", "--out", str(tmp_path / "c.csv")]) == 0
    a, b, c = (read_track(tmp_path / f"{x}.csv") for x in "abc")
    assert np.allclose(a.quat_wxyz, b.quat_wxyz, atol=1e-9) and not np.allclose(a.quat_wxyz, c.quat_wxyz, atol=1e-4)
    capsys.readouterr()
    for f, extra in (("rec.csv", ["--rig-file", str(tmp_path / "gyro.toml")]), ("fixed.csv", [])):
        assert track_main([str(tmp_path / f), "--estimator", "ukf", "--live", "--out", "-", *extra]) == 0
        rows = capsys.readouterr().out.splitlines()
        (tmp_path / f"live_{f}").write_text("\n".join(rows) + "\n")
    la, lb = (read_track(tmp_path / f"live_{f}") for f in ("rec.csv", "fixed.csv"))
    assert np.allclose(la.quat_wxyz, lb.quat_wxyz, atol=1e-8)


def test_bad_gyro_calibration_files_are_refused_in_one_line(skewed, tmp_path, capsys):
    good = si_gyro.SiGyroCalibration(gyr_matrix=((1.01, 0.002, 0.0), (0.002, 0.99, 0.0), (0.0, 0.0, 1.0)),
                                     source={"recordings": "a.mat"})
    back = si_gyro.SiGyroCalibration.from_toml_text(good.to_toml())
    assert back == good and back.source == {"recordings": "a.mat"}
    cases = {
        "acc_counts_per_g = [1, 2, 3]\n": "unknown gyro calibration key 'acc_counts_per_g' (a raw-count rig",
        "source = 1\ngyr_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]\n": "source must be a table",
        "[source]\nx = 'y'\n": "no gyr_matrix",
        "gyr_matrix = [[1, 0], [0, 1]]\n": "must be 3 rows of 3 numbers, got shape (2, 2)",
        "gyr_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, nan]]\n": "not finite",
        "gyr_matrix = [[0, 1, 0], [1, 0, 0], [0, 0, 1]]\n": "differs from the identity by 1",
        "gyr_matrix = [[1, 0, 0], [0, 1, 0], [0, 0, 'a']]\n": "must be 3 rows of 3 numbers",
        "gyr_matrix = [[1, 0, 0]\n": "not valid TOML",
    }
    for text, msg in cases.items():
        with pytest.raises(InputError) as e:
            si_gyro.SiGyroCalibration.from_toml_text(text, "g.toml")
        assert msg in str(e.value) and "\n" not in str(e.value), (text, str(e.value))
    with pytest.raises(InputError, match="gyro calibration file not found"):
        si_gyro.SiGyroCalibration.from_toml(tmp_path / "none.toml")
    # through the commands: a raw rig file given to an SI recording, a raw folder to calibrate gyro
    from orientrack.calibration.select import RIG_FILE
    rec = tmp_path / "rec.csv"
    write_imu_csv(rec, read_broad(open_root(skewed).trial_path(1)).imu)
    assert track_main([str(rec), "--estimator", "gyro", "--rig-file", str(RIG_FILE), "--out",
                       str(tmp_path / "t.csv")]) == 2
    assert "unknown gyro calibration key" in capsys.readouterr().err and not (tmp_path / "t.csv").exists()
    raw_root = sim.generate(tmp_path / "raw", n_datasets=1, seed=2)
    (tmp_path / "g.toml").write_text(good.to_toml())
    assert track_main([str(raw_root / "imu" / "imuRaw1.mat"), "--estimator", "gyro", "--rig-file",
                       str(tmp_path / "g.toml"), "--out", str(tmp_path / "t.csv")]) == 2
    assert "unknown calibration key 'gyr_matrix' (an SI gyro calibration" in capsys.readouterr().err
    (tmp_path / "g.toml").unlink()
    assert calibrate_main(["gyro", str(raw_root), "--out", str(tmp_path / "g.toml")]) == 2
    assert "not a folder of BROAD trials" in capsys.readouterr().err and not (tmp_path / "g.toml").exists()
    assert calibrate_main(["gyro", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "g.toml")]) == 2
    assert "no such file or folder" in capsys.readouterr().err


def test_causal_horizon_scores_the_fit_of_each_past(skewed, capsys):
    """benchmarks.causal_horizon: the fit of the samples before each end (the whole recording for 'all', which is
    calibrate gyro's fit of the trial), applied from the start and scored as bench scores it; the fit of the whole
    recording undoes more of the simulated gyro's error than the gyro as recorded; bad ends are one line."""
    from orientrack.benchmarks import causal_horizon
    root = open_root(skewed)
    rows = causal_horizon.horizon_rows(root, 1, [20.0, "all"], "gyro")
    assert [r["end"] for r in rows] == ["recorded", 20.0, "all"]
    assert rows[0]["correction_pct"] == [0.0] * 6
    assert np.allclose(rows[2]["correction_pct"], si_gyro.correction_pct(si_gyro.fit_file(root.trial_path(1))),
                       atol=1e-12)
    assert rows[2]["total"] < rows[0]["total"]
    assert causal_horizon.main(["--data-root", str(skewed), "--datasets", "1", "--ends", "20,all",
                                "--estimator", "gyro"]) == 0
    out = capsys.readouterr().out
    assert "fit on the samples before END" in out and f"{rows[2]['total']:.2f}" in out
    for ends, msg in (("0", "each must be seconds > 0 or 'all'"), ("x", "each must be seconds > 0 or 'all'")):
        assert causal_horizon.main(["--data-root", str(skewed), "--ends", ends]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
