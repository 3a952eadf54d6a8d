"""Which calibration and IMU-Vicon clock offset each dataset is scored with (the honesty rule lives here).

- seed: datasheet scales, offsets from the first rest window; clock offset 0.
- rig:  one committed rig file for every dataset (fitted on 1-9, so scores on 1-9 are not held out).
- loo:  dataset k is calibrated with a fit on the other training datasets only (never on k's own truth).
With rig and loo the clock offset is estimated per dataset by cross-correlating angular-rate magnitudes.

An SI recording (a BROAD trial) needs no calibration to SI units; its gyro can be corrected (``si_gyro``):
- seed: the gyro as recorded.
- rig:  the SI gyro calibration file given (``calibrate gyro``), for every trial.
- loo:  trial k's gyro corrected by the mean of the fits of the folder's other trials (no truth involved; k's own
        recording is not used either, as for a new recording of the same IMU).
- self: trial k's gyro corrected by the fit of its own recording (no truth involved; the fit sees the whole
        recording, so a filter scored this way is an offline two-pass method, as offline VQF is).
- causal: trial k's gyro corrected from its own past only (``si_gyro.causal_fits``: refitted on the samples
        before each instant at which it has turned 25, 50, 100, ... rad), so a filter scored this way stays causal.
"""
from __future__ import annotations

import functools
from pathlib import Path

from orientrack.data.io import DataRoot
from orientrack.data.model import InputError
from . import model

RIG_FILE = Path(__file__).parent / "rigs" / "ese650.toml"


def named(kind: str, rig_file=None) -> model.RigCalibration:
    """The one calibration used for a whole recording: "seed" or "rig" (the committed file unless given)."""
    if kind == "seed":
        return model.SEED
    if kind == "rig":
        return model.RigCalibration.from_toml(rig_file or RIG_FILE)
    raise InputError(f"unknown calibration '{kind}' (use seed or rig)")


def provider_args(kind: str, root: DataRoot, datasets: list[int], rig_file=None) -> dict:
    """Everything a worker needs to calibrate any dataset (computed once, picklable)."""
    if kind == "seed":
        return {}
    if kind == "rig":
        path = Path(rig_file) if rig_file else RIG_FILE
        model.RigCalibration.from_toml(path)
        return {"rig_toml": path.read_text(), "rig_path": str(path)}
    if kind == "loo":
        from . import fit
        train = [n for n in root.datasets() if root.has_vicon(n)]
        if len(train) < 2:
            raise InputError(f"{root.root}: leave-one-out calibration needs at least 2 datasets with Vicon")
        fits = {}
        for n in datasets:
            others = [m for m in train if m != n]
            fits[n] = {"toml": fit.fit(root, others).to_toml(), "trained_on": others}
        return {"loo": fits}
    if kind in ("self", "causal"):
        raise InputError(f"{root.root}: calibration {kind} fits an SI recording's gyro from the recording itself; raw "
                         f"recordings take seed, rig or loo")
    raise InputError(f"unknown calibration '{kind}' (use seed, rig or loo)")


def provider_from_args(kind: str, root: DataRoot, **args):
    """(calib_for(n) -> RigCalibration, clock_for(n, dataset) -> offset s) for a worker."""
    if kind == "seed":
        return (lambda n: model.SEED), (lambda n, ds: 0.0)
    from .clock import estimate_offset
    if kind == "rig":
        calib = model.RigCalibration.from_toml_text(args["rig_toml"], args["rig_path"])
        return (lambda n: calib), (lambda n, ds: estimate_offset(ds.imu, ds.gt))
    if kind == "loo":
        fits = args["loo"]

        def calib_for(n):
            if n not in fits:
                raise InputError(f"no leave-one-out calibration prepared for dataset {n}")
            return model.RigCalibration.from_toml_text(fits[n]["toml"], f"loo-{n}")
        return calib_for, (lambda n, ds: estimate_offset(ds.imu, ds.gt))
    raise InputError(f"unknown calibration '{kind}' (use seed, rig or loo)")


def provider(kind: str, root: DataRoot, datasets: list[int], rig_file=None):
    return provider_from_args(kind, root, **provider_args(kind, root, datasets, rig_file))


def si_provider_args(kind: str, root, datasets: list[int], rig_file=None, map_fn=map,
                     causal_first_rad: float | None = None, causal_delay_s: float = 0.0) -> dict:
    """Everything a worker needs to correct a folder of SI trials' gyros (picklable); ``map_fn`` maps
    ``si_gyro.fit_file`` (``causal_fit_file``) over the trial paths (a pool's map for loo, self and causal)."""
    from . import si_gyro
    if kind == "seed":
        return {}
    if kind == "rig":
        if not rig_file:
            raise InputError(f"{root.root}: --calibration rig on SI trials needs an SI gyro calibration: "
                             f"--rig-file FILE (written by calibrate gyro)")
        return {"si_toml": si_gyro.SiGyroCalibration.from_toml(rig_file).to_toml(), "si_path": str(rig_file)}
    if kind == "loo":
        every = root.datasets()
        if len(every) < 2:
            raise InputError(f"{root.root}: leave-one-out gyro calibration needs at least 2 trials")
        fits = dict(zip(every, map_fn(si_gyro.fit_file, [root.trial_path(m) for m in every])))
        out = {}
        for n in datasets:
            others = {root.name(m): fits[m] for m in every if m != n}
            out[n] = si_gyro.combine(others).to_toml()
        return {"si_trial": out}
    if kind == "self":
        fits = map_fn(si_gyro.fit_file, [root.trial_path(n) for n in datasets])
        return {"si_trial": {n: si_gyro.combine({root.name(n): m}).to_toml() for n, m in zip(datasets, fits)}}
    if kind == "causal":
        first = si_gyro.CAUSAL_FIRST_RAD if causal_first_rad is None else float(causal_first_rad)
        fits = map_fn(functools.partial(si_gyro.causal_fit_file, first_rad=first, delay_s=causal_delay_s),
                      [root.trial_path(n) for n in datasets])
        return {"si_causal": dict(zip(datasets, fits)), "first_rad": first, "delay_s": float(causal_delay_s)}
    raise InputError(f"unknown calibration '{kind}' (use seed, rig, loo, self or causal)")


def si_gyro_for(kind: str, n: int, **args):
    """The SI gyro calibration of trial n (None: the gyro as recorded) and its one-line description."""
    from . import si_gyro
    if kind == "seed":
        return None, "none (SI recording)"
    if kind == "rig":
        return (si_gyro.SiGyroCalibration.from_toml_text(args["si_toml"], args["si_path"]),
                f"gyro corrected by {args['si_path']}")
    if kind in ("loo", "self"):  # one calibration per trial (si_trial)
        if n not in args["si_trial"]:
            which = "leave-one-out" if kind == "loo" else "own-recording"
            raise InputError(f"no {which} gyro calibration prepared for trial {n}")
        cal = si_gyro.SiGyroCalibration.from_toml_text(args["si_trial"][n], f"{kind}-{n}")
        if kind == "self":
            return cal, "gyro corrected by the fit of its own recording"
        return cal, f"gyro corrected by the mean fit of the other {cal.source['n_recordings']} trials"
    if kind == "causal":
        if n not in args["si_causal"]:
            raise InputError(f"no causal gyro correction prepared for trial {n}")
        cal = args["si_causal"][n]
        what = si_gyro.refits_text(len(cal.pieces), args.get("delay_s", 0.0), args["first_rad"])
        return cal, f"gyro corrected by fits of its own past ({what})"
    raise InputError(f"unknown calibration '{kind}' (use seed, rig, loo, self or causal)")
