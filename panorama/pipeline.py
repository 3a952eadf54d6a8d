"""Panorama jobs on a data root: render camera streams, build a panorama from any trajectory, score it."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from orientrack.data.imu_csv import read_track
from orientrack.data.io import atomic_dir
from orientrack.data.mat import read_cam, read_imu_raw, read_vicon, vicon_track, write_cam
from orientrack.data.roots import DataRoot
from orientrack.data.model import InputError, Track
from . import quality
from .build import Result, build
from .camera import Camera
from .render import camera_stamps, check_fps, read_texture, render_frames

def _calibrated_imu(root: DataRoot, n: int, calibration: str):
    from orientrack.calibration import pipeline, select
    return pipeline.calibrate_raw(read_imu_raw(root.imu_path(n)), select.named(calibration))


def vicon_in_imu_clock(root: DataRoot, n: int, calibration: str = "rig") -> Track:
    """Ground truth with its stamps moved into the IMU clock (estimated offset removed)."""
    from orientrack.calibration.clock import estimate_offset
    if not root.has_vicon(n):
        raise InputError(f"{root.vicon_path(n)}: no Vicon file for dataset {n}")
    gt, _ = vicon_track(read_vicon(root.vicon_path(n)))
    imu = _calibrated_imu(root, n, calibration)
    off = estimate_offset(imu, gt)
    return gt.in_imu_clock(off, name="vicon")


def trajectory(root: DataRoot, n: int, which: str, calibration: str = "rig", params: dict | None = None) -> Track:
    """'vicon', a track file, or an estimator name run on the dataset's IMU."""
    if which == "vicon":
        return vicon_in_imu_clock(root, n, calibration)
    if which.endswith((".tum", ".csv")):
        return read_track(which)
    from orientrack import estimators
    est = estimators.make(which, params or {})
    return est.run(_calibrated_imu(root, n, calibration))


def render_dataset(texture_path, root: DataRoot, n: int, out_root, fps: float = 15.0, trajectory_spec: str = "vicon",
                   camera: Camera = Camera(), texture: np.ndarray | None = None, calibration: str = "rig",
                   track: Track | None = None) -> Path:
    """Write out_root/cam/camN.mat rendered along the trajectory (``track`` if given, else trajectory_spec's,
    IMU clock); returns its path."""
    check_fps(fps)
    tex = texture if texture is not None else read_texture(texture_path)
    tr = track if track is not None else trajectory(root, n, trajectory_spec, calibration)
    imu_t = read_imu_raw(root.imu_path(n)).t_s
    t0, t1 = max(tr.t_s[0], imu_t[0]), min(tr.t_s[-1], imu_t[-1])
    if t1 - t0 < 1.0 / fps:
        raise InputError(f"dataset {n}: trajectory and IMU overlap for {max(t1 - t0, 0):.2f} s only")
    t_cam = camera_stamps(t0, t1, fps, camera.height * camera.width * 3)
    frames = render_frames(tex, tr, t_cam, camera)
    path = Path(out_root) / "cam" / f"cam{n}.mat"
    write_cam(path, frames, t_cam)
    return path


def load_frames(root: DataRoot, n: int):
    p = root.cam_path(n)
    if not p.is_file():
        raise InputError(f"{p}: no camera file for dataset {n} (render one with 'panorama render')")
    return read_cam(p)


def camera_for(frames: np.ndarray, cfg: dict) -> Camera:
    """The camera of frames (K, H, W, 3) with the field of view of the [panorama] table cfg."""
    return Camera(width=frames.shape[2], height=frames.shape[1], hfov_deg=cfg["hfov_deg"], vfov_deg=cfg["vfov_deg"])


def build_for(root: DataRoot, n: int, which: str, cfg: dict, params: dict | None = None, frames=None,
              reference: Result | None = None):
    """(panorama Result, scores dict, reference Result or None) for dataset n and trajectory ``which``; cfg is the
    run configuration's [panorama] table."""
    fr, t_cam = frames if frames is not None else load_frames(root, n)
    cam = camera_for(fr, cfg)
    tr = trajectory(root, n, which, cfg["calibration"], params)
    res = build(fr, t_cam, tr, cfg["width"], cfg["height"], cam, cfg["clock_offset_s"])
    ref = reference
    if ref is None and cfg["reference"] and which != "vicon" and root.has_vicon(n):
        gt = vicon_in_imu_clock(root, n, cfg["calibration"])
        ref = build(fr, t_cam, gt, cfg["width"], cfg["height"], cam, cfg["clock_offset_s"])
    return res, quality.scores(res, ref), ref


def save_png(path: Path, rgb: np.ndarray) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb):
        raise InputError(f"{path}: cannot write image")


def write_outputs(out, res: Result, scores: dict, ref: Result | None, meta: dict, force: bool = False) -> None:
    with atomic_dir(out, overwrite=force) as tmp:
        save_png(tmp / "panorama.png", res.image)
        save_png(tmp / "coverage.png", (res.coverage * 255).astype(np.uint8))
        if ref is not None:
            save_png(tmp / "reference_vicon.png", ref.image)
        (tmp / "metrics.json").write_text(json.dumps({**meta, "scores": scores}, indent=2, sort_keys=True))
