"""What a sensor's full scale costs: recordings clipped at a full scale, read as they are and repaired.

    python -m orientrack.benchmarks.studies.clipping [--data-root ../shared/data/broad --datasets 15,18,25,28,30]
        [--acc-full-scale-g 2,4] [--gyr-full-scale-dps 500] [--estimators gyro,ukf,smoother]

Each recording is scored as recorded, then with every accelerometer channel clipped at +/- each full scale (in g)
and with every gyro channel clipped at +/- each gyro full scale (deg/s). "as read" gives the estimators the clipped
samples as they are (calibration.pipeline.repair_si without its clipping step); "repaired" goes through repair_si
(a clipped specific force reconstructed and weighted as saturated; a clipped rate kept, noted and flagged, which
the smoother weights less); for the gyro,
"no rate" marks its clipped samples as without rate instead, the alternative repair_si does not take; with --live,
"live" streams the clipped recording through ``track --live``'s loop (benchmarks.live: the clipped specific force
flagged from the sample at which its level is known, not reconstructed; batch estimators n/a). Without
--data-root: the simulated fast translation of tests/test_faults.py (sim.violent_si, 15 m/s^2 RMS). Cells:
inclination / total RMSE, deg (a BROAD trial over its movement samples with truth, as bench scores it).
"""
from __future__ import annotations

import dataclasses
import sys

import numpy as np

from orientrack import estimators
from orientrack.benchmarks.evaluate import evaluate
from orientrack.benchmarks.metrics import score
from orientrack.estimators import parse_entry, split_entries
from orientrack.calibration import pipeline
from orientrack.benchmarks import sim
from orientrack.data.cli import Parser, guarded
from orientrack.data.model import G, InputError

DEFAULT_ESTIMATORS = "gyro,ukf,ukf_bias,smoother,smoother_fixed_lag,vqf_offline"


def recordings(data_root, datasets: list[int]):
    """(label, ImuSeq as recorded, truth Track, score mask or None, skip_s) for each recording to clip."""
    if data_root is None:
        imu, truth = sim.violent_si(lin_acc_m_s2=15.0, acc_decimals=3)
        return [("simulated fast translation", imu, truth, None, 2.0)]
    from orientrack.data.mat import read_broad
    from orientrack.data.roots import open_root
    root = open_root(data_root)
    if getattr(root, "kind", "") != "broad":
        raise InputError(f"{data_root}: --data-root must be a BROAD folder (its trials' optical truth scores them)")
    out = []
    for n in datasets:
        rec = read_broad(root.trial_path(n))
        out.append((f"BROAD {n}", rec.imu, rec.truth, rec.score_mask, 0.0))
    return out


def variants(imu, acc_g: list[float], gyr_dps: list[float], live: bool = False):
    """(full scale label, fraction of samples clipped, {variant: (ImuSeq before repair_si, clipping step on?, streamed
    live?)})."""
    yield "none", 0.0, {"as recorded": (imu, True, False)}
    for fs in acc_g:
        lim = fs * G
        clipped = dataclasses.replace(imu, acc_m_s2=np.clip(imu.acc_m_s2, -lim, lim))
        frac = float((np.abs(imu.acc_m_s2) >= lim).any(axis=1).mean())
        cases = {"as read": (clipped, False, False), "repaired": (clipped, True, False)}
        if live:
            cases["live"] = (clipped, False, True)
        yield f"acc +/-{fs:g} g", frac, cases
    for fs in gyr_dps:
        lim = np.radians(fs)
        over = np.abs(imu.gyr_rad_s) >= lim
        clipped = dataclasses.replace(imu, gyr_rad_s=np.clip(imu.gyr_rad_s, -lim, lim))
        no_rate = dataclasses.replace(clipped, gyr_valid=~over.any(axis=1) & imu.gyr_valid_or_all())
        yield (f"gyro +/-{fs:g} deg/s", float(over.any(axis=1).mean()),
               {"repaired (as read)": (clipped, True, False), "no rate": (no_rate, True, False)})


def streamed(name: str, values: dict, imu):
    """The track ``track --live`` writes for imu (its SI CSV rows streamed through the estimator), or None for a
    batch estimator."""
    from orientrack.benchmarks import live
    from orientrack.data.imu_csv import imu_csv_text
    from orientrack.data.model import Track
    est = estimators.make(name, values)
    if not est.streaming:
        return None
    rows = []
    live.stream(est, imu_csv_text(imu).splitlines(), rows.append)
    a = np.loadtxt(rows[1:], delimiter=",")
    return Track(t_s=a[:, 0], quat_wxyz=a[:, 1:], name=name)


def _numbers(text: str, flag: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"{flag} must be numbers separated by commas, got {text!r}") from None
    if not all(np.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"{flag}: full scales must be positive, got {text!r}")
    return vals


@guarded(prog="clipping")
def main(argv=None) -> int:
    ap = Parser(prog="python -m orientrack.benchmarks.studies.clipping")
    ap.add_argument("--data-root", help="a BROAD folder (default: the simulated recording)")
    ap.add_argument("--datasets", default="15,18,25,28,30", help="BROAD trial numbers")
    ap.add_argument("--acc-full-scale-g", default="2,4")
    ap.add_argument("--gyr-full-scale-dps", default="", help="gyro full scales to clip at, deg/s (none by default)")
    ap.add_argument("--live", action="store_true", help="also stream each clipped recording as track --live does")
    ap.add_argument("--estimators", default=DEFAULT_ESTIMATORS,
                    help="names, each optionally with settings: 'smoother[saturated_acc_m_s2=1]'")
    a = ap.parse_args(argv)
    acc_g = _numbers(a.acc_full_scale_g, "--acc-full-scale-g")
    gyr_dps = _numbers(a.gyr_full_scale_dps, "--gyr-full-scale-dps")
    try:
        datasets = [int(v) for v in a.datasets.split(",")]
    except ValueError:
        raise InputError(f"--datasets must be trial numbers separated by commas, got {a.datasets!r}") from None
    ests = split_entries(a.estimators)
    parsed = [parse_entry(e) for e in ests]
    recs = recordings(a.data_root, datasets)
    args = " ".join(argv if argv is not None else sys.argv[1:])
    print(f"Command: `python -m orientrack.benchmarks.studies.clipping{' ' + args if args else ''}`\n")
    print("| recording | full scale | samples clipped | input | " + " | ".join(ests) + " |")
    print("|---|---|---|---|" + "---|" * len(ests))
    for label, imu, truth, mask, skip_s in recs:
        for fs, frac, cases in variants(imu, acc_g, gyr_dps, a.live):
            for case, (x, clipping, is_live) in cases.items():
                rep = None if is_live else pipeline.repair_si(x, clipping=clipping)
                cells = []
                for name, values in parsed:
                    if is_live:
                        track = streamed(name, values, x)
                        if track is None:
                            cells.append("n/a")
                            continue
                        s = score(track, truth, skip_s=skip_s, sample_mask=mask)[0]
                    else:
                        s = evaluate(name, rep, truth, params=estimators.make_params(name, values), skip_s=skip_s,
                                     score_mask=mask, warm=False).scores
                    cells.append(f"{s.inclination_rmse_deg:.2f} / {s.total_rmse_deg:.2f}")
                print(f"| {label} | {fs} | {frac:.1%} | {case} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
