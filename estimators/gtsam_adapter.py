"""Every gtsam call of the project, in one place (its Python API changes between releases).

Known differences handled here (gtsam 4.3): ``Rot3AttitudeFactor`` is now ``AttitudeFactorRot3``;
``PreintegratedRotationParams`` starts with an identity gyro covariance, which is a continuous-time
density (rad^2/s^2/Hz), so it must always be set; ``Rot3.toQuaternion().coeffs()`` is (x, y, z, w) -- we
go through rotation matrices instead; ``PreintegratedImuMeasurements`` (what ``ImuFactor`` takes) integrates
in the tangent space of the interval's start, which loses accuracy as the interval's rotation grows (0.18 deg
over 0.2 s at 14 rad/s, tens of degrees as it nears a full turn), so the IMU factors are ``GalileanImuFactor``
over ``PreintegratedImuMeasurementsG``, exact for rates and specific forces held over each step.
tests/test_gtsam_adapter.py exercises each function so a changed signature fails loudly.
"""
from __future__ import annotations

import numpy as np

try:
    import gtsam
except ImportError as e:  # pragma: no cover - gtsam is a runtime dependency
    raise ImportError("orientrack needs gtsam>=4.3,<4.4: pip install -e .") from e

from orientrack.data import quat

SUPPORTED = ((4, 3),)


def version() -> str:
    from importlib import metadata
    return metadata.version("gtsam")


def rot3(q_wxyz: np.ndarray) -> "gtsam.Rot3":
    """Rot3 from (w, x, y, z); gtsam's Quaternion constructor takes w first (its coeffs() are x, y, z, w)."""
    return gtsam.Rot3.Quaternion(float(q_wxyz[0]), float(q_wxyz[1]), float(q_wxyz[2]), float(q_wxyz[3]))


def quat_of(R: "gtsam.Rot3") -> np.ndarray:
    """(w, x, y, z) of one Rot3, read through the named accessors (never coeffs(), which is x, y, z, w)."""
    q = R.toQuaternion()
    out = np.array([q.w(), q.x(), q.y(), q.z()])
    return out if out[0] >= 0 else -out


def rot_key(i: int) -> int:
    return gtsam.symbol("r", i)


def pose_key(i: int) -> int:
    return gtsam.symbol("x", i)


def vel_key(i: int) -> int:
    return gtsam.symbol("v", i)


def imu_bias_key(j: int) -> int:
    return gtsam.symbol("c", j)


def bias_key(j: int) -> int:
    return gtsam.symbol("b", j)


def _diag_cov(density) -> np.ndarray:
    """3x3 diagonal covariance of a white-noise density (one value, or one per body axis)."""
    return np.diag(np.broadcast_to(np.asarray(density, float) ** 2, (3,)))


def ahrs_params(gyr_density_rad_s_sqrt_hz) -> "gtsam.PreintegratedRotationParams":
    """Gyro-only preintegration parameters with a white-noise density (rad/s/sqrt(Hz)): one value or one per
    body axis."""
    p = gtsam.PreintegratedRotationParams()
    p.setGyroscopeCovariance(_diag_cov(gyr_density_rad_s_sqrt_hz))
    return p


def preintegrate(params, bias_hat: np.ndarray, gyr_rad_s: np.ndarray, dt_s: np.ndarray):
    """PreintegratedAhrsMeasurements of samples gyr (m, 3) held for dt (m,) each."""
    pim = gtsam.PreintegratedAhrsMeasurements(params, np.asarray(bias_hat, float))
    for w, dt in zip(gyr_rad_s, np.asarray(dt_s, float).tolist()):  # Python floats: half the time of numpy's
        pim.integrateMeasurement(w, dt)
    return pim


def pim_delta(pim) -> tuple[np.ndarray, float, np.ndarray]:
    """(deltaR as quat_wxyz, deltaT s, 3x3 covariance) of a preintegration."""
    return quat_of(pim.deltaRij()), float(pim.deltaTij()), np.asarray(pim.preintMeasCov())


def imu_params(gravity_m_s2: float, acc_density_m_s2_sqrt_hz: float, gyr_density_rad_s_sqrt_hz,
               integration_std: float = 1e-3) -> "gtsam.PreintegrationParams":
    """Preintegration parameters with gravity along world -z (z up), white-noise densities (continuous time; the
    gyro's one value or one per body axis)."""
    p = gtsam.PreintegrationParams.MakeSharedU(float(gravity_m_s2))
    p.setAccelerometerCovariance(np.eye(3) * acc_density_m_s2_sqrt_hz ** 2)
    p.setGyroscopeCovariance(_diag_cov(gyr_density_rad_s_sqrt_hz))
    p.setIntegrationCovariance(np.eye(3) * integration_std ** 2)
    return p


def imu_bias(acc_bias_m_s2: np.ndarray, gyr_bias_rad_s: np.ndarray) -> "gtsam.imuBias.ConstantBias":
    return gtsam.imuBias.ConstantBias(np.asarray(acc_bias_m_s2, float), np.asarray(gyr_bias_rad_s, float))


def preintegrate_imu(params, bias_hat, acc_m_s2: np.ndarray, gyr_rad_s: np.ndarray, dt_s: np.ndarray):
    """Preintegrated measurements of samples (acc, gyr) (m, 3) each held for dt (m,), exact on SGal(3)."""
    pim = gtsam.PreintegratedImuMeasurementsG(params, bias_hat)
    for a, w, dt in zip(acc_m_s2, gyr_rad_s, np.asarray(dt_s, float).tolist()):
        pim.integrateMeasurement(a, w, dt)
    return pim


def _robust(base, kind: str, k: float):
    if kind == "none":
        return base
    est = {"huber": gtsam.noiseModel.mEstimator.Huber, "cauchy": gtsam.noiseModel.mEstimator.Cauchy,
           "gm": gtsam.noiseModel.mEstimator.GemanMcClure}[kind].Create(k)
    return gtsam.noiseModel.Robust.Create(est, base)


class Graph:
    """A nonlinear factor graph over Rot3 keyframes and Vector3 gyro biases, with its initial values."""

    def __init__(self):
        self.graph = gtsam.NonlinearFactorGraph()
        self.values = gtsam.Values()

    def insert_rot(self, i: int, q_wxyz: np.ndarray) -> None:
        self.values.insert(rot_key(i), rot3(q_wxyz))

    def insert_bias(self, j: int, b: np.ndarray) -> None:
        self.values.insert(bias_key(j), np.asarray(b, float))

    def prior_rot(self, i: int, q_wxyz: np.ndarray, sigmas_body_rad: np.ndarray) -> None:
        n = gtsam.noiseModel.Diagonal.Sigmas(np.asarray(sigmas_body_rad, float))
        self.graph.add(gtsam.PriorFactorRot3(rot_key(i), rot3(q_wxyz), n))

    def prior_bias(self, j: int, b: np.ndarray, sigma: float) -> None:
        self.graph.add(gtsam.PriorFactorVector(bias_key(j), np.asarray(b, float),
                                               gtsam.noiseModel.Isotropic.Sigma(3, sigma)))

    def between_bias(self, j0: int, j1: int, sigma: float) -> None:
        self.graph.add(gtsam.BetweenFactorVector(bias_key(j0), bias_key(j1), np.zeros(3),
                                                 gtsam.noiseModel.Isotropic.Sigma(3, sigma)))

    def ahrs(self, i: int, j: int, b: int, pim) -> None:
        self.graph.add(gtsam.AHRSFactor(rot_key(i), rot_key(j), bias_key(b), pim))

    def between_rot(self, i: int, j: int, q_rel_wxyz: np.ndarray, sigma: float | None = None,
                    cov: np.ndarray | None = None) -> None:
        """Relative rotation R_i^T R_j with an isotropic sigma (rad) or a full 3x3 covariance (rad^2, frame i)."""
        n = (gtsam.noiseModel.Isotropic.Sigma(3, sigma) if cov is None
             else gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov, float)))
        self.graph.add(gtsam.BetweenFactorRot3(rot_key(i), rot_key(j), rot3(q_rel_wxyz), n))

    def attitude(self, i: int, acc_dir_b: np.ndarray, sigma_rad: float, robust: str = "huber",
                 k: float = 1.345) -> None:
        """Gravity-direction factor: R_wb^T e_z (world z up) should equal the measured specific-force direction."""
        n = _robust(gtsam.noiseModel.Isotropic.Sigma(2, sigma_rad), robust, k)
        self.graph.add(gtsam.AttitudeFactorRot3(rot_key(i), gtsam.Unit3(np.array([0.0, 0.0, 1.0])), n,
                                                gtsam.Unit3(np.asarray(acc_dir_b, float))))

    def optimize(self, max_iter: int = 50, rel_tol: float = 1e-6):
        p = gtsam.LevenbergMarquardtParams()
        p.setMaxIterations(max_iter)
        p.setRelativeErrorTol(rel_tol)
        p.setAbsoluteErrorTol(1e-9)
        opt = gtsam.LevenbergMarquardtOptimizer(self.graph, self.values, p)
        res = opt.optimize()
        return res, int(opt.iterations()), float(self.graph.error(res))


class NavGraph(Graph):
    """A factor graph over Pose3 / velocity keyframes and 6-D IMU biases (accelerometer, gyro)."""

    def insert_nav(self, i: int, q_wxyz: np.ndarray, p_m: np.ndarray, v_m_s: np.ndarray) -> None:
        self.values.insert(pose_key(i), gtsam.Pose3(rot3(q_wxyz), np.asarray(p_m, float)))
        self.values.insert(vel_key(i), np.asarray(v_m_s, float))

    def insert_imu_bias(self, j: int, acc_b: np.ndarray, gyr_b: np.ndarray) -> None:
        self.values.insert(imu_bias_key(j), imu_bias(acc_b, gyr_b))

    def prior_pose(self, i: int, q_wxyz: np.ndarray, p_m: np.ndarray, sigmas_rot_body_rad: np.ndarray,
                   sigma_pos_m: float) -> None:
        s = np.r_[np.asarray(sigmas_rot_body_rad, float), np.full(3, float(sigma_pos_m))]
        self.graph.add(gtsam.PriorFactorPose3(pose_key(i), gtsam.Pose3(rot3(q_wxyz), np.asarray(p_m, float)),
                                              gtsam.noiseModel.Diagonal.Sigmas(s)))

    def prior_position(self, i: int, p_m: np.ndarray, sigma_m: float) -> None:
        self.graph.add(gtsam.PoseTranslationPrior3D(pose_key(i), gtsam.Point3(*np.asarray(p_m, float)),
                                                    gtsam.noiseModel.Isotropic.Sigma(3, float(sigma_m))))

    def prior_velocity(self, i: int, v_m_s: np.ndarray, sigma_m_s: float) -> None:
        self.graph.add(gtsam.PriorFactorVector(vel_key(i), np.asarray(v_m_s, float),
                                               gtsam.noiseModel.Isotropic.Sigma(3, float(sigma_m_s))))

    def prior_imu_bias(self, j: int, acc_b, gyr_b, sigma_acc: float, sigma_gyr: float) -> None:
        n = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, float(sigma_acc)), np.full(3, float(sigma_gyr))])
        self.graph.add(gtsam.PriorFactorConstantBias(imu_bias_key(j), imu_bias(acc_b, gyr_b), n))

    def between_imu_bias(self, j0: int, j1: int, sigma_acc: float, sigma_gyr: float) -> None:
        n = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, float(sigma_acc)), np.full(3, float(sigma_gyr))])
        self.graph.add(gtsam.BetweenFactorConstantBias(imu_bias_key(j0), imu_bias_key(j1),
                                                       imu_bias(np.zeros(3), np.zeros(3)), n))

    def imu(self, i: int, j: int, b: int, pim) -> None:
        """The IMU factor from keyframe i to j with bias segment b."""
        self.graph.add(gtsam.GalileanImuFactor(pose_key(i), vel_key(i), pose_key(j), vel_key(j), imu_bias_key(b),
                                               pim))

    def between_rotation_only(self, i: int, j: int, sigma_rad: float) -> None:
        """No rotation between poses i and j (sigma rad); their translation is left free."""
        n = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, float(sigma_rad)), np.full(3, 1e6)])
        self.graph.add(gtsam.BetweenFactorPose3(pose_key(i), pose_key(j), gtsam.Pose3(), n))

    def attitude_pose(self, i: int, acc_dir_b: np.ndarray, sigma_rad: float, robust: str = "huber",
                      k: float = 1.345) -> None:
        """Keyframe i's gravity-direction factor."""
        n = _robust(gtsam.noiseModel.Isotropic.Sigma(2, sigma_rad), robust, k)
        self.graph.add(gtsam.AttitudeFactorPose3(pose_key(i), gtsam.Unit3(np.array([0.0, 0.0, 1.0])), n,
                                                 gtsam.Unit3(np.asarray(acc_dir_b, float))))


def pose_rots_of(values, n: int) -> np.ndarray:
    return quat.from_matrix(np.array([values.atPose3(pose_key(i)).rotation().matrix() for i in range(n)]))


def velocities_of(values, n: int) -> np.ndarray:
    return np.array([np.asarray(values.atVector(vel_key(i)), float).ravel() for i in range(n)])


def imu_biases_of(values, m: int) -> tuple[np.ndarray, np.ndarray]:
    """(accelerometer biases (m, 3), gyro biases (m, 3))."""
    bs = [values.atConstantBias(imu_bias_key(j)) for j in range(m)]
    return (np.array([np.asarray(b.accelerometer(), float) for b in bs]),
            np.array([np.asarray(b.gyroscope(), float) for b in bs]))


def marginal_pose_rot_covs(graph: Graph, values, n: int) -> np.ndarray:
    """(n, 3, 3) marginal covariances of the keyframe rotations (Pose3 rotation block, body tangent space)."""
    m = gtsam.Marginals(graph.graph, values)
    return np.array([m.marginalCovariance(pose_key(i))[:3, :3] for i in range(n)])


class FixedLag:
    """gtsam's incremental (iSAM2) fixed-lag smoother over the same factors.

    QR factorisation: with the default Cholesky, iSAM2 declares the system indeterminate when stiff AHRS
    factors (a quiet gyro) meet the weak yaw prior; QR solves the same problem. Relinearisation: the caller's
    threshold and skip (iSAM2's defaults, 0.1 rad every 10th update, stay away from the batch optimum of the
    same factors). New factors take the slots of marginalised ones (iSAM2Params.h recommends it for fixed-lag
    smoothing): otherwise iSAM2's factor list grows by every factor ever added, and its update slows with the
    recording's length.
    """

    def __init__(self, lag_s: float, relin_threshold: float = 1e-3, relin_skip: int = 1, relin_partial: bool = False):
        p = gtsam.ISAM2Params()
        p.setFactorization("QR")
        p.setRelinearizeThreshold(float(relin_threshold))
        p.relinearizeSkip = int(relin_skip)
        p.enablePartialRelinearizationCheck = bool(relin_partial)
        p.findUnusedFactorSlots = True  # marginalised factors free their slots: the graph stays the window's size
        self.smoother = gtsam.IncrementalFixedLagSmoother(float(lag_s), p)

    def update(self, g: Graph, stamps: dict[int, float]) -> None:
        ts = {k: float(t) for k, t in stamps.items()}
        self.smoother.update(g.graph, g.values, ts)

    def rot(self, i: int) -> np.ndarray:
        return quat_of(self.smoother.calculateEstimateRot3(rot_key(i)))

    def bias(self, j: int) -> np.ndarray:
        return np.asarray(self.smoother.calculateEstimateVector(bias_key(j)), float).ravel()

    def rot_cov(self, i: int) -> np.ndarray:
        """Marginal covariance (3x3, rad^2) of keyframe i's rotation in its body tangent space."""
        return np.asarray(self.smoother.marginalCovariance(rot_key(i)), float)

    @staticmethod
    def stamp_rot(i: int, t: float) -> tuple[int, float]:
        return rot_key(i), t

    @staticmethod
    def stamp_bias(j: int, t: float) -> tuple[int, float]:
        return bias_key(j), t
