"""Replay an SI recording as a live stream: its rows as SI CSV on standard output, each written when the wall clock
since the start reaches its stamp's time since the first (``--speed`` times faster), for ``track - --live``. The
samples are the recording's as read (no gap bridging): what a sensor would have sent.

    python -m orientrack.benchmarks.replay RECORDING.mat|.csv [--speed 1] | track - --live --estimator ukf --out -
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from orientrack.data.cli import guarded
from orientrack.data.imu_csv import imu_csv_text
from orientrack.data.model import ImuSeq, InputError


def replay(imu: ImuSeq, write, speed: float = 1.0, clock=time.perf_counter, sleep=time.sleep) -> None:
    """Call ``write`` with the header (after the comment line that states a start-timed recording) and then each
    row once ``clock()`` has advanced by its stamp's time since the first sample, over ``speed`` (rows that are due
    together go in one call)."""
    if not (speed > 0 and math.isfinite(speed)):
        raise InputError(f"replay: speed must be a number > 0, got {speed!r}")
    text = imu_csv_text(imu).splitlines()
    lines = text[-len(imu):]
    due = ((imu.t_s - imu.t_s[0]) / speed).tolist()
    write("\n".join(text[:-len(imu)]) + "\n")
    w0, i = clock(), 0
    while i < len(lines):
        j = i
        now = clock() - w0
        while j < len(lines) and due[j] <= now:
            j += 1
        if j > i:
            write("\n".join(lines[i:j]) + "\n")
            i = j
        else:
            sleep(min(0.002, due[i] - now))


@guarded
def replay_main(argv=None):
    from orientrack.data.imu_csv import read_imu_csv
    from orientrack.data.mat import mat_kind, read_broad
    ap = argparse.ArgumentParser(prog="replay", description=__doc__.split("\n\n")[0])
    ap.add_argument("recording", help="an SI recording: a BROAD trial .mat or an SI .csv")
    ap.add_argument("--speed", type=float, default=1.0, help="times faster than the recording's clock (default 1)")
    a = ap.parse_args(argv)
    p = Path(a.recording)
    if p.suffix == ".mat" and mat_kind(p) == "broad":
        imu = read_broad(p).imu
    elif p.suffix == ".csv":
        imu = read_imu_csv(p)
    else:
        raise InputError(f"{p}: replay takes an SI recording (a BROAD trial .mat or an SI .csv)")

    def write(text):
        sys.stdout.write(text)
        sys.stdout.flush()

    replay(imu, write, a.speed)
    return 0


if __name__ == "__main__":
    sys.exit(replay_main())
