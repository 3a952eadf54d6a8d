"""How much of a recording's gyro fit its past already knows: a diagnostic behind docs/results.md.

For each BROAD trial and each end time in ``--ends`` (s from the recording's start; ``all``: the whole recording),
the gyro matrix is fitted (``calibrate gyro``'s fit, no truth) on the samples before that end only, and the whole
recording, corrected by that one fit from its first sample, is scored with ``--estimator`` against the truth (the
bench's BROAD scoring). A fit that only the later motion can make shows as a score that falls as the end moves past
that motion; the causal correction (``--calibration causal``) can only ever have the fits of the past. Printed per
trial: the fit's entries S - I (%, xx yy zz xy xz yz) and the score, inclination / heading / total deg; the
recording as recorded first.

    python -m orientrack.benchmarks.causal_horizon --data-root ../shared/data/broad --datasets 30 \\
        --ends 99.07,112,130,all [--estimator ukf]
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from orientrack import estimators
from orientrack.calibration import si_gyro
from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from orientrack.data.io import open_root
from orientrack.data.model import InputError
from .evaluate import evaluate, load_broad


def horizon_rows(root, n: int, ends: list, estimator: str = "ukf") -> list[dict]:
    """Trial n's rows: end ("recorded" for the gyro as recorded, "all" or seconds from the start), the fit's
    correction entries (%), and the scores (deg) of the whole recording corrected by it."""
    ds = load_broad(root, n)
    imu = ds.imu
    params = estimators.make_params(estimator)
    rows = []
    for end in ["recorded", *ends]:
        if end == "recorded":
            m = np.eye(3)
        else:
            past = imu if end == "all" else imu.select(imu.t_s < imu.t_s[0] + float(end))
            if len(past) < 2:
                raise InputError(f"trial {n}: no samples before {end} s")
            m = np.asarray(si_gyro.fit_past(past), dtype=float)
        cal = si_gyro.SiGyroCalibration(gyr_matrix=tuple(map(tuple, m)))
        r = evaluate(estimator, cal.apply(imu), ds.gt, params=params, warm=False, dataset=n,
                     score_mask=ds.score_mask)
        sc = r.scores
        rows.append({"end": end, "correction_pct": si_gyro.correction_pct(m),
                     "incl": sc.inclination_rmse_deg, "head": sc.heading_rmse_deg, "total": sc.total_rmse_deg})
    return rows


def _ends(text: str) -> list:
    out = []
    for part in text.split(","):
        part = part.strip()
        if part == "all":
            out.append("all")
            continue
        try:
            v = float(part)
        except ValueError:
            raise InputError(f"--ends {text}: each must be seconds > 0 or 'all', got {part!r}") from None
        if not v > 0:
            raise InputError(f"--ends {text}: each must be seconds > 0 or 'all', got {part!r}")
        out.append(v)
    return out


@guarded(prog="causal_horizon")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.causal_horizon",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-root", required=True, help="a folder of BROAD trials")
    ap.add_argument("--datasets", default="all", help="e.g. 28-30 (default: all)")
    ap.add_argument("--ends", required=True, help="end times of the fitted past, s from the start, or 'all'")
    ap.add_argument("--estimator", default="ukf")
    a = ap.parse_args(argv)
    root = open_root(a.data_root)
    if getattr(root, "kind", "") != "broad":
        raise InputError(f"{a.data_root}: causal_horizon scores BROAD trials (an SI recording with truth)")
    estimators.make_params(a.estimator)
    ends = _ends(a.ends)
    names = ["xx", "yy", "zz", "xy", "xz", "yz"]
    for n in parse_datasets(a.datasets) or root.datasets():
        print(f"trial {n} ({root.name(n)}), {a.estimator}: fit on the samples before END, applied from the start")
        print(f"  {'END':>9}  " + " ".join(f"{x:>6}" for x in names) + "   incl / head / total deg")
        for r in horizon_rows(root, n, ends, a.estimator):
            end = r["end"] if isinstance(r["end"], str) else f"{r['end']:g} s"
            cells = " ".join(f"{v:+6.3f}" for v in r["correction_pct"])
            print(f"  {end:>9}  {cells}   {r['incl']:.2f} / {r['head']:.2f} / {r['total']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
