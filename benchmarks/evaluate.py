"""Library core of the benchmark: load a dataset, run an estimator, score it (no CLI in here)."""
from __future__ import annotations

import hashlib
import time
from pathlib import Path
from dataclasses import dataclass, field

import numpy as np

from orientrack import estimators
from orientrack.data.mat import read_broad, read_imu_raw, read_vicon, vicon_track
from orientrack.data.roots import DataRoot
from orientrack.data.model import TRUTH_MAX_GAP_S, ImuSeq, InputError, Track, intervals
from .metrics import Scores, score, truth_convention_hint


@dataclass
class Dataset:
    number: int
    imu: ImuSeq
    gt: Track | None
    info: dict = field(default_factory=dict)
    score_mask: np.ndarray | None = None  # the recording's own scoring mask over the IMU samples (BROAD: movement)


@dataclass
class Result:
    estimator: str
    dataset: int
    track: Track
    scores: Scores | None
    errors: dict | None
    samples_per_s: float
    info: dict = field(default_factory=dict)

    @property
    def truth_track(self) -> Track | None:
        """The truth at the scored IMU stamps (IMU clock), the very samples behind ``scores``."""
        if self.errors is None:
            return None
        return Track(t_s=self.errors["t_s"], quat_wxyz=self.errors["q_gt"], name="truth")


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _si_info(root, n: int, path, imu: ImuSeq) -> dict:
    """A numbered SI recording's info: its file, samples, rate, sample timing, faults, rest intervals, name and
    groups."""
    rest = [] if imu.rest is None else [(round(a, 2), round(b, 2)) for a, b in intervals(imu.rest, imu.t_s - imu.t_s[0])]
    return {"imu_file": str(path), "imu_sha256": sha256(path), "samples": len(imu), "rate_hz": imu.rate_hz,
            "sample_timing": imu.sample_timing, "calibration": "none (SI recording)", "faults": list(imu.faults),
            "rest_intervals_s": rest, "trial": root.name(n), "groups": root.groups(n)}


def load_broad(root, n: int, repair: bool = True) -> Dataset:
    """BROAD trial n: SI samples (gaps bridged and rest found when ``repair``), optical truth, movement mask."""
    from orientrack.calibration import pipeline
    path = root.trial_path(n)
    rec = read_broad(path)
    imu = pipeline.repair_si(rec.imu) if repair else rec.imu
    info = {**_si_info(root, n, path, imu), "truth": rec.info}
    return Dataset(number=n, imu=imu, gt=rec.truth, info=info, score_mask=rec.score_mask)


def load_si(root, n: int, repair: bool = True, spec: dict | None = None) -> Dataset:
    """Recording n of a folder of SI recordings (data.roots.SiRoot) or ASL datasets (data.asl.AslRoot): its samples (gaps bridged and rest found when
    ``repair``; each CSV read as ``spec`` describes, a data.table.TableSpec's fields) and its truth file, if it has one (in the recording's clock; scored from skip_s on)."""
    from orientrack.calibration import pipeline
    from orientrack.data.inputs import read_imu, read_truth
    path = root.trial_path(n)
    raw = read_imu(path, spec or None)
    imu = pipeline.repair_si(raw) if repair else raw
    info = _si_info(root, n, path, imu)
    gt = None
    tp = root.truth_path(n)
    if tp is not None:
        gt = read_truth(tp)
        tp = Path(gt.info.get("truth_file", tp))
        if gt.t_s[-1] < imu.t_s[0] or gt.t_s[0] > imu.t_s[-1]:
            raise InputError(f"{tp}: the truth ({gt.t_s[0]:.3f}..{gt.t_s[-1]:.3f} s) does not overlap its recording "
                             f"{path.name} ({imu.t_s[0]:.3f}..{imu.t_s[-1]:.3f} s): both must be in the recording's "
                             f"clock")
        info.update(truth_file=str(tp), truth_sha256=sha256(tp),
                    truth={"frames": len(gt), "span_s": [float(gt.t_s[0]), float(gt.t_s[-1])]})
    return Dataset(number=n, imu=imu, gt=gt, info=info)


def load_dataset(root: DataRoot, n: int, calib_for=None, repair: bool = True, refresh_bias: bool = False,
                 spec: dict | None = None) -> Dataset:
    """Raw IMU calibrated with ``calib_for(n)`` (default: the seed calibration), Vicon as a Track if present; a BROAD
    root's trial or an SI folder's recording as it is (SI, no calibration)."""
    kind = getattr(root, "kind", "")
    if kind == "broad":
        return load_broad(root, n, repair)
    if kind == "si":
        return load_si(root, n, repair, spec)
    from orientrack.calibration import model as cm
    from orientrack.calibration import pipeline

    raw = read_imu_raw(root.imu_path(n))
    calib = calib_for(n) if calib_for else cm.SEED
    imu = pipeline.calibrate_raw(raw, calib, repair=repair, refresh_bias=refresh_bias)
    rest = [] if imu.rest is None else [(round(a, 2), round(b, 2)) for a, b in intervals(imu.rest, imu.t_s - imu.t_s[0])]
    info = {"imu_file": str(root.imu_path(n)), "imu_sha256": sha256(root.imu_path(n)), "samples": len(imu),
            "rate_hz": imu.rate_hz, "calibration": calib.name, "faults": list(imu.faults), "rest_intervals_s": rest}
    gt = None
    if root.has_vicon(n):
        vic = read_vicon(root.vicon_path(n))
        gt, vinfo = vicon_track(vic)
        info.update(vicon_file=str(root.vicon_path(n)), vicon_sha256=sha256(root.vicon_path(n)), vicon=vinfo)
    return Dataset(number=n, imu=imu, gt=gt, info=info)


def warm_up(est_name: str, params, imu: ImuSeq) -> None:
    """Run once on a short head so compiled kernels are built before timing."""
    head = imu.select(np.arange(len(imu)) < min(len(imu), 300))
    estimators.estimator_class(est_name)(params).run(head)


def evaluate(est_name: str, imu: ImuSeq, gt: Track | None, params=None, skip_s: float = 2.0,
             clock_offset_s: float = 0.0, max_gap_s: float = TRUTH_MAX_GAP_S, dataset: int = 0, warm: bool = True,
             score_mask: np.ndarray | None = None) -> Result:
    """Run estimator ``est_name`` on ``imu`` and score it against ``gt`` (if given), over ``score_mask`` where the
    recording has one (else from skip_s on)."""
    if params is None:
        params = estimators.make_params(est_name)
    if warm:
        warm_up(est_name, params, imu)
    est = estimators.estimator_class(est_name)(params)
    t0 = time.perf_counter()
    track = est.run(imu)
    wall = time.perf_counter() - t0
    scores = errs = None
    info = {"wall_s": wall, **track.info}
    if gt is not None:
        kw = dict(skip_s=skip_s, clock_offset_s=clock_offset_s, max_gap_s=max_gap_s, sample_mask=score_mask)
        scores, errs = score(track, gt, **kw)
        hint = truth_convention_hint(track, gt, scores.total_rmse_deg, **kw)
        if hint:
            info["truth_hint"] = hint
    return Result(estimator=est_name, dataset=dataset, track=track, scores=scores, errors=errs,
                  samples_per_s=len(imu) / max(wall, 1e-9), info=info)
