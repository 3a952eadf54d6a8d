"""``calibrate fit``: fit a raw rig's calibration (offsets, sensitivities, misalignment) against Vicon; writes TOML."""
from __future__ import annotations

import sys

from orientrack.data.cli import Parser, guarded
from orientrack.data.io import write_text
from orientrack.data.roots import DataRoot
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
    a = ap.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(calibrate_main())
