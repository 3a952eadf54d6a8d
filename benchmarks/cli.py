"""Thin command-line shells: ``bench`` and ``track``. Exit codes: 0 ok, 2 bad input or usage, 1 internal error."""
from __future__ import annotations

import math
import os
import sys
from pathlib import Path

from orientrack.data.cli import Parser, guarded
from orientrack.data.model import TRUTH_MAX_GAP_S, InputError

FILE_ESTIMATOR = "smoother"  # track's estimator for a whole recording
LIVE_ESTIMATOR = "smoother_fixed_lag"  # track --live's


def _progress_bar():
    if os.environ.get("CI") or not sys.stderr.isatty():
        return None

    def show(i, n):
        w = 30
        k = int(w * i / n)
        sys.stderr.write(f"\r[{'#' * k}{'.' * (w - k)}] {i}/{n} datasets")
        if i == n:
            sys.stderr.write("\n")
        sys.stderr.flush()
    return show


@guarded
def bench_main(argv=None):
    from orientrack import estimators
    from orientrack.data import config
    from .bench import bench

    ap = Parser(prog="bench", description="Score estimators against motion-capture truth on every dataset.")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--all-datasets", action="store_true", help="every dataset under the data root")
    g.add_argument("--dataset", "--datasets", dest="dataset", type=str,
                   help="one dataset (BROAD, SI folder: trial) number, a range 1-9 or a list 1,3,5")
    ap.add_argument("--data-root", help="folder with imu/ vicon/ [cam/], a folder of BROAD trials, or a folder of SI "
                                        "recordings NN_name.csv with their truth NN_name.truth.csv or .tum; default: "
                                        "simulated datasets")
    ap.add_argument("--estimators", help="comma-separated registry names (default: all available)")
    ap.add_argument("--calibration", choices=["seed", "rig", "loo"],
                    help="a raw rig: datasheet scales (seed), --rig-file (rig) or fitted on the other datasets' "
                         "truth (loo); SI recordings are read as they are (seed)")
    ap.add_argument("--rig-file", help="with --calibration rig: a raw rig's calibration TOML (default "
                                       "calibration/rigs/ese650.toml)")
    ap.add_argument("--config", help="TOML config; flags override it")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE")
    ap.add_argument("--jobs", type=int)
    ap.add_argument("--executor", help="dask://HOST:PORT: run on that dask.distributed cluster (default: local pool)")
    ap.add_argument("--out", help="result folder (default results/<run-id>)")
    ap.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-repair", action="store_true", help="score raw faults (frozen gyro, gaps) as they are")
    ap.add_argument("--panorama", action="store_true",
                    help="also build each dataset's panorama ([panorama] estimator: a name or best; default smoother)")
    a = ap.parse_args(argv)
    over = config.parse_set(a.set)
    bo = over.setdefault("bench", {})
    if a.data_root:
        bo["data_root"] = a.data_root
    if a.dataset:
        bo["datasets"] = a.dataset
    elif a.all_datasets:
        bo["datasets"] = "all"
    if a.estimators:
        bo["estimators"] = [e.strip() for e in a.estimators.split(",") if e.strip()]
    if a.calibration:
        bo["calibration"] = a.calibration
    if a.rig_file:
        bo["rig_file"] = a.rig_file
    if a.jobs is not None:
        bo["jobs"] = a.jobs
    if a.executor is not None:
        bo["executor"] = a.executor
    if a.no_plots:
        bo["plots"] = False
    if a.no_repair:
        bo["repair"] = False
    if a.panorama:
        bo["panorama"] = True
    cfg = estimators.load_config(a.config, over)
    bench(cfg, a.out, force=a.force, progress=_progress_bar())
    return 0


def _estimator_from_args(a):
    """track's estimator: --estimator with its parameters from --config and --set (KEY or NAME.KEY)."""
    from orientrack import estimators
    from orientrack.data import config
    sets = [s if "." in s.partition("=")[0] else f"{a.estimator}.{s}" for s in a.set]
    for s in sets:
        if s.partition(".")[0] != a.estimator:
            raise InputError(f"--set {s}: sets a parameter of {s.partition('.')[0]}, but track runs {a.estimator} "
                             f"(KEY=VALUE sets one of its own)")
    cfg = estimators.load_config(a.config, config.parse_set(sets))
    return estimators.make(a.estimator, cfg["estimators"].get(a.estimator, {}))


def _track_live(a) -> int:
    """track --live: SI CSV rows from a file or stdin through update(), CSV orientation rows to stdout."""
    from orientrack.data.checks import BEYOND_LIMITS
    from . import live
    if a.out != "-":
        raise InputError("--live writes to standard output: pass --out - (a file would be half-written if the "
                         "stream stopped)")
    if a.imu_file != "-" and not a.imu_file.endswith(".csv"):
        raise InputError(f"{a.imu_file}: --live reads an SI .csv (or '-' for standard input)")
    est = _estimator_from_args(a)

    def write(line):
        sys.stdout.write(line)
        sys.stdout.flush()

    if a.imu_file == "-":
        counts = live.stream(est, sys.stdin, write, where="stdin", despike=a.despike)
    else:
        try:
            f = open(a.imu_file, errors="replace")
        except OSError as e:
            raise InputError(f"{a.imu_file}: cannot open ({e.strerror})") from None
        with f:
            counts = live.stream(est, f, write, where=a.imu_file, despike=a.despike)
    skipped = "".join(f"; {counts[k]} {what} skipped" for k, what in (
        ("skipped", "NaN/inf rows"), ("corrupt", f"rows {BEYOND_LIMITS} (corrupt)")) if counts[k])
    skipped += "".join(f"; {counts[k]} samples with the {what}" for k, what in (
        ("acc_clipped", "accelerometer clipped at its full scale (weighted as saturated)"),
        ("gyr_clipped", "gyro clipped at its full scale (their rotation underestimated)"),
        ("gyr_spikes", "rate a one-sample spike (put on its neighbours' line)"),
        ("acc_spikes", "specific force a one-sample spike (put on its neighbours' line)")) if counts[k])
    sys.stderr.write(f"track: {counts['samples']} samples streamed through {a.estimator}{skipped}\n")
    return 0


@guarded
def track_main(argv=None):
    from orientrack.calibration import pipeline, select
    from orientrack.calibration.faults import SPIKE_CONTEXT
    from orientrack.calibration.pipeline import read_si
    from orientrack.data.imu_csv import write_track
    from orientrack.data.mat import mat_kind, read_imu_raw

    ap = Parser(prog="track", description="Estimate the orientation track of one IMU recording.")
    ap.add_argument("imu_file", help="an SI CSV, a CSV described by the input flags, a ROS bag (.bag, .mcap, a "
                                     "rosbag2 folder), an ASL/EuRoC folder, a BROAD trial .mat or a raw ESE650 "
                                     "imuRawN.mat ('-' with --live: standard input)")
    ap.add_argument("--estimator", help=f"registry name (default: {FILE_ESTIMATOR} for a file, {LIVE_ESTIMATOR} "
                                        f"with --live)")
    ap.add_argument("--config", help="TOML config with [estimators.NAME] parameters and an [input] table")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="estimator parameter (KEY or NAME.KEY)")
    ap.add_argument("--calibration", choices=["seed", "rig"], default="rig",
                    help="for raw .mat files: the committed rig calibration (default) or the seed one")
    ap.add_argument("--rig-file", help="raw .mat files: the rig calibration TOML (default "
                                       "calibration/rigs/ese650.toml)")
    ap.add_argument("--topic", help="a bag's sensor_msgs/Imu topic (default: its only one)")
    _table_args(ap)
    ap.add_argument("--out", required=True, help="output track, .tum, .csv or .bag (geometry_msgs/PoseStamped on "
                                                 "/orientrack/pose; '-' with --live: standard output)")
    ap.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    ap.add_argument("--live", action="store_true",
                    help="stream an SI CSV sample by sample (update()), writing each orientation as it is known")
    ap.add_argument("--despike", action="store_true",
                    help="with --live: replace one-sample spikes of the rate or the specific force as a whole "
                         f"recording's are (each row then written {SPIKE_CONTEXT + 2} samples later)")
    ap.add_argument("--truth", help="a truth in the recording's clock (TUM or t_s,qw,qx,qy,qz CSV, a ROS bag's pose "
                                    "topic, an ASL folder or pose CSV): the track is also scored against it, as "
                                    "score scores it")
    ap.add_argument("--truth-topic", help="a truth bag's PoseStamped, Odometry or Imu topic (default: its only pose "
                                          "topic)")
    ap.add_argument("--plot", help="also draw the track, its error over time (with --truth) beside |a| - g, |omega| "
                                   "and the gyro-bias estimate into this .png (bench's figure)")
    ap.add_argument("--truth-clock", choices=["given", "estimate"], default="given",
                    help="with --truth: the truth is in the recording's clock (given, default), or estimate its "
                         "offset from the angular rates within +/- --truth-max-offset-s (as bench.truth_clock)")
    ap.add_argument("--truth-max-offset-s", type=float, default=0.5, metavar="S")
    _max_gap_arg(ap)
    a = ap.parse_args(argv)
    _check_positive_s(a.max_gap_s, "--max-gap-s")
    if a.truth_clock == "estimate" and not a.truth:
        raise InputError("--truth-clock estimate estimates the offset of --truth's clock; pass --truth too")
    _check_positive_s(a.truth_max_offset_s, "--truth-max-offset-s")
    a.estimator = a.estimator or (LIVE_ESTIMATOR if a.live else FILE_ESTIMATOR)
    if a.despike and not a.live:
        raise InputError("--despike is for --live: a whole recording's one-sample spikes are always replaced")
    spec = _table_spec(a, _config_input(a.config))
    if a.live:
        if spec is not None or a.topic:
            raise InputError("--live reads an SI CSV stream; the input flags and --topic are for a file")
        if a.truth or a.plot:
            raise InputError("--truth and --plot score and draw a whole track: track the file without --live")
        return _track_live(a)
    out = Path(a.out)
    if out.suffix not in (".tum", ".csv", ".bag"):
        raise InputError(f"{out}: --out must end in .tum, .csv or .bag")
    for f in [out] + ([Path(a.plot)] if a.plot else []):
        if f.exists() and not a.force:
            raise InputError(f"{f}: exists already (pass --force to overwrite)")
    if a.plot and Path(a.plot).suffix != ".png":
        raise InputError(f"{a.plot}: --plot must end in .png")
    gt = None
    if a.truth:
        from orientrack.data.inputs import read_truth
        gt = read_truth(a.truth, a.truth_topic)
    elif a.truth_topic:
        raise InputError("--truth-topic names a topic of --truth's bag; pass --truth too")
    est = _estimator_from_args(a)
    p = Path(a.imu_file)
    raw = p.suffix == ".mat" and mat_kind(p) != "broad"
    if raw and (spec is not None or a.topic):
        raise InputError(f"{p}: raw counts: the input flags and --topic are for CSVs and bags")
    note = ""
    if a.rig_file and not raw:
        raise InputError(f"{p}: --rig-file calibrates a raw rig's counts; an SI recording is read as it is")
    if raw:
        imu = pipeline.calibrate_raw(read_imu_raw(p), select.named(a.calibration, a.rig_file))
    else:
        imu = read_si(p, spec, a.topic)
        if imu.sample_timing == "start":
            note = "; each sample's rate held over the interval that starts at its stamp (sample_timing = start)"
    if gt is not None and a.truth_clock == "estimate":
        from orientrack.calibration.clock import estimate_offset
        offset = estimate_offset(imu, gt, max_lag_s=a.truth_max_offset_s, where=a.truth)
        gt = gt.in_imu_clock(offset, name=gt.name)
        note += f"; truth clock offset {offset * 1e3:+.2f} ms (estimated)"
    track = est.run(imu)
    res = None
    if gt is not None:
        from .metrics import score_tracks
        res = score_tracks(track, gt, max_gap_s=a.max_gap_s, where=f"{out} vs {a.truth}", keep=True)
    if out.suffix == ".bag":
        from orientrack.data.bag import write_bag_track
        write_bag_track(out, track, overwrite=a.force)
    else:
        write_track(out, track, overwrite=a.force)
    msg = f"track: {len(track)} samples, {imu.rate_hz:.1f} Hz, estimator {a.estimator} -> {out}{note}"
    if imu.faults:
        msg += "; faults: " + "; ".join(imu.faults)
    if gt is not None and gt.info.get("assumed"):
        msg += "; truth frames assumed: " + "; ".join(gt.info["assumed"])
    print(msg)
    if res is not None:
        print(_score_line(res))
        if res.get("hint"):
            sys.stderr.write(f"track: note: {res['hint']}\n")
    if a.plot:
        from orientrack.data.io import atomic_path
        from . import report
        plot = {"motion": report.plot_motion(imu),
                a.estimator: report.plot_estimate(track, *((res["scores"], res["errors"]) if res else ()))}
        if gt is not None:
            plot["gt"] = report.plot_truth(gt, imu.t_s[0], imu.t_s[-1])
        with atomic_path(a.plot, overwrite=True) as tmp:
            report.plot_dataset(tmp, 0, plot, title=f"{p.name}: {a.estimator}"
                                + (" (heading offset removed) vs truth" if gt is not None else ""))
        print(f"plot -> {a.plot}")
    return 0


TABLE_FLAGS = (("time", "--time", "COL", "the time column, by name or 0-based index (none: no time column, "
                 "--rate-hz)"),
               ("gyr", "--gyr", "X,Y,Z", "the gyro's x, y, z columns (names or indices; -NAME flips a sign)"),
               ("acc", "--acc", "X,Y,Z", "the accelerometer's x, y, z columns"),
               ("delimiter", "--delimiter", "D", "',' ';' 'tab' or 'space' (default: found from the header)"),
               ("time_unit", "--time-unit", "U", "s | ms | us | ns (default s)"),
               ("gyr_unit", "--gyr-unit", "U", "rad/s | deg/s (default rad/s)"),
               ("acc_unit", "--acc-unit", "U", "m/s^2 | g (default m/s^2)"),
               ("rate_hz", "--rate-hz", "HZ", "the sample rate of a table without a time column"),
               ("skip_rows", "--skip-rows", "N", "lines before the header line (default 0)"))


def _config_input(path: str | None) -> dict:
    """The [input] table of a config file (empty without one)."""
    if not path:
        return {}
    from orientrack import estimators
    return estimators.load_config(path)["input"]


def _table_args(ap) -> None:
    """The flags that describe a CSV in its own layout and units (data.table.TableSpec)."""
    g = ap.add_argument_group("a CSV in its own layout and units (default: the SI CSV's header and units)")
    for key, flag, metavar, text in TABLE_FLAGS:
        g.add_argument(flag, dest=f"in_{key}", metavar=metavar, help=text)


def _table_spec(a, base: dict | None = None):
    """The TableSpec the input flags describe over ``base`` (a config's [input] table), None without either."""
    from orientrack.data.table import TableSpec
    given = {key: getattr(a, f"in_{key}") for key, *_ in TABLE_FLAGS if getattr(a, f"in_{key}") is not None}
    if not given and not base:
        return None
    for key, cast in (("rate_hz", float), ("skip_rows", int)):
        if key in given:
            try:
                given[key] = cast(given[key])
            except ValueError:
                raise InputError(f"--{key.replace('_', '-')} {given[key]!r}: must be a number") from None
    if "delimiter" in given:
        given["delimiter"] = {"tab": "\t", "space": " "}.get(given["delimiter"], given["delimiter"])
    if "rate_hz" in given and "time" not in given:  # a rate without a time column
        given["time"] = None
    return TableSpec.from_dict({**(base or {}), **given}, where="input flags")


def _max_gap_arg(ap) -> None:
    ap.add_argument("--max-gap-s", type=float, default=TRUTH_MAX_GAP_S, metavar="S",
                    help=f"truth frames further apart than this are not slerped across (default {TRUTH_MAX_GAP_S:g})")


def _check_positive_s(value: float, flag: str) -> None:
    if not (value > 0 and math.isfinite(value)):
        raise InputError(f"{flag} {value}: must be a number of seconds > 0")


def _score_line(res: dict) -> str:
    return (f"incl {res['incl_rmse_deg']:.3f} heading {res['heading_rmse_deg']:.3f} total {res['total_rmse_deg']:.3f} "
            f"deg ({res['n_scored']} samples scored, heading offset {res['heading_offset_deg']:.2f} deg)")


@guarded
def score_main(argv=None):
    """score TRACK --truth TRUTH: the bench's scoring of any track against any truth (TUM or t_s,qw,qx,qy,qz CSV)."""
    from orientrack.data.imu_csv import read_track
    from orientrack.data.inputs import read_truth
    from orientrack.data.io import write_text
    from .metrics import score_tracks
    from .report import dumps_json

    ap = Parser(prog="score", description="Score an orientation track against a truth track (both TUM or "
                                           "t_s,qw,qx,qy,qz CSV): RMSE after constant heading offset removal.")
    ap.add_argument("track", help="estimated track, .tum or .csv")
    ap.add_argument("--truth", required=True, help="truth: .tum or .csv, a ROS bag's pose topic, an ASL folder or pose "
                                                "CSV (slerped to the track's stamps)")
    ap.add_argument("--truth-topic", help="a truth bag's pose topic (default: its only one)")
    ap.add_argument("--skip-s", type=float, default=0.0, help="seconds after the track's start not scored")
    _max_gap_arg(ap)
    ap.add_argument("--json", help="also write the numbers to this JSON file")
    ap.add_argument("--force", action="store_true", help="overwrite --json if it exists")
    a = ap.parse_args(argv)
    if not (a.skip_s >= 0):
        raise InputError(f"--skip-s {a.skip_s}: must be >= 0")
    _check_positive_s(a.max_gap_s, "--max-gap-s")
    if a.json and Path(a.json).exists() and not a.force:
        raise InputError(f"{a.json}: exists already (pass --force to overwrite)")
    est = read_truth(a.track, "/orientrack/pose") if a.track.endswith(".bag") else read_track(a.track, strict_unit=True)
    gt = read_truth(a.truth, a.truth_topic)
    res = score_tracks(est, gt, skip_s=a.skip_s, max_gap_s=a.max_gap_s, where=f"{a.track} vs {a.truth}")
    print(_score_line(res))
    if res.get("hint"):
        sys.stderr.write(f"score: note: {res['hint']}\n")
    if res["n_outside_truth"]:
        sys.stderr.write(f"score: {res['n_outside_truth']} track stamps outside the truth's span "
                         f"({res['t_truth_s'][0]:.3f}..{res['t_truth_s'][1]:.3f} s) not scored\n")
    if a.json:
        write_text(a.json, dumps_json(res), overwrite=True)
    return 0
