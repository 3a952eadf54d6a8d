"""Recordings as users have them: every reader (CSVs in other layouts and units, numpy arrays, a DataFrame, ROS 1 and
ROS 2 bags, an ASL/EuRoC folder) yields the SI CSV's samples, and track gives the same track on each."""
import json
from pathlib import Path

import numpy as np
import pytest

from orientrack.benchmarks import sim
from orientrack.benchmarks.cli import bench_main, score_main, track_main
from orientrack.data import quat
from orientrack.data.imu_csv import read_imu_csv, read_track
from orientrack.data.inputs import read_imu, read_truth
from orientrack.data.model import InputError
from orientrack.data.table import TableSpec

pytest.importorskip("rosbags")
from rosbags.rosbag1 import Writer as Writer1  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

R_BS = quat.to_matrix(quat.exp(np.array([0.3, -0.2, 1.1])))  # the IMU's mounting in the body frame of the ASL folder


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    """The example recording as an SI CSV, its samples and its truth."""
    d = tmp_path_factory.mktemp("rec")
    path = sim.write_example(d)
    return path, read_imu_csv(path), read_track(path.with_suffix(".truth.csv"))


def _same(a, b, atol=1e-9):
    assert len(a) == len(b)
    for x, y in ((a.t_s, b.t_s), (a.gyr_rad_s, b.gyr_rad_s), (a.acc_m_s2, b.acc_m_s2)):
        np.testing.assert_allclose(x, y, atol=atol, rtol=0)


def _write_table(path, header, rows, delimiter=",", before=""):
    with open(path, "w") as f:
        f.write(before + delimiter.join(header) + "\n")
        for r in rows:
            f.write(delimiter.join(repr(float(x)) for x in r) + "\n")
    return path


def _ns(t):
    return np.round(np.asarray(t) * 1e9).astype(np.int64)


def write_bag(path, imu, truth, version):
    """imu's samples as sensor_msgs/Imu on /imu/data and truth as PoseStamped on /vicon/pose (plus an Odometry
    topic and an unrelated String topic): a ROS 1 .bag, or a rosbag2 folder (sqlite3, or mcap with ``.mcap``)."""
    ts = get_typestore(Stores.ROS1_NOETIC if version == 1 else Stores.ROS2_HUMBLE)
    T = ts.types

    def header(ns):
        kw = {"seq": 0} if version == 1 else {}
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=int(ns // 10**9),
                                                                            nanosec=int(ns % 10**9)),
                                        frame_id="imu", **kw)

    def vec(v):
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def q(v):
        return T["geometry_msgs/msg/Quaternion"](w=float(v[0]), x=float(v[1]), y=float(v[2]), z=float(v[3]))
    ser = ts.serialize_ros1 if version == 1 else ts.serialize_cdr
    if version == 1:
        w = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if str(path).endswith("mcap") else StoragePlugin.SQLITE3
        w = Writer2(path, version=9, storage_plugin=plugin)
    with w:
        ci = w.add_connection("/imu/data", "sensor_msgs/msg/Imu", typestore=ts)
        cp = w.add_connection("/vicon/pose", "geometry_msgs/msg/PoseStamped", typestore=ts)
        cs = w.add_connection("/note", "std_msgs/msg/String", typestore=ts)
        w.write(cs, 1, ser(T["std_msgs/msg/String"](data="hello"), "std_msgs/msg/String"))
        zero = np.zeros(9)
        for ns, g, a in zip(_ns(imu.t_s), imu.gyr_rad_s, imu.acc_m_s2):
            m = T["sensor_msgs/msg/Imu"](header=header(ns), orientation=q([1, 0, 0, 0]), orientation_covariance=zero,
                                        angular_velocity=vec(g), angular_velocity_covariance=zero,
                                        linear_acceleration=vec(a), linear_acceleration_covariance=zero)
            w.write(ci, int(ns) + 1000, ser(m, "sensor_msgs/msg/Imu"))
        for ns, qq in zip(_ns(truth.t_s), truth.quat_wxyz):
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                                               orientation=q(qq))
            m = T["geometry_msgs/msg/PoseStamped"](header=header(ns), pose=pose)
            w.write(cp, int(ns) + 2000, ser(m, "geometry_msgs/msg/PoseStamped"))
    return path


def write_asl(root, imu, truth, imu_yaml=True):
    """An ASL/EuRoC dataset folder: mav0/imu0 with the samples in the IMU frame and (imu_yaml) its sensor.yaml T_BS
    (R_BS), mav0/state_groundtruth_estimate0 with the body frame's orientation R_WS R_BS^T."""
    m = Path(root) / "mav0"
    (m / "imu0").mkdir(parents=True)
    rows = np.column_stack([_ns(imu.t_s), imu.gyr_rad_s, imu.acc_m_s2])
    with open(m / "imu0" / "data.csv", "w") as f:
        f.write("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
                "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n")
        for r in rows:
            f.write(f"{int(r[0])}," + ",".join(repr(float(x)) for x in r[1:]) + "\n")
    if imu_yaml:
        T = np.eye(4)
        T[:3, :3] = R_BS
        (m / "imu0" / "sensor.yaml").write_text("sensor_type: imu\nT_BS:\n  cols: 4\n  rows: 4\n  data: [" +
                                                ", ".join(repr(float(x)) for x in T.ravel()) + "]\n")
    gt = m / "state_groundtruth_estimate0"
    gt.mkdir()
    q_wb = quat.mul(truth.quat_wxyz, np.broadcast_to(quat.conj(quat.from_matrix(R_BS)), truth.quat_wxyz.shape))
    with open(gt / "data.csv", "w") as f:
        f.write("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z []\n")
        for ns, qq in zip(_ns(truth.t_s), q_wb):
            f.write(f"{int(ns)},0.0,0.0,0.0," + ",".join(repr(float(x)) for x in qq) + "\n")
    return m


def test_csvs_in_their_own_layouts_and_units_read_as_the_si_csv(rec, tmp_path):
    path, ref, _ = rec
    g, a, t = ref.gyr_rad_s, ref.acc_m_s2, ref.t_s
    semi = _write_table(tmp_path / "semi.csv", ["stamp_ms", "ax", "ay", "az", "gy", "gx", "gz"],
                        np.column_stack([t * 1e3, a / 9.80665, -np.degrees(g[:, 1]), np.degrees(g[:, 0]),
                                         np.degrees(g[:, 2])]), ";", before="logger v2, 2026\n")
    _same(read_imu(semi, TableSpec(time="stamp_ms", gyr=("gx", "-gy", "gz"), acc=("ax", "ay", "az"),
                                   time_unit="ms", gyr_unit="deg/s", acc_unit="g", skip_rows=1)), ref)
    bare = _write_table(tmp_path / "bare.csv", ["idx", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"],
                        np.column_stack([np.arange(len(t)), a, g]))
    _same(read_imu(bare, {"time": None, "rate_hz": 100.0, "gyr": "4,5,6", "acc": "1,2,3"}), ref)
    units = _write_table(tmp_path / "units.csv", ["#timestamp [us]", "w_x [rad s^-1]", "w_y [rad s^-1]",
                                                  "w_z [rad s^-1]", "a_x [m s^-2]", "a_y [m s^-2]", "a_z [m s^-2]"],
                         np.column_stack([t * 1e6, g, a]), "\t")
    _same(read_imu(units, TableSpec(time="timestamp", gyr=("w_x", "w_y", "w_z"), acc=("a_x", "a_y", "a_z"),
                                    time_unit="us")), ref)
    # an IMU slower than its logger: every third row repeats the one before (in motion), noted and dropped
    rows = np.column_stack([t, g, a])
    held = rows.copy()
    held[2::3, 1:] = held[1::3, 1:][:len(held[2::3])]
    x = read_imu(_write_table(tmp_path / "held.csv", ["t_s", "gx", "gy", "gz", "ax", "ay", "az"], held),
                 TableSpec(gyr=("gx", "gy", "gz"), acc=("ax", "ay", "az")))
    assert any("repeat the sample before them" in f for f in x.faults) and len(x) < 0.7 * len(ref)


def test_arrays_and_a_dataframe_read_as_the_si_csv(rec):
    _, ref, _ = rec
    _same(read_imu(None, gyr=np.degrees(ref.gyr_rad_s), acc=ref.acc_m_s2 / 9.80665, t=ref.t_s * 1e9,
                   gyr_unit="deg/s", acc_unit="g", time_unit="ns"), ref)
    pd = pytest.importorskip("pandas")
    df = pd.DataFrame({"time": ref.t_s, **{f"g{c}": ref.gyr_rad_s[:, i] for i, c in enumerate("xyz")},
                       **{f"a{c}": ref.acc_m_s2[:, i] for i, c in enumerate("xyz")}})
    _same(read_imu(df, {"time": "time", "gyr": "gx,gy,gz", "acc": "ax,ay,az"}), ref)


@pytest.mark.parametrize("version, name", [(1, "rec.bag"), (2, "rec_ros2"), (2, "rec_mcap")])
def test_bags_read_as_the_si_csv_with_their_truth(rec, tmp_path, version, name):
    _, ref, truth = rec
    b = write_bag(tmp_path / name, ref, truth, version)
    _same(read_imu(b), ref)
    _same(read_imu(b, topic="/imu/data"), ref)
    gt = read_truth(b)
    np.testing.assert_allclose(gt.t_s, truth.t_s, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.abs(np.sum(gt.quat_wxyz * truth.quat_wxyz, axis=1)), 1.0, atol=1e-12)


def test_an_asl_folder_reads_as_the_si_csv_and_its_truth_is_the_imu_s(rec, tmp_path, capsys):
    _, ref, truth = rec
    m = write_asl(tmp_path / "seq", ref, truth)
    for p in (m, m.parent, m / "imu0", m / "imu0" / "data.csv"):
        _same(read_imu(p), ref)
    gt = read_truth(m)  # the body's orientation carried to the IMU's through T_BS
    np.testing.assert_allclose(np.abs(np.sum(gt.quat_wxyz * truth.quat_wxyz, axis=1)), 1.0, atol=1e-9)
    assert gt.info["assumed"] == []
    bare = write_asl(tmp_path / "bare", ref, truth, imu_yaml=False)
    assert "no imu0/sensor.yaml" in read_truth(bare).info["assumed"][0]
    assert track_main([str(m), "--out", str(tmp_path / "t.tum"), "--truth", str(m), "--estimator", "ukf"]) == 0
    assert "assumed" not in capsys.readouterr().out
    assert track_main([str(bare), "--out", str(tmp_path / "u.tum"), "--truth", str(bare), "--estimator", "ukf"]) == 0
    assert "truth frames assumed: no imu0/sensor.yaml" in capsys.readouterr().out


def test_track_gives_the_same_track_on_every_input(rec, tmp_path):
    path, ref, truth = rec
    g, a, t = ref.gyr_rad_s, ref.acc_m_s2, ref.t_s
    semi = _write_table(tmp_path / "semi.csv", ["ms", "gx", "gy", "gz", "ax", "ay", "az"],
                        np.column_stack([t * 1e3, np.degrees(g), a / 9.80665]), ";")
    inputs = [[str(write_bag(tmp_path / "r.bag", ref, truth, 1))], [str(write_bag(tmp_path / "r2", ref, truth, 2))],
              [str(write_asl(tmp_path / "seq", ref, truth))],
              [str(semi), "--time", "ms", "--time-unit", "ms", "--gyr", "gx,gy,gz", "--gyr-unit", "deg/s",
               "--acc", "ax,ay,az", "--acc-unit", "g"]]
    assert track_main([str(path), "--out", str(tmp_path / "si.tum")]) == 0
    want = read_track(tmp_path / "si.tum")
    for k, args in enumerate(inputs):
        out = tmp_path / f"{k}.tum"
        assert track_main([*args, "--out", str(out)]) == 0, args
        got = read_track(out)
        np.testing.assert_allclose(got.t_s, want.t_s, atol=1e-9, rtol=0)
        np.testing.assert_allclose(np.abs(np.sum(got.quat_wxyz * want.quat_wxyz, axis=1)), 1.0, atol=1e-9)


def test_a_track_written_as_a_bag_plays_back_as_the_track(rec, tmp_path, capsys):
    path, _, truth = rec
    out = tmp_path / "track.bag"
    assert track_main([str(path), "--out", str(out), "--estimator", "ukf"]) == 0
    assert track_main([str(path), "--out", str(tmp_path / "track.tum"), "--estimator", "ukf"]) == 0
    back, want = read_truth(out, "/orientrack/pose"), read_track(tmp_path / "track.tum")
    np.testing.assert_allclose(back.t_s, want.t_s, atol=1e-9, rtol=0)
    np.testing.assert_allclose(back.quat_wxyz, want.quat_wxyz, atol=1e-9)
    assert track_main([str(path), "--out", str(out), "--estimator", "ukf"]) == 2  # exists: nothing overwritten
    assert "exists already" in capsys.readouterr().err
    assert score_main([str(tmp_path / "track.tum"), "--truth", str(out)]) == 0


def test_bench_over_a_folder_of_asl_sequences(rec, tmp_path, capsys):
    _, ref, truth = rec
    root = tmp_path / "asl"
    for name in ("MH_01", "MH_02"):
        write_asl(root / name, ref, truth)
    assert bench_main(["--all-datasets", "--data-root", str(root), "--estimators", "gyro,ukf", "--no-plots",
                       "--out", str(tmp_path / "run")]) == 0
    out = capsys.readouterr().out
    assert "ASL datasets [1, 2]" in out and "MH_02" in out
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert all(r["has_gt"] and r["results"]["ukf"]["scores"]["total_rmse_deg"] < 5.0 for r in s["rows"])


@pytest.mark.parametrize("make, args, message", [
    (lambda d, r, t: write_bag(d / "n.bag", r, t, 1), ["--topic", "/vicon/pose"],
     "topic /vicon/pose is geometry_msgs/msg/PoseStamped, not sensor_msgs/msg/Imu"),
    (lambda d, r, t: write_bag(d / "n.bag", r, t, 1), ["--topic", "/nope"], "no topic /nope (topics: "),
    (lambda d, r, t: write_bag(d / "n.bag", r, t, 1), ["--truth", "{src}", "--truth-topic", "/x"], "no topic /x"),
    (lambda d, r, t: (d / "junk.bag").write_text("not a bag") and d / "junk.bag", [], "not a readable ROS bag"),
    (lambda d, r, t: (d / "empty").mkdir() or d / "empty", [], "not found, or not an IMU input"),
    (lambda d, r, t: _write_table(d / "x.csv", ["t", "a", "b"], [[0, 1, 2]]), ["--gyr", "a,b,c", "--acc", "a,b,c",
                                                                               "--time", "t"], "no gyr z column 'c'"),
    (lambda d, r, t: _write_table(d / "x.csv", ["t", "a", "b"], [[0, 1, 2]]), ["--acc-unit", "mg"],
     "input acc_unit 'mg': one of m/s^2, g"),
])
def test_bad_inputs_are_one_line_errors_and_nothing_is_written(rec, tmp_path, capsys, make, args, message):
    _, ref, truth = rec
    src = make(tmp_path, ref, truth)
    args = [x.replace("{src}", str(src)) for x in args]
    out = tmp_path / "o.tum"
    assert track_main([str(src), "--out", str(out), "--estimator", "ukf", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_a_bag_without_an_imu_topic_lists_its_topics(rec, tmp_path):
    _, ref, truth = rec
    b = write_bag(tmp_path / "one.bag", ref, truth, 1)
    with pytest.raises(InputError, match=r"no sensor_msgs/Imu topic .*topics: /note \(std_msgs/msg/String\)"):
        read_imu(write_bag_without_imu(tmp_path / "none.bag"))
    assert read_imu(b).name == "one"


def write_bag_without_imu(path):
    ts = get_typestore(Stores.ROS1_NOETIC)
    with Writer1(path) as w:
        c = w.add_connection("/note", "std_msgs/msg/String", typestore=ts)
        w.write(c, 1, ts.serialize_ros1(ts.types["std_msgs/msg/String"](data="x"), "std_msgs/msg/String"))
    return path


def test_an_input_table_in_a_config_reads_a_folder_of_csvs_in_their_own_layout(rec, tmp_path, capsys):
    """[input] describes every CSV of a bench folder (and track's file); the flags override it; an unknown key or a
    table for recordings that say their own layout is a one-line error."""
    path, ref, truth = rec
    d = tmp_path / "mine"
    d.mkdir()
    rows = np.column_stack([ref.t_s * 1e3, np.degrees(ref.gyr_rad_s), ref.acc_m_s2])
    for k in (1, 2):
        _write_table(d / f"0{k}_take.csv", ["ms", "gx", "gy", "gz", "ax", "ay", "az"], rows, ";")
        (d / f"0{k}_take.truth.csv").write_text(path.with_suffix(".truth.csv").read_text())
    cfg = tmp_path / "c.toml"
    cfg.write_text('[input]\ntime = "ms"\ntime_unit = "ms"\ngyr = ["gx", "gy", "gz"]\ngyr_unit = "deg/s"\n'
                   'acc = ["ax", "ay", "az"]\n')
    assert bench_main(["--all-datasets", "--data-root", str(d), "--config", str(cfg), "--estimators", "ukf",
                       "--no-plots", "--out", str(tmp_path / "run")]) == 0
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [r["has_gt"] for r in s["rows"]] == [True, True]
    assert track_main([str(d / "01_take.csv"), "--config", str(cfg), "--out", str(tmp_path / "a.tum")]) == 0
    assert track_main([str(path), "--out", str(tmp_path / "b.tum")]) == 0
    np.testing.assert_allclose(read_track(tmp_path / "a.tum").quat_wxyz, read_track(tmp_path / "b.tum").quat_wxyz,
                               atol=1e-9)
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_text('[input]\ngyro_unit = "deg/s"\n')
    assert track_main([str(path), "--config", str(bad), "--out", str(tmp_path / "c.tum")]) == 2
    assert "unknown key(s) gyro_unit" in capsys.readouterr().err
    assert bench_main(["--all-datasets", "--config", str(cfg), "--estimators", "gyro", "--no-plots",
                       "--out", str(tmp_path / "sim")]) == 2
    assert "an [input] table describes CSV recordings" in capsys.readouterr().err
    assert not (tmp_path / "sim").exists()
