"""The figures of ``nlk run`` with many egos (issue 16): lines in their profile's colour (one
palette, :mod:`nlk.tools.colors`, shared with sumo-gui), a legend entry per ego only for a few
egos, else one per profile, and ``departures.png`` (minimum TLC along the road and where the
lane departures start, counted as ``summary.csv`` counts them).

The logs are made here (pure logic: the figures read only the logs' columns); the real runs
that draw them are in ``test_sumo_cli.py`` and ``test_gui.py``.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from nlk.plugin.metrics.lateral import BODY_WIDTH_M
from nlk.plugin.profiles import BUILTIN
from nlk.plugin.sumo import summary as summ
from nlk.tools import figures
from nlk.tools.colors import BUILTIN_COLORS, CYCLE, ProfileColors, rgb255

LANE_M = 3.6


def _log(excursions_m=(), seed=0, n=4000) -> pd.DataFrame:
    """A 100 Hz log at 30 m/s on a straight lane: a small weave plus a bump of the lateral
    offset that takes the body 0.3 m over the left lane edge at each of ``excursions_m`` (s)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.01
    s = 30.0 * t
    d = 0.2 * np.sin(2 * np.pi * s / 400.0 + rng.uniform(0, 6))
    for s0 in excursions_m:
        d += (0.5 * LANE_M - 0.5 * BODY_WIDTH_M + 0.3 + 0.2) * np.exp(-0.5 * ((s - s0) / 8.0) ** 2)
    z = np.zeros(n)
    return pd.DataFrame({"time_s": t, "s_m": s, "x_m": s, "y_m": d, "lateral_offset_m": d, "lane_width_m": LANE_M,
                         "lane_index": np.zeros(n, int), "near_angle_rad": z, "far_angle_rad": z,
                         "steering_wheel_deg": rng.normal(0, 1, n), "speed_mps": np.full(n, 30.0),
                         "yaw_rate_radps": z, "yaw_rad": z})


@pytest.fixture
def captured(monkeypatch):
    """The figures ``run_figures`` draws, kept open (pyplot's close recorded, not done)."""
    plt = figures._pyplot()
    kept = []
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    monkeypatch.undo()
    plt.close("all")


def _legend_texts(fig) -> list[list[str]]:
    return [[t.get_text() for t in ax.get_legend().get_texts()] for ax in fig.axes if ax.get_legend() is not None]


def test_builtin_profiles_have_fixed_distinct_colours_and_others_a_cycle():
    assert set(BUILTIN_COLORS) == set(BUILTIN)
    every = list(BUILTIN_COLORS.values()) + list(CYCLE)
    assert len(set(every)) == len(every)
    yellow = (255, 255, 0)                       # SUMO's default vehicle colour
    assert all(sum(abs(a - b) for a, b in zip(rgb255(c), yellow)) > 100 for c in every)   # (orange: 142)
    pc = ProfileColors()
    assert pc.hex("mine") == CYCLE[0] and pc.hex("cautious") == BUILTIN_COLORS["cautious"]
    assert pc.hex("theirs") == CYCLE[1] and pc.hex("mine") == CYCLE[0]          # fixed once given
    assert pc.sumo_rgba("aggressive") == (*rgb255(BUILTIN_COLORS["aggressive"]), 255)
    many = ProfileColors()
    assert [many.hex(f"p{i}") for i in range(len(CYCLE) + 1)] == list(CYCLE) + [CYCLE[0]]


def test_many_egos_get_one_legend_entry_per_profile(tmp_path, captured):
    profiles = [BUILTIN[i % 3] for i in range(12)] + ["mine"]
    frames = {f"v{i}": _log(seed=i) for i in range(len(profiles))}
    prof_of = dict(zip(frames, profiles))
    paths = figures.run_figures(frames, tmp_path, profiles=prof_of, rows=summ.summarize(frames, prof_of))
    assert [p.name for p in paths] == ["track.png", "offset.png", "angles.png", "departures.png"]
    assert all(p.read_bytes()[:4] == b"\x89PNG" for p in paths)
    colors = ProfileColors()
    for fig in captured[:3]:
        (texts,) = _legend_texts(fig)
        assert texts == ["balanced, 4 egos", "cautious, 4 egos", "aggressive, 4 egos", "mine, 1 ego"]
        lines = fig.axes[0].get_lines()[:len(frames)]    # one line per ego, in the logs' order
        assert [ln.get_color() for ln in lines] == [colors.hex(p) for p in profiles]


def test_legends_count_vehicles_not_logs(tmp_path, captured):
    """Egos taken back after a hand-back have a log per stretch (``ID``, ``ID.2``): the legends
    count the vehicles, and departures.png says how many logs its rows are."""
    frames, prof_of, owner = {}, {}, {}
    for i, (vid, logs, p) in enumerate((("a", 3, "balanced"), ("b", 2, "balanced"), ("c", 1, "cautious"),
                                        ("d", 2, "cautious"))):
        for k in range(1, logs + 1):
            key = vid if k == 1 else f"{vid}.{k}"
            frames[key], prof_of[key], owner[key] = _log(seed=10 * i + k), p, vid
    figures.run_figures(frames, tmp_path, profiles=prof_of, rows=summ.summarize(frames, prof_of), owner=owner)
    for fig in captured[:3]:
        (texts,) = _legend_texts(fig)
        assert texts == ["balanced, 2 egos", "cautious, 2 egos"], texts
    dep = captured[3]
    assert _legend_texts(dep)[0] == ["balanced, 2 egos", "cautious, 2 egos"]
    assert dep.axes[1].get_ylabel() == "8 logs of 4 egos, by profile"


def test_few_egos_are_named_in_the_legend(tmp_path, captured):
    frames = {"ego_a": _log(seed=1), "ego_b": _log(seed=2), "ego_c": _log(seed=3)}
    prof_of = {"ego_a": "aggressive", "ego_b": "aggressive", "ego_c": "cautious"}
    figures.run_figures(frames, tmp_path, profiles=prof_of, rows=summ.summarize(frames, prof_of))
    (texts,) = _legend_texts(captured[1])                 # offset.png
    assert texts == ["ego_a (aggressive)", "ego_b (aggressive)", "ego_c (cautious)"]
    a, b, c = captured[1].axes[0].get_lines()[:3]
    assert a.get_color() == b.get_color() == BUILTIN_COLORS["aggressive"]
    assert c.get_color() == BUILTIN_COLORS["cautious"]
    assert a.get_linestyle() != b.get_linestyle()          # two egos of one profile told apart


def test_departures_start_where_summary_counts_them(tmp_path, captured):
    frames = {"e0": _log((200.0, 700.0), seed=4), "e1": _log((), seed=5), "e2": _log((450.0,), seed=6)}
    prof_of = {"e0": "aggressive", "e1": "balanced", "e2": "aggressive"}
    rows = summ.summarize(frames, prof_of)
    counts = {r["ego"]: r["lane_departures"] for r in rows if r["curve"] == "all"}
    assert counts == {"e0": 2, "e1": 0, "e2": 1}
    for vid, bumps in (("e0", (200.0, 700.0)), ("e1", ()), ("e2", (450.0,))):
        df = frames[vid]
        starts = figures.lane_departure_starts(df)
        over = df["lateral_offset_m"] + 0.5 * BODY_WIDTH_M - 0.5 * LANE_M > 0
        assert len(starts) == len(bumps)
        for i, s0 in zip(starts, bumps):
            assert over.iloc[i] and not over.iloc[i - 1]  # the first sample beyond the edge
            assert s0 - 20.0 < df["s_m"].iloc[i] < s0
    figures.run_figures(frames, tmp_path, profiles=prof_of, rows=rows)
    fig = captured[-1]
    tlc_texts, dep_texts = _legend_texts(fig)
    assert tlc_texts == ["aggressive, 2 egos", "balanced, 1 ego"]
    assert dep_texts == ["aggressive: 3 departure(s)", "balanced: 0 departure(s)"]
    marks = fig.axes[1].get_lines()
    assert sorted(round(x) for ln in marks for x in ln.get_xdata()) == \
        sorted(round(frames[v]["s_m"].iloc[i]) for v in frames for i in figures.lane_departure_starts(frames[v]))
    # the minimum TLC per 50 m dips to 0 where the body is over the edge, and stays high between
    (agg,) = [ln for ln in fig.axes[0].get_lines() if ln.get_color() == BUILTIN_COLORS["aggressive"]]
    x, y = agg.get_xdata(), agg.get_ydata()
    assert y[np.argmin(np.abs(x - 200.0))] == 0.0 and y[np.argmin(np.abs(x - 1000.0))] > 2.0


def test_every_log_of_an_ego_taken_back_is_summarised(tmp_path):
    """An ego handed back and taken back writes ``ID.2.csv``: summary.csv has rows for it too
    (keyed ``ID.2``, the ego's profile), and a later log without rows is skipped."""
    from nlk.tools.run import log_frames

    first, second = _log((200.0,), seed=1), _log((450.0, 900.0), seed=2)
    paths = [tmp_path / "e.csv", tmp_path / "e.2.csv", tmp_path / "e.3.csv"]
    first.to_csv(paths[0], index=False)
    second.to_csv(paths[1], index=False)
    second.iloc[:0].to_csv(paths[2], index=False)
    frames, owner = log_frames({"e": paths, "f": [paths[0]]})
    assert list(frames) == ["e", "e.2", "f"] and owner == {"e": "e", "e.2": "e", "f": "f"}
    rows = summ.summarize(frames, {k: "aggressive" for k in frames})
    alls = {r["ego"]: r for r in rows if r["curve"] == "all"}
    assert {k: alls[k]["lane_departures"] for k in alls} == {"e": 1, "e.2": 2, "f": 1}
    assert alls["e.2"]["profile"] == "aggressive"
