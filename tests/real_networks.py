"""Drives of real SUMO networks for the corpus tests: the OSM-imported scenarios the eclipse-sumo
wheel ships under ``sumo/tools/game/``, and a two-way rural road with coarse polylines built by
netconvert; each run with NLK egos or with SUMO alone (same scenario, seed and demand)."""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from nlk.plugin.logs.geometry import build_geometry
from nlk.plugin.metrics import SDLP_WINDOW_S, sdlp_windows
from nlk.plugin.metrics.departures import episodes, lane_events
from nlk.plugin.sumo.summary import handed_back_by_reason

#: Issue 16's "kinks excite nothing": SDLP on straights and curves of at least this radius (m)...
GENTLE_RADIUS_M = 500.0
#: ... at most this many times the profile's SDLP on the test highway at the same speed ...
GENTLE_SDLP_RATIO = 1.3
#: ... compared in speed bins this wide (m/s) from MIN_SPEED_MPS that hold at least MIN_WINDOWS
#: windows (metrics.SDLP_WINDOW_S) ...
SPEED_BIN_MPS = 4.0
MIN_SPEED_MPS = 12.0
MIN_WINDOWS = 10
#: ... on steady road: the curvature changes by at most this much within a window (1/m), so
#: a window is on a straight or inside one curve, not across a curve's entry, where the cut
#: moves the offset on purpose (the test highway's 400 m straights hold about one window).
STEADY_CURVATURE_RANGE = 1.0 / 1000.0

@dataclass
class Drive:
    """One run of a scenario: its egos' logs (by file), the controller's events and counters
    (None with SUMO alone), collisions, teleports and emergency brakings (SUMO's warnings),
    the simulated time (s)."""

    logs: dict = field(default_factory=dict)
    events: list = field(default_factory=list)
    counters: dict | None = None
    egos: int = 0
    collisions: int = 0
    teleports: int = 0
    emergency: int = 0
    simulated_s: float = 0.0
    controller: object = None


def drive(cfg: Path, out: Path, duration_s: float, profile: str | None = "balanced", ego_share: float = 0.3,
          seed: int = 0) -> Drive:
    """Run ``cfg`` for ``duration_s`` (or to its end) with a share of NLK egos of ``profile``
    (None: SUMO alone), logging into ``out``."""
    import libsumo as api

    from nlk.plugin.sumo import LogRecorder, NLKController

    out.mkdir(parents=True, exist_ok=True)
    warn = out / "sumo-warnings.log"
    api.start(["sumo", "-c", str(cfg), "--no-step-log", "--seed", str(seed), "--collision.action", "warn",
               "--error-log", str(warn)])
    res = Drive()
    ctrl = None
    if profile is not None:
        rec = LogRecorder(out / "logs")
        ctrl = NLKController(api, profiles=(profile,), ego_share=ego_share, seed=seed, recorder=rec)
        lid = api.addStepListener(ctrl)
    try:
        t_end = api.simulation.getTime() + float(duration_s)
        while api.simulation.getMinExpectedNumber() > 0 and api.simulation.getTime() < t_end - 1e-9:
            api.simulationStep()
            res.collisions += api.simulation.getCollidingVehiclesNumber()
            res.teleports += api.simulation.getStartingTeleportNumber()
        res.simulated_s = float(api.simulation.getTime())
    finally:
        if ctrl is not None:
            ctrl.close()
            api.removeStepListener(lid)
        api.close()
    text = warn.read_text(errors="replace") if warn.exists() else ""
    res.emergency = len(re.findall(r"emergency braking", text))
    if ctrl is not None:
        res.logs = {p: pd.read_csv(p) for files in rec.files.values() for p in files}
        res.events = list(ctrl.events)
        res.counters = dict(ctrl.counters)
        res.egos = len(rec.files)
        res.controller = ctrl
    return res


def handbacks(res: Drive) -> dict:
    """Hand-backs by reason name (each vehicle once per reason)."""
    return {k: len(v) for k, v in handed_back_by_reason(res.events).items()}


def lane_stats(df: pd.DataFrame) -> dict:
    """Departures (the definition of :mod:`nlk.plugin.metrics.departures`, with the room the
    recorder logs: an opposing lane is none), lane changes, start deviation, SDLP, km of one log."""
    t = df.time_s.values
    rate = 1.0 / np.median(np.diff(t))
    d = df.lateral_offset_m.values
    ev = lane_events(d, df.lane_width_m.values, lane_index=df.lane_index.values, rate_hz=rate,
                     lane_change=df["lane_change"].values, left_room_m=df.left_room_m.values,
                     right_room_m=df.right_room_m.values)
    first = (t - t[0] <= 3.0) & ~ev.changing
    sw = df.steering_wheel_deg.values
    # the steering of the first 3 s against the take-over's (the profile's steady state there)
    start = float(np.max(np.abs(sw[first] - sw[0]))) if first.any() else 0.0
    steady = ~ev.changing & (t - t[0] > 3.0)
    xy = df[["x_m", "y_m"]].values
    km = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) / 1000.0
    return {"departures": episodes(ev.departure), "lane_changes": len(ev.change_rows), "start_dev_deg": start,
            "start_dev_all_deg": float(np.max(np.abs(sw[t - t[0] <= 3.0] - sw[0]))),
            "sdlp_m": float(np.std(d[steady], ddof=1)) if steady.sum() > 10 else float("nan"),
            "min_left_gap_m": float(np.min(df.lane_width_m.values / 2 - (d + 0.9))), "km": km,
            "dep_where": [(round(float(df.x_m.values[i])), round(float(df.y_m.values[i])))
                          for i in np.flatnonzero(ev.departure & ~np.concatenate([[False], ev.departure[:-1]]))]}


def table(res: Drive) -> pd.DataFrame:
    return pd.DataFrame([dict(lane_stats(df), log=p.name) for p, df in res.logs.items() if len(df) > 10])


def _gentle_keep(geo) -> np.ndarray:
    """Samples of a log's geometry on gentle road: inside a lane-change-free segment, more than
    3 s after the log's start (the take-over), where the road's radius is at least GENTLE_RADIUS_M."""
    t = geo.cols["time_s"]
    return (geo.segment >= 0) & (t - t[0] > 3.0) & (np.abs(geo.kappa) <= 1.0 / GENTLE_RADIUS_M)


def gentle_windows(res: Drive) -> tuple[np.ndarray, np.ndarray]:
    """Mean speed (m/s) and offset variance (m^2) of every SDLP window (metrics.sdlp_windows) of
    the egos' logs on gentle road; the offset is the one of the log's own road geometry."""
    speeds, var = [], []
    for p, df in res.logs.items():
        if len(df) < 2 or df.time_s.iloc[-1] - df.time_s.iloc[0] < SDLP_WINDOW_S + 3.0:
            continue    # no whole window after the take-over
        geo = build_geometry(p, full=False)
        sp, v = _steady_windows(geo)
        speeds += list(sp)
        var += list(v)
    return np.asarray(speeds), np.asarray(var)


def _steady_windows(geo) -> tuple[np.ndarray, np.ndarray]:
    """Mean speed and offset variance of the SDLP windows of ``geo`` on gentle,
    steady road (STEADY_CURVATURE_RANGE)."""
    first, v = sdlp_windows(geo.d, _gentle_keep(geo), geo.rate_hz, SDLP_WINDOW_S)
    n = int(round(SDLP_WINDOW_S * geo.rate_hz))
    if not first.size:
        return np.zeros(0), np.zeros(0)
    rows = first[:, None] + np.arange(n)[None, :]
    k = geo.kappa[rows]
    steady = (k.max(axis=1) - k.min(axis=1)) <= STEADY_CURVATURE_RANGE
    return geo.cols["speed_mps"][rows].mean(axis=1)[steady], v[steady]


def highway_sdlp(profile: str, speed_mps: float, seed: int = 0) -> float:
    """SDLP (m) of ``profile`` on the test highway at ``speed_mps``, over the same windows on
    the same kind of road (its straights and the steady parts of its 620-890 m curves)."""
    from nlk.networks import highway_road
    from nlk.plugin.simulate import simulate

    log = simulate(highway_road(0), [profile], float(speed_mps), seed=seed, record_every=10).logs[0]
    _, v = _steady_windows(build_geometry(log, full=False))
    return float(np.sqrt(np.mean(v)))


def gentle_sdlp_rows(res: Drive, profile: str, cache: dict | None = None) -> list[dict]:
    """Per speed bin with at least MIN_WINDOWS windows: the bin (m/s), windows, the egos' SDLP on
    gentle road, the profile's on the test highway at the bin's mean speed, and their ratio."""
    cache = {} if cache is None else cache
    speeds, var = gentle_windows(res)
    rows = []
    for b in np.unique(np.floor(speeds / SPEED_BIN_MPS)):
        m = (np.floor(speeds / SPEED_BIN_MPS) == b) & (speeds >= MIN_SPEED_MPS)
        if m.sum() < MIN_WINDOWS:
            continue
        v = round(float(np.mean(speeds[m])), 1)
        key = (profile, v)
        if key not in cache:
            cache[key] = highway_sdlp(profile, v)
        real = float(np.sqrt(np.mean(var[m])))
        rows.append({"bin_mps": (b * SPEED_BIN_MPS, (b + 1) * SPEED_BIN_MPS), "windows": int(m.sum()),
                     "speed_mps": v, "sdlp_m": real, "highway_sdlp_m": cache[key], "ratio": real / cache[key]})
    return rows
