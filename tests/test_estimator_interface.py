"""The estimator interface: batch equals streaming, state save/restore, registry and params."""
import dataclasses

import numpy as np
import pytest

from orientrack import estimators
from orientrack.data.mat import read_imu_raw
from orientrack.data.roots import DataRoot
from orientrack.data.model import ImuSeq, InputError
from orientrack.calibration import model as cm, pipeline

STREAMING = ["gyro", "ukf", "ukf_bias", "smoother_fixed_lag", "vqf", "fusion", "madgwick", "mahony"]
# update() returns the filtered estimate (from the samples up to it); the fixed lag's default run() output is its lagged one, streamed as
# update() + lagged_rows(); the save/restore test below uses update()'s own output
PARAMS = {"smoother_fixed_lag": {"output": "filtered"}}


@pytest.fixture(scope="module")
def imu(sim_root):
    return pipeline.calibrate_raw(read_imu_raw(DataRoot(sim_root).imu_path(1)), cm.SEED)


@pytest.mark.parametrize("name, values",
                         [(n, None) for n in STREAMING] + [("smoother_fixed_lag", PARAMS["smoother_fixed_lag"])])
def test_streaming_equals_batch(name, values, imu):
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    batch = estimators.make(name, values).run(imu)
    s = estimators.make(name, values)
    s.initialise(imu)  # the initialisation run() does, then the streaming loop
    lagged = getattr(s.params, "output", None) == "lagged"
    q = []
    for t, g, a in zip(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2):
        qu = s.update(t, g, a)
        q += list(s.lagged_rows().quat_wxyz) if lagged else [qu]
    if lagged:
        q += list(s.lagged_rows(finish=True).quat_wxyz)
    q = np.array(q)
    assert q.shape == batch.quat_wxyz.shape
    assert np.allclose(np.abs(np.sum(q * batch.quat_wxyz, axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("name, extra", [("gyro", {}), ("ukf", {}), ("ukf_bias", {}), ("smoother_fixed_lag", {}),
                                         ("madgwick", {}), ("mahony", {})])
def test_state_save_restore_mid_sequence(name, extra, imu):
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    values = {**(PARAMS.get(name) or {}), **extra}
    full = estimators.make(name, values).run(imu).quat_wxyz
    half = len(imu) // 2
    a = estimators.make(name, values)
    a.initialise(imu)
    for k in range(half):
        a.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k])
    saved = a.get_state()
    b = estimators.make(name, values)
    b.set_state(saved)
    rest = np.array([b.update(imu.t_s[k], imu.gyr_rad_s[k], imu.acc_m_s2[k]) for k in range(half, len(imu))])
    assert np.allclose(np.abs(np.sum(rest * full[half:], axis=1)), 1.0, atol=1e-12)


@pytest.mark.parametrize("name", STREAMING)
def test_streaming_rejects_bad_samples(name, imu):
    """A streamed sample that is not after the previous one, not finite or not 3-vectors is a one-line
    InputError naming the estimator, and the estimator keeps working with the next good sample."""
    if name not in estimators.available():
        pytest.skip(f"{name} not installed")
    s = estimators.make(name, PARAMS.get(name))
    s.initialise(imu)
    t, g, a = imu.t_s, imu.gyr_rad_s, imu.acc_m_s2
    for k in range(3):
        s.update(t[k], g[k], a[k])
    for bad, msg in [((t[2], g[3], a[3]), "not after the previous"), ((t[1], g[3], a[3]), "not after the previous"),
                     ((t[3], [np.nan, 0, 0], a[3]), "non-finite"), ((np.inf, g[3], a[3]), "non-finite"),
                     ((t[3], [0.0, 0.0], a[3]), "3-vectors"), ((t[3], g[3], "up"), "3-vectors")]:
        with pytest.raises(InputError, match=msg) as e:
            s.update(*bad)
        assert name in str(e.value) and "\n" not in str(e.value)
    assert np.all(np.isfinite(s.update(t[3], g[3], a[3])))


def test_fusion_state_cannot_be_saved_says_so():
    if "fusion" not in estimators.available():
        pytest.skip("imufusion not installed")
    with pytest.raises(InputError, match="cannot be saved"):
        estimators.make("fusion").get_state()


def test_registry_errors():
    with pytest.raises(InputError, match="unknown estimator 'nope'"):
        estimators.make("nope")
    with pytest.raises(InputError, match="unknown parameter 'bogus'"):
        estimators.make("gyro", {"bogus": 1})
    with pytest.raises(InputError, match="must be a number"):
        estimators.make("gyro", {"init_s": "abc"})


@pytest.mark.parametrize("cls,values,msg", [
    ("UkfParams", {"acc_noise_m_s2": -1.0}, r"UkfParams.acc_noise_m_s2: must be > 0, got -1.0"),
    ("UkfParams", {"plain": 1}, r"UkfParams.plain: must be true or false"),
    ("UkfBiasParams", {"tau_acc_s": float("nan")}, r"tau_acc_s: must be a finite number"),
    ("UkfParams", {"acc_noise_m_s2": 1e300}, r"acc_noise_m_s2: must be at most 1e\+100 in magnitude, got 1e\+300"),
    ("FixedLagParams", {"keep_log": "yes"}, r"FixedLagParams.keep_log: must be true or false"),
    ("SmootherParams", {"pos_prior_std_m": 0.0}, r"SmootherParams.pos_prior_std_m: must be > 0, got 0.0"),
    ("FixedLagParams", {"lag_s": 1.0}, r"a still window \(1.5 s \+ 2 blocks of 0.1 s \+ key_dt_s\) must fit inside lag_s"),
    ("FixedLagParams", {"delay_s": 5.0}, r"delay_s \(5.0\) must not exceed lag_s"),
    ("FixedLagParams", {"output": "causal"}, r"FixedLagParams.output: must be one of lagged, filtered"),
])
def test_params_are_checked_where_they_are_made(cls, values, msg):
    """Every params dataclass checks its own values (types, ranges, modes), made directly or from a config."""
    from orientrack.estimators import fixed_lag, smoother, ukf, ukf_bias
    Cls = {"UkfParams": ukf.UkfParams, "UkfBiasParams": ukf_bias.UkfBiasParams, "SmootherParams": smoother.SmootherParams,
           "FixedLagParams": fixed_lag.FixedLagParams}[cls]
    with pytest.raises(InputError, match=msg):
        Cls(**values)


def test_optional_params_take_none_from_a_config():
    """None selects a field's named mode; TOML has no null, so the text "none" does too; an int serves as a float."""
    p = estimators.make_params("ukf_bias", {"tau_acc_s": "none", "heading_std_cap_rad": None, "acc_noise_m_s2": 2})
    assert p.tau_acc_s is None and p.heading_std_cap_rad is None and p.acc_noise_m_s2 == 2.0
    assert isinstance(p.acc_noise_m_s2, float)
    with pytest.raises(InputError, match="acc_noise_m_s2: must be a number, got None"):
        estimators.make_params("ukf_bias", {"acc_noise_m_s2": None})
    # a tuning grid's values take the same forms (an int for a float field, true, none)
    from orientrack.data.config import parse_grid
    g = parse_grid(["lag_s=4,5", "tau_acc_s=none,1.6", "keep_log=false"])
    assert g == {"lag_s": [4, 5], "tau_acc_s": ["none", 1.6], "keep_log": [False]}
    p = estimators.make_params("smoother_fixed_lag", {k: v[0] for k, v in g.items()})
    assert (p.lag_s, p.tau_acc_s, p.keep_log) == (4.0, None, False)
    # each smoother has only the fields it reads: the velocity model's are the batch smoother's alone
    fl = {f.name for f in dataclasses.fields(estimators.make_params("smoother_fixed_lag"))}
    sm = {f.name for f in dataclasses.fields(estimators.make_params("smoother"))}
    assert not fl & {"unknown_rate_key_dt_s", "pos_prior_std_m", "vel_prior_std_m_s", "acc_noise_scale",
                     "init_yaw_std_rad"}
    assert not sm & {"tau_acc_s", "lag_s", "delay_s"}


def test_params_are_frozen():
    p = estimators.make_params("gyro")
    with pytest.raises(Exception):
        p.init_s = 3.0


def test_unavailable_estimator_says_why(monkeypatch):
    """An estimator whose module does not import is an InputError naming it and the import's own reason."""
    monkeypatch.setitem(estimators.REGISTRY, "broken", ("orientrack.estimators.no_such_module", "X"))
    with pytest.raises(InputError, match=r"'broken' is not available.*ModuleNotFoundError.*no_such_module"):
        estimators.estimator_class("broken")
    assert "broken" not in estimators.available()


@pytest.mark.parametrize("rate_hz", [100.0, 400.0])
def test_fusion_rejects_the_accelerometer_for_its_timeout_in_seconds(rate_hz):
    """imufusion is set to the recording's own sample rate: 4 s of a steady 3 m/s^2 push (17 deg off gravity) while
    still, under its 5 s rejection timeout, leave its tilt where the gyro holds it, at 100 Hz and at 400 Hz alike."""
    if "fusion" not in estimators.available():
        pytest.skip("imufusion not installed")
    t = np.arange(int(12 * rate_hz)) / rate_hz
    acc = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    push = (t >= 4.0) & (t < 8.0)
    acc[push, 0] = 3.0
    imu = ImuSeq(t_s=t, gyr_rad_s=np.zeros((len(t), 3)), acc_m_s2=acc)
    q = estimators.make("fusion").run(imu).quat_wxyz
    tilt_deg = np.degrees(2 * np.arcsin(np.clip(np.hypot(q[:, 1], q[:, 2]), 0, 1)))
    assert tilt_deg[push].max() < 1.0, tilt_deg[push].max()


@pytest.mark.parametrize("name, most", [("smoother", 20), ("smoother_fixed_lag", 20), ("ukf", 15), ("ukf_bias", 15)])
def test_our_params_are_few_and_each_is_documented(name, most):
    """Each of our estimators has at most `most` params fields (inherited ones counted), and every field is
    declared with a comment (on its line or the lines just above) in a class that declares it."""
    import inspect
    import re
    cls = type(estimators.make_params(name))
    fields = [f.name for f in dataclasses.fields(cls)]
    assert len(fields) <= most, (name, len(fields), fields)
    documented = set()
    for c in cls.__mro__:
        if "__dataclass_fields__" not in vars(c):
            continue
        lines = inspect.getsource(c).splitlines()
        for i, line in enumerate(lines):
            m = re.match(r"    (\w+): [^=]+=", line)
            if m and ("#" in line or lines[i - 1].strip().startswith("#")):
                documented.add(m.group(1))
    assert not set(fields) - documented, (name, sorted(set(fields) - documented))
