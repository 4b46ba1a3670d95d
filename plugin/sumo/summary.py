"""Per-ego, per-curve summary of SUMO run logs (``summary.csv`` of ``nlk run``).

The metrics are those of :mod:`nlk.plugin.metrics`: inside offset and apex approach per
curve, SDLP and time to line crossing (:mod:`nlk.plugin.metrics.lateral`), steering
reversal rates (SAE J2944), lane departures, lane-line crossings and lane changes
(:mod:`nlk.plugin.metrics.departures`: a lane change is not a departure). Curves are :class:`~nlk.plugin.curves.Curve` objects along the
logs' ``s_m``.
"""

from __future__ import annotations

import numpy as np

from ..metrics.departures import episodes, lane_events
from ..metrics.lane import curve_metrics
from ..metrics.lateral import BODY_WIDTH_M, lateral_speed_mps, sdlp, time_to_line_crossing_s
from ..metrics.reversals import LARGE, SMALL, reversal_rate
from .recorder import log_key

SUMMARY_COLUMNS = ("ego", "profile", "curve", "direction", "radius_m", "mean_inside_offset_m", "apex_approach_m",
                   "sdlp_m", "steering_mean_deg", "steering_std_deg", "reversals_3deg_per_min",
                   "reversals_0p1deg_per_min", "peak_lateral_accel_mps2", "min_tlc_s", "lane_departures",
                   "lane_line_crossings", "lane_changes", "ended_by")

#: Fewest samples of a curve for a row of its own.
MIN_CURVE_SAMPLES = 100


def _row(df, tlc, mask, ev, veh_w=BODY_WIDTH_M):
    """The whole-drive or per-curve statistics of the rows ``mask`` of one log (``tlc``: the
    log's time to line crossing per sample, s, NaN in lane changes; ``ev``: its
    :class:`LaneEvents`). SDLP and the minimum TLC are taken outside lane changes (a driver
    crossing the line on purpose is no lane-keeping error), as ``nlk study`` takes them."""
    d = df["lateral_offset_m"].values[mask & ~ev.changing]
    sw = df["steering_wheel_deg"].values[mask]
    v = df["speed_mps"].values[mask]
    r = df["yaw_rate_radps"].values[mask]
    fs = 1.0 / np.median(np.diff(df["time_s"].values)) if len(df) > 1 else 100.0
    t = tlc[mask]
    out = {
        "sdlp_m": sdlp(d),
        "reversals_3deg_per_min": reversal_rate(sw, fs, *LARGE),
        "reversals_0p1deg_per_min": reversal_rate(sw, fs, *SMALL),
        "peak_lateral_accel_mps2": float(np.max(np.abs(v * r))) if v.size else float("nan"),
        "min_tlc_s": float(np.nanmin(t)) if np.isfinite(t).any() else float("nan"),
    }
    # episodes that start in the rows (a curve counts the ones starting in it)
    out["lane_departures"] = episodes(ev.departure, mask)
    out["lane_line_crossings"] = episodes(ev.crossing, mask)
    out["lane_changes"] = int(np.count_nonzero(mask[ev.change_rows])) if len(ev.change_rows) else 0
    return out


def lane_events_of(df, room=None, veh_w=BODY_WIDTH_M):
    """The :class:`LaneEvents` of one log (lane-change spans from its ``lane_change`` column
    where it has one; the room beside from its ``left_room_m``/``right_room_m`` columns where
    it has them, else ``room``)."""
    li = df["lane_index"].values
    if "left_room_m" in df.columns and "right_room_m" in df.columns:     # (NLK's SUMO recorder writes them)
        lr, rr = df["left_room_m"].values, df["right_room_m"].values
    else:
        lr, rr = (0.0, 0.0) if room is None else room(li)
    t = df["time_s"].values
    fs = 1.0 / np.median(np.diff(t)) if len(t) > 1 else 100.0
    lc = df["lane_change"].values if "lane_change" in df.columns else None
    return lane_events(df["lateral_offset_m"].values, df["lane_width_m"].values, veh_w, lane_index=li, rate_hz=fs,
                       lane_change=lc, left_room_m=lr, right_room_m=rr)


def tlc_of(df, ev, veh_w=BODY_WIDTH_M) -> np.ndarray:
    """Time to line crossing (s) per sample of one log, NaN in its lane changes (``ev``: its
    :class:`LaneEvents`, :func:`lane_events_of`)."""
    d = df["lateral_offset_m"].values
    speed = lateral_speed_mps(d, df["time_s"].values, df["lane_index"].values)
    tlc = time_to_line_crossing_s(d, speed, df["lane_width_m"].values, veh_w)
    return np.where(ev.changing, np.nan, tlc)


def handed_back_by_reason(events) -> dict:
    """The vehicles handed back to SUMO, by the name of the reason (``HandbackReason``):
    ``{name: set of ids}``, a vehicle under each reason it was handed back for."""
    seen: dict = {}
    for e in events:
        if e.kind == "handback":
            seen.setdefault(e.cause.name, set()).add(e.vehicle)
    return seen


def stretch_ends(events) -> dict:
    """What ended each stretch NLK steered, by log key (:func:`~.recorder.log_key`: an ego's
    k-th stretch is from its k-th ``attach`` or ``retake`` event):
    the hand-back reason's name (``HandbackReason``, e.g. ``LANE_JOG``), ``ARRIVED``, or
    absent while it was still steered when the run ended. ``events``: the controller's
    :class:`~nlk.plugin.sumo.membership.Event` list, in time order."""
    count, ends = {}, {}
    for e in events:
        if e.kind in ("attach", "retake"):
            count[e.vehicle] = count.get(e.vehicle, 0) + 1
        elif e.kind in ("handback", "arrived") and e.vehicle in count:
            ends.setdefault(log_key(e.vehicle, count[e.vehicle]), "ARRIVED" if e.kind == "arrived" else e.cause.name)
    return ends


def summarize(frames: dict, profiles: dict, curves=None, ref_line=None, room=None, ended_by=None) -> list[dict]:
    """Rows per ego and curve (plus one ``all`` row per ego over the whole drive).

    Parameters
    ----------
    frames : dict of str to pandas.DataFrame
        The egos' logs (nlk-log/1 columns with ``s_m`` and ``lateral_offset_m``).
    profiles : dict of str to str
        Each ego's profile name.
    curves : sequence of Curve, optional
        The curves along the logs' ``s_m`` (a curve with fewer than
        :data:`MIN_CURVE_SAMPLES` samples in a log gets no row for it).
    ref_line : nlk.plugin.road.ReferenceLine, optional
        The lane centre line the curves lie on (places the apex of a curve without one).
    room : callable, optional
        Function of the lane index array giving the drivable width beyond the left and
        right lane edge (same-direction lanes), m; default none (every lane-line crossing
        is a departure).
    ended_by : dict of str to str, optional
        What ended each ego's log (:func:`stretch_ends`), written on each of its rows
        (``ended_by``; empty where not given: steered to the end of the run).
    """
    curves = [c if c.apex_xy is not None else c.with_apex(ref_line.lines, ref_line.id) for c in curves or ()]
    rows = []
    for vid, df in frames.items():
        s = df["s_m"].values
        sw = df["steering_wheel_deg"].values
        ev = lane_events_of(df, room)
        tlc = tlc_of(df, ev)
        base = {"ego": vid, "profile": profiles.get(vid, ""), "ended_by": (ended_by or {}).get(vid, "")}
        for c in curves:
            m = c.mask(s)
            if m.sum() < MIN_CURVE_SAMPLES:
                continue
            cm = curve_metrics(s, df["lateral_offset_m"].values, sw, df["x_m"].values, df["y_m"].values, c)
            row = dict(base, curve=int(c.index), direction=c.direction, radius_m=c.radius_m,
                       mean_inside_offset_m=cm["mean_inside_offset_m"], apex_approach_m=cm["apex_approach_m"],
                       steering_mean_deg=float(np.mean(sw[m])), steering_std_deg=float(np.std(sw[m], ddof=1)))
            row.update(_row(df, tlc, m, ev))
            rows.append(row)
        m = np.ones(len(df), bool)
        row = dict(base, curve="all", direction="", radius_m=float("nan"), mean_inside_offset_m=float("nan"),
                   apex_approach_m=float("nan"), steering_mean_deg=float(np.mean(df["steering_wheel_deg"])),
                   steering_std_deg=float(np.std(df["steering_wheel_deg"], ddof=1)))
        row.update(_row(df, tlc, m, ev))
        rows.append(row)
    return [{k: r.get(k) for k in SUMMARY_COLUMNS} for r in rows]
