"""Quaternion and rotation helpers, vectorised over leading axes.

One order everywhere inside the project: (w, x, y, z), Hamilton product, active rotations.
A quaternion ``q_wb`` maps body-frame vectors to the world frame: ``v_w = q_wb * v_b * q_wb^-1``.
"""
from __future__ import annotations

import numpy as np

EZ = np.array([0.0, 0.0, 1.0])


UNIT_TOL = 1e-3  # |norm - 1| allowed for a quaternion read from a file


def normalize(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def conj(q: np.ndarray) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b."""
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def exp(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, axis * angle) to unit quaternion."""
    v = np.asarray(rotvec, dtype=float)
    ang = np.linalg.norm(v, axis=-1, keepdims=True)
    half = 0.5 * ang
    # sin(half)/ang with its series near zero
    k = np.where(ang > 1e-8, np.sin(half) / np.where(ang > 1e-8, ang, 1.0), 0.5 - ang**2 / 48.0)
    return np.concatenate([np.cos(half), v * k], axis=-1)


def log(q: np.ndarray) -> np.ndarray:
    """Unit quaternion to rotation vector (rad) with angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., :1] < 0, -q, q)
    w = np.clip(q[..., :1], -1.0, 1.0)
    xyz = q[..., 1:]
    s = np.linalg.norm(xyz, axis=-1, keepdims=True)
    ang = 2.0 * np.arctan2(s, w)
    k = np.where(s > 1e-12, ang / np.where(s > 1e-12, s, 1.0), 2.0 / np.maximum(w, 1e-12))
    return xyz * k


def angle(q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) of unit quaternions."""
    q = np.asarray(q, dtype=float)
    return 2.0 * np.arctan2(np.linalg.norm(q[..., 1:], axis=-1), np.abs(q[..., 0]))


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v by q: q * v * q^-1."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def to_matrix(q: np.ndarray) -> np.ndarray:
    q = normalize(q)
    w, x, y, z = np.moveaxis(q, -1, 0)
    R = np.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
            2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
            2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return R.reshape(q.shape[:-1] + (3, 3))


def from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) to quaternions with w >= 0 (Shepperd's method)."""
    R = np.asarray(R, dtype=float)
    shp = R.shape[:-2]
    R = R.reshape(-1, 3, 3)
    tr = np.trace(R, axis1=1, axis2=2)
    cand = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    i = np.argmax(cand, axis=1)
    q = np.empty((len(R), 4))
    for k in range(4):
        m = i == k
        if not m.any():
            continue
        r = R[m]
        if k == 0:
            s = 2.0 * np.sqrt(1.0 + tr[m])
            q[m] = np.stack([0.25 * s, (r[:, 2, 1] - r[:, 1, 2]) / s, (r[:, 0, 2] - r[:, 2, 0]) / s,
                             (r[:, 1, 0] - r[:, 0, 1]) / s], axis=1)
        else:
            a, b, c = [(0, 1, 2), (1, 2, 0), (2, 0, 1)][k - 1]
            s = 2.0 * np.sqrt(np.maximum(1.0 + r[:, a, a] - r[:, b, b] - r[:, c, c], 1e-300))
            out = np.empty((m.sum(), 4))
            out[:, 0] = (r[:, c, b] - r[:, b, c]) / s
            out[:, 1 + a] = 0.25 * s
            out[:, 1 + b] = (r[:, b, a] + r[:, a, b]) / s
            out[:, 1 + c] = (r[:, c, a] + r[:, a, c]) / s
            q[m] = out
    q = normalize(q)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(shp + (4,))


def from_two_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Shortest-arc rotation q with rotate(q, a/|a|) == b/|b|."""
    a = normalize(a)
    b = normalize(b)
    w = 1.0 + np.sum(a * b, axis=-1, keepdims=True)
    xyz = np.cross(a, b)
    q = np.concatenate([w, xyz], axis=-1)
    anti = w[..., 0] < 1e-9
    if np.any(anti):
        # 180 deg: any axis perpendicular to a
        perp = np.cross(a, np.array([1.0, 0.0, 0.0]))
        small = np.linalg.norm(perp, axis=-1) < 1e-6
        perp = np.where(small[..., None], np.cross(a, np.array([0.0, 1.0, 0.0])), perp)
        q = np.where(anti[..., None], np.concatenate([np.zeros_like(w), normalize(perp)], axis=-1), q)
    return normalize(q)


def tilt_from_acc(acc_b: np.ndarray) -> np.ndarray:
    """Orientation q_wb with zero yaw whose world z maps to the measured specific force (points up at rest)."""
    return conj(from_two_vectors(EZ, acc_b))


def yaw_quat(yaw_rad: np.ndarray) -> np.ndarray:
    yaw = np.asarray(yaw_rad, dtype=float)
    z = np.zeros_like(yaw)
    return np.stack([np.cos(yaw / 2), z, z, np.sin(yaw / 2)], axis=-1)


def twist_swing_z(q: np.ndarray):
    """Decompose q = twist_z(theta) * swing, swing about a horizontal axis. Returns (theta rad, swing angle rad)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = np.moveaxis(q, -1, 0)
    theta = 2.0 * np.arctan2(z, w)
    # |swing|: cos(s/2) = sqrt(w^2 + z^2)
    swing = 2.0 * np.arctan2(np.sqrt(x * x + y * y), np.sqrt(w * w + z * z))
    return wrap(theta), swing


def wrap(a: np.ndarray) -> np.ndarray:
    """Wrap angles (rad) to (-pi, pi]."""
    return -((-np.asarray(a) + np.pi) % (2 * np.pi) - np.pi)


def to_euler_zyx(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) rad of q_wb = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = to_matrix(q)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def from_euler_zyx(rpy: np.ndarray) -> np.ndarray:
    rpy = np.asarray(rpy, dtype=float)
    ex = np.zeros(rpy.shape[:-1] + (3,))
    qx = exp(ex + np.array([1.0, 0, 0]) * rpy[..., :1])
    qy = exp(ex + np.array([0, 1.0, 0]) * rpy[..., 1:2])
    qz = exp(ex + np.array([0, 0, 1.0]) * rpy[..., 2:3])
    return mul(qz, mul(qy, qx))


def make_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions lie in the same hemisphere."""
    q = np.array(q, dtype=float)
    if len(q) < 2:
        return q
    d = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([[1.0], np.cumprod(np.where(d < 0, -1.0, 1.0))])
    return q * flips[:, None]


def slerp(t_src: np.ndarray, q_src: np.ndarray, t_dst: np.ndarray) -> np.ndarray:
    """Spherical interpolation of q_src (at increasing t_src) to t_dst; t_dst must lie within [t_src[0], t_src[-1]]."""
    t_src = np.asarray(t_src, dtype=float)
    t_dst = np.asarray(t_dst, dtype=float)
    if t_dst.size and (t_dst.min() < t_src[0] - 1e-12 or t_dst.max() > t_src[-1] + 1e-12):
        raise ValueError("slerp: query times outside the source range (no extrapolation)")
    q_src = make_continuous(q_src)
    i = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 2)
    dt = t_src[i + 1] - t_src[i]
    u = np.clip((t_dst - t_src[i]) / np.where(dt > 0, dt, 1.0), 0.0, 1.0)
    q0 = q_src[i]
    rel = mul(conj(q0), q_src[i + 1])
    return normalize(mul(q0, exp(log(rel) * u[:, None])))
