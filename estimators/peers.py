"""Adapters for peer packages (the ``peers`` extra): VQF (online and offline), imufusion (Fusion AHRS) and the ahrs
package's Madgwick and Mahony filters.

They are here so every benchmark shows where we stand against them in the same run. Their outputs are
already body -> world quaternions in (w, x, y, z) with world z up (VQF: ENU; Fusion: NWU; ahrs: the frame of the
initial attitude it is given). All integrate each sample's rate over the period before it: a start-timed recording
(the ESE650 rig, ``ImuSeq.sample_timing``) reaches them with its rates one sample later, in ``run`` and in a stream
that ``initialise`` was given it.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from orientrack.data.model import G, ImuSeq, InputError, Track
from .base import Estimator, Params


def _require(module: str):
    try:
        return __import__(module)
    except ImportError:
        raise InputError(f"estimator needs the '{module}' package: pip install -e .[peers]") from None


def _uniform_period(imu: ImuSeq) -> float:
    return (imu.t_s[-1] - imu.t_s[0]) / (len(imu) - 1)


def _end_timed_rates(state: dict, gyr: np.ndarray) -> np.ndarray:
    """Rates as the peers read them, each over the interval that ends at its stamp: for a start-timed recording
    (state["start_timed"], set by initialise) each sample gets the one before it (the first its own;
    state["gyr_prev"] carries the last into the next call of a stream)."""
    if not state.get("start_timed"):
        return gyr
    prev = gyr[:1] if state.get("gyr_prev") is None else state["gyr_prev"][None, :]
    state["gyr_prev"] = gyr[-1].copy()
    return np.concatenate([prev, gyr[:-1]])


@dataclasses.dataclass(frozen=True)
class VqfParams(Params):
    init_s: float = 1.0  # the head of a stream that initialise() is given (VQF takes its mean period from it), s
    tau_acc_s: float = 3.0  # VQF's accelerometer low-pass time constant (its default), s
    POSITIVE = ("init_s", "tau_acc_s")


class Vqf(Estimator):
    """VQF (Laidig & Seel 2023), 6D output, online. Its sample period is the recording's mean step."""

    coning = False  # a peer integrates its rates as read

    name = "vqf"
    Params = VqfParams

    def _init_state(self, q0, b0):
        return {"filter": None, "ts": None, "b0": b0, "start_timed": False, "gyr_prev": None}

    def _make(self, ts: float):
        vqf = _require("vqf")
        f = vqf.VQF(ts, tauAcc=self.params.tau_acc_s)
        return f

    def get_state(self):
        f = self.state.get("filter")
        prev = self.state.get("gyr_prev")
        return {"ts": self.state.get("ts"), "vqf": None if f is None else f.state,
                "start_timed": self.state.get("start_timed", False), "gyr_prev": None if prev is None else prev.copy()}

    def set_state(self, state):
        self.state = {"filter": None, "ts": state["ts"], "start_timed": state.get("start_timed", False),
                      "gyr_prev": state.get("gyr_prev")}
        if state["ts"] is not None:
            self.state["filter"] = self._make(state["ts"])
            self.state["filter"].state = state["vqf"]

    def initialise(self, imu: ImuSeq) -> dict:
        """VQF takes its sample period up front: the mean period of imu (a head of the stream will do)."""
        self.reset()
        self.state["ts"] = _uniform_period(imu)
        self.state["filter"] = self._make(self.state["ts"])
        self.state["start_timed"] = imu.sample_timing == "start"
        return {"sample_period_s": self.state["ts"]}

    def run(self, imu: ImuSeq) -> Track:
        self.initialise(imu)
        import time
        t0 = time.perf_counter()
        q, b, _ = self._step(imu.t_s, imu.gyr_rad_s, imu.acc_m_s2, imu.gyr_valid_or_all(), None)
        return Track(t_s=imu.t_s.copy(), quat_wxyz=q, name=self.name, bias_rad_s=b,
                     info={"run_s": time.perf_counter() - t0, "sample_period_s": self.state["ts"]})

    def update(self, t_s, gyr_rad_s, acc_m_s2, gyr_valid=True, acc_valid=True):
        if not self.state or self.state.get("filter") is None:
            raise InputError("vqf: call initialise(), run() or set_state() first; VQF needs the sample period up front")
        return super().update(t_s, gyr_rad_s, acc_m_s2, gyr_valid, acc_valid)

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        f = self.state["filter"]
        out = f.updateBatch(np.ascontiguousarray(_end_timed_rates(self.state, gyr)), np.ascontiguousarray(acc))
        bias = out.get("bias")
        return out["quat6D"], (None if bias is None else np.asarray(bias)), None


@dataclasses.dataclass(frozen=True)
class VqfOfflineParams(Params):
    init_s: float = 1.0  # the common interface's initial window; offline VQF reads the whole recording, s
    POSITIVE = ("init_s",)


class VqfOffline(Estimator):
    """Offline (acausal) VQF: a batch method only; ``update`` is not available."""

    coning = False  # a peer integrates its rates as read

    name = "vqf_offline"
    Params = VqfOfflineParams
    streaming = False

    def _init_state(self, q0, b0):
        return {}

    def update(self, t_s, gyr_rad_s, acc_m_s2, gyr_valid=True, acc_valid=True):
        raise InputError("vqf_offline is a batch method: use run()")

    def run(self, imu: ImuSeq) -> Track:
        import time
        vqf = _require("vqf")
        gyr = _end_timed_rates({"start_timed": imu.sample_timing == "start"}, imu.gyr_rad_s)
        t0 = time.perf_counter()
        ts = _uniform_period(imu)
        out = vqf.offlineVQF(np.ascontiguousarray(gyr), np.ascontiguousarray(imu.acc_m_s2), None, ts)
        return Track(t_s=imu.t_s.copy(), quat_wxyz=out["quat6D"], name=self.name,
                     bias_rad_s=np.asarray(out["bias"]) if "bias" in out else None,
                     info={"run_s": time.perf_counter() - t0, "sample_period_s": ts})


@dataclasses.dataclass(frozen=True)
class FusionParams(Params):
    init_s: float = 1.0  # the head of a stream that initialise() is given, s
    gain: float = 0.5  # imufusion's AHRS gain
    acceleration_rejection_deg: float = 10.0  # accelerometer ignored beyond this disagreement, deg
    # after ignoring the accelerometer this long (s) imufusion takes it again (its recovery); 5 s as in its examples
    rejection_timeout_s: float = 5.0
    # imufusion's own gyro bias algorithm (Bias: the offset learned while the gyro reads still), run before the AHRS
    # as its examples run it; False: the rates as given
    gyro_bias: bool = True
    # imufusion's start-up (3 s of a high gain with the heading held at zero, for a sensor that starts at rest);
    # False: it starts from initialise()'s attitude instead
    startup: bool = True
    POSITIVE = ("init_s", "gain", "acceleration_rejection_deg", "rejection_timeout_s")


class Fusion(Estimator):
    """imufusion's AHRS (Madgwick's revised complementary filter), no magnetometer, real time steps."""

    coning = False  # a peer integrates its rates as read

    name = "fusion"
    Params = FusionParams

    def _init_state(self, q0, b0):
        return {"ahrs": self._ahrs(100.0), "bias": self._bias(100.0), "t_prev": None, "start_timed": False,
                "gyr_prev": None, "q0": q0}

    def _bias(self, rate_hz: float):
        """imufusion's gyro bias algorithm for samples at rate_hz (its default thresholds), or None when off."""
        if not self.params.gyro_bias:
            return None
        imufusion = _require("imufusion")
        b = imufusion.Bias()
        s = imufusion.BiasSettings()
        s.sample_rate = float(rate_hz)
        b.set_settings(s)
        return b

    def _ahrs(self, rate_hz: float):
        """imufusion's AHRS for samples at rate_hz: its sample rate sets its start-up ramp (3 s) and turns the
        rejection timeout (s) into samples."""
        imufusion = _require("imufusion")
        a = imufusion.Ahrs()
        s = imufusion.AhrsSettings()
        s.convention = imufusion.CONVENTION_NWU
        s.gain = self.params.gain
        s.acceleration_rejection = self.params.acceleration_rejection_deg
        s.gyroscope_range = 2000.0
        s.sample_rate = float(rate_hz)
        s.rejection_timeout = self.params.rejection_timeout_s
        a.set_settings(s)
        return a

    def get_state(self):
        raise InputError("fusion: imufusion does not expose its internal state, so it cannot be saved")

    def initialise(self, imu: ImuSeq) -> dict:
        info = super().initialise(imu)
        self.state["start_timed"] = imu.sample_timing == "start"
        self.state["ahrs"] = self._ahrs(imu.rate_hz)
        self.state["bias"] = self._bias(imu.rate_hz)
        if not self.params.startup:
            self.state["ahrs"].set_quaternion(np.asarray(self.state["q0"], dtype=float))
            self.state["ahrs"].skip_startup()
        info["sample_rate_hz"] = imu.rate_hz
        return info

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        a, bias = self.state["ahrs"], self.state["bias"]
        out = np.empty((len(t_s), 4))
        offset = None if bias is None else np.empty((len(t_s), 3))
        gd = np.degrees(_end_timed_rates(self.state, gyr))
        ag = acc / G
        tp = self.state["t_prev"]
        for k in range(len(t_s)):
            dt = 0.01 if tp is None else t_s[k] - tp
            g = gd[k]
            if bias is not None:
                g = bias.update(g)
                offset[k] = bias.get_offset()
            a.set_sample_period(dt)
            a.update_no_magnetometer(g, ag[k])
            out[k] = a.get_quaternion()
            tp = t_s[k]
        self.state["t_prev"] = tp
        return out, None if offset is None else np.radians(offset), None


@dataclasses.dataclass(frozen=True)
class AhrsPeerParams(Params):
    init_s: float = 1.0  # the initial window: the starting tilt (and the rest bias), s
    # the filters of the ahrs package have no gyro bias state (Mahony's integral term only follows a change): the
    # initial rest's bias, as `gyro` takes it, is removed from the rates first; False: the rates as given
    rest_bias: bool = True
    POSITIVE = ("init_s",)


@dataclasses.dataclass(frozen=True)
class MadgwickParams(AhrsPeerParams):
    gain: float = 0.033  # ahrs' default gain of the gyro + accelerometer filter
    POSITIVE = AhrsPeerParams.POSITIVE + ("gain",)


@dataclasses.dataclass(frozen=True)
class MahonyParams(AhrsPeerParams):
    k_p: float = 1.0  # ahrs' default proportional gain
    k_i: float = 0.3  # ahrs' default integral gain
    POSITIVE = AhrsPeerParams.POSITIVE + ("k_p", "k_i")  # ahrs refuses a zero gain


class _AhrsPeer(Estimator):
    """A filter of the ahrs package (Garcia), gyro + accelerometer, at the recording's sample rate, started from the
    initial window's tilt; each sample's rate over the period before it (its updateIMU), its own time steps."""

    coning = False  # a peer integrates its rates as read

    def _init_state(self, q0, b0):
        return {"q": q0.copy(), "b0": b0.copy(), "filter": self._filter(100.0), "t_prev": None,
                "start_timed": False, "gyr_prev": None}

    def _filter(self, rate_hz: float):
        raise NotImplementedError

    def initialise(self, imu: ImuSeq) -> dict:
        info = super().initialise(imu)
        self.state["filter"] = self._filter(imu.rate_hz)
        self.state["start_timed"] = imu.sample_timing == "start"
        info["sample_rate_hz"] = imu.rate_hz
        return info

    def _step(self, t_s, gyr, acc, gyr_valid, acc_valid=None):
        f, q, tp = self.state["filter"], self.state["q"], self.state["t_prev"]
        b = self.state["b0"] if self.params.rest_bias else np.zeros(3)
        w = _end_timed_rates(self.state, gyr) - b
        out = np.empty((len(t_s), 4))
        for k in range(len(t_s)):
            dt = f.Dt if tp is None else float(t_s[k] - tp)
            q = f.updateIMU(q, w[k], acc[k], dt=dt)
            out[k] = q
            tp = t_s[k]
        self.state["q"], self.state["t_prev"] = np.asarray(q, dtype=float), tp
        return out, np.broadcast_to(b, (len(t_s), 3)).copy(), None


class Madgwick(_AhrsPeer):
    """Madgwick's gradient-descent filter (ahrs.filters.Madgwick), no magnetometer."""

    name = "madgwick"
    Params = MadgwickParams

    def _filter(self, rate_hz: float):
        ahrs = _require("ahrs")
        return ahrs.filters.Madgwick(frequency=float(rate_hz), gain=self.params.gain)


class Mahony(_AhrsPeer):
    """Mahony's complementary filter on SO(3) (ahrs.filters.Mahony), no magnetometer."""

    name = "mahony"
    Params = MahonyParams

    def _filter(self, rate_hz: float):
        ahrs = _require("ahrs")
        return ahrs.filters.Mahony(frequency=float(rate_hz), k_P=self.params.k_p, k_I=self.params.k_i)
