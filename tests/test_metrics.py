"""Scoring against hand-computed cases."""
import numpy as np
import pytest

from orientrack.benchmarks.metrics import errors, fit_heading_offset, score
from orientrack.data import quat
from orientrack.data.model import InputError, Track


def _track(t, q, name="x"):
    return Track(t_s=t, quat_wxyz=q, name=name)


def _random_gt(n=500, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    q = quat.exp(np.cumsum(rng.normal(scale=0.02, size=(n, 3)), axis=0))
    return t, q


def test_constant_heading_offset_is_removed_exactly():
    t, q = _random_gt()
    est = quat.mul(quat.yaw_quat(np.full(len(t), 0.7)), q)
    s, _ = score(_track(t, est), _track(t, q), skip_s=0.0)
    assert s.heading_offset_deg == pytest.approx(np.degrees(0.7), abs=1e-9)
    for v in (s.inclination_rmse_deg, s.heading_rmse_deg, s.total_rmse_deg, s.roll_rmse_deg, s.pitch_rmse_deg):
        assert v < 1e-9
    assert s.n_matched == len(t)


def test_known_tilt_gives_that_inclination():
    t, q = _random_gt()
    tilt = quat.exp(np.array([np.radians(3.0), 0, 0]))  # 3 deg about world x
    est = quat.mul(quat.yaw_quat(np.full(len(t), -1.2)), quat.mul(tilt, q))
    s, err = score(_track(t, est), _track(t, q), skip_s=0.0)
    assert s.inclination_rmse_deg == pytest.approx(3.0, abs=1e-9)
    assert s.total_rmse_deg == pytest.approx(3.0, abs=1e-9)
    assert s.heading_rmse_deg < 1e-9


def test_heading_offset_fit_is_least_squares_across_the_wrap():
    theta = quat.wrap(np.array([np.pi - 0.1, -np.pi + 0.1, np.pi - 0.05, -np.pi + 0.15]))
    psi = fit_heading_offset(theta)
    resid = quat.wrap(theta - psi)
    assert abs(resid.mean()) < 1e-12
    assert abs(abs(psi) - np.pi) < 0.1


def test_heading_error_rms_of_a_linear_drift():
    t, q = _random_gt(1001)
    drift = np.linspace(-0.1, 0.1, len(t))  # rad, zero mean: offset 0, RMS = 0.1/sqrt(3)
    est = quat.mul(quat.yaw_quat(drift), q)
    s, _ = score(_track(t, est), _track(t, q), skip_s=0.0)
    assert abs(s.heading_offset_deg) < 1e-9
    assert s.heading_rmse_deg == pytest.approx(np.degrees(0.1 / np.sqrt(3)), rel=2e-3)


def test_truth_is_interpolated_not_extrapolated_and_gaps_are_skipped():
    t, q = _random_gt(300)
    gt_t = t[50:250]
    keep = np.ones(gt_t.size, bool)
    keep[100:120] = False  # a 0.2 s dropout
    gt = _track(gt_t[keep], q[50:250][keep])
    s, err = score(_track(t, q), gt, skip_s=0.0, max_gap_s=0.05)
    assert err["t_s"].min() >= gt_t[0] and err["t_s"].max() <= gt_t[-1]
    assert s.n_matched == keep.sum() - 1  # samples strictly inside the dropout interval are excluded
    assert s.total_rmse_deg < 1e-6


def test_clock_offset_is_applied():
    t, q = _random_gt(400)
    gt = _track(t + 0.03, q)  # truth clock runs 30 ms ahead
    s, _ = score(_track(t, q), gt, skip_s=0.0, clock_offset_s=0.03)
    assert s.total_rmse_deg < 1e-6


def test_no_overlap_is_a_clear_error():
    t, q = _random_gt(100)
    with pytest.raises(InputError, match="no overlapping time range"):
        score(_track(t, q), _track(t + 100.0, q))


def test_error_is_in_the_world_frame():
    t, q = _random_gt(50)
    d = quat.exp(np.array([0.0, 0.05, 0.0]))
    err = errors(quat.mul(d, q), q, heading_offset_rad=0.0)  # left-multiplied: a world-frame tilt
    assert np.allclose(err["inclination"], 0.05)


def test_a_truth_in_another_convention_gets_a_hint():
    """A truth whose quaternions are x, y, z, w in the w-first columns, or that is world to sensor, scores badly and
    says which reading would score (near zero here); a truth that only scores badly (a wrong track) gets no hint."""
    from orientrack.benchmarks.metrics import score_tracks
    t, q = _random_gt(300)
    est = _track(t, q)
    assert "hint" not in score_tracks(est, _track(t, q))
    xyzw = score_tracks(est, _track(t, q[:, [1, 2, 3, 0]]))
    assert xyzw["total_rmse_deg"] > 20 and "with its quaternions read as x, y, z, w, it scores 0.00" in xyzw["hint"]
    inv = score_tracks(est, _track(t, quat.conj(q)))
    assert inv["total_rmse_deg"] > 20 and "read as world to sensor (inverted), it scores 0.00" in inv["hint"]
    wrong = score_tracks(_track(t, quat.mul(quat.exp(np.array([1.2, 0.0, 0.0])), q)), _track(t, q))
    assert wrong["total_rmse_deg"] > 20 and "hint" not in wrong


def test_a_truth_in_milliseconds_is_named_as_such():
    """Truth stamps in ms: no sample lies within max_gap_s of two truth frames, and the error says the frames are
    seconds apart and the stamps may not be seconds (frames 0.2 s apart get the max_gap_s advice only)."""
    t, q = _random_gt(300)
    with pytest.raises(InputError, match=r"3.000 s apart .*--max-gap-s\) \(or, that far apart, its stamps are not "
                                         r"seconds\)$"):
        score(_track(t, q), _track(t * 300.0, q), skip_s=0.0)
    with pytest.raises(InputError, match=r"0.200 s apart .*--max-gap-s\)$"):
        score(_track(t, q), _track(t[::20], q[::20]), skip_s=0.0)
