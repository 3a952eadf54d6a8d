"""Cross-corpus tuning: one parameter set for ESE650 and BROAD, chosen by leave-one-recording-out.

Every grid point is scored on every recording of both corpora (ESE650 datasets with truth, each calibrated with
its leave-one-out rig fit and clock offset as ``bench --calibration loo`` does; BROAD trials as they are), and of a
third where ``--si`` names a folder of SI recordings with truth files (bench's layout, data.io.SiRoot; scored in
the truth files' clock from 2 s on, as bench scores them). A
recording's cost is its total RMSE divided by offline VQF's on the same recording; a grid point's cost on a set of
recordings is the mean of those ratios per corpus, averaged over the corpora. For every recording r the grid
point with the lowest cost on all the other recordings is chosen and scored on r: the held-out figures. The
suggested default is the point chosen by the most folds (ties: the lowest cost over everything). ESE650's
calibrations are the bench's: the fit behind recording n excluded n only, so in the fold that holds out k the
other recordings' calibrations have seen k's truth (the estimator parameters never have).

    python -m orientrack.benchmarks.tune_corpora --ese650 ../shared/data/ese650 --broad ../shared/data/broad \\
        --estimator smoother --grid acc_noise_scale=10,30,100 --out docs/tuning/smoother_corpora.md
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import itertools
import sys
from collections import Counter

import numpy as np

from orientrack import estimators
from orientrack.data.io import SI_ROOT_KINDS, open_root
from orientrack.data.model import InputError
from orientrack.data.cli import guarded
from .evaluate import load_dataset
from .executor import executor
from .metrics import score
from .tune import parse_grid, write_report

REFERENCE = "vqf_offline"


def _recording(kind: str, root_path: str, n: int, est: str, points: list[dict], calib_args: dict | None) -> dict:
    """All grid points and the reference on one recording: {"point i": (incl, total), "ref": (incl, total)}."""
    root = open_root(root_path)
    if kind in SI_ROOT_KINDS:
        ds, off = load_dataset(root, n), 0.0
    else:
        from orientrack.calibration import select
        calib_for, clock_for = select.provider_from_args("loo", root, **calib_args)
        ds = load_dataset(root, n, calib_for)
        off = clock_for(n, ds)

    def run(name, values):
        try:
            s = score(estimators.make(name, values).run(ds.imu), ds.gt, clock_offset_s=off,
                      sample_mask=ds.score_mask)[0]
            return s.inclination_rmse_deg, s.total_rmse_deg
        except Exception:  # a diverging grid point is a bad grid point
            return float("inf"), float("inf")
    out = {"ref": run(REFERENCE, {})}
    for i, values in enumerate(points):
        out[i] = run(est, values)
    return out


def _cost(per: dict, recs: list, i: int) -> float:
    by = {}
    for r in recs:
        by.setdefault(r[0], []).append(per[r][i][1] / per[r]["ref"][1])
    return float(np.mean([np.mean(v) for v in by.values()]))


def tune(ese650: str | None, broad: str | None, est: str, grid: dict, fixed: dict | None = None,
         jobs: int = 2, ese650_datasets: list[int] | None = None, executor_spec: str = "",
         si: str | None = None) -> dict:
    fixed = fixed or {}
    keys = list(grid)
    points = [{**fixed, **dict(zip(keys, c))} for c in itertools.product(*(grid[k] for k in keys))]
    for p in points:
        estimators.make_params(est, p)
    tasks = []
    if ese650:
        from orientrack.calibration import select
        root = open_root(ese650)
        ds = [n for n in (ese650_datasets or root.datasets()) if root.has_vicon(n)]
        args = select.provider_args("loo", root, ds)
        tasks += [("ese650", ese650, n, args) for n in ds]
    if broad:
        tasks += [("broad", broad, n, None) for n in open_root(broad).datasets()]
    if si:
        root = open_root(si)
        if root.kind != "si":
            raise InputError(f"{si}: --si takes a folder of SI recordings NN_name.csv with truth files")
        with_truth = [n for n in root.datasets() if root.truth_path(n) is not None]
        if not with_truth:
            raise InputError(f"{si}: no recording has a truth file (NN_name.truth.csv or .truth.tum)")
        tasks += [("si", si, n, None) for n in with_truth]
    if not tasks:
        raise InputError("tune_corpora: give --ese650, --broad and/or --si")
    with executor(executor_spec, jobs) as ex:
        futs = {ex.submit(_recording, kind, path, n, est, points, a): (kind, n) for kind, path, n, a in tasks}
        per = {futs[f]: f.result() for f in cf.as_completed(futs)}
    recs = sorted(per)
    folds = []
    for r in recs:
        others = [x for x in recs if x != r]
        best = min(range(len(points)), key=lambda i: _cost(per, others, i))
        folds.append({"held_out": list(r), "chosen": best, "held_out_incl": per[r][best][0],
                      "held_out_total": per[r][best][1], "ref_total": per[r]["ref"][1],
                      "ref_incl": per[r]["ref"][0]})
    votes = Counter(f["chosen"] for f in folds)
    top = max(votes.values())
    chosen = min((i for i, v in votes.items() if v == top), key=lambda i: _cost(per, recs, i))
    table = {i: {"cost": _cost(per, recs, i),
                 **{f"{c}_{m}": float(np.mean([per[r][i][j] for r in recs if r[0] == c]))
                    for c in {r[0] for r in recs} for j, m in ((0, "incl"), (1, "total"))}}
             for i in range(len(points))}
    corpora = sorted({r[0] for r in recs})
    held = {c: {"incl": float(np.mean([f["held_out_incl"] for f in folds if f["held_out"][0] == c])),
                "total": float(np.mean([f["held_out_total"] for f in folds if f["held_out"][0] == c])),
                "ref_total": float(np.mean([f["ref_total"] for f in folds if f["held_out"][0] == c])),
                "ref_incl": float(np.mean([f["ref_incl"] for f in folds if f["held_out"][0] == c]))}
            for c in corpora}
    return {"estimator": est, "grid": grid, "fixed": fixed, "points": points, "folds": folds, "votes": votes[chosen],
            "chosen": {k: points[chosen][k] for k in keys}, "chosen_index": chosen, "table": table,
            "held_out": held, "per_recording": {f"{k}-{n}": v for (k, n), v in per.items()}}


def report_md(res: dict, command: str) -> str:
    keys = list(res["grid"])
    corpora = sorted(res["held_out"])
    lines = [f"# Cross-corpus leave-one-recording-out tuning: `{res['estimator']}`", "", f"Command: `{command}`", "",
             "Grid: " + "; ".join(f"`{k}` in {v}" for k, v in res["grid"].items()),
             f"Fixed: {res['fixed'] or 'none'}. Cost: total RMSE / {REFERENCE}'s on the same recording, mean per "
             "corpus, then over the corpora (tools: benchmarks/tune_corpora.py).", "",
             "| grid point | cost (all) | " + " | ".join(f"{c} incl / total" for c in corpora) + " |",
             "|---|---|" + "---|" * len(corpora)]
    for i, p in enumerate(res["points"]):
        t = res["table"][i]
        lines.append(f"| {', '.join(f'{k}={p[k]}' for k in keys)} | {t['cost']:.3f} | " +
                     " | ".join(f"{t[f'{c}_incl']:.2f} / {t[f'{c}_total']:.2f}" for c in corpora) + " |")
    lines += ["", "Held out (each recording scored with the point chosen without it):", "",
              "| corpus | held-out incl | held-out total | " + f"{REFERENCE} incl | {REFERENCE} total |",
              "|---|---|---|---|---|"]
    for c in corpora:
        h = res["held_out"][c]
        lines.append(f"| {c} | {h['incl']:.2f} | {h['total']:.2f} | {h['ref_incl']:.2f} | {h['ref_total']:.2f} |")
    lines += ["", f"Suggested defaults (chosen by {res['votes']} of {len(res['folds'])} folds): " +
              ", ".join(f"`{k} = {v}`" for k, v in res["chosen"].items()), ""]
    return "\n".join(lines)


@guarded(prog="tune_corpora")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.tune_corpora")
    ap.add_argument("--ese650", help="ESE650 data root (datasets with Vicon, leave-one-out calibration)")
    ap.add_argument("--broad", help="folder of BROAD trials")
    ap.add_argument("--si", help="folder of SI recordings with truth files (NN_name.csv, NN_name.truth.csv)")
    ap.add_argument("--estimator", required=True)
    ap.add_argument("--grid", action="append", default=[], required=True)
    ap.add_argument("--fixed", action="append", default=[], help="NAME=VALUE held fixed")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--executor", default="",
                    help="dask://HOST:PORT: run the recordings on that dask.distributed cluster (default: local pool)")
    ap.add_argument("--out", help="markdown report path (a .json beside it)")
    a = ap.parse_args(argv)
    grid = parse_grid(a.grid)
    fixed = {k: v[0] for k, v in parse_grid(a.fixed).items()}
    res = tune(a.ese650, a.broad, a.estimator, grid, fixed, a.jobs, executor_spec=a.executor, si=a.si)
    md = report_md(res, "python -m orientrack.benchmarks.tune_corpora " +
                   " ".join(argv if argv is not None else sys.argv[1:]))
    write_report(md, res, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
