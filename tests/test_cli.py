"""One smoke test per command and config file, plus config errors."""
import dataclasses
import json
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from orientrack import estimators
from orientrack.data import config
from orientrack.benchmarks.cli import bench_main, track_main
from orientrack.data.imu_csv import read_imu_csv, read_track, write_imu_csv
from orientrack.data.roots import DataRoot
from orientrack.data.model import InputError

REPO = Path(__file__).resolve().parents[1]


def test_bench_on_simulated_root(sim_root, tmp_path, capsys):
    out = tmp_path / "run"
    rc = bench_main(["--all-datasets", "--data-root", str(sim_root), "--estimators", "gyro", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "total RMSE deg" in text and "inclination RMSE deg" in text and "mean" in text
    assert "samples matched" in text and max(len(line) for line in text.splitlines()[1:] if not line.startswith("  dataset")) < 121
    for f in ("summary.md", "summary.csv", "summary.json", "config.toml", "info.json", "plots/dataset1.png",
              "runs/1-gyro/stats.json", "runs/2-gyro/track.tum"):
        assert (out / f).is_file(), f
    s = json.loads((out / "summary.json").read_text())
    assert s["rows"][0]["results"]["gyro"]["scores"]["n_matched"] > 1000
    # never overwritten unless asked
    rc = bench_main(["--dataset", "1", "--data-root", str(sim_root), "--estimators", "gyro", "--out", str(out)])
    assert rc == 2 and "exists already" in capsys.readouterr().err


def test_dataset_without_truth_is_listed(sim_root, tmp_path, capsys):
    import shutil
    root = tmp_path / "root"
    shutil.copytree(sim_root, root)
    (root / "vicon" / "viconRot2.mat").unlink()
    assert bench_main(["--all-datasets", "--data-root", str(root), "--estimators", "gyro", "--no-plots",
                       "--out", str(tmp_path / "o")]) == 0
    assert "2 (no ground truth)" in capsys.readouterr().out


@pytest.mark.parametrize("cfgfile", sorted((REPO / "data" / "configs").glob("*.toml")), ids=lambda p: p.name)
def test_shipped_config_files_load(cfgfile):
    cfg = estimators.load_config(str(cfgfile))
    assert cfg["bench"]["calibration"] in ("auto", "seed", "rig", "loo")


def test_config_unknown_keys_are_named(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[bench]\nskip_seconds = 3\n")
    with pytest.raises(InputError, match="unknown key 'skip_seconds'"):
        estimators.load_config(str(p))
    p.write_text("[estimators.gyro]\ninit_sec = 1\n")
    with pytest.raises(InputError, match="unknown parameter 'init_sec'"):
        estimators.load_config(str(p))
    p.write_text("[benchx]\n")
    with pytest.raises(InputError, match="unknown key 'benchx'"):
        estimators.load_config(str(p))
    p.write_text("[bench]\nexecutor = 5\n")
    with pytest.raises(InputError, match=r"\[bench\] executor: must be a string, got 5"):
        estimators.load_config(str(p))
    p.write_text("[panorama]\nwidht = 480\n")
    with pytest.raises(InputError, match=r"\[panorama\]: unknown key 'widht'"):
        estimators.load_config(str(p))
    p.write_text("[panorama]\nwidth = 480.5\n")
    with pytest.raises(InputError, match=r"\[panorama\] width: must be an integer, got 480.5"):
        estimators.load_config(str(p))
    with pytest.raises(InputError, match=r"\[panorama\]: unknown key 'hieght'"):
        estimators.load_config(None, config.parse_set(["panorama.hieght=3"]))
    assert estimators.load_config(None, config.parse_set(["panorama.width=960"]))["panorama"]["width"] == 960


def test_example_config_runs_end_to_end(tmp_path, monkeypatch, capsys):
    """The shipped example has every table; bench runs it as written (simulated data, panoramas from its
    [panorama] table, its estimator parameters) and panorama build takes the same file."""
    from orientrack.panorama.cli import panorama_main
    example = REPO / "data" / "configs" / "example.toml"
    cfg = estimators.load_config(str(example))
    assert set(cfg) == set(config.DEFAULTS)
    for section in ("bench", "panorama"):  # every key written out, so the file documents the whole schema
        assert set(tomllib.loads(example.read_text())[section]) == set(config.DEFAULTS[section])
    monkeypatch.chdir(tmp_path)
    assert bench_main(["--config", str(example), "--set", "bench.sim_datasets=1", "--out", "run"]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    pano = s["panorama"]["1"]
    assert pano["status"] == "ok" and pano["picked"] in cfg["bench"]["estimators"]
    assert (tmp_path / "run" / "config.toml").read_text().count("[estimators.") == 3
    sim = tmp_path / "results" / ".sim" / "seed0-n1"
    capsys.readouterr()
    assert panorama_main(["build", "--config", str(example), "--data-root", str(sim), "--calibration", "seed",
                          "--out", "pano"]) == 2  # estimator "best" belongs to bench
    assert "estimator 'best' picks among a bench run's" in capsys.readouterr().err
    assert panorama_main(["build", "--config", str(example), "--data-root", str(sim), "--calibration", "seed",
                          "--estimator", "ukf", "--out", "pano"]) == 0
    assert json.loads((tmp_path / "pano" / "metrics.json").read_text())["config"]["width"] == 960


def test_flags_override_file(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[bench]\nskip_s = 3.0\n[estimators.gyro]\ninit_s = 0.5\n")
    cfg = estimators.load_config(str(p), config.parse_set(["bench.skip_s=4.5", "gyro.init_s=0.25"]))
    assert cfg["bench"]["skip_s"] == 4.5 and cfg["estimators"]["gyro"]["init_s"] == 0.25


def test_track_mat_and_csv(sim_root, tmp_path, capsys):
    out = tmp_path / "a.tum"
    assert track_main([str(DataRoot(sim_root).imu_path(1)), "--estimator", "gyro", "--calibration", "seed",
                       "--out", str(out)]) == 0
    tr = read_track(out)
    assert len(tr) > 1000
    from orientrack.data.model import ImuSeq
    n = 200
    imu = ImuSeq(t_s=np.arange(n) / 500.0, gyr_rad_s=np.zeros((n, 3)), acc_m_s2=np.tile([0, 0, 9.81], (n, 1)))
    write_imu_csv(tmp_path / "i.csv", imu)
    assert track_main([str(tmp_path / "i.csv"), "--estimator", "gyro", "--set", "init_s=0.1",
                       "--out", str(tmp_path / "b.csv")]) == 0
    assert np.allclose(read_track(tmp_path / "b.csv").quat_wxyz[:, 0], 1.0)


def test_track_scores_and_plots_against_a_truth_file(tmp_path, capsys):
    """track --truth scores the track as score does (the same line), --plot draws bench's figure of it into a .png;
    outputs that exist are not overwritten without --force, and a truth that does not overlap the recording, a
    --plot that is not .png and --live with either are refused in one line with nothing written."""
    from orientrack.benchmarks.cli import score_main
    from orientrack.benchmarks import sim
    from orientrack.data.imu_csv import write_track
    from orientrack.data.mat import read_broad
    root = sim.generate_broad(tmp_path / "b", 1, seed=4, spec=dataclasses.replace(sim.BROAD_SPEC, duration_s=12.0))
    rec = read_broad(sorted(Path(root).glob("*.mat"))[0])
    write_imu_csv(tmp_path / "i.csv", rec.imu)
    write_track(tmp_path / "truth.tum", rec.truth)
    args = [str(tmp_path / "i.csv"), "--estimator", "ukf", "--out", str(tmp_path / "t.tum"), "--truth",
            str(tmp_path / "truth.tum")]
    assert track_main(args + ["--plot", str(tmp_path / "p.png")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert score_main([str(tmp_path / "t.tum"), "--truth", str(tmp_path / "truth.tum")]) == 0
    assert out[1] == capsys.readouterr().out.strip() and out[1].startswith("incl ")
    assert (tmp_path / "p.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert out[2] == f"plot -> {tmp_path / 'p.png'}"
    late = rec.truth.__class__(t_s=rec.truth.t_s + 1000.0, quat_wxyz=rec.truth.quat_wxyz)
    write_track(tmp_path / "late.tum", late)
    cases = (([*args[:4], str(tmp_path / "u.tum"), "--plot", str(tmp_path / "p.png")], "p.png: exists already"),
             ([*args[:4], str(tmp_path / "u.tum"), "--truth", str(tmp_path / "late.tum")], "no overlap in time"),
             ([*args[:4], str(tmp_path / "u.tum"), "--plot", str(tmp_path / "u.svg")], "--plot must end in .png"),
             ([str(tmp_path / "i.csv"), "--estimator", "ukf", "--live", "--out", "-", "--truth",
               str(tmp_path / "truth.tum")], "track the file without --live"),
             ([*args[:4], str(tmp_path / "u.tum"), "--set", "smoother.init_s=1"],
              "--set smoother.init_s=1: sets a parameter of smoother, but track runs ukf"))
    for argv, msg in cases:
        assert track_main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err
    assert not (tmp_path / "u.tum").exists() and not (tmp_path / "u.svg").exists()
    assert track_main(args + ["--force", "--plot", str(tmp_path / "p.png")]) == 0


def test_track_estimates_the_truth_clock_where_asked(tmp_path, capsys):
    """track --truth-clock estimate: a truth 20 ms late scores as the truth in the recording's clock does (within
    0.02 deg; as given it costs more than a degree), the offset is printed; asked without --truth it is refused."""
    from orientrack.benchmarks import sim
    from orientrack.data.imu_csv import write_track
    from orientrack.data.mat import read_broad
    root = sim.generate_broad(tmp_path / "b", 2, seed=4, spec=dataclasses.replace(sim.BROAD_SPEC, duration_s=20.0))
    rec = read_broad(sorted(Path(root).glob("*.mat"))[1])
    write_imu_csv(tmp_path / "i.csv", rec.imu)
    write_track(tmp_path / "truth.tum", rec.truth)
    write_track(tmp_path / "late.tum", rec.truth.__class__(t_s=rec.truth.t_s + 0.02, quat_wxyz=rec.truth.quat_wxyz))
    total = {}
    for label, truth, extra in (("clock", "truth.tum", []), ("given", "late.tum", []),
                                ("estimate", "late.tum", ["--truth-clock", "estimate"])):
        assert track_main([str(tmp_path / "i.csv"), "--estimator", "ukf", "--out", str(tmp_path / f"{label}.tum"),
                           "--truth", str(tmp_path / truth)] + extra) == 0
        out = capsys.readouterr().out.splitlines()
        total[label] = float(out[1].split(" total ")[1].split()[0])
        if label == "estimate":
            assert "; truth clock offset +" in out[0] and " ms (estimated)" in out[0]
            assert abs(float(out[0].split("truth clock offset ")[1].split()[0]) - 20.0) < 1.0
    assert abs(total["estimate"] - total["clock"]) < 0.02 and total["given"] > total["clock"] + 1.0, total
    assert track_main([str(tmp_path / "i.csv"), "--estimator", "ukf", "--out", str(tmp_path / "x.tum"),
                       "--truth-clock", "estimate"]) == 2
    assert "pass --truth too" in capsys.readouterr().err and not (tmp_path / "x.tum").exists()


def test_track_bad_input_exit_2_one_line(tmp_path):
    bad = tmp_path / "x.mat"
    bad.write_bytes(b"garbage")
    r = subprocess.run([sys.executable, "-c", "import sys; from orientrack.benchmarks.cli import track_main; "
                        "sys.exit(track_main(sys.argv[1:]))", str(bad), "--estimator", "gyro", "--out",
                        str(tmp_path / "o.tum")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr and str(bad) in r.stderr
    assert not (tmp_path / "o.tum").exists()


@pytest.mark.parametrize("name, sets", [("ukf_bias", []), ("smoother_fixed_lag", ['output="filtered"'])])
def test_track_live_streams_what_run_gives(sim_root, tmp_path, name, sets):
    """track --live through a pipe: one output row per sample, the same orientations as the batch run (both
    initialise on the first second), the stream consumed line by line (the fixed lag's filtered output)."""
    from orientrack import estimators
    from orientrack.calibration import model as cm, pipeline
    from orientrack.data.mat import read_imu_raw
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)
    imu = imu.select(imu.t_s < imu.t_s[0] + 12.0)
    write_imu_csv(tmp_path / "i.csv", imu)
    imu = read_imu_csv(tmp_path / "i.csv")  # what the stream carries: the CSV's digits, an SI CSV's timing
    lines = (tmp_path / "i.csv").read_text().splitlines(keepends=True)
    lines.insert(300, f"{imu.t_s[298] + 1e-4:.9f},nan,0,0,0,0,9.8\n")  # a NaN row between samples 298 and 299
    r = subprocess.run([sys.executable, "-c", "import sys; from orientrack.benchmarks.cli import track_main; "
                        "sys.exit(track_main(sys.argv[1:]))", "-", "--live", "--estimator", name,
                        *[x for s in sets for x in ("--set", s)], "--out", "-"],
                       input="".join(lines), capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "1 NaN/inf rows skipped" in r.stderr and r.stderr.count("\n") == 1
    rows = r.stdout.splitlines()
    assert rows[0] == "t_s,qw,qx,qy,qz" and len(rows) == len(imu) + 1
    q_live = np.array([[float(v) for v in row.split(",")[1:]] for row in rows[1:]])
    values = {"output": "filtered"} if sets else None
    head = imu.select(imu.t_s <= imu.t_s[0] + estimators.make_params(name).init_s)
    est = estimators.make(name, values)
    est.initialise(head)
    q_run = np.array([est.update(t, g, a) for t, g, a in zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2)])
    assert np.allclose(np.abs(np.sum(q_live * q_run, axis=1)), 1.0, atol=1e-9)
    batch = estimators.make(name, values).run(imu).quat_wxyz  # run() takes its noise statistics from the whole recording
    ang = np.degrees(2 * np.arccos(np.clip(np.abs(np.sum(q_live * batch, axis=1)), 0, 1)))
    assert ang.max() < 0.05


def test_track_live_lagged_fixed_lag_writes_every_row_once(sim_root, tmp_path):
    """track --live with smoother_fixed_lag's default (lagged) output: every sample's row once, in time order,
    the rows of update() + lagged_rows() (the last ones at the end of the stream)."""
    from orientrack import estimators
    from orientrack.calibration import model as cm, pipeline
    from orientrack.data.mat import read_imu_raw
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)
    imu = imu.select(imu.t_s < imu.t_s[0] + 8.0)
    write_imu_csv(tmp_path / "i.csv", imu)
    imu = read_imu_csv(tmp_path / "i.csv")  # what the stream carries: the CSV's digits, an SI CSV's timing
    r = subprocess.run([sys.executable, "-c", "import sys; from orientrack.benchmarks.cli import track_main; "
                        "sys.exit(track_main(sys.argv[1:]))", str(tmp_path / "i.csv"), "--live", "--estimator",
                        "smoother_fixed_lag", "--out", "-"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    rows = np.array([[float(v) for v in row.split(",")] for row in r.stdout.splitlines()[1:]])
    assert np.allclose(rows[:, 0], imu.t_s, atol=1e-9, rtol=0)
    est = estimators.make("smoother_fixed_lag")
    est.initialise(imu.select(imu.t_s <= imu.t_s[0] + est.params.init_s))
    q = []
    for t, g, a in zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2):
        est.update(t, g, a)
        q += list(est.lagged_rows()[1])
    q += list(est.lagged_rows(finish=True)[1])
    assert np.allclose(np.abs(np.sum(rows[:, 1:] * np.array(q), axis=1)), 1.0, atol=1e-9)


@pytest.mark.parametrize("args, stdin, msg", [
    (["--estimator", "smoother", "--out", "-"], None, "batch method"),
    (["--estimator", "ukf", "--out", "o.csv"], None, "--out -"),
    (["--estimator", "ukf", "--out", "-"], "t,gyr\n1,2\n", "header"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0\n", "line 3 has 6 columns"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,x\n", "line 3 is not numeric"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0.02,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n", "not after"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0,0,0,0,0,0,9.8\n10,0,0,0,0,0,9.8\n20,0,0,0,0,0,9.8\n",
     "stdin: the first 2 samples: median time step 10 s"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0,0,0,0,0,0,1\n0.01,0,0,0,0,0,1\n", "in g: --acc-unit g"),
    (["--estimator", "ukf", "--out", "-"], "HEADER\n0,0,0,9.8,0,0,0\n0.01,0,0,9.8,0,0,0\n", "swapped with the acc"),
    (["--estimator", "ukf", "--out", "-"],
     "HEADER\n0,0,0,0,0,0,9.8\n" + "".join(f"0.0{i},500,0,0,0,0,9.8\n" for i in (1, 2, 3)), "line 5: rates up to 500"),
])
def test_track_live_bad_input_exit_2_one_line(args, stdin, msg):
    from orientrack.data.io import IMU_CSV_HEADER
    text = (stdin or "HEADER\n0,0,0,0,0,0,9.8\n0.01,0,0,0,0,0,9.8\n").replace("HEADER", IMU_CSV_HEADER)
    r = subprocess.run([sys.executable, "-c", "import sys; from orientrack.benchmarks.cli import track_main; "
                        "sys.exit(track_main(sys.argv[1:]))", "-", "--live", *args],
                       input=text, capture_output=True, text=True)
    assert r.returncode == 2, r.stderr
    assert msg in r.stderr and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_track_live_reads_a_byte_order_mark_and_skips_a_corrupt_row():
    """A stream that starts with a byte-order mark is read as one without it; a row beyond any IMU's range is
    skipped and counted, as a NaN row is."""
    from orientrack.data.io import IMU_CSV_HEADER
    rows = [f"{k * 0.01:.2f},0,0,0.1,0,0,9.8" for k in range(200)]
    rows[50] = "0.50,1e30,0,0,0,0,9.8"
    r = subprocess.run([sys.executable, "-c", "import sys; from orientrack.benchmarks.cli import track_main; "
                        "sys.exit(track_main(sys.argv[1:]))", "-", "--live", "--estimator", "gyro", "--out", "-"],
                       input="\ufeff" + IMU_CSV_HEADER + "\n" + "\n".join(rows) + "\n", capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "199 samples streamed through gyro; 1 rows beyond 400 rad/s or 4000 m/s^2 (corrupt) skipped" in r.stderr
    assert len(r.stdout.splitlines()) == 200 and "0.500000000," not in r.stdout


def test_main_job_separates_the_estimators(tmp_path, monkeypatch, capsys):
    """The README's main job as it stands: the simulated rig calibrated leave-one-dataset-out from its own truth,
    where the smoother, the UKF and gyro integration score apart (each at most 0.8 times the next)."""
    monkeypatch.chdir(tmp_path)
    assert bench_main(["--all-datasets", "--estimators", "gyro,ukf,smoother", "--no-plots",
                       "--out", str(tmp_path / "run")]) == 0
    assert "leave-one-dataset-out calibration" in capsys.readouterr().out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    mean = {e: np.mean([r["results"][e]["scores"]["total_rmse_deg"] for r in s["rows"] if r["has_gt"]])
            for e in ("gyro", "ukf", "smoother")}
    assert mean["smoother"] < 0.8 * mean["ukf"] and mean["ukf"] < 0.8 * mean["gyro"], mean


def test_main_job_on_simulated_data_with_panoramas(tmp_path, monkeypatch, capsys):
    """The README's main job (no data root: the simulator), here with one dataset and its rendered camera."""
    monkeypatch.chdir(tmp_path)
    rc = bench_main(["--all-datasets", "--set", "bench.sim_datasets=1", "--estimators", "gyro,ukf,smoother",
                     "--panorama", "--out", str(tmp_path / "run")])
    assert rc == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "simulated datasets (a raw-count rig" in out and "[1], seed (datasheet)" in out and "panoramas" in out
    assert (tmp_path / "results" / ".sim" / "seed0-n1" / "cam" / "cam1.mat").is_file()
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["simulated"] and s["panorama"]["1"]["status"] == "ok"


def test_replay_writes_each_row_when_it_is_due(sim_root, tmp_path, capsys):
    """benchmarks.replay: the recording's rows in write_imu_csv's format, none before its stamp's time since the
    first (over the speed) on the clock it is given; a recording that is not SI is refused in one line."""
    from orientrack.benchmarks.replay import replay, replay_main
    from orientrack.calibration import model as cm, pipeline
    from orientrack.data.mat import read_imu_raw
    imu = pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)
    imu = imu.select(imu.t_s < imu.t_s[0] + 2.0)
    write_imu_csv(tmp_path / "i.csv", imu)
    imu = read_imu_csv(tmp_path / "i.csv")
    now = [0.0]
    out = []

    def sleep(s):
        assert s > 0
        now[0] += s

    replay(imu, lambda text: out.append((now[0], text)), speed=2.0, clock=lambda: now[0], sleep=sleep)
    assert "".join(t for _, t in out) == (tmp_path / "i.csv").read_text()
    k = 0
    for at, text in out[1:]:
        for line in text.splitlines():
            assert at >= (imu.t_s[k] - imu.t_s[0]) / 2.0 and float(line.split(",")[0]) == imu.t_s[k]
            k += 1
    assert k == len(imu) and now[0] >= (imu.t_s[-1] - imu.t_s[0]) / 2.0
    capsys.readouterr()
    assert replay_main([str(tmp_path / "i.csv"), "--speed", "1000"]) == 0
    assert capsys.readouterr().out == (tmp_path / "i.csv").read_text()
    for argv, msg in (([str(DataRoot(sim_root).imu_path(1))], "replay takes an SI recording"),
                      ([str(tmp_path / "i.csv"), "--speed", "0"], "speed must be a number > 0")):
        assert replay_main(argv) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1, err


def test_compact_tables_the_selected_rows_and_their_mean(sim_root, tmp_path, capsys):
    from orientrack.benchmarks import compact
    out = tmp_path / "run"
    assert bench_main(["--all-datasets", "--data-root", str(sim_root), "--estimators", "gyro", "--no-plots",
                       "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    total = {r["dataset"]: r["results"]["gyro"]["scores"]["total_rmse_deg"] for r in s["rows"] if r["has_gt"]}
    assert len(total) >= 2
    keep = sorted(total)[1:]  # not the first: the selection, not the file's order, decides
    capsys.readouterr()
    assert compact.main([str(out), "--metric", "total", "--datasets", ",".join(map(str, keep))]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = [ln for ln in lines if ln.startswith("| ") and ln.split("|")[1].strip().isdigit()]
    assert [int(r.split("|")[1]) for r in rows] == keep
    mean = next(ln for ln in lines if "**mean**" in ln)
    assert f"**{np.mean([total[k] for k in keep]):.2f}**" in mean
    # every row without --datasets; a selection the run does not hold, a bad metric: exit 2, one line
    assert compact.main([str(out), "--metric", "incl,total"]) == 0
    assert sum(ln.split("|")[1].strip().isdigit() for ln in capsys.readouterr().out.splitlines()
               if ln.startswith("| ")) == len(total)
    for args in (["--datasets", str(max(total) + 1)], ["--metric", "tilt"], ["--datasets", "x"]):
        assert compact.main([str(out), *args]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("compact: error:"), err
    assert compact.main([str(tmp_path / "none")]) == 2
    assert "not a bench run's summary" in capsys.readouterr().err
