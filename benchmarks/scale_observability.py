"""Is the gyro scale observable from a recording itself? A diagnostic behind docs/results.md.

For each dataset (leave-one-out calibration, as `bench --calibration loo`):
  - `own`: the calibration fitted against that dataset's own Vicon (calibration.fit on it alone): how much its
    gyro sensitivities differ from the loo fit, and the smoother's score with it (what a perfect scale
    estimate could give; it uses the truth, so it is a bound, not a method);
  - `self`: per-axis scale corrections fitted, without truth, to the smoother's own residuals between the
    bias-corrected gyro preintegration and its keyframes, applied and the smoother re-run, `--passes` times.

    python -m orientrack.benchmarks.scale_observability --data-root ../shared/data/ese650 --datasets 3,5,8
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np

from orientrack import estimators
from orientrack.calibration import fit as cfit
from orientrack.calibration.clock import estimate_offset
from orientrack.calibration.pipeline import calibrate_raw
from orientrack.data import quat
from orientrack.data.io import DataRoot, read_imu_raw, read_vicon, vicon_track
from orientrack.data.model import InputError
from orientrack.estimators.kernels import dead_reckon
from orientrack.estimators.smoother import SmootherParams, keyframe_layout
from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from .metrics import score


def self_scale_step(imu, track, key_idx) -> np.ndarray:
    """Least-squares per-axis scale correction s (omega_true = omega * (1 + s)) from the residual rotations
    between each keyframe interval's bias-corrected gyro integral and the track's keyframes."""
    q, valid = track.quat_wxyz, imu.gyr_valid_or_all()
    d = dead_reckon(imu.t_s, imu.gyr_rad_s, track.bias_rad_s, np.array([1.0, 0.0, 0.0, 0.0]))
    w_dt = (imu.gyr_rad_s[:-1] - track.bias_rad_s[:-1]) * np.diff(imu.t_s)[:, None]
    angle = np.vstack([np.zeros(3), np.cumsum(w_dt, axis=0)])  # integrated rate per axis, for the Jacobian
    bad = np.r_[0, np.cumsum(~valid)]
    i0, i1 = key_idx[:-1], key_idx[1:]
    ok = bad[i1] == bad[i0]  # intervals whose every sample carries a rate
    i0, i1 = i0[ok], i1[ok]
    gyro_rel = quat.mul(quat.conj(d[i0]), d[i1])
    r = quat.log(quat.mul(quat.conj(gyro_rel), quat.mul(quat.conj(q[i0]), q[i1])))
    J = angle[i1] - angle[i0]  # diagonal of each interval's Jacobian
    return np.sum(J * r, axis=0) / np.sum(J * J, axis=0)


def _gain_zz(calib) -> float:
    """rad/s per raw count from the raw z-gyro channel into the body z rate (misalignment included)."""
    G = np.asarray(calib.gyr_misalignment) @ np.diag(np.asarray(calib.gyr_signs) / np.asarray(calib.gyr_counts_per_rad_s))
    return float(G[2, 2])


def _fmt(s) -> str:
    return f"{s.inclination_rmse_deg:.2f} / {s.heading_rmse_deg:.2f} / {s.total_rmse_deg:.2f}"


@guarded(prog="scale_observability")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.scale_observability", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--datasets", default="1-9")
    ap.add_argument("--passes", type=int, default=5)
    a = ap.parse_args(argv)
    root = DataRoot(a.data_root)
    train = [n for n in range(1, 10) if root.has_vicon(n)]
    ns = parse_datasets(a.datasets, "--datasets") or train
    print("| dataset | z-gyro gain, own fit vs loo | smoother (loo) | smoother (own fit) | self-estimated "
          "scale % (x, y, z) | total per pass |")
    print("|---|---|---|---|---|---|")
    for n in ns:
        loo = cfit.fit(root, [k for k in train if k != n])
        raw = read_imu_raw(root.imu_path(n))
        gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
        imu = calibrate_raw(raw, loo)
        off = estimate_offset(imu, gt)
        s_loo = score(estimators.make("smoother").run(imu), gt, clock_offset_s=off)[0]
        try:
            own = cfit.fit(root, [n])
            s_own = _fmt(score(estimators.make("smoother").run(calibrate_raw(raw, own)), gt,
                               clock_offset_s=off)[0])
            dz = f"{(_gain_zz(own) / _gain_zz(loo) - 1.0) * 100:+.2f} %"
        except InputError as e:  # e.g. no rest window to take the gyro offset from
            s_own = dz = f"n/a ({str(e).split(':')[-1].strip()[:40]})"
        scale, totals = np.ones(3), []
        p = SmootherParams()
        key_idx = keyframe_layout(imu.t_s, p.key_dt_s, p.bias_dt_s).key_idx  # the smoother's keyframes
        for _ in range(a.passes):
            x = dataclasses.replace(imu, gyr_rad_s=imu.gyr_rad_s * scale)
            tr = estimators.make("smoother").run(x)
            totals.append(score(tr, gt, clock_offset_s=off)[0].total_rmse_deg)
            scale = scale * (1.0 + self_scale_step(x, tr, key_idx))
        print(f"| {n} | {dz} | {_fmt(s_loo)} | {s_own} | "
              f"{', '.join(f'{(v - 1) * 100:+.2f}' for v in scale)} | {' -> '.join(f'{t:.2f}' for t in totals)} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
