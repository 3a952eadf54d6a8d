"""Simulator: whole ESE650-format datasets on disk from a known trajectory.

Truth: body angular rate is a smooth random signal of time; the true orientation integrates it over SUBSTEPS
sub-steps of every sample step, and rate sample k is its mean over [t_k, t_k+1] (what an averaging gyro reads), so
that integrating the samples by zero-order hold misses the coning term of a rate that turns within a step
(estimators.base.coning_corrected); slerp between stamps (the Vicon frames) leaves out the rate's change within a
step, under 0.01 deg at the default spec. Sensors: raw ADC counts with offsets, per-axis scale and misalignment (the
"true" rig, differing from the datasheet), white noise, gyro bias random walk, quantisation and saturation.
Vicon: regular frames of the same truth, stamps with jitter and a clock offset, some NaN frames.
"""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from orientrack.data import quat
from orientrack.data.io import atomic_path, write_text
from orientrack.data.mat import write_imu_raw, write_vicon
from orientrack.data.model import ImuSeq, RawImu

T0_UNIX = 1.42e9
SUBSTEPS = 16  # sub-steps per sample step over which the true orientation integrates the continuous rate


@dataclass(frozen=True)
class SimSpec:
    duration_s: float = 40.0
    rate_hz: float = 99.95
    stamp_jitter_s: float = 0.0005
    rest_start_s: float = 3.0
    rest_windows: tuple = ((20.0, 2.0),)  # (start s, length s) of rest inside the motion
    max_rate_rad_s: float = 2.5
    rate_bandwidth_hz: float = 1.0
    lin_acc_m_s2: float = 0.5  # RMS linear acceleration (translation) during motion
    sustained_acc_m_s2: float = 0.0  # cart-like horizontal accelerations held 2-5 s (0.3 s ramps)
    # true rig (differs from the datasheet on purpose)
    acc_counts_per_g: tuple = (104.0, 103.0, 102.5)
    gyr_counts_per_rad_s: tuple = (64.0, 61.0, 57.0)
    acc_offset_counts: tuple = (511.0, 501.0, 502.5)
    gyr_offset_counts: tuple = (373.6, 375.4, 369.6)
    misalignment_rad: float = 0.01
    rig_seed: int = 0  # the misalignment belongs to the rig: same for every dataset of a spec
    # noise
    acc_noise_counts: float = 0.4
    gyr_noise_counts: float = 0.6
    gyr_bias_rw_rad_s_sqrt_s: float = 0.0005
    quantise: bool = True
    gyro_freeze: tuple = ()  # (start s, length s): raw gyro stuck at freeze_counts (the ESE650 rig's fault)
    freeze_counts: tuple = (382.0, 383.0, 384.0)  # raw rows 3, 4, 5
    # ground truth
    vicon_rate_hz: float = 100.0
    vicon_jitter_s: float = 0.003
    vicon_clock_offset_s: float = 0.015
    vicon_nan_fraction: float = 0.02
    vicon_noise_rad: float = 0.0  # per-frame orientation noise of the truth (rad per axis, white)
    noiseless: bool = False

    def clean(self) -> "SimSpec":
        """Same trajectory without sensor noise, bias walk, quantisation, stamp jitter, misalignment or Vicon faults
        (linear acceleration is motion, not noise: set lin_acc_m_s2 = 0 as well for a model-exact run)."""
        return replace(self, acc_noise_counts=0.0, gyr_noise_counts=0.0, gyr_bias_rw_rad_s_sqrt_s=0.0,
                       quantise=False, stamp_jitter_s=0.0, vicon_jitter_s=0.0, vicon_clock_offset_s=0.0,
                       vicon_nan_fraction=0.0, misalignment_rad=0.0, noiseless=True)


@dataclass
class SimTruth:
    t_s: np.ndarray
    quat_wxyz: np.ndarray
    gyr_rad_s: np.ndarray  # true body rate (held over each step)
    acc_m_s2: np.ndarray  # true specific force, body
    gyr_bias_rad_s: np.ndarray  # true gyro bias in the body frame (N, 3)
    rest_windows: list = field(default_factory=list)  # (t_start, t_end) in stamps' clock
    acc_misalignment: np.ndarray = None
    gyr_misalignment: np.ndarray = None


def _envelope(t: np.ndarray, spec: SimSpec) -> np.ndarray:
    """0 at rest, 1 in motion, with 0.5 s cosine ramps."""
    env = np.clip((t - spec.rest_start_s) / 0.5, 0, 1)
    env = 0.5 - 0.5 * np.cos(np.pi * env)
    for start, length in spec.rest_windows:
        a = np.clip((t - start) / 0.5, 0, 1)  # ramp down to 0 at start+0.5
        b = np.clip((t - (start + length)) / 0.5, 0, 1)
        down = 0.5 + 0.5 * np.cos(np.pi * a)
        up = 0.5 - 0.5 * np.cos(np.pi * b)
        env = env * np.where(t < start + length, down, up)
    # stop at the end too
    env *= np.clip((spec.duration_s - t) / 0.5, 0, 1)
    return env


def _smooth_signal(rng, t: np.ndarray, n_comp: int, bandwidth_hz: float, dims: int = 3) -> np.ndarray:
    f = rng.uniform(0.05, bandwidth_hz, size=(n_comp, dims))
    ph = rng.uniform(0, 2 * np.pi, size=(n_comp, dims))
    a = rng.normal(size=(n_comp, dims))
    s = np.sum(a[None] * np.sin(2 * np.pi * f[None] * t[:, None, None] + ph[None]), axis=1)
    return s / np.sqrt(n_comp)


def _sustained(rng, t: np.ndarray, spec: SimSpec) -> np.ndarray:
    """Piecewise-constant horizontal accelerations (world), each held 2-5 s, smoothed by 0.3 s ramps."""
    a = np.zeros((t.size, 3))
    edges = [t[0]]
    while edges[-1] < t[-1]:
        edges.append(edges[-1] + rng.uniform(2.0, 5.0))
    levels = []
    for _ in edges:
        ang = rng.uniform(0, 2 * np.pi)
        levels.append(spec.sustained_acc_m_s2 * np.array([np.cos(ang), np.sin(ang), 0.0]) * rng.choice([0.0, 1.0], p=[0.3, 0.7]))
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(levels) - 1)
    a = np.array(levels)[idx]
    k = max(1, int(0.3 * spec.rate_hz))
    kern = np.ones(k) / k
    return np.column_stack([np.convolve(a[:, i], kern, mode="same") for i in range(3)])


def _small_rotation_matrix(rng, size_rad: float) -> np.ndarray:
    A = np.eye(3) + rng.normal(scale=size_rad, size=(3, 3)) * (1 - np.eye(3))
    return A


def simulate(spec: SimSpec = SimSpec(), seed: int = 0):
    """Return (raw_vals (6, N) float counts, t_imu (N,), vicon_R (M,3,3), vicon_ts (M,), truth)."""
    from orientrack.calibration.model import RigCalibration, raw_from_si

    rng = np.random.default_rng(seed)
    n = int(spec.duration_s * spec.rate_hz) + 1
    t_rel = np.arange(n) / spec.rate_hz + rng.uniform(-1, 1, n) * spec.stamp_jitter_s
    t_rel[0] = 0.0
    t_rel = np.maximum.accumulate(t_rel + np.arange(n) * 1e-9)
    # the continuous rate at the middles of SUBSTEPS equal sub-steps of every step (steps from the absolute stamps,
    # exactly as an estimator sees them: float64 unix seconds)
    dt = np.diff(t_rel + T0_UNIX)
    t_sub = t_rel[:-1, None] + (np.arange(SUBSTEPS) + 0.5)[None, :] / SUBSTEPS * dt[:, None]  # (n - 1, SUBSTEPS)
    w_sub = (_smooth_signal(rng, t_sub.ravel(), 6, spec.rate_bandwidth_hz) * _envelope(t_sub.ravel(), spec)[:, None])
    w_sub *= spec.max_rate_rad_s / max(np.abs(w_sub).max(), 1e-9)
    w_sub = w_sub.reshape(n - 1, SUBSTEPS, 3)
    # rate sample k: the mean over [t_k, t_k+1]; the last holds over nothing (zero: the motion has stopped)
    w = np.concatenate([w_sub.mean(axis=1), np.zeros((1, 3))])
    env = _envelope(t_rel, spec)
    q0 = quat.from_euler_zyx(np.array([rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-np.pi, np.pi)]))
    # true orientation at stamps: each step the product of its sub-steps' rotations
    dq = np.tile(np.array([1.0, 0.0, 0.0, 0.0]), (n - 1, 1))
    for j in range(SUBSTEPS):
        dq = quat.mul(dq, quat.exp(w_sub[:, j] * (dt / SUBSTEPS)[:, None]))
    q = np.empty((n, 4))
    q[0] = q0
    for k in range(n - 1):
        q[k + 1] = quat.mul(q[k], dq[k])
    q = quat.normalize(q)
    # linear acceleration (world), zero at rest
    a_w = _smooth_signal(rng, t_rel, 6, 1.5) * env[:, None]
    rms = np.sqrt(np.mean(np.sum(a_w[env > 0.5] ** 2, axis=1))) if np.any(env > 0.5) else 1.0
    a_w *= spec.lin_acc_m_s2 / max(rms, 1e-9)
    if spec.sustained_acc_m_s2 > 0:
        a_w += _sustained(rng, t_rel, spec) * env[:, None]
    from orientrack.data.model import G
    f_b = quat.rotate(quat.conj(q), a_w + np.array([0.0, 0.0, G]))
    # gyro bias random walk (rad/s), starts at zero relative to the rest offset
    db = rng.normal(size=(n, 3)) * spec.gyr_bias_rw_rad_s_sqrt_s * np.sqrt(np.r_[0, np.diff(t_rel)])[:, None]
    bias = np.cumsum(db, axis=0)
    rig_rng = np.random.default_rng(10_000 + spec.rig_seed)
    Ma = _small_rotation_matrix(rig_rng, spec.misalignment_rad)
    Mg = _small_rotation_matrix(rig_rng, spec.misalignment_rad)
    rig = RigCalibration(name="sim-true", acc_counts_per_g=spec.acc_counts_per_g,
                         gyr_counts_per_rad_s=spec.gyr_counts_per_rad_s,
                         acc_misalignment=tuple(map(tuple, Ma)), gyr_misalignment=tuple(map(tuple, Mg)))
    vals = raw_from_si(w + bias, f_b, rig, spec.acc_offset_counts, spec.gyr_offset_counts)
    noise = np.zeros_like(vals)
    for i, r in enumerate(rig.acc_rows):
        noise[r] = rng.normal(size=n) * spec.acc_noise_counts
    for i, r in enumerate(rig.gyr_rows):
        noise[r] = rng.normal(size=n) * spec.gyr_noise_counts
    vals = vals + noise
    if spec.quantise:
        vals = np.round(vals)
    for start, length in spec.gyro_freeze:
        m = (t_rel >= start) & (t_rel < start + length)
        for r, c in zip((3, 4, 5), spec.freeze_counts):
            vals[r, m] = c
    vals = np.clip(vals, 0, 1023)
    # Vicon: regular frames in its own clock, stamps = frame time + clock offset + jitter
    t_v_true = np.arange(0.1, t_rel[-1] - 0.1, 1.0 / spec.vicon_rate_hz)
    qv = quat.slerp(t_rel, q, t_v_true)
    Rv = quat.to_matrix(qv)
    ts_v = t_v_true + spec.vicon_clock_offset_s + rng.uniform(-1, 1, t_v_true.size) * spec.vicon_jitter_s
    ts_v = np.maximum.accumulate(ts_v + np.arange(ts_v.size) * 1e-7)
    if spec.vicon_nan_fraction > 0:
        k = rng.choice(t_v_true.size, int(spec.vicon_nan_fraction * t_v_true.size), replace=False)
        Rv[k] = np.nan
    if spec.vicon_noise_rad > 0:  # drawn last: specs without it keep their random stream
        Rv = Rv @ quat.to_matrix(quat.exp(rng.normal(0.0, spec.vicon_noise_rad, (len(Rv), 3))))
    rests = [(0.0, spec.rest_start_s)] + [(s + 0.5, s + l) for s, l in spec.rest_windows]
    truth = SimTruth(t_s=t_rel + T0_UNIX, quat_wxyz=q, gyr_rad_s=w, acc_m_s2=f_b, gyr_bias_rad_s=bias,
                     rest_windows=[(a + T0_UNIX, b + T0_UNIX) for a, b in rests], acc_misalignment=Ma,
                     gyr_misalignment=Mg)
    return vals, t_rel + T0_UNIX, Rv, ts_v + T0_UNIX, truth


def write_dataset(root, n: int, spec: SimSpec = SimSpec(), seed: int = 0) -> SimTruth:
    """Write imu/imuRawN.mat, vicon/viconRotN.mat and truth/truthN.npz under root."""
    root = Path(root)
    vals, t, Rv, tv, truth = simulate(spec, seed)
    write_imu_raw(root / "imu" / f"imuRaw{n}.mat", vals, t)
    write_vicon(root / "vicon" / f"viconRot{n}.mat", Rv, tv)
    (root / "truth").mkdir(parents=True, exist_ok=True)
    np.savez(root / "truth" / f"truth{n}.npz", t_s=truth.t_s, quat_wxyz=truth.quat_wxyz, gyr_rad_s=truth.gyr_rad_s,
             acc_m_s2=truth.acc_m_s2, gyr_bias_rad_s=truth.gyr_bias_rad_s, rest_windows=np.array(truth.rest_windows),
             acc_misalignment=truth.acc_misalignment, gyr_misalignment=truth.gyr_misalignment)
    return truth


def load_truth(root, n: int) -> SimTruth:
    d = np.load(Path(root) / "truth" / f"truth{n}.npz")
    return SimTruth(t_s=d["t_s"], quat_wxyz=d["quat_wxyz"], gyr_rad_s=d["gyr_rad_s"], acc_m_s2=d["acc_m_s2"],
                    gyr_bias_rad_s=d["gyr_bias_rad_s"], rest_windows=[tuple(r) for r in d["rest_windows"]],
                    acc_misalignment=d["acc_misalignment"], gyr_misalignment=d["gyr_misalignment"])


def generate(root, n_datasets: int = 4, seed: int = 0, spec: SimSpec = SimSpec()) -> Path:
    """Generate a whole simulated data root (idempotent for the same arguments)."""
    root = Path(root)
    stamp = json.dumps({"n": n_datasets, "seed": seed, "spec": asdict(spec)}, sort_keys=True)
    marker = root / "SIM.json"
    if marker.is_file() and marker.read_text() == stamp:
        return root
    for n in range(1, n_datasets + 1):
        write_dataset(root, n, spec, seed=seed * 1000 + n)
    write_text(marker, stamp)
    return root


def violent_si(lin_acc_m_s2: float = 6.0, seed: int = 21, acc_decimals: int | None = None):
    """60 s of fast rotation (up to 10 rad/s, 1.5 Hz bandwidth) with large linear acceleration (lin_acc_m_s2 RMS) at
    286 Hz, at rest for the first 4 s and at 30-33 s, as an SI recording whose samples start their interval (the
    simulator's rates): gyro white noise 0.003 rad/s and a bias random walk (0.002 rad/s/sqrt(s)), specific-force
    noise 0.05 m/s^2 (rounded to acc_decimals if given, as a sensor's counts are); (ImuSeq, truth Track)."""
    from orientrack.data.model import ImuSeq, Track
    spec = replace(SimSpec().clean(), duration_s=60.0, rate_hz=285.714, rest_start_s=4.0, rest_windows=((30.0, 3.0),),
                   max_rate_rad_s=10.0, rate_bandwidth_hz=1.5, lin_acc_m_s2=lin_acc_m_s2,
                   gyr_bias_rw_rad_s_sqrt_s=0.002)
    truth = simulate(spec, seed=seed)[4]
    rng = np.random.default_rng(4)
    n = len(truth.t_s)
    gyr = truth.gyr_rad_s + truth.gyr_bias_rad_s + rng.normal(size=(n, 3)) * 0.003
    acc = truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.05
    if acc_decimals is not None:
        acc = np.round(acc, acc_decimals)
    return (ImuSeq(t_s=truth.t_s, sample_timing="start", gyr_rad_s=gyr, acc_m_s2=acc),
            Track(t_s=truth.t_s, quat_wxyz=truth.quat_wxyz))


BROAD_SPEC = SimSpec(duration_s=30.0, rate_hz=285.714, stamp_jitter_s=0.0, rest_start_s=5.0, rest_windows=(),
                     max_rate_rad_s=4.0, lin_acc_m_s2=1.0, vicon_nan_fraction=0.0)
BROAD_GYR_NOISE_RAD_S = 0.004  # white noise per sample of the simulated SI gyro
BROAD_ACC_NOISE_M_S2 = 0.03


@dataclass
class SiSamples:
    """A simulated SI recording: stamps (s), gyro (rad/s), specific force (m/s^2), the truth with NaN rows
    (w, x, y, z, sensor to world), the scoring mask, and the simulator's truth."""
    t_s: np.ndarray
    gyr_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    truth_quat_wxyz: np.ndarray
    movement: np.ndarray
    truth: SimTruth


def simulate_si(spec: SimSpec = BROAD_SPEC, seed: int = 0, truth_nan_fraction: float = 0.01,
                noiseless: bool = False, gyr_matrix=None) -> SiSamples:
    """SI samples at k / rate_hz, each covering the interval that ends at its stamp: true rate (times ``gyr_matrix``
    if given: the gyro's scales and axis couplings) + gyro bias walk + white noise, true specific force + white noise;
    the true orientation with short NaN runs (truth_nan_fraction of the rows); movement from the end of the
    initial rest to 0.5 s before the end."""
    spec = replace(spec, stamp_jitter_s=0.0)
    _, _, _, _, truth = simulate(spec, seed)
    rng = np.random.default_rng(seed + 7)
    n = len(truth.t_s)
    t = np.arange(n) / spec.rate_hz
    k_gyr = 0.0 if noiseless else BROAD_GYR_NOISE_RAD_S
    k_acc = 0.0 if noiseless else BROAD_ACC_NOISE_M_S2
    bias = 0.0 if noiseless else truth.gyr_bias_rad_s + np.array([0.01, -0.02, 0.015])
    # the simulator's rate k is the mean over [t_k, t_k+1]; an SI sample covers the interval that ends at its stamp
    w_end = np.concatenate([truth.gyr_rad_s[:1], truth.gyr_rad_s[:-1]], axis=0)
    if gyr_matrix is not None:
        w_end = w_end @ np.asarray(gyr_matrix, dtype=float).T
    gyr = w_end + bias + k_gyr * rng.normal(size=(n, 3))
    acc = truth.acc_m_s2 + k_acc * rng.normal(size=(n, 3))
    q = truth.quat_wxyz.copy()
    n_nan = int(truth_nan_fraction * n)
    while n_nan > 0:
        a = int(rng.integers(0, n - 20))
        m = int(min(n_nan, rng.integers(3, 20)))
        q[a:a + m] = np.nan
        n_nan -= m
    move = (t >= spec.rest_start_s + 0.5) & (t <= spec.duration_s - 0.5)
    sim_truth = SimTruth(t_s=t, quat_wxyz=truth.quat_wxyz, gyr_rad_s=truth.gyr_rad_s, acc_m_s2=truth.acc_m_s2,
                         gyr_bias_rad_s=np.broadcast_to(bias, (n, 3)).copy(), rest_windows=[(0.0, spec.rest_start_s)])
    return SiSamples(t_s=t, gyr_rad_s=gyr, acc_m_s2=acc, truth_quat_wxyz=q, movement=move, truth=sim_truth)


def write_broad(path, spec: SimSpec = BROAD_SPEC, seed: int = 0, truth_nan_fraction: float = 0.01,
                noiseless: bool = False, gyr_matrix=None) -> SimTruth:
    """A BROAD-format trial (imu_gyr, imu_acc, opt_quat, sampling_rate, movement) of ``simulate_si``'s samples."""
    import scipy.io
    s = simulate_si(spec, seed, truth_nan_fraction, noiseless, gyr_matrix)
    path = Path(path)
    with atomic_path(path) as tmp:
        scipy.io.savemat(str(tmp), {"imu_gyr": s.gyr_rad_s, "imu_acc": s.acc_m_s2, "opt_quat": s.truth_quat_wxyz,
                                    "sampling_rate": np.array([[spec.rate_hz]]),
                                    "movement": s.movement.astype(np.uint8)[:, None]})
    return s.truth


def write_si(path, spec: SimSpec = BROAD_SPEC, seed: int = 0, gyr_matrix=None) -> SimTruth:
    """An SI CSV recording of ``simulate_si``'s samples at ``path`` (``NN_name.csv``) and its truth beside it
    (``NN_name.truth.csv``: the rows with truth, t_s,qw,qx,qy,qz), as data.roots.SiRoot reads a user's folder."""
    from orientrack.data.imu_csv import write_imu_csv, write_track
    from orientrack.data.model import ImuSeq, Track
    s = simulate_si(spec, seed, gyr_matrix=gyr_matrix)
    path = Path(path)
    ok = np.isfinite(s.truth_quat_wxyz).all(axis=1)
    write_imu_csv(path, ImuSeq(t_s=s.t_s, gyr_rad_s=s.gyr_rad_s, acc_m_s2=s.acc_m_s2))
    write_track(path.with_suffix(".truth.csv"), Track(t_s=s.t_s[ok], quat_wxyz=s.truth_quat_wxyz[ok]))
    return s.truth


# the example recording that ships with the package (data/examples): a hand-turned 6-axis IMU at 100 Hz
EXAMPLE_SPEC = SimSpec(duration_s=30.0, rate_hz=100.0, stamp_jitter_s=0.0, rest_start_s=3.0,
                       rest_windows=((16.0, 2.0),), max_rate_rad_s=3.0, lin_acc_m_s2=1.0, vicon_nan_fraction=0.0)
EXAMPLE_NAME = "hand_turned"


def write_example(folder, seed: int = 3) -> Path:
    """The example recording into folder: ``hand_turned.csv`` (an SI CSV, EXAMPLE_SPEC's motion with a drifting
    gyro bias, white noise and linear acceleration) and ``hand_turned.truth.csv`` (its orientation, sensor to world).
    Returns the recording's path."""
    path = Path(folder) / f"{EXAMPLE_NAME}.csv"
    write_si(path, EXAMPLE_SPEC, seed=seed)
    return path


def _generate_trials(root, n_trials: int, seed: int, spec: SimSpec, write, suffix: str) -> Path:
    """n_trials simulated recordings NN_sim_*<suffix> under root, each written by ``write(path, spec, seed)``,
    with a trials.json (groups: slow / fast rotation)."""
    root = Path(root)
    meta = {"groups": [{"name": "all_trials"}, {"name": "slow"}, {"name": "fast"}], "trials": {}}
    for k in range(1, n_trials + 1):
        fast = k % 2 == 0
        name = f"{k:02d}_sim_{'fast' if fast else 'slow'}_rotation"
        s = replace(spec, max_rate_rad_s=spec.max_rate_rad_s * (2.0 if fast else 1.0))
        write(root / f"{name}{suffix}", s, seed * 1000 + k)
        meta["trials"][name] = {"description": "simulated", "groups": ["all_trials", "fast" if fast else "slow"]}
    write_text(root / "trials.json", json.dumps(meta, indent=1))
    return root


def generate_broad(root, n_trials: int = 2, seed: int = 0, spec: SimSpec = BROAD_SPEC, gyr_matrix=None) -> Path:
    """A folder of simulated BROAD trials NN_sim_*.mat with a trials.json (groups: slow / fast rotation), every
    trial's gyro reading ``gyr_matrix`` times the rate if given (write_broad)."""
    return _generate_trials(root, n_trials, seed, spec,
                            lambda p, s, sd: write_broad(p, s, seed=sd, gyr_matrix=gyr_matrix), ".mat")


def generate_si(root, n_trials: int = 2, seed: int = 0, spec: SimSpec = BROAD_SPEC) -> Path:
    """A folder of simulated SI recordings NN_sim_*.csv, each with its NN_sim_*.truth.csv, and a trials.json:
    the same trials as generate_broad's, as a user's own recordings (data.roots.SiRoot)."""
    return _generate_trials(root, n_trials, seed, spec, lambda p, s, sd: write_si(p, s, seed=sd), ".csv")


SATURATING_OFFSET_COUNTS = 440.0  # counts added to raw accelerometer x: it saturates when x points down


def dropped_bursts(rng, n: int, longest: int) -> np.ndarray:
    """A keep mask with 5 % of n samples dropped in bursts of longest / 6 to longest samples, none in the first
    tenth."""
    keep = np.ones(n, bool)
    dropped = 0
    while dropped < 0.05 * n:
        k = rng.integers(int(0.1 * n), n - longest - 10)
        L = rng.integers(longest // 6, longest + 1)
        dropped += keep[k:k + L].sum()
        keep[k:k + L] = False
    return keep


def corrupt_raw(raw, drop: bool, nans: bool, sat: bool, seed: int = 0) -> RawImu:
    """The raw recording with faults: 5 % of its samples dropped in bursts (``drop``), 1 % NaN (``nans``), its
    accelerometer x saturated by SATURATING_OFFSET_COUNTS (``sat``)."""
    rng = np.random.default_rng(seed)
    n = raw.vals.shape[1]
    keep = dropped_bursts(rng, n, 30)
    t_rel = raw.t_s - raw.t_s[0]
    nan = rng.choice(np.flatnonzero(keep & (t_rel > 3.0)), int(0.01 * n), replace=False)
    v = raw.vals.copy()
    if sat:
        v[0] = np.clip(v[0] + SATURATING_OFFSET_COUNTS, 0, 1023)
    if nans:
        v[:, nan] = np.nan
    m = keep if drop else np.ones(n, bool)
    return RawImu(t_s=raw.t_s[m], vals=v[:, m], name=raw.name)


def steady_si(duration_s: float, rate_hz: float, seed: int = 0) -> ImuSeq:
    """A simulated SI sequence of the clean trajectory (no rest windows) with white gyro and accelerometer noise
    (0.0012 rad/s/sqrt(Hz), 0.004 m/s^2/sqrt(Hz)), for speed and memory measurements."""
    spec = SimSpec(duration_s=duration_s, rate_hz=rate_hz, rest_windows=())
    truth = simulate(spec.clean(), seed=seed)[4]
    rng = np.random.default_rng(seed)
    n = len(truth.t_s)
    return ImuSeq(t_s=truth.t_s, sample_timing="start",
                  gyr_rad_s=truth.gyr_rad_s + rng.normal(size=(n, 3)) * 0.0012 * np.sqrt(rate_hz),
                  acc_m_s2=truth.acc_m_s2 + rng.normal(size=(n, 3)) * 0.004 * np.sqrt(rate_hz), name="speed")
