"""Fault tolerance on simulated recordings: clean vs dropped bursts + NaN samples + a saturated axis.

    python -m orientrack.benchmarks.studies.faults_report [--estimators smoother,ukf] [--seed 31]

Three simulated 40 s recordings are generated; recording 1 is corrupted as in tests/test_faults.py (5 % of
samples dropped in bursts of 50-300 ms, 1 % NaN samples, accelerometer x offset so that it saturates), and
scored with the seed calibration and with a calibration fitted on recordings 2 and 3. Each fault alone and
all together are reported. A second table does the same for three simulated 30 s SI recordings (sim.simulate_si,
end-timed, BROAD-like rotation up to 4 rad/s at 286 Hz): 5 % of the samples dropped in bursts, and 1 % NaN
samples; one row bridges each gap on the sample before it, the rule for a start-timed recording
(calibration.pipeline.bridge_gaps), to show what the sample timing is worth there, and the last drops two 3 s
stretches, over which the rotation is unknown. Two more rows put one-sample glitches into the recording (SPIKES of the
rate and as many of the specific force, at random samples after the initial rest, SPIKE_GYR_RAD_S and SPIKE_ACC_M_S2
in size, random directions): kept as they read (repair_si without its spike step), and replaced
(calibration.pipeline.despike).
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
import tempfile

import numpy as np

from orientrack import estimators
from orientrack.benchmarks.metrics import score
from orientrack.calibration import fit as cfit
from orientrack.calibration import model as cm
from orientrack.calibration import pipeline
from orientrack.benchmarks import sim
from orientrack.data.mat import read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot
from orientrack.data.model import ImuSeq, Track

SPIKES = 10  # one-sample glitches per sensor in the SI recordings' spike rows ...
SPIKE_GYR_RAD_S = (20.0, 200.0)  # ... each this large (uniform in the range), in a random direction
SPIKE_ACC_M_S2 = (200.0, 2000.0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.faults_report")
    ap.add_argument("--estimators", default="smoother,ukf")
    ap.add_argument("--seed", type=int, default=31)
    a = ap.parse_args(argv)
    ests = a.estimators.split(",")
    root = tempfile.mkdtemp(prefix="faults-")
    spec = dataclasses.replace(sim.SimSpec(), duration_s=40.0, rest_windows=((20.0, 2.0),))
    sim.generate(root, n_datasets=3, seed=a.seed, spec=spec)
    dr = DataRoot(root)
    raw = read_imu_raw(dr.imu_path(1))
    gt, _ = vicon_track(read_vicon(dr.vicon_path(1)))
    fitted = cfit.fit(dr, [2, 3])
    print(f"Command: `python -m orientrack.benchmarks.studies.faults_report {' '.join(argv if argv is not None else sys.argv[1:])}`\n")
    print("| calibration | faults | saturated samples | " + " | ".join(f"{e} incl / total" for e in ests) + " |")
    print("|---|---|---|" + "---|" * len(ests))
    cases = [("none", (0, 0, 0)), ("dropped bursts", (1, 0, 0)), ("NaN samples", (0, 1, 0)),
             ("saturated axis", (0, 0, 1)), ("all three", (1, 1, 1))]
    for cal_name, base in (("seed", cm.SEED), ("fitted on 2 other recordings", fitted)):
        for label, flags in cases:
            c = base
            if flags[2] and base is not cm.SEED:  # the fitted offsets move with the injected offset
                off = list(base.acc_offset_counts)
                off[0] += sim.SATURATING_OFFSET_COUNTS
                c = dataclasses.replace(base, acc_offset_counts=tuple(off))
            imu = pipeline.calibrate_raw(sim.corrupt_raw(raw, *flags), c)
            cells = []
            for e in ests:
                s = score(estimators.make(e).run(imu), gt, clock_offset_s=spec.vicon_clock_offset_s)[0]
                cells.append(f"{s.inclination_rmse_deg:.2f} / {s.total_rmse_deg:.2f}")
            print(f"| {cal_name} | {label} | {imu.saturated.mean():.1%} | " + " | ".join(cells) + " |")
    _si_table(["gyro"] + [e for e in ests if e != "gyro"], a.seed)
    return 0


def _spiked(rng, t_s: np.ndarray, x: np.ndarray, size: tuple) -> np.ndarray:
    """x (N, 3) with SPIKES one-sample glitches of a size uniform in ``size``, in random directions, at random
    samples at least 10 apart, after the first 5 s."""
    out = x.copy()
    k = rng.choice(np.flatnonzero(t_s > t_s[0] + 5.0)[:-1:10], SPIKES, replace=False)
    d = rng.normal(size=(SPIKES, 3))
    out[k] += d / np.linalg.norm(d, axis=1, keepdims=True) * rng.uniform(*size, size=(SPIKES, 1))
    return out


def _si_table(ests: list, seed: int) -> None:
    """The SI recordings' table: mean over three simulated recordings of each estimator's incl / total."""
    labels = ["none", "dropped bursts", "NaN samples", "dropped bursts, bridged as start-timed", "two 3 s dropouts",
              "spikes, kept", "spikes"]
    cells = {c: {e: [] for e in ests} for c in labels}
    for k in range(3):
        s = sim.simulate_si(sim.BROAD_SPEC, seed=seed + k)
        rng = np.random.default_rng(seed + k)
        n = len(s.t_s)
        keep = sim.dropped_bursts(rng, n, int(0.3 * sim.BROAD_SPEC.rate_hz))
        long = np.ones(n, bool)
        for t0 in (10.0, 20.0):  # longer than pipeline.UNKNOWN_GAP_S: the rotation over each is unknown
            long[(s.t_s >= t0) & (s.t_s < t0 + 3.0)] = False
        nan = np.ones(n, bool)  # a NaN row is skipped on reading (data.imu_csv.read_imu_csv)
        nan[rng.choice(np.flatnonzero(keep & (s.t_s > 3.0)), int(0.01 * n), replace=False)] = False
        ok = np.isfinite(s.truth_quat_wxyz).all(axis=1) & s.movement
        truth = Track(t_s=s.t_s[ok], quat_wxyz=s.truth_quat_wxyz[ok])
        gyr_sp, acc_sp = _spiked(rng, s.t_s, s.gyr_rad_s, SPIKE_GYR_RAD_S), _spiked(rng, s.t_s, s.acc_m_s2,
                                                                                   SPIKE_ACC_M_S2)
        every, read, spiked = np.ones(n, bool), (s.gyr_rad_s, s.acc_m_s2), (gyr_sp, acc_sp)
        # each case: the samples kept, the sample timing their gaps are bridged as (they are end-timed), the rates
        # and specific forces, and whether spikes are replaced
        cases = [(every, "end", read, True), (keep, "end", read, True), (nan, "end", read, True),
                 (keep, "start", read, True), (long, "end", read, True), (every, "end", spiked, False),
                 (every, "end", spiked, True)]
        for label, (m, timing, (gyr, acc), despike) in zip(labels, cases, strict=True):
            imu = pipeline.repair_si(ImuSeq(t_s=s.t_s[m], gyr_rad_s=gyr[m], acc_m_s2=acc[m], sample_timing=timing),
                                     spikes=despike)
            imu = dataclasses.replace(imu, sample_timing="end")
            for e in ests:
                cells[label][e].append(score(estimators.make(e).run(imu), truth)[0])
    print("\nSI recordings (end-timed), mean of 3:\n")
    print("| faults | " + " | ".join(f"{e} incl / total" for e in ests) + " |")
    print("|---|" + "---|" * len(ests))
    for label in labels:
        print(f"| {label} | " + " | ".join(
            f"{np.mean([r.inclination_rmse_deg for r in rs]):.2f} / {np.mean([r.total_rmse_deg for r in rs]):.2f}"
            for rs in cells[label].values()) + " |")


if __name__ == "__main__":
    raise SystemExit(main())
