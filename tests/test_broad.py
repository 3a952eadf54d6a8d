"""BROAD trials and user recordings with truth: the reader, bench, track and score, and the BROAD 6-axis metric
checked against an independent implementation of the paper's formulas."""
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.io

from orientrack.benchmarks.cli import bench_main, score_main, track_main
from orientrack.benchmarks import sim
from orientrack.data.imu_csv import read_track, write_track
from orientrack.data.mat import read_broad
from orientrack.data.roots import BroadRoot, SiRoot, open_root
from orientrack.data.model import InputError, Track

BROAD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "broad"


def require_broad():
    if not (BROAD / "trials.json").is_file():
        pytest.skip(f"real BROAD trials not found at {BROAD} (../shared/data/broad beside the project)")
    return BROAD


@pytest.fixture(scope="module")
def broad_sim(tmp_path_factory):
    """Two short simulated trials in BROAD format with a trials.json."""
    return sim.generate_broad(tmp_path_factory.mktemp("broad"), n_trials=2, seed=5)


def paper_metric(q_est: np.ndarray, q_true: np.ndarray) -> tuple[float, float, float]:
    """The BROAD paper's 6-axis errors written out directly (no project code): q_e = q_est * conj(q_true) in the
    world frame; heading error 2 atan2(e_z, e_w); inclination 2 acos(sqrt(e_w^2 + e_z^2)); the constant heading
    offset is the circular mean of the heading errors; RMSE (deg) of inclination, heading, total."""
    w1, x1, y1, z1 = q_est.T
    w2, x2, y2, z2 = q_true.T * np.array([[1.0], [-1.0], [-1.0], [-1.0]])
    e = np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                  w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=1)
    heading = 2 * np.arctan2(e[:, 3], e[:, 0])
    offset = np.arctan2(np.mean(np.sin(heading)), np.mean(np.cos(heading)))
    c, s = np.cos(-offset / 2), np.sin(-offset / 2)  # e' = yaw(-offset) * e
    ew, ez = c * e[:, 0] - s * e[:, 3], c * e[:, 3] + s * e[:, 0]
    ex, ey = c * e[:, 1] - s * e[:, 2], c * e[:, 2] + s * e[:, 1]
    incl = 2 * np.arccos(np.clip(np.sqrt(ew ** 2 + ez ** 2), 0, 1))
    head = np.angle(np.exp(1j * (heading - offset)))
    total = 2 * np.arctan2(np.sqrt(ex ** 2 + ey ** 2 + ez ** 2), np.abs(ew))
    rms = lambda x: float(np.degrees(np.sqrt(np.mean(x ** 2))))  # noqa: E731
    return rms(incl), rms(head), rms(total)


def _paper_scores_of_run(run: Path, trial: Path) -> tuple[float, float, float]:
    d = scipy.io.loadmat(str(trial))
    q_true = d["opt_quat"]
    m = (d["movement"].ravel() > 0) & np.isfinite(q_true).all(axis=1)
    a = np.loadtxt(run / "track.tum")
    q_est = np.column_stack([a[:, 7], a[:, 4:7]])
    return paper_metric(q_est[m], q_true[m])


def test_reader_on_simulated_trial(broad_sim):
    root = open_root(broad_sim)
    assert isinstance(root, BroadRoot) and root.datasets() == [1, 2]
    assert root.groups(2) == ["all_trials", "fast"]
    rec = read_broad(root.trial_path(1))
    d = scipy.io.loadmat(str(root.trial_path(1)))
    n = d["imu_gyr"].shape[0]
    assert len(rec.imu) == n and np.allclose(np.diff(rec.imu.t_s), 1 / d["sampling_rate"].item())
    nan_rows = ~np.isfinite(d["opt_quat"]).all(axis=1)
    assert nan_rows.sum() > 0 and len(rec.truth) == n - nan_rows.sum()
    assert rec.info["truth_nan_rows"] == nan_rows.sum()
    expect = (d["movement"].ravel() > 0) & ~nan_rows
    assert np.array_equal(rec.score_mask, expect)


def test_nan_imu_samples_are_skipped_and_counted(tmp_path, broad_sim):
    d = scipy.io.loadmat(str(open_root(broad_sim).trial_path(1)))
    d["imu_gyr"][100:103] = np.nan
    p = tmp_path / "01_x.mat"
    scipy.io.savemat(str(p), {k: v for k, v in d.items() if not k.startswith("__")})
    rec = read_broad(p)
    assert len(rec.imu) == d["imu_gyr"].shape[0] - 3
    assert rec.info["imu_nan_samples"] == 3 and any("3 NaN/inf IMU samples skipped" in f for f in rec.imu.faults)


def _broken(tmp_path, base: Path, **change) -> Path:
    d = {k: v for k, v in scipy.io.loadmat(str(base)).items() if not k.startswith("__")}
    for k, v in change.items():
        if v is None:
            d.pop(k)
        else:
            d[k] = v(d[k]) if callable(v) else v
    p = tmp_path / "07_broken.mat"
    scipy.io.savemat(str(p), d)
    return p


@pytest.mark.parametrize("change, message", [
    ({"imu_gyr": None}, "missing variable 'imu_gyr'"),
    ({"imu_acc": None}, "missing variable 'imu_acc'"),
    ({"opt_quat": None}, "missing variable 'opt_quat'"),
    ({"sampling_rate": None}, "missing variable 'sampling_rate'"),
    ({"imu_acc": lambda a: a[:-5]}, "'imu_acc' has"),
    ({"opt_quat": lambda a: a[:, :3]}, "'opt_quat' has shape"),
    ({"sampling_rate": np.array([[0.0]])}, "'sampling_rate' must be one positive number"),
    ({"sampling_rate": np.array([[np.nan]])}, "'sampling_rate' must be one positive number"),
    ({"opt_quat": lambda a: a * np.nan}, "NaN in every row"),
    ({"movement": lambda a: a * 0}, "'movement' marks no sample"),
    ({"opt_quat": lambda a: a * 1.5}, "not a unit quaternion"),
], ids=["no-gyr", "no-acc", "no-quat", "no-rate", "short-acc", "quat-3-cols", "zero-rate", "nan-rate",
        "all-nan-truth", "empty-movement", "non-unit-truth"])
def test_bad_broad_files_are_one_line_errors(tmp_path, broad_sim, capsys, change, message):
    p = _broken(tmp_path, open_root(broad_sim).trial_path(1), **change)
    with pytest.raises(InputError, match=message) as e:
        read_broad(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)
    out = tmp_path / "run"
    rc = bench_main(["--all-datasets", "--data-root", str(tmp_path), "--estimators", "gyro", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and message.split("'")[0] in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_bench_on_broad_folder_writes_tables_and_truth(broad_sim, tmp_path, capsys):
    out = tmp_path / "run"
    assert bench_main(["--all-datasets", "--data-root", str(broad_sim), "--estimators", "gyro,ukf",
                       "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "BROAD trials [1, 2]" in text and "group means" in text and "movement samples scored" in text
    for f in ("summary.md", "summary.csv", "summary.json", "groups.csv", "plots/dataset1.png",
              "runs/1-gyro/track.tum", "runs/1-gyro/truth.tum", "runs/2-ukf/truth.tum"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    groups = {g["group"]: g for g in s["groups"]}
    assert set(groups) == {"slow", "fast", "all"} and groups["all"]["trials"] == "2"
    # the truth file holds exactly the scored samples, at the IMU stamps
    rec = read_broad(open_root(broad_sim).trial_path(1))
    truth = read_track(out / "runs/1-gyro/truth.tum")
    assert np.allclose(truth.t_s, rec.imu.t_s[rec.score_mask], atol=1e-9)
    assert bench_main(["--dataset", "1", "--data-root", str(broad_sim), "--calibration", "rig",
                       "--estimators", "gyro", "--out", str(tmp_path / "x")]) == 2
    assert "SI recordings are read as they are" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_datasets_select_trials_by_number(broad_sim, tmp_path, capsys):
    assert bench_main(["--datasets", "2", "--data-root", str(broad_sim), "--estimators", "gyro", "--no-plots",
                       "--out", str(tmp_path / "r")]) == 0
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["datasets"] == [2]
    assert bench_main(["--dataset", "3", "--data-root", str(broad_sim), "--estimators", "gyro",
                       "--out", str(tmp_path / "r3")]) == 2
    assert "no trial file for dataset(s) [3]" in capsys.readouterr().err


@pytest.fixture(scope="module")
def broad_ukf_run(broad_sim, tmp_path_factory):
    """bench's ukf run on broad_sim (no plots): the result folder."""
    out = tmp_path_factory.mktemp("broad_ukf") / "run"
    assert bench_main(["--all-datasets", "--data-root", str(broad_sim), "--estimators", "ukf", "--no-plots",
                       "--out", str(out)]) == 0
    return out


def test_score_reproduces_bench_and_paper_metric_on_simulated_trials(broad_sim, broad_ukf_run, tmp_path, capsys):
    out = broad_ukf_run
    capsys.readouterr()
    for n in (1, 2):
        run = out / "runs" / f"{n}-ukf"
        stats = json.loads((run / "stats.json").read_text())["scores"]
        j = tmp_path / f"s{n}.json"
        assert score_main([str(run / "track.tum"), "--truth", str(run / "truth.tum"), "--json", str(j)]) == 0
        line = capsys.readouterr().out.strip()
        assert line.startswith("incl ") and "samples scored, heading offset" in line
        got = json.loads(j.read_text())
        for k_cli, k_bench in (("incl_rmse_deg", "inclination_rmse_deg"), ("heading_rmse_deg", "heading_rmse_deg"),
                               ("total_rmse_deg", "total_rmse_deg")):
            assert abs(got[k_cli] - stats[k_bench]) < 0.01
        paper = _paper_scores_of_run(run, open_root(broad_sim).trial_path(n))
        assert np.allclose(paper, [stats["inclination_rmse_deg"], stats["heading_rmse_deg"],
                                   stats["total_rmse_deg"]], atol=0.01)


@pytest.fixture(scope="module")
def si_sim(tmp_path_factory):
    """broad_sim's two trials as a user's SI recordings, each NN_name.csv with its NN_name.truth.csv."""
    return sim.generate_si(tmp_path_factory.mktemp("si"), n_trials=2, seed=5)


def _tum_quats(path: Path) -> tuple[np.ndarray, np.ndarray]:
    a = np.loadtxt(path)
    return a[:, 0], np.column_stack([a[:, 7], a[:, 4:7]])


def test_bench_on_si_recordings_scores_them_against_their_truth_files(si_sim, broad_ukf_run, tmp_path, capsys):
    """A folder of SI CSV recordings with truth files: the IMU stamps from skip_s on where the truth file has rows
    are scored (the truth slerped across its short gaps), the scores are the paper's metric of the written track
    and truth, and the estimator sees the BROAD-format trial's samples (the same track within 1e-6)."""
    root = open_root(si_sim)
    assert isinstance(root, SiRoot) and root.datasets() == [1, 2] and root.groups(2) == ["all_trials", "fast"]
    out = tmp_path / "run"
    assert bench_main(["--all-datasets", "--data-root", str(si_sim), "--estimators", "ukf", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "SI recordings [1, 2]" in text and "first 2.0 s skipped" in text and "group means" in text
    assert "01_sim_slow_rotation; " in text and " samples scored; truth " in text
    assert (out / "plots/dataset2.png").is_file() and (out / "groups.csv").is_file()
    for n in (1, 2):
        run = out / "runs" / f"{n}-ukf"
        t, q_est = _tum_quats(run / "track.tum")
        gt = read_track(si_sim / f"{root.name(n)}.truth.csv")
        t_sc, q_sc = _tum_quats(run / "truth.tum")
        idx = np.searchsorted(t, t_sc)
        assert np.allclose(t[idx], t_sc, atol=1e-9, rtol=0) and t_sc[0] >= t[0] + 2.0
        has = np.isin(np.round(t, 6), np.round(gt.t_s, 6))
        rows = np.flatnonzero(has & np.roll(has, 1) & np.roll(has, -1) & (t >= t[0] + 2.0))
        assert set(rows) <= set(idx)  # every stamp with truth rows about it is scored
        at = np.searchsorted(t_sc, t[rows])
        assert np.allclose(q_sc[at], gt.quat_wxyz[np.searchsorted(gt.t_s, t[rows] - 1e-7)], atol=1e-9)
        stats = json.loads((run / "stats.json").read_text())["scores"]
        assert np.allclose(paper_metric(q_est[idx], q_sc), [stats["inclination_rmse_deg"], stats["heading_rmse_deg"],
                                                           stats["total_rmse_deg"]], atol=0.01)
        _, q_broad = _tum_quats(broad_ukf_run / "runs" / f"{n}-ukf" / "track.tum")
        assert np.abs(q_broad - q_est).max() < 1e-6
    capsys.readouterr()
    assert bench_main(["--datasets", "2", "--data-root", str(si_sim), "--calibration", "loo", "--estimators", "gyro",
                       "--no-plots", "--out", str(tmp_path / "loo")]) == 2
    assert "SI recordings are read as they are" in capsys.readouterr().err
    assert not (tmp_path / "loo").exists()


def _si_folder(tmp_path: Path, si_sim: Path) -> Path:
    d = tmp_path / "mine"
    d.mkdir()
    for p in si_sim.iterdir():
        (d / p.name).write_bytes(p.read_bytes())
    return d


def test_si_recording_without_truth_is_run_and_not_scored(si_sim, tmp_path, capsys):
    d = _si_folder(tmp_path, si_sim)
    (d / "02_sim_fast_rotation.truth.csv").unlink()
    assert bench_main(["--all-datasets", "--data-root", str(d), "--estimators", "gyro", "--no-plots",
                       "--out", str(tmp_path / "r")]) == 0
    assert "dataset 2: 02_sim_fast_rotation; no truth file: not scored" in capsys.readouterr().out
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert [r["has_gt"] for r in s["rows"]] == [True, False]
    assert (tmp_path / "r" / "runs" / "2-gyro" / "track.tum").is_file()


def test_si_truth_in_another_convention_gets_a_note(si_sim, tmp_path, capsys):
    """A user's truth file written x, y, z, w under the w-first header: bench's line for that recording says the
    truth would score under a quarter as read x, y, z, w (the other recording's line has no note)."""
    d = _si_folder(tmp_path, si_sim)
    p = d / "02_sim_fast_rotation.truth.csv"
    g = read_track(p)
    write_track(p, Track(t_s=g.t_s, quat_wxyz=g.quat_wxyz[:, [1, 2, 3, 0]]))
    assert bench_main(["--all-datasets", "--data-root", str(d), "--estimators", "gyro,ukf", "--no-plots",
                       "--out", str(tmp_path / "r")]) == 0
    lines = {n: ln for ln in capsys.readouterr().out.splitlines() for n in (1, 2) if f"dataset {n}: " in ln}
    assert "note (2 of 2 estimators; gyro): the truth scores" in lines[2]
    assert "with its quaternions read as x, y, z, w, it scores" in lines[2] and "note" not in lines[1]


def _nan_truth_row(d: Path):
    p = d / "01_sim_slow_rotation.truth.csv"
    lines = p.read_text().splitlines()
    lines[5] = lines[5].split(",")[0] + ",nan,0,0,0"
    p.write_text("\n".join(lines) + "\n")


def _late_truth(d: Path):
    p = d / "01_sim_slow_rotation.truth.csv"
    g = read_track(p)
    write_track(p, Track(t_s=g.t_s + 1000.0, quat_wxyz=g.quat_wxyz))


@pytest.mark.parametrize("change, message", [
    (_nan_truth_row, "01_sim_slow_rotation.truth.csv: quaternion in row 5 is NaN or inf"),
    (lambda d: (d / "01_sim_slow_rotation.truth.tum").write_text("0 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n"),
     "recording 1 has two truth files"),
    (lambda d: (d / "01_other.csv").write_bytes((d / "01_sim_slow_rotation.csv").read_bytes()),
     "two recordings numbered 1"),
    (_late_truth, "does not overlap its recording 01_sim_slow_rotation.csv"),
    (lambda d: (d / "02_sim_fast_rotation.csv").write_text("t,gx\n0,1\n"), "02_sim_fast_rotation.csv: header is"),
], ids=["nan-truth", "two-truth-files", "duplicate-number", "truth-in-another-clock", "bad-header"])
def test_bad_si_folders_are_one_line_errors(si_sim, tmp_path, capsys, change, message):
    d = _si_folder(tmp_path, si_sim)
    change(d)
    out = tmp_path / "run"
    rc = bench_main(["--all-datasets", "--data-root", str(d), "--estimators", "gyro", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def _shift_truth(d: Path, n_name: str, dt_s: float) -> None:
    p = d / f"{n_name}.truth.csv"
    g = read_track(p)
    write_track(p, Track(t_s=g.t_s + dt_s, quat_wxyz=g.quat_wxyz))


def test_si_truth_clock_offset_is_estimated_where_asked(si_sim, tmp_path, capsys):
    """Truth files 37 ms late: as given they cost degrees; with truth_clock = "estimate" the offset is found within
    1 ms and the scores are the in-clock truth's within 0.02 deg; an offset beyond the search, or on a BROAD
    folder, is refused in one line."""
    d = _si_folder(tmp_path, si_sim)
    for name in ("01_sim_slow_rotation", "02_sim_fast_rotation"):
        _shift_truth(d, name, 0.037)
    runs = {}
    for label, root, extra in (("clock", si_sim, []), ("given", d, []),
                               ("estimate", d, ["--set", 'bench.truth_clock="estimate"'])):
        assert bench_main(["--all-datasets", "--data-root", str(root), "--estimators", "ukf", "--no-plots",
                           "--out", str(tmp_path / label)] + extra) == 0
        runs[label] = json.loads((tmp_path / label / "summary.json").read_text())
    text = capsys.readouterr().out
    assert "each truth file's clock offset estimated" in text
    assert "truth clock offset +36." in text and "ms (estimated)" in text
    for k in range(2):
        tot = {lb: r["rows"][k]["results"]["ukf"]["scores"]["total_rmse_deg"] for lb, r in runs.items()}
        assert abs(runs["estimate"]["rows"][k]["info"]["clock_offset_s"] - 0.037) < 1e-3
        assert abs(tot["estimate"] - tot["clock"]) < 0.02 and tot["given"] > tot["clock"] + 1.0, tot
    _shift_truth(d, "01_sim_slow_rotation", 0.6)
    assert bench_main(["--all-datasets", "--data-root", str(d), "--estimators", "gyro", "--no-plots", "--set",
                       'bench.truth_clock="estimate"', "--out", str(tmp_path / "far")]) == 2
    err = capsys.readouterr().err
    assert "01_sim_slow_rotation.truth.csv: the truth's clock offset is at the edge of the search (+/- 0.5 s)" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "far").exists()
    assert bench_main(["--all-datasets", "--data-root", str(d), "--estimators", "gyro", "--no-plots", "--set",
                       'bench.truth_clock="estimate"', "--set", "bench.truth_max_offset_s=1",
                       "--out", str(tmp_path / "wide")]) == 0
    s = json.loads((tmp_path / "wide" / "summary.json").read_text())
    assert abs(s["rows"][0]["info"]["clock_offset_s"] - 0.637) < 1e-3
    capsys.readouterr()


def test_truth_clock_estimate_on_broad_is_marked_and_refused_on_a_raw_rig(broad_sim, sim_root, tmp_path, capsys):
    """On BROAD trials (simulated in the IMU clock) the estimate is a diagnostic the title marks as outside the
    protocol, and finds about 0; a raw rig's clock comes with its calibration kind."""
    assert bench_main(["--all-datasets", "--data-root", str(broad_sim), "--estimators", "gyro", "--no-plots", "--set",
                       'bench.truth_clock="estimate"', "--out", str(tmp_path / "b")]) == 0
    assert "NOT the BROAD protocol" in capsys.readouterr().out
    s = json.loads((tmp_path / "b" / "summary.json").read_text())
    assert all(abs(r["info"]["clock_offset_s"]) < 5e-4 for r in s["rows"])
    assert bench_main(["--all-datasets", "--data-root", str(sim_root), "--estimators", "gyro", "--set",
                       'bench.truth_clock="estimate"', "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "is for SI recordings and BROAD trials" in err and len(err.strip().splitlines()) == 1
    assert bench_main(["--all-datasets", "--data-root", str(broad_sim), "--estimators", "gyro", "--set",
                       'bench.truth_clock="later"', "--out", str(tmp_path / "r")]) == 2
    assert "truth_clock must be given or estimate" in capsys.readouterr().err


def test_a_sparse_truth_says_to_raise_max_gap_s(si_sim, tmp_path, capsys):
    """Truth frames 0.14 s apart (7 Hz) are further apart than the 0.05 s slerped across: bench, track and score say
    so in one line and name the setting; with it raised they score the same samples alike."""
    d = _si_folder(tmp_path, si_sim)
    (d / "02_sim_fast_rotation.csv").unlink()
    (d / "02_sim_fast_rotation.truth.csv").unlink()
    p = d / "01_sim_slow_rotation.truth.csv"
    g = read_track(p)
    write_track(p, Track(t_s=g.t_s[::40], quat_wxyz=g.quat_wxyz[::40]))
    csv, tum = str(d / "01_sim_slow_rotation.csv"), str(tmp_path / "t.tum")
    calls = ((bench_main, ["--all-datasets", "--data-root", str(d), "--estimators", "gyro", "--no-plots", "--out",
                           str(tmp_path / "r")], ["--set", "bench.max_gap_s=0.2"]),
             (track_main, [csv, "--estimator", "gyro", "--out", tum, "--truth", str(p)], ["--max-gap-s", "0.2"]))
    for main, argv, wider in calls:
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "the truth's frames are 0.140 s apart (median), more than the 0.05 s gap" in err, err
        assert "--max-gap-s" in err and len(err.strip().splitlines()) == 1
        assert main(argv + wider) == 0
    out = capsys.readouterr().out
    stats = json.loads((tmp_path / "r" / "runs" / "1-gyro" / "stats.json").read_text())["scores"]
    assert score_main([tum, "--truth", str(p), "--skip-s", "2"]) == 2
    assert "raise it" in capsys.readouterr().err
    j = tmp_path / "s.json"
    assert score_main([tum, "--truth", str(p), "--skip-s", "2", "--max-gap-s", "0.2", "--json", str(j)]) == 0
    got = json.loads(j.read_text())
    assert got["n_scored"] == stats["n_matched"] and abs(got["total_rmse_deg"] - stats["total_rmse_deg"]) < 1e-6
    assert "incl " in out


def test_an_unrecognised_folder_names_the_three_layouts(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("x")
    assert bench_main(["--all-datasets", "--data-root", str(tmp_path), "--estimators", "gyro",
                       "--out", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "imuRawN.mat" in err and "NN_name.mat" in err and "NN_name.csv" in err


def test_track_reads_a_broad_trial(broad_sim, tmp_path, capsys):
    out = tmp_path / "t.tum"
    assert track_main([str(open_root(broad_sim).trial_path(1)), "--estimator", "gyro", "--out", str(out)]) == 0
    assert "285.7 Hz" in capsys.readouterr().out
    assert len(read_track(out)) == len(read_broad(open_root(broad_sim).trial_path(1)).imu)


def _write_rows(path: Path, t, q):
    write_track(path, Track(t_s=np.asarray(t, float), quat_wxyz=np.asarray(q, float)))


def test_score_bad_input(tmp_path, capsys):
    t = np.arange(50) * 0.01
    q = np.tile([1.0, 0, 0, 0], (50, 1))
    good = tmp_path / "good.csv"
    _write_rows(good, t, q)
    cases = {"unreadable.tum": b"\x00\xff\xfe garbage\n", "one_row.csv": b"t_s,qw,qx,qy,qz\n0,1,0,0,0\n",
             "backwards.csv": b"t_s,qw,qx,qy,qz\n0,1,0,0,0\n0.2,1,0,0,0\n0.1,1,0,0,0\n",
             "nonunit.csv": b"t_s,qw,qx,qy,qz\n0,1,0,0,0\n0.1,2,0,0,0\n",
             "nan.csv": b"t_s,qw,qx,qy,qz\n0,1,0,0,0\n0.1,nan,0,0,0\n"}
    expect = {"unreadable.tum": "cannot read", "one_row.csv": "need at least 2", "backwards.csv": "go backwards",
              "nonunit.csv": "not a unit quaternion", "nan.csv": "NaN"}
    for name, content in cases.items():
        p = tmp_path / name
        p.write_bytes(content)
        for argv in ([str(p), "--truth", str(good)], [str(good), "--truth", str(p)]):
            j = tmp_path / "out.json"
            assert score_main(argv + ["--json", str(j)]) == 2, name
            err = capsys.readouterr().err
            assert expect[name] in err and str(p) in err and len(err.strip().splitlines()) == 1, (name, err)
            assert not j.exists()
    late = tmp_path / "late.csv"
    _write_rows(late, t + 100, q)
    assert score_main([str(good), "--truth", str(late)]) == 2
    assert "no overlap in time" in capsys.readouterr().err
    assert score_main([str(good), "--truth", str(tmp_path / "missing.tum")]) == 2
    assert "file not found" in capsys.readouterr().err


def test_score_counts_stamps_outside_the_truth(tmp_path, capsys):
    t = np.arange(100) * 0.01
    rot = np.column_stack([np.cos(t / 2), np.sin(t / 2), np.zeros(100), np.zeros(100)])  # about x: tilt
    _write_rows(tmp_path / "est.tum", t, rot)
    _write_rows(tmp_path / "truth.tum", t[20:], np.tile([1.0, 0, 0, 0], (80, 1)))
    j = tmp_path / "s.json"
    assert score_main([str(tmp_path / "est.tum"), "--truth", str(tmp_path / "truth.tum"), "--json", str(j)]) == 0
    captured = capsys.readouterr()
    assert "20 track stamps outside the truth's span" in captured.err
    got = json.loads(j.read_text())
    assert got["n_scored"] == 80 and got["n_outside_truth"] == 20
    expect = np.degrees(np.sqrt(np.mean(t[20:] ** 2)))  # inclination error = rotation angle about x
    assert abs(got["incl_rmse_deg"] - expect) < 1e-6 and abs(got["total_rmse_deg"] - expect) < 1e-6


def test_real_broad_trials_read(tmp_path):
    root = open_root(require_broad())
    assert len(root.datasets()) == 20
    for n in root.datasets():
        rec = read_broad(root.trial_path(n))
        assert 280 < rec.imu.rate_hz < 290 and rec.score_mask.sum() > 20000
        assert "undisturbed" in root.groups(n) or "disturbed" in root.groups(n)


def test_real_broad_truth_is_2_ms_from_its_imu_by_the_rates():
    """BROAD's truth clock against its IMU's, from the angular rates alone (docs/results.md, Sample timing): -2.42 ms
    on average over the 20 trials; on a slow and a fast rotation trial within 0.2 ms of that."""
    from orientrack.calibration.clock import estimate_offset
    root = open_root(require_broad())
    for n in (1, 6):
        rec = read_broad(root.trial_path(n))
        assert abs(estimate_offset(rec.imu, rec.truth) * 1e3 + 2.42) < 0.2, n


def test_a_real_broad_trial_as_si_recordings_scores_as_bench_on_broad(tmp_path, capsys):
    """BROAD 6 written as a user's SI recording (its CSV, and a truth file of its movement rows with truth) scores
    as bench scores the trial: within 0.005 deg, the difference being the SI path's slerp across the truth's short
    gaps, which BROAD's protocol leaves unscored."""
    root = open_root(require_broad())
    rec = read_broad(root.trial_path(6))
    d = tmp_path / "mine"
    d.mkdir()
    from orientrack.data.imu_csv import write_imu_csv
    write_imu_csv(d / "06_mine.csv", rec.imu)
    keep = np.isin(rec.truth.t_s, rec.imu.t_s[rec.score_mask])
    write_track(d / "06_mine.truth.csv", Track(t_s=rec.truth.t_s[keep], quat_wxyz=rec.truth.quat_wxyz[keep]))
    runs = {}
    for label, data in (("broad", str(root.root)), ("si", str(d))):
        assert bench_main(["--datasets", "6", "--data-root", data, "--estimators", "gyro,ukf", "--no-plots",
                           "--out", str(tmp_path / label)]) == 0
        runs[label] = json.loads((tmp_path / label / "summary.json").read_text())["rows"][0]["results"]
    capsys.readouterr()
    for e in ("gyro", "ukf"):
        a, b = runs["broad"][e]["scores"], runs["si"][e]["scores"]
        for k in ("inclination_rmse_deg", "heading_rmse_deg", "total_rmse_deg"):
            assert abs(a[k] - b[k]) < 0.005, (e, k, a[k], b[k])


def test_vqf_offline_on_a_real_trial_matches_the_paper_metric(tmp_path, capsys):
    pytest.importorskip("vqf")
    root = require_broad()
    out = tmp_path / "run"
    assert bench_main(["--dataset", "6", "--data-root", str(root), "--estimators", "vqf_offline", "--no-plots",
                       "--out", str(out)]) == 0
    capsys.readouterr()
    run = out / "runs" / "6-vqf_offline"
    stats = json.loads((run / "stats.json").read_text())["scores"]
    paper = _paper_scores_of_run(run, open_root(root).trial_path(6))
    assert np.allclose(paper, [stats["inclination_rmse_deg"], stats["heading_rmse_deg"], stats["total_rmse_deg"]],
                       atol=0.01)
    assert 0.5 < stats["total_rmse_deg"] < 1.5  # offline VQF on a fast-rotation trial (BROAD paper: about 1 deg)


