"""Which calibration and IMU-Vicon clock offset each dataset is scored with (the honesty rule lives here).

- seed: datasheet scales, offsets from the first rest window; clock offset 0.
- rig:  one committed rig file for every dataset (fitted on 1-9, so scores on 1-9 are not held out).
- loo:  dataset k is calibrated with a fit on the other training datasets only (never on k's own truth).
With rig and loo the clock offset is estimated per dataset by cross-correlating angular-rate magnitudes.

An SI recording (a BROAD trial, an SI CSV) needs no calibration: it is read as it is (seed).
"""
from __future__ import annotations

from pathlib import Path

from orientrack.data.roots import DataRoot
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
