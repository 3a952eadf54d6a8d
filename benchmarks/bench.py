"""The benchmark run: every dataset x every estimator, scored, written atomically under one folder."""
from __future__ import annotations

import concurrent.futures as cf
import hashlib
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from orientrack import estimators
from orientrack.data.imu_csv import write_track
from orientrack.data.io import atomic_dir
from orientrack.data.roots import DataRoot, SI_ROOT_KINDS, open_root
from orientrack.data.model import InputError
from . import report
from orientrack.data.config import parse_datasets, to_toml
from .evaluate import evaluate, load_dataset
from .executor import executor

SIM_CACHE = Path("results") / ".sim"


def resolve_root(cfg: dict) -> tuple[DataRoot, bool]:
    """The data root of the run; without one, simulated datasets generated (once) under results/.sim/."""
    b = cfg["bench"]
    if b["data_root"]:
        return open_root(b["data_root"], b["cam_dir"] or None), False
    from orientrack.benchmarks import sim
    root = SIM_CACHE / f"seed{b['sim_seed']}-n{b['sim_datasets']}"
    sim.generate(root, n_datasets=b["sim_datasets"], seed=b["sim_seed"])
    dr = DataRoot(root)
    if b["panorama"]:  # the simulator's camera streams: a procedural texture seen along the truth
        from orientrack.panorama import pipeline
        from orientrack.panorama.render import procedural_texture
        tex = None
        for n in dr.datasets():
            if not dr.cam_path(n).is_file():
                tex = procedural_texture() if tex is None else tex
                pipeline.render_dataset(None, dr, n, root, texture=tex, calibration="seed")
    return dr, True


def run_dataset(root_path: str, cam_dir, n: int, est_names: list[str], est_params: dict, calib_kind: str,
                calib_args: dict, skip_s: float, max_gap_s: float, want_plot: bool, pano: dict | None = None,
                repair: bool = True, refresh_bias: bool = False, truth_max_offset_s: float | None = None,
                spec: dict | None = None) -> dict:
    """One job: all estimators on dataset n. Returns plain data (picklable) for the report. truth_max_offset_s (SI
    recordings and BROAD trials): the truth's clock offset is estimated within +/- that; None: the truth is in the
    recording's clock."""
    from orientrack.calibration import select
    root = open_root(root_path, cam_dir)
    if root.kind in SI_ROOT_KINDS:  # SI (no calibration to SI units); the truth in the IMU clock unless estimated
        ds = load_dataset(root, n, repair=repair, spec=spec)
        offset = 0.0
        if truth_max_offset_s is not None and ds.gt is not None:
            from orientrack.calibration.clock import estimate_offset
            offset = estimate_offset(ds.imu, ds.gt, max_lag_s=truth_max_offset_s,
                                     where=ds.info.get("truth_file", ds.info["imu_file"]))
            ds.info["truth_clock"] = "estimated"
    else:
        calib_for, clock_for = select.provider_from_args(calib_kind, root, **calib_args)
        ds = load_dataset(root, n, calib_for, repair, refresh_bias)
        offset = clock_for(n, ds) if ds.gt is not None else 0.0
    out = {"dataset": n, "has_gt": ds.gt is not None, "info": {**ds.info, "clock_offset_s": offset},
           "results": {}, "tracks": {}, "truths": {}, "plot": {}}
    if ds.gt is not None and want_plot:
        out["plot"]["gt"] = report.plot_truth(ds.gt.in_imu_clock(offset), ds.imu.t_s[0], ds.imu.t_s[-1])
    if want_plot:
        out["plot"]["motion"] = report.plot_motion(ds.imu)
    for name in est_names:
        params = estimators.make_params(name, est_params.get(name, {}))
        res = evaluate(name, ds.imu, ds.gt, params, skip_s=skip_s, clock_offset_s=offset, max_gap_s=max_gap_s,
                       dataset=n, score_mask=ds.score_mask)
        entry = {"samples_per_s": res.samples_per_s, "scores": None if res.scores is None else res.scores.as_dict(),
                 "info": {k: v for k, v in res.info.items() if isinstance(v, (int, float, str, bool, list, dict))}}
        out["results"][name] = entry
        out["tracks"][name] = res.track
        out["truths"][name] = res.truth_track
        if want_plot:
            out["plot"][name] = report.plot_estimate(res.track, res.scores, res.errors)
    if pano is not None:
        out["panorama"] = _panorama_job(root, n, ds, out, offset, pano)
    return out


def _panorama_job(root: DataRoot, n: int, ds, out: dict, offset: float, pano: dict) -> dict:
    """Panoramas of dataset n from the picked estimator and from Vicon (same frames), with their scores."""
    from orientrack.panorama import pipeline, quality
    from orientrack.panorama.build import build
    if not root.cam_path(n).is_file():
        return {"status": f"no camera file {root.cam_path(n)}"}
    frames, t_cam = pipeline.load_frames(root, n)
    pick = pano["estimator"]
    scored = {e: r["scores"]["total_rmse_deg"] for e, r in out["results"].items() if r["scores"]}
    if pick == "best":
        pick = min(scored, key=scored.get) if scored else pano["unscored"]
    if pick not in out["tracks"]:
        return {"status": f"estimator {pick} was not run"}
    W, H, off_cam = pano["width"], pano["height"], pano["clock_offset_s"]
    cam = pipeline.camera_for(frames, pano)
    res = build(frames, t_cam, out["tracks"][pick], W, H, cam, off_cam)
    ref = None
    if ds.gt is not None and pano["reference"]:
        gt = ds.gt.in_imu_clock(offset, name="vicon")
        ref = build(frames, t_cam, gt, W, H, cam, off_cam)
    entry = {"status": "ok", "picked": pick, "scores": quality.scores(res, ref),
             "images": {pick: res.image, **({"vicon": ref.image} if ref is not None else {})}}
    if ref is not None:
        entry["vicon_scores"] = quality.scores(ref)
    return entry


def _versions() -> dict:
    out = {"python": sys.version.split()[0], "platform": platform.platform(), "machine": platform.machine(),
           "cpus": os.cpu_count()}
    for pkg in ("orientrack", "numpy", "scipy", "numba", "gtsam", "opencv-python-headless", "matplotlib", "vqf",
                "imufusion", "ahrs"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def _row_notes(r: dict, kind: str) -> list[str]:
    """The printed notes on one dataset of a run (root kind ``kind``): what was scored, the truth's state and each
    estimator's heading offset."""
    info = r["info"]
    if not r["has_gt"]:
        return [info.get("trial", ""), "no truth file: not scored"] if kind == "si" else ["no ground truth: not scored"]
    first = next(iter(r["results"].values()))
    n = first["scores"]["n_matched"] if first["scores"] else None
    tinfo = info.get("truth", {})
    if kind == "broad":
        out = [info.get("trial", "")] + ([f"{n} movement samples scored"] if n is not None else [])
        out.append(f"truth NaN rows {tinfo.get('truth_nan_rows', 0)} "
                   f"({tinfo.get('truth_nan_in_movement', 0)} in the movement phase, not scored)")
    elif kind == "si":
        out = [info.get("trial", "")] + ([f"{n} samples scored"] if n is not None else [])
        out.append(f"truth {tinfo['frames']} frames, {tinfo['span_s'][0]:.2f}-{tinfo['span_s'][1]:.2f} s")
        hints = {e: res["info"]["truth_hint"] for e, res in r["results"].items() if "truth_hint" in res["info"]}
        if hints:  # the first one, and how many estimators found their truth better read another way
            e, hint = next(iter(hints.items()))
            out.append(f"note ({len(hints)} of {len(r['results'])} estimators; {e}): {hint}")
    else:
        vinfo = info.get("vicon", {})
        out = [f"{n} samples matched"] if n is not None else []
        out.append(f"clock offset {info['clock_offset_s'] * 1e3:.1f} ms")
        out.append(f"vicon NaN frames {vinfo.get('nan_frames', 0)}, stamp jitter {vinfo.get('stamp_jitter_ms', 0):.1f} ms")
        if vinfo.get("glitch_frames"):
            spans = ", ".join(f"{a:.2f}-{b:.2f} s" for a, b in vinfo["glitch_intervals_s"])
            out.append(f"vicon glitch frames dropped {vinfo['glitch_frames']} ({spans} of the Vicon clock)")
        elif vinfo.get("jumps"):
            out.append(f"vicon jumps without a return {vinfo['jumps']} (kept; scores may be off)")
    if info.get("truth_clock") == "estimated":
        out.append(f"truth clock offset {info['clock_offset_s'] * 1e3:+.2f} ms (estimated)")
    offs = ", ".join(f"{e} {res['scores']['heading_offset_deg']:.1f}" for e, res in r["results"].items()
                     if res["scores"])
    out.append(f"heading offsets deg: {offs}")
    return out


def bench(cfg: dict, out_dir: str | None = None, force: bool = False, progress=None, echo=print) -> dict:
    """Run the benchmark described by ``cfg``; write results atomically to ``out_dir``; return the summary."""
    b = cfg["bench"]
    root, simulated = resolve_root(cfg)
    if b["calibration"] == "auto":  # the simulated rig's calibration learned from its truth, as a user's would be
        with_truth = [n for n in root.datasets() if root.has_vicon(n)] if simulated else []
        b["calibration"] = "loo" if len(with_truth) >= 2 else "seed"
    all_ds = root.datasets()
    want = parse_datasets(b["datasets"])
    datasets = all_ds if want is None else want
    missing = [n for n in datasets if n not in all_ds]
    broad = root.kind == "broad"
    si = root.kind in SI_ROOT_KINDS
    if missing:
        what = {"broad": "trial file", "si": "recording"}.get(root.kind, "imuRaw file")
        raise InputError(f"{root.root}: no {what} for dataset(s) {missing} (found {all_ds})")
    est_names = list(b["estimators"]) or [e for e in estimators.available()]
    for e in est_names:
        estimators.estimator_class(e)
    cfg_hash = hashlib.sha256(to_toml(cfg).encode()).hexdigest()[:8]
    run_id = time.strftime("%Y%m%d-%H%M%S") + f"-{cfg_hash}"
    out = Path(out_dir) if out_dir else Path("results") / run_id
    if out.exists() and not force:
        raise InputError(f"{out}: exists already (choose another --out or pass --force)")
    if b["truth_clock"] == "estimate" and not si:
        raise InputError(f"{root.root}: truth_clock = \"estimate\" is for SI recordings and BROAD trials (a raw rig's "
                         f"clock offset is estimated with --calibration rig or loo)")
    from orientrack.calibration import select
    if cfg["input"] and root.kind != "si":
        raise InputError(f"{root.root}: an [input] table describes CSV recordings; this root's recordings say their own "
                         f"layout")
    if si and b["calibration"] != "seed":
        raise InputError(f"{root.root}: SI recordings are read as they are (calibration seed); calibration "
                         f"{b['calibration']!r} calibrates a raw rig")
    calib_args = {} if si else select.provider_args(b["calibration"], root, datasets, b["rig_file"] or None)
    t_start = time.perf_counter()
    rows = {}
    with executor(b["executor"], b["jobs"]) as ex:
        # a dataset without truth has no best: it takes the smoother, else the first estimator
        pano = {**cfg["panorama"], "unscored": "smoother" if "smoother" in est_names else est_names[0]} \
            if b["panorama"] else None
        if pano and pano["estimator"] != "best" and pano["estimator"] not in est_names:
            raise InputError(f"[panorama] estimator {pano['estimator']}: not among the estimators of this run "
                             f"({', '.join(est_names)}); add it or --set panorama.estimator=best")
        futs = {ex.submit(run_dataset, str(root.root), str(root.cam_dir), n, est_names, cfg["estimators"],
                          b["calibration"], calib_args, b["skip_s"], b["max_gap_s"], b["plots"], pano, b["repair"],
                          b["refresh_bias"], b["truth_max_offset_s"] if b["truth_clock"] == "estimate" else None,
                          cfg["input"]): n
                for n in datasets}
        for i, f in enumerate(cf.as_completed(futs)):
            rows[futs[f]] = f.result()
            if progress:
                progress(i + 1, len(futs))
    rows = [rows[n] for n in datasets]
    header, cells = report.table_rows(rows, est_names)
    cal_note = {"seed": "seed (datasheet) calibration, no clock offset",
                "rig": "rig calibration (fitted on datasets 1-9: scores on 1-9 are NOT held out)",
                "loo": "leave-one-dataset-out calibration (each dataset scored with a fit that excluded it)"}
    if broad:
        clock = ("truth clock offsets estimated from the angular rates: NOT the BROAD protocol, which scores the "
                 "truth as given" if b["truth_clock"] == "estimate" else "truth in the IMU clock")
        title = (f"orientrack bench: BROAD trials {datasets} in {root.root} (SI, {clock}), "
                 f"{'' if b['repair'] else 'faults NOT repaired, '}RMSE deg over each trial's movement samples after "
                 f"constant heading offset removal; kS/s = thousand IMU samples per second")
    elif si:
        clock = ("each truth file's clock offset estimated" if b["truth_clock"] == "estimate"
                 else "truth files in the recordings' clock")
        what = root.WHAT.split(" (")[0]
        title = (f"orientrack bench: {what} {datasets} in {root.root} ({clock}), "
                 f"{'' if b['repair'] else 'faults NOT repaired, '}RMSE deg after constant heading offset removal, "
                 f"first {b['skip_s']} s skipped; kS/s = thousand IMU samples per second")
    else:
        what = ("simulated datasets (a raw-count rig whose scales, offsets and axes are off its datasheet, a "
                "drifting gyro bias, rotation up to 2.5 rad/s with linear acceleration)" if simulated
                else f"{root.root} datasets")
        title = (f"orientrack bench: {what} {datasets}, "
                 f"{cal_note[b['calibration']]}{'' if b['repair'] else ', faults NOT repaired'}; RMSE deg after "
                 f"constant heading offset removal, first {b['skip_s']} s skipped; kS/s = thousand IMU samples per "
                 f"second")
    text = report.metric_tables(rows, est_names)  # the full table: summary.csv / summary.md
    group_header, group_cells = report.group_rows(rows, est_names) if si else (None, None)
    pano_rows = [(r["dataset"], r["panorama"]) for r in rows if r.get("panorama")]
    pano_text = report.panorama_table(pano_rows) if pano_rows else ""
    summary = {"run_id": run_id, "title": title, "datasets": datasets, "estimators": est_names,
               "calibration": b["calibration"], "simulated": simulated,
               "rows": [{k: r[k] for k in ("dataset", "has_gt", "results", "info")} for r in rows],
               "panorama": {str(n): {k: v for k, v in p.items() if k != "images"} for n, p in pano_rows},
               "groups": None if not group_cells else [dict(zip(group_header, c)) for c in group_cells],
               "wall_s": time.perf_counter() - t_start}
    with atomic_dir(out, overwrite=force) as tmp:
        (tmp / "summary.md").write_text(f"# {title}\n\n" + report.format_md(header, cells) + "\n" +
                                        (f"\n## Group means\n\n{report.format_md(group_header, group_cells)}\n"
                                         if group_cells else "") +
                                        (f"\n## Panoramas\n\n{pano_text}\n" if pano_text else ""))
        if group_cells:
            (tmp / "groups.csv").write_text(report.format_csv(group_header, group_cells))
        for n, p in pano_rows:
            for name, img in p.get("images", {}).items():
                (tmp / "panorama").mkdir(exist_ok=True)
                from orientrack.panorama.pipeline import save_png
                save_png(tmp / "panorama" / f"dataset{n}_{name}.png", img)
        (tmp / "summary.csv").write_text(report.format_csv(header, cells))
        report.write_json(tmp / "summary.json", summary)
        (tmp / "config.toml").write_text(to_toml(cfg))
        report.write_json(tmp / "info.json", {"run_id": run_id, "versions": _versions(), "command": sys.argv,
                                              "inputs": {r["dataset"]: r["info"] for r in rows}})
        for r in rows:
            for name, res in r["results"].items():
                d = tmp / "runs" / f"{r['dataset']}-{name}"
                d.mkdir(parents=True)
                report.write_json(d / "stats.json", {"scores": res["scores"], "samples_per_s": res["samples_per_s"]})
                report.write_json(d / "info.json", {"estimator": name, "dataset": r["dataset"], **res["info"],
                                                    "params": cfg["estimators"].get(name, {}),
                                                    "faults": r["info"].get("faults", [])})
                write_track(d / "track.tum", r["tracks"][name])
                if r["truths"].get(name) is not None:
                    write_track(d / "truth.tum", r["truths"][name])
            if b["plots"] and r["plot"]:
                (tmp / "plots").mkdir(exist_ok=True)
                report.plot_dataset(tmp / "plots" / f"dataset{r['dataset']}.png", r["dataset"], r["plot"])
    echo(title)
    echo(text)
    if group_cells:
        echo("group means over trials (trials.json groups; total deg, inclination deg in brackets):")
        echo(report.format_text(group_header, group_cells))
    for r in rows:
        faults = r["info"].get("faults") or []
        extra = _row_notes(r, root.kind)
        rest = r["info"].get("rest_intervals_s") or []
        if rest:
            extra.append("rest " + ", ".join(f"{a:.1f}-{b:.1f} s" for a, b in rest))
        if faults:
            extra.append("faults: " + "; ".join(faults))
        echo(f"  dataset {r['dataset']}: " + "; ".join(extra))
    if pano_text:
        echo("panoramas (misalignment vs the Vicon panorama of the same frames; consistency = colour std of "
             "overlapping frames, 0-255):")
        echo(pano_text)
    echo(f"wrote {out}")
    summary["out"] = str(out)
    return summary
