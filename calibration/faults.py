"""Rest windows and gyro faults found in the data itself.

Rest: sliding windows where both the gyro and the accelerometer are quiet (standard deviations below
thresholds in SI units, so it works for any IMU); adjacent quiet windows merge into rest intervals.

Frozen gyro: on the ESE650 rig the gyro outputs sometimes stick for 1-3 s at about (382, 383, 384) counts
while the accelerometer shows the rig moving. A window is frozen when every gyro channel is quieter than
sensor noise allows, at least one channel does not change at all, and the level is away from the rest
level (a still rig reads its bias, with noise). Frozen samples carry no rate information.

Clipped channels (SI recordings, whose ADC limits are not known): a channel that reads its full scale sits at one
value, the channel's largest or smallest, in runs of samples (a tap clipped at 286 Hz: runs of one or two, each
sign); a natural peak reaches its channel's extreme once, at one sample or two.

Spikes: a glitch in one sample's transfer puts that sample far off the line between its neighbours while the
samples around them stay on theirs; a real shock rings for several samples, so no one sample stands that far
above the others near it.
"""
from __future__ import annotations

import numpy as np

from orientrack.data.model import G, intervals, runs

CLIP_MIN_RUN = 2  # a clipping level holds its channel for runs of at least this many samples ...
CLIP_MIN_SAMPLES = 5  # ... and for at least this many samples in such runs
GYR_CLIP_FLOOR_RAD_S = 2.0  # no clipping level below this: the smallest gyro full scale is +/-125 deg/s (2.18)
ACC_CLIP_FLOOR_M_S2 = 1.5 * G  # no clipping level below this: the smallest accelerometer full scale is +/-2 g
SPIKE_ACC_FLOOR_M_S2 = 50.0  # a specific-force spike is at least this far off its neighbours' line, m/s^2
SPIKE_GYR_FLOOR_RAD_S = 2.0  # a rate spike is at least this far off its neighbours' line, rad/s
SPIKE_RATIO = 10.0  # ... and this many times as far as any other sample within SPIKE_CONTEXT samples of it
SPIKE_CONTEXT = 5  # samples either side
SIDE_BY_SIDE = 0.75  # two candidates side by side: the nearer is no spike once it is this share of the farther


def _rolling_std(x: np.ndarray, w: int) -> np.ndarray:
    """Std over windows x[k:k+w] for k = 0..N-w, per column. x: (N, C)."""
    c1 = np.vstack([np.zeros(x.shape[1]), np.cumsum(x, axis=0)])
    c2 = np.vstack([np.zeros(x.shape[1]), np.cumsum(x * x, axis=0)])
    s1 = c1[w:] - c1[:-w]
    s2 = c2[w:] - c2[:-w]
    return np.sqrt(np.maximum(s2 / w - (s1 / w) ** 2, 0.0))


def _rolling_range(x: np.ndarray, w: int) -> np.ndarray:
    from numpy.lib.stride_tricks import sliding_window_view
    v = sliding_window_view(x, w, axis=0)  # (N-w+1, C, w)
    return v.max(axis=-1) - v.min(axis=-1)


def _spread(mask_windows: np.ndarray, w: int, n: int) -> np.ndarray:
    """Samples covered by any flagged window of length w."""
    out = np.zeros(n + 1, int)
    idx = np.flatnonzero(mask_windows)
    np.add.at(out, idx, 1)
    np.add.at(out, idx + w, -1)
    return np.cumsum(out)[:n] > 0


def _window_samples(t_s: np.ndarray, win_s: float) -> int:
    """Samples in a rolling window of win_s seconds at the recording's mean rate (at least 5)."""
    rate = (len(t_s) - 1) / (t_s[-1] - t_s[0])
    return max(5, int(round(win_s * rate)))


def quiet_mask(t_s: np.ndarray, gyr_rad_s: np.ndarray, acc_m_s2: np.ndarray, win_s: float = 0.5,
              gyr_std_rad_s: float = 0.02, acc_std_m_s2: float = 0.08, min_s: float = 0.5,
              exclude: np.ndarray | None = None) -> np.ndarray:
    """(N,) True on samples inside quiet intervals at least ``min_s`` long: the rolling std (over win_s) of every gyro
    axis under gyr_std_rad_s and of every specific-force axis under acc_std_m_s2 (``ImuSeq.rest``: where the gyro
    bias is re-measured and frozen samples are bridged)."""
    n = len(t_s)
    w = _window_samples(t_s, win_s)
    if n <= w:
        return np.zeros(n, bool)
    gs = _rolling_std(gyr_rad_s, w).max(axis=1)
    a_s = _rolling_std(acc_m_s2, w).max(axis=1)
    quiet = (gs < gyr_std_rad_s) & (a_s < acc_std_m_s2)
    if exclude is not None:
        quiet &= ~(_rolling_std(exclude[:, None].astype(float), w)[:, 0] > 0) & ~exclude[:len(quiet)]
    m = _spread(quiet, w, n)
    for a, b in intervals(m, t_s):
        if b - a < min_s:
            m[(t_s >= a) & (t_s <= b)] = False
    return m


def frozen_gyro_mask(t_s: np.ndarray, gyr_counts: np.ndarray, rest_level: np.ndarray, win_s: float = 0.3,
                     max_std_counts: float = 0.6, min_dev_counts: float = 4.0) -> np.ndarray:
    """(N,) True where the raw gyro channels (N, 3 counts) are stuck away from the rest level."""
    n = len(t_s)
    w = _window_samples(t_s, win_s)
    if n <= w:
        return np.zeros(n, bool)
    sd = _rolling_std(gyr_counts, w)
    rg = _rolling_range(gyr_counts, w)
    c1 = np.vstack([np.zeros(3), np.cumsum(gyr_counts, axis=0)])
    mean = (c1[w:] - c1[:-w]) / w
    frozen = (sd.max(axis=1) < max_std_counts) & (rg.min(axis=1) == 0) & \
        (np.abs(mean - rest_level).max(axis=1) > min_dev_counts)
    return _spread(frozen, w, n)


def clipped_mask(x: np.ndarray, floor: float, min_run: int = CLIP_MIN_RUN,
                 min_samples: int = CLIP_MIN_SAMPLES) -> tuple[np.ndarray, list]:
    """(N, C) True on the samples of x (N, C) that sit at a clipping level of their channel: its largest or smallest
    value, at least ``floor`` in magnitude, held in runs of ``min_run`` or more samples by at least ``min_samples``
    samples. Also the levels found, as (channel, level, samples at it)."""
    out = np.zeros(x.shape, bool)
    found = []
    for c in range(x.shape[1]):
        col = x[:, c]
        for v in sorted({float(col.max()), float(col.min())}, reverse=True):
            m = col == v
            a, b = runs(m)
            held = int((b - a)[b - a >= min_run].sum())
            if abs(v) >= floor and held >= min_samples:
                out[:, c] |= m
                found.append((c, v, int(m.sum())))
    return out, found


def neighbours_line(t_s: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(N - 2, C): at each sample of x (N, C) but the first and last, the line through its two neighbours at its
    stamp (t_s (N,) s)."""
    f = (t_s[1:-1] - t_s[:-2]) / (t_s[2:] - t_s[:-2])
    return x[:-2] + (x[2:] - x[:-2]) * f[:, None]


def spike_mask(t_s: np.ndarray, x: np.ndarray, floor: float, ok: np.ndarray | None = None,
               ratio: float = SPIKE_RATIO, context: int = SPIKE_CONTEXT) -> np.ndarray:
    """(N,) True at the isolated one-sample spikes of x (N, C): a sample whose distance (norm over C) from the line
    through its two neighbours (in time t_s (N,) s) is beyond ``floor`` and ``ratio`` times that of every other
    sample within ``context`` samples of it (its two neighbours aside: a spike moves each of theirs by half its
    own). Only samples that are ``ok`` (N,) with ok neighbours are tested (default: all but the two ends); of two
    such samples side by side neither is a spike unless it is the farther off by more than 1 / SIDE_BY_SIDE."""
    n = len(t_s)
    out = np.zeros(n, bool)
    if n < 3:
        return out
    d = np.zeros(n)
    d[1:-1] = np.linalg.norm(x[1:-1] - neighbours_line(t_s, x), axis=1)
    near = np.zeros(n)  # the largest distance within context samples, the sample and its neighbours aside
    for k in range(2, context + 1):
        near[k:] = np.maximum(near[k:], d[:-k])
        near[:-k] = np.maximum(near[:-k], d[k:])
    cand = np.zeros(n, bool)
    cand[1:-1] = (d[1:-1] > floor) & (d[1:-1] > ratio * near[1:-1])
    if ok is not None:
        cand[1:-1] &= ok[1:-1] & ok[:-2] & ok[2:]
    # a spike's neighbours are half as far off their lines: a candidate beside one at least SIDE_BY_SIDE as far off
    # is not one (nor are two spikes side by side)
    out[1:-1] = cand[1:-1] & ~(cand[:-2] & (d[:-2] >= SIDE_BY_SIDE * d[1:-1])) & \
        ~(cand[2:] & (d[2:] >= SIDE_BY_SIDE * d[1:-1]))
    return out


class SpikeWatch:
    """spike_mask and pipeline.despike for a stream, each sample's rate and specific force (3,) judged on the samples
    within SPIKE_CONTEXT + 2 of it, as the whole recording's spike_mask judges it (every sample ok): ``push`` gives
    back the samples that have as many after them, each a spike put on its neighbours' line, ``finish`` the rest.
    Each sample leaves SPIKE_CONTEXT + 2 samples after it arrives."""

    FLOORS = (SPIKE_GYR_FLOOR_RAD_S, SPIKE_ACC_FLOOR_M_S2)

    def __init__(self, context: int = SPIKE_CONTEXT):
        self.c = context
        self.win: list = []  # (t_s, rate, specific force, payload) as read: the newest and up to 2 c + 4 before it
        self.next = 0  # the index in win of the next sample to leave
        self.found = [0, 0]  # spikes of the rate, of the specific force

    def push(self, t_s: float, gyr, acc, payload=None) -> list:
        """Take a sample; return the (t_s, rate, specific force, payload) that may leave now, in order."""
        self.win.append((t_s, np.asarray(gyr, float), np.asarray(acc, float), payload))
        out = []
        while len(self.win) - 1 - self.next >= self.c + 2:
            out.append(self._leave())
        return out

    def finish(self) -> list:
        """The samples still held, at the end of the stream."""
        out = []
        while self.next < len(self.win):
            out.append(self._leave())
        return out

    def _leave(self):
        k = self.next
        t_s, *xs, payload = self.win[k]
        if 0 < k < len(self.win) - 1:
            three = self.win[k - 1:k + 2]
            t3 = np.array([s[0] for s in three])
            for j, floor in enumerate(self.FLOORS):
                line = neighbours_line(t3, np.array([s[j + 1] for s in three]))[0]
                if np.linalg.norm(xs[j] - line) > floor and self._is_spike(k, j + 1, floor):
                    xs[j] = line
                    self.found[j] += 1
        self.next += 1
        drop = self.next - (self.c + 2)  # samples no later judgement reads
        if drop > 0:
            del self.win[:drop]
            self.next -= drop
        return (t_s, *xs, payload)

    def _is_spike(self, k: int, j: int, floor: float) -> bool:
        lo = max(0, k - self.c - 2)
        w = self.win[lo:k + self.c + 3]
        return bool(spike_mask(np.array([s[0] for s in w]), np.array([s[j] for s in w]), floor)[k - lo])


class ClipWatch:
    """clipped_mask for a stream, causally: per channel the largest and smallest value so far and how many samples
    have held each in runs of ``min_run`` or more; ``push`` says whether a sample sits at a level so held by at least
    ``min_samples`` samples (from the sample that completes that count on). A value beyond a level starts it anew
    (that level was not the full scale)."""

    def __init__(self, floor: float, channels: int = 3, min_run: int = CLIP_MIN_RUN,
                 min_samples: int = CLIP_MIN_SAMPLES):
        self.floor, self.min_run, self.min_samples = floor, min_run, min_samples
        # per channel and side (largest, smallest): [level, current run at it, samples held in runs >= min_run]
        self.sides = [[[-np.inf, 0, 0], [np.inf, 0, 0]] for _ in range(channels)]
        self.clipped = 0  # samples push has called clipped

    def push(self, x) -> bool:
        """Whether any channel of sample x (C,) sits at its clipping level."""
        out = False
        for c, v in enumerate(x):
            for sign, side in zip((1.0, -1.0), self.sides[c]):
                if sign * v > sign * side[0]:
                    side[:] = [v, 1, 0]
                elif v == side[0]:
                    side[1] += 1
                    side[2] += self.min_run if side[1] == self.min_run else int(side[1] > self.min_run)
                else:
                    side[1] = 0
                out |= v == side[0] and abs(v) >= self.floor and side[2] >= self.min_samples
        self.clipped += out
        return out
