"""What can an estimate without latency do where the gyro carries no rate? A diagnostic behind docs/results.md
(the fixed-lag smoother's two outputs against the batch smoother).

For each dataset with frozen-gyro spells (leave-one-out calibration and clock offset, as `bench --calibration
loo`), the inclination RMS (deg) inside the spells and in the second after each, for the batch smoother (also with
its keyframes every key_dt_s there too: unknown_rate_key_dt_s none), the fixed-lag smoother's filtered output
(output="filtered") and its lagged output (output="lagged", --delay), and the UKF. "acc only" is the tilt of the
trailing mean of the specific-force direction over w seconds, scored the same way, with the w in --windows that does
best on that spell (chosen against the truth: a bound for an estimate that has only the accelerometer there, not a
method). Also: which share of each output's inclination mean square over the whole scored recording falls inside the
spells and the second after, and each output's heading step across each spell (the yaw turned while the gyro read
nothing, which no 6-axis estimate observes).

    python -m orientrack.benchmarks.studies.spells --data-root ../shared/data/ese650 --datasets 1-9
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from orientrack.data import quat
from orientrack.data.roots import DataRoot
from orientrack.data.model import InputError, Track, intervals
from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from ..evaluate import evaluate, load_dataset
from ..metrics import score

AFTER_S = 1.0


def acc_only_tilt(t_s: np.ndarray, acc_m_s2: np.ndarray, window_s: float) -> np.ndarray:
    """quat_wxyz (zero yaw) whose world z is the direction of the mean specific force over the trailing
    window_s (samples with t in (t_k - window_s, t_k])."""
    c = np.vstack([np.zeros(3), np.cumsum(acc_m_s2, axis=0)])
    lo = np.searchsorted(t_s, t_s - window_s, side="right")
    mean = (c[1:] - c[lo]) / (np.arange(1, len(t_s) + 1) - lo)[:, None]
    return quat.tilt_from_acc(mean / np.linalg.norm(mean, axis=1, keepdims=True))


def heading_step(t_s: np.ndarray, heading_rad: np.ndarray, lo: float, hi: float) -> float:
    """The mean heading error (deg) in the AFTER_S after the span lo..hi minus that in the AFTER_S before it (the
    0.1 s next to the span left out); NaN where either side has no scored sample."""
    h = np.degrees(np.unwrap(heading_rad))
    before = (t_s > lo - AFTER_S) & (t_s < lo - 0.1)
    after = (t_s > hi + 0.1) & (t_s < hi + AFTER_S)
    if not before.any() or not after.any():
        return float("nan")
    return float(h[after].mean() - h[before].mean())


def _ms(x: np.ndarray, m: np.ndarray) -> float:
    return float(np.mean(np.square(x[m]))) if m.any() else float("nan")


@guarded(prog="spells")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.spells", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--datasets", default="1-9")
    ap.add_argument("--delay", type=float, default=0.1, help="delay_s of the lagged fixed-lag output, s")
    ap.add_argument("--windows", default="0.02,0.05,0.1,0.2,0.4", help="acc-only averaging windows, s")
    a = ap.parse_args(argv)
    from orientrack.calibration import select
    try:
        windows = [float(w) for w in a.windows.split(",")]
    except ValueError:
        windows = []
    if not windows or min(windows) <= 0:
        raise InputError(f"--windows: positive seconds separated by commas, got {a.windows!r}")
    root = DataRoot(a.data_root)
    ns = parse_datasets(a.datasets, "--datasets") or [n for n in range(1, 10) if root.has_vicon(n)]
    calib_for, clock_for = select.provider("loo", root, ns)
    runs = [("smoother", {}), ("smoother", {"unknown_rate_key_dt_s": None}),
            ("smoother_fixed_lag", {"output": "filtered"}),
            ("smoother_fixed_lag", {"output": "lagged", "delay_s": a.delay}), ("ukf", {})]
    labels = ["smoother", "smoother, regular keyframes", "fixed lag, no latency", f"fixed lag, lagged {a.delay:g} s",
              "ukf"]
    print(f"Inclination RMS in the spells / in the {AFTER_S:g} s after (deg), and the share of the whole "
          "recording's inclination mean square in those spans")
    print("| dataset | spells (start s, length s) | " + " | ".join(labels) + " | acc only (best w) |")
    print("|---|---|" + "---|" * (len(labels) + 1))
    from orientrack import estimators
    sums = np.zeros((len(runs) + 1, 2))
    count = 0
    steps = []  # per dataset with spells: (dataset, the heading step across each spell per run, deg)
    for n in ns:
        if not root.has_vicon(n):
            raise InputError(f"dataset {n}: no Vicon file, nothing to score against")
        ds = load_dataset(root, n, calib_for)
        spells = intervals(~ds.imu.gyr_valid_or_all(), ds.imu.t_s)
        if not spells:
            print(f"| {n} | none | " + " | ".join("-" for _ in range(len(labels) + 1)) + " |")
            continue
        off = clock_for(n, ds)
        cells, step = [], []
        for k, (name, extra) in enumerate(runs):
            r = evaluate(name, ds.imu, ds.gt, estimators.make_params(name, extra), clock_offset_s=off, warm=False)
            t, inc = r.errors["t_s"], r.errors["inclination"]
            step.append([heading_step(t, r.errors["heading"], lo, hi) for lo, hi in spells])
            inside = np.zeros(len(t), bool)
            after = np.zeros(len(t), bool)
            for lo, hi in spells:
                inside |= (t >= lo) & (t <= hi)
                after |= (t > hi) & (t <= hi + AFTER_S)
            share = (np.sum(inc[inside] ** 2) + np.sum(inc[after & ~inside] ** 2)) / np.sum(inc ** 2)
            rin, raft = np.degrees(np.sqrt(_ms(inc, inside))), np.degrees(np.sqrt(_ms(inc, after & ~inside)))
            sums[k] += (rin, raft)
            cells.append(f"{rin:.2f} / {raft:.2f} ({share * 100:.0f} %)")
        best = None
        for w in windows:
            tr = Track(t_s=ds.imu.t_s, quat_wxyz=acc_only_tilt(ds.imu.t_s, ds.imu.acc_m_s2, w), name="acc only")
            s, e = score(tr, ds.gt, clock_offset_s=off)
            tin = np.zeros(len(e["t_s"]), bool)
            for lo, hi in spells:
                tin |= (e["t_s"] >= lo) & (e["t_s"] <= hi)
            rin = np.degrees(np.sqrt(_ms(e["inclination"], tin)))
            if best is None or rin < best[0]:
                best = (rin, w)
        sums[-1, 0] += best[0]
        count += 1
        steps.append((n, step))
        t0 = ds.imu.t_s[0]
        where = ", ".join(f"{lo - t0:.1f}, {hi - lo:.2f}" for lo, hi in spells)
        print(f"| {n} | {where} | " + " | ".join(cells) + f" | {best[0]:.2f} (w {best[1]:g}) |")
    if count:
        m = sums / count
        print(f"| mean over {count} | | " + " | ".join(f"{x:.2f} / {y:.2f}" for x, y in m[:-1])
              + f" | {m[-1, 0]:.2f} |")
        print(f"\nHeading step across each spell (deg): the mean heading error in the {AFTER_S:g} s after it minus that "
              f"in the {AFTER_S:g} s before (the yaw turned while the gyro read nothing, which no 6-axis estimate "
              "observes)")
        print("| dataset | " + " | ".join(labels) + " |")
        print("|---|" + "---|" * len(labels))
        for n, step in steps:
            print(f"| {n} | " + " | ".join(", ".join(f"{x:+.2f}" for x in st) for st in step) + " |")
        print("| mean abs | " + " | ".join(f"{np.nanmean(np.abs(np.concatenate([st[k] for _, st in steps]))):.2f}"
                                          for k in range(len(labels))) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
