"""The initial window: the first init_s seconds when they are at rest, else the at-rest head of the recording."""
import dataclasses

import numpy as np
import pytest

from orientrack.data.model import G, ImuSeq
from orientrack.estimators.base import REST_HEAD_MIN_S, initial_mask, initial_window

RATE_HZ = 100.0
BIAS = np.array([0.004, -0.006, 0.003])  # rad/s
NOISE = 0.002  # rad/s per sample


def turning_after(rest_s: float, duration_s: float = 6.0, seed: int = 0) -> ImuSeq:
    """Body z up, at rest for rest_s, then turning about z at 1 rad/s (the specific force stays g along body z)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * RATE_HZ)) / RATE_HZ
    gyr = BIAS + NOISE * rng.normal(size=(len(t), 3))
    gyr[t >= rest_s, 2] += 1.0
    acc = np.tile([0.0, 0.0, G], (len(t), 1)) + 0.01 * rng.normal(size=(len(t), 3))
    return ImuSeq(t_s=t, sample_timing="end", gyr_rad_s=gyr, acc_m_s2=acc, name=f"rest {rest_s} s")


def test_a_rest_longer_than_the_window_gives_the_whole_window():
    imu = turning_after(3.0)
    m, at_rest = initial_mask(imu, 2.0)
    assert at_rest and np.array_equal(m, imu.t_s <= 2.0)


@pytest.mark.parametrize("rest_s", [0.6, 1.2, 1.7])
def test_a_shorter_rest_gives_its_head(rest_s):
    imu = turning_after(rest_s)
    m, at_rest = initial_mask(imu, 2.0)
    assert at_rest
    assert m[0] and np.all(np.diff(m.astype(int)) <= 0)  # a head of the recording
    assert rest_s - 0.1 <= imu.t_s[m].max() < rest_s  # whole 0.05 s blocks, none with the turn
    _, bias, _ = initial_window(imu, 2.0)
    assert np.abs(bias - BIAS).max() < 4 * NOISE / np.sqrt(m.sum())


def test_no_rest_long_enough_is_not_at_rest_and_gives_the_shortest_head():
    """A moving start: the tilt from the first REST_HEAD_MIN_S seconds (the longer the mean of a moving specific
    force, the further it is from the starting tilt), no bias."""
    for rest_s in (0.0, REST_HEAD_MIN_S - 0.1):
        imu = turning_after(rest_s)
        for init_s in (1.0, 2.0):
            m, at_rest = initial_mask(imu, init_s)
            assert not at_rest and np.array_equal(m, imu.t_s <= REST_HEAD_MIN_S)
        assert np.array_equal(initial_window(imu, 2.0)[1], np.zeros(3))
    moving = turning_after(0.0)
    m, at_rest = initial_mask(moving, 0.3)  # a window shorter than that head stays as it is
    assert not at_rest and np.array_equal(m, moving.t_s <= 0.3)


def test_the_window_length_has_no_say_over_a_moving_start():
    """The UKFs' 2 s window and a 1 s window give the same track where the recording moves from its first sample."""
    from orientrack import estimators
    from orientrack.benchmarks.sim import BROAD_SPEC, simulate_si
    s = simulate_si(dataclasses.replace(BROAD_SPEC, duration_s=6.0, rest_start_s=0.0), seed=1)
    imu = ImuSeq(t_s=s.t_s, sample_timing="end", gyr_rad_s=s.gyr_rad_s, acc_m_s2=s.acc_m_s2)
    assert not initial_mask(imu, 2.0)[1]
    a, b = (estimators.make("ukf", {"init_s": w}).run(imu) for w in (1.0, 2.0))
    assert np.array_equal(a.quat_wxyz, b.quat_wxyz)
