"""Property-based: malformed input to every reader and every command fails clearly and leaves nothing behind.

Each generated case asserts: the reader raises InputError with a one-line message naming the file, or the
command returns exit code 2 with exactly one line on stderr, no traceback, and no output file or folder.
The number of cases run is printed at the end of the test session (conftest.py).
"""
import io
import re
import tempfile
from pathlib import Path

import numpy as np
import pytest
import scipy.io
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from orientrack import estimators
from orientrack.data import config
from orientrack.benchmarks.cli import bench_main, track_main
from orientrack.calibration import model as cm
from orientrack.calibration.cli import calibrate_main
from conftest import CASES
from orientrack.data.imu_csv import read_imu_csv, read_track
from orientrack.data.io import IMU_CSV_HEADER
from orientrack.data.mat import read_cam, read_imu_raw, read_vicon
from orientrack.data.model import InputError
from orientrack.panorama.cli import panorama_main

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
N = 200


def _valid_imu(n=N):
    rng = np.random.default_rng(0)
    vals = np.vstack([rng.normal(511, 0.4, n), rng.normal(501, 0.4, n), rng.normal(605, 0.4, n),
                      rng.normal(370, 0.5, n), rng.normal(374, 0.5, n), rng.normal(375, 0.5, n)]).round()
    return {"vals": vals.astype(np.uint16), "ts": (1.3e9 + np.arange(n) * 0.01)[None]}


def _valid_vicon(n=N):
    R = np.repeat(np.eye(3)[:, :, None], n, axis=2)
    return {"rots": R, "ts": (1.3e9 + np.arange(n) * 0.01)[None]}


def _valid_cam(k=3):
    return {"cam": np.zeros((240, 320, 3, k), np.uint8), "ts": (1.3e9 + np.arange(k) * 0.1)[None]}


MAT_MUTATIONS = ["drop_key", "rename_key", "wrong_rows", "flat", "ts_len", "ts_backwards", "ts_duplicate",
                 "ts_nan", "strings", "empty_file", "truncated", "random_bytes", "all_nan", "one_sample"]


def _mutate_mat(d: dict, main: str, kind: str, rng: np.random.Generator, path: Path) -> None:
    d = {k: np.array(v) for k, v in d.items()}
    if kind in ("empty_file", "truncated", "random_bytes"):
        if kind == "empty_file":
            path.write_bytes(b"")
        elif kind == "random_bytes":
            path.write_bytes(rng.bytes(int(rng.integers(1, 4000))))
        else:
            buf = io.BytesIO()
            scipy.io.savemat(buf, d)
            b = buf.getvalue()
            path.write_bytes(b[:int(rng.integers(1, max(2, len(b) // 2)))])
        return
    if kind == "drop_key":
        d.pop(rng.choice(sorted(d)))
    elif kind == "rename_key":
        k = rng.choice(sorted(d))
        d[k + "_x"] = d.pop(k)
    elif kind == "wrong_rows":
        a = d[main]
        d[main] = a[:int(rng.integers(1, a.shape[0]))] if a.ndim == 2 else a[:, :, :0]
    elif kind == "flat":
        d[main] = d[main].ravel()
    elif kind == "ts_len":
        d["ts"] = d["ts"][:, :-int(rng.integers(1, 3))]
    elif kind == "ts_backwards":
        t = d["ts"].astype(float).copy()
        i = int(rng.integers(1, t.shape[1]))
        t[0, i] = t[0, i - 1] - rng.uniform(0.001, 1.0)
        d["ts"] = t
    elif kind == "ts_duplicate":
        t = d["ts"].astype(float).copy()
        i = int(rng.integers(1, t.shape[1]))
        t[0, i] = t[0, i - 1]
        d["ts"] = t
    elif kind == "ts_nan":
        t = d["ts"].astype(float).copy()
        t[0, int(rng.integers(0, t.shape[1]))] = np.nan
        d["ts"] = t
    elif kind == "strings":
        d[main] = np.array(["not", "numbers"])
    elif kind == "all_nan":
        d[main] = np.full(d[main].shape, np.nan)
    elif kind == "one_sample":
        a = d[main]
        d[main] = a[..., :1]
        d["ts"] = d["ts"][:, :1]
    scipy.io.savemat(path, d)


def _one_line_error(capsys, rc, forbidden_paths):
    err = capsys.readouterr().err
    assert rc == 2, (rc, err)
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for p in forbidden_paths:
        assert not Path(p).exists(), f"{p} was left behind"


@settings(max_examples=80, **SETTINGS)
@given(kind=st.sampled_from(MAT_MUTATIONS), which=st.sampled_from(["imu", "vicon", "cam"]), seed=st.integers(0, 10**6))
def test_mat_readers_reject_malformed_files(kind, which, seed):
    CASES["readers"] += 1
    rng = np.random.default_rng(seed)
    if which == "cam" and kind == "all_nan":
        kind = "strings"
    base, main, reader = {"imu": (_valid_imu(), "vals", read_imu_raw), "vicon": (_valid_vicon(), "rots", read_vicon),
                          "cam": (_valid_cam(), "cam", read_cam)}[which]
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"{which}.mat"
        _mutate_mat(base, main, kind, rng, p)
        if which == "imu" and kind == "all_nan":  # readable; the calibration refuses it
            from orientrack.calibration import pipeline
            with pytest.raises(InputError) as e:
                pipeline.calibrate_raw(read_imu_raw(p), cm.SEED)
        else:
            with pytest.raises(InputError) as e:
                reader(p)
            assert str(p) in str(e.value)
        assert "\n" not in str(e.value)


CSV_MUTATIONS = ["header", "garbage_cell", "columns", "backwards", "empty", "only_header", "mostly_nan", "binary"]


def _bad_csv(kind: str, rng, path: Path) -> None:
    n = 50
    t = np.arange(n) * 0.01
    rows = np.column_stack([t, np.zeros((n, 3)), np.tile([0, 0, 9.81], (n, 1))])
    header = IMU_CSV_HEADER
    if kind == "header":
        parts = header.split(",")
        i = int(rng.integers(0, len(parts)))
        parts[i] = parts[i] + "x" if rng.random() < 0.5 else parts[i].upper()
        header = ",".join(parts) if rng.random() < 0.8 else header.replace(",", ";")
    body = "\n".join(",".join(f"{x:.6f}" for x in r) for r in rows)
    if kind == "garbage_cell":
        lines = body.split("\n")
        i = int(rng.integers(0, n))
        cells = lines[i].split(",")
        cells[int(rng.integers(0, 7))] = rng.choice(["abc", "", "1..2", "--"])
        lines[i] = ",".join(cells)
        body = "\n".join(lines)
    elif kind == "columns":
        body = "\n".join(",".join(f"{x:.6f}" for x in r[:int(rng.integers(1, 7))]) for r in rows)
    elif kind == "backwards":
        rows[int(rng.integers(1, n)), 0] = -1.0
        body = "\n".join(",".join(f"{x:.6f}" for x in r) for r in rows)
    elif kind == "mostly_nan":
        rows[: int(0.8 * n), 1] = np.nan
        body = "\n".join(",".join(f"{x:.6f}" for x in r) for r in rows)
    text = {"empty": "", "only_header": header + "\n"}.get(kind, header + "\n" + body + "\n")
    if kind == "binary":
        path.write_bytes(rng.bytes(200) + b"\xff\xfe")
    else:
        path.write_text(text)


@settings(max_examples=60, **SETTINGS)
@given(kind=st.sampled_from(CSV_MUTATIONS), seed=st.integers(0, 10**6))
def test_csv_reader_rejects_malformed_files(kind, seed):
    CASES["readers"] += 1
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "imu.csv"
        _bad_csv(kind, np.random.default_rng(seed), p)
        with pytest.raises(InputError) as e:
            read_imu_csv(p)
        assert str(p) in str(e.value) and "\n" not in str(e.value)


@settings(max_examples=40, **SETTINGS)
@given(text=st.one_of(st.text(max_size=200), st.just("1 2 3\n"), st.just("0 0 0 0 0 0 0 x\n"),
                      st.just("1 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n")),
       suffix=st.sampled_from([".tum", ".csv", ".txt"]))
def test_track_reader_rejects_malformed_files(text, suffix):
    CASES["readers"] += 1
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / f"t{suffix}"
        p.write_text(text)
        try:
            read_track(p)
        except InputError as e:
            assert "\n" not in str(e)
        # (a text that happens to be a valid track is fine; a traceback-producing one is not)


KNOWN_BENCH = set(config.DEFAULTS["bench"])


@settings(max_examples=60, **SETTINGS)
@given(key=st.from_regex(r"[a-z][a-z_]{0,12}", fullmatch=True), value=st.sampled_from(["1", '"x"', "true", "[1]"]),
       section=st.sampled_from(["bench", "estimators.ukf", "estimators.smoother", "nope"]),
       broken=st.booleans())
def test_config_rejects_unknown_keys_and_bad_toml(key, value, section, broken):
    CASES["readers"] += 1
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "c.toml"
        if broken:
            p.write_text(f"[{section}\n{key} = = {value}\n")
        else:
            if section == "bench" and key in KNOWN_BENCH:
                key = key + "_zz"
            if section.startswith("estimators"):
                key = key + "_zz"
            p.write_text(f"[{section}]\n{key} = {value}\n")
        with pytest.raises(InputError) as e:
            estimators.load_config(str(p))
        assert "\n" not in str(e.value)
        if not broken:
            assert (key in str(e.value)) or ("nope" in str(e.value))


@pytest.mark.parametrize("section, key", [(s, k) for s, k, *_ in config._RANGES])
def test_config_numbers_out_of_range_are_one_line_errors(section, key):
    """Every [bench] and [panorama] number with a range: just past either bound an error naming the key and the
    range, at a bound where the bound is allowed, and its default within."""
    _, _, low, low_open, high, high_open = next(r for r in config._RANGES if r[:2] == (section, key))
    kind = type(config.DEFAULTS[section][key])
    step = 1 if kind is int else 1e-6
    cases = [(low if low_open else low - step, False), (low, not low_open)]
    if high is not None:
        cases += [(high if high_open else high + step, False), (high, not high_open)]
    text = config._range_text(low, low_open, high, high_open)
    for v, allowed in cases:
        if allowed:
            assert estimators.load_config(None, {section: {key: kind(v)}})[section][key] == v
            continue
        with pytest.raises(InputError, match=rf"^\[{section}\] {key} must be {re.escape(text)}, got") as e:
            estimators.load_config(None, {section: {key: kind(v)}})
        assert "\n" not in str(e.value)
    estimators.load_config(None, {section: {key: config.DEFAULTS[section][key]}})


@settings(max_examples=30, **SETTINGS)
@given(key=st.from_regex(r"[a-z]{3,10}", fullmatch=True), broken=st.booleans())
def test_rig_calibration_rejects_unknown_keys(key, broken):
    CASES["readers"] += 1
    text = cm.SEED.to_toml() + (f"\n{key}_q = 1\n" if not broken else "\n= broken\n")
    if not broken:  # the [source] table swallows keys after it: put the unknown key at the top
        text = f"{key}_q = 1\n" + cm.SEED.to_toml()
    with pytest.raises(InputError):
        cm.RigCalibration.from_toml_text(text, "rig.toml")


# ------------------------------------------------------------------ commands

@settings(max_examples=40, **SETTINGS)
@given(kind=st.sampled_from(MAT_MUTATIONS + ["csv:" + k for k in CSV_MUTATIONS]), seed=st.integers(0, 10**6),
       out_suffix=st.sampled_from([".tum", ".csv"]))
def test_track_command(capsys, kind, seed, out_suffix):
    CASES["commands"] += 1
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        if kind.startswith("csv:"):
            src = Path(d) / "imu.csv"
            _bad_csv(kind[4:], rng, src)
        else:
            src = Path(d) / "imuRaw1.mat"
            _mutate_mat(_valid_imu(), "vals", kind, rng, src)
        out = Path(d) / f"out{out_suffix}"
        rc = track_main([str(src), "--estimator", "gyro", "--calibration", "seed", "--out", str(out)])
        _one_line_error(capsys, rc, [out])


def _root_with(d: Path, imu=None, vicon=None, cam=None):
    for sub in ("imu", "vicon", "cam"):
        (d / sub).mkdir(parents=True, exist_ok=True)
    scipy.io.savemat(d / "imu" / "imuRaw1.mat", imu or _valid_imu(600))
    scipy.io.savemat(d / "vicon" / "viconRot1.mat", vicon or _valid_vicon(600))
    return d


@settings(max_examples=30, **SETTINGS)
@given(kind=st.sampled_from(MAT_MUTATIONS), which=st.sampled_from(["imu", "vicon"]), seed=st.integers(0, 10**6))
def test_bench_command(capsys, kind, which, seed):
    CASES["commands"] += 1
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        root = _root_with(Path(d) / "root")
        target = root / ("imu/imuRaw1.mat" if which == "imu" else "vicon/viconRot1.mat")
        _mutate_mat(_valid_imu(600) if which == "imu" else _valid_vicon(600), "vals" if which == "imu" else "rots",
                    kind, rng, target)
        out = Path(d) / "run"
        rc = bench_main(["--all-datasets", "--data-root", str(root), "--estimators", "gyro", "--no-plots",
                         "--out", str(out)])
        _one_line_error(capsys, rc, [out])


@settings(max_examples=20, **SETTINGS)
@given(kind=st.sampled_from(MAT_MUTATIONS), seed=st.integers(0, 10**6))
def test_calibrate_command(capsys, kind, seed):
    CASES["commands"] += 1
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        root = _root_with(Path(d) / "root")
        _mutate_mat(_valid_vicon(600), "rots", kind, rng, root / "vicon" / "viconRot1.mat")
        out = Path(d) / "rig.toml"
        rc = calibrate_main(["fit", "--data-root", str(root), "--datasets", "1", "--out", str(out)])
        _one_line_error(capsys, rc, [out])


@settings(max_examples=25, **SETTINGS)
@given(kind=st.sampled_from(["drop_key", "rename_key", "flat", "ts_len", "ts_backwards", "ts_duplicate", "strings",
                             "empty_file", "truncated", "random_bytes", "float_frames"]), seed=st.integers(0, 10**6))
def test_panorama_build_command(capsys, kind, seed):
    CASES["commands"] += 1
    rng = np.random.default_rng(seed)
    with tempfile.TemporaryDirectory() as d:
        root = _root_with(Path(d) / "root")
        cam = root / "cam" / "cam1.mat"
        if kind == "float_frames":
            c = _valid_cam()
            c["cam"] = c["cam"].astype(float)
            scipy.io.savemat(cam, c)
        else:
            _mutate_mat(_valid_cam(), "cam", kind, rng, cam)
        out = Path(d) / "pano"
        rc = panorama_main(["build", "--data-root", str(root), "--dataset", "1", "--estimator", "gyro",
                            "--calibration", "seed", "--width", "64", "--height", "32", "--out", str(out)])
        _one_line_error(capsys, rc, [out])


@settings(max_examples=10, **SETTINGS)
@given(data=st.binary(max_size=300))
def test_panorama_render_command_bad_texture(capsys, data):
    CASES["commands"] += 1
    with tempfile.TemporaryDirectory() as d:
        root = _root_with(Path(d) / "root")
        tex = Path(d) / "tex.jpg"
        tex.write_bytes(data)
        out = Path(d) / "out"
        rc = panorama_main(["render", "--texture", str(tex), "--data-root", str(root), "--dataset", "1",
                            "--out", str(out), "--calibration", "seed"])
        _one_line_error(capsys, rc, [out / "cam" / "cam1.mat"])


@pytest.mark.parametrize("fps, msg", [("0", "--fps must be a positive number, got 0.0"), ("nan", "got nan"),
                                      ("inf", "got inf"), ("1e9", "frames, .* GiB: at most 4 GiB of frames")])
def test_panorama_render_command_bad_fps(capsys, tmp_path, fps, msg):
    """A frame rate that is not a positive number, or one whose stream would not fit in memory, is refused before
    anything is rendered."""
    CASES["commands"] += 1
    root = _root_with(tmp_path / "root")
    out = tmp_path / "out"
    rc = panorama_main(["render", "--data-root", str(root), "--dataset", "1", "--out", str(out), "--calibration",
                        "seed", "--trajectory", "gyro", "--fps", fps])
    err = capsys.readouterr().err
    assert rc == 2 and re.search(msg, err) and err.count("\n") == 1, err
    assert not out.exists()


@pytest.mark.parametrize("argv", [
    ["--dataset", "abc"], ["--estimators", "nope"], ["--calibration", "x"], ["--jobs", "two"],
    ["--set", "bench.skip_s"], ["--set", "nope.x=1"], ["--config", "/nonexistent.toml"],
])
def test_bench_usage_errors(capsys, tmp_path, argv):
    CASES["commands"] += 1
    out = tmp_path / "run"
    rc = bench_main(["--data-root", str(tmp_path)] + argv + ["--out", str(out)])
    _one_line_error(capsys, rc, [out])
