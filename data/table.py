"""IMU tables in their own layout and units: a CSV (or semicolon, tab or space separated text) whose columns are
named or numbered by a ``TableSpec``, numpy arrays, or a pandas DataFrame, all read into the same ``ImuSeq``
(seconds, rad/s, m/s^2) with the SI CSV's checks: NaN and corrupt rows skipped, units checked, repeats of a held
sample dropped."""
from __future__ import annotations

import dataclasses
import io
import math
import re
from pathlib import Path

import numpy as np

from .imu_csv import si_samples
from .io import read_text
from .model import G, ImuSeq, InputError

TIME_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}
GYR_UNITS = {"rad/s": 1.0, "deg/s": math.pi / 180.0}
ACC_UNITS = {"m/s^2": 1.0, "g": G}
SI_COLUMNS = ("t_s", ("gyr_x_rad_s", "gyr_y_rad_s", "gyr_z_rad_s"), ("acc_x_m_s2", "acc_y_m_s2", "acc_z_m_s2"))


@dataclasses.dataclass(frozen=True)
class TableSpec:
    """How to read an IMU table. A column is named by its header text (matched exactly, else ignoring case and a
    trailing ``[unit]``) or by its 0-based index; ``-`` before it flips its sign (a mounted axis)."""
    time: str | int | None = "t_s"  # the time column; None: no time column (rate_hz gives the stamps)
    gyr: tuple = SI_COLUMNS[1]  # the gyro's x, y, z columns
    acc: tuple = SI_COLUMNS[2]  # the accelerometer's x, y, z columns
    delimiter: str | None = None  # "," ";" "\t" or " " (any whitespace); None: found from the header line
    time_unit: str = "s"  # s | ms | us | ns
    gyr_unit: str = "rad/s"  # rad/s | deg/s
    acc_unit: str = "m/s^2"  # m/s^2 | g (specific force with gravity in it)
    rate_hz: float | None = None  # the sample rate when there is no time column, Hz
    skip_rows: int = 0  # lines before the header line (a leading "#" on the header itself is dropped)
    sample_timing: str = "end"  # which interval a sample covers: "end" (the one ending at its stamp) or "start"

    def __post_init__(self):
        for key, units in (("time_unit", TIME_UNITS), ("gyr_unit", GYR_UNITS), ("acc_unit", ACC_UNITS)):
            if getattr(self, key) not in units:
                raise InputError(f"input {key} {getattr(self, key)!r}: one of {', '.join(units)}")
        for key in ("gyr", "acc"):
            cols = getattr(self, key)
            if isinstance(cols, str):
                cols = tuple(c.strip() for c in cols.split(","))
            if len(cols) != 3:
                raise InputError(f"input {key}: three columns (x, y, z), got {list(cols)}")
            object.__setattr__(self, key, tuple(cols))
        if (self.time is None) == (self.rate_hz is None):
            raise InputError("input: give a time column or rate_hz (a table without one), not both and not neither")
        if self.rate_hz is not None and not (self.rate_hz > 0 and math.isfinite(self.rate_hz)):
            raise InputError(f"input rate_hz {self.rate_hz}: must be a rate in Hz > 0")
        if self.delimiter not in (None, ",", ";", "\t", " "):
            raise InputError(f"input delimiter {self.delimiter!r}: one of ',', ';', tab, ' '")
        if not (isinstance(self.skip_rows, int) and self.skip_rows >= 0):
            raise InputError(f"input skip_rows {self.skip_rows!r}: a whole number >= 0")

    @classmethod
    def from_dict(cls, d: dict, where: str = "input") -> "TableSpec":
        """A spec from a config table or keyword arguments; unknown keys are an InputError naming them."""
        known = {f.name for f in dataclasses.fields(cls)}
        bad = sorted(set(d) - known)
        if bad:
            raise InputError(f"{where}: unknown key(s) {', '.join(bad)} (known: {', '.join(sorted(known))})")
        d = {k: (None if v in ("none", "") else v) for k, v in d.items()}
        return cls(**d)

    def is_si(self) -> bool:
        return self == TableSpec()


def _split(line: str, delimiter: str | None) -> list[str]:
    return line.split() if delimiter == " " else [c.strip() for c in line.split(delimiter)]


def _find_delimiter(header: str) -> str:
    for d in (",", ";", "\t"):
        if d in header:
            return d
    return " "


def _bare(name: str) -> str:
    return re.sub(r"\s*\[[^\]]*\]\s*$", "", name.strip()).strip().lower()


def _column(spec_col, names: list[str] | None, ncol: int, where: str, key: str) -> tuple[int, float]:
    """(index, sign) of one column named by spec_col in a table of ncol columns (names: its header cells)."""
    text = str(spec_col).strip()
    sign = -1.0 if text.startswith("-") else 1.0
    text = text.lstrip("+-").strip()
    if text.isdigit():
        i = int(text)
        if i >= ncol:
            raise InputError(f"{where}: {key} column {i} does not exist (the table has {ncol}: 0-{ncol - 1})")
        return i, sign
    if names is not None:
        if text in names:
            return names.index(text), sign
        bare = [_bare(n) for n in names]
        if _bare(text) in bare:
            return bare.index(_bare(text)), sign
    raise InputError(f"{where}: no {key} column {text!r} (columns: {', '.join(names or [])})")


def read_table_imu(path, spec: TableSpec = TableSpec(), name: str | None = None) -> ImuSeq:
    """An IMU table at path read as spec says, converted to seconds, rad/s and m/s^2."""
    path = Path(path)
    where = str(path)
    lines = read_text(path).splitlines()[spec.skip_rows:]
    body_at = spec.skip_rows + 1
    while lines and not lines[0].strip():
        lines, body_at = lines[1:], body_at + 1
    if not lines:
        raise InputError(f"{where}: no header line after {spec.skip_rows} skipped line(s)")
    header = lines[0].lstrip("\ufeff").lstrip("#").strip()
    delim = spec.delimiter or _find_delimiter(header)
    names = _split(header, delim)
    body = [ln for ln in lines[1:] if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise InputError(f"{where}: no data rows after the header")
    try:
        a = np.loadtxt(io.StringIO("\n".join(body)), delimiter=None if delim == " " else delim, ndmin=2)
    except ValueError as e:
        raise InputError(f"{where}: unreadable row ({str(e).splitlines()[0][:100]}); is the delimiter "
                         f"{delim!r}?") from None
    return _from_columns(a, names if len(names) == a.shape[1] else None, spec, where, name or path.stem, body_at + 1)


def _from_columns(a: np.ndarray, names: list[str] | None, spec: TableSpec, where: str, name: str,
                  first_row: int) -> ImuSeq:
    ncol = a.shape[1]
    cols = [_column(c, names, ncol, where, f"{key} {ax}") for key in ("gyr", "acc")
            for ax, c in zip("xyz", getattr(spec, key))]
    idx, sign = zip(*cols)
    vals = a[:, list(idx)] * np.asarray(sign)
    gyr = vals[:, :3] * GYR_UNITS[spec.gyr_unit]
    acc = vals[:, 3:] * ACC_UNITS[spec.acc_unit]
    if spec.time is None:
        t = np.arange(len(a)) / spec.rate_hz
    else:
        ti, ts = _column(spec.time, names, ncol, where, "time")
        t = a[:, ti] * ts
        t = t * TIME_UNITS[spec.time_unit]
    return si_samples(t, gyr, acc, where, name, spec.sample_timing, first_row)


def imu_from_arrays(gyr, acc, t=None, *, time_unit: str = "s", gyr_unit: str = "rad/s", acc_unit: str = "m/s^2",
                    rate_hz: float | None = None, sample_timing: str = "end", name: str = "arrays") -> ImuSeq:
    """An ImuSeq from arrays gyr (N, 3), acc (N, 3) and stamps t (N,) in their units (or rate_hz without t)."""
    spec = TableSpec(time=None if t is None else 0, gyr=(1, 2, 3), acc=(4, 5, 6), time_unit=time_unit,
                     gyr_unit=gyr_unit, acc_unit=acc_unit, rate_hz=rate_hz, sample_timing=sample_timing)
    gyr, acc = np.asarray(gyr, float), np.asarray(acc, float)
    if gyr.ndim != 2 or gyr.shape[1] != 3 or acc.shape != gyr.shape:
        raise InputError(f"{name}: gyr and acc must both be (N, 3) arrays, got {gyr.shape} and {acc.shape}")
    tt = np.zeros(len(gyr)) if t is None else np.asarray(t, float).ravel()
    if tt.shape != (len(gyr),):
        raise InputError(f"{name}: t must hold one stamp a sample ({len(gyr)}), got {tt.shape}")
    return _from_columns(np.column_stack([tt, gyr, acc]), None, spec, name, name, 0)


def imu_from_frame(frame, spec: TableSpec = TableSpec(), name: str = "frame") -> ImuSeq:
    """An ImuSeq from a pandas DataFrame whose columns spec names (or numbers)."""
    names = [str(c) for c in frame.columns]
    try:
        a = frame.to_numpy(dtype=float)
    except (TypeError, ValueError) as e:
        raise InputError(f"{name}: the frame's columns must be numbers ({str(e).splitlines()[0][:80]})") from None
    return _from_columns(a, names, spec, name, name, 0)
