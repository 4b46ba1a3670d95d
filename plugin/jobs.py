"""Whole jobs behind the command line: offline simulation to a log file, the demo.

These glue the model core to files and to the test highway; the CLI only parses options
and calls them. The test highway's lane is read from its SUMO network with sumolib (in
:mod:`nlk.networks`), imported only when a job needs it.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from .profiles import atomic_write_text, load_profile
from .road import ReferenceLine
from .simulate import simulate, text_progress

MPH = 0.44704  # m/s per mph


def highway_road(lane_index: int = 0, net_file=None) -> ReferenceLine:
    """The test highway's lane ``lane_index`` as a reference line."""
    from nlk.networks import LANE_WIDTH_M, lane_centerline

    # two lanes in one direction: the other lane is room beyond this lane's inner edge
    left = LANE_WIDTH_M if lane_index == 0 else 0.0
    right = LANE_WIDTH_M if lane_index == 1 else 0.0
    return ReferenceLine(lane_centerline(lane_index, net_file), LANE_WIDTH_M, name=f"test highway lane {lane_index}",
                         left_clearance_m=left, right_clearance_m=right)


def highway_curves(lane_index: int = 0) -> list[dict]:
    """The design curves of the test highway along lane ``lane_index`` (start, end, sign)."""
    from nlk.networks import sections

    return [{"start_m": s.start_m, "end_m": s.start_m + s.length_m, "radius_m": s.radius_m,
             "sign": 1 if s.direction == "left" else -1}
            for s in sections(lane_index=lane_index) if s.kind == "curve"]


def log_meta(profile, speed_mph: float | None, source: str = "synthetic", notes: str = "") -> dict:
    """The sidecar metadata of a simulated log."""
    veh = profile.vehicle()
    return {"format": "nlk-log/1", "driver": f"nlk profile '{profile.name}' ({profile.label})",
            **({"speed_class_mph": float(speed_mph)} if speed_mph is not None else {}),
            "lane_width_m": 4.0,
            "vehicle": {"steering_ratio": veh.steering_ratio, "mass_kg": veh.mass_kg,
                        "yaw_inertia_kgm2": veh.yaw_inertia_kgm2, "cg_to_front_m": veh.cg_to_front_m,
                        "cg_to_rear_m": veh.cg_to_rear_m,
                        "cornering_stiffness_front_npr": veh.cornering_stiffness_front_npr,
                        "cornering_stiffness_rear_npr": veh.cornering_stiffness_rear_npr},
            "source": source, "notes": notes or "simulated offline by nlk (closed loop, 100 Hz)"}


def simulate_to_log(profile_spec, output, speed_mph: float = 75.0, seed: int = 0, lane_index: int = 0,
                    like=None, progress: bool = True) -> Path:
    """Drive one profile over the test highway (or LOG's road with ``like``) and write a log.

    Raises
    ------
    NLKError
        For a bad profile, a bad log given with ``like`` or an unsupported output suffix.
    """
    from nlk.calibration.logs import write_log
    from nlk.plugin.errors import NLKError

    profile = load_profile(profile_spec)
    out = Path(output)
    if not (out.name.endswith(".csv") or out.name.endswith(".csv.gz") or out.name.endswith(".parquet")):
        raise NLKError(f"{out}: output must end in .csv, .csv.gz or .parquet")
    if like is not None:
        from nlk.calibration.logs import read_log

        try:
            from nlk.calibration.simlike import simulate_like
        except ModuleNotFoundError:
            raise NLKError("--like needs nlk.calibration.simlike, which this installation lacks") from None
        rec = read_log(like)
        columns = simulate_like(profile, rec, seed=seed)
        meta = log_meta(profile, rec.meta.get("speed_class_mph"), notes=f"simulated like {Path(like).name}")
    else:
        _check_speed(speed_mph)
        road = highway_road(lane_index)
        cb = text_progress(f"simulate {profile.name}") if progress else None
        res = simulate(road, [profile], speed_mph * MPH, seed=seed, lane_index=lane_index, progress=cb)
        columns = res.logs[0]
        meta = log_meta(profile, speed_mph)
    write_log(out, columns, meta)
    return out


def _check_speed(speed_mph) -> None:
    from nlk.plugin.errors import NLKError

    if not (np.isfinite(speed_mph) and 1.0 <= speed_mph <= 200.0):
        raise NLKError(f"--speed-mph must be positive, got {speed_mph} (give 1 to 200 mph)")


def run_demo(out_dir, speed_mph: float = 75.0, seed: int = 0) -> dict:
    """The quick start: build the test highway, drive the three profiles, write outputs.

    Writes into ``out_dir``: ``network/`` (the test highway rebuilt with netconvert),
    ``<profile>.csv`` logs (nlk-log/1, 100 Hz), ``summary.csv`` (per profile and curve)
    and ``demo.png`` (paths, offsets, one curve close up).
    """
    from nlk.calibration.logs import write_log
    from nlk.calibration.metrics import summarize
    from nlk.networks import build_test_highway

    _check_speed(speed_mph)
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    paths = build_test_highway(folder / "network")
    road = highway_road(0, paths["net"])
    curves = highway_curves(0)
    profiles = [load_profile(n) for n in ("balanced", "cautious", "aggressive")]
    res = simulate(road, profiles, speed_mph * MPH, seed=seed, keys=[p.name for p in profiles],
                   progress=text_progress("demo: driving the test highway"))
    rows, lines = [], []
    summaries = {}
    for prof, log in zip(profiles, res.logs):
        write_log(folder / f"{prof.name}.csv", log, log_meta(prof, speed_mph))
        summ = summarize(log, road, curves)
        summaries[prof.name] = summ
        for c in summ["curves"]:
            rows.append({"profile": prof.name, "curve": c["index"], "direction": "left" if c["sign"] > 0 else "right",
                         "radius_m": c["radius_m"], "mean_inside_offset_m": c["mean_inside_offset_m"],
                         "apex_approach_m": c["apex_approach_m"], "swing_out_m": c["swing_out_m"],
                         "steering_mean_deg": c["steering_mean_deg"], "steering_std_deg": c["steering_std_deg"]})
        cm = summ["curves"]
        lines.append(f"{prof.name:10s} inside offset {np.mean([c['mean_inside_offset_m'] for c in cm]):+.2f} m  "
                     f"apex approach {np.mean([c['apex_approach_m'] for c in cm]):.2f} m  "
                     f"swing-out {np.mean([c['swing_out_m'] for c in cm]):+.2f} m  "
                     f"SDLP straights {summ['sdlp_straights_m']:.3f} m  "
                     f"steering std {np.mean([c['steering_std_deg'] for c in cm]):.2f} deg")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.4f}" if isinstance(v, float) else v) for k, v in r.items()})
    atomic_write_text(folder / "summary.csv", buf.getvalue())
    _demo_figure(folder / "demo.png", road, profiles, res.logs, curves)
    return {"folder": folder, "summary_lines": lines, "summaries": summaries}


def _demo_figure(path: Path, road, profiles, logs, curves) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colors = {"balanced": "tab:blue", "cautious": "tab:green", "aggressive": "tab:red"}
    fig, axes = plt.subplots(3, 1, figsize=(11, 12))
    g = road.grid
    ax = axes[0]
    ax.plot(g["x"], g["y"], color="0.6", lw=1, label="lane centre")
    for p, log in zip(profiles, logs):
        ax.plot(log["x_m"], log["y_m"], lw=0.8, color=colors.get(p.name), label=p.name)
    ax.set_aspect("equal")
    ax.set_title("Test highway: paths of the three profiles")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best")
    ax = axes[1]
    for p, log in zip(profiles, logs):
        ax.plot(log["s_m"], log["lateral_offset_m"], lw=0.7, color=colors.get(p.name), label=p.name)
    for c in curves:
        ax.axvspan(c["start_m"], c["end_m"], color="0.9")
    ax.set_xlabel("distance along the road (m)")
    ax.set_ylabel("lateral offset (m, left +)")
    ax.set_title("Lateral offset along the road (curves shaded)")
    ax.legend(loc="best")
    ax = axes[2]
    c = curves[1]
    a, b = c["start_m"] - 150, c["end_m"] + 150
    for p, log in zip(profiles, logs):
        m = (log["s_m"] > a) & (log["s_m"] < b)
        ax.plot(log["s_m"][m], c["sign"] * log["lateral_offset_m"][m], color=colors.get(p.name), label=p.name)
    ax.axhline(2.0, color="k", lw=1)
    ax.axhline(-2.0, color="k", lw=1)
    ax.axhline(0.0, color="0.6", lw=0.8, ls="--")
    ax.plot([0.5 * (c["start_m"] + c["end_m"])], [2.0], "k*", ms=12, label="apex")
    ax.axvspan(c["start_m"], c["end_m"], color="0.93")
    ax.set_xlabel("distance along the road (m)")
    ax.set_ylabel("offset toward the inside (m)")
    ax.set_title(f"Curve close up (R = {c.get('radius_m', 0):.0f} m): inside up, lane edges black")
    ax.legend(loc="best")
    fig.tight_layout()
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)
