"""Tables, result files and plots of a benchmark run."""
from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

METRICS = (("inclination_rmse_deg", "incl"), ("heading_rmse_deg", "head"), ("total_rmse_deg", "total"))


def table_rows(rows: list[dict], est_names: list[str]) -> tuple[list[str], list[list[str]]]:
    """rows: one per dataset {dataset, has_gt, results: {est: {scores, samples_per_s}}}; returns header, cells."""
    header = ["dataset"] + [f"{e}:{short}" for e in est_names for _, short in METRICS] + \
             [f"{e}:kS/s" for e in est_names]
    cells = []
    acc = {(e, m): [] for e in est_names for m, _ in METRICS}
    spd = {e: [] for e in est_names}
    for r in rows:
        line = [str(r["dataset"]) + ("" if r["has_gt"] else " (no ground truth)")]
        for e in est_names:
            res = r["results"].get(e)
            for m, _ in METRICS:
                if res is None or res.get("scores") is None:
                    line.append("-" if res is None or r["has_gt"] else "n/a")
                else:
                    v = res["scores"][m]
                    acc[(e, m)].append(v)
                    line.append(f"{v:.2f}")
        for e in est_names:
            res = r["results"].get(e)
            if res is None:
                line.append("-")
            else:
                spd[e].append(res["samples_per_s"])
                line.append(f"{res['samples_per_s'] / 1e3:.1f}")
        cells.append(line)
    mean = ["mean"]
    for e in est_names:
        for m, _ in METRICS:
            mean.append(f"{np.mean(acc[(e, m)]):.2f}" if acc[(e, m)] else "-")
    for e in est_names:
        mean.append(f"{np.mean(spd[e]) / 1e3:.1f}" if spd[e] else "-")
    cells.append(mean)
    return header, cells


def group_rows(rows: list[dict], est_names: list[str]) -> tuple[list[str], list[list[str]]]:
    """Means over the trials of each group named in the rows' info["groups"] (BROAD's trials.json), then over every
    scored trial. Cells are "total (inclination)" in deg; a header column per estimator."""
    order: list[str] = []
    for r in rows:
        for gname in r["info"].get("groups", []):
            if gname != "all_trials" and gname not in order:
                order.append(gname)
    header = ["group", "trials"] + est_names
    cells = []

    def line(label, members):
        out = [label, str(len(members))]
        for e in est_names:
            sc = [r["results"][e]["scores"] for r in members if e in r["results"] and r["results"][e]["scores"]]
            out.append(f"{np.mean([x['total_rmse_deg'] for x in sc]):.2f} "
                       f"({np.mean([x['inclination_rmse_deg'] for x in sc]):.2f})" if sc else "-")
        return out

    scored = [r for r in rows if r["has_gt"]]
    for gname in order:
        members = [r for r in scored if gname in r["info"].get("groups", [])]
        if members:
            cells.append(line(gname, members))
    cells.append(line("all", scored))
    return header, cells


def metric_tables(rows: list[dict], est_names: list[str]) -> str:
    """What a person compares in a terminal: one table per metric (total, inclination, heading RMSE in deg, then
    thousand samples per second), datasets as rows and estimators as columns, each with its mean row."""
    out = []
    for key, title, scale, fmt in (("total_rmse_deg", "total RMSE deg", 1.0, "{:.2f}"),
                                   ("inclination_rmse_deg", "inclination RMSE deg", 1.0, "{:.2f}"),
                                   ("heading_rmse_deg", "heading RMSE deg", 1.0, "{:.2f}"),
                                   ("samples_per_s", "thousand samples per second", 1e-3, "{:.1f}")):
        header = [title] + list(est_names)
        cells, acc = [], {e: [] for e in est_names}
        for r in rows:
            line = [str(r["dataset"]) + ("" if r["has_gt"] else " (no ground truth)")]
            for e in est_names:
                res = r["results"].get(e)
                v = None if res is None else (res["samples_per_s"] if key == "samples_per_s" else
                                              (res["scores"] or {}).get(key))
                if v is None:
                    line.append("-")
                else:
                    acc[e].append(v * scale)
                    line.append(fmt.format(v * scale))
            cells.append(line)
        cells.append(["mean"] + [fmt.format(np.mean(acc[e])) if acc[e] else "-" for e in est_names])
        out.append(format_text(header, cells))
    return "\n\n".join(out)


def format_text(header, cells) -> str:
    w = [max(len(h), *(len(c[i]) for c in cells)) for i, h in enumerate(header)]
    out = ["  ".join(h.rjust(w[i]) for i, h in enumerate(header))]
    out += ["  ".join(c[i].rjust(w[i]) for i in range(len(header))) for c in cells]
    return "\n".join(out)


def format_md(header, cells) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(c) + " |" for c in cells]
    return "\n".join(out)


def format_csv(header, cells) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(cells)
    return buf.getvalue()


def dumps_json(obj) -> str:
    return json.dumps(obj, indent=2, sort_keys=True, default=_jsonable)


def write_json(path: Path, obj) -> None:
    path.write_text(dumps_json(obj))


def _jsonable(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


def plot_motion(imu) -> dict:
    """plot_dataset's "motion": what the motion was, |a| - g (m/s^2) and |omega| (rad/s), beside the errors."""
    from orientrack.data.model import G
    return {"t": imu.t_s, "acc_dev_m_s2": np.linalg.norm(imu.acc_m_s2, axis=1) - G,
            "gyr_norm_rad_s": np.linalg.norm(imu.gyr_rad_s, axis=1)}


def plot_truth(gt, t_first_s: float, t_last_s: float) -> dict:
    """plot_dataset's "gt": the truth's roll, pitch, yaw (deg) over the recording's span (s, one clock)."""
    from orientrack.data import quat
    m = (gt.t_s >= t_first_s) & (gt.t_s <= t_last_s)
    return {"t": gt.t_s[m], "rpy_deg": np.degrees(quat.to_euler_zyx(gt.quat_wxyz[m]))}


def plot_estimate(track, scores=None, errors=None) -> dict:
    """plot_dataset's entry of one estimate: its roll, pitch, yaw (deg; the scored heading offset removed), its
    gyro bias, and with scores and errors (``metrics.score``'s) its total error over time."""
    from orientrack.data import quat
    p = {"t": track.t_s, "bias": track.bias_rad_s}
    q = track.quat_wxyz
    if scores is not None:
        q = quat.mul(quat.yaw_quat(-np.radians(scores.heading_offset_deg)), q)
        p["t_err"] = errors["t_s"]
        p["total_err_deg"] = np.degrees(errors["total"])
    p["rpy_deg"] = np.degrees(quat.to_euler_zyx(q))
    return p


def plot_dataset(path: Path, dataset: int, plot: dict, title: str | None = None) -> None:
    """plot: {"gt": {t, rpy_deg}, "motion": {t, acc_dev_m_s2, gyr_norm_rad_s}, est: {t, rpy_deg, total_err_deg,
    t_err, bias}} (plot_motion, plot_truth, plot_estimate): the estimates against the truth, the error over time beside
    |a| - g and |omega| (when and why an estimator lost its way), and the gyro-bias estimates; title: the figure's
    (default: the dataset's)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ests = {k: v for k, v in plot.items() if k not in ("gt", "motion")}
    fig, ax = plt.subplots(7, 1, figsize=(11, 16), sharex=True)
    gt, motion = plot.get("gt"), plot.get("motion")
    starts = [p["t"][0] for p in ests.values()] + ([gt["t"][0]] if gt is not None else []) + \
        ([motion["t"][0]] if motion is not None else [])
    t0 = min(starts) if starts else 0.0
    for i, lab in enumerate(("roll", "pitch", "yaw")):
        if gt is not None:
            ax[i].plot(gt["t"] - t0, gt["rpy_deg"][:, i], "k", lw=2, label="truth")
        for name, p in ests.items():
            ax[i].plot(p["t"] - t0, p["rpy_deg"][:, i], lw=0.8, label=name)
        ax[i].set_ylabel(f"{lab} [deg]")
    ax[0].legend(loc="upper right", fontsize=7, ncol=4)
    for name, p in ests.items():
        if p.get("total_err_deg") is not None:
            ax[3].plot(p["t_err"] - t0, p["total_err_deg"], lw=0.8, label=name)
        if p.get("bias") is not None:
            ax[6].plot(p["t"] - t0, np.degrees(p["bias"]), lw=0.8)
    if motion is not None:
        ax[4].plot(motion["t"] - t0, motion["acc_dev_m_s2"], "C7", lw=0.5)
        ax[5].plot(motion["t"] - t0, motion["gyr_norm_rad_s"], "C7", lw=0.5)
    ax[3].set_ylabel("total error [deg]")
    ax[4].set_ylabel("|a| - g [m/s^2]")
    ax[5].set_ylabel("|omega| [rad/s]")
    ax[6].set_ylabel("gyro bias [deg/s]")
    ax[6].set_xlabel("time [s]")
    ax[0].set_title(title or f"dataset {dataset}: estimates (heading offset removed) vs truth")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def panorama_table(rows) -> str:
    """rows: (dataset, panorama entry) -> a markdown table."""
    out = ["| dataset | trajectory | misalignment median deg | p90 deg | photometric RMSE | consistency | "
           "Vicon consistency | coverage |", "|---|---|---|---|---|---|---|---|"]
    for n, p in rows:
        if p.get("status") != "ok":
            out.append(f"| {n} | {p.get('status')} | | | | | | |")
            continue
        s = p["scores"]
        v = p.get("vicon_scores", {})

        def f(x):
            return "-" if x is None or x != x else f"{x:.2f}"
        out.append(f"| {n} | {p['picked']} | {f(s.get('misalignment_median_deg'))} | {f(s.get('misalignment_p90_deg'))}"
                   f" | {f(s.get('photometric_rmse'))} | {f(s['consistency_std'])} | {f(v.get('consistency_std'))}"
                   f" | {s['coverage_fraction']:.2f} |")
    return "\n".join(out)
