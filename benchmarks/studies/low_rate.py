"""The estimators at lower sample rates: each BROAD trial block-averaged to 1/F of its rate (F consecutive samples'
mean rate and specific force, stamped at the last one: what an averaging IMU at that rate reads), scored as
`bench` scores BROAD, with our estimators also integrating each sample by zero-order hold alone (``coning`` off,
the "zoh" rows) against their coning-corrected integration (estimators.base.coning_corrected). With --ese650, also
ESE650 1-9 at their own rate, calibrated and scored as `bench --calibration loo`.

Cost: total RMSE over vqf_offline's on the same recording at the same rate, mean per group (tune_corpora.fold_group:
a kind of motion in BROAD, each ESE650 dataset), then mean and median over the groups.

    python -m orientrack.benchmarks.studies.low_rate --broad ../shared/data/broad --ese650 ../shared/data/ese650 \
        --factors 1,3,7 --jobs 2
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from orientrack import estimators
from orientrack.data.cli import guarded
from orientrack.data.io import write_text
from orientrack.data.mat import read_broad
from orientrack.data.model import ImuSeq, InputError
from orientrack.data.roots import open_root
from ..executor import executor
from ..metrics import score
from .tune_corpora import REFERENCE, fold_group

DEFAULT_ESTIMATORS = f"gyro,ukf,ukf_bias,smoother,smoother_fixed_lag,vqf,{REFERENCE}"


def _variants(name: str) -> tuple:
    """The coning settings to run name with: both for ours (``coning`` set on the class), as read for a peer."""
    return (True, False) if estimators.estimator_class(name).coning else (True,)


def block_mean(imu: ImuSeq, mask: np.ndarray, factor: int) -> tuple[ImuSeq, np.ndarray]:
    """imu at 1/factor of its rate: each block of ``factor`` samples' mean rate and specific force at the block's
    last stamp (end-timed: the block covers the interval that ends there); the mask where the whole block is in it.
    A trailing partial block is dropped."""
    n = len(imu) // factor * factor
    if n < 2 * factor:
        raise InputError(f"{imu.name or 'imu'}: {len(imu)} samples, too few to average by {factor}")

    def blocks(x):
        return x[:n].reshape(n // factor, factor, *x.shape[1:])
    return (ImuSeq(t_s=blocks(imu.t_s)[:, -1], gyr_rad_s=blocks(imu.gyr_rad_s).mean(axis=1),
                   acc_m_s2=blocks(imu.acc_m_s2).mean(axis=1), name=imu.name, sample_timing="end"),
            blocks(mask).all(axis=1))


def _rows(imu: ImuSeq, truth, names: list[str], **match_kw) -> dict:
    """{row: (incl, total)} of every estimator on imu; rows are estimator names and "NAME zoh"."""
    out = {}
    for name in names:
        for coning in _variants(name):
            est = estimators.make(name)
            if not coning:
                est.coning = False
            sc = score(est.run(imu), truth, **match_kw)[0]
            out[name if coning else f"{name} zoh"] = (sc.inclination_rmse_deg, sc.total_rmse_deg)
    return out


def _trial(path: str, factor: int, names: list[str]) -> dict:
    """_rows of one BROAD trial averaged by factor, scored as evaluate() scores a BROAD trial."""
    from orientrack.calibration import pipeline
    rec = read_broad(path)
    imu, mask = block_mean(rec.imu, rec.score_mask, factor)
    return _rows(pipeline.repair_si(imu), rec.truth, names, skip_s=2.0, sample_mask=mask)


def _ese650(root_path: str, n: int, names: list[str], calib_args: dict) -> dict:
    """_rows of ESE650 dataset n with its leave-one-out calibration and clock offset, as `bench` scores it."""
    from orientrack.calibration import select
    from ..evaluate import load_dataset
    root = open_root(root_path)
    calib_for, clock_for = select.provider_from_args("loo", root, **calib_args)
    ds = load_dataset(root, n, calib_for)
    return _rows(ds.imu, ds.gt, names, skip_s=2.0, clock_offset_s=clock_for(n, ds))


def group_costs(per: dict, groups: dict, row: str) -> np.ndarray:
    """The mean over each group's recordings of row's total over REFERENCE's, per group (sorted by group)."""
    by: dict[str, list] = {}
    for n, res in per.items():
        by.setdefault(groups[n], []).append(res[row][1] / res[REFERENCE][1])
    return np.array([np.mean(by[g]) for g in sorted(by)])


def report(per_factor: dict, names: list[str], command: str) -> str:
    """The report of per_factor = {column label: ({recording: _rows}, {recording: group})}."""
    rows = [r for n in names for r in ((n, f"{n} zoh") if len(_variants(n)) == 2 else (n,))]
    lines = ["# Sample rate and the coning term: BROAD block-averaged, ESE650", "", f"Command: `{command}`", "",
             "Cells: mean inclination / total RMSE (deg) over the trials, then the group cost (total over "
             f"{REFERENCE}'s per recording, mean per kind of motion) as mean / median over the groups. "
             "\"zoh\": the same estimator integrating each sample by zero-order hold alone.", "",
             "| estimator | " + " | ".join(f"{label}: incl / total | cost mean / median" for label in per_factor) + " |",
             "|---|" + "---|---|" * len(per_factor)]
    for row in rows:
        cells = []
        for f, (per, groups) in per_factor.items():
            v = np.array([per[n][row] for n in per])
            c = group_costs(per, groups, row)
            cells += [f"{v[:, 0].mean():.2f} / {v[:, 1].mean():.2f}", f"{c.mean():.3f} / {np.median(c):.3f}"]
        lines.append(f"| {row} | " + " | ".join(cells) + " |")
    lines += ["", "Per trial, total RMSE (deg):", ""]
    for label, (per, _) in per_factor.items():
        ns = sorted(per)
        lines += [f"{label}:", "", "| estimator | " + " | ".join(map(str, ns)) + " |",
                  "|---|" + "---|" * len(ns)]
        lines += [f"| {row} | " + " | ".join(f"{per[n][row][1]:.2f}" for n in ns) + " |" for row in rows]
        lines.append("")
    return "\n".join(lines)


@guarded(prog="low_rate")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.low_rate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--broad", required=True, help="folder of BROAD trials")
    ap.add_argument("--ese650", help="ESE650 data root: also its datasets with Vicon at their own rate (loo)")
    ap.add_argument("--factors", default="1,3,7", help="averaging factors, comma-separated (1: the trials as read)")
    ap.add_argument("--estimators", default=DEFAULT_ESTIMATORS)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", help="markdown report path")
    a = ap.parse_args(argv)
    try:
        factors = [int(x) for x in a.factors.split(",")]
    except ValueError:
        factors = []
    if not factors or min(factors) < 1:
        raise InputError(f"--factors: positive integers separated by commas, got {a.factors!r}")
    names = [s.strip() for s in a.estimators.split(",") if s.strip()]
    for name in names:
        estimators.estimator_class(name)
    if REFERENCE not in names:
        names.append(REFERENCE)
    root = open_root(a.broad)
    if root.kind != "broad":
        raise InputError(f"{a.broad}: not a folder of BROAD trials")
    ns = root.datasets()
    groups = {n: fold_group("broad", n, root.name(n)) for n in ns}
    rate_hz = float(read_broad(root.trial_path(ns[0])).imu.rate_hz)
    per_factor = {}
    with executor("", a.jobs) as ex:
        if a.ese650:
            from orientrack.calibration import select
            er = open_root(a.ese650)
            if er.kind != "ese650":
                raise InputError(f"{a.ese650}: not an ESE650 data root")
            en = [n for n in er.datasets() if er.has_vicon(n)]
            args = select.provider_args("loo", er, en)
            futs = {n: ex.submit(_ese650, a.ese650, n, names, args) for n in en}
            res = {n: futs[n].result() for n in en}
            per_factor["ESE650"] = (res, {n: fold_group("ese650", n) for n in en})
        for f in factors:
            futs = {n: ex.submit(_trial, str(root.trial_path(n)), f, names) for n in ns}
            per_factor[f"BROAD {rate_hz / f:.1f} Hz"] = ({n: futs[n].result() for n in ns}, groups)
    md = report(per_factor, names, "python -m orientrack.benchmarks.studies.low_rate " +
                " ".join(argv if argv is not None else sys.argv[1:]))
    print(md)
    if a.out:
        write_text(a.out, md + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
