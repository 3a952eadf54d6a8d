"""Panorama building speed: frames per second into a W x H equirectangular panorama (single thread).

    python -m orientrack.benchmarks.studies.panorama_speed [--frames 600] [--width 1920] [--height 960] [--repeat 3]

Frames are rendered once from the procedural texture along a simulated trajectory (320x240, 60x45 deg);
the timed part is the whole build (orientation lookup, footprints, remaps, feathered accumulation).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numpy as np

from orientrack.benchmarks import sim
from orientrack.data.model import Track
from orientrack.panorama.build import build
from orientrack.panorama.render import camera_stamps, procedural_texture, render_frames


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.panorama_speed")
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--width", type=int, default=1920)
    ap.add_argument("--height", type=int, default=960)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args(argv)
    fps = 15.0
    spec = sim.SimSpec(duration_s=a.frames / fps + 1.0, rest_windows=())
    truth = sim.simulate(spec.clean(), seed=1)[4]
    track = Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz)
    t_cam = camera_stamps(truth.t_s[0] + 0.05, truth.t_s[-1] - 0.05, fps)[:a.frames]
    frames = render_frames(procedural_texture(), track, t_cam)
    build(frames[:20], t_cam[:20], track, a.width, a.height)  # warm-up
    best = np.inf
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        res = build(frames, t_cam, track, a.width, a.height)
        best = min(best, time.perf_counter() - t0)
    print(f"Command: `python -m orientrack.benchmarks.studies.panorama_speed {' '.join(argv if argv is not None else sys.argv[1:])}`")
    print(f"Machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    print(f"{len(frames)} frames 320x240 into {a.width}x{a.height}: {len(frames) / best:.0f} frames/s "
          f"(best of {a.repeat}: {best:.2f} s), coverage {res.coverage.mean():.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
