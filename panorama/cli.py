"""``panorama render`` and ``panorama build``: thin shells over panorama.pipeline."""
from __future__ import annotations

from pathlib import Path

from orientrack.data.cli import Parser, guarded
from orientrack.data.roots import DataRoot
from orientrack.data.model import InputError


@guarded
def panorama_main(argv=None):
    from orientrack import estimators
    from orientrack.data import config as bconfig
    from . import pipeline
    from .camera import Camera

    ap = Parser(prog="panorama", description="Render camera streams and stitch panoramas.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("render", help="render cam/camN.mat from a texture along a trajectory")
    r.add_argument("--texture", help="equirectangular image (default: a procedural texture)")
    r.add_argument("--data-root", required=True)
    r.add_argument("--dataset", type=int, required=True)
    r.add_argument("--out", required=True, help="folder that receives cam/camN.mat")
    r.add_argument("--fps", type=float, default=15.0)
    r.add_argument("--trajectory", default="vicon", help="vicon or a .tum/.csv track")
    r.add_argument("--calibration", choices=["seed", "rig"], default="rig")
    r.add_argument("--force", action="store_true")
    b = sub.add_parser("build", help="stitch a panorama from camera frames and a trajectory")
    b.add_argument("--config", help="TOML with [panorama] and optional [estimators.NAME] tables")
    b.add_argument("--data-root")
    b.add_argument("--cam-dir", help="camera folder if not <data-root>/cam")
    b.add_argument("--dataset", type=int)
    b.add_argument("--estimator", help="registry name, vicon, or a track file")
    b.add_argument("--width", type=int)
    b.add_argument("--height", type=int)
    b.add_argument("--clock-offset-s", type=float, help="camera clock minus IMU clock, s")
    b.add_argument("--calibration", choices=["seed", "rig"])
    b.add_argument("--set", action="append", default=[], metavar="NAME.KEY=VALUE")
    b.add_argument("--out", help="output folder (panorama.png, coverage.png, metrics.json)")
    b.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    if a.cmd == "render":
        root = DataRoot(a.data_root)
        out_file = Path(a.out) / "cam" / f"cam{a.dataset}.mat"
        if out_file.exists() and not a.force:
            raise InputError(f"{out_file}: exists already (pass --force to overwrite)")
        tex = None
        if not a.texture:
            from .render import procedural_texture
            tex = procedural_texture()
        p = pipeline.render_dataset(a.texture, root, a.dataset, a.out, a.fps, a.trajectory, Camera(), tex,
                                    a.calibration)
        print(f"panorama render: wrote {p}")
        return 0
    overrides = bconfig.parse_set(a.set)
    flags = {k: getattr(a, k) for k in ("data_root", "cam_dir", "dataset", "estimator", "width", "height",
                                        "clock_offset_s", "calibration", "out") if getattr(a, k) is not None}
    overrides.setdefault("panorama", {}).update(flags)  # the flags are checked as config values are
    cfg = estimators.load_config(a.config, overrides)
    pc = dict(cfg["panorama"])
    if pc["estimator"] == "best":
        raise InputError("panorama build: estimator 'best' picks among a bench run's scored estimators; name a "
                         "registry estimator, vicon or a track file")
    if not pc["data_root"]:
        raise InputError("panorama build: no data root (give --data-root or [panorama] data_root)")
    if not pc["out"]:
        raise InputError("panorama build: no output folder (give --out or [panorama] out)")
    if Path(pc["out"]).exists() and not a.force:
        raise InputError(f"{pc['out']}: exists already (choose another --out or pass --force)")
    root = DataRoot(pc["data_root"], pc["cam_dir"] or None)
    params = cfg["estimators"].get(pc["estimator"], {})
    res, scores, ref = pipeline.build_for(root, pc["dataset"], pc["estimator"], pc, params)
    pipeline.write_outputs(pc["out"], res, scores, ref, {"config": pc, "params": params}, force=a.force)
    line = ", ".join(f"{k} {v:.3g}" if isinstance(v, float) else f"{k} {v}" for k, v in scores.items())
    print(f"panorama build: dataset {pc['dataset']} with {pc['estimator']}: {line}; wrote {pc['out']}")
    return 0
