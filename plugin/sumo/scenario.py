"""The ``nlk run`` scenario: SUMO egos steered by NLK, logs, summary table and figures."""

from __future__ import annotations

import csv
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

from ..errors import NLKError
from .controller import NLKController
from .recorder import LogRecorder

MPH = 0.44704
BUILTIN = ("balanced", "cautious", "aggressive")


def _routes_xml(profiles, speed_mps, traffic_per_hour, route="highway") -> str:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>",
             f'    <vType id="nlk_ego" vClass="passenger" maxSpeed="{speed_mps:.4f}" '
             f'desiredMaxSpeed="{speed_mps:.4f}" speedFactor="1" speedDev="0" sigma="0"/>',
             '    <vType id="nlk_traffic" vClass="passenger" speedFactor="normc(1.0,0.1,0.8,1.2)" '
             'lcSigma="0.1"/>']
    if traffic_per_hour > 0:
        lines.append(f'    <flow id="traffic" type="nlk_traffic" route="{route}" begin="0" end="3600" '
                     f'vehsPerHour="{traffic_per_hour:g}" departLane="random" departSpeed="max"/>')
    for i, p in enumerate(profiles):
        name = Path(p).stem if p not in BUILTIN else p
        lines.append(f'    <vehicle id="ego_{name}" type="nlk_ego" route="{route}" depart="{5.0 + 4.0 * i:g}" '
                     f'departLane="0" departSpeed="max">')
        lines.append(f'        <param key="nlk.profile" value="{p}"/>')
        lines.append("    </vehicle>")
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def _sumo_binary(gui: bool) -> str:
    try:
        import sumo
        exe = os.path.join(sumo.SUMO_HOME, "bin", "sumo-gui" if gui else "sumo")
        if os.path.isfile(exe):
            return exe
    except ImportError:
        pass
    return "sumo-gui" if gui else "sumo"


def run(config=None, profiles=None, speed_mph: float = 75.0, seed: int = 0, duration_s=None,
        step_length_s=None, traci_mode: bool = False, gui: bool = False, egos=(), ego_share: float = 0.0,
        out_dir=None, traffic_per_hour: float = 300.0, progress=True, figures: bool = True,
        stream=None) -> dict:
    """Run a scenario with NLK egos; returns a dict of output paths and the summary rows."""
    from ...networks import lane_centerline, sections, test_highway_files
    from ..road import ReferenceLine
    from . import summary as summ

    stream = sys.stderr if stream is None else stream
    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="nlk-run-"))
    out.mkdir(parents=True, exist_ok=True)
    default = config is None
    profiles = list(profiles or (BUILTIN if default else ()))
    for p in profiles:
        if p not in BUILTIN and not Path(p).is_file():
            raise NLKError(f"profile {p!r}: not a built-in name ({', '.join(BUILTIN)}) nor a profile JSON file")
    speed = float(speed_mph) * MPH
    args = []
    if default:
        f = test_highway_files()
        rou = out / "nlk_run.rou.xml"
        rou.write_text(_routes_xml(profiles, speed, traffic_per_hour), encoding="utf-8")
        args = ["-c", str(f["config"]), "--route-files", f"{f['routes']},{rou}"]
        end_guess = 14000.0 / speed + 5.0 + 4.0 * len(profiles) + 20.0
    else:
        if not Path(config).is_file():
            raise NLKError(f"{config}: no such SUMO configuration file")
        args = ["-c", str(config)]
        end_guess = None
    if step_length_s is not None:
        if not 0.01 - 1e-12 <= float(step_length_s) <= 1.0 + 1e-12:
            raise NLKError(f"--step-length {step_length_s}: give 0.01 to 1 s")
        args += ["--step-length", f"{float(step_length_s):g}"]
    args += ["--no-step-log", "--seed", str(int(seed)), "--collision.action", "warn"]
    if traci_mode or gui:
        import traci as api
        api.start([_sumo_binary(gui)] + args + (["--start", "--quit-on-end"] if gui else []))
    else:
        import libsumo as api
        api.start(["sumo"] + args)
    handler = logging.StreamHandler(stream)
    handler.setFormatter(logging.Formatter("%(message)s"))
    lg = logging.getLogger("nlk.sumo")
    lg.addHandler(handler)
    lg.setLevel(logging.WARNING)
    rec = LogRecorder(out, meta={"speed_class_mph": float(speed_mph)} if default else None)
    ego_list = list(egos or ())
    ctrl = NLKController(api, egos=ego_list or None, profiles=profiles or ("balanced",), ego_share=ego_share,
                         seed=seed, recorder=rec)
    lid = api.addStepListener(ctrl)
    t_end = float(duration_s) if duration_s is not None else end_guess
    t0 = time.perf_counter()
    last = -1.0
    try:
        while api.simulation.getMinExpectedNumber() > 0:
            t = api.simulation.getTime()
            if t_end is not None and t >= t_end:
                break
            if default and duration_s is None and t > 30 and not ctrl.egos and not ctrl._handed and \
                    all(e.kind == "arrived" for e in ctrl.events if e.kind in ("arrived",)) and \
                    sum(1 for e in ctrl.events if e.kind == "arrived") >= len(profiles):
                break
            api.simulationStep()
            if progress and t - last >= 1.0:
                last = t
                el = time.perf_counter() - t0
                if t_end:
                    frac = min(t / t_end, 1.0)
                    eta = el / frac * (1 - frac) if frac > 0 else float("nan")
                    stream.write(f"\rnlk run [{'#' * int(frac * 30):<30}] sim {t:7.1f}/{t_end:.0f} s  "
                                 f"egos {len(ctrl.egos)}  ETA {eta:5.1f} s")
                else:
                    stream.write(f"\rnlk run sim {t:7.1f} s  egos {len(ctrl.egos)}  wall {el:5.1f} s")
                stream.flush()
        if progress:
            stream.write("\n")
        ctrl.close()
        collisions = api.simulation.getCollidingVehiclesIDList() if hasattr(api.simulation, "getCollidingVehiclesIDList") else ()
    finally:
        try:
            api.removeStepListener(lid)
        except Exception:
            pass
        api.close()
        lg.removeHandler(handler)
    wall = time.perf_counter() - t0
    # ---- summary and figures
    import pandas as pd
    frames = {}
    prof_of = {}
    for vid, files in rec.files.items():
        frames[vid] = pd.read_csv(files[0])
    for e in ctrl.events:
        pass
    curves, ref = (sections(lane_index=0), ReferenceLine(lane_centerline(0))) if default else (None, None)
    for vid in frames:
        prof_of[vid] = vid[4:] if vid.startswith("ego_") else ""
    rows = summ.summarize(frames, prof_of, curves, ref)
    table = out / "summary.csv"
    with open(table, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=summ.SUMMARY_COLUMNS)
        w.writeheader()
        w.writerows(rows)
    figs = summ.figures(frames, out, curves, ref) if figures and frames else []
    return {"out": out, "logs": rec.files, "summary": table, "rows": rows, "figures": figs,
            "events": ctrl.events, "wall_s": wall, "controller": ctrl}


def print_summary(rows, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    cols = ("ego", "curve", "mean_inside_offset_m", "apex_approach_m", "sdlp_m", "steering_mean_deg",
            "steering_std_deg", "reversals_3deg_per_min", "reversals_0p1deg_per_min", "peak_lateral_accel_mps2",
            "min_tlc_s", "lane_departures")
    short = ("ego", "curve", "inside_m", "apex_m", "sdlp_m", "sw_mean", "sw_std", "rev3/min", "rev0.1/min",
             "ay_max", "tlc_min", "depart")
    stream.write(" ".join(f"{h:>11}" for h in short) + "\n")
    for r in rows:
        vals = []
        for c in cols:
            v = r[c]
            vals.append(f"{v:>11.3f}" if isinstance(v, float) else f"{str(v):>11}")
        stream.write(" ".join(vals) + "\n")
