"""Throughput (IMU samples per second, single thread) and peak memory of the estimators, ratios in one run.

    python -m orientrack.benchmarks.studies.speed [--duration-s 600] [--rate-hz 300] [--repeat 3] [--out docs/speed.md]
        [--estimators gyro,ukf,"smoother_fixed_lag[output=filtered]"]

A simulated SI sequence is generated once; every estimator runs on it ``repeat`` times after a warm-up
(compiled kernels built), the best wall time counts. Peak memory of each estimator is measured in a fresh
subprocess that loads the saved sequence and warms up (baseline RSS), then runs once while a thread samples
the resident set size every 2 ms (peak RSS, output track included).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

from orientrack import estimators
from orientrack.benchmarks import sim
from orientrack.data.model import ImuSeq
from orientrack.data.cli import guarded


def time_one(entry: str, imu: ImuSeq, repeat: int) -> float:
    name, values = estimators.parse_entry(entry)
    est_cls = estimators.estimator_class(name)
    p = estimators.make_params(name, values)
    est_cls(p).run(imu.select(np.arange(len(imu)) < 500))  # warm-up
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        est_cls(p).run(imu)
        best = min(best, time.perf_counter() - t0)
    return len(imu) / best


def _rss_kib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 1024


def _memory_child(name: str, seq_file: str) -> None:
    import threading
    d = np.load(seq_file)
    imu = ImuSeq(t_s=d["t_s"], gyr_rad_s=d["gyr_rad_s"], acc_m_s2=d["acc_m_s2"])
    name, values = estimators.parse_entry(name)
    est = estimators.estimator_class(name)
    est(estimators.make_params(name, values)).run(imu.select(np.arange(len(imu)) < 500))  # imports and kernels
    base = _rss_kib()
    peak = [base]
    done = threading.Event()

    def poll():
        while not done.is_set():
            peak[0] = max(peak[0], _rss_kib())
            time.sleep(0.002)

    th = threading.Thread(target=poll, daemon=True)
    th.start()
    track = estimators.make(name, values).run(imu)
    peak[0] = max(peak[0], _rss_kib())
    done.set()
    th.join()
    del track
    print(json.dumps({"baseline_kib": base, "peak_kib": peak[0]}))


def memory_mib(name: str, seq_file: str) -> tuple[float, float]:
    """(peak RSS, peak RSS minus the baseline after loading the data and warming up) in MiB."""
    out = subprocess.run([sys.executable, "-m", "orientrack.benchmarks.studies.speed", "--memory-child", name, "--seq-file", seq_file],
                         capture_output=True, text=True, check=True)
    d = json.loads(out.stdout.strip().splitlines()[-1])
    return d["peak_kib"] / 1024, (d["peak_kib"] - d["baseline_kib"]) / 1024


@guarded(prog="speed")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.speed")
    ap.add_argument("--duration-s", type=float, default=600.0)
    ap.add_argument("--rate-hz", type=float, default=300.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--estimators", default="gyro,ukf,ukf_bias,smoother,smoother_fixed_lag,vqf,vqf_offline,fusion")
    ap.add_argument("--no-memory", action="store_true")
    ap.add_argument("--memory-child", help=argparse.SUPPRESS)
    ap.add_argument("--seq-file", help=argparse.SUPPRESS)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    if a.memory_child:
        _memory_child(a.memory_child, a.seq_file)
        return 0
    names = [n for n in estimators.split_entries(a.estimators) if estimators.parse_entry(n)[0] in estimators.available()]
    imu = sim.steady_si(a.duration_s, a.rate_hz)
    import tempfile
    seq_file = os.path.join(tempfile.mkdtemp(prefix="speed-"), "seq.npz")
    np.savez(seq_file, t_s=imu.t_s, gyr_rad_s=imu.gyr_rad_s, acc_m_s2=imu.acc_m_s2)
    rows = []
    for n in names:
        sps = time_one(n, imu, a.repeat)
        mem = (None, None) if a.no_memory else memory_mib(n, seq_file)
        rows.append((n, sps, *mem))
        print(f"{n}: {sps:,.0f} samples/s" + ("" if mem[0] is None else f", peak RSS {mem[0]:.0f} MiB "
                                                 f"(+{mem[1]:.0f} MiB over baseline)"), flush=True)
    ref = {r[0]: r[1] for r in rows}
    lines = [f"Command: `python -m orientrack.benchmarks.studies.speed {' '.join(argv if argv is not None else sys.argv[1:])}`",
             f"Machine: {platform.machine()}, {os.cpu_count()} cores, {platform.platform()}, Python "
             f"{platform.python_version()}; sequence: {len(imu)} samples ({a.duration_s:.0f} s at {a.rate_hz:.0f} Hz), "
             f"best of {a.repeat}, single thread.", "",
             "| estimator | samples/s | vs gyro | vs vqf | vs vqf_offline | peak RSS MiB | over baseline MiB |",
             "|---|---|---|---|---|---|---|"]
    for n, sps, peak, delta in rows:
        rat = [f"{sps / ref[k]:.3f}" if k in ref else "-" for k in ("gyro", "vqf", "vqf_offline")]
        lines.append(f"| {n} | {sps:,.0f} | " + " | ".join(rat) +
                     (f" | {peak:.0f} | {delta:.0f} |" if peak is not None else " | - | - |"))
    md = "\n".join(lines) + "\n"
    print(md)
    if a.out:
        from orientrack.data.io import write_text
        write_text(a.out, md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
