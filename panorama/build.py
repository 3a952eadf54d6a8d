"""Stitch camera frames into an equirectangular panorama with a given orientation track.

Inverse mapping: for every panorama pixel inside a frame's footprint, its world ray is rotated into the
camera, projected, and the frame is sampled there with cv2.remap (bilinear). Contributions are accumulated
in float32 with feathered weights (distance to the frame border, premultiplied so one remap samples colour
and weight), so seams blend; the weighted squared colour is kept too, for the ground-truth-free
consistency score.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from orientrack.data import quat
from orientrack.data.model import InputError, Track
from .camera import Camera, equirect_rays, equirect_uv, lonlat_of


def camera_heading(q_wb: np.ndarray, camera: Camera) -> float:
    """World longitude (rad) of the optical axis for body orientation q_wb."""
    axis_w = quat.rotate(q_wb, camera.R() @ np.array([0.0, 0.0, 1.0]))
    return float(np.arctan2(axis_w[1], axis_w[0]))


def feather(camera: Camera) -> np.ndarray:
    x = np.arange(camera.width) + 0.5
    y = np.arange(camera.height) + 0.5
    wx = np.minimum(x, camera.width - x) / (camera.width / 2)
    wy = np.minimum(y, camera.height - y) / (camera.height / 2)
    return np.minimum(wx[None, :], wy[:, None]).astype(np.float32)


@dataclass
class Result:
    image: np.ndarray  # (H, W, 3) uint8
    coverage: np.ndarray  # (H, W) bool
    mean: np.ndarray  # (H, W, 3) float32 weighted mean colour
    std: np.ndarray  # (H, W) float32 weighted std of contributing colours (mean over channels)
    count: np.ndarray  # (H, W) number of frames that contributed
    lon_c: float
    frames_used: int
    frames_skipped: int


class Builder:
    def __init__(self, width: int = 1920, height: int = 960, camera: Camera = Camera(), lon_c: float = 0.0):
        if width < 8 or height < 4:
            raise InputError(f"panorama size {width}x{height} is too small")
        self.W, self.H, self.cam, self.lon_c = width, height, camera, lon_c
        self.rays = equirect_rays(width, height, lon_c)
        self.acc = np.zeros((height, width, 5), np.float32)  # sum w r, w g, w b, w, w |c|^2 / 3
        self.count = np.zeros((height, width), np.uint16)
        self.wimg = feather(camera)
        self._src = np.empty((camera.height, camera.width, 5), np.float32)
        self._third = np.full(3, 1.0 / 3.0, np.float32)
        self.frames = 0
        # border samples of the image, for the footprint
        n = 16
        xs = np.linspace(0, camera.width - 1, n)
        ys = np.linspace(0, camera.height - 1, n)
        bx = np.r_[xs, xs, np.zeros(n), np.full(n, camera.width - 1.0)]
        by = np.r_[np.zeros(n), np.full(n, camera.height - 1.0), ys, ys]
        d = np.stack([(bx - camera.cx) / camera.fx, (by - camera.cy) / camera.fy, np.ones_like(bx)], axis=1)
        self.border_c = d / np.linalg.norm(d, axis=1, keepdims=True)

    def _footprint(self, R_wc: np.ndarray):
        """Row range and column ranges (wrapping) of the panorama pixels the frame can cover."""
        W, H = self.W, self.H
        d_w = self.border_c @ R_wc.T
        lon, lat = lonlat_of(d_w)
        u, v = equirect_uv(lon, lat, W, H, self.lon_c)
        axis = R_wc[:, 2]
        uc, _ = equirect_uv(*lonlat_of(axis), W, H, self.lon_c)
        du = (u - uc + W / 2) % W - W / 2
        v0, v1 = int(np.floor(v.min())) - 2, int(np.ceil(v.max())) + 3
        full = du.max() - du.min() > W / 2
        for pole in (1.0, -1.0):  # a pole inside the image: all longitudes, up to that pole's row
            pc = R_wc.T @ np.array([0.0, 0.0, pole])
            if pc[2] > 0:
                x, y = self.cam.fx * pc[0] / pc[2] + self.cam.cx, self.cam.fy * pc[1] / pc[2] + self.cam.cy
                if -1 <= x <= self.cam.width and -1 <= y <= self.cam.height:
                    full = True
                    v0, v1 = (0, v1) if pole > 0 else (v0, H)
        v0, v1 = max(0, v0), min(H, v1)
        if full:
            return v0, v1, [(0, W)]
        c0, c1 = int(np.floor(uc + du.min())) - 2, int(np.ceil(uc + du.max())) + 3
        if c1 - c0 >= W:
            return v0, v1, [(0, W)]
        c0m = c0 % W
        c1m = c0m + (c1 - c0)
        return v0, v1, ([(c0m, c1m)] if c1m <= W else [(c0m, W), (0, c1m - W)])

    def add(self, frame: np.ndarray, q_wb: np.ndarray) -> None:
        R_wc = (quat.to_matrix(q_wb) @ self.cam.R()).astype(np.float32)
        v0, v1, cols = self._footprint(R_wc)
        if v1 <= v0:
            return
        cam = self.cam
        # premultiplied channels (w r, w g, w b, w, w |c|^2 / 3): one bilinear remap samples them all
        f = frame.astype(np.float32)
        w = self.wimg
        src = self._src
        np.multiply(f, w[..., None], out=src[..., :3])
        src[..., 3] = w
        sq = cv2.multiply(f, f).reshape(-1, 3) @ self._third  # (|c|^2 / 3) without a strided reduce
        src[..., 4] = sq.reshape(w.shape) * w
        R_cw = np.ascontiguousarray(R_wc.T)
        for c0, c1 in cols:
            d_c = cv2.transform(np.ascontiguousarray(self.rays[v0:v1, c0:c1]), R_cw)  # world -> camera
            z = d_c[..., 2]
            inv = np.divide(1.0, z, out=np.zeros_like(z), where=z > 1e-3)
            mx = d_c[..., 0] * inv
            mx *= cam.fx
            mx += cam.cx
            my = d_c[..., 1] * inv
            my *= cam.fy
            my += cam.cy
            mx[inv == 0] = -10.0
            samp = cv2.remap(src, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            self.acc[v0:v1, c0:c1] += samp
            self.count[v0:v1, c0:c1] += samp[..., 3] > 0
        self.frames += 1

    def result(self, skipped: int = 0) -> Result:
        wsum = self.acc[..., 3]
        cov = wsum > 1e-6
        ws = np.where(cov, wsum, 1.0)
        mean = self.acc[..., :3] / ws[..., None]
        var = np.maximum(self.acc[..., 4] / ws - (mean * mean).mean(axis=-1), 0.0)
        img = np.where(cov[..., None], np.clip(mean + 0.5, 0, 255), 0).astype(np.uint8)
        return Result(image=img, coverage=cov, mean=mean, std=np.sqrt(var) * cov, count=self.count.copy(),
                      lon_c=self.lon_c, frames_used=self.frames, frames_skipped=skipped)


def orientations_at(track: Track, t_cam: np.ndarray, clock_offset_s: float = 0.0):
    """Body orientations at camera stamps t_cam; clock_offset_s = camera clock minus the track's clock (s). Frames
    outside the track are dropped."""
    t = t_cam - clock_offset_s
    ok = (t >= track.t_s[0]) & (t <= track.t_s[-1])
    q = np.full((len(t), 4), np.nan)
    if ok.any():
        q[ok] = quat.slerp(track.t_s, track.quat_wxyz, t[ok])
    return q, ok


def build(frames: np.ndarray, t_cam: np.ndarray, track: Track, width: int = 1920, height: int = 960,
          camera: Camera = Camera(), clock_offset_s: float = 0.0, lon_c: float | None = None) -> Result:
    """Panorama of ``frames`` (K, H, W, 3) uint8 at stamps t_cam oriented by ``track``.

    lon_c: longitude of the centre column; default the optical axis heading of the first used frame.
    """
    q, ok = orientations_at(track, t_cam, clock_offset_s)
    if not ok.any():
        raise InputError(f"{track.name or 'track'}: no camera frame lies inside the trajectory's time range")
    first = int(np.flatnonzero(ok)[0])
    if lon_c is None:
        lon_c = camera_heading(q[first], camera)
    b = Builder(width, height, camera, lon_c)
    for k in np.flatnonzero(ok):
        b.add(frames[k], q[k])
    return b.result(skipped=int((~ok).sum()))
