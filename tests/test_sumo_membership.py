"""Membership of the SUMO adapter (nlk.plugin.sumo.membership): the hand-back reasons and their
messages, decisions made on the reason (never on the message), and taking vehicles over in a
real libsumo run (quietly while slow, a vehicle gone before it could be read)."""

import logging
import types

import pytest

from nlk.plugin.sumo import HandbackReason as R
from nlk.plugin.sumo.membership import Event, Handback, Handed, Membership
from nlk.plugin.sumo.settings import AdapterSettings


def test_messages_are_built_from_the_reason():
    cases = {
        R.JUMPED.handback(shift_m=809.46): "SUMO position +809.5 m from the model's",
        R.LEFT_LANE.handback(offset_m=5.04, width_m=4.0): "left its lane (+5.0 m from the centre of a 4.0 m lane)",
        R.JUNCTION_TURN.handback(turn=":B_0_0", radius_m=12.4):
            "junction turn ':B_0_0' of 12 m radius (tighter than the driver model previews)",
        R.LANE_NOT_IN_SEQUENCE.handback(lane="x_1"): "on lane 'x_1', which its lane sequence does not contain",
        R.NO_ROOM.handback(room_m=118.6, changes=2, speed_mps=30.04):
            "no room to change lanes as a person would (119 m left for 2 lane change(s) at 30.0 m/s)",
        R.ON_JUNCTION.handback(lane=":n_0_0"): "on junction lane ':n_0_0'",
        R.NOT_ON_ROUTE.handback(lane="e_0"): "lane 'e_0' is not on its route",
        R.NO_LANE_SEQUENCE.handback(lane="e_0", error=ValueError("bad shape")):
            "lane sequence from e_0 cannot be built (bad shape)",
        R.REMOVED.handback(): "removed from the simulation (by another client?)",
        R.TELEPORTED.handback(): "teleported by SUMO",
        R.MODEL_FAULT.handback(): "model state not finite or not sane (a fault in the model)",
        R.NO_LANE.handback(): "on no lane (SUMO gives it no lane: parking or teleporting)",
        R.STOPPED_OVER_LINE.handback(offset_m=1.52, width_m=3.2):
            "stopped with its body over a lane line (+1.5 m from the centre of a 3.2 m lane)",
    }
    for hb, text in cases.items():
        assert isinstance(hb, Handback) and hb.message == text, hb
    assert len({r.value for r in R}) == len(R)
    with pytest.raises(KeyError):
        R.JUMPED.handback()                      # a template's field must be given


class _Api:
    """A stand-in for SUMO's vehicle domain with fixed answers per vehicle (pure-logic unit test
    of the retake rule; the real runs are in test_sumo_controller.py)."""

    def __init__(self, state):
        self.state = state
        v = types.SimpleNamespace()
        v.getIDList = lambda: tuple(state)
        v.getLaneID = lambda vid: state[vid]["lane"]
        v.getSpeed = lambda vid: state[vid]["speed"]
        v.getLanePosition = lambda vid: 100.0
        v.getLateralLanePosition = lambda vid: state[vid]["lat"]
        v.getBestLanes = lambda vid: ((state[vid]["lane"], 800.0, 0.0, state[vid]["changes"], True, ()),)
        self.vehicle = v
        self.lane = types.SimpleNamespace(getWidth=lambda lane: 3.2)


def _membership(state):
    reads = types.SimpleNamespace(refused=(RuntimeError,), subscribe=lambda vid: None, unsubscribe=lambda vid: None,
                                  best_lanes=lambda vid: ())
    return Membership(_Api(state), reads, AdapterSettings(seed=1, use_params=False), ("balanced",), None)


def test_retake_waits_for_sumo_s_own_change_only_after_no_room():
    ok = {"lane": "e_0", "speed": 30.0, "lat": 0.1, "changes": 0}
    state = {"needs_change": dict(ok, changes=-1), "beside": dict(ok, lat=0.9), "done": dict(ok),
             "jumped_then": dict(ok, changes=-1, lat=0.9), "recent": dict(ok), "junction": dict(ok, lane=":j_0"),
             "slow": dict(ok, speed=1.0), "gone": dict(ok)}
    m = _membership(state)
    prof = m.profiles[0]
    for vid in state:
        m.handed[vid] = Handed(prof, R.NO_ROOM, 10.0)
    # the same SUMO state, another reason: not held back by the no-room rule (a reason decides,
    # not the wording: its message could say anything)
    m.handed["jumped_then"] = Handed(prof, R.JUMPED, 10.0)
    m.handed["recent"] = Handed(prof, R.NO_ROOM, 19.5)
    del state["gone"]
    new_ids, new_prof = [], []
    m.retakes(20.0, new_ids, new_prof)
    assert sorted(new_ids) == ["done", "jumped_then"] and new_prof == [prof, prof]


def test_taken_is_a_retake_unless_it_only_waited_to_move():
    m = _membership({})
    prof = m.profiles[0]
    m.handed["a"] = Handed(prof, R.SLOW, 1.0)
    m.handed["b"] = Handed(prof, R.JUMPED, 1.0)
    m.taken(["a", "b", "c"], 5.0)
    assert [(e.vehicle, e.kind) for e in m.events] == [("a", "attach"), ("b", "retake"), ("c", "attach")]
    assert m.handed == {}


def test_handed_back_warns_once_and_records_the_cause(caplog):
    m = _membership({"a": {}})
    prof = m.profiles[0]
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        m.release("a", prof, R.JUMPED.handback(shift_m=12.0), 3.0)
        m.release("a", prof, R.REMOVED.handback(), 4.0)
        m.release("a", prof, R.ARRIVED.handback(), 5.0)
    assert m.events == [Event(3.0, "a", "handback", "SUMO position +12.0 m from the model's", R.JUMPED),
                        Event(4.0, "a", "handback", "removed from the simulation (by another client?)", R.REMOVED),
                        Event(5.0, "a", "arrived")]
    assert [r.getMessage() for r in caplog.records] == [
        "NLK: vehicle a: SUMO position +12.0 m from the model's: handed back to SUMO's lateral model"]


def test_a_lane_sequence_that_cannot_be_built_leaves_that_vehicle_to_sumo(caplog):
    """The one broad guard: building the lane sequence from a user's network geometry fails in
    an unforeseen way for one vehicle; it is left to SUMO with one warning naming the error,
    the other vehicle is taken over."""
    state = {v: {"lane": "e_0", "speed": 30.0, "lat": 0.0, "changes": 0} for v in ("bad", "good")}
    m = _membership(state)
    V = m.api.vehicle
    V.getLength = lambda vid: 4.5
    V.getWidth = lambda vid: 1.8
    V.getLaneChangeMode = lambda vid: 1621
    V.setLaneChangeMode = lambda vid, mode: None
    chain = types.SimpleNamespace(starts=[0.0], factors=[1.0])

    def chain_from(lane, route, ri, prefer=frozenset()):
        if route == ("odd",):
            raise IndexError("list index out of range")
        return chain

    prof = m.profiles[0]
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        got = m.admit(["bad", "good"], [prof, prof], 7.0,
                      lambda vid, lane: (("odd",) if vid == "bad" else ("r",), 0), chain_from)
    assert [a.vid for a in got] == ["good"] and got[0].chain is chain and got[0].s_front_m == 100.0
    assert m.handed["bad"].reason is R.NO_LANE_SEQUENCE
    why = "lane sequence from e_0 cannot be built (list index out of range)"
    assert m.events == [Event(7.0, "bad", "handback", why, R.NO_LANE_SEQUENCE)]
    assert [r.getMessage() for r in caplog.records] == [f"NLK: vehicle bad: {why}: handed back to SUMO's lateral model"]


# ------------------------------------------------------------------------------ real libsumo
libsumo = pytest.importorskip("libsumo")


def test_a_vehicle_departing_at_rest_is_taken_over_quietly_once_it_moves(caplog):
    from nlk.networks import test_highway_files
    from nlk.plugin.sumo import NLKController

    libsumo.start(["sumo", "-c", str(test_highway_files()["config"]), "--no-step-log"])
    lid = None
    try:
        libsumo.vehicle.add("ego", "highway", typeID="ego75", depart="0", departLane="0", departPos="50",
                            departSpeed="0")
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=1)
        lid = libsumo.addStepListener(c)
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            libsumo.simulationStep()
            assert c.egos == [] and c.handed["ego"].reason is R.SLOW
            while libsumo.simulation.getTime() < 10.0:
                libsumo.simulationStep()
        assert c.egos == ["ego"] and not c.handed
        assert [(e.kind, e.cause) for e in c.events] == [("attach", None)]
        taken = c.events[0].time_s
        assert libsumo.vehicle.getSpeed("ego") > 3.0 and 0.5 < taken < 10.0
        assert not caplog.records
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()


def test_a_vehicle_gone_before_it_is_read_is_left_to_sumo_with_one_warning(caplog):
    """Another step listener removes vehicles in the step they depart: NLK's reading is refused
    by SUMO (TraCIException); an ego by id is left alone with one warning, one by its
    ``nlk.profile`` parameter (which can no longer be read) quietly; the run goes on."""
    from nlk.networks import test_highway_files
    from nlk.plugin.sumo import NLKController

    class Remover(libsumo.StepListener):
        def step(self, t=0):
            for v in ("x", "y"):
                if v in libsumo.vehicle.getIDList():
                    libsumo.vehicle.remove(v)
            return True

    libsumo.start(["sumo", "-c", str(test_highway_files()["config"]), "--no-step-log"])
    lids = []
    try:
        for v, p in (("x", "200"), ("y", "300"), ("ego", "50")):
            libsumo.vehicle.add(v, "highway", typeID="ego75", depart="1", departLane="0", departPos=p,
                                departSpeed="max")
        libsumo.vehicle.setParameter("y", "nlk.profile", "aggressive")   # an ego by its parameter
        c = NLKController(libsumo, egos={"x": "balanced", "ego": "cautious"}, seed=1)
        lids.append(libsumo.addStepListener(Remover()))
        lids.append(libsumo.addStepListener(c))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            while libsumo.simulation.getTime() < 5.0:
                libsumo.simulationStep()
        assert c.egos == ["ego"] and [e.vehicle for e in c.events] == ["ego"]
        msgs = [r.getMessage() for r in caplog.records]
        assert len(msgs) == 1 and msgs[0].startswith("NLK: vehicle x: cannot be read (") and "left to SUMO" in msgs[0]
    finally:
        for lid in lids:
            libsumo.removeStepListener(lid)
        libsumo.close()


def test_take_over_waits_for_the_body_inside_its_lane():
    """A 1.8 m car 0.9 m off the centre of a 3.2 m lane has its body over a line: put off
    quietly (counted, no event), as is a 3.3 m wide load off-centre; the same wide load
    centred is taken, since no position puts it inside."""
    state = {"over": {"lane": "e_0", "speed": 30.0, "lat": 0.9, "changes": 0},
             "inside": {"lane": "e_0", "speed": 30.0, "lat": 0.6, "changes": 0},
             "wide_off": {"lane": "e_0", "speed": 30.0, "lat": 0.3, "changes": 0},
             "wide_centred": {"lane": "e_0", "speed": 30.0, "lat": 0.0, "changes": 0}}
    m = _membership(state)
    V = m.api.vehicle
    V.getLength = lambda vid: 4.5
    V.getWidth = lambda vid: 3.3 if vid.startswith("wide") else 1.8
    V.getLaneChangeMode = lambda vid: 1621
    V.setLaneChangeMode = lambda vid, mode: None
    chain = types.SimpleNamespace(starts=[0.0], factors=[1.0])
    prof = m.profiles[0]
    got = m.admit(list(state), [prof] * 4, 7.0, lambda vid, lane: (("r",), 0), lambda *a, **k: chain)
    assert [a.vid for a in got] == ["inside", "wide_centred"]
    assert m.counters["deferred_over_line"] == 2 and m.events == []
    assert m.handed["over"].reason is R.SLOW and m.handed["wide_off"].reason is R.SLOW
