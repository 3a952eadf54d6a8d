"""``calibrate fit``: fit a rig calibration against Vicon; ``calibrate gyro``: an SI recording's gyro correction
from recordings without truth. Each writes TOML."""
from __future__ import annotations

import sys

from orientrack.data.cli import Parser, guarded
from orientrack.data.io import DataRoot, write_text
from orientrack.data.model import InputError


@guarded
def calibrate_main(argv=None):
    from orientrack.data.config import parse_datasets
    from . import fit

    ap = Parser(prog="calibrate", description="Rig calibration from data.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("fit", help="fit offsets, sensitivities and misalignment against Vicon")
    f.add_argument("--data-root", required=True)
    f.add_argument("--datasets", default="all", help="e.g. 1-9 (default: every dataset with Vicon)")
    f.add_argument("--out", required=True, help="rig calibration TOML to write")
    f.add_argument("--force", action="store_true")
    g = sub.add_parser("gyro", help="an SI IMU's gyro scales and axis couplings from its recordings (no truth)")
    g.add_argument("inputs", nargs="+", help="SI recordings: BROAD trial .mat files, SI .csv files or folders of "
                                             "BROAD trials")
    g.add_argument("--datasets", default="all", help="trials of the folders, e.g. 1-12 (default: every trial)")
    g.add_argument("--out", required=True, help="gyro calibration TOML to write")
    g.add_argument("--jobs", type=int, default=1, help="recordings fitted in parallel")
    g.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    if a.cmd == "gyro":
        return _gyro(a, argv)
    root = DataRoot(a.data_root)
    ds = parse_datasets(a.datasets) or [n for n in root.datasets() if root.has_vicon(n)]
    missing = [n for n in ds if n not in root.datasets()]
    if missing:
        raise InputError(f"{root.root}: no imuRaw file for dataset(s) {missing}")
    rep = fit.fit(root, ds, report=True)
    c = rep.calib
    print(f"calibrate: fitted on datasets {ds}: {rep.n_acc} accelerometer samples, {rep.n_gyr} gyro windows")
    for i, ax in enumerate("xyz"):
        print(f"  acc {ax}: {c.acc_counts_per_g[i]:7.2f} counts/g, offset {c.acc_offset_counts[i]:7.2f} counts, "
              f"robust residual {rep.acc_rms_counts[i]:.2f} counts")
    for i, ax in enumerate("xyz"):
        print(f"  gyr {ax}: {c.gyr_counts_per_rad_s[i]:7.2f} counts/(rad/s), window-rate fit residual "
              f"{rep.gyr_rms_counts[i]:.2f} counts")
    if "gyr_refined" in c.source:
        print(f"  gyro refined against Vicon rotations, {c.source['gyr_refined']}")
    print("  clock offsets (Vicon minus IMU): " + ", ".join(f"{k}: {v * 1e3:.1f} ms"
                                                          for k, v in rep.clock_offsets_s.items()))
    header = f"# Rig calibration written by: calibrate fit --data-root {a.data_root} --datasets {a.datasets}\n"
    write_text(a.out, header + c.to_toml(), overwrite=a.force)
    print(f"wrote {a.out}")
    return 0


def _gyro(a, argv) -> int:
    import concurrent.futures as cf
    from pathlib import Path

    from orientrack.data.config import parse_datasets
    from orientrack.data.io import SI_ROOT_KINDS, open_root
    from . import si_gyro

    want = parse_datasets(a.datasets)
    paths = []
    for inp in a.inputs:
        p = Path(inp)
        if p.is_dir():
            root = open_root(p)
            if root.kind not in SI_ROOT_KINDS:
                raise InputError(f"{p}: not a folder of BROAD trials or SI recordings (a raw rig's gyro is "
                                 f"calibrated against Vicon by calibrate fit)")
            ns = root.datasets() if want is None else want
            missing = [n for n in ns if n not in root.datasets()]
            if missing:
                raise InputError(f"{p}: no trial file for trial(s) {missing} (found {root.datasets()})")
            paths += [root.trial_path(n) for n in ns]
        elif p.is_file():
            paths.append(p)
        else:
            raise InputError(f"{p}: no such file or folder")
    paths = list(dict.fromkeys(p.resolve() for p in paths))  # a recording given twice counts once
    names = [p.name for p in paths]
    names = names if len(set(names)) == len(names) else [str(p) for p in paths]
    if a.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {a.jobs}")
    if Path(a.out).exists() and not a.force:
        raise InputError(f"{a.out}: exists already (pass --force to overwrite)")
    imus = [si_gyro.read_si(p) for p in paths]  # every input read (and checked) once, before any fit runs
    turned = {n: si_gyro.turned_rad(imu) for n, imu in zip(names, imus)}
    if a.jobs == 1 or len(imus) == 1:
        mats = [si_gyro.fit_recording(imu) for imu in imus]
    else:
        with cf.ProcessPoolExecutor(min(a.jobs, len(imus))) as ex:
            mats = list(ex.map(si_gyro.fit_recording, imus))
    fits = dict(zip(names, mats))
    cmd = "calibrate " + " ".join(argv if argv is not None else sys.argv[1:])
    cal = si_gyro.combine(fits, {"written_by": cmd})
    print(f"calibrate: gyro correction S - I (%) of {len(fits)} SI recording(s), entries xx yy zz xy xz yz:")
    for name, m in fits.items():
        print(f"  {name}: " + " ".join(f"{v:+.2f}" for v in si_gyro.correction_pct(m))
              + f"  (turns {turned[name]:.0f} rad in all)")
    print("  mean: " + " ".join(f"{v:+.2f}" for v in si_gyro.correction_pct(cal.matrix))
          + f"  (spread of the recordings' entries: {cal.source['entry_spread_pct']})")
    if sum(turned.values()) < si_gyro.CAUSAL_FIRST_RAD:
        print(f"  note: the recordings turn {sum(turned.values()):.0f} rad in all, less than the "
              f"{si_gyro.CAUSAL_FIRST_RAD:.0f} rad a causal refit waits for: it tells the fit little (it stays near "
              f"the identity)")
    header = f"# SI gyro calibration written by: {cmd}\n# corrected body rates = gyr_matrix @ measured rates\n"
    write_text(a.out, header + cal.to_toml(), overwrite=a.force)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(calibrate_main())
