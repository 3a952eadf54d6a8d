"""Panorama: camera convention, equirectangular mapping, render -> stitch round trip, yaw errors, commands."""
import json

import numpy as np
import pytest

from conftest import SHORT
from orientrack.data import quat
from orientrack.benchmarks import sim
from orientrack.data.model import Track
from orientrack.panorama import quality
from orientrack.panorama.build import Result, build, camera_heading
from orientrack.panorama.camera import Camera, equirect_rays, equirect_uv, lonlat_of
from orientrack.panorama.render import camera_stamps, procedural_texture, render_frames


def test_camera_looks_along_body_x_with_image_up_along_body_z():
    cam = Camera()
    R = cam.R()
    assert np.allclose(R @ [0, 0, 1], [1, 0, 0])  # optical axis -> body x
    assert np.allclose(R @ [0, -1, 0], [0, 0, 1])  # image up (-y_cam) -> body z
    x, y, front = cam.project((R.T @ np.array([1.0, 0.0, 0.1])))  # a bit above the axis, in body coordinates
    assert front and abs(x - cam.cx) < 1e-9 and y < cam.cy
    x, y, _ = cam.project(R.T @ np.array([1.0, -0.1, 0.0]))  # body -y is image right
    assert x > cam.cx
    # field of view: a ray at half the horizontal FOV lands on the image edge
    d = R.T @ np.array([1.0, -np.tan(np.radians(30.0)), 0.0])
    assert cam.project(d)[0] == pytest.approx(cam.width - 0.5)


def test_equirectangular_rays_and_coordinates_agree():
    W, H = 64, 32
    rays = equirect_rays(W, H, lon_c=0.7)
    lon, lat = lonlat_of(rays.astype(float))
    u, v = equirect_uv(lon, lat, W, H, lon_c=0.7)
    uu, vv = np.meshgrid(np.arange(W), np.arange(H))
    assert np.allclose(u, uu, atol=1e-4) and np.allclose(v, vv, atol=1e-4)
    assert np.allclose(rays[0, W // 2], [0, 0, 1], atol=0.1)  # the top row looks up


@pytest.fixture(scope="module")
def stream():
    spec = SHORT.clean()
    truth = sim.simulate(spec, seed=3)[4]
    track = Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz)
    tex = procedural_texture(960, 480)
    t = camera_stamps(truth.t_s[0] + 0.1, truth.t_s[-1] - 0.1, 10.0)
    return tex, track, t, render_frames(tex, track, t)


def _as_result(img):
    return Result(image=img, coverage=np.ones(img.shape[:2], bool), mean=img.astype(np.float32), std=None,
                  count=None, lon_c=0.0, frames_used=0, frames_skipped=0)


def test_round_trip_reproduces_the_texture(stream):
    tex, track, t, frames = stream
    res = build(frames, t, track, 960, 480, lon_c=0.0)
    assert res.coverage.mean() > 0.15
    rmse, _ = quality.photometric_rmse(res, _as_result(tex))
    med, p90, n, _ = quality.patch_misalignment(res, _as_result(tex))
    assert rmse < 13.0, rmse  # bilinear resampling twice of a sharp texture: measured 10.9 here, 7.0 at 1920x960
    assert n > 10 and med < 0.1 and p90 < 0.3, (med, p90, n)


def test_camera_clock_offset_has_the_truth_offsets_sign(stream):
    """clock_offset_s = camera clock minus IMU clock (docs/conventions.md): frames stamped 0.3 s late in the camera
    clock, with that offset, give the orientations of the IMU-clock stamps."""
    from orientrack.panorama.build import orientations_at
    _, track, t, _ = stream
    t = t[(t > track.t_s[0] + 0.5) & (t < track.t_s[-1] - 0.5)]
    q_imu, _ = orientations_at(track, t)
    q_cam, ok = orientations_at(track, t + 0.3, clock_offset_s=0.3)
    assert ok.all() and np.allclose(q_cam, q_imu, atol=1e-12)


@pytest.mark.parametrize("yaw_deg", [2.0, 5.0])
def test_known_yaw_error_shows_as_that_misalignment(stream, yaw_deg):
    tex, track, t, frames = stream
    ref = build(frames, t, track, 960, 480, lon_c=0.0)
    off = Track(t_s=track.t_s, quat_wxyz=quat.mul(quat.yaw_quat(np.full(len(track), np.radians(yaw_deg))),
                                                   track.quat_wxyz))
    res = build(frames, t, off, 960, 480, lon_c=0.0)
    med, p90, n, arr = quality.patch_misalignment(res, ref)
    lat = np.radians(90.0 - (arr[:, 0] + 32) * 180.0 / 480)
    expect = yaw_deg * np.cos(lat)  # a yaw error moves the scene along parallels
    assert np.median(np.abs(arr[:, 2] - expect)) < 0.15 * yaw_deg
    # centred on each trajectory's own initial heading, a constant yaw offset cancels
    res_c = build(frames, t, off, 960, 480)
    ref_c = build(frames, t, track, 960, 480)
    assert quality.patch_misalignment(res_c, ref_c)[0] < 0.1


def test_drift_raises_the_consistency_score(stream):
    tex, track, t, frames = stream
    drift = np.radians(20.0) * (track.t_s - track.t_s[0]) / (track.t_s[-1] - track.t_s[0])
    bad = Track(t_s=track.t_s, quat_wxyz=quat.mul(quat.yaw_quat(drift), track.quat_wxyz))
    good = quality.consistency(build(frames, t, track, 960, 480))
    worse = quality.consistency(build(frames, t, bad, 960, 480))
    assert worse > 1.5 * good, (good, worse)


def test_centre_column_is_the_initial_heading(stream):
    tex, track, t, frames = stream
    res = build(frames, t, track, 960, 480)
    assert res.lon_c == pytest.approx(camera_heading(quat.slerp(track.t_s, track.quat_wxyz, t[:1])[0], Camera()))


@pytest.fixture(scope="module")
def cam_root(sim_root, tmp_path_factory):
    from orientrack.panorama.cli import panorama_main
    out = tmp_path_factory.mktemp("cams")
    assert panorama_main(["render", "--data-root", str(sim_root), "--dataset", "1", "--out", str(out),
                          "--calibration", "seed", "--fps", "8"]) == 0
    return out


def test_render_and_build_commands(sim_root, cam_root, tmp_path, capsys):
    from orientrack.panorama.cli import panorama_main
    cfg = tmp_path / "p.toml"
    cfg.write_text(f'[panorama]\ndata_root = "{sim_root}"\ncam_dir = "{cam_root / "cam"}"\ndataset = 1\n'
                   f'estimator = "ukf"\ncalibration = "seed"\nwidth = 480\nheight = 240\nout = "{tmp_path / "o"}"\n'
                   f'[estimators.ukf]\nacc_noise_m_s2 = 0.6\n')
    assert panorama_main(["build", "--config", str(cfg)]) == 0
    for f in ("panorama.png", "coverage.png", "metrics.json", "reference_vicon.png"):
        assert (tmp_path / "o" / f).is_file(), f
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert 0.0 <= m["scores"]["misalignment_median_deg"] < 10.0  # seed calibration on the simulated rig
    assert "misalignment_median_deg" in capsys.readouterr().out
    # flags override the file; an existing output is not overwritten
    assert panorama_main(["build", "--config", str(cfg), "--estimator", "vicon"]) == 2
    assert panorama_main(["build", "--config", str(cfg), "--estimator", "vicon", "--out", str(tmp_path / "v")]) == 0


def test_panorama_config_unknown_key(sim_root, tmp_path, capsys):
    from orientrack.panorama.cli import panorama_main
    cfg = tmp_path / "p.toml"
    cfg.write_text(f'[panorama]\ndata_root = "{sim_root}"\nwidht = 480\n')
    assert panorama_main(["build", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 2
    assert "unknown key 'widht'" in capsys.readouterr().err


def test_bench_builds_panoramas(sim_root, cam_root, tmp_path, capsys):
    from orientrack.benchmarks.cli import bench_main
    import shutil
    root = tmp_path / "root"
    shutil.copytree(sim_root, root)
    shutil.copytree(cam_root / "cam", root / "cam")
    out = tmp_path / "run"
    assert bench_main(["--dataset", "1", "--data-root", str(root), "--estimators", "gyro,ukf", "--panorama",
                       "--set", "panorama.estimator=best", "--no-plots", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    totals = {e: r["scores"]["total_rmse_deg"] for e, r in s["rows"][0]["results"].items()}
    best = min(totals, key=totals.get)  # best: the lowest total RMSE on that dataset
    assert "panoramas" in text and f"| 1 | {best} |" in text
    assert s["panorama"]["1"]["picked"] == best
    assert (out / "panorama" / f"dataset1_{best}.png").is_file() and (out / "panorama" / "dataset1_vicon.png").is_file()


