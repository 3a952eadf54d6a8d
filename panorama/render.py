"""Render the camera stream a rig would have seen: equirectangular texture + trajectory + camera stamps."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from orientrack.data import quat
from orientrack.data.model import InputError, Track
from .camera import Camera, equirect_uv, lonlat_of


def procedural_texture(width: int = 1920, height: int = 960, seed: int = 0) -> np.ndarray:
    """A deterministic, richly textured equirectangular RGB image (uint8) for tests and fresh clones."""
    rng = np.random.default_rng(seed)
    img = np.zeros((height, width, 3), np.float32)
    for scale in (8, 16, 32, 64):  # multi-scale smooth colour noise, periodic in longitude
        h, w = max(2, height // scale), max(2, width // scale)
        small = rng.uniform(0, 255, size=(h, w, 3)).astype(np.float32)
        small = np.concatenate([small, small[:, :1]], axis=1)
        big = cv2.resize(small, (width + width // w, height), interpolation=cv2.INTER_CUBIC)[:, :width]
        img += big * (scale / 120.0)
    img = 255 * (img - img.min()) / (img.max() - img.min())
    # sharp structure: a grid of meridians and parallels and random discs
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    img[(u % (width // 36)) < 2] *= 0.3
    img[(v % (height // 18)) < 2] *= 0.3
    for _ in range(150):
        cx, cy, r = rng.integers(0, width), rng.integers(height // 8, 7 * height // 8), rng.integers(6, 30)
        col = rng.uniform(0, 255, 3)
        cv2.circle(img, (int(cx), int(cy)), int(r), col.tolist(), -1)
    return np.clip(img, 0, 255).astype(np.uint8)


def read_texture(path) -> np.ndarray:
    """An image file as (H, W, 3) uint8 RGB."""
    if not Path(path).is_file():  # before OpenCV, which would also log a warning of its own
        raise InputError(f"{path}: no such file")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def render_frames(texture: np.ndarray, track: Track, t_cam: np.ndarray, camera: Camera = Camera()) -> np.ndarray:
    """(K, H, W, 3) uint8 frames at t_cam (within the track's time range), bilinear from the texture."""
    if t_cam.min() < track.t_s[0] or t_cam.max() > track.t_s[-1]:
        raise InputError("render: camera stamps outside the trajectory's time range")
    q = quat.slerp(track.t_s, track.quat_wxyz, t_cam)
    rays_c = camera.pixel_rays().reshape(-1, 3)
    rays_b = rays_c @ camera.R().T
    th, tw = texture.shape[:2]
    pad = np.concatenate([texture, texture[:, :1]], axis=1)  # bilinear across the longitude seam
    out = np.empty((len(t_cam), camera.height, camera.width, 3), np.uint8)
    R_wb = quat.to_matrix(q)
    for k in range(len(t_cam)):
        d_w = rays_b @ R_wb[k].T
        lon, lat = lonlat_of(d_w)
        u, v = equirect_uv(lon, lat, tw, th)
        mx = u.reshape(camera.height, camera.width).astype(np.float32)
        my = v.reshape(camera.height, camera.width).astype(np.float32)
        out[k] = cv2.remap(pad, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out


MAX_RENDER_BYTES = 4 << 30  # a stream is rendered in memory: at most this many bytes of frames


def check_fps(fps: float) -> None:
    if not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps must be a positive number, got {fps}")


def camera_stamps(t0: float, t1: float, fps: float, frame_bytes: int = 0) -> np.ndarray:
    """Frame stamps from t0 up to t1 (s) at fps; an InputError if they are more than MAX_RENDER_BYTES of frames of
    frame_bytes each."""
    check_fps(fps)
    n = math.ceil((t1 - t0) * fps)
    if n * frame_bytes > MAX_RENDER_BYTES:
        raise InputError(f"--fps {fps:g} over {t1 - t0:.1f} s is {n} frames, {n * frame_bytes / 2 ** 30:.3g} GiB: "
                         f"at most {MAX_RENDER_BYTES >> 30} GiB of frames are rendered (lower --fps)")
    return np.arange(t0, t1, 1.0 / fps)
