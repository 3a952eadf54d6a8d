"""Scalar quaternion kernels compiled with numba (w, x, y, z order), shared by the compiled estimators."""
from __future__ import annotations

import math

import numba as nb
import numpy as np

from orientrack.data.model import UNKNOWN_GAP_S

jit = nb.njit(cache=True, fastmath=False, nogil=True)
# for helpers that take a work record (a tuple of many arrays): inlined where called, so that the record is not
# passed by value and each array's reference count not touched on every call
jit_inline = nb.njit(cache=True, fastmath=False, nogil=True, inline="always")


@jit
def qmul(a, b, out):
    w = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    x = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    y = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    z = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]
    out[0] = w
    out[1] = x
    out[2] = y
    out[3] = z


@jit
def qconj(q, out):
    """out = q^-1 of a unit quaternion (w, x, y, z)."""
    out[0] = q[0]
    out[1] = -q[1]
    out[2] = -q[2]
    out[3] = -q[3]


@jit
def qmatrix(q, R):
    """R (3, 3) = rotation matrix of the unit quaternion q (rotates body vectors into the world frame)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@jit
def qexp(v0, v1, v2, out):
    ang = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    h = 0.5 * ang
    if ang > 1e-8:
        k = math.sin(h) / ang
    else:
        k = 0.5 - ang * ang / 48.0
    out[0] = math.cos(h)
    out[1] = v0 * k
    out[2] = v1 * k
    out[3] = v2 * k


@jit
def qlog(q, out):
    w, x, y, z = q[0], q[1], q[2], q[3]
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s > 1e-12:
        k = 2.0 * math.atan2(s, w) / s
    else:
        k = 2.0 / max(w, 1e-12)
    out[0] = x * k
    out[1] = y * k
    out[2] = z * k


@jit
def qnormalize(q):
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= n


@jit
def rotate_inv(q, v, out):
    """out = q^-1 * v * q (world vector v into the body frame for q = q_wb)."""
    w, x, y, z = q[0], -q[1], -q[2], -q[3]
    tx = 2.0 * (y * v[2] - z * v[1])
    ty = 2.0 * (z * v[0] - x * v[2])
    tz = 2.0 * (x * v[1] - y * v[0])
    out[0] = v[0] + w * tx + (y * tz - z * ty)
    out[1] = v[1] + w * ty + (z * tx - x * tz)
    out[2] = v[2] + w * tz + (x * ty - y * tx)


@jit
def world_lowpass(q, acc, sat, dt, tau, lp, R, acc_w, out):
    """lp[0:3] (world frame, NaN to restart) += (1 - exp(-dt / tau)) (R(q) acc - lp[0:3]); out = lp[0:3] in q's body
    frame; lp[3] (NaN to restart) the specific force's mean squared deviation from it (m^2/s^4), and lp[4] the share
    of saturated samples in it (sat: this one is, its reading off by an unknown amount), low-passed with the same
    gain. acc: specific force (m/s^2, body), dt and tau in s; R (3, 3) and acc_w (3,) are work arrays (acc_w:
    R(q) acc). Linear acceleration averages out in a quasi-inertial frame over tau; gravity does not."""
    qmatrix(q, R)
    for i in range(3):
        acc_w[i] = R[i, 0] * acc[0] + R[i, 1] * acc[1] + R[i, 2] * acc[2]
    alpha = 1.0
    s = 1.0 if sat else 0.0
    if math.isnan(lp[0]):
        for i in range(3):
            lp[i] = acc_w[i]
        lp[4] = s
    else:
        alpha = 1.0 - math.exp(-dt / tau)
        for i in range(3):
            lp[i] += alpha * (acc_w[i] - lp[i])
        if s != 0.0 or lp[4] != 0.0:
            lp[4] += alpha * (s - lp[4])
    for i in range(3):
        out[i] = R[0, i] * lp[0] + R[1, i] * lp[1] + R[2, i] * lp[2]
    d2 = (acc_w[0] - lp[0]) ** 2 + (acc_w[1] - lp[1]) ** 2 + (acc_w[2] - lp[2]) ** 2
    lp[3] = d2 if math.isnan(lp[3]) else lp[3] + alpha * (d2 - lp[3])


@jit
def relevel(q, acc):
    """q <- r * q, r the least rotation about a world-horizontal axis that turns the specific force acc (body) to
    world up (half a turn about world x if it points straight down); the heading is kept. Nothing for a zero acc."""
    R = np.empty((3, 3))
    qmatrix(q, R)
    u0 = R[0, 0] * acc[0] + R[0, 1] * acc[1] + R[0, 2] * acc[2]
    u1 = R[1, 0] * acc[0] + R[1, 1] * acc[1] + R[1, 2] * acc[2]
    u2 = R[2, 0] * acc[0] + R[2, 1] * acc[1] + R[2, 2] * acc[2]
    s = math.sqrt(u0 * u0 + u1 * u1)
    r = np.empty(4)
    if s <= 1e-12 * abs(u2):  # vertical, or zero
        if u2 >= 0.0:
            return
        qexp(math.pi, 0.0, 0.0, r)
    else:
        ang = math.atan2(s, u2)
        qexp(u1 / s * ang, -u0 / s * ang, 0.0, r)
    tmp = np.empty(4)
    qmul(r, q, tmp)
    qnormalize(tmp)
    q[:] = tmp


@jit
def coning_rates(t, gyr, valid, prev, out):
    """out = gyr plus the coning term of each pair of consecutive samples (estimators.base.coning_corrected, which
    documents it); prev (6,) = [t_k-2, t_k-1, w_x, w_y, w_z, valid], updated in place."""
    t2, t1 = prev[0], prev[1]
    w0, w1, w2 = prev[2], prev[3], prev[4]
    ok1 = prev[5] > 0.5
    for k in range(t.shape[0]):
        a0, a1, a2 = gyr[k, 0], gyr[k, 1], gyr[k, 2]
        out[k, 0], out[k, 1], out[k, 2] = a0, a1, a2
        d_now, d_before = t[k] - t1, t1 - t2  # NaN before two samples: every comparison False
        if ok1 and valid[k] and d_now <= UNKNOWN_GAP_S and d_before <= UNKNOWN_GAP_S:
            c = min(d_now, d_before) / 12.0
            out[k, 0] += c * (w1 * a2 - w2 * a1)
            out[k, 1] += c * (w2 * a0 - w0 * a2)
            out[k, 2] += c * (w0 * a1 - w1 * a0)
        t2, t1 = t1, t[k]
        w0, w1, w2 = a0, a1, a2
        ok1 = bool(valid[k])
    prev[0], prev[1] = t2, t1
    prev[2], prev[3], prev[4] = w0, w1, w2
    prev[5] = 1.0 if ok1 else 0.0


@jit
def hold_rate(tw, gyr, valid, k):
    """tw[1:5] = sample k's rate (3) and its validity (1.0 / 0.0): the rate a step integrates."""
    tw[1] = gyr[k, 0]
    tw[2] = gyr[k, 1]
    tw[3] = gyr[k, 2]
    tw[4] = 1.0 if valid[k] else 0.0


@jit
def strapdown_step(q, w0, w1, w2, dt, dq, tmp, normalize):
    """q <- q * exp(omega dt): one strapdown step with body rate omega = (w0, w1, w2) rad/s over dt s (dq and tmp are
    (4,) work arrays); normalize: renormalise q after it. Every gyro integration in the estimators is this step."""
    qexp(w0 * dt, w1 * dt, w2 * dt, dq)
    qmul(q, dq, tmp)
    q[:] = tmp
    if normalize:
        qnormalize(q)


@jit
def fixed_lag_advance(rows, k0, prev, q, b, lp, lp_body, end, lowpass, tau, key_dt, t_key, rest, t_first, block_s,
                      blocks, out_q, relevel_s=math.inf):
    """The fixed-lag smoother's per-sample step over rows[k0:] (t, gyr xyz, acc xyz, gyr_valid, acc_valid; prev the
    row before rows[k0]): the strapdown of q (4,) with bias b, the world-frame low-pass lp[0:3] / lp_body (3,) and
    its spread lp[3] and saturated share lp[4] (acc_valid 0) of world_lowpass where lowpass is set (NaN after a
    sample without rate), the rest-block sums
    (rest: blocks (m, 9) rows [block, count, gyr xyz, acc xyz, any without rate], row 0 the current block) and out_q[k] = q.
    Stops after the first sample that closes a keyframe (t - t_key >= key_dt - dt / 2) or before one that would
    start a block beyond the next or beyond blocks' rows. Returns (index, code, blocks used): code 1, rows[index]
    closes a keyframe; code 2, rows[index] is not processed; code 0, every row is processed (index = len(rows)).
    A step longer than UNKNOWN_GAP_S has no rate whatever its flag (and marks its sample's rest block). A step
    without rate longer than relevel_s (s) turns q by an unknown rotation: q is relevelled to the sample's specific
    force (heading kept) if that is valid."""
    n = rows.shape[0]
    dq = np.empty(4)
    tmp = np.empty(4)
    R = np.empty((3, 3))
    aw = np.empty(3)
    acc = np.empty(3)
    nbl = 1
    for k in range(k0, n):
        t = rows[k, 0]
        if rest:
            bid = math.floor((t - t_first) / block_s + 1e-9)
            cb = blocks[nbl - 1, 0]
            if bid > cb + 1 or (bid == cb + 1 and nbl == blocks.shape[0]):
                return k, 2, nbl
            if bid == cb + 1:
                blocks[nbl, :] = 0.0
                blocks[nbl, 0] = cb + 1
                nbl += 1
            e = nbl - 1
            blocks[e, 1] += 1
            for i in range(6):
                blocks[e, 2 + i] += rows[k, 1 + i]
            if rows[k, 7] == 0:
                blocks[e, 8] = 1.0
        if k == k0:
            tp, p0, p1, p2, pv = prev[0], prev[1], prev[2], prev[3], prev[7]
        else:
            tp, p0, p1, p2, pv = rows[k - 1, 0], rows[k - 1, 1], rows[k - 1, 2], rows[k - 1, 3], rows[k - 1, 7]
        if end:
            p0, p1, p2, pv = rows[k, 1], rows[k, 2], rows[k, 3], rows[k, 7]
        dt = t - tp
        if dt > UNKNOWN_GAP_S:
            pv = 0.0
            if rest:
                blocks[nbl - 1, 8] = 1.0
        if pv != 0:
            strapdown_step(q, p0 - b[0], p1 - b[1], p2 - b[2], dt, dq, tmp, True)
        elif dt > relevel_s and rows[k, 8] != 0:
            acc[0], acc[1], acc[2] = rows[k, 4], rows[k, 5], rows[k, 6]
            relevel(q, acc)
        if lowpass:
            if pv == 0:
                for i in range(3):
                    lp[i] = math.nan
                    lp_body[i] = math.nan
                lp[3] = math.nan
            else:
                acc[0], acc[1], acc[2] = rows[k, 4], rows[k, 5], rows[k, 6]
                world_lowpass(q, acc, rows[k, 8] == 0, dt, tau, lp, R, aw, lp_body)
        for i in range(4):
            out_q[k, i] = q[i]
        if t - t_key >= key_dt - 0.5 * dt:
            return k, 1, nbl
    return n, 0, nbl


@jit
def gyro_integrate(t, gyr, valid, q, b, tw, end=False):
    """Strapdown integration: each step uses the rate of the sample that ends it (end: the sample covers the
    interval before its stamp) or of the one that starts it (zero-order hold of the previous sample's rate); a
    sample without rate (valid False) holds the orientation over its step, as does a step longer than UNKNOWN_GAP_S.

    q (4,) and b (3,) are the state; tw = [t_prev, w_prev_x, w_prev_y, w_prev_z, w_prev_valid] (t_prev NaN
    before the first sample). Returns (N, 4) orientations at t.
    """
    n = t.shape[0]
    out = np.empty((n, 4))
    dq = np.empty(4)
    tmp = np.empty(4)
    for k in range(n):
        if end:
            hold_rate(tw, gyr, valid, k)
        if not math.isnan(tw[0]) and tw[4] > 0.5 and t[k] - tw[0] <= UNKNOWN_GAP_S:
            strapdown_step(q, tw[1] - b[0], tw[2] - b[1], tw[3] - b[2], t[k] - tw[0], dq, tmp, True)
        tw[0] = t[k]
        hold_rate(tw, gyr, valid, k)
        out[k] = q
    return out


@jit
def tilt_corrected_init(t, gyr, acc, bias, valid, q0, gain):
    """Zero-order-hold integration of (gyr - bias) (bias (N, 3), rad/s) from q0 with a proportional tilt correction
    (Mahony, no integral term; gain in rad/s per unit direction error, 0 for plain integration); a sample without
    rate (valid False) holds the orientation over its step. Returns (N, 4) orientations at t."""
    n = t.shape[0]
    out = np.empty((n, 4))
    q = q0.copy()
    dq = np.empty(4)
    tmp = np.empty(4)
    up = np.array([0.0, 0.0, 1.0])
    g = np.empty(3)
    out[0] = q
    for k in range(n - 1):
        if not valid[k]:
            out[k + 1] = q
            continue
        rotate_inv(q, up, g)
        na = math.sqrt(acc[k, 0] ** 2 + acc[k, 1] ** 2 + acc[k, 2] ** 2)
        ex = ey = ez = 0.0
        if na > 1e-9:
            ax, ay, az = acc[k, 0] / na, acc[k, 1] / na, acc[k, 2] / na
            ex = ay * g[2] - az * g[1]
            ey = az * g[0] - ax * g[2]
            ez = ax * g[1] - ay * g[0]
        strapdown_step(q, gyr[k, 0] - bias[k, 0] + gain * ex, gyr[k, 1] - bias[k, 1] + gain * ey,
                       gyr[k, 2] - bias[k, 2] + gain * ez, t[k + 1] - t[k], dq, tmp, True)
        out[k + 1] = q
    return out


def dead_reckon(t, gyr, bias, q0):
    """Orientation (N, 4) at every stamp t (s) by zero-order-hold integration of (gyr - bias) (rad/s, bias (N, 3))
    from q0."""
    return tilt_corrected_init(t, gyr, np.zeros_like(gyr), bias, np.ones(len(t), np.bool_), q0, 0.0)
