"""How far in time is each estimate from the truth it is scored against? A diagnostic behind docs/results.md.

For each run of a bench result folder (``runs/N-EST/track.tum`` and ``truth.tum``, the truth at the scored stamps),
the inclination and total RMSE (deg, the heading offset fitted as in scoring) with each estimate paired with the
truth ``--shifts`` samples away: the estimate slerped to t + shift * dt (dt the run's median step) against the truth
at t. A minimum at shift > 0 means the estimate lags the truth it is scored against. Shift 0 gives the bench's
scores. A minimum away from 0 that every estimator shares is the recording's timing between the IMU and the truth,
not an estimator's; nothing here changes how a run is scored.

A second table splits each inclination RMSE into its slow part (the world-horizontal error rotation averaged over
``--slow-s`` seconds about each stamp) and its fast part (the rest), mean over datasets: an error that every
estimator shares in its fast part is the truth's (its timing, its marker noise), not what fusion can remove.

    python -m orientrack.benchmarks.studies.truth_lag results/RUN [--estimators smoother,vqf_offline] [--shifts -1,0,0.5,1]
        [--slow-s 2]
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from orientrack.data import quat
from orientrack.data.cli import guarded
from orientrack.data.imu_csv import read_track
from orientrack.data.model import InputError, Track
from ..metrics import errors, rms_deg


def _paired_errors(track: Track, truth: Track, shift: float) -> tuple[np.ndarray, np.ndarray, dict]:
    """Truth stamps (s) and the errors (rad, metrics.errors) of the track slerped to each plus shift steps."""
    dt = float(np.median(np.diff(track.t_s)))
    t = truth.t_s + shift * dt
    ok = (t >= track.t_s[0]) & (t <= track.t_s[-1])
    if not ok.any():
        raise InputError(f"{track.name or 'track'}: no truth stamp within the track at shift {shift:g}")
    q_est = quat.slerp(track.t_s, track.quat_wxyz, t[ok])
    return truth.t_s[ok], quat.mul(q_est, quat.conj(truth.quat_wxyz[ok])), errors(q_est, truth.quat_wxyz[ok])


def shifted_scores(track: Track, truth: Track, shifts: list[float]) -> list[tuple[float, float]]:
    """(inclination, total) RMSE in deg for each shift (in the track's median steps) of the estimate against the
    truth: the track slerped to each truth stamp plus the shift, truth stamps whose shifted time leaves the track
    left out."""
    return [_scores(_paired_errors(track, truth, s)[2]) for s in shifts]


def _scores(e: dict) -> tuple[float, float]:
    """(inclination, total) RMSE in deg of metrics.errors' output."""
    return rms_deg(e["inclination"]), rms_deg(e["total"])


def inclination_bands(track: Track, truth: Track, shift: float, slow_s: float) -> tuple[float, float]:
    """(slow, fast) RMS in deg of the inclination error at one shift: the world-frame error rotation's x and y
    components (heading offset removed) averaged over the truth stamps within slow_s / 2 of each stamp, and what is
    left of them. For small errors slow^2 + fast^2 is about the inclination RMSE's square."""
    return _bands(*_paired_errors(track, truth, shift), slow_s)


def _bands(t: np.ndarray, e_w: np.ndarray, e: dict, slow_s: float) -> tuple[float, float]:
    """inclination_bands of one pairing (_paired_errors' output)."""
    xy = quat.log(quat.mul(quat.yaw_quat(-e["heading_offset"]), e_w))[:, :2]
    lo = np.searchsorted(t, t - slow_s / 2, side="left")
    hi = np.searchsorted(t, t + slow_s / 2, side="right")
    c = np.vstack([np.zeros((1, 2)), np.cumsum(xy, axis=0)])
    slow = (c[hi] - c[lo]) / (hi - lo)[:, None]
    return rms_deg(np.linalg.norm(slow, axis=1)), rms_deg(np.linalg.norm(xy - slow, axis=1))


def _runs(run: Path, names: list[str] | None) -> dict[str, dict[int, Path]]:
    """{estimator: {dataset: its run folder}} of a bench result folder."""
    found: dict[str, dict[int, Path]] = {}
    for d in sorted((run / "runs").glob("*-*"), key=lambda d: (d.name.partition("-")[2], d.name.zfill(40))):
        n, _, est = d.name.partition("-")
        if n.isdigit() and (d / "track.tum").is_file() and (d / "truth.tum").is_file():
            found.setdefault(est, {})[int(n)] = d
    if not found:
        raise InputError(f"{run}: no runs/N-EST folders with track.tum and truth.tum (a bench result folder?)")
    if names:
        missing = [e for e in names if e not in found]
        if missing:
            raise InputError(f"--estimators: {missing} not in {run} (it has {', '.join(sorted(found))})")
        found = {e: found[e] for e in names}
    return found


@guarded(prog="truth_lag")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.truth_lag", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run", help="a bench result folder")
    ap.add_argument("--estimators", default=None, help="comma-separated (default: every one in the folder)")
    ap.add_argument("--shifts", default="-1,-0.5,0,0.25,0.5,0.75,1", help="samples, comma-separated")
    ap.add_argument("--slow-s", type=float, default=2.0, help="the slow part's averaging window, s (default 2)")
    a = ap.parse_args(argv)
    if not (np.isfinite(a.slow_s) and a.slow_s > 0):
        raise InputError(f"--slow-s must be a positive number of seconds, got {a.slow_s!r}")
    try:
        shifts = [float(v) for v in a.shifts.split(",")]
    except ValueError:
        raise InputError(f"--shifts must be numbers separated by commas, got {a.shifts!r}") from None
    if not shifts or not all(np.isfinite(shifts)):
        raise InputError(f"--shifts must be finite numbers, got {a.shifts!r}")
    runs = _runs(Path(a.run), a.estimators.split(",") if a.estimators else None)
    print("Inclination / total RMSE (deg) with each estimate paired with the truth SHIFT samples earlier (shift > 0: "
          "the estimate lags)\n")
    print("| estimator | " + " | ".join(f"shift {s:+g}" for s in shifts) + " | best shift per dataset |")
    print("|---|" + "---|" * (len(shifts) + 1))
    bands = {}
    for est, ds in runs.items():
        table, bands[est] = [], []  # (datasets, shifts, 2) each
        for d in ds.values():
            tr, gt = read_track(d / "track.tum"), read_track(d / "truth.tum")
            paired = [_paired_errors(tr, gt, s) for s in shifts]
            table.append([_scores(p[2]) for p in paired])
            bands[est].append([_bands(*p, a.slow_s) for p in paired])
        table = np.array(table)
        best = ", ".join(f"{n}: {shifts[int(np.argmin(row[:, 0]))]:+g}" for n, row in zip(ds, table))
        print(f"| {est} | " + " | ".join(f"{i:.2f} / {t:.2f}" for i, t in table.mean(axis=0)) + f" | {best} |")
    print(f"\nInclination RMSE split into slow (averaged over {a.slow_s:g} s) / fast parts (deg), mean over datasets\n")
    print("| estimator | " + " | ".join(f"shift {s:+g}" for s in shifts) + " |")
    print("|---|" + "---|" * len(shifts))
    for est, rows in bands.items():
        print(f"| {est} | " + " | ".join(f"{lo:.2f} / {hi:.2f}" for lo, hi in np.mean(rows, axis=0)) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
