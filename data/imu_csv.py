"""The SI IMU CSV (``t_s,gyr_x_rad_s,...,acc_z_m_s2`` after optional ``#`` comment lines) and the TUM / CSV
track files: readers (one-line InputError on bad input) and atomic writers."""
from __future__ import annotations

import io
import re
from pathlib import Path

import numpy as np

from . import quat
from .checks import BEYOND_LIMITS, GYR_NOTE_RAD_S, check_si_units, corrupt_samples, deg_s_note
from .io import IMU_CSV_HEADER, TRACK_CSV_HEADER, read_table, read_text, write_text
from .model import SAMPLE_TIMINGS, ImuSeq, InputError, Track, check_times


_SETTING_LINE = re.compile(r"#\s*([A-Za-z_]\w*)\s*=\s*(.*)$")


def imu_csv_preamble(lines, where: str) -> tuple[str, str | None, int]:
    """An SI CSV's lines up to its header: ``(sample_timing, header line or None, the header's line number)``.

    Lines before the header that start with ``#`` are comments; one of the form ``# sample_timing = start`` (or
    ``end``, the default) states which interval each sample covers (``ImuSeq.sample_timing``). Any other
    ``# name = value`` comment is an error, so that a misspelt setting is not taken for a remark."""
    timing, lineno = "end", 0
    for line in lines:
        lineno += 1
        if lineno == 1:
            line = line.lstrip("\ufeff")  # a byte-order mark read as text (a stream; files drop it on decoding)
        s = line.strip()
        if not s.startswith("#"):
            return timing, line, lineno
        m = _SETTING_LINE.match(s)
        if m is None:
            continue
        key, value = m.group(1), m.group(2).strip().strip("\"'")
        if key != "sample_timing":
            raise InputError(f"{where}: line {lineno}: unknown setting {key!r} (an SI CSV's comment lines set only "
                             f"sample_timing)")
        if value not in SAMPLE_TIMINGS:
            raise InputError(f"{where}: line {lineno}: sample_timing must be one of {', '.join(SAMPLE_TIMINGS)}, "
                             f"got {value!r}")
        timing = value
    return timing, None, lineno


def read_imu_csv(path, name: str | None = None) -> ImuSeq:
    """SI IMU CSV with header t_s,gyr_x_rad_s,...,acc_z_m_s2 (any rate), after optional comment lines
    (``imu_csv_preamble``: ``# sample_timing = start`` for a sensor whose samples start their interval)."""
    lines = read_text(Path(path)).splitlines()
    timing, header, at = imu_csv_preamble(lines, str(path))
    if header is None and at:
        raise InputError(f"{path}: no header line after its {at} comment line{'' if at == 1 else 's'}")
    if header is not None and header.strip().replace(" ", "") != IMU_CSV_HEADER:
        raise InputError(f"{path}: header is '{header.strip()[:80]}', expected '{IMU_CSV_HEADER}' (a CSV of its own "
                         f"layout: name its columns and units with --time, --gyr, --acc and --time-unit, --gyr-unit, "
                         f"--acc-unit)")
    a = read_table(path, IMU_CSV_HEADER, 7, lines[at - 1:] if at else lines)
    return si_samples(a[:, 0], a[:, 1:4], a[:, 4:7], str(path), name or Path(path).stem, timing, at + 1)


HELD_MOVING_RAD_S = 0.1  # a row repeating the one before while the gyro reads more than this is a held sample ...
HELD_MIN_FRACTION = 0.01  # ... and a recording with at least this share of them repeats held samples


def si_samples(t_s, gyr_rad_s, acc_m_s2, where: str, name: str, timing: str = "end", first_row: int = 1) -> ImuSeq:
    """An ImuSeq of SI samples from any reader (sample i is row first_row + i of where): stamps checked, isolated
    NaN or corrupt rows skipped and noted, rows that repeat the sample before them exactly dropped and noted where
    the recording repeats held samples (an IMU slower than its logger: repeats in motion), the units checked (an InputError naming the flag that says them), a gyro that
    looks like deg/s noted."""
    t_s, gyr, acc = (np.asarray(x, float) for x in (t_s, gyr_rad_s, acc_m_s2))
    if not np.isfinite(t_s).all():
        raise InputError(f"{where}: row {int(np.flatnonzero(~np.isfinite(t_s))[0]) + first_row} has no valid time "
                         f"stamp")
    check_times(t_s, where)
    a = np.column_stack([t_s, gyr, acc])
    nan = ~np.isfinite(a[:, 1:]).all(axis=1)
    beyond = corrupt_samples(a[:, 1:4], a[:, 4:7], where, first_row=first_row)
    bad = nan | beyond
    faults = ()
    if bad.any():  # isolated bad samples are skipped, and said so
        if bad.mean() > 0.5 or (~bad).sum() < 2:
            raise InputError(f"{where}: {int(bad.sum())} of {len(a)} rows have NaN or inf values or values "
                             f"{BEYOND_LIMITS}")
        faults = tuple(f"{int(m.sum())} {what} skipped" for m, what in (
            (nan, "NaN/inf samples"), (beyond, f"samples {BEYOND_LIMITS} (corrupt)")) if m.any())
        a = a[~bad]
    held = np.r_[False, (a[1:, 1:] == a[:-1, 1:]).all(axis=1)]
    moving = np.linalg.norm(a[:, 1:4], axis=1) > HELD_MOVING_RAD_S
    if (held & moving).sum() >= HELD_MIN_FRACTION * len(a):  # a repeat in motion is a held sample, not a reading
        faults += (f"{int(held.sum())} rows repeat the sample before them (an IMU slower than its logger): "
                   f"dropped",)
        a = a[~held]
    check_si_units(a[:, 0], a[:, 4:7], where, a[:, 1:4])
    fast = float(np.percentile(np.linalg.norm(a[:, 1:4], axis=1), 99))
    if fast > GYR_NOTE_RAD_S:
        faults += (f"gyro rates reach {fast:.0f} rad/s (99th percentile), beyond most gyros' +/-2000 deg/s "
                   f"({GYR_NOTE_RAD_S:.1f} rad/s): are they deg/s? (say so with --gyr-unit deg/s)",)
    else:
        faults += deg_s_note(a[:, 0], a[:, 1:4], a[:, 4:7])
    return ImuSeq(t_s=a[:, 0], gyr_rad_s=a[:, 1:4], acc_m_s2=a[:, 4:7], name=name, faults=faults,
                  sample_timing=timing)


def imu_csv_text(imu: ImuSeq) -> str:
    """The recording as SI CSV text: ``# sample_timing = start`` if its samples start their interval, the header
    line, then one line per sample."""
    a = np.column_stack([imu.t_s, imu.gyr_rad_s, imu.acc_m_s2])
    buf = io.StringIO()
    if imu.sample_timing != "end":
        buf.write(f"# sample_timing = {imu.sample_timing}\n")
    np.savetxt(buf, a, delimiter=",", fmt="%.9f", header=IMU_CSV_HEADER, comments="")
    return buf.getvalue()


def write_imu_csv(path, imu: ImuSeq) -> None:
    write_text(path, imu_csv_text(imu))


def write_track(path, track: Track, overwrite: bool = True) -> None:
    """Write a track as TUM (``t tx ty tz qx qy qz qw``, zero translation) or CSV (``t_s,qw,qx,qy,qz``)."""
    path = Path(path)
    q = track.quat_wxyz
    buf = io.StringIO()
    if path.suffix == ".tum":
        a = np.column_stack([track.t_s, np.zeros((len(q), 3)), q[:, 1:], q[:, :1]])
        np.savetxt(buf, a, fmt="%.9f", delimiter=" ")
    elif path.suffix == ".csv":
        np.savetxt(buf, np.column_stack([track.t_s, q]), fmt="%.9f", delimiter=",", header=TRACK_CSV_HEADER,
                   comments="")
    else:
        raise InputError(f"{path}: output must end in .tum or .csv")
    write_text(path, buf.getvalue(), overwrite=overwrite)


def read_track(path, strict_unit: bool = False) -> Track:
    """A TUM (``t tx ty tz qx qy qz qw``) or CSV (``t_s,qw,qx,qy,qz``) track. With ``strict_unit`` a quaternion
    whose norm is off 1 by more than quat.UNIT_TOL is an error (else every quaternion is normalised)."""
    path = Path(path)
    if path.suffix == ".csv":
        a = read_table(path, TRACK_CSV_HEADER, 5)
        t, q = a[:, 0], a[:, 1:5]
    elif path.suffix == ".tum":
        rows = [ln for ln in read_text(path).splitlines() if ln.strip() and not ln.startswith("#")]
        if not rows:
            raise InputError(f"{path}: no TUM rows")
        try:
            a = np.loadtxt(io.StringIO("\n".join(rows)), ndmin=2)
        except ValueError as e:
            raise InputError(f"{path}: unreadable TUM row ({str(e).splitlines()[0][:100]})") from None
        if a.size == 0 or a.shape[1] != 8:
            raise InputError(f"{path}: TUM rows need 8 columns 't tx ty tz qx qy qz qw'")
        t, q = a[:, 0], np.column_stack([a[:, 7], a[:, 4:7]])
    else:
        raise InputError(f"{path}: track files must end in .tum or .csv")
    if len(t) < 2:
        raise InputError(f"{path}: {len(t)} row(s), need at least 2")
    bad = ~np.isfinite(q).all(axis=1)
    if bad.any():
        raise InputError(f"{path}: quaternion in row {int(np.flatnonzero(bad)[0]) + 1} is NaN or inf")
    if strict_unit:
        off = np.abs(np.linalg.norm(q, axis=1) - 1.0)
        if off.max() > quat.UNIT_TOL:
            i = int(np.argmax(off))
            raise InputError(f"{path}: quaternion in row {i + 1} is not a unit quaternion (norm "
                             f"{np.linalg.norm(q[i]):.4g})")
    check_times(t, str(path))
    return Track(t_s=t, quat_wxyz=q, name=path.stem)
