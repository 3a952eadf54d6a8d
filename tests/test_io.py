"""Readers and writers round-trip; bad files give one-line InputErrors that name the file."""
import numpy as np
import pytest
import scipy.io

from orientrack.benchmarks.metrics import score
from orientrack.data import quat
from orientrack.data.imu_csv import read_imu_csv, read_track, write_imu_csv, write_track
from orientrack.data.io import IMU_CSV_HEADER
from orientrack.data.mat import read_cam, read_imu_raw, read_vicon, truth_glitches, vicon_track, write_cam
from orientrack.data.roots import DataRoot
from orientrack.data.model import ImuSeq, InputError, Track, Vicon


def _track(n=50):
    rng = np.random.default_rng(1)
    return Track(t_s=1.4e9 + np.arange(n) * 0.01, quat_wxyz=quat.normalize(rng.normal(size=(n, 4))), name="t")


@pytest.mark.parametrize("suffix", [".tum", ".csv"])
def test_track_round_trip(tmp_path, suffix):
    tr = _track()
    write_track(tmp_path / f"a{suffix}", tr)
    back = read_track(tmp_path / f"a{suffix}")
    assert np.allclose(back.t_s, tr.t_s, atol=1e-6)
    assert np.allclose(np.abs(np.sum(back.quat_wxyz * tr.quat_wxyz, axis=1)), 1.0, atol=1e-8)


def test_tum_column_order(tmp_path):
    tr = Track(t_s=np.array([0.0, 1.0]), quat_wxyz=np.array([[1.0, 0, 0, 0], [0.0, 1, 0, 0]]))
    write_track(tmp_path / "a.tum", tr)
    rows = np.loadtxt(tmp_path / "a.tum")
    assert np.allclose(rows[0], [0, 0, 0, 0, 0, 0, 0, 1]) and np.allclose(rows[1, 4:], [1, 0, 0, 0])


def test_imu_csv_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    imu = ImuSeq(t_s=np.arange(30) * 0.002, gyr_rad_s=rng.normal(size=(30, 3)),
                 acc_m_s2=rng.normal(size=(30, 3)) + [0, 0, 9.81])
    write_imu_csv(tmp_path / "i.csv", imu)
    back = read_imu_csv(tmp_path / "i.csv")
    assert np.allclose(back.gyr_rad_s, imu.gyr_rad_s) and np.allclose(back.acc_m_s2, imu.acc_m_s2)
    assert back.rate_hz == pytest.approx(500.0)


def _si_rows(n=400, rate_hz=200.0):
    """(n, 7) rows of an SI recording: t_s, a turn about a tilted axis up to 8 rad/s, gravity plus noise (m/s^2)."""
    rng = np.random.default_rng(3)
    t = np.arange(n) / rate_hz
    gyr = np.outer(np.sin(t), [1.5, -1.0, 8.0]) + rng.normal(0, 0.01, (n, 3))
    acc = np.array([0.5, -0.3, 9.79]) + rng.normal(0, 0.05, (n, 3))
    return np.column_stack([t, gyr, acc])


def _write_rows(path, rows, encoding="utf-8"):
    lines = [IMU_CSV_HEADER] + [",".join(f"{v:.9g}" for v in r) for r in rows]
    path.write_text("\n".join(lines) + "\n", encoding=encoding)


def test_imu_csv_with_a_byte_order_mark_reads_as_without(tmp_path):
    """A spreadsheet's UTF-8 export starts with a byte-order mark; the file reads as the same file without it."""
    rows = _si_rows()
    _write_rows(tmp_path / "plain.csv", rows)
    _write_rows(tmp_path / "bom.csv", rows, encoding="utf-8-sig")
    assert (tmp_path / "bom.csv").read_bytes().startswith(b"\xef\xbb\xbf")
    a, b = read_imu_csv(tmp_path / "plain.csv"), read_imu_csv(tmp_path / "bom.csv")
    assert np.array_equal(a.t_s, b.t_s) and np.array_equal(a.gyr_rad_s, b.gyr_rad_s)
    assert np.array_equal(a.acc_m_s2, b.acc_m_s2)


@pytest.mark.parametrize("edit, match", [
    (lambda r: r * [1000, 1, 1, 1, 1, 1, 1], "median time step 5 s .* t_s must be seconds"),
    (lambda r: r * [1e6, 1, 1, 1, 1, 1, 1], "t_s must be seconds"),
    (lambda r: r / [1, 1, 1, 1, 9.80665, 9.80665, 9.80665], "median specific force 1.00 m/s.2.*in g: --acc-unit g"),
    (lambda r: r - [0, 0, 0, 0, 0.5, -0.3, 9.79], "with gravity in them"),
    (lambda r: r * [1, 1, 1, 1, 1000, 1000, 1000], "rows 2-401: specific force up to .*mg values"),
    (lambda r: r * [1, 57.3, 57.3, 57.3, 1, 1, 1], "rows .*: rates up to .*deg/s values"),
    (lambda r: (r * [1, 0.3, 0.3, 0.3, 1, 1, 1])[:, [0, 4, 5, 6, 1, 2, 3]],
     "median specific force 2.07 m/s.2.*gyro columns' median magnitude is 9.8.*swapped with the acc columns"),
])
def test_imu_csv_in_other_units_is_a_one_line_error(tmp_path, edit, match):
    """Stamps in ms or us, a specific force in g, in mg or without gravity, rates in deg/s, the gyro and acc columns
    swapped: each an InputError naming the file, the likely unit or mistake and where."""
    p = tmp_path / "i.csv"
    _write_rows(p, edit(_si_rows()))
    with pytest.raises(InputError, match=match) as e:
        read_imu_csv(p)
    assert str(p) in str(e.value) and "\n" not in str(e.value)


def test_rates_that_look_like_deg_s_are_noted(tmp_path):
    """Rates whose 99th percentile passes +/-2000 deg/s (34.9 rad/s), yet stay within any gyro's range, are read
    with a fault that asks whether they are deg/s; the same recording in rad/s has none."""
    rows = _si_rows()
    _write_rows(tmp_path / "rad.csv", rows)
    _write_rows(tmp_path / "slow_deg.csv", rows * [1, 20, 20, 20, 1, 1, 1])  # up to 160 "rad/s"
    assert read_imu_csv(tmp_path / "rad.csv").faults == ()
    (note,) = read_imu_csv(tmp_path / "slow_deg.csv").faults
    assert note.startswith("gyro rates reach ") and note.endswith("(34.9 rad/s): are they deg/s? (say so with --gyr-unit deg/s)")


def test_slow_rates_in_deg_s_are_told_by_the_accelerometer(tmp_path):
    """Slow rotation (up to 0.5 rad/s, 29 deg/s: under the 99th-percentile note's 2000 deg/s; 0.3 m/s^2 of linear
    acceleration) with its rates written in deg/s turns the gravity direction 57 times too far when read as rad/s:
    read with a fault that asks whether they are deg/s. The same recording in rad/s, and with its x and y rates
    swapped (a wrong channel map, not a unit: read as deg/s the rates explain none of the tilt changes), has none."""
    import dataclasses
    from orientrack.benchmarks import sim
    s = sim.simulate_si(dataclasses.replace(sim.BROAD_SPEC, max_rate_rad_s=0.5, lin_acc_m_s2=0.3))
    for name, gyr in (("rad", s.gyr_rad_s), ("deg", np.degrees(s.gyr_rad_s)), ("swapped", s.gyr_rad_s[:, [1, 0, 2]])):
        write_imu_csv(tmp_path / f"{name}.csv", ImuSeq(t_s=s.t_s, gyr_rad_s=gyr, acc_m_s2=s.acc_m_s2))
    assert read_imu_csv(tmp_path / "rad.csv").faults == () and read_imu_csv(tmp_path / "swapped.csv").faults == ()
    (note,) = read_imu_csv(tmp_path / "deg.csv").faults
    assert note.startswith("gyro rates match the accelerometer's tilt changes (median ")
    assert " as deg/s (median miss " in note and note.endswith(" deg): are they deg/s? (say so with --gyr-unit deg/s)")


def test_isolated_corrupt_samples_are_skipped_as_nan_samples_are(tmp_path):
    """A sample beyond any IMU's range (a corrupt value) is dropped and said so, as a NaN sample is: the recording
    reads as the one with NaN in those rows; three such samples in a row are an error naming their rows."""
    rows, nan = _si_rows(), _si_rows()
    rows[100, 2], rows[250, 6], rows[251, 1] = 1e30, -5e3, 1e3
    nan[[100, 250, 251], 1] = np.nan
    _write_rows(tmp_path / "corrupt.csv", rows)
    _write_rows(tmp_path / "nan.csv", nan)
    a, b = read_imu_csv(tmp_path / "corrupt.csv"), read_imu_csv(tmp_path / "nan.csv")
    assert len(a) == len(rows) - 3 and np.array_equal(a.t_s, b.t_s) and np.array_equal(a.acc_m_s2, b.acc_m_s2)
    assert a.faults == ("3 samples beyond 400 rad/s or 4000 m/s^2 (corrupt) skipped",)
    assert b.faults == ("3 NaN/inf samples skipped",)
    rows[252, 3] = -600.0
    _write_rows(tmp_path / "run.csv", rows)
    with pytest.raises(InputError, match=r"run.csv: rows 252-254: rates up to 1000,"):
        read_imu_csv(tmp_path / "run.csv")


def test_imu_csv_wrong_header(tmp_path):
    p = tmp_path / "i.csv"
    p.write_text("t,gx,gy,gz,ax,ay,az\n0,0,0,0,0,0,9.8\n")
    with pytest.raises(InputError, match="header"):
        read_imu_csv(p)


def test_cam_round_trip(tmp_path):
    fr = np.random.default_rng(0).integers(0, 255, size=(3, 240, 320, 3), dtype=np.uint8)
    write_cam(tmp_path / "cam1.mat", fr, np.array([1.0, 2.0, 3.0]))
    raw = scipy.io.loadmat(tmp_path / "cam1.mat")
    assert raw["cam"].shape == (240, 320, 3, 3) and raw["ts"].shape == (1, 3)
    back, t = read_cam(tmp_path / "cam1.mat")
    assert np.array_equal(back, fr) and np.allclose(t, [1, 2, 3])


def test_sim_root_reads(sim_root):
    root = DataRoot(sim_root)
    assert root.datasets() == [1, 2]
    raw = read_imu_raw(root.imu_path(1))
    assert raw.vals.shape[0] == 6
    gt, info = vicon_track(read_vicon(root.vicon_path(1)))
    assert info["nan_frames"] > 0 and abs(info["period_s"] - 0.01) < 1e-5


def test_vicon_stamp_regularisation_removes_jitter(sim_root):
    vic = read_vicon(DataRoot(sim_root).vicon_path(1))
    gt, info = vicon_track(vic)
    assert info["stamp_jitter_ms"] > 1.0
    k = np.round((gt.t_s - gt.t_s[0]) / info["period_s"])
    assert np.allclose(gt.t_s - gt.t_s[0], k * info["period_s"], atol=1e-6)


def _fast_turn(n=400, rate_deg_s=900.0):
    """Truth turning about a tilted axis at rate_deg_s (faster than any ESE650 motion), 100 Hz."""
    t = 1.4e9 + np.arange(n) * 0.01
    axis = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    return t, quat.exp(np.radians(rate_deg_s) * (t - t[0])[:, None] * axis)


def test_truth_glitch_is_dropped_and_fast_motion_kept():
    t, q = _fast_turn()
    bad, jumps = truth_glitches(t, q)
    assert not bad.any() and jumps.size == 0  # 9 deg per frame is motion, not a glitch
    swap = quat.exp(np.radians([15.0, 3.0, -4.0]))  # a marker swap displaces the body frame
    qg = q.copy()
    qg[120:165] = quat.mul(q[120:165], swap)
    bad, jumps = truth_glitches(t, qg)
    assert list(jumps) == [119, 164] and np.array_equal(np.flatnonzero(bad), np.arange(120, 165))
    gt, info = vicon_track(Vicon(t_s=t, R_wb=quat.to_matrix(qg), name="g"))
    assert info["glitch_frames"] == 45 and info["jumps"] == 2 and len(gt) == len(t) - 45
    assert info["glitch_intervals_s"] == [(1.2, 1.64)]
    clean = Track(t_s=t, quat_wxyz=q, name="clean")
    s_glitch = score(clean, vicon_track(Vicon(t_s=t, R_wb=quat.to_matrix(qg)), regularise=False)[0], skip_s=0.0)[0]
    s_raw = score(clean, Track(t_s=t, quat_wxyz=qg), skip_s=0.0)[0]
    assert s_glitch.total_rmse_deg < 1e-3 < 1.0 < s_raw.total_rmse_deg
    assert s_glitch.n_matched < s_raw.n_matched  # the stretch is a truth gap, not scored


def test_truth_jump_without_return_is_reported_not_dropped():
    t, q = _fast_turn()
    qg = q.copy()
    qg[200:] = quat.mul(q[200:], quat.exp(np.radians([20.0, 0.0, 0.0])))
    bad, jumps = truth_glitches(t, qg)
    assert list(jumps) == [199] and not bad.any()
    qg[320:] = q[320:]  # returns after 1.2 s: longer than max_glitch_s, so still kept
    bad, jumps = truth_glitches(t, qg)
    assert list(jumps) == [199, 319] and not bad.any()
    assert truth_glitches(t, qg, max_glitch_s=1.5)[0].sum() == 120


@pytest.mark.parametrize("content,match", [
    (None, "file not found"),
    (b"", "file is empty"),
    (b"not a mat file at all", "not a readable .mat file"),
])
def test_bad_mat_files(tmp_path, content, match):
    p = tmp_path / "imuRaw1.mat"
    if content is not None:
        p.write_bytes(content)
    with pytest.raises(InputError, match=match) as e:
        read_imu_raw(p)
    assert "\n" not in str(e.value) and str(p) in str(e.value)


def test_missing_key_and_wrong_shape(tmp_path):
    p = tmp_path / "imuRaw1.mat"
    scipy.io.savemat(p, {"valz": np.zeros((6, 10)), "ts": np.arange(10.0)[None]})
    with pytest.raises(InputError, match="missing variable 'vals'"):
        read_imu_raw(p)
    scipy.io.savemat(p, {"vals": np.zeros((5, 10)), "ts": np.arange(10.0)[None]})
    with pytest.raises(InputError, match="6xN"):
        read_imu_raw(p)
    scipy.io.savemat(p, {"vals": np.zeros((6, 10)), "ts": np.r_[0, 1, 1, 2, 3, 4, 5, 6, 7, 8.0][None]})
    with pytest.raises(InputError, match="duplicated"):
        read_imu_raw(p)


def test_ese650_vicon_glitch_found_where_it_is(shared_root):
    """ESE650 2's Vicon jumps 15.8 deg away and back (34.75-35.28 s of its clock, 54 frames); no other recording
    with truth has a frame step near 1000 deg/s (their fastest is 570 deg/s)."""
    root = DataRoot(shared_root)
    for n in range(1, 10):
        _, info = vicon_track(read_vicon(root.vicon_path(n)))
        if n == 2:
            assert info["jumps"] == 4 and info["glitch_frames"] == 54, info
            (a, b), = info["glitch_intervals_s"]
            assert abs(a - 34.75) < 0.02 and abs(b - 35.28) < 0.02
        else:
            assert info["jumps"] == 0 and info["glitch_frames"] == 0, (n, info)
