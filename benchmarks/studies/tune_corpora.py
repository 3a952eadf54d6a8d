"""Cross-corpus tuning: one parameter set for every corpus, chosen on whole groups of recordings held out.

Every grid point is scored on every recording of each corpus given: ESE650 datasets with truth (each calibrated
with its leave-one-out rig fit and clock offset, as ``bench --calibration loo`` does), BROAD trials as they are, and
a folder of SI recordings with truth files (``--si``, bench's layout, scored in the truth files' clock from 2 s on).
A recording's cost is its total RMSE divided by offline VQF's on the same recording.

Folds hold out a whole group (``fold_group``): a kind of motion in BROAD (the trial's name without its take
letter, the stationary-magnet trials as one group and the attached-magnet trials as one), each ESE650 dataset, an
SI recording's groups from its ``trials.json`` (else its name without a take letter). For every group the grid
point with the lowest cost on the other groups (a group's cost: the mean of its recordings' ratios; a set's cost:
the mean over each corpus's groups, then over the corpora) is chosen and scored on the held-out group.

The decision (``decide``): against the baseline point (the estimator's current defaults, added to the grid when
missing), the folds' held-out choices change the default only if, on each corpus separately, they lower both the
mean and the median of the held-out group costs, and the median of the per-group differences is below zero. The
suggested point is the one most folds chose (ties: the lowest cost over everything).

    python -m orientrack.benchmarks.studies.tune_corpora --ese650 ../shared/data/ese650 --broad ../shared/data/broad \\
        --estimator smoother --grid acc_noise_scale=10,30,100 --out smoother_acc_noise.md
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import itertools
import re
import sys
from collections import Counter

import numpy as np

from orientrack import estimators
from orientrack.data.roots import SI_ROOT_KINDS, open_root
from orientrack.data.model import InputError
from orientrack.data.cli import guarded
from ..evaluate import load_dataset
from ..executor import executor
from ..metrics import score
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


TAKE = re.compile(r"^\d+_|_([A-Z]|\d+cm)$")  # the number before a trial's name, the take after it


def fold_group(kind: str, n: int, name: str = "", groups: list[str] | None = None) -> str:
    """The group a recording is held out with: ``ese650-N`` for an ESE650 dataset; for BROAD the trial's name
    without its number and take (``undisturbed_slow_rotation``; the magnet trials' takes are letters or a
    distance, so the stationary and the attached ones each form one group); for an SI recording its trials.json
    groups joined with ``+``, else its name without number and take."""
    if kind == "ese650":
        return f"ese650-{n}"
    if kind == "si" and groups:
        return f"si-{'+'.join(groups)}"
    return f"{kind}-{TAKE.sub('', name) or n}"


def _ratios(per: dict, recs: list, i) -> dict:
    """{group: mean total ratio to the reference over its recordings} of grid point i."""
    by = {}
    for r in recs:
        by.setdefault(r[2], []).append(per[r][i][1] / per[r]["ref"][1])
    return {g: float(np.mean(v)) for g, v in by.items()}


def _cost(per: dict, recs: list, i) -> float:
    """Mean over each corpus's groups of the group cost, then over the corpora."""
    by = {}
    for g, c in _ratios(per, recs, i).items():
        by.setdefault(g.split("-", 1)[0], []).append(c)
    return float(np.mean([np.mean(v) for v in by.values()]))


def decide(folds: list[dict]) -> dict:
    """Per corpus (from each fold: corpus, held-out cost of the folds' choice, baseline cost on the same group):
    mean and median of both, the median per-group difference, and whether the choices win there; ``change`` when
    they win on every corpus."""
    out = {}
    for c in sorted({f["corpus"] for f in folds}):
        fs = [f for f in folds if f["corpus"] == c]
        held, base = np.array([f["held_out_cost"] for f in fs]), np.array([f["baseline_cost"] for f in fs])
        diff = held - base
        out[c] = {"groups": len(fs), "held_mean": float(held.mean()), "base_mean": float(base.mean()),
                  "held_median": float(np.median(held)), "base_median": float(np.median(base)),
                  "median_diff": float(np.median(diff)), "wins": int((diff < -1e-9).sum()),
                  "losses": int((diff > 1e-9).sum())}
        out[c]["win"] = bool(held.mean() < base.mean() and np.median(held) < np.median(base)
                             and np.median(diff) < 0)
    return {"corpora": out, "change": bool(out) and all(v["win"] for v in out.values())}


def tune(ese650: str | None, broad: str | None, est: str, grid: dict, fixed: dict | None = None,
         jobs: int = 2, ese650_datasets: list[int] | None = None, executor_spec: str = "",
         si: str | None = None, baseline: dict | None = None) -> dict:
    """``baseline``: the point the folds' choices must beat (default: the estimator's current defaults); to
    re-check an option, the point without it."""
    fixed = fixed or {}
    keys = list(grid)
    points = [{**fixed, **dict(zip(keys, c))} for c in itertools.product(*(grid[k] for k in keys))]
    defaults = estimators.make_params(est, fixed)
    baseline = {**fixed, **{k: getattr(defaults, k) for k in keys}, **(baseline or {})}
    for p in points:
        estimators.make_params(est, p)
    if estimators.make_params(est, baseline) not in [estimators.make_params(est, p) for p in points]:
        points.append(baseline)
    base_i = [estimators.make_params(est, p) for p in points].index(estimators.make_params(est, baseline))
    tasks = []
    if ese650:
        from orientrack.calibration import select
        root = open_root(ese650)
        ds = [n for n in (ese650_datasets or root.datasets()) if root.has_vicon(n)]
        args = select.provider_args("loo", root, ds)
        tasks += [("ese650", ese650, n, args, fold_group("ese650", n)) for n in ds]
    if broad:
        root = open_root(broad)
        tasks += [("broad", broad, n, None, fold_group("broad", n, root.name(n))) for n in root.datasets()]
    if si:
        root = open_root(si)
        if root.kind != "si":
            raise InputError(f"{si}: --si takes a folder of SI recordings NN_name.csv with truth files")
        with_truth = [n for n in root.datasets() if root.truth_path(n) is not None]
        if not with_truth:
            raise InputError(f"{si}: no recording has a truth file (NN_name.truth.csv or .truth.tum)")
        tasks += [("si", si, n, None, fold_group("si", n, root.name(n), root.groups(n))) for n in with_truth]
    if not tasks:
        raise InputError("tune_corpora: give --ese650, --broad and/or --si")
    with executor(executor_spec, jobs) as ex:
        futs = {ex.submit(_recording, kind, path, n, est, points, a): (kind, n, grp)
                for kind, path, n, a, grp in tasks}
        per = {futs[f]: f.result() for f in cf.as_completed(futs)}
    recs = sorted(per)
    folds = []
    for grp in sorted({r[2] for r in recs}):
        held, others = [r for r in recs if r[2] == grp], [r for r in recs if r[2] != grp]
        best = min(range(len(points)), key=lambda i: _cost(per, others, i))
        folds.append({"held_out": grp, "corpus": held[0][0], "recordings": [r[1] for r in held], "chosen": best,
                      "held_out_cost": _ratios(per, held, best)[grp],
                      "baseline_cost": _ratios(per, held, base_i)[grp],
                      "held_out_incl": float(np.mean([per[r][best][0] for r in held])),
                      "held_out_total": float(np.mean([per[r][best][1] for r in held])),
                      "ref_incl": float(np.mean([per[r]["ref"][0] for r in held])),
                      "ref_total": float(np.mean([per[r]["ref"][1] for r in held]))})
    votes = Counter(f["chosen"] for f in folds)
    top = max(votes.values())
    chosen = min((i for i, v in votes.items() if v == top), key=lambda i: _cost(per, recs, i))
    corpora = sorted({r[0] for r in recs})
    table = {i: {"cost": _cost(per, recs, i),
                 **{f"{c}_{m}": float(np.mean([per[r][i][j] for r in recs if r[0] == c]))
                    for c in corpora for j, m in ((0, "incl"), (1, "total"))}}
             for i in range(len(points))}
    held = {c: {m: float(np.mean([f[m] for f in folds if f["corpus"] == c]))
                for m in ("held_out_incl", "held_out_total", "ref_incl", "ref_total")} for c in corpora}
    return {"estimator": est, "grid": grid, "fixed": fixed, "points": points, "baseline_index": base_i,
            "folds": folds, "votes": votes[chosen], "chosen": {k: points[chosen][k] for k in keys},
            "chosen_index": chosen, "table": table, "held_out": held, "decision": decide(folds),
            "per_recording": {f"{k}-{n}": {str(i): v for i, v in x.items()} for (k, n, _g), x in per.items()}}


def report_md(res: dict, command: str) -> str:
    keys = list(res["grid"])
    corpora = sorted(res["held_out"])

    def point(i):
        p = res["points"][i]
        return ", ".join(f"{k}={p[k]}" for k in keys)
    lines = [f"# Grouped held-out tuning: `{res['estimator']}`", "", f"Command: `{command}`", "",
             "Grid: " + "; ".join(f"`{k}` in {v}" for k, v in res["grid"].items()),
             f"Fixed: {res['fixed'] or 'none'}. Baseline: {point(res['baseline_index'])}. "
             f"Cost: total RMSE / {REFERENCE}'s on the same recording, mean per group, per corpus, then over the "
             "corpora (benchmarks/tune_corpora.py).", "",
             "| grid point | cost (all) | " + " | ".join(f"{c} incl / total" for c in corpora) + " |",
             "|---|---|" + "---|" * len(corpora)]
    for i in range(len(res["points"])):
        t = res["table"][i]
        lines.append(f"| {point(i)} | {t['cost']:.3f} | " +
                     " | ".join(f"{t[f'{c}_incl']:.2f} / {t[f'{c}_total']:.2f}" for c in corpora) + " |")
    lines += ["", "Each group held out (scored with the point chosen on the other groups):", "",
              "| group | recordings | chosen | held-out cost | baseline cost | held-out incl / total |",
              "|---|---|---|---|---|---|"]
    for f in res["folds"]:
        lines.append(f"| {f['held_out']} | {', '.join(map(str, f['recordings']))} | {point(f['chosen'])} | "
                     f"{f['held_out_cost']:.3f} | {f['baseline_cost']:.3f} | "
                     f"{f['held_out_incl']:.2f} / {f['held_out_total']:.2f} |")
    lines += ["", "| corpus | groups | held-out mean / median cost | baseline mean / median | median difference | "
              "groups won / lost | wins |", "|---|---|---|---|---|---|---|"]
    for c, d in res["decision"]["corpora"].items():
        lines.append(f"| {c} | {d['groups']} | {d['held_mean']:.3f} / {d['held_median']:.3f} | "
                     f"{d['base_mean']:.3f} / {d['base_median']:.3f} | {d['median_diff']:+.3f} | "
                     f"{d['wins']} / {d['losses']} | {'yes' if d['win'] else 'no'} |")
    verdict = ("the default changes to the suggested point" if res["decision"]["change"] else
               "the default stays (the held-out choices do not win on every corpus and its median group)")
    lines += ["", f"Suggested point (chosen by {res['votes']} of {len(res['folds'])} folds): " +
              ", ".join(f"`{k} = {v}`" for k, v in res["chosen"].items()) + f". Decision: {verdict}.", ""]
    return "\n".join(lines)


@guarded(prog="tune_corpora")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.tune_corpora")
    ap.add_argument("--ese650", help="ESE650 data root (datasets with Vicon, leave-one-out calibration)")
    ap.add_argument("--broad", help="folder of BROAD trials")
    ap.add_argument("--si", help="folder of SI recordings with truth files (NN_name.csv, NN_name.truth.csv)")
    ap.add_argument("--estimator", required=True)
    ap.add_argument("--grid", action="append", default=[], required=True)
    ap.add_argument("--fixed", action="append", default=[], help="NAME=VALUE held fixed")
    ap.add_argument("--baseline", action="append", default=[],
                    help="NAME=VALUE: the point to beat (default: the estimator's current defaults)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--executor", default="",
                    help="dask://HOST:PORT: run the recordings on that dask.distributed cluster (default: local pool)")
    ap.add_argument("--out", help="markdown report path (a .json beside it)")
    a = ap.parse_args(argv)
    grid = parse_grid(a.grid)
    fixed = {k: v[0] for k, v in parse_grid(a.fixed).items()}
    res = tune(a.ese650, a.broad, a.estimator, grid, fixed, a.jobs, executor_spec=a.executor, si=a.si,
               baseline={k: v[0] for k, v in parse_grid(a.baseline).items()})
    md = report_md(res, "python -m orientrack.benchmarks.studies.tune_corpora " +
                   " ".join(argv if argv is not None else sys.argv[1:]))
    write_report(md, res, a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
