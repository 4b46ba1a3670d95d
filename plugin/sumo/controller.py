"""NLKController: NLK driver profiles steer SUMO ego vehicles every SUMO step.

Split of work (research notes section 6): SUMO owns the longitudinal position, the speed
and the lane-change decisions; the NLK :class:`~nlk.plugin.fleet.Fleet` owns the lateral
offset, heading error, yaw rate and sideslip. Each SUMO step (as a step listener):

1. membership: departed vehicles that are egos are placed in the Fleet in steady state at
   SUMO's position; arrived, teleporting, removed, stopped and unfollowable egos are handed
   back to SUMO's own lateral model (one warning per vehicle) and taken back when they can be;
2. read lane, lane position and speed of all egos (subscriptions);
3. step the Fleet at its internal 100 Hz for ``step_length / 0.01`` sub-steps at SUMO's speed;
4. re-anchor: shift each model vehicle along its line so its front bumper sits at SUMO's
   lane position (keeping lateral offset and heading error);
5. lane changes SUMO wants (its lane-change model runs with its own execution switched off;
   its wishes are read at ``intent_hz`` per vehicle) are driven by the NLK driver
   (:meth:`Fleet.change_line`): tactical wishes after they persist 0.3 s, strategic ones (the
   route needs another lane) at once, over ``lane_change_s`` or less when the distance left
   on the lane demands it; with no room for a change of ``min_lane_change_s`` the vehicle is
   handed to SUMO's own lane-change model (one warning) and taken back on its route's lane.
   A change starts only when the gaps on the target lane are acceptable now and at the
   crossing, and is aborted (steered back) when they close before it (``accept_headway_s``).
   The SUMO lane is switched (``moveTo``) when the vehicle's front crosses into the new lane;
6. write the lateral offset of the front bumper with ``setLateralLanePosition``.

Lane lines are continued with :meth:`Fleet.switch_line` (same lane, a line reaching further);
each line carries the drivable room beside the lane (same-direction neighbour lanes, see
:meth:`LaneNetwork.clearances`), so preferred paths cut across a lane line only into a lane.

All per-vehicle model work is array code; the only Python loops are the thin loops over
SUMO getters/setters that libsumo requires.
"""

from __future__ import annotations

import logging
import math
import sys
import time
import types
import zlib
from collections import deque
from itertools import compress, repeat
from operator import getitem, is_, itemgetter, methodcaller, ne
from dataclasses import dataclass

import numpy as np

from .. import kernel
from ..fleet import Fleet, _rows_kept
from ..profiles import load_profile
from ..road import RoadLines
from .frames import front_to_cg_m, model_to_sumo, sumo_to_model
from .lanes import LaneNetwork

log = logging.getLogger("nlk.sumo")

PARAM_KEY = "nlk.profile"
# traci constants (same values in libsumo)
_VAR_LANE_ID, _VAR_LANEPOSITION, _VAR_SPEED = 0x51, 0x56, 0x40
_VAR_DEPARTED, _VAR_ARRIVED, _VAR_TELEPORT_START = 0x74, 0x7A, 0x76
_LCA_LEFT, _LCA_RIGHT = 2, 4
_LCA_STRATEGIC = 8
_LCA_REASONS = 8 | 16 | 32 | 64  # strategic, cooperative, speed gain, keep right
_LCA_BLOCKED = 268459520
_LCA_TRACI = 512
# gap acceptance (times SUMO's secure gap): a lane change starts with 15 % more, and goes on
# (is not aborted, crosses the lane line) with at least 90 %: SUMO's Krauss follower brakes
# harder than its comfortable deceleration only below about that at 0.1 s steps
_START_GAP_FACTOR = 1.15
_GO_GAP_FACTOR = 0.9
#: Fractional part of the golden ratio: spreads the egos' glance phases evenly.
_GOLDEN = 0.6180339887498949
#: An ego whose SUMO position is further than this from its model's along the lane is handed
#: back (SUMO moved it: a jump the driver cannot have made) (m).
MAX_SHIFT_M = 5.0
#: Whether a lane id is a junction-internal lane's (``":..."``), as a C-level call for ``map``.
_IS_JUNCTION = methodcaller("startswith", ":")
_FIRST, _SECOND = itemgetter(0), itemgetter(1)
#: An ego whose front is further than max(lane width, this) from its lane centre has left it (m).
LEFT_LANE_MIN_M = 3.0
# per-ego arrays of the controller, parallel to the fleet
_PER_EGO = ("_j", "_sj", "_base", "_f2cg", "_changing", "_lc_dir", "_urgent", "_cooldown", "_intent_since",
            "speed_mps", "_sline", "_sstart", "_sfac", "_jlo", "_jhi", "_written", "_room_until")


@dataclass
class Event:
    time_s: float
    vehicle: str
    kind: str      # attach, handback, retake, arrived, late, lane_change
    reason: str = ""   # handback: why; lane_change: "left in 6.0 s", "right in 4.2 s", "by SUMO"


#: The calls made for every ego and step (or glance), bound by :func:`hot_calls`.
HOT_CALLS = (("vehicle", "getLaneID"), ("vehicle", "getLanePosition"), ("vehicle", "getSpeed"),
             ("vehicle", "setLateralLanePosition"), ("vehicle", "getLaneChangeState"),
             ("vehicle", "getSecureGap"), ("lane", "getLastStepVehicleIDs"))


def hot_calls(api) -> types.SimpleNamespace:
    """The per-ego calls of :data:`HOT_CALLS`, as ``getLaneID``, ``setLateralLanePosition``, ...

    Under libsumo each ``libsumo.vehicle.getLaneID`` is a Python function that only passes its
    arguments on to the compiled ``libsumo._libsumo.vehicle_getLaneID``; the compiled one is
    bound here directly, which saves a Python call (about 0.06 µs, a quarter of the call) on
    each of the 4-5 calls per ego and step. Any other API (TraCI, a wrapper around libsumo, a
    test's stand-in) keeps its own functions. ``tests/test_sumo_controller.py`` checks that both
    give the same answers.
    """
    lib = getattr(api, "_libsumo", None) if api is sys.modules.get("libsumo") else None
    out = {}
    for domain, name in HOT_CALLS:
        direct = getattr(lib, f"{domain}_{name}", None)
        out[name] = direct if callable(direct) else getattr(getattr(api, domain), name)
    return types.SimpleNamespace(**out)


def _api_module(api):
    if api is not None:
        return api
    import libsumo
    try:
        if libsumo.simulation.isLoaded():
            return libsumo
    except Exception:  # pragma: no cover - libsumo without simulation
        pass
    import traci
    return traci


try:  # a real traci.StepListener subclass, so traci's addStepListener accepts it
    from traci import StepListener as _Base
except Exception:  # pragma: no cover
    _Base = object


class NLKController(_Base):
    """Attach NLK driver profiles to SUMO ego vehicles and steer them each SUMO step.

    Parameters
    ----------
    api : module, optional
        ``libsumo`` or ``traci`` (or a traci connection); default: libsumo if it has a
        simulation loaded, else traci.
    egos : mapping of vehicle id to profile, or sequence of ids, optional
        Vehicles to steer (when they depart); a sequence uses ``profiles`` in turn.
    profiles : sequence of str or Profile
        Profiles for ``egos`` given as ids and for ``ego_share`` (built-in names or JSON paths).
    ego_share : float
        Fraction of all other departing vehicles to steer too (chosen by a hash of
        (seed, id), so reproducible).
    use_params : bool
        Steer vehicles whose vehicle or vType has ``<param key="nlk.profile" value=.../>``.
    seed : int
        Run seed (each vehicle's noise stream depends only on (seed, id)).
    lane_change_s : float
        Duration over which the driver steers into a new lane (s); shorter for a strategic
        change (the route needs another lane) when the distance left demands it.
    min_lane_change_s : float
        Shortest lane change a person would make (s); with less room the vehicle is handed to
        SUMO's own lane-change model (one warning) and taken back on a lane of its route.
    intent_hz : float
        How often each ego's lane-change wishes are read from SUMO (Hz, staggered over the egos).
    accept_headway_s : float
        Gap acceptance: a lane change starts only while the gaps to the vehicles ahead and
        behind on the target lane, now and when the front will cross the lane line (at
        constant speeds), are at least 1.15 times (SUMO's secure gap of the car-following
        model plus this headway (s) times the speed of the rear vehicle of the pair), and goes
        on while 0.9 times that holds until the crossing; a gap that closes earlier aborts the
        change (the driver steers back). A driver whose route needs the change and who has a
        car beside-ahead slows down a little to drop in behind it.
    lateral_tolerance_m : float, optional
        Write the lateral offset to SUMO only when it changed by at least this much (m);
        default 0 with libsumo (every step), 0.01 with TraCI (each write is a round trip).
    recorder : object, optional
        Receives 100 Hz log blocks (see :class:`nlk.plugin.sumo.recorder.LogRecorder`).
    """

    def __init__(self, api=None, egos=None, profiles=("balanced",), ego_share: float = 0.0,
                 use_params: bool = True, seed: int = 0, lane_change_s: float = 6.0,
                 min_lane_change_s: float = 3.0, intent_hz: float = 4.0, accept_headway_s: float = 0.0,
                 lateral_tolerance_m=None,
                 stop_speed_mps: float = 0.5, resume_speed_mps: float = 3.0, recorder=None,
                 dt_s: float = 0.01) -> None:
        self.api = _api_module(api)
        kernel.threads()                # a bad NLK_THREADS is refused before SUMO runs
        # libsumo: egos are read with getters; TraCI (and look-alikes): with subscriptions
        self._getters = getattr(self.api, "__name__", "") == "libsumo"
        self._hot = hot_calls(self.api)
        self.seed = int(seed)
        self.dt_s = float(dt_s)
        self._profile_cache: dict = {}
        self.profiles = [self._profile(p) for p in profiles]
        if egos is None:
            self.wanted: dict = {}
        elif isinstance(egos, dict):
            self.wanted = {str(k): self._profile(v) for k, v in egos.items()}
        else:
            self.wanted = {str(v): self.profiles[i % len(self.profiles)] for i, v in enumerate(egos)}
        self.ego_share = float(ego_share)
        self.use_params = bool(use_params)
        self.lane_change_s = float(lane_change_s)
        self.min_lane_change_s = float(min_lane_change_s)
        self.intent_hz = float(intent_hz)
        self.accept_headway_s = float(accept_headway_s)
        self._gap_range_m = 200.0
        # this step's lane positions (m) and speeds (m/s) of the egos read, as lists, and the
        # row of each ego id in them (rebuilt when the ids change, not every step)
        self._pos_l: list = []
        self._spd_l: list = []
        self._row: dict = {}
        self._row_ids: list | None = None
        self._row_len = -1
        self._occupied: dict = {}       # this step's [(id, lane position)] per lane, as asked
        self._vinfo_cache: dict = {}    # id -> (length, minGap, decel), dropped on arrival
        self._watch_every = 1
        if lateral_tolerance_m is None:
            lateral_tolerance_m = 0.0 if self._getters else 0.01
        self.lateral_tolerance_m = float(lateral_tolerance_m)
        self._intent_rate = 1.0
        self._persist_s = 0.3
        self._sides: dict = {}
        self._movers: list | None = None    # see _crossing_egos
        self._wish_plan: dict = {}      # lane -> (direction, 0 left / 1 right) of its one neighbour, or ()
        self._judged: dict = {}         # SUMO lane-change state -> (left, right), see _judge
        self.stop_speed = float(stop_speed_mps)
        self.resume_speed = float(resume_speed_mps)
        self.recorder = recorder
        self.lines = RoadLines(1.0)
        self.net = LaneNetwork(self.api, self.lines)
        self.fleet: Fleet | None = None
        self.ids: list[str] = []
        self._n = 0
        self._t_model = None
        self.events: list[Event] = []
        self._warned: set = set()
        self._handed: dict = {}      # id -> (profile, reason, retry time)
        self._decided: dict = {}     # id -> profile or None (not an ego)
        self._lcmode: dict = {}
        self._subscribed = False
        self.counters = {"steps": 0, "substeps": 0, "lane_changes": 0, "lane_changes_aborted": 0,
                         "wall_update_s": 0.0, "wall_core_s": 0.0}
        # per-ego state (parallel to fleet order)
        self._chain: list = []       # chain the model keeps (fleet.line)
        self._schain: list = []      # chain of the lane SUMO has the vehicle on
        self._j = np.zeros(0, int)
        self._sj = np.zeros(0, int)
        self._base = np.zeros(0)
        self._f2cg = np.zeros(0)
        self._changing = np.zeros(0, bool)
        self._lc_dir = np.zeros(0, int)
        self._urgent = np.zeros(0, bool)
        self._cooldown = np.zeros(0)
        self._intent_since = np.full(0, np.nan)
        self._room_until = np.zeros(0)   # until when a slow-down to make room runs (s)
        self.speed_mps = np.zeros(0)   # SUMO speed of each ego over the current step (m/s)
        self._slane: list = []       # SUMO lane id at the last read
        self._sline = np.zeros(0, int)   # line, start and length factor of that lane in _schain
        self._sstart = np.zeros(0)
        self._sfac = np.zeros(0)
        self._jlo = np.zeros(0)          # arc-length range of lane _j on the model's line
        self._jhi = np.zeros(0)
        self._written = np.zeros(0)      # lateral offset last written to SUMO (m)
        self._requests: dict = {}
        self._phases = np.zeros(0)     # glance phases by row (see _glance_due)
        self._moved: list = []
        self.last = {}

    # ------------------------------------------------------------------ public API
    def step(self, t=0):
        """Step-listener entry point (libsumo passes 0 as ``t``: the time is read from SUMO)."""
        t0 = time.perf_counter()
        self.update()
        self.counters["wall_update_s"] += time.perf_counter() - t0
        return True

    def timing_reset(self) -> None:
        """Zero the wall-time counters (``wall_update_s``: whole update, ``wall_core_s``: Fleet.step)."""
        self.counters["wall_update_s"] = self.counters["wall_core_s"] = 0.0

    def attach(self, veh_id: str, profile="balanced") -> None:
        """Steer ``veh_id`` (now, if it is in the network, else when it departs)."""
        self.wanted[str(veh_id)] = self._profile(profile)
        self._decided.pop(str(veh_id), None)
        if str(veh_id) in self.api.vehicle.getIDList():
            self._attach([str(veh_id)], [self.wanted[str(veh_id)]], self.api.simulation.getTime())

    def request_lane_change(self, veh_id: str, direction: int) -> None:
        """Ask the NLK driver of ``veh_id`` to change one lane left (+1) or right (-1)."""
        self._requests[str(veh_id)] = int(np.sign(direction))

    @property
    def egos(self) -> list[str]:
        """Ids of the vehicles NLK steers now, in fleet order."""
        return list(self.ids)

    def close(self) -> None:
        """Flush and close the recorder (call before closing SUMO)."""
        if self.recorder is not None:
            self.recorder.close(self)

    # ------------------------------------------------------------------ helpers
    def _profile(self, spec):
        key = spec if isinstance(spec, str) else id(spec)
        p = self._profile_cache.get(key)
        if p is None:
            p = self._profile_cache[key] = load_profile(spec)
        return p

    def _warn_once(self, vid: str, msg: str) -> None:
        if vid not in self._warned:
            self._warned.add(vid)
            log.warning("NLK: vehicle %s: %s", vid, msg)
        else:
            log.debug("NLK: vehicle %s: %s", vid, msg)

    def _ego_profile(self, vid: str):
        if vid in self._decided:
            return self._decided[vid]
        prof = self.wanted.get(vid)
        V = self.api.vehicle
        if prof is None and self.use_params:
            spec = V.getParameter(vid, PARAM_KEY)
            if not spec:
                spec = self.api.vehicletype.getParameter(V.getTypeID(vid), PARAM_KEY)
            if spec:
                try:
                    prof = self._profile(spec)
                except Exception as exc:
                    self._warn_once(vid, f"profile {spec!r} cannot be loaded ({exc}); left to SUMO")
        if prof is None and self.ego_share > 0 and self.profiles:
            h = zlib.crc32(f"{self.seed}:{vid}".encode()) / 2 ** 32
            if h < self.ego_share:
                prof = self.profiles[zlib.crc32(vid.encode()) % len(self.profiles)]
        self._decided[vid] = prof
        return prof

    def _subscribe_sim(self) -> None:
        self.api.simulation.subscribe([_VAR_DEPARTED, _VAR_ARRIVED, _VAR_TELEPORT_START])
        self._subscribed = True
        try:
            dt = float(self.api.simulation.getDeltaT())
        except Exception:  # pragma: no cover
            dt = 0.1
        # glances per SUMO step and vehicle (each vehicle glances whenever its count passes
        # a whole number: exactly intent_hz on average, also when 1 / (intent_hz dt) is not
        # a whole number of steps)
        self._intent_rate = min(self.intent_hz * dt, 1.0) if self.intent_hz > 0 else 1.0
        # gaps of running lane changes are watched at about 10 Hz
        self._watch_every = max(1, int(round(0.1 / dt)))

    # ------------------------------------------------------------------ main update
    def update(self) -> None:
        api = self.api
        t = float(api.simulation.getTime())
        if not self._subscribed:
            self._subscribe_sim()
            departed = list(api.vehicle.getIDList())
            arrived, teleport = [], []
        else:
            r = api.simulation.getSubscriptionResults()
            departed, arrived, teleport = r.get(_VAR_DEPARTED, ()), r.get(_VAR_ARRIVED, ()), r.get(_VAR_TELEPORT_START, ())
        self.counters["steps"] += 1
        # --- leaving egos
        if self._n and (arrived or teleport):
            idx = {v: i for i, v in enumerate(self.ids)}
            gone = []
            for v in arrived:
                if v in idx:
                    gone.append((idx[v], "arrived"))
            for v in teleport:
                if v in idx:
                    gone.append((idx[v], "teleported by SUMO"))
            if gone:
                self._handback([g[0] for g in gone], [g[1] for g in gone], t)
        for v in arrived:
            self._handed.pop(v, None)
            self._vinfo_cache.pop(v, None)
        # --- read and advance existing egos
        if self._n:
            self._advance(t)
        self._t_model = t
        # --- new egos and retakes
        new_ids, new_prof = [], []
        for v in departed:
            p = self._ego_profile(v)
            if p is not None and v not in self._handed:
                new_ids.append(v)
                new_prof.append(p)
        if self._handed and self.counters["steps"] % 10 == 0:
            self._retake(t, new_ids, new_prof)
        if new_ids:
            self._attach(new_ids, new_prof, t)
        if self.wanted and self.counters["steps"] % 10 == 0:
            self._check_late(t)

    # ------------------------------------------------------------------ reading
    def _read(self, ids):
        """Lane id, lane position and speed of ``ids``, and the rows of those SUMO no longer
        knows (removed by another client). Under libsumo each is a getter call (cheaper than a
        vehicle subscription, which costs SUMO work every step and, in libsumo 1.28, makes the
        next step raise when another script removes the vehicle); under TraCI one subscription
        read (a socket round trip per getter would be far dearer)."""
        self._occupied = {}
        missing = []
        if self._getters:
            hot = self._hot
            try:
                lanes = list(map(hot.getLaneID, ids))
                pos_l = list(map(hot.getLanePosition, ids))
                spd_l = list(map(hot.getSpeed, ids))
            except Exception:
                lanes, pos_l, spd_l = [], [], []
                for i, v in enumerate(ids):
                    try:
                        ln, p, sp = hot.getLaneID(v), hot.getLanePosition(v), hot.getSpeed(v)
                    except Exception:
                        ln, p, sp = "", 0.0, 0.0
                        missing.append(i)
                    lanes.append(ln)
                    pos_l.append(p)
                    spd_l.append(sp)
        else:
            res = self.api.vehicle.getAllSubscriptionResults()
            try:
                rs = [res[v] for v in ids]
            except KeyError:
                rs = [res.get(v) for v in ids]
                missing = [i for i, r in enumerate(rs) if r is None]
                empty = {_VAR_LANE_ID: "", _VAR_LANEPOSITION: 0.0, _VAR_SPEED: 0.0}
                rs = [empty if r is None else r for r in rs]
            lanes = [r[_VAR_LANE_ID] for r in rs]
            pos_l = [r[_VAR_LANEPOSITION] for r in rs]
            spd_l = [r[_VAR_SPEED] for r in rs]
        # the egos' positions and speeds of this step, for the gap checks (no further call)
        self._pos_l, self._spd_l = pos_l, spd_l
        if ids is not self._row_ids or len(ids) != self._row_len:
            # (the list is kept, so its identity cannot pass to another; attaching extends it)
            self._row = {vid: k for k, vid in enumerate(ids)}
            self._row_ids, self._row_len = ids, len(ids)
        if missing:
            gone = set(missing)
            self._row = {vid: k for k, vid in enumerate(ids) if k not in gone}
            self._row_ids = None        # (this step's only)
        return lanes, np.array(pos_l, float), np.array(spd_l, float), missing

    def _drop(self, rows, reasons, t, lanes, *arrays):
        """Hand back the egos at ``rows`` (indices into this step's arrays, with one reason
        each) and return ``lanes`` and ``arrays`` without them, or None when no ego is left."""
        self._handback(rows, reasons, t)
        if not self._n:
            return None
        keep = _rows_kept(len(lanes), rows)
        return ([lanes[i] for i in keep], *(a[keep] for a in arrays))

    def _hand_back_sick(self, sick, lanes, pos, v, t):
        """Hand back egos whose model state is not finite or not sane; returns the kept rows."""
        bad = np.flatnonzero(sick).tolist()
        self._handback(bad, ["model state not finite or not sane (a fault in the model)"] * len(bad), t)
        keep = np.flatnonzero(~sick)
        return [lanes[i] for i in keep], pos[keep], v[keep]

    def _sync_s(self, i: int) -> None:
        """Cache the line, start and length factor of ego i's SUMO lane (after _schain/_sj change)."""
        ch, j = self._schain[i], self._sj[i]
        self._sline[i], self._sstart[i], self._sfac[i] = ch.line, ch.starts[j], ch.factors[j]

    def _sync_j(self, i: int) -> None:
        """Cache the arc-length range of the lane ego i's model is on (after _chain/_j change)."""
        ch, j = self._chain[i], self._j[i]
        self._jlo[i] = ch.starts[j] if j > 0 else -np.inf
        self._jhi[i] = ch.starts[j + 1] if j + 1 < len(ch.starts) else np.inf

    def _advance(self, t: float) -> None:
        fleet = self.fleet
        lanes, pos, v, missing = self._read(self.ids)
        if missing:
            kept = self._drop(missing, ["removed from the simulation (by another client?)"] * len(missing), t,
                              lanes, pos, v)
            if kept is None:
                return
            lanes, pos, v = kept
            fleet = self.fleet
        slow = v < self.stop_speed
        if slow.any():
            bad = np.flatnonzero(slow).tolist()
            kept = self._drop(bad, [f"stopped (speed {v[i]:.2f} m/s)" for i in bad], t, lanes, pos, v)
            if kept is None:
                return
            lanes, pos, v = kept
            fleet = self.fleet
        # 0) a model state that is not finite or not sane (a fault) is never placed: the
        # kernel checks it before and after its steps
        # 1) 100 Hz sub-steps from the model's time to SUMO's time
        self.speed_mps = v.copy()
        nsub = max(int(round((t - self._t_model) / self.dt_s)) if self._t_model is not None else 0, 0)
        rec = self.recorder
        t0 = self._t_model
        w0 = time.perf_counter()
        if rec is None:
            ok = fleet.advance(v, nsub, health=True)
        else:       # recorded 100 Hz rows: a sick ego is handed back before its first row
            sick = ~fleet.healthy()
            if sick.any():
                lanes, pos, v = self._hand_back_sick(sick, lanes, pos, v, t)
                if not self._n:
                    return
                fleet = self.fleet
            for k in range(nsub):
                fleet.step(v)
                rec.collect(self, t0 + (k + 1) * self.dt_s)
            ok = fleet.healthy()
        self.counters["wall_core_s"] += time.perf_counter() - w0
        self.counters["substeps"] += nsub
        if not ok.all():
            lanes, pos, v = self._hand_back_sick(~ok, lanes, pos, v, t)
            if not self._n:
                return
            fleet = self.fleet
        # 2) where SUMO has the vehicles: arc length of the front on the SUMO lane's line
        if lanes != self._slane:
            lost, lost_why = [], []
            before = self._slane
            for i in compress(range(len(lanes)), map(ne, lanes, before)):     # (the few changed)
                ln, old = lanes[i], before[i]
                self._written[i] = np.nan       # on a new lane: write the offset again
                j = self._schain[i].pos.get(ln, -1)
                if j < 0:
                    sch = self._schain[i]
                    turn = sch.tight_turn
                    if turn and (ln == turn or (old == sch.lanes[-1] and
                                                self.net.lane(ln).edge != self.net.lane(old).edge)):
                        # on the turn its lane sequence stops before, or already past it (a short
                        # turn can be crossed within one SUMO step)
                        lost.append(i)
                        lost_why.append(f"junction turn {turn!r} of {sch.tight_turn_radius_m:.0f} m radius "
                                        f"(tighter than the driver model previews)")
                        continue
                    # SUMO moved it to another lane: its own lane change, a TraCI request, moveTo
                    if not self._sumo_lane_change(i, ln, t):
                        lost.append(i)
                        lost_why.append(f"on lane {ln!r}, which its lane sequence does not contain")
                    continue
                self._sj[i] = j
                self._sync_s(i)
            self._slane = list(lanes)
            if lost:
                kept = self._drop(lost, lost_why, t, lanes, pos, v)
                if kept is None:
                    return
                lanes, pos, v = kept
                fleet = self.fleet
        sline = self._sline
        s_sumo = self._sstart + pos * self._sfac
        # 3) re-anchor the model's longitudinal position to SUMO's: move the model along its
        # line by the shift (mm to cm), keeping d and the heading error
        shift, d_front = fleet.move_front_to(sline, s_sumo, self._f2cg, MAX_SHIFT_M)
        if not (np.abs(shift) <= MAX_SHIFT_M).all():    # (NaN too) these were left as they were
            bad = np.flatnonzero(~(np.abs(shift) <= MAX_SHIFT_M)).tolist()
            kept = self._drop(bad, [f"SUMO position {shift[i]:+.1f} m from the model's" for i in bad], t,
                              lanes, pos, v, shift, s_sumo, d_front)
            if kept is None:
                return
            lanes, pos, v, shift, s_sumo, d_front = kept
            fleet = self.fleet
        s_new = fleet.s_m
        self.last = {"shift": shift, "v": v}
        # 4) chain bookkeeping for the model line (continuations near the end of a line)
        s_sumo = s_sumo - self._update_model_chains(s_new)
        # 5) at each ego's glance: no cutting into an occupied lane; lane changes wanted by
        # SUMO or requested
        glance = self._glance_due(self.counters["steps"])
        self._keep_out_of_occupied_lanes(glance, lanes, pos)
        gone = self._lane_change_intents(t, lanes, pos, glance)
        if gone:
            if not self._n:
                return
            s_sumo, d_front = np.delete(s_sumo, gone), np.delete(d_front, gone)
        if self._changing.any() and self.counters["steps"] % self._watch_every == 0:
            self._watch_lane_changes(t)
        # 6) lateral offset of the front bumper on the SUMO lane (the shift along the lane
        # leaves it as projected above); switch the SUMO lane at the crossing
        self._place(t, None, s_sumo, d_front)

    # ------------------------------------------------------------------ chains
    def _update_model_chains(self, s_cg) -> np.ndarray:
        """Continue lines near their end; returns the shift of each SUMO line's origin (m)."""
        soff = np.zeros(self._n)
        moved = ((s_cg >= self._jhi) | (s_cg < self._jlo)).nonzero()[0]
        if not moved.size:
            return soff
        switch_idx, switch_line = [], []
        for i in moved.tolist():
            ch = self._chain[i]
            j = ch.lane_at(s_cg[i])
            self._j[i] = j
            self._sync_j(i)
            if self.net.needs_continuation(ch, j):
                route, ri = self._route(self.ids[i], ch.lanes[j])
                if route is None:
                    continue
                new, off = self.net.continue_chain(ch, j, route, ri)
                self._chain[i] = new
                if self._schain[i] is ch:
                    soff[i] = off
                    self._schain[i] = new
                    self._sj[i] = new.pos.get(ch.lanes[self._sj[i]], 0)
                    self._sync_s(i)
                self._base[i] += off
                self._j[i] = new.lane_at(s_cg[i] - off)
                self._sync_j(i)
                switch_idx.append(i)
                switch_line.append(new.line)
        if switch_idx:
            # same lane, a line reaching further ahead: position, offset and any lane-change
            # ramp are kept by the core
            self.fleet.switch_line(np.array(switch_idx), np.array(switch_line))
        return soff

    def _route(self, vid, lane_id):
        """(route edges, index of lane_id's edge in it) or (None, None)."""
        try:
            route = self.api.vehicle.getRoute(vid)
            ri = int(self.api.vehicle.getRouteIndex(vid))
        except Exception:
            return None, None
        ln = self.net.lane(lane_id)
        edge = ln.edge
        if ln.internal:
            # a junction lane belongs to no route edge: return the index of the edge before the
            # junction (SUMO's route index may already point past it: the front is measured)
            nxt = self.net.after_junction(ln)
            if not nxt.internal:
                for k in range(max(ri - 1, 0), len(route)):
                    if route[k] == nxt.edge:
                        return route, max(k - 1, 0)
            return route, max(ri, 0)
        if 0 <= ri < len(route) and route[ri] == edge:
            return route, ri
        for k in range(max(ri, 0), len(route)):
            if route[k] == edge:
                return route, k
        for k in range(len(route)):
            if route[k] == edge:
                return route, k
        return None, None

    # ------------------------------------------------------------------ lane changes
    def _room_to_change(self, vid: str, lane: str, pos: float):
        """(distance left on ``lane`` before the route needs another lane (m), signed number of
        lane changes SUMO needs), from SUMO's best lanes; (inf, 0) if unknown."""
        try:
            best = self.api.vehicle.getBestLanes(vid)
        except Exception:
            return np.inf, 0
        for b in best:
            if b[0] == lane:
                return float(b[1]) - float(pos), int(b[3])
        return np.inf, 0

    def _glance_due(self, step: int) -> np.ndarray:
        """Which egos read SUMO's lane-change wishes at SUMO step ``step`` (bool, shape (N,)):
        each at ``intent_hz`` on average, the egos staggered by golden-ratio phases."""
        r = self._intent_rate
        if r >= 1.0:
            return np.ones(self._n, bool)
        phase = self._phases
        if phase.shape != (self._n,):
            phase = self._phases = (np.arange(self._n) * _GOLDEN) % 1.0
        x = step * r + phase
        return np.floor(x) > np.floor(x - r)

    def _keep_out_of_occupied_lanes(self, glance, lanes, pos) -> None:
        """Egos whose preferred path would take the body over a lane line, into the room of an
        adjacent lane where a vehicle is near, keep inside their lane instead (as a person
        does not cut a curve into an occupied lane): their offset is capped at the in-lane
        limit on that side until a later glance finds the lane free. Judged at each ego's
        glance; a vehicle is near when it is on the adjacent lane from ``1.5 s * v + 10 m``
        behind to ``3 s * v + 10 m`` ahead of the ego's front (positions on the same edge)."""
        fleet = self.fleet
        idx = (glance & ~self._changing).nonzero()[0]
        if not idx.size:
            return
        # (those whose path stays in the lane lose any cap)
        rows, dstar, inside = fleet.paths_leaving_lane(idx, self.speed_mps[idx])
        if not rows.size:
            return
        cap = fleet.offset_cap_m
        neighbour, busy_on, ids, inf = self.net.neighbour, self._lane_busy, self.ids, math.inf
        for i, d, lim, vk in zip(rows.tolist(), dstar.tolist(), inside.tolist(), self.speed_mps[rows].tolist()):
            lane = lanes[i]
            if lane[:1] == ":":
                continue                # on a junction lane: judged after it
            side = 1 if d > 0 else -1
            other = neighbour(lane, side)
            busy = other is not None and busy_on(other, float(pos[i]), vk, ids[i])
            bound = side * lim if busy else side * inf
            cap[i] = (-inf, bound) if side > 0 else (bound, inf)

    def _lane_busy(self, lane_id: str, p: float, v: float, vid: str) -> bool:
        """Whether a vehicle (other than ``vid``) is on ``lane_id`` between ``1.5 s * v + 10 m``
        behind and ``3 s * v + 10 m`` ahead of lane position ``p``."""
        lo, hi = p - 1.5 * v - 10.0, p + 3.0 * v + 10.0
        for nid, x in self._lane_vehicles(lane_id):
            if lo <= x <= hi and nid != vid:
                return True
        return False

    def _lane_vehicles(self, lane_id: str) -> list:
        """[(id, lane position)] of the vehicles on a lane at this step (one call per lane and
        step; egos' positions from this step's read)."""
        here = self._occupied.get(lane_id)
        if here is None:
            row, pos_l, lane_pos = self._row.get, self._pos_l, self._lane_pos
            here = self._occupied[lane_id] = [(nid, pos_l[r] if (r := row(nid)) is not None else lane_pos(nid))
                                              for nid in self._hot.getLastStepVehicleIDs(lane_id)]
        return here

    def _lane_pos(self, vid: str) -> float:
        """Lane position of a vehicle (m): an ego's from this step's read (no call)."""
        r = self._row.get(vid)
        return float(self._pos_l[r]) if r is not None else float(self.api.vehicle.getLanePosition(vid))

    def _lane_change_intents(self, t: float, lanes, pos, glance) -> list:
        """Start the lane changes SUMO wants (or that were requested); returns the egos handed
        back because there is no room left to change lanes as a person would. ``glance``
        (bool per ego, :meth:`_glance_due`): the egos that read SUMO's wishes this step.

        Strategic changes (the route needs another lane) start at once; their duration shrinks
        with the distance left (``n`` changes must fit with the driver's preview lead before the
        lane ends); below ``min_lane_change_s`` the vehicle is handed to SUMO's own lane-change
        model (one warning) and taken back once it is on a lane of its route.
        """
        V = self.api.vehicle
        fleet = self.fleet
        self._movers = None
        start_idx, start_chain, start_dur, give_up, why = [], [], [], [], []
        # SUMO's lane-change wishes are read at about intent_hz per vehicle (staggered), as a
        # person glances at the mirrors: reading them every step costs two calls per vehicle
        due = glance & (t >= self._cooldown) & ~self._changing
        cand = due.nonzero()[0].tolist()
        if self._requests:
            pos_of = {v: i for i, v in enumerate(self.ids)}
            cand = sorted(set(cand) | {pos_of[v] for v in self._requests
                                       if v in pos_of and not self._changing[pos_of[v]]})
        ids, requests, since = self.ids, self._requests, self._intent_since
        if requests:
            due_l = due.tolist()
            read, forget = None, []
        else:
            # the usual case: the wishes of all candidates are read in one pass; the loop below
            # runs only for the few with one (or with a blocked strategic one)
            read, forget = self._read_wishes(cand, lanes)
            cand = sorted(read)
        for i in cand:
            vid = ids[i]
            lane_i = lanes[i]
            if read is not None:
                r = read[i]
                want, strategic, blocked = self._wish(vid, lane_i) if r is None else r
                judged = True
            else:
                want = requests.pop(vid, 0) if requests else 0
                strategic = blocked = False
                judged = not want and due_l[i] and lane_i[:1] != ":"
                if judged:
                    want, strategic, blocked = self._wish(vid, lane_i)
            if judged:
                if want and not strategic:
                    # tactical wishes (speed gain, keep right, cooperation) must persist a moment
                    if math.isnan(since[i]):
                        since[i] = t
                    if t - since[i] < self._persist_s - 1e-9:
                        want = 0
                elif not want:
                    forget.append(i)        # (each ego is a candidate once: set after the loop)
            dur = self.lane_change_s
            if strategic or blocked:
                rem, n = self._room_to_change(vid, lanes[i], pos[i])
                n = max(abs(n), 1)
                v = max(float(self.speed_mps[i]), 1.0)
                lead = float(fleet.profiles[i].path.lead_s)
                # each change: preview lead + ramp; keep a margin of 1 s before the lane's end
                fit = (rem / v - 1.0) / n - lead
                if fit < self.min_lane_change_s:
                    give_up.append(i)
                    why.append(f"no room to change lanes as a person would ({rem:.0f} m left for {n} "
                               f"lane change(s) at {v:.1f} m/s)")
                    continue
                dur = min(dur, fit)
            if not want:
                continue
            target = self.net.neighbour(lanes[i], want)
            if target is None:
                continue
            lead = float(fleet.profiles[i].path.lead_s)
            block = self._gap_block(i, target, lead + 0.5 * dur, _START_GAP_FACTOR)
            if block:
                # no gap yet: the wish is read again at the next glance; a driver who must
                # change (the route needs it) and has a car beside-ahead drops back behind it
                if strategic and block == "leader" and t >= self._room_until[i]:
                    self._room_until[i] = t + 3.0
                    try:
                        V.slowDown(vid, max(float(self.speed_mps[i]) - 1.5, 0.8 * float(self.speed_mps[i])), 2.0)
                    except Exception:
                        pass
                if not strategic:
                    self._cooldown[i] = t + 0.5     # a tactical wish: glance again in 0.5 s
                continue
            route, ri = self._route(vid, target)
            if route is None:
                continue
            ch = self.net.chain_from(target, route, ri)
            start_idx.append(i)
            start_chain.append(ch)
            start_dur.append(dur)
            self._lc_dir[i] = want
            self._urgent[i] = strategic
        if forget:
            since[forget] = np.nan
        if start_idx:
            idx = np.array(start_idx)
            hint = fleet.s_m[idx].copy()    # base + s is the same on parallel lanes
            for k, (i, ch, dur) in enumerate(zip(start_idx, start_chain, start_dur)):
                old = self._chain[i]
                moved = old.starts[old.pos.get(lanes[i], self._j[i])]
                self._base[i] += moved
                hint[k] -= moved
                self._chain[i] = ch
                self._j[i] = 0
                self._sync_j(i)
                self._changing[i] = True
                self._intent_since[i] = np.nan
                fleet.offset_cap_m[i] = (-np.inf, np.inf)      # judged again on the new lane
                self.events.append(Event(t, self.ids[i], "lane_change",
                                         f"{'left' if self._lc_dir[i] > 0 else 'right'} in {dur:.1f} s"))
            durs = np.array(start_dur)
            lines_new = np.array([c.line for c in start_chain])
            for d in np.unique(durs):      # Fleet.change_line takes one duration per call
                m = durs == d
                fleet.change_line(idx[m], lines_new[m], float(d), s_hint=hint[m])
            self.counters["lane_changes"] += len(start_idx)
        if give_up:
            self._handback(give_up, why, t)
        return give_up

    def _wish_sides(self, lane_id: str) -> tuple:
        """((direction, SUMO's bit for it), ...) of the sides of ``lane_id`` that have a lane
        (left first); none on a junction lane (its wishes are judged after it). Cached."""
        dirs = self._sides.get(lane_id)
        if dirs is None:
            dirs = self._sides[lane_id] = () if lane_id[:1] == ":" else tuple(
                (d, b) for d, b in ((1, _LCA_LEFT), (-1, _LCA_RIGHT)) if self.net.neighbour(lane_id, d) is not None)
        return dirs

    @staticmethod
    def _wish_of(state: tuple, direction: int, bit: int, found: tuple) -> tuple:
        """``found`` (want, strategic, blocked) updated by SUMO's lane-change ``state`` (the
        pair :func:`getLaneChangeState` returns) towards ``direction`` (SUMO's ``bit`` for it):
        a wish for that side only, for one of the reasons kept, not blocked, is a want (strategic
        when the route needs it); a blocked strategic one marks ``blocked``."""
        s = state[1] if state[1] & _LCA_TRACI else state[0]
        if (s & bit) and (s & _LCA_REASONS) and not (s & (_LCA_LEFT + _LCA_RIGHT - bit)):
            if s & _LCA_BLOCKED:
                return found[0], found[1], found[2] or bool(s & _LCA_STRATEGIC)
            return direction, bool(s & _LCA_STRATEGIC), found[2]
        return found

    def _wish(self, vid: str, lane_id: str) -> tuple:
        """(want, strategic, blocked) of ego ``vid`` on ``lane_id`` from SUMO's wishes, side by
        side (left first) until one is a want (see :meth:`_wish_of`)."""
        found = (0, False, False)
        for direction, bit in self._wish_sides(lane_id):
            found = self._wish_of(self._hot.getLaneChangeState(vid, direction), direction, bit, found)
            if found[0]:
                break
        return found

    def _read_wishes(self, rows: list, lanes: list) -> tuple:
        """:meth:`_wish` of the egos at ``rows`` (their lanes ``lanes[i]``), with one pass of
        calls for those on a lane with one neighbour: ``({row: (want, strategic, blocked)}`` of
        those with a want or a blocked strategic wish, and ``row: None`` for those with a lane
        on both sides (left to :meth:`_wish`, which asks the second side only while the first
        gives no want: the calls SUMO answers stay those of the ego-by-ego reading), ``[rows]``
        of the others whose tactical wish had begun to persist (to be forgotten)). Same answers
        as :meth:`_wish` row by row (tested); every pass is a C-level ``map`` and each distinct
        state is judged once (:meth:`_judge`)."""
        if not rows:
            return {}, []
        plan, asked = self._wish_plan, rows
        lane_c = list(map(lanes.__getitem__, rows))
        plans = list(map(plan.get, lane_c))
        if None in plans:       # (a lane seen for the first time)
            for ln in set(compress(lane_c, map(is_, plans, repeat(None)))):
                dirs = self._wish_sides(ln)
                plan[ln] = (dirs[0][0], 0 if dirs[0][0] > 0 else 1) if len(dirs) == 1 else ()
            plans = list(map(plan.get, lane_c))
        read = {}
        if () in plans:         # two sides, none, or a junction lane: not in the pass
            read = dict.fromkeys(i for i, p, ln in zip(rows, plans, lane_c) if p == () and len(self._wish_sides(ln)) > 1)
            rows = list(compress(rows, plans))
            plans = list(compress(plans, plans))
        states = list(map(self._hot.getLaneChangeState, map(self.ids.__getitem__, rows), map(_FIRST, plans)))
        judged = self._judged
        codes = list(map(judged.get, states))
        if None in codes:       # (a state seen for the first time)
            codes = [self._judge(st) if c is None else c for st, c in zip(states, codes)]
        found = list(map(getitem, codes, map(_SECOND, plans)))
        read.update(compress(zip(rows, found), found))
        since = self._intent_since
        asked = np.asarray(asked)
        forget = [i for i in asked[~np.isnan(since[asked])].tolist() if i not in read and lanes[i][:1] != ":"]
        return read, forget

    def _judge(self, state: tuple) -> tuple:
        """(left, right): :meth:`_wish_of` of SUMO's lane-change ``state`` towards each side, or
        None where it is neither a want nor a blocked strategic wish; remembered by state
        (a few dozen states occur; the memory is bounded)."""
        none = (0, False, False)
        out = tuple(f if (f[0] or f[2]) else None
                    for f in (self._wish_of(state, 1, _LCA_LEFT, none), self._wish_of(state, -1, _LCA_RIGHT, none)))
        if len(self._judged) > 4096:
            self._judged.clear()
        self._judged[state] = out
        return out

    def _gap_ok(self, i: int, target: str | None, t_cross_s: float, factor: float = 1.0) -> bool:
        """Whether ego i may (go on) change lanes onto ``target``; see :meth:`_gap_block`."""
        return not self._gap_block(i, target, t_cross_s, factor)

    def _gap_block(self, i: int, target: str | None, t_cross_s: float, factor: float = 1.0) -> str:
        """What keeps ego i from (going on) changing lanes onto lane ``target`` (on its SUMO lane's
        edge): every gap to the vehicles ahead and behind on ``target`` (and the lanes just
        before and after it, and egos changing onto it from its other side), now and
        ``t_cross_s`` from now at constant speeds, is at least ``factor`` times SUMO's secure
        gap plus ``accept_headway_s`` of headway (a change starts with ``factor`` 1.15 and goes
        on while 0.9 holds, so equal speeds cannot start and abort it again and again).

        Returns "" (the gaps are fine), "leader" or "follower" (the vehicle whose gap is too
        short; "follower" also when it cannot be judged now). Gaps are measured from lane
        positions (``vehicle.getNeighbors`` is not used: with lateral offsets across lane
        lines it makes SUMO warn about back positions).
        """
        if target is None:
            return ""           # on a junction lane: judged again once past it
        net = self.net
        vid = self.ids[i]
        rng = self._gap_range_m
        on, lane_pos = self._lane_vehicles, self._lane_pos

        try:
            p = lane_pos(vid)
            groups = [(on(target), 0.0)]                # (vehicles, offset of their lane's start)
            tl = net.lane(target)
            if p + rng > tl.length:                     # the lanes after it
                for to, via in tl.links:
                    off = tl.length
                    if via:
                        groups.append((on(via), off))
                        off += net.lane(via).length
                    groups.append((on(to), off))
            if p - rng < 0.0:                           # and before it
                for ln, end in net.behind(target, rng):
                    groups.append((on(ln), end - net.lane(ln).length))
            # egos steering onto the same lane from its other side (or from ours) are counted
            # as if there already (a neighbour lane is on the same edge, so ``== target`` also
            # checks the edge)
            movers = self._movers
            if movers is None:
                movers = self._movers = self._crossing_egos()
            crossing = [(vid_k, lane_pos(vid_k)) for k, vid_k, to in movers if to == target and k != i]
            if crossing:
                groups.append((crossing, 0.0))
            # the gap ahead and the gap behind: the nearest (position, id) ahead and behind
            # within range
            lead = back = None
            hi, lo = p + rng, p - rng
            for here, off in groups:
                for nid, x in here:
                    x += off
                    if nid == vid:
                        continue
                    if p <= x <= hi:
                        if lead is None or (x, nid) < lead:
                            lead = (x, nid)
                    elif lo <= x < p and (back is None or (x, nid) > back):
                        back = (x, nid)
            ve = float(self.speed_mps[i])
            tc = max(float(t_cross_s), 0.0)
            if lead is not None and self._too_short(vid, p, ve, lead[1], lead[0], self._speed_of(lead[1]), tc,
                                                    factor):
                return "leader"
            if back is not None and self._too_short(back[1], back[0], self._speed_of(back[1]), vid, p, ve, tc,
                                                    factor):
                return "follower"
        except Exception:   # a vehicle left between the calls: judge again next time
            return "follower"
        return ""

    def _crossing_egos(self) -> list:
        """[(row, id, target lane)] of the egos changing lanes that have not crossed the lane
        line yet (for :meth:`_gap_block`). Kept in ``_movers`` while a phase of the step
        judges gaps (the lane-change starts, the watch, the crossings), each of which judges
        all its gaps before it changes any lane change; cleared when each phase begins."""
        slane, ldir, sch, chn, nb, ids = self._slane, self._lc_dir, self._schain, self._chain, self.net.neighbour, self.ids
        return [(k, ids[k], nb(slane[k], int(ldir[k]))) for k in self._changing.nonzero()[0].tolist()
                if sch[k] is not chn[k]]

    def _too_short(self, rear, x_rear, v_rear, front, x_front, v_front, t_cross_s, factor) -> bool:
        """Whether the gap of ``rear`` behind ``front`` now or ``t_cross_s`` from now (at constant
        speeds) is below ``factor`` times the secure gap plus the headway (see :meth:`_gap_block`)."""
        gap, secure = self._gap_secure(rear, x_rear, v_rear, front, x_front, v_front)
        return min(gap, gap + (v_front - v_rear) * t_cross_s) < factor * (secure + self.accept_headway_s * v_rear)

    def _gap_secure(self, rear: str, x_rear: float, v_rear: float, front: str, x_front: float,
                    v_front: float) -> tuple:
        """(gap, secure gap) in m of vehicle ``rear`` behind ``front`` at lane positions
        ``x_rear`` < ``x_front`` (fronts, on one lane's axis) and speeds ``v_rear``, ``v_front``:
        bumper to bumper less the rear's minGap, and the rear's secure gap from SUMO's
        car-following model."""
        length_f, _, decel_f = self._vinfo(front)
        gap = x_front - length_f - x_rear - self._vinfo(rear)[1]
        return gap, float(self._hot.getSecureGap(rear, v_rear, v_front, decel_f, front))

    def _speed_of(self, vid: str) -> float:
        """Speed of a vehicle (m/s): an ego's from this step's read (no call)."""
        r = self._row.get(vid)
        return float(self._spd_l[r]) if r is not None else float(self.api.vehicle.getSpeed(vid))

    def _vinfo(self, vid: str) -> tuple:
        """(length, minGap, decel) of a vehicle, cached until it arrives (each is a round trip
        through TraCI)."""
        info = self._vinfo_cache.get(vid)
        if info is None:
            V = self.api.vehicle
            info = self._vinfo_cache[vid] = (float(V.getLength(vid)), float(V.getMinGap(vid)), float(V.getDecel(vid)))
        return info

    def _target(self, i: int) -> str | None:
        """The lane ego i's running lane change goes to, beside its SUMO lane (None on a junction)."""
        return self.net.neighbour(self._slane[i], int(self._lc_dir[i]))

    def _watch_lane_changes(self, t: float) -> None:
        """Abort running lane changes whose gap closes before the front crosses the lane line."""
        self._movers = None
        pending = [i for i in self._changing.nonzero()[0].tolist() if self._schain[i] is not self._chain[i]]
        if not pending:
            return
        left = self.fleet.ramp_time_left_s(np.array(pending), 0.5)
        bad = [i for i, tl in zip(pending, left.tolist()) if not self._gap_ok(i, self._target(i), tl, _GO_GAP_FACTOR)]
        if bad:
            self._abort_lane_changes(bad, t)

    def _abort_lane_changes(self, idx, t: float) -> None:
        """Steer egos ``idx`` (lane change started, lane line not crossed) back to their SUMO lane."""
        idx = [int(i) for i in idx]
        hint = self.fleet.s_m[idx].copy()
        for k, i in enumerate(idx):
            ch, sch = self._chain[i], self._schain[i]
            # keep the distance along the route: base + s is the same on parallel lanes
            moved = ch.starts[min(self._j[i], len(ch.starts) - 1)] - sch.starts[self._sj[i]]
            self._base[i] += moved
            hint[k] -= moved
            self._chain[i] = sch
            self._j[i] = self._sj[i]
            self._sync_j(i)
            self._changing[i] = False
            self._cooldown[i] = t + 3.0
            self._intent_since[i] = np.nan
            self.events.append(Event(t, self.ids[i], "lane_change", "aborted (the gap on the target lane closed)"))
        self.fleet.change_line(np.array(idx), np.array([self._schain[i].line for i in idx]), self.min_lane_change_s,
                               s_hint=hint)
        self.counters["lane_changes_aborted"] += len(idx)
        for i in idx:
            self._drop_back_behind_leader(i)

    def _drop_back_behind_leader(self, i: int) -> None:
        """Ego i steers back into its lane behind the vehicle it was leaving: with its body
        beside that vehicle, SUMO's sub-lane model no longer counted it as its leader and may
        have let it speed up; returning faster than the leader into less than the secure gap
        makes SUMO brake hard. So the driver eases off to the leader's speed first (SUMO's
        ``slowDown`` at up to 3 m/s^2), as a person who aborts an overtaking does."""
        V = self.api.vehicle
        vid, lane = self.ids[i], self._slane[i]
        p, v = self._lane_pos(vid), float(self.speed_mps[i])
        try:
            ahead = [(x, nid) for nid, x in self._lane_vehicles(lane) if nid != vid and x > p]
            if not ahead:
                return
            x_l, lead = min(ahead)
            v_l = self._speed_of(lead)
            gap, secure = self._gap_secure(vid, p, v, lead, x_l, v_l)
            if v > v_l and gap < 2.0 * secure:
                V.slowDown(vid, max(v_l - 0.5, 0.0), max((v - v_l + 0.5) / 3.0, 0.5))
        except Exception:       # a vehicle left meanwhile: nothing to ease off for
            pass

    def _sumo_lane_change(self, i: int, lane_id: str, t: float) -> bool:
        """SUMO put ego i on ``lane_id`` itself: follow that lane from now on (continuous)."""
        ch = self._chain[i]
        if lane_id in ch.pos:     # our own lane change already crossed, or a junction continuation
            self._schain[i] = ch
            self._sj[i] = ch.pos[lane_id]
            self._sync_s(i)
            return True
        if lane_id.startswith(":"):
            return False
        route, ri = self._route(self.ids[i], lane_id)
        if route is None:
            return False
        new = self.net.chain_from(lane_id, route, ri)
        old_s = self._schain[i]
        self._base[i] += old_s.starts[min(self._sj[i], len(old_s.starts) - 1)]
        self._chain[i] = self._schain[i] = new
        self._j[i] = self._sj[i] = 0
        self._sync_s(i)
        self._sync_j(i)
        self.fleet.change_line(np.array([i]), np.array([new.line]), self.lane_change_s)
        self._changing[i] = True
        self.events.append(Event(t, self.ids[i], "lane_change", "by SUMO"))
        return True

    # ------------------------------------------------------------------ placement
    def _place(self, t: float, idx=None, s_hint=None, d_front=None) -> None:
        """Write the lateral offset of the front bumper of egos ``idx`` (default all) to SUMO.

        ``s_hint`` is the front's arc length on its SUMO lane's line (from SUMO's lane position);
        ``d_front`` its offset there, if known.
        """
        fleet, lines, V = self.fleet, self.lines, self.api.vehicle
        every = idx is None         # all egos, in order
        idx = np.arange(self._n) if every else np.asarray(idx, int)
        veh = fleet.vehicle
        chg = self._changing[idx].nonzero()[0]
        if d_front is None:
            fx, fy, _ = model_to_sumo(veh.x_m[idx], veh.y_m[idx], veh.yaw_rad[idx], self._f2cg[idx])
            s_f, d_f = kernel.track(lines, self._sline[idx], fx, fy, s_hint)
        else:
            s_f, d_f = s_hint.copy(), d_front.copy()
        if chg.size:
            crossed = np.array([self._schain[i] is self._chain[i] for i in idx[chg]], bool)
            kk = chg[~crossed]
            if kk.size:
                # the front's offset to the target lane: switch SUMO's lane once it is the nearer
                ii = idx[kk]
                if d_front is None:
                    fxk, fyk = fx[kk], fy[kk]
                else:
                    fxk, fyk, _ = model_to_sumo(veh.x_m[ii], veh.y_m[ii], veh.yaw_rad[ii], self._f2cg[ii])
                st, dt_ = kernel.track(lines, fleet.line[ii], fxk, fyk, fleet.s_m[ii] + self._f2cg[ii])
                cross = np.flatnonzero(np.abs(dt_) < np.abs(d_f[kk])).tolist()
                # the gaps once more, for all before any moveTo (a moved vehicle is not in a
                # consistent state for its neighbours' queries until the next SUMO step)
                self._movers = None
                ok = [self._gap_ok(int(ii[m]), self._target(int(ii[m])), 0.0, _GO_GAP_FACTOR) for m in cross]
                self._movers = None
                if not all(ok):
                    self._abort_lane_changes([int(ii[m]) for m, g in zip(cross, ok) if not g], t)
                for m in [m for m, g in zip(cross, ok) if g]:
                    k, i = int(kk[m]), int(ii[m])
                    ch = self._chain[i]
                    j = ch.lane_at(st[m])
                    lane = ch.lanes[j]
                    p = (st[m] - ch.starts[j]) / ch.factors[j] if ch.factors[j] > 0 else 0.0
                    p = min(max(p, 0.0), self.net.lane(lane).length)
                    try:
                        V.moveTo(self.ids[i], lane, float(p))
                        self._moved.append((self.ids[i], float(dt_[m])))
                    except Exception as exc:
                        self._warn_once(self.ids[i], f"lane change to {lane} refused by SUMO ({exc})")
                        continue
                    self._schain[i] = ch
                    self._sj[i] = j
                    self._sync_s(i)
                    self._slane[i] = lane
                    self._written[i] = np.nan       # moveTo put it at the new lane's centre
                    s_f[k], d_f[k] = st[m], dt_[m]
            kk = chg[crossed]
            if kk.size:
                ii = idx[kk]
                done = ii[fleet.extra_offset_at(fleet.s_m[ii], ii) == 0.0]
                self._changing[done] = False
                self._cooldown[done] = t + np.where(self._urgent[done], 0.5, 2.0)
        # a front more than a lane width (at least 3 m) from its lane's centre has left the lane
        # (a turn or kink sharper than the driver can take at SUMO's speed): SUMO takes over
        sl = self._sline if every else self._sline[idx]
        bad = kernel.off_lane(lines, sl, s_f, d_f, LEFT_LANE_MIN_M, 10.0)
        if bad.size:
            sb = s_f[bad]
            fin = np.isfinite(sb) & np.isfinite(d_f[bad])
            width = kernel.frame(lines, sl[bad], np.where(fin, sb, 0.0))[4]
            why = [f"left its lane ({d_f[k]:+.1f} m from the centre of a {w:.1f} m lane)" if f else
                   "model lateral offset not finite" for k, w, f in zip(bad.tolist(), width.tolist(), fin.tolist())]
            self._handback(list(idx[bad]), why, t)
            return
        # on junction lanes with foes the body is kept inside the lane (SUMO's conflict model)
        slane = self._slane
        if every:       # (one search of the joined ids: ten times cheaper than a test of each)
            on_junction = (list(compress(range(len(slane)), map(_IS_JUNCTION, slane)))
                           if "\0:" in "\0" + "\0".join(slane) else [])
        else:
            on_junction = [k for k, i in enumerate(idx.tolist()) if slane[i][:1] == ":"]
        if on_junction:
            net, vps = self.net, self.fleet.vehicle_params
            for k in on_junction:
                i = int(idx[k])
                lim = net.conflict_offset_limit_m(self._slane[i], vps[i].width_m)
                if abs(d_f[k]) > lim:
                    d_f[k] = math.copysign(lim, d_f[k])
        ids = self.ids
        if self.lateral_tolerance_m > 0:
            # each write is a socket round trip through TraCI: skip changes below the tolerance
            # (SUMO keeps the offset between steps with its lane changing off)
            w = np.abs(d_f - self._written[idx]) >= self.lateral_tolerance_m
            w |= ~np.isfinite(self._written[idx])
            every = every and bool(w.all())
            idx, d_f = idx[w], d_f[w]
            self._written[idx] = d_f
        if every:
            deque(map(self._hot.setLateralLanePosition, ids, d_f.tolist()), 0)
        else:
            deque(map(self._hot.setLateralLanePosition, [ids[i] for i in idx.tolist()], d_f.tolist()), 0)
        if self._moved:
            self.last["moved"] = list(self._moved)
            self._moved.clear()

    # ------------------------------------------------------------------ membership
    def _attach(self, ids, profs, t: float) -> None:
        V, net, lines = self.api.vehicle, self.net, self.lines
        ok_ids, ok_prof, chains, js, s_f, d_f, speeds, f2cg = [], [], [], [], [], [], [], []
        for vid, prof in zip(ids, profs):
            try:
                lane = V.getLaneID(vid)
                p = V.getLanePosition(vid)
                sp = V.getSpeed(vid)
                lat = V.getLateralLanePosition(vid)
                length = V.getLength(vid)
            except Exception as exc:
                self._warn_once(vid, f"cannot be read ({exc}); left to SUMO")
                continue
            reason = None
            if not lane or lane.startswith(":"):
                reason = f"on junction lane {lane!r}"
            elif sp < self.resume_speed:
                self._handed[vid] = (prof, "slow", t - 1.0)   # quietly: taken when it is moving
                continue
            route, ri = (None, None) if reason else self._route(vid, lane)
            if reason is None and route is None:
                reason = f"lane {lane!r} is not on its route"
            if reason:
                self._handed_set(vid, prof, reason, t)
                continue
            try:
                ch = net.chain_from(lane, route, ri)
            except Exception as exc:
                self._handed_set(vid, prof, f"lane sequence from {lane} cannot be built ({exc})", t)
                continue
            j = 0
            ok_ids.append(vid)
            ok_prof.append(prof)
            chains.append(ch)
            js.append(j)
            s_f.append(ch.starts[j] + p * ch.factors[j])
            d_f.append(lat)
            speeds.append(sp)
            vp = prof.vehicle()
            f2cg.append(float(front_to_cg_m(length, vp.cg_to_front_m, vp.cg_to_rear_m)))
            if self._lcmode.get(vid) is None:
                self._lcmode[vid] = V.getLaneChangeMode(vid)
            V.setLaneChangeMode(vid, 0)
            if not self._getters:
                V.subscribe(vid, [_VAR_LANE_ID, _VAR_LANEPOSITION, _VAR_SPEED])
        if not ok_ids:
            return
        if self._t_model is None:
            self._t_model = t
        line_ids = np.array([c.line for c in chains])
        s_f, d_f, f2cg = np.array(s_f), np.array(d_f), np.array(f2cg)
        # front bumper on the lane at lateral offset, heading along the lane -> centre of gravity
        xf, yf = lines.point_at(line_ids, s_f, d_f)
        h = lines.heading_at(line_ids, s_f)
        _, _, ang = model_to_sumo(0.0, 0.0, h, 0.0)
        xc, yc, _ = sumo_to_model(xf, yf, ang, f2cg)
        s_c, d_c = lines.project(line_ids, xc, yc, s_hint=s_f - f2cg)
        new = Fleet(lines, ok_prof, line_ids, keys=ok_ids, seed=self.seed, dt_s=self.dt_s)
        new.place(s_c, d_c, 0.0, np.array(speeds))
        if self.fleet is None or self._n == 0:
            self.fleet = new
        else:
            self.fleet.extend(new)
        k = len(ok_ids)
        self.ids += ok_ids
        self._chain += chains
        self._schain += list(chains)
        self._j = np.concatenate([self._j, np.zeros(k, int)])
        self._sj = np.concatenate([self._sj, np.zeros(k, int)])
        self._base = np.concatenate([self._base, np.zeros(k)])
        self._f2cg = np.concatenate([self._f2cg, f2cg])
        self._changing = np.concatenate([self._changing, np.zeros(k, bool)])
        self._lc_dir = np.concatenate([self._lc_dir, np.zeros(k, int)])
        self._urgent = np.concatenate([self._urgent, np.zeros(k, bool)])
        self._cooldown = np.concatenate([self._cooldown, np.full(k, t + 1.0)])
        self._intent_since = np.concatenate([self._intent_since, np.full(k, np.nan)])
        self.speed_mps = np.concatenate([self.speed_mps, np.array(speeds, float)])
        self._slane += [c.lanes[0] for c in chains]
        self._sline = np.concatenate([self._sline, [c.line for c in chains]]).astype(int)
        self._sstart = np.concatenate([self._sstart, [c.starts[0] for c in chains]])
        self._sfac = np.concatenate([self._sfac, [c.factors[0] for c in chains]])
        self._jlo = np.concatenate([self._jlo, np.full(k, -np.inf)])
        self._jhi = np.concatenate([self._jhi, [c.starts[1] if len(c.starts) > 1 else np.inf for c in chains]])
        self._written = np.concatenate([self._written, np.full(k, np.nan)])
        self._room_until = np.concatenate([self._room_until, np.zeros(k)])
        self._n = len(self.ids)
        for vid in ok_ids:
            kind = "retake" if vid in self._handed and self._handed[vid][1] != "slow" else "attach"
            self._handed.pop(vid, None)
            self.events.append(Event(t, vid, kind))
        if self.recorder is not None:
            self.recorder.attached(self, ok_ids, t)
        n0 = self._n - k
        self._place(t, np.arange(n0, self._n), s_f)

    def _handed_set(self, vid, prof, reason, t) -> None:
        self._handed[vid] = (prof, reason, t)
        self._warn_once(vid, f"{reason}: handed back to SUMO's lateral model")
        self.events.append(Event(t, vid, "handback", reason))

    def _handback(self, idx, reasons, t: float) -> None:
        idx = list(idx)
        V = self.api.vehicle
        if self.recorder is not None:
            self.recorder.detached(self, [self.ids[i] for i in idx])
        for i, why in zip(idx, reasons):
            vid = self.ids[i]
            if why == "arrived":
                log.info("NLK: vehicle %s arrived", vid)
                self.events.append(Event(t, vid, "arrived"))
                self._lcmode.pop(vid, None)
                continue
            prof = self.fleet.profiles[i]
            self._handed_set(vid, prof, why, t)
            try:
                if not self._getters:
                    V.unsubscribe(vid)
                mode = self._lcmode.get(vid)
                if mode is not None:
                    V.setLaneChangeMode(vid, mode)
            except Exception:
                pass
        keep = _rows_kept(self._n, idx)
        self.fleet.remove(idx)
        rows = keep.tolist()
        self.ids = [self.ids[i] for i in rows]
        self._chain = [self._chain[i] for i in rows]
        self._schain = [self._schain[i] for i in rows]
        self._slane = [self._slane[i] for i in rows]
        for name in _PER_EGO:       # (indexing with an index array copies)
            setattr(self, name, getattr(self, name)[keep])
        self._n = len(self.ids)

    def _retake(self, t, new_ids, new_prof) -> None:
        V = self.api.vehicle
        present = None
        for vid, (prof, reason, since) in list(self._handed.items()):
            if t - since < 1.0 or vid in new_ids:
                continue
            if present is None:
                present = set(V.getIDList())
            if vid not in present:
                continue
            try:
                lane = V.getLaneID(vid)
                if lane.startswith(":") or V.getSpeed(vid) < self.resume_speed:
                    continue
                if reason.startswith("no room to change lanes"):
                    # SUMO's own lane change first: back on a lane that continues along the route
                    if self._room_to_change(vid, lane, V.getLanePosition(vid))[1] != 0 or \
                            abs(V.getLateralLanePosition(vid)) > 0.5:
                        continue
            except Exception:
                continue
            new_ids.append(vid)
            new_prof.append(prof)

    def _check_late(self, t) -> None:
        try:
            pending = self.api.simulation.getPendingVehicles()
        except Exception:
            return
        for vid in pending:
            if vid in self.wanted and vid not in self._warned:
                self._warn_once(vid, f"departs late (still waiting for insertion at {t:g} s); "
                                     "NLK takes over when it departs")
                self.events.append(Event(t, vid, "late"))
