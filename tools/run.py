"""The ``nlk run`` job: a SUMO scenario with NLK-steered egos, their logs, a summary table and figures.

:func:`run` starts SUMO (:mod:`.sumo_launch`: libsumo, or TraCI for ``--traci`` and
``--gui``, with the user's SUMO options given after ``--``) on a scenario (by default the
test highway with one ego per built-in profile and light traffic), steps it with an
:class:`~nlk.plugin.sumo.controller.NLKController` whose
:class:`~nlk.plugin.sumo.recorder.LogRecorder` streams one log per ego into the output
folder, then writes ``summary.csv`` (:mod:`nlk.plugin.sumo.summary`) and the figures
(:mod:`.figures`, coloured by profile with :mod:`.colors`). Under ``--gui`` a
:class:`.gui.GuiView` colours, follows and photographs the egos. SUMO's own messages go to
``sumo-warnings.log``; the progress is :class:`.progress.Progress` (simulated time and ETA).

The run ends at the scenario's end (``<end>`` of its configuration, or ``--end``, given to
``nlk run`` or to SUMO after ``--``), after ``--duration`` simulated seconds from its begin,
whichever comes first, or when no vehicle is left; the default scenario also ends once every
ego has arrived. The progress bar's total is that end.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from nlk.networks import LANE_WIDTH_M, NUM_LANES, lane_centerline, sections, test_highway_files
from nlk.plugin.constants import MPS_PER_MPH
from nlk.plugin.errors import NLKError
from nlk.plugin.files import atomic_write
from nlk.plugin.profiles import BUILTIN
from nlk.plugin.road import ReferenceLine
from nlk.plugin.sumo import summary as summ
from nlk.plugin.sumo.controller import NLKController
from nlk.plugin.sumo.recorder import LogRecorder, log_key

from .colors import ProfileColors
from .figures import run_figures
from .gui import GuiOptions, GuiView
from .progress import Progress
from .sumo_install import sumo_binary
from .sumo_launch import Launch

__all__ = ["run", "print_summary", "handback_line", "sumo_binary"]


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


def lock_folder(out: Path) -> Path:
    """Take ``out/.nlk-run.lock`` (refusing a folder another live run is writing)."""
    lock = out / ".nlk-run.lock"
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            try:
                pid = int(lock.read_text().split()[0])
                os.kill(pid, 0)
            except (ValueError, IndexError, ProcessLookupError, FileNotFoundError):
                lock.unlink(missing_ok=True)  # left by a run that died: take it over
                continue
            except PermissionError:
                pass
            raise NLKError(f"{out}: another nlk run (pid {pid}) is writing into this folder; "
                           "choose another --out") from None
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return lock
    raise NLKError(f"{out}: cannot lock the output folder ({lock}); remove the file if no run uses it")


def run(config=None, profiles=None, speed_mph: float = 75.0, seed: int = 0, duration_s=None,
        step_length_s=None, traci_mode: bool = False, gui=False, egos=(), ego_share: float = 0.0,
        out_dir=None, traffic_per_hour: float = 300.0, progress=True, figures: bool = True,
        stream=None, sumo_args=(), end_s=None) -> dict:
    """Run a scenario with NLK egos; returns a dict of output paths, the summary rows and the run's facts.

    ``gui`` is False, True or a :class:`.gui.GuiOptions` (True: its defaults); ``sumo_args``
    are SUMO options passed unchanged (:mod:`.sumo_launch`); ``end_s`` is SUMO's ``--end``
    (s of simulated time, as ``--end`` after ``--``). The output folder is locked for
    the run: a second run into the same folder is refused with one line before it writes
    anything.
    """
    gui_options = GuiOptions() if gui is True else (gui or None)
    out = Path(out_dir) if out_dir else Path(tempfile.mkdtemp(prefix="nlk-run-"))
    out.mkdir(parents=True, exist_ok=True)
    lock = lock_folder(out)
    try:
        return _run(out, config, profiles, speed_mph, seed, duration_s, step_length_s, traci_mode, gui_options,
                    egos, ego_share, traffic_per_hour, progress, figures, stream, tuple(sumo_args), end_s)
    finally:
        lock.unlink(missing_ok=True)


def _highway_room(li):
    """Room beside lanes ``li`` of the test highway: (left, right) in m."""
    li = np.asarray(li)
    return (np.where(li + 1 < NUM_LANES, LANE_WIDTH_M, 0.0), np.where(li > 0, LANE_WIDTH_M, 0.0))


def _profile_name(ctrl, vid: str) -> str:
    """Name of the profile ego ``vid`` is (or was last) steered with."""
    ids = ctrl.ids
    if vid in ids:
        return ctrl.fleet.profiles[ids.index(vid)].name
    handed = ctrl.handed.get(vid)
    return handed.profile.name if handed is not None else ""


def _run(out, config, profiles, speed_mph, seed, duration_s, step_length_s, traci_mode, gui, egos,
         ego_share, traffic_per_hour, progress, figures, stream, sumo_args, end_s) -> dict:
    stream = sys.stderr if stream is None else stream
    default = config is None
    profiles = list(profiles or (BUILTIN if default else ()))
    for p in profiles:
        if p not in BUILTIN and not Path(p).is_file():
            raise NLKError(f"profile {p!r}: not a built-in name ({', '.join(BUILTIN)}) nor a profile JSON file")
    if not (math.isfinite(float(speed_mph)) and 10.0 <= float(speed_mph) <= 120.0):
        raise NLKError(f"--speed-mph {speed_mph}: give a speed from 10 to 120 mph")
    if duration_s is not None and not (math.isfinite(float(duration_s)) and float(duration_s) > 0):
        raise NLKError(f"--duration {duration_s}: give a positive number of seconds")
    if end_s is not None and not (math.isfinite(float(end_s)) and float(end_s) >= 0):
        raise NLKError(f"--end {end_s}: give the simulated time in s (>= 0) at which the run ends")
    if step_length_s is not None and not 0.01 - 1e-12 <= float(step_length_s) <= 1.0 + 1e-12:
        raise NLKError(f"--step-length {step_length_s}: give 0.01 to 1 s")
    speed = float(speed_mph) * MPS_PER_MPH
    what = config or "test highway"
    if default:
        f = test_highway_files()
        rou = out / "nlk_run.rou.xml"
        rou.write_text(_routes_xml(profiles, speed, traffic_per_hour), encoding="utf-8")
        cfg = Path(f["config"])
        scenario_args = ["-c", str(cfg), "--route-files", f"{f['routes']},{rou}"]
        end_guess = 14000.0 / speed + 5.0 + 4.0 * len(profiles) + 20.0
    else:
        cfg = Path(config)
        if not cfg.is_file():
            raise NLKError(f"{config}: no such SUMO configuration file")
        scenario_args = ["-c", str(cfg)]
        end_guess = None
    warn_log = out / "sumo-warnings.log"
    launch = Launch(scenario_args, cfg, sumo_args, seed, step_length_s, warn_log, end_s)
    mode = "gui" if gui is not None else "traci" if traci_mode else "libsumo"
    captured = out / ".sumo-start.txt"
    try:
        api = launch.start(mode, captured, what)
    finally:
        captured.unlink(missing_ok=True)
    try:
        dt = float(api.simulation.getDeltaT())
        if not 0.01 - 1e-12 <= dt <= 1.0 + 1e-12:
            raise NLKError(f"{what}: SUMO's step length is {dt:g} s; NLK steers steps of 0.01 to 1 s "
                           "(give --step-length)")
        t_begin = float(api.simulation.getTime())
        sumo_end = float(api.simulation.getEndTime())
        lateral_resolution = float(api.simulation.getOption("lateral-resolution"))
    except BaseException:
        api.close()
        raise
    if launch.added_lateral_resolution_m is not None:
        stream.write(f"nlk run: {what} sets no lateral-resolution: running SUMO's sub-lane model with "
                     f"--lateral-resolution {launch.added_lateral_resolution_m:g} (other traffic sees the egos' "
                     "lateral positions only with it; give -- --lateral-resolution M for another)\n")
    stops = [sumo_end] if sumo_end >= 0 else []
    if duration_s is not None:
        stops.append(t_begin + float(duration_s))
    t_end = min(stops) if stops else end_guess
    handler = logging.StreamHandler(stream)
    handler.setFormatter(logging.Formatter("%(message)s"))
    lg = logging.getLogger("nlk.sumo")
    lg.addHandler(handler)
    lg.setLevel(logging.WARNING)
    rec = LogRecorder(out, meta={"speed_class_mph": float(speed_mph)} if default else None)
    ego_list = list(egos or ())
    colors = ProfileColors()
    try:
        ctrl = NLKController(api, egos=ego_list or None, profiles=profiles or ("balanced",), ego_share=ego_share,
                             seed=seed, recorder=rec)
    except BaseException:
        api.close()
        lg.removeHandler(handler)
        raise
    lid = api.addStepListener(ctrl)
    view = None
    if gui is not None:
        view = GuiView(api, ctrl, colors, out, track=gui.track, view_m=gui.view_m, path=gui.path,
                       screenshots=gui.screenshots, warn=lambda line: stream.write(line + "\n"))
    t0 = time.perf_counter()
    bar = Progress("nlk run", None if t_end is None else t_end - t_begin, "s simulated", stream) if progress else None
    collisions = 0
    profile_of: dict = {}
    seen = 0
    failed = True
    try:
        while api.simulation.getMinExpectedNumber() > 0:
            t = api.simulation.getTime()
            if t_end is not None and t >= t_end - 1e-9:
                break
            # the default scenario ends when every ego has arrived (the traffic flow runs on)
            if default and duration_s is None and t > 30 and not ctrl.egos and not ctrl.handed and \
                    sum(1 for e in ctrl.events if e.kind == "arrived") >= len(profiles):
                break
            api.simulationStep()
            collisions += api.simulation.getCollidingVehiclesNumber()
            events = ctrl.events
            if len(events) > seen:
                for e in events[seen:]:
                    if e.kind in ("attach", "retake"):
                        name = profile_of[e.vehicle] = _profile_name(ctrl, e.vehicle)
                        if view is not None:
                            view.attached(e.vehicle, name)
                    elif view is not None and e.kind in ("handback", "arrived"):
                        view.released(e.vehicle, arrived=e.kind == "arrived")
                seen = len(events)
            if view is not None:
                view.update(api.simulation.getTime())
            if bar is not None:
                bar.update(t - t_begin, egos=len(ctrl.ids))
        t_last = api.simulation.getTime()
        if bar is not None:
            bar.update(t_last - t_begin, egos=len(ctrl.ids))
        failed = False
    finally:
        if bar is not None:
            bar.close(failed=failed)
        # also on Ctrl-C or an error: flush and close every log (no LOG.csv.lock left behind)
        try:
            ctrl.close()
        except Exception:
            pass
        try:
            api.removeStepListener(lid)
        except Exception:
            pass
        api.close()
        lg.removeHandler(handler)
    if view is not None:
        view.close(t_last)
    wall = time.perf_counter() - t0
    # ---- summary and figures
    frames, owner = log_frames(rec.files)
    if default:
        ref = ReferenceLine(lane_centerline(0))
        curves = [sec.curve() for sec in sections(lane_index=0) if sec.kind == "curve"]    # numbered by section
    else:
        curves, ref = None, None
    prof_of = {key: profile_of.get(owner[key], "") for key in frames}
    room = _highway_room if default else None
    rows = summ.summarize(frames, prof_of, curves, ref, room, ended_by=summ.stretch_ends(ctrl.events))
    table = out / "summary.csv"
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=summ.SUMMARY_COLUMNS)
    w.writeheader()
    w.writerows(rows)
    atomic_write(table, buf.getvalue())      # an interrupt leaves the old table or the new one
    figs = run_figures(frames, out, curves, ref, profiles=prof_of, colors=colors, rows=rows, room=room,
                       owner=owner) \
        if figures and frames else []
    return {"out": out, "logs": rec.files, "summary": table, "rows": rows, "figures": figs,
            "events": ctrl.events, "wall_s": wall, "controller": ctrl, "collisions": collisions,
            "sumo_warnings": launch.warn_log, "begin_s": t_begin, "end_s": t_last, "planned_end_s": t_end,
            "lateral_resolution_m": lateral_resolution, "sumo_args": launch.args,
            "screenshots": view.written if view is not None else []}


def log_frames(files: dict) -> tuple[dict, dict]:
    """The logs of a run as DataFrames, keyed by log name, and the vehicle of each key.

    ``files`` maps each vehicle id to its log files in order (:attr:`LogRecorder.files`). A
    vehicle's first log is keyed by its id, its k-th (``ID.k.csv``: taken back after a
    hand-back) by ``ID.k``, so ``summary.csv`` has rows for every stretch NLK steered. A later
    log without rows (taken back in the step it left) is skipped.
    """
    import pandas as pd

    frames, owner = {}, {}
    for vid, paths in files.items():
        for k, path in enumerate(paths, 1):
            df = pd.read_csv(path)
            if k > 1 and df.empty:
                continue
            key = log_key(vid, k)
            frames[key], owner[key] = df, vid
    return frames, owner


def handback_line(events, n_egos: int) -> str:
    """One line of the run's hand-backs: how many of the ``n_egos`` egos were handed back to
    SUMO at least once, and each reason's count (each vehicle once per reason)."""
    seen = summ.handed_back_by_reason(events)
    egos = set().union(*seen.values()) if seen else set()
    why = ", ".join(f"{name} {len(v)}" for name, v in sorted(seen.items(), key=lambda kv: -len(kv[1])))
    return f"{len(egos)} of {n_egos} ego(s) handed back to SUMO" + (f" ({why})" if why else "")


def print_summary(rows, stream=None) -> None:
    stream = sys.stdout if stream is None else stream
    cols = ("ego", "curve", "mean_inside_offset_m", "apex_approach_m", "sdlp_m", "steering_mean_deg",
            "steering_std_deg", "reversals_3deg_per_min", "reversals_0p1deg_per_min", "peak_lateral_accel_mps2",
            "min_tlc_s", "lane_departures", "lane_line_crossings")
    short = ("ego", "curve", "inside_m", "apex_m", "sdlp_m", "sw_mean", "sw_std", "rev3/min", "rev0.1/min",
             "ay_max", "tlc_min", "depart", "cross")
    stream.write(" ".join(f"{h:>11}" for h in short) + "\n")
    for r in rows:
        vals = []
        for c in cols:
            v = r[c]
            vals.append(f"{v:>11.3f}" if isinstance(v, float) else f"{str(v):>11}")
        stream.write(" ".join(vals) + "\n")
