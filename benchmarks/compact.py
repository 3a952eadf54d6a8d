"""Compact markdown table of a bench run: ``python -m orientrack.benchmarks.compact results/RUN [--metric incl,total]
[--datasets 1-26]``.

One column per estimator, cells "inclination / heading / total" RMSE in degrees, rows datasets with ground
truth (with ``--datasets``: those of them in the selection) plus their mean; read from the run's
summary.json (nothing is recomputed).
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from orientrack.data.model import InputError

KEYS = {"incl": "inclination_rmse_deg", "head": "heading_rmse_deg", "total": "total_rmse_deg"}


def compact(run_dir, metrics=("incl", "head", "total"), datasets: list[int] | None = None) -> str:
    """The table as markdown; datasets: the rows to keep (None: every dataset with truth)."""
    bad = [m for m in metrics if m not in KEYS]
    if bad or not metrics:
        raise InputError(f"--metric {','.join(metrics)}: each must be one of {', '.join(KEYS)}")
    f = Path(run_dir) / "summary.json"
    try:
        s = json.loads(f.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{f}: not a bench run's summary ({getattr(e, 'strerror', None) or e})") from None
    ests = s["estimators"]
    rows = [r for r in s["rows"] if r["has_gt"]]
    if datasets is not None:
        have = [r["dataset"] for r in rows]
        rows = [r for r in rows if r["dataset"] in datasets]
        if not rows:
            raise InputError(f"--datasets: none of {', '.join(map(str, datasets))} is scored in {f} (it has "
                             f"{', '.join(map(str, have)) or 'none'})")
    if not rows:
        raise InputError(f"{f}: no dataset with truth to tabulate")
    out = ["| dataset | " + " | ".join(ests) + " |", "|---|" + "---|" * len(ests)]
    acc = {e: {m: [] for m in metrics} for e in ests}
    for r in rows:
        cells = []
        for e in ests:
            sc = r["results"][e]["scores"]
            for m in metrics:
                acc[e][m].append(sc[KEYS[m]])
            cells.append(" / ".join(f"{sc[KEYS[m]]:.2f}" for m in metrics))
        out.append(f"| {r['dataset']} | " + " | ".join(cells) + " |")
    out.append("| **mean** | " + " | ".join("**" + " / ".join(f"{np.mean(acc[e][m]):.2f}" for m in metrics) + "**"
                                           for e in ests) + " |")
    kss = [np.mean([r["results"][e]["samples_per_s"] for r in rows]) / 1e3 for e in ests]
    out.append("| kS/s | " + " | ".join(f"{k:,.0f}" for k in kss) + " |")
    return "\n".join(out)


@guarded(prog="compact")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.compact")
    ap.add_argument("run_dir")
    ap.add_argument("--metric", default="incl,head,total")
    ap.add_argument("--datasets", default=None, help="only these rows, e.g. 1-26 or 1,4,8 (default: all with truth)")
    a = ap.parse_args(argv)
    print(compact(a.run_dir, tuple(a.metric.split(",")), parse_datasets(a.datasets, "--datasets")))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
