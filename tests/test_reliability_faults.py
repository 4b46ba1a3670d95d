"""Reliability (issue 5): faults injected into SUMO runs, and numerical safety.

Each test drives a few egos with a real libsumo (one simulation at a time, always closed),
injects one fault, and checks: the run goes on (no exception), nothing non-finite is ever
passed to SUMO, and the fault is reported once per vehicle (one ``nlk.sumo`` warning, one
handback event) or absorbed without any report. Faults already covered by
tests/test_sumo_controller.py (ego removed after unsubscribing, ego stopped by setSpeed(0),
late insertion, a moveTo jump, lane changes on the ramp network, step lengths 0.01-0.1 s) are
not repeated here.
"""

from __future__ import annotations

import logging
import math
import subprocess
import threading
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

libsumo = pytest.importorskip("libsumo")

from sumo_nets import plain_network, ramp_network
from nlk.plugin.logs import read_log  # noqa: E402
from nlk.networks import test_highway_files  # noqa: E402
from nlk.plugin.sumo import HandbackReason, LogRecorder, NLKController  # noqa: E402
from conftest import run_nlk

DATA = Path(__file__).parent / "data"
V75 = 33.528


class _Guarded:
    """An api module whose vehicle setters record any non-finite number they are given."""

    def __init__(self, mod):
        self._mod = mod
        self.bad: list = []
        self.vehicle = _GuardedVehicle(mod.vehicle, self.bad)

    def __getattr__(self, name):
        return getattr(self._mod, name)


class _GuardedVehicle:
    def __init__(self, v, bad):
        self._v, self._bad = v, bad
        self.calls = None          # a list: record every setter call (name, args)

    def __getattr__(self, name):
        f = getattr(self._v, name)
        if not name.startswith(("set", "move", "change", "slow")):
            return f

        def guarded(*a, **k):
            if self.calls is not None:
                self.calls.append((name, a))
            for x in list(a[1:]) + list(k.values()):
                if isinstance(x, (float, np.floating)) and not math.isfinite(x):
                    self._bad.append((name, a, k))
            return f(*a, **k)
        return guarded


def _warnings_per_vehicle(caplog) -> Counter:
    c = Counter()
    for r in caplog.records:
        if r.levelno >= logging.WARNING and r.name == "nlk.sumo":
            m = r.getMessage()
            if m.startswith("NLK: vehicle "):
                c[m.split()[2].rstrip(":")] += 1
    return c


def _kinds(ctrl, vid):
    return [e.kind for e in ctrl.events if e.vehicle == vid]


def _life(ctrl, vid):
    """(kind, cause) of the vehicle's events other than lane changes."""
    return [(e.kind, e.cause) for e in ctrl.events if e.vehicle == vid and e.kind != "lane_change"]


class _Sim:
    """libsumo on a config, egos steered by NLK, with a guarded api; always closed."""

    def __init__(self, cfg, extra=(), egos=None, recorder=None, seed=1, **kw):
        libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "--collision.action", "warn", *extra])
        self.lid = None
        try:
            self.api = _Guarded(libsumo)
            self.ctrl = NLKController(self.api, egos=egos, recorder=recorder, seed=seed, **kw)
            self.lid = libsumo.addStepListener(self.ctrl)
        except BaseException:
            libsumo.close()
            raise

    def step_until(self, t_end, each=None):
        while libsumo.simulation.getTime() < t_end - 1e-9:
            libsumo.simulationStep()
            if each is not None:
                each(libsumo.simulation.getTime())

    def close(self):
        try:
            self.ctrl.close()
        finally:
            if self.lid is not None:
                libsumo.removeStepListener(self.lid)
            libsumo.close()


def _highway(**kw):
    return _Sim(test_highway_files()["config"], **kw)


def _add_egos(ids, pos=(400.0, 250.0, 100.0), lane=0):
    for v, p in zip(ids, pos):
        libsumo.vehicle.add(v, "highway", typeID="ego75", depart="0", departLane=str(lane), departPos=str(p),
                            departSpeed="max")


# ------------------------------------------------------------------------------ numerical safety

def test_nan_state_is_handed_back_once_and_the_run_goes_on(tmp_path, caplog):
    """One ego's model state is set to NaN mid-run: it is handed back to SUMO with one warning,
    nothing non-finite reaches SUMO, the other egos drive on, and every log stays readable."""
    rec = LogRecorder(tmp_path / "logs")
    sim = _highway(egos={"a": "balanced", "b": "cautious", "c": "aggressive"}, recorder=rec)
    try:
        _add_egos(("a", "b", "c"))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            sim.step_until(10.0)
            assert sorted(sim.ctrl.egos) == ["a", "b", "c"]
            i = sim.ctrl.egos.index("b")
            sim.ctrl.fleet.vehicle.y_m[i] = np.nan       # the fault
            sim.step_until(30.0)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert sim.api.bad == [], sim.api.bad[:3]
    # handed back once for the fault, taken back a second later with a fresh model state
    assert _life(ctrl, "b") == [("attach", None), ("handback", HandbackReason.MODEL_FAULT), ("retake", None)]
    assert sorted(ctrl.egos) == ["a", "b", "c"]
    assert _warnings_per_vehicle(caplog) == Counter({"b": 1})
    for f in sorted((tmp_path / "logs").glob("*.csv")):
        log = read_log(f)
        assert np.isfinite(log.column("y_m")).all()




def test_ego_that_leaves_its_lane_is_handed_back_not_written_off_the_road(caplog):
    """A model vehicle 5 m beside its lane (a turn it could not take): handed back once with
    the offset in the warning, and no offset beyond max(lane width, 3 m) ever reaches SUMO."""
    sim = _highway(egos={"a": "balanced", "b": "cautious"})
    try:
        _add_egos(("a", "b"))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            sim.step_until(8.0)
            i = sim.ctrl.egos.index("b")
            h = sim.ctrl.fleet.vehicle.yaw_rad[i]
            sim.ctrl.fleet.vehicle.x_m[i] -= 5.0 * np.sin(h)       # 5 m to the left, same heading
            sim.ctrl.fleet.vehicle.y_m[i] += 5.0 * np.cos(h)
            sim.api.vehicle.calls = []
            sim.step_until(9.0)
        ctrl = sim.ctrl
    finally:
        sim.close()
    placed = [c[1][1] for c in sim.api.vehicle.calls if c[0] == "setLateralLanePosition"]
    assert placed and max(abs(d) for d in placed) < 4.0
    ev = [e for e in ctrl.events if e.vehicle == "b" and e.kind == "handback"]
    assert len(ev) == 1 and ev[0].reason.startswith("left its lane (+5.") and "4.0 m lane" in ev[0].reason
    assert ev[0].cause is HandbackReason.LEFT_LANE
    assert _warnings_per_vehicle(caplog) == Counter({"b": 1})
    assert "a" in ctrl.egos


@pytest.mark.parametrize("step", [0.1, 0.01])
def test_insane_state_is_handed_back_at_the_next_step(step):
    """A finite but insane model state: handed back at the next SUMO step, never placed in SUMO."""
    sim = _highway(egos={"a": "balanced", "b": "cautious"}, extra=["--step-length", str(step)])
    try:
        _add_egos(("a", "b"))
        sim.step_until(8.0)
        i = sim.ctrl.egos.index("b")
        sim.ctrl.fleet.vehicle.yaw_rate_radps[i] = 50.0
        sim.ctrl.fleet.vehicle.beta_rad[i] = 1.0
        sim.api.vehicle.calls = []
        sim.step_until(8.0 + step + 1e-6)
        ctrl = sim.ctrl
    finally:
        sim.close()
    placed = [c for c in sim.api.vehicle.calls if c[0] == "setLateralLanePosition" and c[1][0] == "b"]
    assert "b" not in ctrl.egos and not placed, placed
    assert _life(ctrl, "b") == [("attach", None), ("handback", HandbackReason.MODEL_FAULT)]
    assert ctrl.egos == ["a"]


# ------------------------------------------------------------------------------ removal, teleports

def test_ego_removed_without_unsubscribe(caplog):
    """A script removes an ego (libsumo, no unsubscribe): handed back once, the other drives on.

    libsumo 1.28 raises in the next ``simulationStep`` after a vehicle with a subscription is
    removed (upstream, also without NLK); the controller reads egos with getters under
    libsumo, so there is no vehicle subscription to trip over."""
    sim = _highway(egos={"a": "balanced", "b": "cautious"})
    try:
        _add_egos(("a", "b"))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            sim.step_until(5.0)
            libsumo.vehicle.remove("a")                   # another client removes it
            sim.step_until(12.0)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert _life(ctrl, "a") == [("attach", None), ("handback", HandbackReason.REMOVED)]
    assert ctrl.egos == ["b"]
    assert _warnings_per_vehicle(caplog) == Counter({"a": 1})


def test_ego_removed_by_a_second_traci_client(caplog):
    """Two TraCI clients: the second removes an ego between two steps of the first (which runs NLK)."""
    import traci

    from nlk.tools.run import sumo_binary

    port = _free_port()
    cfg = str(test_highway_files()["config"])
    proc = subprocess.Popen([sumo_binary(), "-c", cfg, "--no-step-log", "--num-clients", "2",
                             "--remote-port", str(port)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    watchdog = threading.Timer(120.0, proc.kill)      # never hang the suite
    watchdog.start()
    err = []

    def other():
        try:
            c = traci.connect(port=port, numRetries=100)
            c.setOrder(2)
            while c.simulation.getTime() < 12.0 - 1e-9:
                if abs(c.simulation.getTime() - 5.0) < 1e-6:
                    c.vehicle.remove("a")
                c.simulationStep()
            c.close()
        except Exception as e:  # noqa: BLE001
            err.append(e)

    th = threading.Thread(target=other, daemon=True)
    th.start()
    try:
        traci.init(port=port, numRetries=100, label="nlk_main")
        main = traci.getConnection("nlk_main")
        main.setOrder(1)
        for v, p in zip(("a", "b"), (300.0, 150.0)):
            main.vehicle.add(v, "highway", typeID="ego75", depart="0", departLane="0", departPos=str(p),
                             departSpeed="max")
        ctrl = NLKController(main, egos={"a": "balanced", "b": "cautious"}, seed=1)
        main.addStepListener(ctrl)
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            while main.simulation.getTime() < 12.0 - 1e-9:
                main.simulationStep()
        main.close()
    finally:
        th.join(30)
        watchdog.cancel()
        if proc.poll() is None:
            proc.kill()
        proc.wait(30)
    assert not err, err
    assert _life(ctrl, "a") == [("attach", None), ("handback", HandbackReason.REMOVED)]
    assert ctrl.egos == ["b"]
    assert _warnings_per_vehicle(caplog) == Counter({"a": 1})


def _free_port():
    import socket
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def test_ego_moved_far_away_by_movetoxy(caplog):
    """moveToXY 5 km ahead (keepRoute): handed back once, taken back, drives on."""
    sim = _highway(egos={"a": "balanced", "b": "cautious"})
    try:
        _add_egos(("a", "b"))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            sim.step_until(6.0)
            x, y = libsumo.simulation.convert2D("s10", 100.0, 0)
            libsumo.vehicle.moveToXY("a", "s10", 0, x, y, keepRoute=1)
            sim.step_until(12.0)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert sim.api.bad == []
    assert _life(ctrl, "a") == [("attach", None), ("handback", HandbackReason.JUMPED), ("retake", None)], ctrl.events
    assert "a" in ctrl.egos
    assert _warnings_per_vehicle(caplog)["a"] == 1 and _warnings_per_vehicle(caplog)["b"] == 0


def _both_lanes_blocked(t_stop, hold_s):
    """Two leaders ahead of the egos, one per lane, stop at ``t_stop`` for ``hold_s`` seconds."""
    state = {}

    def each(t):
        if abs(t - t_stop) < 1e-6:
            for v in ("lead0", "lead1"):
                libsumo.vehicle.setSpeed(v, 0.0)
            state["stopped"] = t
        if "stopped" in state and abs(t - (t_stop + hold_s)) < 1e-6:
            for v in ("lead0", "lead1"):
                libsumo.vehicle.setSpeed(v, -1)
    return each


def _add_leaders(stop_s=None):
    """Two lane-wide leaders on s01 (one per lane); with ``stop_s`` they make a stop there of that length."""
    edges = list(libsumo.route.getEdges("highway"))
    libsumo.route.add("from_s01", edges[1:])
    for lane in (0, 1):
        libsumo.vehicle.add(f"lead{lane}", "from_s01", typeID="ego75", depart="0", departLane=str(lane),
                            departPos="100", departSpeed="max")
        libsumo.vehicle.setWidth(f"lead{lane}", 3.9)   # no room beside it (sublane model)
        libsumo.vehicle.setLaneChangeMode(f"lead{lane}", 0)   # abreast, on their lanes: a wall
        if stop_s:
            libsumo.vehicle.setStop(f"lead{lane}", "s01", pos=300.0, laneIndex=lane, duration=stop_s)


def test_sumo_teleports_an_ego_stuck_in_a_jam(caplog):
    """Both lanes blocked by stops, SUMO teleports the waiting ego (--time-to-teleport 10): it
    waits attached, is handed back once (teleported), taken back once it moves."""
    sim = _highway(egos={"a": "balanced"}, extra=["--time-to-teleport", "10"])
    teleported = []
    try:
        _add_leaders(stop_s=200.0)      # a blocking stop on both lanes: the ego waits behind it
        _add_egos(("a",), pos=(100.0,))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            def each(t):
                teleported.extend(v for v in libsumo.simulation.getStartingTeleportIDList() if v == "a")
            sim.step_until(90.0, each)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert teleported, "the scenario did not make SUMO teleport the ego"
    # waiting behind the stops is no hand-back; the teleport is one; taken back once it moves
    assert _life(ctrl, "a") == [("attach", None), ("handback", HandbackReason.TELEPORTED), ("retake", None)], \
        ctrl.events
    assert ctrl.egos == ["a"]
    assert _warnings_per_vehicle(caplog)["a"] == 1


def test_jam_stops_the_ego_for_three_minutes(caplog):
    """Leaders stop on both lanes for 180 s: the ego waits behind them attached (never handed
    back), its steering wheel and offset still, then drives on from the state it stopped in (no
    swerve); no teleport, no collision, nothing non-finite to SUMO."""
    sim = _highway(egos={"a": "aggressive"}, extra=["--time-to-teleport", "-1"])
    collisions = 0
    rows = []
    try:
        _add_leaders()
        _add_egos(("a",), pos=(400.0,))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            block = _both_lanes_blocked(8.0, 180.0)

            def each(t):
                nonlocal collisions
                block(t)
                collisions += libsumo.simulation.getCollidingVehiclesNumber()
                ctrl = sim.ctrl
                if "a" in ctrl.table.ids:
                    i = ctrl.table.ids.index("a")
                    rows.append((t, libsumo.vehicle.getSpeed("a"), float(ctrl.fleet.steering_wheel_deg[i]),
                                 libsumo.vehicle.getLateralLanePosition("a")))
            sim.step_until(220.0, each)
            speed = libsumo.vehicle.getSpeed("a")
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert sim.api.bad == [] and collisions == 0
    assert _life(ctrl, "a") == [("attach", None)], ctrl.events
    assert ctrl.egos == ["a"]
    t, v, sw, lat = np.array(rows).T
    still = v < ctrl.settings.stop_speed_mps
    assert still.sum() * libsumo_step_s(t) > 150.0           # it really stood for minutes, steered by NLK
    stood = np.flatnonzero(still)
    assert np.ptp(sw[stood[0]:stood[-1] + 1][still[stood[0]:stood[-1] + 1]]) < 1e-9     # the wheel held
    assert np.ptp(lat[stood[0]:stood[-1] + 1][still[stood[0]:stood[-1] + 1]]) < 0.01
    after = slice(stood[-1] + 1, stood[-1] + 101)             # the first 10 s after it moved again
    # a driver that kept steering while it stood (its integral and noises running) winds the
    # wheel by 20-30 deg in three minutes and swerves by about a metre when it moves off
    assert np.max(np.abs(sw[after])) < 10.0, sw[after]
    assert np.max(np.abs(lat[after] - lat[stood[-1]])) < 0.6, lat[after]
    assert speed > 10.0
    assert _warnings_per_vehicle(caplog).get("a", 0) == 0


def libsumo_step_s(t) -> float:
    """The step length of a run from its times (s)."""
    return float(np.median(np.diff(t)))


# ------------------------------------------------------------------------------ the road changes under the ego

def test_lane_closed_ahead(caplog):
    """Lane 0 of s02 is closed to passenger cars while the ego drives on lane 0 of s01: the ego
    changes to the open lane steered by NLK (SUMO's strategic wish, with room for a person's
    change), is never handed back; the run goes on; no collision."""
    sim = _highway(egos={"a": "balanced"})
    lanes, collisions = set(), 0
    try:
        _add_egos(("a",), pos=(200.0,))
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            sim.step_until(3.0)
            libsumo.lane.setDisallowed("s02_0", ["passenger"])

            def each(t):
                nonlocal collisions
                collisions += libsumo.simulation.getCollidingVehiclesNumber()
                if "a" in libsumo.vehicle.getIDList():
                    lanes.add(libsumo.vehicle.getLaneID("a"))
            sim.step_until(60.0, each)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert sim.api.bad == [] and collisions == 0
    assert "s02_0" not in lanes and "s02_1" in lanes
    assert ctrl.egos == ["a"]
    assert _warnings_per_vehicle(caplog)["a"] == 0
    changes = [e for e in ctrl.events if e.vehicle == "a" and e.kind == "lane_change"]
    assert _kinds(ctrl, "a")[0] == "attach" and "handback" not in _kinds(ctrl, "a")
    assert changes and changes[0].reason.startswith("left") and changes[0].time_s < 10.0, ctrl.events


@pytest.mark.parametrize("how", ["changeTarget", "setRoute"])
def test_route_changed_mid_run(tmp_path, caplog, how):
    """ego_through is re-routed to the off-ramp while on the acceleration section: it leaves by
    the off-ramp (its keep-right change steered by NLK had put it on the exit's lane), is never
    handed back, and arrives."""
    cfg = ramp_network(tmp_path)
    sim = _Sim(cfg, seed=2)
    edges, collisions = set(), 0
    try:
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            def each(t):
                nonlocal collisions
                collisions += libsumo.simulation.getCollidingVehiclesNumber()
                if "ego_through" in libsumo.vehicle.getIDList():
                    road = libsumo.vehicle.getRoadID("ego_through")
                    edges.add(road)
                    if road == "accel" and "changed" not in edges:
                        edges.add("changed")
                        if how == "changeTarget":
                            libsumo.vehicle.changeTarget("ego_through", "offramp")
                        else:
                            libsumo.vehicle.setRoute("ego_through", ["accel", "curve", "main2", "offramp"])
            sim.step_until(150.0, each)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert "changed" in edges and "offramp" in edges and "main3" not in edges
    assert sim.api.bad == [] and collisions == 0
    k = _kinds(ctrl, "ego_through")
    assert k[0] == "attach" and k[-1] == "arrived" and "handback" not in k and "lane_change" in k, ctrl.events
    assert _warnings_per_vehicle(caplog)["ego_through"] == 0


# ------------------------------------------------------------------------------ step lengths

def _alone(tmp, step, dist=1500.0, profile="aggressive", seed=3):
    cfg = test_highway_files()["config"]
    rec = LogRecorder(tmp / f"s{step}", keep=True)
    sim = _Sim(cfg, extra=["--step-length", str(step)], egos={"ego": profile}, recorder=rec, seed=seed)
    try:
        libsumo.vehicletype.copy("ego75", "egoc")
        libsumo.vehicletype.setImperfection("egoc", 0.0)
        libsumo.vehicle.add("ego", "highway", typeID="egoc", depart="0", departLane="0", departPos="20",
                            departSpeed="max")
        while True:
            libsumo.simulationStep()
            if "ego" in libsumo.vehicle.getIDList():
                libsumo.vehicle.setSpeed("ego", V75)
            c = sim.ctrl
            if not c.egos or c.fleet.s_m[0] + c.table.base_m[0] > dist:
                break
        events = list(sim.ctrl.events)
    finally:
        sim.close()
    return rec.frames()["ego"], events, sim.api.bad


def test_step_length_one_second_runs_and_agrees_with_fine_steps(tmp_path):
    """SUMO steps of 0.01, 0.1 and 1.0 s: all run without a handback, and the 100 Hz logs agree
    (lateral offset at equal distance, RMS < 5 cm)."""
    runs = {step: _alone(tmp_path, step) for step in (0.01, 0.1, 1.0)}
    for step, (df, events, bad) in runs.items():
        assert bad == [] and [e.kind for e in events] == ["attach"], (step, events)
        assert np.allclose(np.diff(df.time_s.values), 0.01)
    ref = runs[0.01][0]
    for step in (0.1, 1.0):
        d = runs[step][0]
        s = np.linspace(max(d.s_m.iloc[0], ref.s_m.iloc[0]), min(d.s_m.iloc[-1], ref.s_m.iloc[-1]), 3000)
        rms = np.sqrt(np.mean((np.interp(s, d.s_m, d.lateral_offset_m) - np.interp(s, ref.s_m, ref.lateral_offset_m)) ** 2))
        assert rms < 0.05, (step, rms)


# ------------------------------------------------------------------------------ foreign networks

def _straight_net(tmp: Path, width: float, name: str) -> Path:
    """A straight 3 km two-lane road (netconvert) with an NLK ego and light traffic, as a .sumocfg."""
    return plain_network(
        tmp, name, '<node id="a" x="0" y="0"/><node id="b" x="1500" y="0"/><node id="c" x="3000" y="0"/>',
        f'<edge id="e1" from="a" to="b" numLanes="2" speed="33.5" width="{width}"/>'
        f'<edge id="e2" from="b" to="c" numLanes="2" speed="33.5" width="{width}"/>',
        '<vType id="car" vClass="passenger" sigma="0" maxSpeed="30" width="1.8"/>'
        '<route id="r" edges="e1 e2"/>'
        '<flow id="bg" type="car" route="r" begin="0" end="60" vehsPerHour="300" departSpeed="max"/>'
        '<vehicle id="ego" type="car" route="r" depart="2" departLane="0" departSpeed="max">'
        '<param key="nlk.profile" value="balanced"/></vehicle>', step_length_s=0.1)




def test_straight_road_network_with_nlk_run(tmp_path):
    """`nlk run` on a netconvert'ed straight road: runs, steers the ego end to end, no warning."""
    cfg = _straight_net(tmp_path, 3.5, "straight")
    r = run_nlk("run", cfg, "--out", tmp_path / "o", "--no-progress", "--duration", "120", cwd=tmp_path)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "NLK: vehicle" not in r.stderr, r.stderr
    log = read_log(tmp_path / "o" / "ego.csv")
    assert log.duration_s > 80
    d = log.column("lateral_offset_m")
    assert np.isfinite(d).all() and np.abs(d).max() < 0.5 * 3.5 - 0.9 + 0.3
    assert (tmp_path / "o" / "summary.csv").stat().st_size > 0


def test_lanes_narrower_than_the_car(tmp_path, caplog):
    """1.5 m lanes for a 1.8 m car: the run goes on; the ego is steered end to end (it cannot
    stay inside its lane: nor can a SUMO car), never handed back; nothing non-finite to SUMO;
    its log is readable."""
    cfg = _straight_net(tmp_path, 1.5, "narrow")
    rec = LogRecorder(tmp_path / "logs")
    sim = _Sim(cfg, recorder=rec, seed=4)
    seen = False
    try:
        with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
            def each(t):
                nonlocal seen
                seen = seen or "ego" in libsumo.vehicle.getIDList()
            sim.step_until(100.0, each)
        ctrl = sim.ctrl
    finally:
        sim.close()
    assert seen and sim.api.bad == []
    assert _kinds(ctrl, "ego") == ["attach"] and ctrl.egos == ["ego"], ctrl.events     # (3 km at 30 m/s: > 98 s)
    assert _warnings_per_vehicle(caplog)["ego"] == 0
    for f in (tmp_path / "logs").glob("*.csv"):
        assert np.isfinite(read_log(f).column("lateral_offset_m")).all()
