"""Is the gyro scale observable from a recording itself? A diagnostic behind docs/results.md.

For each ESE650 dataset (leave-one-out calibration, as `bench --calibration loo`):
  - `own`: the calibration fitted against that dataset's own Vicon (calibration.fit on it alone): how much its
    gyro sensitivities differ from the loo fit, and the smoother's score with it (what a perfect scale
    estimate could give; it uses the truth, so it is a bound, not a method);
  - `self`: per-axis scale corrections fitted, without truth, to the smoother's own residuals between the
    bias-corrected gyro preintegration and its keyframes, applied and the smoother re-run, `--passes` times.
For each BROAD trial (SI, no calibration to refit): the smoother's heading error as a line in time (its drift, with
R^2) and in the truth's yaw (R^2: what a z-gyro scale error would give); `own` is the body-z gyro scale among
`--z-scales` that gives the smoother its lowest total against the truth (again a bound), with the smoother's score
there; `self` as above. The smoother runs without its own gyro scale fit (gyr_scale_fit "none") throughout.

    python -m orientrack.benchmarks.scale_observability --data-root ../shared/data/ese650 --datasets 3,5,8
    python -m orientrack.benchmarks.scale_observability --data-root ../shared/data/broad --passes 3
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
from orientrack.data.io import BroadRoot, DataRoot, open_root, read_imu_raw, read_vicon, vicon_track
from orientrack.data.model import InputError
from orientrack.estimators.kernels import dead_reckon
from orientrack.estimators.smoother import SmootherParams, keyframe_layout
from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from .evaluate import load_broad
from .metrics import score


# the smoother whose scale these diagnostics probe: without its own gyro scale fit
NO_FIT = {"gyr_scale_fit": "none"}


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


def _self_passes(imu, score_of, passes: int) -> tuple[np.ndarray, list[float]]:
    """``passes`` smoother runs, each on the gyro rescaled by the corrections self_scale_step found on the run
    before: the final scale (x, y, z) and each run's total (deg, from ``score_of(track)``)."""
    scale, totals = np.ones(3), []
    p = SmootherParams()
    key_idx = keyframe_layout(imu.t_s, p.key_dt_s, p.bias_dt_s, ~imu.gyr_valid_or_all(),
                              p.unknown_rate_key_dt_s).key_idx  # the smoother's keyframes
    for _ in range(passes):
        x = dataclasses.replace(imu, gyr_rad_s=imu.gyr_rad_s * scale)
        tr = estimators.make("smoother", NO_FIT).run(x)
        totals.append(score_of(tr).total_rmse_deg)
        scale = scale * (1.0 + self_scale_step(x, tr, key_idx))
    return scale, totals


def _self_cells(scale, totals) -> str:
    return f"{', '.join(f'{(v - 1) * 100:+.2f}' for v in scale)} | {' -> '.join(f'{t:.2f}' for t in totals)}"


def _ese650_rows(root: DataRoot, ns: list[int], passes: int) -> None:
    train = [n for n in range(1, 10) if root.has_vicon(n)]
    print("| dataset | z-gyro gain, own fit vs loo | smoother (loo) | smoother (own fit) | self-estimated "
          "scale % (x, y, z) | total per pass |")
    print("|---|---|---|---|---|---|")
    for n in ns or train:
        loo = cfit.fit(root, [k for k in train if k != n])
        raw = read_imu_raw(root.imu_path(n))
        gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
        imu = calibrate_raw(raw, loo)
        off = estimate_offset(imu, gt)
        s_loo = score(estimators.make("smoother", NO_FIT).run(imu), gt, clock_offset_s=off)[0]
        try:
            own = cfit.fit(root, [n])
            s_own = _fmt(score(estimators.make("smoother", NO_FIT).run(calibrate_raw(raw, own)), gt,
                               clock_offset_s=off)[0])
            dz = f"{(_gain_zz(own) / _gain_zz(loo) - 1.0) * 100:+.2f} %"
        except InputError as e:  # e.g. no rest window to take the gyro offset from
            s_own = dz = f"n/a ({str(e).split(':')[-1].strip()[:40]})"
        cells = _self_cells(*_self_passes(imu, lambda tr: score(tr, gt, clock_offset_s=off)[0], passes))
        print(f"| {n} | {dz} | {_fmt(s_loo)} | {s_own} | {cells} |")


def heading_drift(err: dict) -> tuple[float, float, float]:
    """The scored heading error (offset removed) fitted as a line in time: its slope (deg/s) and R^2, and the R^2
    of a line in the truth's unwrapped yaw instead (what a z-gyro scale error would give)."""
    h = np.unwrap(err["heading"])
    yaw = np.unwrap(quat.to_euler_zyx(err["q_gt"])[:, 2])

    def line(x):
        c = np.polyfit(x, h, 1)
        ss = np.sum((h - h.mean()) ** 2)
        return c[0], (1.0 - np.sum((h - np.polyval(c, x)) ** 2) / ss) if ss > 0 else 0.0

    slope, r2_t = line(err["t_s"])
    return float(np.degrees(slope)), float(r2_t), float(line(yaw)[1])


def _broad_rows(root: BroadRoot, ns: list[int], passes: int, z_scales: list[float]) -> None:
    print("| dataset | smoother | its heading drift deg/s (R^2 in time, in yaw) | z-gyro scale chosen by the truth "
          "| smoother at it | self-estimated scale % (x, y, z) | total per pass |")
    print("|---|---|---|---|---|---|---|")
    at_scale, chosen = {}, []
    for n in ns or root.datasets():
        ds = load_broad(root, n)

        def score_of(tr, full=False):
            s, err = score(tr, ds.gt, skip_s=0.0, sample_mask=ds.score_mask)
            return (s, err) if full else s

        def at_z(s, full=False):
            return score_of(estimators.make("smoother", NO_FIT).run(
                dataclasses.replace(ds.imu, gyr_rad_s=ds.imu.gyr_rad_s * np.array([1.0, 1.0, s]))), full)

        s_base, err = at_z(1.0, full=True)
        slope, r2_t, r2_yaw = heading_drift(err)
        scan = [(z, s_base if z == 1.0 else at_z(z)) for z in z_scales]
        for z, sc in scan:
            at_scale.setdefault(z, []).append(sc)
        best_z, s_best = min(scan, key=lambda p: p[1].total_rmse_deg)
        chosen.append(s_best)
        cells = _self_cells(*_self_passes(ds.imu, score_of, passes))
        print(f"| {n} | {_fmt(s_base)} | {slope:+.3f} ({r2_t:.2f}, {r2_yaw:.2f}) | {(best_z - 1) * 100:+.2f} % | "
              f"{_fmt(s_best)} | {cells} |", flush=True)

    def mean(scores):
        return (f"{np.mean([s.inclination_rmse_deg for s in scores]):.2f} / "
                f"{np.mean([s.total_rmse_deg for s in scores]):.2f}")
    print(f"\nsmoother mean inclination / total over {len(chosen)} trials, the same body-z gyro scale on every trial: "
          + "; ".join(f"{(z - 1) * 100:+.2f} %: {mean(v)}" for z, v in sorted(at_scale.items()))
          + f"; each trial's own (truth-chosen): {mean(chosen)}")


@guarded(prog="scale_observability")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.scale_observability", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--datasets", default=None, help="numbers, e.g. 1-9 or 1,4,28 (default: every one with truth)")
    ap.add_argument("--passes", type=int, default=5)
    ap.add_argument("--z-scales", default="0.995,0.9975,1,1.0025,1.005,1.0075,1.01,1.0125",
                    help="BROAD only: the body-z gyro scales the truth chooses among")
    a = ap.parse_args(argv)
    if a.passes < 1:
        raise InputError(f"--passes must be at least 1, got {a.passes}")
    try:
        z_scales = [float(v) for v in a.z_scales.split(",")]
    except ValueError:
        raise InputError(f"--z-scales must be numbers separated by commas, got {a.z_scales!r}") from None
    if not z_scales or not all(np.isfinite(z) and z > 0 for z in z_scales):
        raise InputError(f"--z-scales must be positive numbers, got {a.z_scales!r}")
    root = open_root(a.data_root)
    ns = parse_datasets(a.datasets, "--datasets") if a.datasets else None
    if ns:
        unknown = [n for n in ns if n not in root.datasets() or (root.kind != "broad" and not root.has_vicon(n))]
        if unknown:
            raise InputError(f"--datasets: {unknown} not in {a.data_root} (or without truth)")
    if root.kind == "broad":
        _broad_rows(root, ns, a.passes, z_scales)
    else:
        _ese650_rows(root, ns, a.passes)
    return 0


if __name__ == "__main__":
    sys.exit(main())
