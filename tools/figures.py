"""The figures of ``nlk run`` (track, offsets, a curve, angles, time to line crossing and lane
departures along the road) and ``nlk demo`` (paths, offsets, a curve close up), drawn with
matplotlib's file backend and written atomically (:func:`nlk.plugin.files.atomic_write`).
Curves are :class:`~nlk.plugin.curves.Curve` objects.

Every line takes the colour of its profile (:mod:`.colors`, the colours sumo-gui shows the
egos in). With up to :data:`FEW_EGOS` egos each has its own legend entry (egos of one profile
told apart by their dashes); with more, the legend has one entry per profile.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from nlk.plugin.files import atomic_write
from nlk.plugin.metrics.lateral import TLC_CAP_S
from nlk.plugin.sumo import summary as summ

from .colors import ProfileColors

#: Up to this many egos the legends name each ego; with more, each profile once.
FEW_EGOS = 6
#: Length of road over which departures.png takes the minimum time to line crossing (m).
TLC_BIN_M = 50.0
#: Dash patterns of the egos of one profile (a few egos).
_DASHES = ("-", "--", ":", "-.")


def _pyplot():
    """matplotlib's pyplot on the file backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _styles(ids, profile_of: dict, colors: ProfileColors) -> tuple[dict, bool]:
    """Line style of each ego (colour of its profile; with few egos a dash pattern per ego of
    the same profile) and whether the legend names each ego (at most :data:`FEW_EGOS`)."""
    few = len(ids) <= FEW_EGOS
    styles, seen = {}, {}
    for vid in ids:
        p = profile_of.get(vid, "")
        k = seen[p] = seen.get(p, -1) + 1
        styles[vid] = {"color": colors.hex(p), "ls": _DASHES[k % len(_DASHES)] if few else "-",
                       "alpha": 1.0 if few else 0.55}
    return styles, few


def _xlim_to_logs(ax, frames) -> None:
    """The distance axis over the logs' extent (shaded curves beyond it do not widen it)."""
    lo = min((float(np.nanmin(df["s_m"])) for df in frames.values() if len(df)), default=None)
    hi = max((float(np.nanmax(df["s_m"])) for df in frames.values() if len(df)), default=None)
    if lo is not None and hi > lo:
        ax.set_xlim(lo, hi)


def _label(profile: str) -> str:
    return profile or "(profile unknown)"


def _egos(n: int) -> str:
    return f"{n} ego{'s' * (n != 1)}"


def _vehicles_by_profile(ids, profile_of, owner) -> dict:
    """Profile -> the vehicles (not logs: an ego taken back has a log per stretch) of logs ``ids``."""
    out: dict = {}
    for v in ids:
        out.setdefault(profile_of.get(v, ""), set()).add(owner.get(v, v))
    return out


def _legend(ax, ids, profile_of, styles, few, owner, loc="best") -> None:
    """One entry per log ("id (profile)") for a few, else one per profile ("profile, n egos",
    counting vehicles)."""
    from matplotlib.lines import Line2D

    if few:
        handles = [Line2D([], [], color=styles[v]["color"], ls=styles[v]["ls"],
                          label=f"{v} ({_label(profile_of.get(v, ''))})") for v in ids]
    else:
        handles = [Line2D([], [], color=styles[next(v for v in ids if profile_of.get(v, "") == p)]["color"],
                          label=f"{_label(p)}, {_egos(len(veh))}")
                   for p, veh in _vehicles_by_profile(ids, profile_of, owner).items()]
    ax.legend(handles=handles, loc=loc, fontsize="small")


def lane_departure_starts(df, room=None) -> np.ndarray:
    """Sample indices where the lane departures of one log start, as ``summary.csv`` counts
    them (:func:`nlk.plugin.sumo.summary.lane_events_of`: the body beyond the drivable room,
    the lane plus the same-direction lanes beside it, from the log's room columns or ``room``).

    The one place the figures take departures from, so the figure and the table cannot
    disagree.
    """
    dep = summ.lane_events_of(df, room).departure
    return np.flatnonzero(dep & ~np.concatenate([[False], dep[:-1]]))


def _tlc_along(df, room=None) -> tuple[np.ndarray, np.ndarray]:
    """(s, TLC) per sample of one log (m, s; TLC NaN in lane changes), as ``summary.csv`` takes it."""
    return df["s_m"].to_numpy(float), summ.tlc_of(df, summ.lane_events_of(df, room))


def departures_figure(frames: dict, profile_of: dict, colors: ProfileColors, rows=(), room=None, curves=None,
                      owner=None):
    """The figure ``departures.png``: the minimum time to line crossing outside lane changes
    along the road, per profile and :data:`TLC_BIN_M` of road (top), and where each log's lane
    departures start (bottom, one row per log; the legend counts them from the ``all`` rows of
    ``summary.csv``). ``owner``: the vehicle of each log (default: the log's key)."""
    plt = _pyplot()
    ids = list(frames)
    owner = dict(owner or {})
    vehicles = _vehicles_by_profile(ids, profile_of, owner)
    fig, axs = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True, gridspec_kw={"height_ratios": [1.3, 1]})
    ax = axs[0]
    by_profile: dict = {}
    for vid in ids:
        by_profile.setdefault(profile_of.get(vid, ""), []).append(vid)
    for p, vids in by_profile.items():
        s, tlc = (np.concatenate(a) for a in zip(*(_tlc_along(frames[v], room) for v in vids)))
        ok = np.isfinite(s) & np.isfinite(tlc)
        if not ok.any():
            continue
        b = np.floor(s[ok] / TLC_BIN_M).astype(int)
        order = np.argsort(b, kind="stable")
        bins, first = np.unique(b[order], return_index=True)
        lo = np.minimum.reduceat(tlc[ok][order], first)      # the least TLC in each bin
        ax.step((bins + 0.5) * TLC_BIN_M, lo, where="mid", color=colors.hex(p), lw=1.0,
                label=f"{_label(p)}, {_egos(len(vehicles[p]))}")
    ax.set_ylim(0.0, TLC_CAP_S * 1.02)
    ax.set_ylabel(f"minimum TLC per {TLC_BIN_M:g} m (s)")
    ax.set_title("Time to line crossing and lane departures along the road")
    ax.legend(loc="lower right", fontsize="small")
    ax = axs[1]
    totals: dict = {}
    for r in rows:
        if r.get("curve") == "all":
            p = profile_of.get(r["ego"], r.get("profile", ""))
            totals[p] = totals.get(p, 0) + int(r["lane_departures"])
    order = sorted(ids, key=lambda v: (profile_of.get(v, ""), v))
    for k, vid in enumerate(order):
        df = frames[vid]
        i = lane_departure_starts(df, room)
        if i.size:
            ax.plot(df["s_m"].to_numpy()[i], np.full(i.size, k), "v", ms=6, color=colors.hex(profile_of.get(vid, "")))
    from matplotlib.lines import Line2D

    ax.legend(handles=[Line2D([], [], ls="", marker="v", color=colors.hex(p),
                              label=f"{_label(p)}: {totals.get(p, 0)} departure(s)") for p in by_profile],
              loc="upper right", fontsize="small")
    ax.set_ylim(-1, max(len(order), 1))
    if len(order) <= FEW_EGOS:
        ax.set_yticks(range(len(order)), order, fontsize="small")
    else:
        ax.set_yticks([])
        n_veh = len({owner.get(v, v) for v in order})
        ax.set_ylabel(f"{_egos(n_veh)}, by profile" if n_veh == len(order)
                      else f"{len(order)} logs of {_egos(n_veh)}, by profile")
    ax.set_xlabel("distance along the road (m)")
    for a in axs:
        for c in curves or ():
            a.axvspan(c.start_m, c.end_m, color="0.92", zorder=0)
    _xlim_to_logs(axs[1], frames)
    fig.tight_layout()
    return fig


def run_figures(frames: dict, out_dir, curves=None, ref_line=None, profiles=None, colors=None, rows=(),
                room=None, owner=None) -> list:
    """Write track.png, offset.png, curve.png (the first of ``curves``), angles.png and
    departures.png of the egos' logs ``frames`` (id -> DataFrame) into ``out_dir``; returns
    the paths.

    Lines take the colour of their ego's profile (``profiles``: id -> profile name;
    ``colors``: the run's :class:`~nlk.tools.colors.ProfileColors`); the legends name each
    ego for up to :data:`FEW_EGOS` egos, else each profile once. ``ref_line`` gives the lane
    width of the curve figure (default 4 m); ``rows`` are the run's ``summary.csv`` rows and
    ``room`` the room beside its lanes (for the departures). ``owner`` maps each log's key to its
    vehicle (an ego taken back after a hand-back has a log per stretch, ``ID`` and ``ID.2``;
    :func:`nlk.tools.run.log_frames`); the legends count vehicles, default one per log.
    """
    plt = _pyplot()
    out = Path(out_dir)
    profile_of = dict(profiles or {})
    owner = dict(owner or {})
    colors = colors or ProfileColors()
    ids = list(frames)
    styles, few = _styles(ids, profile_of, colors)
    lw = 0.8 if few else 0.5
    paths = []

    def save(fig, name):
        paths.append(atomic_write(out / name, lambda fh: fig.savefig(fh, format="png", dpi=110)))
        plt.close(fig)
    fig, ax = plt.subplots(figsize=(8, 5))
    for vid, df in frames.items():
        ax.plot(df["x_m"], df["y_m"], lw=lw, **styles[vid])
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("Track of the egos")
    _legend(ax, ids, profile_of, styles, few, owner)
    save(fig, "track.png")

    fig, ax = plt.subplots(figsize=(10, 4))
    for vid, df in frames.items():
        ax.plot(df["s_m"], df["lateral_offset_m"], lw=0.7 if few else 0.4, **styles[vid])
    for c in curves or ():
        ax.axvspan(c.start_m, c.end_m, color="0.9", zorder=0)
    _xlim_to_logs(ax, frames)
    ax.set_xlabel("distance along the road (m)")
    ax.set_ylabel("lateral offset (m, + left)")
    _legend(ax, ids, profile_of, styles, few, owner)
    save(fig, "offset.png")

    if curves:
        c = curves[0]
        fig, ax = plt.subplots(figsize=(10, 4))
        for vid, df in frames.items():
            m = (df["s_m"] > c.start_m - 150) & (df["s_m"] < c.end_m + 150)
            ax.plot(df["s_m"][m], df["lateral_offset_m"][m], lw=1 if few else 0.5, **styles[vid])
        w = 4.0 if ref_line is None else float(ref_line.width_at(c.start_m))
        ax.axhline(0.5 * w, color="k", lw=1)
        ax.axhline(-0.5 * w, color="k", lw=1)
        ax.axhline(0.0, color="k", lw=0.5, ls="--")
        ax.plot([c.mid_m], [c.sign * 0.5 * w], "k*", ms=14)
        ax.axvspan(c.start_m, c.end_m, color="0.92", zorder=0)
        ax.set_title(f"Curve {c.index} ({c.direction}, R {c.radius_m:g} m): paths in the lane (star: apex)")
        ax.set_xlabel("distance along the road (m)")
        ax.set_ylabel("lateral offset (m, + left)")
        _legend(ax, ids, profile_of, styles, few, owner)
        save(fig, "curve.png")

    fig, axs = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    for vid, df in frames.items():
        axs[0].plot(df["time_s"], np.rad2deg(df["near_angle_rad"]), lw=0.6 if few else 0.4, **styles[vid])
        axs[1].plot(df["time_s"], np.rad2deg(df["far_angle_rad"]), lw=0.6 if few else 0.4, **styles[vid])
    axs[0].set_ylabel("near angle (deg)")
    axs[1].set_ylabel("far angle (deg)")
    axs[1].set_xlabel("time (s)")
    _legend(axs[0], ids, profile_of, styles, few, owner)
    save(fig, "angles.png")

    save(departures_figure(frames, profile_of, colors, rows, room, curves, owner), "departures.png")
    return paths


def demo_figure(path: Path, road, profiles, logs, curves) -> None:
    """Write the demo's figure to ``path``: the paths of the ``profiles``' ``logs`` on
    ``road``, their offsets along it with ``curves`` shaded, and the second curve close up."""
    plt = _pyplot()
    palette = ProfileColors()
    fig, axes = plt.subplots(3, 1, figsize=(11, 12))
    g = road.grid
    ax = axes[0]
    ax.plot(g["x"], g["y"], color="0.6", lw=1, label="lane centre")
    for p, log in zip(profiles, logs):
        ax.plot(log["x_m"], log["y_m"], lw=0.8, color=palette.hex(p.name), label=p.name)
    ax.set_aspect("equal")
    ax.set_title("Test highway: paths of the three profiles")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="best")
    ax = axes[1]
    for p, log in zip(profiles, logs):
        ax.plot(log["s_m"], log["lateral_offset_m"], lw=0.7, color=palette.hex(p.name), label=p.name)
    for c in curves:
        ax.axvspan(c.start_m, c.end_m, color="0.9")
    ax.set_xlabel("distance along the road (m)")
    ax.set_ylabel("lateral offset (m, left +)")
    ax.set_title("Lateral offset along the road (curves shaded)")
    ax.legend(loc="best")
    ax = axes[2]
    c = curves[1]
    a, b = c.start_m - 150, c.end_m + 150
    for p, log in zip(profiles, logs):
        m = (log["s_m"] > a) & (log["s_m"] < b)
        ax.plot(log["s_m"][m], c.sign * log["lateral_offset_m"][m], color=palette.hex(p.name), label=p.name)
    ax.axhline(2.0, color="k", lw=1)
    ax.axhline(-2.0, color="k", lw=1)
    ax.axhline(0.0, color="0.6", lw=0.8, ls="--")
    ax.plot([c.mid_m], [2.0], "k*", ms=12, label="apex")
    ax.axvspan(c.start_m, c.end_m, color="0.93")
    ax.set_xlabel("distance along the road (m)")
    ax.set_ylabel("offset toward the inside (m)")
    ax.set_title(f"Curve close up (R = {c.radius_m:.0f} m): inside up, lane edges black")
    ax.legend(loc="best")
    fig.tight_layout()
    atomic_write(path, lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
