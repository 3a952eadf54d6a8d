"""Live tracking: SI CSV rows in (a pipe, a socket, a growing file), orientation rows out, one per sample.

The first ``init_s`` seconds are buffered to initialise the estimator (tilt, gyro bias, noise from the
rest window, exactly as ``run`` does), then every sample goes through ``update`` and its orientation is
written at once. With ``smoother_fixed_lag``'s ``output="lagged"`` each sample's row is written once it is
final instead (between delay_s and delay_s + 2 key_dt_s later), the last ones at the end of the stream.
Rows with NaN/inf values, or isolated rows beyond ``data.checks.beyond_limits``' (corrupt), are skipped and counted;
anything else malformed stops the stream with an InputError naming the line, as do more rows beyond the limits in a
row (``data.checks.corrupt_samples``), stamps that are not seconds and a specific force that is not m/s^2
(``data.checks.check_si_units``, on the initial window). Comment lines before the header are read as an SI CSV file's
are (``data.imu_csv.imu_csv_preamble``: ``# sample_timing = start`` for a sensor whose samples start their interval).
Gaps are not bridged (that needs the samples after them); over a step longer than ``data.model.UNKNOWN_GAP_S``
the project's estimators know no rate, as over a recording's long gap (the peers hold the rate over it). A channel
clipped at its full scale is found as the samples arrive (``calibration.faults.ClipWatch``, once its level has held
the samples ``clipped_mask`` asks): from then on a clipped specific force reaches the estimator flagged invalid
(not reconstructed: that needs the samples after it), and both sensors' clipped samples are counted. With
``despike`` (``track --live --despike``) one-sample spikes are replaced as ``repair_si`` replaces them, every row
then written SPIKE_CONTEXT + 2 samples later.
"""
from __future__ import annotations

import math
from typing import Callable, Iterable

import numpy as np

from orientrack.data.checks import MAX_CORRUPT_RUN, beyond_limits, check_si_units, units_error
from orientrack.data.imu_csv import imu_csv_preamble
from orientrack.data.io import IMU_CSV_HEADER, TRACK_CSV_HEADER
from orientrack.calibration.faults import ACC_CLIP_FLOOR_M_S2, GYR_CLIP_FLOOR_RAD_S, ClipWatch, SpikeWatch
from orientrack.data.model import ImuSeq, InputError


def _parse(line: str, lineno: int, where: str):
    parts = line.strip().split(",")
    if len(parts) != 7:
        raise InputError(f"{where}: line {lineno} has {len(parts)} columns, expected 7 ({IMU_CSV_HEADER})")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise InputError(f"{where}: line {lineno} is not numeric: {line.strip()[:80]!r}") from None
    return vals


def stream(est, lines: Iterable[str], write: Callable[[str], None], where: str = "stdin",
           despike: bool = False) -> dict:
    """Run estimator ``est`` over CSV ``lines`` (header first), calling ``write`` with each output row
    (``t_s,qw,qx,qy,qz``, header first); with ``despike`` each row first waits SPIKE_CONTEXT + 2 rows for
    ``calibration.faults.SpikeWatch`` (a one-sample spike put on its neighbours' line, as a whole recording's
    ``repair_si`` puts it). The stream's sample timing (its comment lines) reaches the estimator.
    Returns counts (samples, skipped NaN/inf rows, skipped corrupt rows, samples with the accelerometer and with the
    gyro at a clipping level, spikes of the rate and of the specific force replaced)."""
    if not est.streaming:
        raise InputError(f"{est.name} is a batch method and cannot run live (smoother_fixed_lag is its online "
                         f"counterpart)")
    it = iter(lines)
    timing, header, at = imu_csv_preamble(it, where)
    if header is None or header.strip().replace(" ", "") != IMU_CSV_HEADER:
        raise InputError(f"{where}: line {at if header is not None else at + 1} must be the header {IMU_CSV_HEADER}")
    write(TRACK_CSV_HEADER + "\n")
    init_s = est.params.init_s
    buf: list[tuple[list[float], bool]] = []  # each row and whether its specific force is valid
    acc_clip, gyr_clip = ClipWatch(ACC_CLIP_FLOOR_M_S2), ClipWatch(GYR_CLIP_FLOOR_RAD_S)
    n = skipped = corrupt = corrupt_run = 0
    started = False
    t_last = -math.inf

    lagged = getattr(est.params, "output", None) == "lagged"  # smoother_fixed_lag: rows follow delay_s later

    def put(t, q):
        write(f"{t:.9f},{q[0]:.9f},{q[1]:.9f},{q[2]:.9f},{q[3]:.9f}\n")

    def put_lagged(finish=False):
        for t, q in zip(*est.lagged_rows(finish=finish)[:2]):
            put(t, q)

    def emit(row, acc_valid):
        q = est.update(row[0], row[1:4], row[4:7], acc_valid=acc_valid)
        if lagged:
            put_lagged()
        else:
            put(row[0], q)

    watch = SpikeWatch() if despike else None

    def take(row):  # a row that has passed the spike watch: on to the estimator, or the initial window
        nonlocal started
        gyr_clip.push(row[1:4])
        acc_valid = not acc_clip.push(row[4:7])
        if started:
            emit(row, acc_valid)
            return
        buf.append((row, acc_valid))
        if row[0] - buf[0][0][0] >= init_s and len(buf) >= 2:
            _initialise(est, [r for r, _ in buf], timing, where)
            for r, ok in buf:
                emit(r, ok)
            started = True

    for lineno, line in enumerate(it, start=at + 1):
        if not line.strip():
            continue
        row = _parse(line, lineno, where)
        if not math.isfinite(row[0]):
            raise InputError(f"{where}: line {lineno} has no valid time stamp")
        if not all(math.isfinite(v) for v in row[1:]):
            skipped += 1
            continue
        if beyond_limits(np.array([row[1:4]]), np.array([row[4:7]]))[0]:
            corrupt_run += 1
            if corrupt_run > MAX_CORRUPT_RUN:
                raise units_error(f"{where}: line {lineno}", np.array([row[1:4]]), np.array([row[4:7]]))
            corrupt += 1
            continue
        corrupt_run = 0
        if not row[0] > t_last:
            raise InputError(f"{where}: line {lineno}: time stamp {row[0]:.6f} s is not after the previous one "
                             f"({t_last:.6f} s)")
        t_last = row[0]
        n += 1
        if watch is None:
            take(row)
            continue
        for t, gyr, acc, _ in watch.push(row[0], row[1:4], row[4:7]):
            take([t, *gyr.tolist(), *acc.tolist()])
    if watch is not None:
        for t, gyr, acc, _ in watch.finish():
            take([t, *gyr.tolist(), *acc.tolist()])
    if not started:  # a stream shorter than the initial window: initialise on what there is
        if len(buf) < 2:
            raise InputError(f"{where}: needs at least 2 samples, got {len(buf)}")
        _initialise(est, [r for r, _ in buf], timing, where)
        for r, ok in buf:
            emit(r, ok)
    if lagged:
        put_lagged(finish=True)
    spikes = (0, 0) if watch is None else watch.found
    return {"samples": n, "skipped": skipped, "corrupt": corrupt, "acc_clipped": acc_clip.clipped,
            "gyr_clipped": gyr_clip.clipped, "gyr_spikes": spikes[0], "acc_spikes": spikes[1]}


def _initialise(est, rows: list, sample_timing: str, where: str) -> None:
    a = np.asarray(rows, float)
    check_si_units(a[:, 0], a[:, 4:7], f"{where}: the first {len(a)} samples", a[:, 1:4])
    est.initialise(ImuSeq(t_s=a[:, 0], gyr_rad_s=a[:, 1:4], acc_m_s2=a[:, 4:7], name="live",
                          sample_timing=sample_timing))
