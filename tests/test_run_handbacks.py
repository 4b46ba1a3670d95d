"""What ended each stretch NLK steered, in ``nlk run``'s ``summary.csv`` (``ended_by``) and its
last line (issue 16: hand-backs, each reason counted). The scenario is the eclipse-sumo
wheel's ``tools/game/ramp.sumocfg`` for 60 s, where the on-ramp's 44 degree junction turn
and the ramps' tight loops are left to SUMO."""

from __future__ import annotations

import json
import re

import pandas as pd
import pytest

pytest.importorskip("libsumo")

from conftest import needs_game, run_nlk  # noqa: E402

from nlk.plugin.sumo import HandbackReason  # noqa: E402
from nlk.plugin.sumo.membership import Event  # noqa: E402
from nlk.plugin.sumo.summary import stretch_ends  # noqa: E402


def test_stretch_ends_name_what_ended_each_log():
    R = HandbackReason
    events = [Event(1.0, "a", "attach"), Event(2.0, "b", "attach"), Event(3.0, "a", "lane_change", "left in 6 s"),
              Event(4.0, "a", "handback", "m", R.LANE_JOG), Event(6.0, "a", "retake"),
              Event(7.0, "a", "handback", "m", R.SHARP_SHAPE), Event(9.0, "a", "retake"), Event(12.0, "a", "arrived"),
              Event(13.0, "c", "arrived")]            # (never attached: no log)
    assert stretch_ends(events) == {"a": "LANE_JOG", "a.2": "SHARP_SHAPE", "a.3": "ARRIVED"}   # b: steered to the end


@needs_game
def test_summary_says_what_ended_each_log_and_the_run_counts_the_reasons(ramp):
    out = ramp.parent / "out"
    r = run_nlk("run", ramp, "--ego-share", "0.3", "--duration", "60", "--out", out, cwd=ramp.parent, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = pd.read_csv(out / "summary.csv", keep_default_na=False)
    ends = rows[rows.curve == "all"].set_index("ego").ended_by
    names = {x.name for x in HandbackReason}
    assert set(ends) <= names | {"", "ARRIVED"}, set(ends)
    handed = ends[ends.isin(names - {"ARRIVED"})]
    assert len(handed) > 0                      # the ramp's turns are left to SUMO within a minute
    # the last line: egos handed back at least once, and each reason's count of vehicles
    line = r.stdout.strip().splitlines()[-1]
    m = re.fullmatch(r"nlk run: (\d+) of (\d+) ego\(s\) handed back to SUMO \((.+)\)", line)
    assert m, line
    def vehicle(key):                           # (SUMO's flow ids have dots: the sidecar names it)
        driver = json.loads((out / f"{key}.meta.json").read_text())["driver"]
        return re.search(r"\(vehicle (.+)\)$", driver).group(1)

    assert int(m.group(1)) == len({vehicle(k) for k in handed.index})
    assert int(m.group(2)) == len({vehicle(k) for k in ends.index})
    counted = dict((k, int(v)) for k, v in (part.rsplit(" ", 1) for part in m.group(3).split(", ")))
    by_reason = {k: len({vehicle(e) for e in g.index}) for k, g in handed.groupby(handed)}
    assert counted == by_reason, (counted, by_reason)
