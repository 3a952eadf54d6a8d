"""Leave-one-dataset-out tuning of estimator parameters (never tuned on the dataset it is scored on).

For every held-out dataset k of the training recordings (ESE650 1-9):
  1. calibrate the other datasets with a rig fit on the other datasets only (k unseen),
  2. score every grid point on them (mean total RMSE), pick the best,
  3. score that choice on k, calibrated with the same fit (k unseen).
The held-out scores are the honest estimate of what tuning buys. The suggested defaults are the grid
point chosen by the most folds (ties: lowest mean training cost); the report says how many folds chose it.

    python -m orientrack.benchmarks.studies.tune --data-root ../shared/data/ese650 --estimator ukf_bias \\
        --grid acc_noise_m_s2=0.3,0.6,1.2 --grid bias_rw_rad_s2_sqrt_hz=1e-5,1e-4,4e-4 --out docs/tuning/ukf_bias.md
"""
from __future__ import annotations

import argparse
import itertools
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from orientrack import estimators
from orientrack.calibration import fit as cfit
from orientrack.calibration.clock import estimate_offset
from orientrack.calibration.pipeline import calibrate_raw
from orientrack.data.io import write_text
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot
from orientrack.data.cli import guarded
from orientrack.data.config import parse_grid
from ..executor import executor
from ..metrics import score


def _fold(root_path: str, est: str, grid: dict, train: list[int], k: int, skip_s: float, fixed: dict,
          calibration: str = "loo") -> dict:
    root = DataRoot(root_path)
    others = [n for n in train if n != k]
    from orientrack.calibration import model as cm
    calib = cfit.fit(root, others) if calibration == "loo" else cm.SEED
    data = {}
    for n in train:
        imu = calibrate_raw(read_imu_raw(root.imu_path(n)), calib)
        gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
        data[n] = (imu, gt, estimate_offset(imu, gt) if calibration == "loo" else 0.0)
    keys = list(grid)
    costs = {}
    for combo in itertools.product(*(grid[k_] for k_ in keys)):
        params = estimators.make_params(est, {**fixed, **dict(zip(keys, combo))})
        per = {}
        for n in train:
            imu, gt, off = data[n]
            try:
                tr = estimators.estimator_class(est)(params).run(imu)
                per[n] = score(tr, gt, skip_s=skip_s, clock_offset_s=off)[0].total_rmse_deg
            except Exception:  # a diverging grid point is just a bad grid point
                per[n] = float("inf")
        costs[combo] = per
    train_cost = {c: float(np.mean([v for n, v in per.items() if n != k])) for c, per in costs.items()}
    best = min(train_cost, key=train_cost.get)
    return {"held_out": k, "best": list(best), "train_cost": train_cost[best], "held_out_total": costs[best][k],
            "keys": keys, "all_train_costs": {json.dumps(list(c)): v for c, v in train_cost.items()}}


def tune(root: DataRoot, est: str, grid: dict, train: list[int], skip_s: float = 2.0, jobs: int = 2,
         fixed: dict | None = None, calibration: str = "loo", executor_spec: str = "") -> dict:
    fixed = fixed or {}
    estimators.make_params(est, fixed)
    with executor(executor_spec, jobs) as ex:
        folds = list(ex.map(_fold, *zip(*[(str(root.root), est, grid, train, k, skip_s, fixed, calibration)
                                          for k in train])))
    votes = Counter(tuple(f["best"]) for f in folds)
    top = max(votes.values())
    cands = [c for c, v in votes.items() if v == top]
    mean_cost = {c: np.mean([f["all_train_costs"][json.dumps(list(c))] for f in folds]) for c in cands}
    chosen = min(cands, key=mean_cost.get)
    return {"estimator": est, "grid": grid, "fixed": fixed, "train": train, "folds": folds, "calibration": calibration,
            "chosen": dict(zip(folds[0]["keys"], chosen)), "votes": votes[chosen],
            "held_out_mean_total": float(np.mean([f["held_out_total"] for f in folds]))}


def report_md(res: dict, command: str) -> str:
    keys = list(res["grid"])
    lines = [f"# Leave-one-dataset-out tuning: `{res['estimator']}`", "", f"Command: `{command}`", "",
             "Grid: " + "; ".join(f"`{k}` in {v}" for k, v in res["grid"].items()),
             f"Fixed: {res['fixed'] or 'none'}; training datasets {res['train']}; cost = mean total RMSE (deg) over "
             "the fold's training datasets, " + ("each calibrated with a rig fit that excluded the held-out one."
                                                 if res["calibration"] == "loo" else "with the seed calibration."), "",
             "| held out | chosen " + " | ".join(keys) + " | train cost | held-out total RMSE |",
             "|---|" + "---|" * len(keys) + "---|---|"]
    for f in res["folds"]:
        lines.append(f"| {f['held_out']} | " + " | ".join(str(v) for v in f["best"]) +
                     f" | {f['train_cost']:.2f} | {f['held_out_total']:.2f} |")
    lines += ["", f"Mean held-out total RMSE with per-fold choices: **{res['held_out_mean_total']:.2f} deg**.",
              f"Suggested defaults (chosen by {res['votes']} of {len(res['folds'])} folds): " +
              ", ".join(f"`{k} = {v}`" for k, v in res["chosen"].items()), ""]
    return "\n".join(lines)


@guarded(prog="tune")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.tune")
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--estimator", required=True)
    ap.add_argument("--grid", action="append", default=[], required=True)
    ap.add_argument("--fixed", action="append", default=[], help="NAME=VALUE held fixed")
    ap.add_argument("--datasets", default="1-9")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--executor", default="", help="dask://HOST:PORT: run the folds on that dask.distributed cluster")
    ap.add_argument("--calibration", choices=["loo", "seed"], default="loo")
    ap.add_argument("--out", help="markdown report path (a .json beside it)")
    a = ap.parse_args(argv)
    from orientrack.data.config import parse_datasets
    root = DataRoot(a.data_root)
    grid = parse_grid(a.grid)
    fixed = {k: v[0] for k, v in parse_grid(a.fixed).items()}
    res = tune(root, a.estimator, grid, parse_datasets(a.datasets), jobs=a.jobs, fixed=fixed,
               calibration=a.calibration, executor_spec=a.executor)
    md = report_md(res, "python -m orientrack.benchmarks.studies.tune " + " ".join(argv if argv is not None else sys.argv[1:]))
    write_report(md, res, a.out)
    return 0


def write_report(md: str, res: dict, out: str | None) -> None:
    """Print a tuning report; with out, write it there and its results as JSON beside it."""
    print(md)
    if out:
        write_text(out, md)
        write_text(Path(out).with_suffix(".json"), json.dumps(res, indent=1, default=str))


if __name__ == "__main__":
    raise SystemExit(main())
