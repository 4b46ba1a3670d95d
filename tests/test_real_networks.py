"""A corpus of real SUMO networks driven by NLK egos (issue 16): the OSM-imported scenarios the
eclipse-sumo wheel ships (``sumo/tools/game/``: a motorway with ramps, the A10 ring), with their
own demand and ego share 0.3, and a two-way rural road with coarse polylines and oncoming
traffic built by netconvert. Short versions here; the acceptance runs (each built-in profile,
10 minutes or the whole scenario) behind ``-m long`` in ``test_real_networks_long.py``."""

import numpy as np
import pytest

pytest.importorskip("libsumo")

from real_networks import GENTLE_SDLP_RATIO, drive, gentle_sdlp_rows, handbacks, table  # noqa: E402

from nlk.networks.corpus import game_dir, game_scenario, rural_road  # noqa: E402


def _check(res, t, max_departures=0):
    assert res.collisions == 0
    assert len(t) >= 5
    # in the first 3 s after a take-over (outside a lane change started there) the steering
    # stays within 3 deg of the take-over's: the profile's steady state on the smoothed road
    assert (t.start_dev_deg > 3.0).mean() <= 0.1, t.sort_values("start_dev_deg").tail(5)
    assert t.departures.sum() <= max_departures, t[t.departures > 0]


def test_two_way_rural_road_keeps_off_the_centre_line(tmp_path):
    cfg = rural_road(tmp_path)
    res = drive(cfg, tmp_path / "balanced", 120.0, "balanced")
    t = table(res)
    _check(res, t)
    assert (t.start_dev_all_deg <= 3.0).all(), t
    # no body over the centre line into the opposing lane (the lane's left edge)
    assert (t.min_left_gap_m > 0.0).all(), t.min_left_gap_m.min()
    assert not handbacks(res)
    # the coarse polyline's kinks excite nothing: the lateral position's spread stays small
    assert np.nanmax(t.sdlp_m) < 0.3


@pytest.mark.skipif(not (game_dir() / "ramp.sumocfg").is_file(), reason="the SUMO wheel ships no game scenarios")
def test_osm_motorway_with_ramps(tmp_path):
    cfg = game_scenario("ramp", tmp_path)
    res = drive(cfg, tmp_path / "balanced", 90.0, "balanced")
    t = table(res)
    _check(res, t, max_departures=1)
    assert res.teleports == 0 and res.emergency == 0
    # the ramps' loops (26-37 m radius smoothed) are left to SUMO, reported once per place
    hb = handbacks(res)
    assert set(hb) <= {"SHARP_SHAPE", "JUNCTION_TURN", "LANE_JOG", "NO_ROOM", "STOPPED_OVER_LINE"}, hb


@pytest.mark.skipif(not (game_dir() / "ramp.sumocfg").is_file(), reason="the SUMO wheel ships no game scenarios")
def test_osm_motorway_kinks_excite_nothing(tmp_path):
    """Issue 16: on the imported motorway's straights and steady curves of 500 m radius or more,
    the egos' SDLP (10 s windows) is at most 1.3 times the profile's on the test highway at the
    same speed, in every speed bin with 10 windows or more (measured: ratios 0.63-0.68 in three
    bins from 20 to 32 m/s)."""
    cfg = game_scenario("ramp", tmp_path)
    res = drive(cfg, tmp_path / "balanced", 150.0, "balanced")
    rows = gentle_sdlp_rows(res, "balanced")
    assert len(rows) >= 2, rows
    for r in rows:
        assert r["ratio"] <= GENTLE_SDLP_RATIO, r


@pytest.mark.skipif(not (game_dir() / "A10KW.sumocfg").is_file(), reason="the SUMO wheel ships no game scenarios")
def test_junction_lanes_that_shift_a_lane_sideways_are_jogs_not_turns():
    """On the Berlin ring, where a lane is added on the right (junction 27474176), the junction
    lane from the old rightmost lane to the new one is a single 3.2 m segment at 53 degrees to
    both lanes: SUMO moves the lane 3.3 m sideways, and the lane after heads on as the one
    before (3 degrees apart). It is a jog: a chain through it takes the shift out of its line
    (egos drive through, as along the lane markings), which has no place too sharp to drive;
    the ramp network's 44 degree junction turn onto the on-ramp is a turn."""
    import libsumo

    from nlk.plugin.sumo.lanes import MIN_TURN_RADIUS_M, LaneNetwork

    libsumo.start(["sumo", "-n", str(game_dir() / "A10KW" / "osm.net.xml"), "--no-step-log"])
    try:
        net = LaneNetwork(libsumo)
        assert net.connection_radius_m("290296351_0", ":27474176_0_0") < MIN_TURN_RADIUS_M
        assert 2.9 < net.connection_jog_m("290296351_0", ":27474176_0_0") < 3.5   # about a lane width
        assert net.connection_jog_m("290296351_1", ":27474176_0_2") == 0.0      # straight on: no turn
        ch = net.chain_from("290296351_0", ["290296351", "240042212"], 0, prefer={"240042212_0"})
        assert ch.lanes[:3] == ("290296351_0", ":27474176_0_0", "240042212_0")
        assert ch.jogged and 3.1 < np.hypot(*ch.shift[2]) < 3.7 and not ch.shift[:2].any()
        assert not net.faults and not ch.tight_turn
    finally:
        libsumo.close()
    libsumo.start(["sumo", "-n", str(game_dir() / "ramp" / "ramp.net.xml"), "--no-step-log"])
    try:
        net = LaneNetwork(libsumo)
        assert net.connection_radius_m("gneE18_0", ":gneJ6_1_0") < MIN_TURN_RADIUS_M
        assert net.connection_jog_m("gneE18_0", ":gneJ6_1_0") == 0.0
    finally:
        libsumo.close()
