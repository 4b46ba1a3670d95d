"""NLKController with real libsumo (one simulation at a time, always closed)."""

import logging
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

libsumo = pytest.importorskip("libsumo")

from sumo_nets import ramp_network
from nlk.networks import test_highway_files
from nlk.networks import highway_road
from nlk.plugin.simulate import simulate
from nlk.plugin.sumo import LogRecorder, NLKController
from nlk.plugin.sumo import lane_change_policy as P

DATA = Path(__file__).parent / "data"
V75 = 33.528


def _run_alone(tmp, step, dist, profile="aggressive", seed=3):
    cfg = str(test_highway_files()["config"])
    libsumo.start(["sumo", "-c", cfg, "--step-length", str(step), "--no-step-log"])
    lid = None
    try:
        libsumo.vehicletype.copy("ego75", "egoc")
        libsumo.vehicletype.setImperfection("egoc", 0.0)
        libsumo.vehicle.add("ego", "highway", typeID="egoc", depart="0", departLane="0", departPos="20",
                            departSpeed="max")
        rec = LogRecorder(tmp / f"s{step}", keep=True)
        c = NLKController(libsumo, egos={"ego": profile}, recorder=rec, seed=seed)
        lid = libsumo.addStepListener(c)
        while True:
            libsumo.simulationStep()
            if "ego" in libsumo.vehicle.getIDList():
                libsumo.vehicle.setSpeed("ego", V75)
            if not c.egos or c.fleet.s_m[0] + c.table.base_m[0] > dist:
                break
        c.close()
        return rec.frames()["ego"], c
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()


def _rms_at_equal_s(a, b):
    s = np.linspace(max(a["s_m"][0], b["s_m"][0]), min(a["s_m"][-1], b["s_m"][-1]), 4000)
    da = np.interp(s, a["s_m"], a["lateral_offset_m"])
    db = np.interp(s, b["s_m"], b["lateral_offset_m"])
    return float(np.sqrt(np.mean((da - db) ** 2)))


def _cols(df):
    return {k: df[k].values for k in ("s_m", "lateral_offset_m")}


@pytest.mark.parametrize("dist", [2500.0])
def test_equivalence_with_offline_and_step_lengths(tmp_path, dist):
    """Same profile/seed/road/speed: SUMO log == offline log (< 5 cm RMS), and across steps."""
    runs = {step: _run_alone(tmp_path, step, dist) for step in (0.1, 0.05, 0.01)}
    df = runs[0.1][0]
    assert all(e.kind == "attach" for e in runs[0.1][1].events)
    off = simulate(highway_road(0), ["aggressive"], V75, seed=3, keys=["ego"],
                   start_s=float(df.s_m.iloc[0]), end_s=float(df.s_m.iloc[-1])).logs[0]
    for step, (d, _) in runs.items():
        vs_offline, vs_001 = _rms_at_equal_s(_cols(d), off), _rms_at_equal_s(_cols(d), _cols(runs[0.01][0]))
        print(f"SUMO step {step} s: lateral offset RMS vs offline {vs_offline * 1e3:.2f} mm, "
              f"vs 0.01 s steps {vs_001 * 1e3:.3f} mm")
        assert vs_offline < 0.05, step
        assert vs_001 < 0.05, step
    # the log is nlk-log/1 at 100 Hz with the offline simulator's columns, then the recorder's
    # lane-change marks and drivable room
    from nlk.plugin.logs import LOG_COLUMNS
    assert list(df.columns) == list(LOG_COLUMNS) + ["lane_change", "left_room_m", "right_room_m"]
    assert set(df.lane_change.unique()) <= {0, 1}
    assert np.allclose(np.diff(df.time_s.values), 0.01)


def test_example_listener_runs():
    from nlk.tools import sumo_example as example
    egos, offset = example.main(20.0)
    assert egos == ["ego"] and np.isfinite(offset) and abs(offset) < 1.5


def test_faults_hand_back_and_take_back(caplog):
    """Removed, jumped and late egos: handed back with one warning each (the reason as a
    HandbackReason), never a crash; the jumped one is taken back, the late one is taken over
    when it departs; the stopped one waits attached (no hand-back, no warning)."""
    from nlk.plugin.sumo import HandbackReason as R

    cfg = str(test_highway_files()["config"])
    libsumo.start(["sumo", "-c", cfg, "--no-step-log"])
    lid = None
    try:
        for i, v in enumerate(("a", "b", "c")):
            libsumo.vehicle.add(v, "highway", typeID="ego75", depart="0", departLane="0",
                                departPos=str(300 - 100 * i), departSpeed="max")
        # "late": blocked at insertion behind a vehicle standing at the start
        libsumo.vehicle.add("blocker", "highway", typeID="ego75", depart="0", departLane="0", departPos="0",
                            departSpeed="0")
        libsumo.vehicle.add("d", "highway", typeID="ego75", depart="0", departLane="0", departPos="0",
                            departSpeed="max")
        c = NLKController(libsumo, egos={"a": "balanced", "b": "cautious", "c": "aggressive", "d": "balanced"},
                          seed=1)
        lid = libsumo.addStepListener(c)
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            for k in range(400):
                libsumo.simulationStep()
                t = libsumo.simulation.getTime()
                if abs(t - 5.0) < 1e-6:
                    libsumo.vehicle.unsubscribe("a")  # libsumo 1.28 raises in simulationStep for a removed subscribed vehicle
                    libsumo.vehicle.remove("a")
                if abs(t - 8.0) < 1e-6:
                    libsumo.vehicle.setSpeed("b", 0.0)
                    libsumo.vehicle.setDecel("b", 50.0)
                    libsumo.vehicle.setEmergencyDecel("b", 50.0)
                if abs(t - 14.0) < 1e-6:
                    libsumo.vehicle.setSpeed("b", -1)
                if abs(t - 20.0) < 1e-6:
                    libsumo.vehicle.moveTo("c", "s03_0", 10.0)   # an outside jump

        def life(v):
            return [(e.kind, e.cause) for e in c.events if e.vehicle == v and e.kind != "lane_change"]

        assert life("a") == [("attach", None), ("handback", R.REMOVED)]
        assert life("b") == [("attach", None)]
        assert life("c") == [("attach", None), ("handback", R.JUMPED), ("retake", None)]
        assert life("d") == [("late", None), ("attach", None)]
        late = next(e.time_s for e in c.events if e.vehicle == "d" and e.kind == "late")
        taken = next(e.time_s for e in c.events if e.vehicle == "d" and e.kind == "attach")
        assert late < taken
        jumped = next(e for e in c.events if e.vehicle == "c" and e.kind == "handback")
        assert jumped.reason.startswith("SUMO position +") and jumped.time_s == pytest.approx(20.1)
        msgs = [r.getMessage() for r in caplog.records]
        for v in "acd":
            assert sum(f"vehicle {v}:" in m for m in msgs) == 1, (v, msgs)
        assert not any("vehicle b:" in m for m in msgs), msgs
        assert sorted(c.egos) == ["b", "c", "d"]
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()


def _fcd(path: Path, prefix="ego") -> dict:
    """(t, x, y, angle) rows of the vehicles whose id starts with ``prefix``, from an FCD file."""
    import xml.etree.ElementTree as ET
    tr = {}
    for _, el in ET.iterparse(path):
        if el.tag == "timestep":
            t = float(el.get("time"))
            for v in el:
                if v.get("id", "").startswith(prefix):
                    tr.setdefault(v.get("id"), []).append((t, float(v.get("x")), float(v.get("y")), float(v.get("angle"))))
            el.clear()
    return {k: np.array(v) for k, v in tr.items()}


def _lateral_jumps(x, y, yaw):
    """Lateral deviation (m, in the heading's frame) of each sample from the straight-line
    extrapolation of the two before it: a jump of the lateral position shows up whole."""
    p = np.c_[x, y]
    d2 = p[2:] - 2 * p[1:-1] + p[:-2]
    return -d2[:, 0] * np.sin(yaw[1:-1]) + d2[:, 1] * np.cos(yaw[1:-1])


def _run_ramp(tmp_path, extra_vehicles=""):
    cfg = ramp_network(tmp_path)
    if extra_vehicles:
        rou = tmp_path / "ramp.rou.xml"
        rou.write_text(rou.read_text().replace("</routes>", extra_vehicles + "</routes>"))
    err = tmp_path / "sumo-warnings.log"
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "--collision.action", "warn",
                   "--fcd-output", str(tmp_path / "fcd.xml"), "--error-log", str(err)])
    lid = None
    edges, collisions = {}, 0
    try:
        rec = LogRecorder(tmp_path / "logs", keep=True)
        c = NLKController(libsumo, recorder=rec, seed=2)        # egos chosen by <param key="nlk.profile">
        lid = libsumo.addStepListener(c)
        while libsumo.simulation.getMinExpectedNumber() > 0 and libsumo.simulation.getTime() < 150:
            libsumo.simulationStep()
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            for v in c.egos:
                edges.setdefault(v, set()).add(libsumo.vehicle.getRoadID(v))
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    return c, rec, edges, collisions, err.read_text(), _fcd(tmp_path / "fcd.xml")


def test_foreign_network_lane_changes(tmp_path):
    """3-lane motorway built by netconvert here: on-ramp with an acceleration lane, curve,
    side-road junction, off-ramp. SUMO's lane-change wishes (strategic, keep right, speed
    gain) are steered by the NLK driver: continuous, no collision, no emergency braking."""
    c, rec, edges, collisions, warnings, fcd = _run_ramp(tmp_path)
    assert "offramp" in edges["ego_exit"] and "offramp" in edges["ego_late"]
    assert "main3" in edges["ego_through"] and "main3" in edges["ego_merge"] and "accel" in edges["ego_merge"]
    kinds = [(e.vehicle, e.kind) for e in c.events]
    assert kinds.count(("ego_exit", "lane_change")) >= 2 and kinds.count(("ego_late", "lane_change")) >= 2
    assert ("ego_merge", "lane_change") in kinds
    assert not any(k == "handback" for _, k in kinds), c.events
    for v in ("ego_exit", "ego_through", "ego_merge", "ego_late"):
        assert (v, "arrived") in kinds
    # two changes in 320 m: shortened, yet no shorter than a person's
    late = [float(e.reason.split()[2]) for e in c.events if e.vehicle == "ego_late" and e.kind == "lane_change"]
    assert all(3.0 <= d < c.lane_change_s for d in late), late
    assert collisions == 0
    assert "emergency" not in warnings and "collision" not in warnings.lower() and "teleport" not in warnings, warnings
    for v, df in rec.frames().items():
        assert len(df.lane_index.unique()) >= 2
        jumps = _lateral_jumps(df.x_m.values[::10], df.y_m.values[::10], df.yaw_rad.values[::10])
        assert np.abs(jumps).max() < 0.2, v
    for v, a in fcd.items():      # what SUMO and the other vehicles see
        jumps = _lateral_jumps(a[:, 1], a[:, 2], np.deg2rad(90.0 - a[:, 3]))
        assert np.abs(jumps).max() < 0.2, v


def test_no_room_to_change_hands_back_once(tmp_path, caplog):
    """An ego that must cross two lanes in 120 m cannot do it like a person: SUMO's own
    lane-change model does it (one warning); NLK takes the vehicle back on the off-ramp."""
    rush = ('    <vehicle id="ego_rush" type="car" route="late_exit" depart="30" departLane="2" departPos="440" '
            'departSpeed="max">\n        <param key="nlk.profile" value="aggressive"/>\n    </vehicle>\n')
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        c, rec, edges, collisions, warnings, fcd = _run_ramp(tmp_path, rush)
    ev = [e for e in c.events if e.vehicle == "ego_rush"]
    kinds = [e.kind for e in ev]
    from nlk.plugin.sumo import HandbackReason
    handback = ev[kinds.index("handback")]
    assert kinds.count("handback") == 1 and handback.cause is HandbackReason.NO_ROOM
    assert handback.reason.startswith("no room to change lanes as a person would (")
    assert "retake" in kinds and kinds[-1] == "arrived"
    assert sum("vehicle ego_rush:" in r.getMessage() for r in caplog.records) == 1
    assert collisions == 0
    # the other egos are not disturbed
    assert not any(e.kind == "handback" for e in c.events if e.vehicle != "ego_rush")


def test_hot_calls_are_libsumo_s_own_and_answer_alike():
    """Under libsumo the per-ego calls are the compiled functions behind libsumo's Python
    wrappers, and they answer as the wrappers do; any other API object (here a wrapper around
    libsumo, as a user's logging shim would be) keeps its own functions."""
    from nlk.plugin.sumo.sumo_io import HOT_CALLS, hot_calls

    cfg = str(test_highway_files()["config"])
    libsumo.start(["sumo", "-c", cfg, "--no-step-log"])
    try:
        libsumo.vehicle.add("a", "highway", typeID="ego75", depart="0", departLane="0", departPos="50",
                            departSpeed="max")
        for _ in range(30):
            libsumo.simulationStep()
        hot = hot_calls(libsumo)
        for domain, name in HOT_CALLS:
            assert getattr(hot, name) is getattr(libsumo._libsumo, f"{domain}_{name}"), name
        assert hot.getLaneID("a") == libsumo.vehicle.getLaneID("a")
        assert hot.getLanePosition("a") == libsumo.vehicle.getLanePosition("a")
        assert hot.getSpeed("a") == libsumo.vehicle.getSpeed("a")
        assert hot.getLaneChangeState("a", 1) == libsumo.vehicle.getLaneChangeState("a", 1)
        assert hot.getSecureGap("a", 30.0, 25.0, 4.5, "a") == libsumo.vehicle.getSecureGap("a", 30.0, 25.0, 4.5, "a")
        lane = libsumo.vehicle.getLaneID("a")
        assert hot.getLastStepVehicleIDs(lane) == libsumo.lane.getLastStepVehicleIDs(lane) == ("a",)
        hot.setLateralLanePosition("a", 0.4)
        libsumo.simulationStep()
        lat_hot = libsumo.vehicle.getLateralLanePosition("a")
        libsumo.vehicle.setLateralLanePosition("a", 0.0)
        libsumo.simulationStep()
        libsumo.vehicle.setLateralLanePosition("a", 0.4)
        libsumo.simulationStep()
        assert lat_hot == libsumo.vehicle.getLateralLanePosition("a") and abs(lat_hot - 0.4) < 0.02
        with pytest.raises(libsumo.TraCIException):
            hot.getSpeed("no such vehicle")

        class Shim:
            __name__ = "libsumo"
            _libsumo = libsumo._libsumo
            vehicle, lane = libsumo.vehicle, libsumo.lane

        shim = hot_calls(Shim())
        assert shim.getSpeed is libsumo.vehicle.getSpeed
        assert shim.getLastStepVehicleIDs is libsumo.lane.getLastStepVehicleIDs
    finally:
        libsumo.close()


def test_wishes_read_in_one_pass_answer_as_one_by_one():
    """``WishReader.read`` (the egos' lane-change wishes in one pass of calls) gives each ego the
    (want, strategic, blocked) of ``WishReader.wish`` and forgets the same pending tactical
    wishes, on lanes with one, two or no neighbour and on a junction lane, for every state bit
    pattern that matters; the two-sided egos are left to ``wish`` and a second side is never
    asked after a want. Checked against a scripted state table (SUMO's own answers depend on
    the traffic of one step; the real calls are covered by the lane-change runs)."""
    import itertools
    import types

    from nlk.plugin.sumo import lane_change_policy as P
    from nlk.plugin.sumo.wishes import WishReader

    L, R, S, B, T = P.LCA_LEFT, P.LCA_RIGHT, P.LCA_STRATEGIC, P.LCA_BLOCKED, P.SECOND_STATE_BIT
    speed = 32          # a kept reason that is not strategic (LCA_SPEEDGAIN)
    pieces = [0, L, R, L | R, S, speed, B, T]
    patterns = sorted({sum(c) for n in range(4) for c in itertools.combinations(pieces, n)})
    states = [(a, b) for a in patterns for b in (0, T | L | speed, T | R | S, a | T)]
    neighbours = {"one_left": {1: "x"}, "one_right": {-1: "x"}, "both": {1: "x", -1: "y"}, "none": {}}
    lanes_of = list(neighbours) + [":junction_0"]
    rng = np.random.default_rng(5)
    n = 400
    lanes = [lanes_of[k] for k in rng.integers(0, len(lanes_of), n)]
    table = {(f"v{i}", d): states[rng.integers(0, len(states))] for i in range(n) for d in (1, -1)}
    asked = []

    def state(vid, direction):
        asked.append((vid, direction))
        return table[(vid, direction)]

    ids = [f"v{i}" for i in range(n)]
    net = types.SimpleNamespace(neighbour=lambda lane, d: neighbours.get(lane, {}).get(d))
    w = WishReader(net, types.SimpleNamespace(getLaneChangeState=state))
    since = np.where(rng.random(n) < 0.5, 3.0, np.nan)
    rows = sorted(rng.choice(n, 300, replace=False).tolist())
    read, forget = w.read(ids, rows, lanes, since)
    asked_batch, asked[:] = list(asked), []
    expect = {i: w.wish(ids[i], lanes[i]) for i in rows if lanes[i][:1] != ":"}
    got = {i: (w.wish(ids[i], lanes[i]) if read.get(i, 1) is None else read.get(i, (0, False, False)))
           for i in rows if lanes[i][:1] != ":"}
    assert got == expect
    wants = {i for i, f in expect.items() if f[0] or f[2]}
    assert wants <= set(read) and all(read[i] is None for i in set(read) - wants)
    assert all(lanes[i] == "both" for i, f in read.items() if f is None)
    pending = {i for i in rows if not np.isnan(since[i])}
    assert set(forget) == {i for i in pending if i in expect and not (expect[i][0] or expect[i][2])
                           and read.get(i, 0) is not None}
    # one call per single-sided ego, none on a junction or without a neighbour
    assert sorted(asked_batch) == sorted((ids[i], next(iter(neighbours[lanes[i]])))
                                         for i in rows if lanes[i] in ("one_left", "one_right"))
    # wish asks the right side only while the left gave no want
    for i in rows:
        if lanes[i] == "both":
            asked.clear()
            f = w.wish(ids[i], lanes[i])
            left = P.wish_towards(table[(ids[i], 1)], 1, L, P.NO_WISH)
            assert asked == ([(ids[i], 1)] if left[0] else [(ids[i], 1), (ids[i], -1)])
            assert f == (left if left[0] else P.wish_towards(table[(ids[i], -1)], -1, R, left))
    assert w.read(ids, rows, lanes, since) == (read, forget)       # again, from the judgements kept
    assert len(wants) > 20 and len(forget) > 10 and any(f[0] for f in expect.values())
    assert any(f[2] and not f[0] for f in expect.values())


def test_crossing_egos_are_the_changing_ones_before_their_crossing():
    """``GapJudge.crossing_egos`` (kept while a phase judges gaps) lists exactly the egos that are
    changing lanes and have not crossed the lane line yet, with the lane they are heading
    for, as the gap check's own filter did ego by ego."""
    import types

    from nlk.plugin.sumo.ego_table import EgoTable
    from nlk.plugin.sumo.gaps import GapJudge

    n = 12
    tab = EgoTable()
    chains = [object() for _ in range(n)]
    tab.append(n, ids=[f"e{k}" for k in range(n)], model_chain=chains,
               sumo_chain=[chains[k] if k % 4 == 0 else object() for k in range(n)],     # crossed where shared
               sumo_lane_id=[f"edge{k % 3}_{k % 2}" for k in range(n)], speed_mps=30.0, front_to_cg_m=2.0,
               model_lane_to_m=np.inf, sumo_line=0, sumo_lane_start_m=0.0, sumo_lane_factor=1.0, wish_after_s=0.0,
               change_dir=[1 if k % 2 == 0 else -1 for k in range(n)], changing=[k % 3 != 0 for k in range(n)])
    net = types.SimpleNamespace(neighbour=lambda lane, d: f"{lane}>{d}" if lane.endswith("_0") == (d > 0) else None)
    got = GapJudge(net, None, tab).crossing_egos()
    # changing: k % 3 != 0; crossed: k % 4 == 0; heading left from lane _0, right from _1
    assert got == [(k, f"e{k}", f"edge{k % 3}_{k % 2}>{1 if k % 2 == 0 else -1}") for k in (1, 2, 5, 7, 10, 11)]


def test_settings_are_one_frozen_record_shared_by_the_parts():
    """The controller's settings are read-only views of one frozen AdapterSettings, which its
    parts share; the constructor's defaults are that record's."""
    import dataclasses
    import inspect

    import traci

    from nlk.plugin.sumo.settings import AdapterSettings

    c = NLKController(traci, seed=7, lane_change_s=5.0, accept_headway_s=0.4, stop_speed_mps=0.2)
    assert (c.seed, c.lane_change_s, c.accept_headway_s, c.stop_speed) == (7, 5.0, 0.4, 0.2)
    assert c.lateral_tolerance_m == 0.01            # TraCI: each write is a round trip
    assert c.membership.settings is c.settings is c.anchoring.settings is c.lane_changes.settings
    assert c.gaps.headway_s == 0.4
    with pytest.raises(AttributeError):
        c.lane_change_s = 3.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.settings.lane_change_s = 3.0
    defaults = AdapterSettings()
    sig = inspect.signature(NLKController.__init__).parameters
    for f in dataclasses.fields(AdapterSettings):
        if f.name != "lateral_tolerance_m":
            assert sig[f.name].default == getattr(defaults, f.name), f.name


def _drive_body(tmp_path, width_m, length_m):
    """One aggressive ego "x" of a vType of that body on the test highway for 90 s; its log,
    sidecar and vehicle parameters."""
    import json

    cfg = test_highway_files()["config"]
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log"])
    lid = None
    try:
        libsumo.vehicletype.copy("ego75", "body")
        libsumo.vehicletype.setWidth("body", width_m)
        libsumo.vehicletype.setLength("body", length_m)
        libsumo.vehicle.add("x", "highway", typeID="body", depart="0", departLane="0", departPos="100",
                            departSpeed="max")
        rec = LogRecorder(tmp_path / "logs", keep=True)
        c = NLKController(libsumo, egos={"x": "aggressive"}, recorder=rec, seed=3)
        lid = libsumo.addStepListener(c)
        for _ in range(900):
            libsumo.simulationStep()
        vp, body = c.fleet.vehicle_params[0], float(c.table.body_width_m[0])
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    return rec.frames()["x"], json.loads((tmp_path / "logs" / "x.meta.json").read_text()), vp, body


def test_an_ego_drives_with_sumo_s_body(tmp_path):
    """An ego's body is SUMO's (its vType's width and length), not the profile's car: the same
    ego (same id, seed and noise) as a 2.5 m wide truck cuts the test highway's curves less than
    as a 1.8 m car, by about the half width it adds, its body reaching as far; the logs'
    sidecars and the model say so."""
    car, car_meta, car_vp, _ = _drive_body(tmp_path / "car", 1.8, 5.0)
    truck, meta, vp, body = _drive_body(tmp_path / "truck", 2.5, 12.0)
    assert (vp.width_m, vp.length_m, body) == (2.5, 12.0, 2.5) and car_vp.width_m == 1.8
    assert meta["vehicle"]["width_m"] == 2.5 and meta["vehicle"]["length_m"] == 12.0
    assert car_meta["vehicle"]["width_m"] == 1.8
    cut = {k: float(np.max(np.abs(df.lateral_offset_m))) for k, df in (("car", car), ("truck", truck))}
    assert cut["truck"] < cut["car"] - 0.2, cut      # the model with the profile's car: the same cut
    reach = {"car": cut["car"] + 0.9, "truck": cut["truck"] + 1.25}
    assert abs(reach["truck"] - reach["car"]) < 0.15, reach


def test_an_ego_creeping_to_the_end_of_its_acceleration_lane_is_merged_by_sumo(tmp_path):
    """A broken-down car stands at the end of the acceleration lane and stopped cars block the
    lane beside its last 80 m; the ego creeps up at walking pace. Once the room left is less
    than a person's lane change needs at that pace (its ramp of at least ``MIN_RAMP_M``), it is
    handed to SUMO (NO_ROOM), which merges it when the lane beside clears; NLK takes it back
    after. (Counting the time alone, at least 1 m/s, it would wait behind the car for good.)"""
    from nlk.plugin.fleet import MIN_RAMP_M
    from nlk.plugin.sumo import HandbackReason as R

    cfg = ramp_network(tmp_path)
    (tmp_path / "ramp.rou.xml").write_text(
        '<routes><vType id="car" vClass="passenger" sigma="0" maxSpeed="30"/>'
        '<route id="merge" edges="onramp accel curve main2 main3"/><route id="wall" edges="accel curve main2 main3"/>'
        '</routes>')
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "--collision.action", "warn", "--time-to-teleport", "-1"])
    lid = None
    try:
        end = libsumo.lane.getLength("accel_1")
        for k in range(8):      # a wall of stopped cars beside the last 80 m of the acceleration lane
            pos = end - 5.0 - 10.0 * k
            libsumo.vehicle.add(f"w{k}", "wall", typeID="car", depart="0", departLane="1", departPos=str(pos),
                                departSpeed="0")
            libsumo.vehicle.setStop(f"w{k}", "accel", pos=pos + 0.5, laneIndex=1, duration=150.0)
        libsumo.vehicle.add("broken", "wall", typeID="car", depart="0", departLane="0", departPos=str(end - 2.0),
                            departSpeed="0")
        libsumo.vehicle.setStop("broken", "accel", pos=end - 1.5, laneIndex=0, duration=150.0)
        libsumo.vehicle.add("ego", "merge", typeID="car", depart="0", departSpeed="max")
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=1)
        lid = libsumo.addStepListener(c)
        collisions, edges, at_handback = 0, set(), None
        for _ in range(3000):
            libsumo.simulationStep()
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            if "ego" not in libsumo.vehicle.getIDList():
                continue
            edges.add(libsumo.vehicle.getRoadID("ego"))
            if libsumo.vehicle.getLaneID("ego") == "accel_0" and libsumo.vehicle.getLanePosition("ego") > 120.0:
                libsumo.vehicle.setMaxSpeed("ego", 1.0)        # creeping up to the car
            elif libsumo.vehicle.getRoadID("ego") != "accel":
                libsumo.vehicle.setMaxSpeed("ego", 30.0)
            if at_handback is None and any(e.vehicle == "ego" and e.kind == "handback" for e in c.events):
                at_handback = (libsumo.vehicle.getSpeed("ego"), end - libsumo.vehicle.getLanePosition("ego"))
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    life = [(e.kind, e.cause) for e in c.events if e.vehicle == "ego" and e.kind != "lane_change"]
    assert life[:2] == [("attach", None), ("handback", R.NO_ROOM)], life
    speed, room = at_handback
    assert speed <= 1.05 and 5.0 < room < MIN_RAMP_M + 2.0, at_handback    # creeping, short of the car
    assert ("retake", None) in life and ("arrived", None) in life, life
    assert "main3" in edges and collisions == 0


@contextmanager
def _on_the_test_highway():
    """libsumo running the test highway with collisions warned; yields ``listen(controller)``,
    which adds a step listener. The listeners are removed and SUMO closed on the way out."""
    libsumo.start(["sumo", "-c", str(test_highway_files()["config"]), "--no-step-log", "--collision.action", "warn"])
    lids = []
    try:
        yield lambda listener: lids.append(libsumo.addStepListener(listener))
    finally:
        for lid in lids:
            libsumo.removeStepListener(lid)
        libsumo.close()


def _beside_a_car_moving_over(clear: bool, seed: int = 6, over_s: float = 10.0, hold: bool = True):
    """An ego (lane 0 of the test highway) and a SUMO car on lane 1 drive abreast at 25 m/s;
    from 5 s on the car moves over, ``over_s`` later its right side is 1.1 m over the line.
    ``hold``: the placement holds the body at the bounds beside. Returns the smallest lateral
    gap between their bodies while abreast (m), the collisions and the controller."""
    from nlk.plugin.sumo import controller as ctl

    if not hold:
        ctl.beside_hold_m = lambda offset_m, low_m, high_m, held_m, dt_s: np.zeros(np.shape(offset_m))
    try:
        with _on_the_test_highway() as listen:
            V = libsumo.vehicle
            V.add("car", "highway", typeID="ego75", depart="0", departLane="1", departPos="102", departSpeed="25")
            V.add("ego", "highway", typeID="ego75", depart="0", departLane="0", departPos="100", departSpeed="25")
            for v in ("car", "ego"):
                V.setMaxSpeed(v, 25.0)
            V.setLaneChangeMode("car", 0)
            c = NLKController(libsumo, egos={"ego": "balanced"}, seed=seed)
            if not clear:
                c.lane_changes.keep_clear_of_neighbours = lambda *a: None
            listen(c)
            half = 0.5 * libsumo.lane.getWidth("s00_0")
            gap, collisions = np.inf, 0
            for k in range(400):
                t = 0.1 * k
                V.setLateralLanePosition("car", -2.2 * min(max((t - 5.0) / over_s, 0.0), 1.0))
                libsumo.simulationStep()
                collisions += libsumo.simulation.getCollidingVehiclesNumber()
                if V.getRoadID("ego") == V.getRoadID("car") and abs(V.getLanePosition("car") - V.getLanePosition("ego")) < 5.0:
                    gap = min(gap, (2 * half + V.getLateralLanePosition("car") - 0.9) - (V.getLateralLanePosition("ego") + 0.9))
    finally:
        ctl.beside_hold_m = P.beside_hold_m
    return gap, collisions, c


def test_the_placement_holds_the_gap_where_the_driver_lags():
    """The same car moves over in 2 s (1.1 m/s): the driver's aim keeps the gap, but its
    steering lags behind. The placement holds the body SUMO has within 0.25 m of the gap's
    bound at the last glance (the car moves 0.28 m between glances): here 0.24 m kept; without
    the hold the bodies overlap (-0.04 m)."""
    gap, collisions, c = _beside_a_car_moving_over(True, over_s=2.0)
    assert gap > 0.2 and collisions == 0, gap
    assert c.counters["beside_holds"] > 0
    gap_without, _, _ = _beside_a_car_moving_over(True, over_s=2.0, hold=False)
    assert gap_without < 0.0, (gap_without, gap)


def test_an_ego_shies_away_from_a_car_moving_over_beside_it():
    """A SUMO car beside the ego moves over until its body is 1.1 m over the line: the ego keeps
    most of SUMO's lateral gap (minGapLat 0.6 m) to it, as SUMO's vehicles do and a person
    would, and drives on beside it; the same ego without the rule keeps its own path and the
    car comes within centimetres of it (here, seed 6: they touch)."""
    gap, collisions, c = _beside_a_car_moving_over(True)
    assert gap > 0.3 and collisions == 0, gap
    assert c.counters["neighbour_caps"] > 0
    gap_without, collisions_without, _ = _beside_a_car_moving_over(False)
    assert gap_without < 0.1 and collisions_without > 0, (gap_without, collisions_without)



def _behind_a_car_leaning_over(rule: bool):
    """An ego (lane 0 of the test highway, 25 m/s) comes up on a slow SUMO car (8 m/s, lane 1)
    whose right side is 1.7 m over the line: in the 4 m lane beside it the ego cannot keep
    SUMO's lateral gap (0.6 m). ``rule``: it is slowed where squeezed. Returns the smallest
    gap between their bodies while abreast (m), the collisions, whether the ego got past the
    car, and the controller."""
    with _on_the_test_highway() as listen:
        V = libsumo.vehicle
        V.add("car", "highway", typeID="ego75", depart="0", departLane="1", departPos="160", departSpeed="8")
        V.add("ego", "highway", typeID="ego75", depart="0", departLane="0", departPos="100", departSpeed="25")
        V.setMaxSpeed("car", 8.0)
        V.setMaxSpeed("ego", 25.0)
        V.setLaneChangeMode("car", 0)
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=6)
        if not rule:
            c.lane_changes._slow_where_squeezed = lambda *a: None
        listen(c)
        gap, collisions, passed = np.inf, 0, False
        for _ in range(400):
            V.setLateralLanePosition("car", -2.8)
            libsumo.simulationStep()
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            if V.getRoadID("ego") == V.getRoadID("car"):
                ahead = V.getLanePosition("car") - V.getLanePosition("ego")
                passed = passed or ahead < -5.0
                if abs(ahead) < 5.0:
                    gap = min(gap, (4.0 + V.getLateralLanePosition("car") - 0.9) - (V.getLateralLanePosition("ego") + 0.9))
    return gap, collisions, passed, c


def test_a_squeezed_ego_slows_rather_than_pass_too_close():
    """A car leans so far into the ego's lane that no place in it keeps SUMO's lateral gap:
    the ego is slowed to the car's speed and stays beside it at 0.59 m (a person who cannot
    pass brakes rather than scrape; on the Berlin ring's weaving section such egos drove on
    into the cars leaning over in a jam). Without the rule it passes at 16.7 m/s, 0.37 m from it."""
    gap, collisions, passed, c = _behind_a_car_leaning_over(True)
    assert not passed and collisions == 0 and gap > 0.5, (gap, passed)
    assert c.counters["squeeze_slowdowns"] > 0
    gap_without, _, passed_without, _ = _behind_a_car_leaning_over(False)
    assert passed_without and gap_without < 0.45, (gap_without, passed_without)


def _passed_within_the_lane(clear: bool, seed: int = 6):
    """A narrow ego (1.0 m, at 25 m/s) comes up behind a narrow SUMO car (20 m/s) that keeps
    1.1 m left of the centre of the same lane: SUMO's sub-lane model then passes it within the
    lane. Returns the smallest lateral gap between their bodies while abreast (m; inf if never
    abreast), the collisions, whether the ego got past the car, and the controller."""
    with _on_the_test_highway() as listen:
        V = libsumo.vehicle
        V.add("car", "highway", typeID="ego75", depart="0", departLane="0", departPos="160", departSpeed="20")
        V.add("ego", "highway", typeID="ego75", depart="0", departLane="0", departPos="100", departSpeed="25")
        for v, vmax in (("car", 20.0), ("ego", 25.0)):
            V.setWidth(v, 1.0)
            V.setMaxSpeed(v, vmax)
            V.setLaneChangeMode(v, 0)
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=seed)
        if not clear:
            c.lane_changes.keep_clear_of_neighbours = lambda *a: None
        listen(c)
        gap, collisions, passed = np.inf, 0, False
        for k in range(300):
            V.setLateralLanePosition("car", 1.1 * min(0.05 * k, 1.0))
            libsumo.simulationStep()
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            if V.getLaneID("ego") == V.getLaneID("car"):
                ahead = V.getLanePosition("car") - V.getLanePosition("ego")
                passed = passed or ahead < -5.0
                if abs(ahead) < 5.0:
                    gap = min(gap, (V.getLateralLanePosition("car") - 0.5) - (V.getLateralLanePosition("ego") + 0.5))
    return gap, collisions, passed, c


def test_an_ego_keeps_clear_of_a_car_it_passes_within_its_lane():
    """In the sub-lane model SUMO passes a car that keeps to one side of the ego's own lane
    without a lane change: the ego keeps most of SUMO's lateral gap (minGapLat 0.6 m) to it
    while abreast, as from a car on the lane beside; without the rule it passes within
    centimetres (here, seed 6: 0.02 m)."""
    gap, collisions, passed, c = _passed_within_the_lane(True)
    assert passed and gap > 0.45 and collisions == 0, (passed, gap)
    assert c.counters["neighbour_caps"] > 0
    gap_without, _, _, _ = _passed_within_the_lane(False)
    assert gap_without < 0.2, gap_without

def _split_drive(tmp_path):
    """An ego on the right lane of a 2-lane road where a lane is added on the right (its lane
    splits: straight on, or onto the new lane), its route leaving by an exit from that new
    lane; its lanes and the controller's events."""
    import subprocess

    from nlk.networks.build import netconvert_path

    (tmp_path / "s.nod.xml").write_text(
        '<nodes><node id="A" x="0" y="0"/><node id="B" x="500" y="0"/><node id="C" x="1000" y="0"/>'
        '<node id="D" x="1600" y="0"/><node id="E" x="1400" y="-200"/></nodes>')
    (tmp_path / "s.edg.xml").write_text(
        '<edges><edge id="ab" from="A" to="B" numLanes="2" speed="25"/><edge id="bc" from="B" to="C" numLanes="3" '
        'speed="25"/><edge id="cd" from="C" to="D" numLanes="2" speed="25"/><edge id="ce" from="C" to="E" '
        'numLanes="1" speed="25"/></edges>')
    (tmp_path / "s.con.xml").write_text(
        '<connections><connection from="ab" to="bc" fromLane="0" toLane="0"/><connection from="ab" to="bc" '
        'fromLane="0" toLane="1"/><connection from="ab" to="bc" fromLane="1" toLane="2"/><connection from="bc" '
        'to="ce" fromLane="0" toLane="0"/><connection from="bc" to="cd" fromLane="1" toLane="0"/><connection '
        'from="bc" to="cd" fromLane="2" toLane="1"/></connections>')
    (tmp_path / "s.rou.xml").write_text(
        '<routes><vType id="car" sigma="0"/><route id="exit" edges="ab bc ce"/><vehicle id="ego" type="car" '
        'route="exit" depart="0" departLane="0" departSpeed="max"/></routes>')
    subprocess.run([netconvert_path(), "-n", "s.nod.xml", "-e", "s.edg.xml", "-x", "s.con.xml", "-o", "s.net.xml"],
                   cwd=tmp_path, check=True, capture_output=True)
    (tmp_path / "s.sumocfg").write_text(
        '<configuration><input><net-file value="s.net.xml"/><route-files value="s.rou.xml"/></input><time>'
        '<step-length value="0.1"/></time><processing><lateral-resolution value="0.25"/></processing></configuration>')
    libsumo.start(["sumo", "-c", str(tmp_path / "s.sumocfg"), "--no-step-log"])
    lid = None
    try:
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=1)
        lid = libsumo.addStepListener(c)
        lanes = []
        while libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()
            if "ego" in libsumo.vehicle.getIDList():
                lane = libsumo.vehicle.getLaneID("ego")
                if not lanes or lanes[-1] != lane:
                    lanes.append(lane)
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    return lanes, [(e.kind, e.cause) for e in c.events if e.vehicle == "ego"]


def test_where_a_lane_splits_the_ego_follows_the_lane_sumo_takes(tmp_path, monkeypatch):
    """SUMO takes a vehicle through a split onto the lane its route needs (its best lanes), not
    the straight-on one: the ego's lane sequence goes the same way, so it is neither handed back
    (on a lane its sequence lacks) nor pulled across by a lane change SUMO seems to make. (The
    junction lane onto the added lane shifts it 3.2 m sideways within 8 m: a jog, driven through.)"""
    from nlk.plugin.sumo import HandbackReason as R

    (tmp_path / "with").mkdir()
    lanes, life = _split_drive(tmp_path / "with")
    assert lanes == ["ab_0", ":B_0_0", "bc_0", ":C_0_0", "ce_0"]
    assert life == [("attach", None), ("jog", None), ("arrived", None)], life
    # following the straight-on lane instead: handed back on SUMO's junction lane
    import nlk.plugin.sumo.membership as M
    import nlk.plugin.sumo.anchoring as A
    import nlk.plugin.sumo.lane_changes as LC
    for mod in (M, A, LC):
        monkeypatch.setattr(mod, "continuation", lambda best, lane: frozenset())
    (tmp_path / "without").mkdir()
    _, life = _split_drive(tmp_path / "without")
    assert ("handback", R.LANE_NOT_IN_SEQUENCE) in life, life


def test_an_ego_is_taken_over_once_sumo_has_its_body_inside_its_lane(tmp_path):
    """A car departs with its body over the line to the next lane (``departPosLat`` 1.2 m in a
    3.2 m lane; on the wheel's ramp network SUMO merges egos that way before they are taken
    back). It is not taken over there, where its log would start with a lane departure and the
    model with a swerve back: NLK waits, quietly, until SUMO has drawn its body inside the lane."""
    from sumo_nets import plain_network

    cfg = plain_network(
        tmp_path, "wide",
        '<node id="A" x="0" y="0"/><node id="B" x="2000" y="0"/>',
        '<edge id="ab" from="A" to="B" numLanes="2" speed="25"/>',
        '<vType id="car" lcStrategic="0" lcSpeedGain="0" lcKeepRight="0" maxSpeedLat="0.5"/>'
        '<route id="r" edges="ab"/>'
        '<vehicle id="ego" type="car" route="r" depart="0" departSpeed="max" departLane="0" departPosLat="1.2"/>',
        step_length_s=0.1)
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log"])
    lid = None
    try:
        rec = LogRecorder(tmp_path / "logs", keep=True)
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=1, recorder=rec)
        lid = libsumo.addStepListener(c)
        lat = []
        for _ in range(300):
            libsumo.simulationStep()
            lat.append(libsumo.vehicle.getLateralLanePosition("ego"))
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    assert lat[0] > 1.0                                  # it departed with its body 0.3 m over the line
    attach = [e for e in c.events if e.vehicle == "ego" and e.kind in ("attach", "retake")]
    assert [e.kind for e in attach] == ["attach"] and attach[0].time_s > 0.5, c.events
    assert not [e for e in c.events if e.kind == "handback"], c.events
    assert c.counters["deferred_over_line"] > 0
    log = rec.frames()["ego"]
    inside = 3.2 / 2 - 1.8 / 2
    assert abs(log.lateral_offset_m.iloc[0]) <= inside + 0.05, log.lateral_offset_m.iloc[:3]
    assert np.abs(log.lateral_offset_m).max() <= inside + 0.05


def _past_a_queue_after_the_junction(ahead: bool, seed: int = 6):
    """An ego on the left lane of the test highway's first edge (25 m/s) comes up to the next
    edge, where a 2.5 m wide SUMO vehicle creeps (2 m/s) 12 m after the junction on the right
    lane, 1.5 m left of its lane's centre (its body 0.25 m over the line). ``ahead``: the ego
    judges the lane beside the one it is about to enter. Returns the smallest lateral gap
    between their bodies while abreast (m), the collisions and the controller."""
    with _on_the_test_highway() as listen:
        V = libsumo.vehicle
        V.add("slow", "highway", typeID="ego75", depart="0", departLane="0", departPos="30", departSpeed="0")
        V.add("ego", "highway", typeID="ego75", depart="0", departLane="1", departPos="250", departSpeed="25")
        V.setLaneChangeMode("slow", 0)
        V.setWidth("slow", 2.5)
        V.setMaxSpeed("ego", 25.0)
        V.setSpeed("ego", 25.0)
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=seed)
        if not ahead:
            c.lane_changes._judged_lanes = lambda i, lane, p, v: [] if lane[:1] == ":" else [(lane, 0.0)]
        listen(c)
        half = 0.5 * libsumo.lane.getWidth("s01_0")
        gap, collisions = np.inf, 0
        for k in range(200):
            libsumo.simulationStep()
            if k == 0:
                V.moveTo("slow", "s01_0", 12.0)
                V.setSpeed("slow", 2.0)
            V.setLateralLanePosition("slow", 1.5)
            collisions += libsumo.simulation.getCollidingVehiclesNumber()
            if V.getRoadID("ego") == V.getRoadID("slow") and abs(V.getLanePosition("slow") - V.getLanePosition("ego")) < 5.0:
                gap = min(gap, (2 * half + V.getLateralLanePosition("ego") - 0.9) - (V.getLateralLanePosition("slow") + 1.25))
    return gap, collisions, c


def test_an_ego_judges_the_lane_beside_the_one_it_enters():
    """A queue on the lane beside the next edge's lane is beside the ego within a second of the
    junction: the ego keeps SUMO's lateral gap to it from before the junction (here 0.64 m of
    0.6 m), where judging only its own edge's lanes left it 0.45 m (on the Berlin ring, egos
    braked at 9 m/s^2 for a queue leaning over just after junction 27474176)."""
    gap, collisions, _ = _past_a_queue_after_the_junction(True)
    assert gap > 0.55 and collisions == 0, gap
    gap_without, _, _ = _past_a_queue_after_the_junction(False)
    assert gap_without < gap - 0.1, (gap_without, gap)
