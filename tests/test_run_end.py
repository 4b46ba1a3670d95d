"""``nlk run`` ends where the scenario ends (issue 16): the configuration's ``<end>``, SUMO's
``--end`` given after ``--``, ``--duration``; the progress bar's total is that end. It adds
SUMO's sub-lane model when the scenario lacks it, and says so in one line.

The scenario is the eclipse-sumo wheel's own ``tools/game/ramp.sumocfg`` (an OSM-like
motorway with an on- and an off-ramp, ``<end value="400"/>``, 0.2 s steps, no
``lateral-resolution``), copied into the test's folder (in the short tests with its ``<end>``
set to 40 s; the whole 400 s behind ``-m long``). When the run stopped is read from
SUMO's own summary output (its last time step), what SUMO ran with from the configuration
SUMO writes into that output's header.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytest.importorskip("libsumo")

from conftest import check_one_line_error, needs_game, run_nlk  # noqa: E402

def _summary(path: Path):
    """(last time step, SUMO's options as written in the file's header) of a summary output."""
    text = path.read_text()
    header = text[text.index("<!--") + 4:text.index("-->")]
    conf = ET.fromstring(header[header.index("<"):])
    options = {el.tag: el.get("value") for el in conf.iter() if "value" in el.attrib}
    steps = [float(el.get("time")) for el in ET.fromstring(text[text.index("-->") + 3:]).iter("step")]
    return steps[-1], options


def _run(ramp: Path, *args):
    out = ramp.parent / "out"
    r = run_nlk("run", ramp, "--out", out, *args, cwd=ramp.parent, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return r, out


def _shorten(cfg: Path, end_s: float) -> Path:
    """The configuration with its <end> set to ``end_s`` (the short versions of the tests)."""
    text = cfg.read_text()
    assert text.count('<end value="400"/>') == 1
    cfg.write_text(text.replace('<end value="400"/>', f'<end value="{end_s:g}"/>'))
    return cfg


def _check_end(ramp: Path, args, last: float) -> None:
    sumo_out = ("--summary-output", "summary.xml")
    r, out = _run(ramp, *args, *(sumo_out if "--" in args else ("--", *sumo_out)))
    t_last, options = _summary(ramp.parent / "summary.xml")
    step = 0.2                                      # the scenario's step length
    assert t_last == pytest.approx(last - step), t_last      # SUMO's last step began one step before the end
    # the progress line's total is that end (an ETA can be given)
    progress = [ln for ln in r.stderr.splitlines() if ln.startswith("nlk run: 100%")]
    assert progress and f"{last:.1f}/{last:.0f} s simulated" in progress[-1], r.stderr


@needs_game
@pytest.mark.parametrize("args, last", [
    ((), 40.0),                                    # the configuration's <end> (shortened to 40 s)
    (("--", "--end", "24"), 24.0),                 # SUMO's own --end, after --
    (("--end", "24"), 24.0),                       # the same given to nlk run
    (("--duration", "20"), 20.0),                  # --duration from the begin, before the end
    pytest.param(("--duration", "1000"), 40.0, marks=pytest.mark.long),   # the scenario's end comes first
])
def test_run_ends_at_the_scenario_end(ramp, args, last):
    _check_end(_shorten(ramp, 40.0), args, last)


@needs_game
@pytest.mark.long
def test_run_ends_at_the_scenario_end_of_the_game_as_shipped(ramp):
    """The issue's case: the scenario ends at 400 s (it used to run to 9,755 s)."""
    _check_end(ramp, (), 400.0)


def test_end_given_twice_is_refused(tmp_path):
    r = run_nlk("run", "--end", "10", "--out", tmp_path / "o", "--", "--end", "20")
    assert "--end is given twice" in check_one_line_error(r)


@needs_game
def test_sub_lane_model_added_when_the_scenario_has_none(ramp):
    r, _ = _run(ramp, "--duration", "5", "--", "--summary-output", "summary.xml")
    note = [ln for ln in r.stderr.splitlines() if "lateral-resolution" in ln]
    assert len(note) == 1 and "--lateral-resolution 0.25" in note[0] and "ramp.sumocfg" in note[0], r.stderr
    assert _summary(ramp.parent / "summary.xml")[1]["lateral-resolution"] == "0.25"


@needs_game
def test_own_lateral_resolution_kept_and_nothing_said(ramp):
    r, _ = _run(ramp, "--duration", "5", "--", "--lateral-resolution", "0.5", "--summary-output", "summary.xml")
    assert "lateral-resolution" not in r.stderr, r.stderr
    assert _summary(ramp.parent / "summary.xml")[1]["lateral-resolution"] == "0.5"


def test_test_highway_has_its_own_lateral_resolution(tmp_path):
    """The default scenario's configuration sets 0.25 m and no <end>: nothing added, nothing said."""
    r = run_nlk("run", "--duration", "3", "--out", tmp_path / "o", "--no-progress", "--", "--summary-output",
                tmp_path / "summary.xml", timeout=300)
    assert r.returncode == 0, r.stderr
    assert "lateral-resolution" not in r.stderr
    last, options = _summary(tmp_path / "summary.xml")
    assert options["lateral-resolution"] == "0.25" and "end" not in options and last == pytest.approx(2.9)


@needs_game
def test_a_step_length_nlk_cannot_steer_is_refused(ramp):
    r = run_nlk("run", ramp, "--out", ramp.parent / "o", "--no-progress", "--", "--step-length", "2",
                cwd=ramp.parent, timeout=300)
    line = check_one_line_error(r)
    assert "step length is 2 s" in line and "0.01 to 1 s" in line, line
