"""Estimators behind one interface, looked up by registry name."""
from __future__ import annotations

import dataclasses
import importlib

from orientrack.data.model import InputError

# registry name -> (module, class); modules are imported on first use
REGISTRY = {
    "gyro": ("orientrack.estimators.gyro", "GyroIntegrator"),
    "ukf": ("orientrack.estimators.ukf", "Ukf"),
    "ukf_bias": ("orientrack.estimators.ukf_bias", "UkfBias"),
    "smoother": ("orientrack.estimators.smoother", "Smoother"),
    "smoother_fixed_lag": ("orientrack.estimators.fixed_lag", "FixedLagSmoother"),
    "vqf": ("orientrack.estimators.peers", "Vqf"),
    "vqf_offline": ("orientrack.estimators.peers", "VqfOffline"),
    "fusion": ("orientrack.estimators.peers", "Fusion"),
    "madgwick": ("orientrack.estimators.peers", "Madgwick"),
    "mahony": ("orientrack.estimators.peers", "Mahony"),
}
# each peer's package
PEERS = {"vqf": "vqf", "vqf_offline": "vqf", "fusion": "imufusion", "madgwick": "ahrs", "mahony": "ahrs"}


def available() -> list[str]:
    """Registry names whose module imports on this installation."""
    out = []
    for name in REGISTRY:
        try:
            estimator_class(name)
        except InputError:
            continue
        if name in PEERS:
            try:
                importlib.import_module(PEERS[name])
            except ImportError:
                continue
        out.append(name)
    return out


def estimator_class(name: str):
    if name not in REGISTRY:
        raise InputError(f"unknown estimator '{name}' (known: {', '.join(REGISTRY)})")
    mod, cls = REGISTRY[name]
    try:
        return getattr(importlib.import_module(mod), cls)
    except (ImportError, AttributeError) as e:  # say why: a missing package and a broken import read alike
        raise InputError(f"estimator '{name}' is not available in this installation "
                         f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else 'no detail'})") from None


def make_params(name: str, values: dict | None = None, where: str = "config"):
    """The estimator's frozen params with ``values`` applied; unknown keys and bad values are InputError."""
    cls = estimator_class(name).Params
    fields = [f.name for f in dataclasses.fields(cls)]
    for k in values or {}:
        if k not in fields:
            raise InputError(f"{where}: unknown parameter '{k}' for estimator '{name}' (known: {', '.join(fields)})")
    try:
        return cls(**(values or {}))
    except InputError as e:  # the dataclass checks types and ranges and names the field
        raise InputError(f"{where}: bad parameter for '{name}': {e}") from None


def make(name: str, values: dict | None = None, where: str = "config"):
    """An estimator instance by registry name."""
    return estimator_class(name)(make_params(name, values, where))


def load_config(path: str | None, overrides: dict | None = None) -> dict:
    """The run configuration (``orientrack.data.config.load``) with its [estimators.NAME] tables checked against
    each estimator's params."""
    from orientrack.data import config
    return config.load(path, overrides, make_params)


def parse_entry(entry: str) -> tuple[str, dict]:
    """'name' or 'name[key=value;key=value]' (values as TOML, else strings) -> (name, parameter values)."""
    from orientrack.data.config import toml_value
    name, _, rest = entry.partition("[")
    values = {}
    if rest:
        if not rest.endswith("]"):
            raise InputError(f"--estimators: {entry!r} must end with ']'")
        for kv in filter(None, rest[:-1].split(";")):
            k, eq, v = kv.partition("=")
            if not eq:
                raise InputError(f"--estimators: {entry!r}: expected key=value, got {kv!r}")
            values[k.strip()] = toml_value(v.strip())
    make_params(name, values, f"--estimators {entry}")  # unknown names and keys fail here
    return name, values


def split_entries(spec: str) -> list[str]:
    """Comma-separated entries; commas inside [...] belong to the entry."""
    out, depth, cur = [], 0, ""
    for ch in spec:
        depth += ch == "["
        depth -= ch == "]"
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    out.append(cur)
    return [e.strip() for e in out if e.strip()]
