"""Panorama quality on rendered ESE650 camera streams: Vicon vs the texture, estimators vs Vicon.

    python -m orientrack.benchmarks.studies.panorama_report --data-root ../shared/data/ese650 --texture ../shared/data/textures/lab_pano_a.jpg \\
        --datasets 1-9 --estimators ukf,smoother --out docs/panorama.md --png-dir docs/img

For every dataset: render cam/camN.mat from the texture along Vicon (into --cam-dir; rendered again whenever the
Vicon track, the texture or the frame rate differ from what camN.key records), build
the Vicon panorama centred like the texture and compare it with the texture over their common coverage
(the round-trip error), then build each estimator's panorama from the same frames (tracks from the
leave-one-dataset-out calibration) and score it against the Vicon panorama (both centred on their own
initial heading). PNGs of the datasets named by --png-datasets are written at half size.
"""
from __future__ import annotations

import argparse
import hashlib
import re
import sys
from pathlib import Path

import cv2
import numpy as np

from orientrack.data.cli import guarded
from orientrack.data.config import parse_datasets
from orientrack.calibration import pipeline as cpipe
from orientrack.calibration import select
from orientrack.data.io import write_text
from orientrack.data.mat import read_imu_raw
from orientrack.data.roots import DataRoot
from orientrack.data.model import InputError
from orientrack.panorama import quality
from orientrack.panorama.build import Result, build
from orientrack.panorama.pipeline import load_frames, render_dataset, vicon_in_imu_clock
from orientrack.panorama.render import read_texture
from orientrack.estimators import parse_entry, split_entries


def _texture_result(tex: np.ndarray) -> Result:
    cov = tex.max(axis=-1) > 8  # the lab textures are black where the camera never looked
    return Result(image=tex, coverage=cov, mean=tex.astype(np.float32), std=None, count=None, lon_c=0.0,
                  frames_used=0, frames_skipped=0)


def render_key(gt, tex: np.ndarray, fps: float) -> str:
    """What a rendered stream depends on: the trajectory (IMU clock), the texture and the frame rate."""
    h = hashlib.sha256()
    for arr in (gt.t_s, gt.quat_wxyz, tex):
        h.update(np.ascontiguousarray(arr).tobytes())
    h.update(repr(float(fps)).encode())
    return h.hexdigest()


@guarded(prog="panorama_report")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.panorama_report")
    ap.add_argument("--data-root", required=True)
    ap.add_argument("--texture", required=True)
    ap.add_argument("--datasets", default="1-9")
    ap.add_argument("--estimators", default="ukf,smoother",
                    help="comma-separated, each 'name' or 'name[key=value;...]' (as the speed benchmark's)")
    ap.add_argument("--cam-dir", default="results/rendered")
    ap.add_argument("--fps", type=float, default=15.0)
    ap.add_argument("--out", default="results/panorama.md")
    ap.add_argument("--png-dir", default="results/panorama-png")
    ap.add_argument("--png-datasets", default="8")
    ap.add_argument("--png-estimators", default=None,
                    help="the --estimators entries whose panoramas are written as PNGs (default: every one)")
    a = ap.parse_args(argv)
    from orientrack import estimators
    from orientrack.calibration.clock import estimate_offset

    root = DataRoot(a.data_root)
    ds = parse_datasets(a.datasets, "--datasets") or [n for n in root.datasets() if root.has_vicon(n)]
    png_ds = set(parse_datasets(a.png_datasets, "--png-datasets") or [])
    ests = split_entries(a.estimators)
    specs = {e: parse_entry(e) for e in ests}  # unknown names and parameters fail here, before any rendering
    png_ests = set(ests if a.png_estimators is None else split_entries(a.png_estimators))
    if png_ests - set(ests):
        raise InputError(f"--png-estimators: {sorted(png_ests - set(ests))} not among --estimators")
    tex = read_texture(a.texture)
    H, W = tex.shape[:2]
    texr = _texture_result(tex)
    cams = DataRoot(a.data_root, Path(a.cam_dir) / "cam")
    loo = select.provider("loo", root, ds)
    Path(a.png_dir).mkdir(parents=True, exist_ok=True)
    rows_ref, rows_est = [], []
    for n in ds:
        gt = vicon_in_imu_clock(root, n)
        key = render_key(gt, tex, a.fps)
        key_path = Path(a.cam_dir) / "cam" / f"cam{n}.key"
        if not (cams.cam_path(n).is_file() and key_path.is_file() and key_path.read_text() == key):
            render_dataset(None, root, n, a.cam_dir, a.fps, texture=tex, track=gt)  # the track the key hashed
            write_text(key_path, key)
        frames, t_cam = load_frames(cams, n)
        ref_tex = build(frames, t_cam, gt, W, H, lon_c=0.0)
        rmse, common = quality.photometric_rmse(ref_tex, texr)
        med, p90, npat, _ = quality.patch_misalignment(ref_tex, texr)
        ref = build(frames, t_cam, gt, W, H)
        rows_ref.append((n, len(frames), rmse, med, p90, npat, ref.coverage.mean(), quality.consistency(ref)))
        imu = cpipe.calibrate_raw(read_imu_raw(root.imu_path(n)), loo[0](n))
        off = estimate_offset(imu, gt)  # gt is already in the IMU clock: this is the residual, ~0
        for e in ests:
            tr = estimators.make(*specs[e]).run(imu)
            res = build(frames, t_cam, tr, W, H)
            s = quality.scores(res, ref)
            rows_est.append((n, e, s))
            if n in png_ds and e in png_ests:
                cv2.imwrite(str(Path(a.png_dir) / f"pano_ds{n}_{re.sub(r'[^A-Za-z0-9_]+', '_', e).strip('_')}.png"),
                            cv2.cvtColor(cv2.resize(res.image, (W // 2, H // 2)), cv2.COLOR_RGB2BGR))
        if n in png_ds:
            cv2.imwrite(str(Path(a.png_dir) / f"pano_ds{n}_vicon.png"),
                        cv2.cvtColor(cv2.resize(ref.image, (W // 2, H // 2)), cv2.COLOR_RGB2BGR))
        print(f"dataset {n}: {len(frames)} frames; Vicon vs texture RMSE {rmse:.1f}, misalignment {med:.3f} deg "
              f"(residual clock offset {off * 1e3:.1f} ms)", flush=True)
    cmd = "python -m orientrack.benchmarks.studies.panorama_report " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [f"Command: `{cmd}`", "",
             f"Texture `{Path(a.texture).name}` ({W}x{H}); camera 320x240, 60x45 deg, {a.fps:g} frames/s along Vicon.",
             "", "Round trip (panorama from Vicon, centred like the texture, against the texture over their common "
             "coverage):", "",
             "| dataset | frames | photometric RMSE (0-255) | patch misalignment median deg | p90 deg | patches | "
             "coverage | consistency |", "|---|---|---|---|---|---|---|---|"]
    for n, k, rmse, med, p90, npat, cov, cons in rows_ref:
        lines.append(f"| {n} | {k} | {rmse:.1f} | {med:.3f} | {p90:.3f} | {npat} | {cov:.2f} | {cons:.2f} |")
    lines += ["", "Estimators (leave-one-dataset-out calibration) against the Vicon panorama of the same frames:", "",
              "| dataset | estimator | misalignment median deg | p90 deg | photometric RMSE | consistency | "
              "Vicon consistency |", "|---|---|---|---|---|---|---|"]
    cons_ref = {r[0]: r[7] for r in rows_ref}
    for n, e, s in rows_est:
        lines.append(f"| {n} | {e} | {s['misalignment_median_deg']:.2f} | {s['misalignment_p90_deg']:.2f} | "
                     f"{s['photometric_rmse']:.1f} | {s['consistency_std']:.2f} | {cons_ref[n]:.2f} |")
    for e in ests:
        m = [s["misalignment_median_deg"] for n, ee, s in rows_est if ee == e]
        lines.append(f"| mean | {e} | {np.nanmean(m):.2f} | | | | |")
    md = "\n".join(lines) + "\n"
    write_text(a.out, md)
    print(md)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
