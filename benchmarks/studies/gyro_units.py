"""Whether the reader tells a gyro in deg/s from one in rad/s by the accelerometer (data.checks.deg_s_note).

    python -m orientrack.benchmarks.studies.gyro_units [--data-root ../shared/data]

Each recording is checked as it is (rad/s), with its rates in deg/s, and with each of the 47 wrong channel maps or
signs of its rates (a permutation of x, y, z and a sign per channel, other than the right one) in rad/s: the note
must be given for deg/s only. Recordings: three simulated SI recordings (sim.simulate_si, BROAD-like), the
simulated slow rotation of tests/test_io.py, sim.violent_si, and with --data-root its BROAD trials (broad/) and ESE650
recordings (ese650/imu, the seed calibration). Printed per case: how many recordings are noted, how many have
enough quasi-static tilt changes to tell at all, and over those the two ratios the rule compares (deg/s's miss to
rad/s's, and to the tilt change).
"""
from __future__ import annotations

import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np

from orientrack.calibration import pipeline
from orientrack.benchmarks import sim
from orientrack.data import checks
from orientrack.data.mat import read_broad, read_imu_raw
from orientrack.data.cli import Parser, guarded
from orientrack.data.model import ImuSeq, InputError


def recordings(data_root) -> list[tuple[str, ImuSeq]]:
    """(label, ImuSeq in rad/s) for each recording to check."""
    out = []
    for seed in range(3):
        s = sim.simulate_si(seed=seed)
        out.append((f"simulated SI {seed}", ImuSeq(t_s=s.t_s, gyr_rad_s=s.gyr_rad_s, acc_m_s2=s.acc_m_s2)))
    s = sim.simulate_si(dataclasses.replace(sim.BROAD_SPEC, max_rate_rad_s=0.5, lin_acc_m_s2=0.3))
    out.append(("simulated slow rotation", ImuSeq(t_s=s.t_s, gyr_rad_s=s.gyr_rad_s, acc_m_s2=s.acc_m_s2)))
    out.append(("simulated violent motion", sim.violent_si()[0]))
    if data_root is not None:
        root = Path(data_root)
        if not any((root / "broad").glob("*.mat")) and not any((root / "ese650" / "imu").glob("imuRaw*.mat")):
            raise InputError(f"--data-root {data_root}: no broad/*.mat nor ese650/imu/imuRaw*.mat in it")
        for p in sorted((root / "broad").glob("*.mat")):
            out.append((f"BROAD {p.stem[:2]}", read_broad(p).imu))
        for p in sorted((root / "ese650" / "imu").glob("imuRaw*.mat"), key=lambda q: int(q.stem[6:])):
            out.append((f"ESE650 {p.stem[6:]}", pipeline.calibrate_raw(read_imu_raw(p))))
    return out


def wrong_maps():
    """The 47 channel maps and signs of a gyro other than the right one, as functions of the rates (N, 3)."""
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            if perm != (0, 1, 2) or signs != (1.0, 1.0, 1.0):
                yield lambda g, p=list(perm), s=np.array(signs): g[:, p] * s


def stats(t_s, gyr, acc) -> tuple[bool, tuple | None]:
    """(noted, (deg/s miss / rad/s miss, deg/s miss / tilt change) or None where too little tilts to tell)."""
    m = checks.gyro_unit_misses(t_s, gyr, acc)
    return bool(checks.deg_s_note(t_s, gyr, acc)), None if m is None else (m["deg/s"] / m["rad/s"], m["deg/s"] / m["tilt"])


@guarded(prog="gyro_units")
def main(argv=None) -> int:
    ap = Parser(prog="python -m orientrack.benchmarks.studies.gyro_units")
    ap.add_argument("--data-root", help="a folder with broad/ and ese650/imu/ (default: the simulated recordings)")
    a = ap.parse_args(argv)
    recs = recordings(a.data_root)
    args = " ".join(argv if argv is not None else sys.argv[1:])
    print(f"Command: `python -m orientrack.benchmarks.studies.gyro_units{' ' + args if args else ''}`\n")
    print(f"{len(recs)} recordings; rule: deg/s's miss under {checks.UNIT_RATIO:g} x rad/s's and under "
          f"{checks.UNIT_EXPLAINED:g} x the tilt change\n")
    print("| rates | cases | noted | can tell | deg/s miss / rad/s miss (min, max) | deg/s miss / tilt change (min, max) |")
    print("|---|---|---|---|---|---|")
    cases = (("rad/s", [lambda g: g]), ("deg/s", [np.degrees]), ("rad/s, a wrong channel map or sign", list(wrong_maps())))
    for label, fns in cases:
        rows = [stats(imu.t_s, f(imu.gyr_rad_s), imu.acc_m_s2) for _, imu in recs for f in fns]
        told = np.array([r for _, r in rows if r is not None])
        span = (lambda c: f"{told[:, c].min():.3f}, {told[:, c].max():.3f}") if len(told) else (lambda c: "-")
        print(f"| {label} | {len(rows)} | {sum(n for n, _ in rows)} | {len(told)} | {span(0)} | {span(1)} |",
              flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
