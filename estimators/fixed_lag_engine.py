"""The fixed-lag smoother's engine: the iSAM2 window, its keyframes and factors as samples arrive, and the saved
input log (``smoother_fixed_lag``, estimators/fixed_lag.py, is the estimator around it)."""
from __future__ import annotations

import collections
import math

import numpy as np

from orientrack.data import quat
from orientrack.data.model import InputError
from . import kernels as K
from .base import held_over_step, known_steps
from .graph import (BIAS_DT_S, INIT_TILT_STD_RAD, ROBUST_LOSS, SMOOTHER_GYR_FLOOR, STILL_BLOCK_S, acc_sigmas,
                    bias_links, blend_between_keys, interval_factors, rest_blocks, rest_interval_factor,
                    rest_window_blocks, trailing_acc)


_NO_LP = (math.nan, math.nan, math.nan)
_NO_LP_SPREAD = _NO_LP + (math.nan, 0.0)  # the low-pass, its mean squared deviation and its share of saturated samples
# a step without rate longer than this (s; in practice a gap whose rotation is unknown) leaves the per-sample
# attitude, the next keyframe's starting estimate, relevelled to the specific force (heading kept), not held
RELEVEL_S = 0.1
# a keyframe whose estimate tilts the per-sample attitude by more than this restarts the accelerometer low-pass: it
# was built in a world frame that far off, and would pull the tilt back towards it (after a gap whose rotation is
# unknown); the corrections of ordinary tracking are smaller
LP_RESTART_TILT_RAD = math.radians(2.0)
_LP_RESTART_XY2 = 1.0 - math.cos(LP_RESTART_TILT_RAD)  # 2 (x^2 + y^2) of a correction quaternion at that tilt
# each keyframe's gravity-direction sigma times 1 + SATURATED_SIGMA_GAIN * s, s the share of saturated samples in
# the specific-force low-pass
SATURATED_SIGMA_GAIN = 100.0
# iSAM2 relinearises a variable whose update exceeds RELIN_THRESHOLD_RAD, checked every RELIN_SKIP-th update, only
# down the Bayes tree from the cliques the new factors touch (gtsam's enablePartialRelinearizationCheck)
RELIN_THRESHOLD_RAD = 1e-3
RELIN_SKIP = 1
RELIN_PARTIAL = True
INIT_YAW_STD_RAD = 1e-3  # prior std of the initial heading (the world yaw's gauge), rad


class InputLog:
    """Growable float64 buffer of pushed rows (9 numbers each): the saved state of the fixed-lag smoother."""

    def __init__(self):
        self._a = np.empty((1024, 9))
        self._n = 0

    def extend(self, rows: list) -> None:
        m = len(rows)
        if self._n + m > len(self._a):
            a = np.empty((max(2 * len(self._a), self._n + m), 9))
            a[:self._n] = self._a[:self._n]
            self._a = a
        self._a[self._n:self._n + m] = rows
        self._n += m

    def rows(self) -> np.ndarray:
        return self._a[:self._n]

    def __len__(self) -> int:
        return self._n

    def __deepcopy__(self, memo):
        c = InputLog()
        c.extend(self.rows())
        return c


class Engine:
    """The online fixed-lag smoother (params p: FixedLagParams): push one sample, get the filtered orientation at
    its stamp.

    Memory stays bounded: only the newest keyframe's estimate is kept (iSAM2 marginalises what leaves the
    window); the lagged output adds the keyframes and samples not yet written out (delay_s of them) and the
    finished rows until they are taken."""

    def __init__(self, p, q0, b0, gyr_density: float, g_rest: float, kappa: float, bias_std: float, end_timed: bool):
        from . import gtsam_adapter as ga
        self.ga, self.p = ga, p
        self.end = end_timed  # a sample's rate covers the step that ends at it (else the step that starts at it)
        self.q0, self.b0 = np.asarray(q0, float), np.asarray(b0, float)
        self.gyr_density = max(gyr_density, SMOOTHER_GYR_FLOOR)
        self.g_rest, self.kappa, self.bias_std = g_rest, kappa, bias_std
        # gravity directions from the specific force low-passed in the estimated world frame where tau_acc_s is set
        self.lowpass = p.tau_acc_s is not None
        self.fl = ga.FixedLag(p.lag_s, RELIN_THRESHOLD_RAD, RELIN_SKIP, RELIN_PARTIAL)
        self.buf: list = []  # samples since the last keyframe, that keyframe's sample first
        self.nk = 0  # keyframes so far; the newest is nk - 1
        self.t_first = self.t_key = 0.0  # stamps of the first and the newest keyframe
        self.q_key = self.q0.copy()  # filtered estimate of the newest keyframe (data up to it)
        self.cov_key = None  # its world-frame 3x3 marginal (output_cov)
        self.seg = 0
        self.lagged = p.output == "lagged"
        self.delay = p.lag_s if p.delay_s is None else p.delay_s
        self.pending: list[tuple[int, float, int]] = []  # lagged: (keyframe, stamp, bias segment) not yet taken
        self.lag_q: dict[int, np.ndarray] = {}  # lagged: keyframe j delay s after its stamp (or leaving the window)
        self.lag_b: dict[int, np.ndarray] = {}  # lagged: bias of the interval that ends at keyframe j
        self.lag_c: dict[int, np.ndarray] = {}  # lagged, output_cov: keyframe j's world-frame marginal when taken
        self.key_rows: dict[int, np.ndarray] = {}  # lagged: rows of keyframe j - 1 to j, not yet written out
        self.out_rows: list[tuple] = []  # lagged: finished (t, quat wxyz, bias xyz, cov or None) rows not yet taken
        # rest factors: running sums of the newest rest blocks ([block, count, gyro xyz, acc xyz, any without rate]),
        # the recent keyframes (index, stamp) and the intervals already given a zero-rotation factor
        self.rest_on = p.rest_factors
        self.rest_w = rest_window_blocks(p)
        self.blocks: collections.deque = collections.deque()
        self.block_scr = np.empty((8, 9))  # push_rows: the newest block and the blocks it starts
        self.tail_s = (self.rest_w + 2) * STILL_BLOCK_S + p.key_dt_s
        self.recent_keys: collections.deque = collections.deque()
        self.rest_done: set = set()
        self.n_rest = 0
        self.finished = False
        self.n = 0
        self.q = tuple(self.q0)
        self.b = self.b0.copy()
        self.lp = _NO_LP_SPREAD  # tau_acc_s set: the specific force low-passed in the estimated world frame (NaN:
        # restart), its mean squared deviation from that, and the share of saturated samples in it
        self.lp_body = _NO_LP  # the same in the current orientation's body frame

    # --- per sample
    def push(self, t, g0, g1, g2, a0, a1, a2, gv, av) -> tuple:
        """One sample (push_rows of one row); the filtered orientation at its stamp."""
        s = (t, g0, g1, g2, a0, a1, a2, gv, av)
        self.push_rows(np.array([s], float), [s], 0, np.empty((1, 4)))
        return self.q

    def push_rows(self, arr: np.ndarray, rows: list, k: int, out_q: np.ndarray) -> int:
        """Samples rows[k], rows[k + 1], ... (t, gyr xyz, acc xyz, gyr_valid, acc_valid; arr: the same rows as an
        (n, 9) float array) through the compiled per-sample step (kernels.fixed_lag_advance), up to and including
        the first that closes a keyframe (then closed); out_q[k:] the filtered orientation at each. Returns the
        index of the next row to push."""
        if self.finished:
            raise InputError("smoother_fixed_lag: the lagged stream was finished; start a new estimator")
        if self.n == 0:
            self._start(rows[k])
            out_q[k] = self.q
            return k + 1
        p, scr = self.p, self.block_scr
        while True:
            if self.rest_on:
                scr[0] = self.blocks[-1]
            q, lp, lpb = np.array(self.q), np.array(self.lp), np.array(self.lp_body)
            j, code, nbl = K.fixed_lag_advance(arr, k, np.array(self.buf[-1], float), q, self.b, lp, lpb, self.end,
                                               self.lowpass, p.tau_acc_s if self.lowpass else 0.0, p.key_dt_s,
                                               self.t_key, self.rest_on, self.t_first, STILL_BLOCK_S, scr, out_q,
                                               RELEVEL_S)
            last = j + 1 if code == 1 else j  # rows[k:last] were stepped
            if last > k:
                self.buf.extend(rows[k:last])
                if self.rest_on:
                    self.blocks[-1] = self._block_row(scr[0])
                    for row in scr[1:nbl]:
                        self._append_block(self._block_row(row))
                self.q, self.lp, self.lp_body = tuple(q.tolist()), tuple(lp.tolist()), tuple(lpb.tolist())
                self.n += last - k
                if code == 1:
                    self._keyframe()
                    out_q[j] = self.q
            if code != 2:
                return last
            # rows[j] starts a block beyond the next one (a gap) or beyond the scratch rows: open those before it
            self._open_blocks(self._block(rows[j][0]) - 1)
            k = j

    def _start(self, s) -> None:
        """The first sample: the clock origin of the rest blocks, its own block, the first keyframe."""
        t, g0, g1, g2, a0, a1, a2, gv, _ = s
        self.t_first = t
        if self.rest_on:
            self.blocks.append([self._block(t), 1, 0.0 + g0, 0.0 + g1, 0.0 + g2, 0.0 + a0, 0.0 + a1, 0.0 + a2, not gv])
        self._first(s)
        self.n = 1

    def _first(self, s) -> None:
        ga = self.ga
        g = ga.Graph()
        g.prior_rot(0, self.q0, np.array([INIT_TILT_STD_RAD, INIT_TILT_STD_RAD, INIT_YAW_STD_RAD]))
        g.prior_bias(0, self.b0, self.bias_std)
        g.insert_rot(0, self.q0)
        g.insert_bias(0, self.b0)
        self.buf = [s]
        self._attitude(g, 0, np.array(self.buf, float))
        self.fl.update(g, dict([ga.FixedLag.stamp_rot(0, s[0]), ga.FixedLag.stamp_bias(0, s[0])]))
        if self.rest_on:
            self.recent_keys.append((0, s[0]))
        self._newest(0, s[0], 0)

    def _newest(self, i: int, t: float, seg: int) -> None:
        """Keyframe i (stamp t, its interval in bias segment seg) has just been estimated."""
        self.nk, self.t_key = i + 1, t
        self.q_key, self.b = self.fl.rot(i), self.fl.bias(seg)
        if self.p.output_cov:
            R = quat.to_matrix(self.q_key)
            self.cov_key = R @ self.fl.rot_cov(i) @ R.T
        if self.lagged:
            self.pending.append((i, t, seg))
            while self.delay < self.p.lag_s and self.pending and self.pending[0][1] <= t - self.delay:
                self._capture_lagged()
        if self.lowpass and not math.isnan(self.lp[0]):
            # x, y of the keyframe's correction q_key * q^-1 (world frame): its tilt exceeds LP_RESTART_TILT_RAD?
            a0, a1, a2, a3 = self.q_key.tolist()
            b0, b1, b2, b3 = self.q
            dx = a1 * b0 - a0 * b1 - a2 * b3 + a3 * b2
            dy = a2 * b0 - a0 * b2 + a1 * b3 - a3 * b1
            if 2.0 * (dx * dx + dy * dy) > _LP_RESTART_XY2:
                self.lp, self.lp_body = _NO_LP_SPREAD, _NO_LP
        self.q = tuple(self.q_key)

    def _attitude(self, g, i: int, arr: np.ndarray) -> None:
        """Gravity-direction factor at keyframe i from the buffered samples arr (rows of push's arguments),
        rotated into keyframe i's frame; none if a sample is saturated."""
        if not arr[:, 8].all():
            return
        if self.lowpass and not math.isnan(self.lp_body[0]):  # the low-pass in this keyframe's frame
            mean = np.array(self.lp_body)
            na = float(np.linalg.norm(mean))
            if na > 1e-6:
                sigma, gate = self.p.acc_sigma_rad, self.p.acc_spread_gate_m_s2
                if gate is not None and not math.isnan(self.lp[3]):
                    sigma *= math.sqrt(1.0 + self.lp[3] / gate ** 2)
                if self.lp[4] > 0.0:
                    sigma *= 1.0 + SATURATED_SIGMA_GAIN * self.lp[4]
                g.attitude(i, mean / na, sigma, ROBUST_LOSS, self.p.robust_k)
            return
        gyr, valid = self._step_rates(arr[:, 0], arr[:, 1:4], arr[:, 7] > 0)
        cut = np.flatnonzero(~valid[:-1] & (np.diff(arr[:, 0]) > RELEVEL_S))
        if cut.size:  # the samples before a step of unknown rotation cannot be turned into this keyframe's frame
            arr, gyr, valid = arr[cut[-1] + 1:], gyr[cut[-1] + 1:], valid[cut[-1] + 1:]
        mean, spread = trailing_acc(arr[:, 0], gyr, arr[:, 4:7], valid, self.b)
        sigma, na = acc_sigmas(self.p, mean[None, :], np.array([spread]), self.g_rest)
        if na[0] < 1e-6:
            return
        g.attitude(i, mean / na[0], float(sigma[0]), ROBUST_LOSS, self.p.robust_k)

    def _step_rates(self, t: np.ndarray, gyr: np.ndarray, valid: np.ndarray):
        """Buffered rates (m, 3) and flags re-indexed so that entry k holds over the step after sample k (at stamps
        t), a step longer than UNKNOWN_GAP_S without rate."""
        gyr, valid = held_over_step("end" if self.end else "start", gyr, valid)
        return np.ascontiguousarray(gyr), known_steps(t, valid)

    def _keyframe(self) -> None:
        ga, p = self.ga, self.p
        i = self.nk - 1  # the interval i -> i + 1 ends at the newest sample
        arr = np.array(self.buf, float)
        t, gyr, valid = arr[:, 0], arr[:, 1:4], arr[:, 7].astype(bool)
        t_new = float(t[-1])
        seg = int(math.floor((self.t_key - self.t_first) / BIAS_DT_S))
        g = ga.Graph()
        stamps = dict([ga.FixedLag.stamp_rot(i + 1, t_new)])
        if seg != self.seg:
            bias_links(g, p, self.seg, seg)
            for j in range(self.seg, seg):
                g.insert_bias(j + 1, self.b)
                stamps.update([ga.FixedLag.stamp_bias(j + 1, t_new)])
            self.seg = seg
        else:  # keep the current bias variable inside the window
            stamps.update([ga.FixedLag.stamp_bias(seg, t_new)])
        gyr, valid = self._step_rates(t, gyr, valid)
        interval_factors(ga, g, p, self.gyr_density, self.kappa, self.b0, gyr[:-1], np.diff(t), valid[:-1], i, seg,
                         self.q_key)
        g.insert_rot(i + 1, np.array(self.q))
        self._close_keyframe(g, i + 1, t_new, seg, stamps, arr)

    def _close_keyframe(self, g, k: int, t_new: float, seg: int, stamps: dict, arr) -> None:
        """Keyframe k's gravity-direction and rest factors, then the update with them; the buffer restarts at it."""
        self._attitude(g, k, arr)
        if self.lagged:
            self.key_rows[k] = arr
        if self.rest_on:
            self._rest(g, k, t_new)
        # lagged: keyframes this update marginalises (older than the lag) must be taken before it
        while self.pending and self.pending[0][1] < t_new - self.p.lag_s:
            self._capture_lagged()
        self.fl.update(g, stamps)
        self._newest(k, t_new, seg)
        self.buf = [self.buf[-1]]

    def _block(self, t: float) -> int:
        return int(math.floor((t - self.t_first) / STILL_BLOCK_S + 1e-9))

    @staticmethod
    def _block_row(row) -> list:
        """A rest block [block, count, gyro sums xyz, acc sums xyz, any without rate] from fixed_lag_advance's row."""
        b, c, g0, g1, g2, a0, a1, a2, bad = row.tolist()
        return [int(b), int(c), g0, g1, g2, a0, a1, a2, bad != 0]

    def _append_block(self, e: list) -> None:
        """A new newest rest block; the newest rest_w + 3 are kept."""
        self.blocks.append(e)
        if len(self.blocks) > self.rest_w + 3:
            self.blocks.popleft()

    def _open_blocks(self, bid: int) -> None:
        """Empty rest blocks after the newest up to block bid: a gap leaves empty blocks, as in the batch."""
        while self.blocks[-1][0] < bid:
            self._append_block([self.blocks[-1][0] + 1, 0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, False])

    def _rest(self, g, newest: int, t_new: float) -> None:
        """Zero-rotation factors for the recent keyframe intervals whose blocks the newest blocks show inside a
        still window (the batch smoother's rest_blocks on what has been seen; keyframes still inside the lag)."""
        rk = self.recent_keys
        rk.append((newest, t_new))
        while rk and rk[0][1] < t_new - self.tail_s:
            rk.popleft()
        if len(rk) < 2 or len(self.blocks) < self.rest_w:
            return
        arr = np.array(self.blocks, float)
        first = int(arr[0, 0])
        covered = rest_blocks(arr[:, 1], arr[:, 2:5], arr[:, 5:8], arr[:, 8] > 0, self.b0, self.p)
        if not covered.any():
            return
        for (j, tj), (_, tj1) in zip(list(rk)[:-1], list(rk)[1:]):
            ba, bb = self._block(tj) - first, self._block(tj1) - first
            if j in self.rest_done or ba < 0 or tj < t_new - self.p.lag_s + self.p.key_dt_s:
                continue
            if covered[ba:bb + 1].all():
                rest_interval_factor(g, self.p, j, tj1 - tj)
                self.rest_done.add(j)
                self.n_rest += 1
        self.rest_done = {j for j in self.rest_done if j >= rk[0][0]}

    def _capture_lagged(self) -> None:
        j, _, seg = self.pending.pop(0)
        self.lag_q[j] = self.fl.rot(j)
        self.lag_b[j] = self.fl.bias(seg)
        if self.p.output_cov:
            R = quat.to_matrix(self.lag_q[j])
            self.lag_c[j] = R @ self.fl.rot_cov(j) @ R.T
        if j > 0:
            self._write_interval(j - 1)

    def _write_interval(self, i: int) -> None:
        """Lagged rows of the samples from keyframe i up to (not including) keyframe i + 1: forward from i and
        backward from i + 1 with that interval's bias, blended in time, and the covariance of the keyframe at or
        after each sample (as the batch smoother)."""
        rows = self.key_rows.pop(i + 1)  # keyframe i's sample to keyframe i + 1's
        m = len(rows) - 1
        bias = self.lag_b[i + 1]
        q = np.empty((len(rows), 4))
        gyr, valid = self._step_rates(rows[:, 0], rows[:, 1:4], rows[:, 7] > 0)
        blend_between_keys(rows[:, 0], gyr, valid,
                           np.array([0, m], np.int64), np.array([self.lag_q.pop(i), self.lag_q[i + 1]]),
                           bias[None, :].copy(), q)
        ci, cn = self.lag_c.pop(i, None), self.lag_c.get(i + 1)
        self.out_rows.extend(zip(rows[:m, 0].tolist(), q[:m], [bias] * m, [ci] + [cn] * (m - 1)))
        del self.lag_b[i]

    def finish(self) -> None:
        """End of the stream: close the last interval at the newest sample, take every estimate still in the
        window and write the remaining lagged rows (the newest sample's included)."""
        if self.finished or self.n == 0:
            return
        if len(self.buf) > 1:
            self._keyframe()
        while self.pending:
            self._capture_lagged()
        if self.lagged:
            j = self.nk - 1
            self.out_rows.append((self.t_key, self.lag_q[j], self.lag_b[j], self.lag_c.get(j)))
        self.finished = True

    def take(self) -> list:
        """Lagged rows finished since the last call, oldest first."""
        rows, self.out_rows = self.out_rows, []
        return rows
