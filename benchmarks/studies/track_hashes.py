"""SHA-1 of every estimator's track (quaternions and gyro biases) on every recording of the corpora, to show that a
change is bit-identical: write the hashes before it, compare after.

    python -m orientrack.benchmarks.studies.track_hashes --ese650 ../shared/data/ese650 --broad ../shared/data/broad \\
        --out before.json
    python -m orientrack.benchmarks.studies.track_hashes --ese650 ../shared/data/ese650 --broad ../shared/data/broad \\
        --compare before.json

ESE650 datasets are calibrated with the committed rig file (every dataset, with or without Vicon), BROAD trials are
read as they are; the estimators default to ours (gyro, ukf, ukf_bias, smoother, smoother_fixed_lag).
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import hashlib
import json
import sys

import numpy as np

from orientrack import estimators
from orientrack.data.cli import guarded
from orientrack.data.io import write_text
from orientrack.data.model import InputError
from orientrack.data.roots import open_root
from ..evaluate import load_dataset

OURS = "gyro,ukf,ukf_bias,smoother,smoother_fixed_lag"


def _hashes(kind: str, root_path: str, n: int, names: list[str]) -> tuple[str, dict]:
    root = open_root(root_path)
    if kind == "ese650":
        from orientrack.calibration import select
        cal = select.named("rig")
        ds = load_dataset(root, n, lambda m: cal)
    else:
        ds = load_dataset(root, n)
    out = {}
    for name in names:
        tr = estimators.make(name).run(ds.imu)
        h = hashlib.sha1(np.ascontiguousarray(tr.quat_wxyz).tobytes())
        if tr.bias_rad_s is not None:
            h.update(np.ascontiguousarray(tr.bias_rad_s).tobytes())
        out[name] = h.hexdigest()
    return f"{kind}-{n}", out


def track_hashes(ese650: str | None, broad: str | None, names: list[str], jobs: int = 2) -> dict:
    tasks = [("ese650", ese650, n) for n in (open_root(ese650).datasets() if ese650 else [])]
    tasks += [("broad", broad, n) for n in (open_root(broad).datasets() if broad else [])]
    if not tasks:
        raise InputError("track_hashes: give --ese650 and/or --broad")
    with cf.ProcessPoolExecutor(jobs) as ex:
        return dict(ex.map(_hashes, *zip(*[(k, p, n, names) for k, p, n in tasks])))


@guarded(prog="track_hashes")
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m orientrack.benchmarks.studies.track_hashes")
    ap.add_argument("--ese650", help="ESE650 data root (rig calibration)")
    ap.add_argument("--broad", help="folder of BROAD trials")
    ap.add_argument("--estimators", default=OURS)
    ap.add_argument("--jobs", type=int, default=2)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--out", help="write the hashes to this JSON file")
    g.add_argument("--compare", help="compare with the hashes in this JSON file; exit 1 where any differs")
    a = ap.parse_args(argv)
    names = [e.strip() for e in a.estimators.split(",") if e.strip()]
    for e in names:
        estimators.estimator_class(e)
    got = track_hashes(a.ese650, a.broad, names, a.jobs)
    n = sum(len(v) for v in got.values())
    if a.out:
        write_text(a.out, json.dumps(got, indent=1, sort_keys=True))
        print(f"{n} tracks of {len(got)} recordings -> {a.out}")
        return 0
    try:
        want = json.loads(open(a.compare).read())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"{a.compare}: not a readable hash file ({type(e).__name__})") from None
    differ = sorted(f"{rec} {est}" for rec in got for est in got[rec] if want.get(rec, {}).get(est) != got[rec][est])
    print(f"{n} tracks of {len(got)} recordings: " + ("bit-identical" if not differ else
                                                      f"{len(differ)} differ: {', '.join(differ[:20])}"))
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
