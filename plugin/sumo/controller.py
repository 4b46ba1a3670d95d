"""NLKController: NLK driver profiles steer SUMO ego vehicles every SUMO step.

Split of work (research notes section 6): SUMO owns the longitudinal position, the speed
and the lane-change decisions; the NLK :class:`~nlk.plugin.fleet.Fleet` owns the lateral
offset, heading error, yaw rate and sideslip. Each SUMO step (as a step listener):

1. membership (:mod:`~nlk.plugin.sumo.membership`): departed vehicles that are egos are placed
   in the Fleet in steady state at SUMO's position; arrived, teleporting, removed and
   unfollowable egos are handed back to SUMO's own lateral model (one warning per vehicle,
   a :class:`HandbackReason` each) and taken back when they can be;
2. read lane, lane position and speed of all egos (:mod:`~nlk.plugin.sumo.sumo_io`: getters
   under libsumo, subscriptions under TraCI);
3. step the Fleet at its internal 100 Hz for ``step_length / 0.01`` sub-steps at SUMO's speed
   (stopped egos wait: their state is kept, see ``stop_speed_mps``);
4. re-anchor (:mod:`~nlk.plugin.sumo.anchoring`): follow SUMO's lane, shift each model vehicle
   along its line so its front bumper sits at SUMO's lane position (keeping lateral offset and
   heading error), continue lines near their end (:meth:`Fleet.switch_line`);
5. lane changes (:mod:`~nlk.plugin.sumo.lane_changes`, decided by
   :mod:`~nlk.plugin.sumo.lane_change_policy`): SUMO's wishes, read at ``intent_hz`` per ego,
   are driven by the NLK driver (:meth:`Fleet.change_line`): tactical wishes after they persist
   0.3 s, strategic ones at once, over ``lane_change_s`` or less when the distance left on the
   lane demands it; with no room for a change of ``min_lane_change_s`` the vehicle is handed to
   SUMO's own lane-change model and taken back on its route's lane. A change starts only when
   the gaps on the target lane are acceptable now and at the crossing, and is aborted (steered
   back) when they close before it. SUMO's lane is switched (``moveTo``) when the front
   crosses into the new lane;
6. write the lateral offset of the front bumper with ``setLateralLanePosition``.

The per-ego state is one table (:mod:`~nlk.plugin.sumo.ego_table`). All per-vehicle model
work is array code; the only Python loops are the thin loops over SUMO getters/setters that
libsumo requires, and the per-step passes over all egos are C-level ``map`` calls.
"""

from __future__ import annotations

import logging
import math
import time
from itertools import compress
from operator import methodcaller

import numpy as np
from traci import StepListener

from .. import kernel
from ..fleet import Fleet, _rows_kept
from ..road import RoadLines
from .anchoring import Anchoring
from .ego_table import EgoTable
from .frames import model_to_sumo, sumo_to_model
from .gaps import GapJudge
from .lane_change_policy import beside_hold_m
from .lane_changes import LaneChanges
from .lanes import LaneNetwork
from .membership import PARAM_KEY, Event, HandbackReason, Membership, body_over_line
from .curve_speed import slow_for_curves
from .settings import AdapterSettings
from .sumo_io import SIM_VARS, VAR_ARRIVED, VAR_DEPARTED, VAR_TELEPORT_START, StepReads, api_module, hot_calls
from .wishes import WishReader

__all__ = ["NLKController", "Event", "HandbackReason", "PARAM_KEY", "MAX_SHIFT_M", "LEFT_LANE_MIN_M",
           "sublane_model_on"]

log = logging.getLogger("nlk.sumo")

#: An ego whose SUMO position is further than this from its model's along the lane is handed
#: back (SUMO moved it: a jump the driver cannot have made) (m).
MAX_SHIFT_M = 5.0
#: An ego whose front is further than max(lane width, this) from its lane centre has left it (m).
LEFT_LANE_MIN_M = 3.0
#: Whether a lane id is a junction-internal lane's (``":..."``), as a C-level call for ``map``.
_IS_JUNCTION = methodcaller("startswith", ":")
_ARRIVED = HandbackReason.ARRIVED.handback()
_TELEPORTED = HandbackReason.TELEPORTED.handback()
_REMOVED = HandbackReason.REMOVED.handback()
_MODEL_FAULT = HandbackReason.MODEL_FAULT.handback()
_OFFSET_NOT_FINITE = HandbackReason.OFFSET_NOT_FINITE.handback()


#: The defaults of the controller's settings (one definition: :class:`AdapterSettings`).
_D = AdapterSettings()
#: SUMO's lateral resolution NLK suggests when the sub-lane model is off (m).
LATERAL_RESOLUTION_M = 0.25


def sublane_model_on(api, refused=()) -> bool | None:
    """Whether SUMO runs its sub-lane model (``lateral-resolution`` set, read with
    ``simulation.getOption``); warns once (per call) with the fix when it does not; None when
    the API cannot tell (an old TraCI, a stand-in)."""
    try:
        value = float(api.simulation.getOption("lateral-resolution"))
    except (AttributeError, TypeError, ValueError, *refused):
        return None
    if value > 0:
        return True
    log.warning("NLK: SUMO runs without its sub-lane model (lateral-resolution is not set): other vehicles "
                "do not see the egos' lateral positions; start SUMO with --lateral-resolution %g (or put "
                '<lateral-resolution value="%g"/> into the <processing> of the configuration)',
                LATERAL_RESOLUTION_M, LATERAL_RESOLUTION_M)
    return False


def _setting(name: str, doc: str) -> property:
    """A read-only view of one of the controller's :class:`AdapterSettings`."""
    return property(lambda self: getattr(self.settings, name), doc=doc)


class NLKController(StepListener):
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
    stop_speed_mps, resume_speed_mps : float
        Below the first an ego waits in the state it stopped in; from the second a vehicle is
        taken (back) (m/s).
    curve_accel_mps2 : float
        Slowing for curves (:mod:`~nlk.plugin.sumo.curve_speed`): an ego whose line ahead would
        need more lateral acceleration than this (m/s^2) at SUMO's speed is slowed by SUMO to
        the curve's speed (SUMO itself drives every curve at the lane's limit); 0 leaves the
        speed to SUMO.
    recorder : object, optional
        Receives 100 Hz log blocks (see :class:`nlk.plugin.sumo.recorder.LogRecorder`).
    """

    def __init__(self, api=None, egos=None, profiles=("balanced",), ego_share: float = _D.ego_share,
                 use_params: bool = _D.use_params, seed: int = _D.seed, lane_change_s: float = _D.lane_change_s,
                 min_lane_change_s: float = _D.min_lane_change_s, intent_hz: float = _D.intent_hz,
                 accept_headway_s: float = _D.accept_headway_s, lateral_tolerance_m=None,
                 stop_speed_mps: float = _D.stop_speed_mps, resume_speed_mps: float = _D.resume_speed_mps,
                 curve_accel_mps2: float = _D.curve_accel_mps2, recorder=None, dt_s: float = _D.dt_s) -> None:
        self.api = api_module(api)
        kernel.threads()                # a bad NLK_THREADS is refused before SUMO runs
        # libsumo: egos are read with getters; TraCI (and look-alikes): with subscriptions
        getters = getattr(self.api, "__name__", "") == "libsumo"
        self._hot = hot_calls(self.api)
        self.reads = StepReads(self.api, self._hot, getters)
        if lateral_tolerance_m is None:
            lateral_tolerance_m = 0.0 if getters else 0.01
        self.settings = s = AdapterSettings(
            seed=int(seed), dt_s=float(dt_s), ego_share=float(ego_share), use_params=bool(use_params),
            lane_change_s=float(lane_change_s), min_lane_change_s=float(min_lane_change_s),
            intent_hz=float(intent_hz), accept_headway_s=float(accept_headway_s),
            lateral_tolerance_m=float(lateral_tolerance_m), stop_speed_mps=float(stop_speed_mps),
            resume_speed_mps=float(resume_speed_mps), curve_accel_mps2=float(curve_accel_mps2))
        self.counters = {"steps": 0, "substeps": 0, "lane_changes": 0, "lane_changes_aborted": 0,
                         "neighbour_caps": 0, "squeeze_slowdowns": 0, "beside_holds": 0, "curve_slowdowns": 0,
                         "deferred_over_line": 0,
                         "wall_update_s": 0.0, "wall_core_s": 0.0}
        self.membership = Membership(self.api, self.reads, s, profiles, egos, self.counters)
        self.profiles, self.wanted = self.membership.profiles, self.membership.wanted
        self.recorder = recorder
        self.lines = RoadLines(1.0)
        self.net = LaneNetwork(self.api, self.lines)
        self.fleet: Fleet | None = None
        self.table = EgoTable()
        self.events: list[Event] = self.membership.events
        self.anchoring = Anchoring(self.api, self.net, self.table, self.events, s)
        self.wishes = WishReader(self.net, self._hot)
        self.gaps = GapJudge(self.net, self.reads, self.table, s.accept_headway_s)
        self.lane_changes = LaneChanges(self.api, self.net, self.table, self.reads, self.wishes, self.gaps,
                                        self.anchoring, self.events, self.counters, self.membership.warn_once, s)
        self._t_model = None
        self._step_s = 0.0             # SUMO's step length (s; read at the first step)
        self._subscribed = False
        #: whether SUMO runs its sub-lane model (read at the first step; None: cannot tell)
        self.sublane: bool | None = None
        self._watch_every = 1           # gaps of running lane changes: every this many SUMO steps
        self.last: dict = {}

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
        vid = str(veh_id)
        prof = self.membership.want(vid, profile)
        if vid in self.api.vehicle.getIDList():
            self._attach([vid], [prof], self.api.simulation.getTime())

    def request_lane_change(self, veh_id: str, direction: int) -> None:
        """Ask the NLK driver of ``veh_id`` to change one lane left (+1) or right (-1)."""
        self.lane_changes.requests[str(veh_id)] = int(np.sign(direction))

    @property
    def egos(self) -> list[str]:
        """Ids of the vehicles NLK steers now, in fleet order."""
        return list(self.table.ids)

    @property
    def ids(self) -> list[str]:
        """The egos' ids in fleet order (the table's own list: do not change it)."""
        return self.table.ids

    @property
    def handed(self) -> dict:
        """Vehicles handed back to SUMO and not taken back yet: id -> (profile, reason, since)."""
        return self.membership.handed

    _handed = handed        # (read by nlk.tools.run)

    seed = _setting("seed", "Run seed.")
    dt_s = _setting("dt_s", "The model's step (s).")
    ego_share = _setting("ego_share", "Fraction of other departing vehicles steered too.")
    use_params = _setting("use_params", "Steer vehicles with the ``nlk.profile`` parameter.")
    lane_change_s = _setting("lane_change_s", "Usual duration of a lane change (s).")
    min_lane_change_s = _setting("min_lane_change_s", "Shortest lane change a person would make (s).")
    intent_hz = _setting("intent_hz", "Glances at SUMO's lane-change wishes per ego and second (Hz).")
    accept_headway_s = _setting("accept_headway_s", "Headway added to SUMO's secure gap (s).")
    lateral_tolerance_m = _setting("lateral_tolerance_m", "Smallest change of the offset written to SUMO (m).")
    stop_speed = _setting("stop_speed_mps", "Below this speed an ego waits: its model is not stepped (m/s).")
    resume_speed = _setting("resume_speed_mps", "From this speed a vehicle is taken (back) (m/s).")
    curve_accel = _setting("curve_accel_mps2", "Lateral acceleration above which an ego is slowed for a curve (m/s^2).")

    def close(self) -> None:
        """Flush and close the recorder (call before closing SUMO)."""
        if self.recorder is not None:
            self.recorder.close(self)

    # ------------------------------------------------------------------ main update
    def _subscribe_sim(self) -> None:
        self.sublane = sublane_model_on(self.api, self.reads.refused)
        self.api.simulation.subscribe(list(SIM_VARS))
        self._subscribed = True
        dt = self._step_s = float(self.api.simulation.getDeltaT())
        self.wishes.schedule(self.settings.intent_hz, dt)
        # gaps of running lane changes are watched at about 10 Hz
        self._watch_every = max(1, int(round(0.1 / dt)))

    def update(self) -> None:
        """One SUMO step: egos leave, are read and advanced, new ones are taken over."""
        api, tab, members = self.api, self.table, self.membership
        t = float(api.simulation.getTime())
        if not self._subscribed:
            self._subscribe_sim()
            departed = list(api.vehicle.getIDList())
            arrived, teleport = [], []
        else:
            r = api.simulation.getSubscriptionResults()
            departed, arrived, teleport = r.get(VAR_DEPARTED, ()), r.get(VAR_ARRIVED, ()), r.get(VAR_TELEPORT_START, ())
        self.counters["steps"] += 1
        # --- leaving egos
        if tab.n and (arrived or teleport):
            row = {v: i for i, v in enumerate(tab.ids)}
            gone = [(row[v], _ARRIVED) for v in arrived if v in row]
            gone += [(row[v], _TELEPORTED) for v in teleport if v in row]
            if gone:
                self._handback([g[0] for g in gone], [g[1] for g in gone], t)
        for v in arrived:
            members.arrived(v)
            self.reads.forget(v)
        # --- read and advance existing egos
        if tab.n:
            self._advance(t)
        self._t_model = t
        # --- new egos and retakes
        new_ids, new_prof = [], []
        for v in departed:
            p = members.ego_profile(v)
            if p is not None and v not in members.handed:
                new_ids.append(v)
                new_prof.append(p)
        if members.handed and self.counters["steps"] % 10 == 0:
            members.retakes(t, new_ids, new_prof, self.net.lane_fault)
        if new_ids:
            self._attach(new_ids, new_prof, t)
        if self.wanted and self.counters["steps"] % 10 == 0:
            members.check_late(t)

    def _advance(self, t: float) -> None:
        fleet, tab, settings = self.fleet, self.table, self.settings
        lanes, pos, v, missing = self.reads.read(tab.ids)
        if missing:
            kept = self._drop(missing, [_REMOVED] * len(missing), t, lanes, pos, v)
            if kept is None:
                return
            lanes, pos, v = kept
            fleet = self.fleet
        # 0) stopped egos (a queue, a red light) wait in the state they stopped in: their
        # drivers hold the wheel, the model is not stepped (rows restored after the steps);
        # one that stopped with its body over a lane line is handed to SUMO, which sorts out
        # the lane it blocks (at a junction's stop line SUMO's junction model would otherwise
        # see it collide with the car beside as both turn)
        still = np.flatnonzero(v < settings.stop_speed_mps)
        if still.size:
            over = self._stopped_over_line(still[self.table.speed_mps[still] >= settings.stop_speed_mps], lanes)
            if over:
                kept = self._drop([k for k, _ in over], [why for _, why in over], t, lanes, pos, v)
                if kept is None:
                    return
                lanes, pos, v = kept
                fleet = self.fleet
                still = np.flatnonzero(v < settings.stop_speed_mps)
        # a model state that is not finite or not sane (a fault) is never placed: the kernel
        # checks it before and after its steps
        # 1) 100 Hz sub-steps from the model's time to SUMO's time
        tab.speed_mps = v.copy()
        dt_s = settings.dt_s
        nsub = max(int(round((t - self._t_model) / dt_s)) if self._t_model is not None else 0, 0)
        rec = self.recorder
        t0 = self._t_model
        w0 = time.perf_counter()
        if rec is None:
            held = fleet.held_state(still) if still.size else None
            ok = fleet.advance(v, nsub, health=True)
            if held is not None:
                fleet.restore_state(held)
        else:       # recorded 100 Hz rows: a sick ego is handed back before its first row
            sick = ~fleet.healthy()
            if sick.any():
                lanes, pos, v = self._hand_back_sick(sick, lanes, pos, v, t)
                if not tab.n:
                    return
                fleet = self.fleet
                still = np.flatnonzero(v < settings.stop_speed_mps)
            held = fleet.held_state(still) if still.size else None
            for k in range(nsub):
                fleet.step(v)
                if held is not None:
                    fleet.restore_state(held)
                rec.collect(self, t0 + (k + 1) * dt_s)
            ok = fleet.healthy()
        self.counters["wall_core_s"] += time.perf_counter() - w0
        self.counters["substeps"] += nsub
        if not ok.all():
            lanes, pos, v = self._hand_back_sick(~ok, lanes, pos, v, t)
            if not tab.n:
                return
            fleet = self.fleet
        # 2) where SUMO has the vehicles: arc length of the front on the SUMO lane's line
        if lanes != tab.sumo_lane_id:
            lost, lost_why = self.anchoring.follow_sumo_lanes(fleet, lanes, t)
            if lost:
                kept = self._drop(lost, lost_why, t, lanes, pos, v)
                if kept is None:
                    return
                lanes, pos, v = kept
                fleet = self.fleet
        s_sumo = tab.sumo_lane_start_m + pos * tab.sumo_lane_factor
        # 3) re-anchor the model's longitudinal position to SUMO's: move the model along its
        # line by the shift (mm to cm), keeping d and the heading error
        shift, d_front = fleet.move_front_to(tab.sumo_line, s_sumo, tab.front_to_cg_m, MAX_SHIFT_M)
        if not (np.abs(shift) <= MAX_SHIFT_M).all():    # (NaN too) these were left as they were
            bad = np.flatnonzero(~(np.abs(shift) <= MAX_SHIFT_M)).tolist()
            kept = self._drop(bad, [HandbackReason.JUMPED.handback(shift_m=shift[i]) for i in bad], t,
                              lanes, pos, v, shift, s_sumo, d_front)
            if kept is None:
                return
            lanes, pos, v, shift, s_sumo, d_front = kept
            fleet = self.fleet
        s_new = fleet.s_m
        self.last = {"shift": shift, "v": v}
        # 4) chain bookkeeping for the model line (continuations near the end of a line)
        soff, lost, lost_why = self.anchoring.continue_model_lines(fleet, s_new, t)
        s_sumo = s_sumo - soff
        if lost:
            kept = self._drop(lost, lost_why, t, lanes, pos, v, s_sumo, d_front)
            if kept is None:
                return
            lanes, pos, v, s_sumo, d_front = kept
            fleet = self.fleet
        # 5) at each ego's glance: no cutting into an occupied lane; lane changes wanted by
        # SUMO or requested
        glance = self.wishes.glance_due(self.counters["steps"], tab.n)
        lc = self.lane_changes
        # (an ego still easing in from its take-over keeps its aim through a new cap)
        judged = (glance & ~tab.changing).nonzero()[0]
        aims = fleet.aim_now_m(judged)
        lc.keep_out_of_occupied_lanes(fleet, glance, lanes, pos)
        lc.keep_clear_of_neighbours(fleet, glance, lanes, pos)
        fleet.keep_aim_through_caps(judged, aims)
        if settings.curve_accel_mps2 > 0.0:
            g = glance.nonzero()[0]
            slow_for_curves(self.api, self.lines, [tab.ids[i] for i in g.tolist()], fleet.line[g], fleet.s_m[g],
                            tab.speed_mps[g], self.counters, settings.curve_accel_mps2)
        gone, why = lc.start_wished(fleet, t, lanes, pos, glance)
        if gone:
            self._handback(gone, why, t)
            if not tab.n:
                return
            s_sumo, d_front = np.delete(s_sumo, gone), np.delete(d_front, gone)
        if tab.changing.any() and self.counters["steps"] % self._watch_every == 0:
            lc.watch(fleet, t)
        # 6) lateral offset of the front bumper on the SUMO lane (the shift along the lane
        # leaves it as projected above); switch the SUMO lane at the crossing
        self._place(t, None, s_sumo, d_front)

    # ------------------------------------------------------------------ placement
    def _place(self, t: float, idx=None, s_hint=None, d_front=None) -> None:
        """Write the lateral offset of the front bumper of egos ``idx`` (default all) to SUMO.

        ``s_hint`` is the front's arc length on its SUMO lane's line (from SUMO's lane position);
        ``d_front`` its offset there, if known.
        """
        fleet, lines, tab = self.fleet, self.lines, self.table
        every = idx is None         # all egos, in order
        idx = np.arange(tab.n) if every else np.asarray(idx, int)
        veh = fleet.vehicle
        chg = tab.changing[idx].nonzero()[0]
        fronts = None
        if d_front is None:
            fx, fy, _ = model_to_sumo(veh.x_m[idx], veh.y_m[idx], veh.yaw_rad[idx], tab.front_to_cg_m[idx])
            s_f, d_f = kernel.track(lines, tab.sumo_line[idx], fx, fy, s_hint)
            fronts = (fx, fy)
        else:
            s_f, d_f = s_hint.copy(), d_front.copy()
        if chg.size:
            self.lane_changes.cross_lane_lines(fleet, t, idx, chg, fronts, s_f, d_f)
        # a front more than a lane width (at least 3 m) from its lane's centre has left the lane
        # (a turn or kink sharper than the driver can take at SUMO's speed): SUMO takes over
        sl = tab.sumo_line if every else tab.sumo_line[idx]
        # the offset from SUMO's lane centre (the line is the lane shapes smoothed: SUMO's centre
        # lies up to the smoothing bound beside it); it too stays within the lane width
        d_w = d_f - self.net.centre_offset_m(sl, s_f)
        # ... and where the body is inside the line's lane, SUMO has it inside SUMO's lane (at a
        # corner the line rounds, SUMO's centre lies up to a metre beside it); beyond the line's
        # lane edge, beyond SUMO's by as much (a lane change crosses as it goes)
        inside = np.maximum(0.5 * (lines.width_at(sl, s_f) - tab.body_width_m[idx]), 0.0)
        lim = inside + np.maximum(np.abs(d_f) - inside, 0.0)
        lim[chg] = np.inf
        d_w = np.minimum(np.maximum(d_w, -lim), lim)
        # ... and keeps its lateral gap to the bodies beside (the model aims so; where its lag or
        # SUMO's kinked lane centre takes the body closer, SUMO's body is moved toward the bound,
        # by at most 0.3 m at 1 m/s: lane_change_policy.beside_hold_m)
        held = beside_hold_m(d_w, tab.beside_low_m[idx], tab.beside_high_m[idx], tab.beside_held_m[idx],
                             self._step_s)
        held[chg] = 0.0
        tab.beside_held_m[idx] = held
        self.counters["beside_holds"] += int(np.count_nonzero(held))
        d_w = d_w + held
        bad = kernel.off_lane(lines, sl, s_f, d_f, LEFT_LANE_MIN_M, 10.0)
        bad_w = kernel.off_lane(lines, sl, s_f, d_w, LEFT_LANE_MIN_M, 10.0)
        if bad_w.size:
            bad = np.union1d(bad, bad_w)
        if bad.size:
            sb = s_f[bad]
            fin = np.isfinite(sb) & np.isfinite(d_f[bad])
            width = kernel.frame(lines, sl[bad], np.where(fin, sb, 0.0))[4]
            why = [HandbackReason.LEFT_LANE.handback(offset_m=d_f[k], width_m=w) if f else _OFFSET_NOT_FINITE
                   for k, w, f in zip(bad.tolist(), width.tolist(), fin.tolist())]
            self._handback(list(idx[bad]), why, t)
            return
        # on junction lanes with foes the body is kept inside the lane (SUMO's conflict model)
        slane = tab.sumo_lane_id
        if every:       # (one search of the joined ids: ten times cheaper than a test of each)
            on_junction = (list(compress(range(len(slane)), map(_IS_JUNCTION, slane)))
                           if "\0:" in "\0" + "\0".join(slane) else [])
        else:
            on_junction = [k for k, i in enumerate(idx.tolist()) if slane[i][:1] == ":"]
        if on_junction:
            net, vps = self.net, fleet.vehicle_params
            for k in on_junction:
                i = int(idx[k])
                lim = net.conflict_offset_limit_m(slane[i], vps[i].width_m)
                if abs(d_w[k]) > lim:
                    d_w[k] = math.copysign(lim, d_w[k])
        ids = tab.ids
        tol = self.settings.lateral_tolerance_m
        if tol > 0:
            # each write is a socket round trip through TraCI: skip changes below the tolerance
            # (SUMO keeps the offset between steps with its lane changing off)
            written = tab.written_offset_m
            w = np.abs(d_w - written[idx]) >= tol
            w |= ~np.isfinite(written[idx])
            every = every and bool(w.all())
            idx, d_w = idx[w], d_w[w]
            written[idx] = d_w
        if every:
            self.reads.write_offsets(ids, d_w.tolist())
        else:
            self.reads.write_offsets([ids[i] for i in idx.tolist()], d_w.tolist())
        moved = self.lane_changes.moved
        if moved:
            self.last["moved"] = list(moved)
            moved.clear()

    # ------------------------------------------------------------------ membership
    def _attach(self, ids, profs, t: float) -> None:
        """Take over vehicles ``ids`` (profiles ``profs``) fit to steer: Fleet rows in steady
        state at SUMO's position, table rows, and their first placement."""
        tab, lines = self.table, self.lines
        adm = self.membership.admit(ids, profs, t, self.anchoring.route, self.net.chain_from)
        if not adm:
            return
        if self._t_model is None:
            self._t_model = t
        ok_ids = [a.vid for a in adm]
        chains = [a.chain for a in adm]
        speeds = [a.speed_mps for a in adm]
        line_ids = np.array([c.line for c in chains])
        s_f = np.array([a.s_front_m for a in adm])
        # SUMO's lateral offset of the front is from SUMO's lane centre; the model's is from the line
        d_f = np.array([a.d_front_m for a in adm]) + self.net.centre_offset_m(line_ids, s_f)
        f2cg = np.array([a.front_to_cg_m for a in adm])
        # front bumper on the lane at lateral offset, heading along the lane -> centre of gravity
        xf, yf = lines.point_at(line_ids, s_f, d_f)
        h = lines.heading_at(line_ids, s_f)
        _, _, ang = model_to_sumo(0.0, 0.0, h, 0.0)
        xc, yc, _ = sumo_to_model(xf, yf, ang, f2cg)
        s_c, d_c = lines.project(line_ids, xc, yc, s_hint=s_f - f2cg)
        new = Fleet(lines, [a.profile for a in adm], line_ids, keys=ok_ids, vehicle=[a.vehicle for a in adm],
                    seed=self.settings.seed, dt_s=self.settings.dt_s)
        # in the steady state of each profile on its path at SUMO's lateral position, the aim easing
        # from there to the preferred offset over a lane change's time
        new.place(s_c, d_c, 0.0, np.array(speeds), ease_s=self.settings.lane_change_s)
        if self.fleet is None or tab.n == 0:
            self.fleet = new
        else:
            self.fleet.extend(new)
        k = len(ok_ids)
        tab.append(k, ids=ok_ids, model_chain=chains, sumo_chain=chains, sumo_lane_id=[c.lanes[0] for c in chains],
                   speed_mps=speeds, front_to_cg_m=f2cg, body_width_m=[a.vehicle.width_m for a in adm],
                   sumo_line=line_ids,
                   sumo_lane_start_m=[c.starts[0] for c in chains], sumo_lane_factor=[c.factors[0] for c in chains],
                   model_lane_to_m=[c.starts[1] if len(c.starts) > 1 else np.inf for c in chains],
                   wish_after_s=t + 1.0)
        self.membership.taken(ok_ids, t)
        if self.recorder is not None:
            self.recorder.attached(self, ok_ids, t)
        n0 = tab.n - k
        self._place(t, np.arange(n0, tab.n), s_f)

    def _handback(self, idx, reasons, t: float) -> None:
        """Egos at rows ``idx`` leave NLK (one :class:`Handback` each in ``reasons``)."""
        idx = list(idx)
        tab = self.table
        if self.recorder is not None:
            self.recorder.detached(self, [tab.ids[i] for i in idx])
        profiles = self.fleet.profiles
        for i, why in zip(idx, reasons):
            self.membership.release(tab.ids[i], profiles[i], why, t)
        keep = _rows_kept(tab.n, idx)
        self.fleet.remove(idx)
        tab.take(keep)       # (indexing with an index array copies)

    def _stopped_over_line(self, stopping, lanes) -> list:
        """(row, hand-back) of the egos ``stopping`` (stopped in this step) whose body, where
        SUMO has it, reaches over a line of their (normal) lane."""
        tab, net, lateral = self.table, self.net, self.api.vehicle.getLateralLanePosition
        out = []
        for i in stopping.tolist():
            if not lanes[i] or lanes[i][:1] == ":":
                continue
            d = float(lateral(tab.ids[i]))
            w = net.lane(lanes[i]).width
            if body_over_line(d, w, float(tab.body_width_m[i])):
                out.append((i, HandbackReason.STOPPED_OVER_LINE.handback(offset_m=d, width_m=w)))
        return out

    def _drop(self, rows, reasons, t, lanes, *arrays):
        """Hand back the egos at ``rows`` (indices into this step's arrays, with one reason
        each) and return ``lanes`` and ``arrays`` without them, or None when no ego is left."""
        self._handback(rows, reasons, t)
        if not self.table.n:
            return None
        keep = _rows_kept(len(lanes), rows)
        return ([lanes[i] for i in keep], *(a[keep] for a in arrays))

    def _hand_back_sick(self, sick, lanes, pos, v, t):
        """Hand back egos whose model state is not finite or not sane; returns the kept rows."""
        bad = np.flatnonzero(sick).tolist()
        self._handback(bad, [_MODEL_FAULT] * len(bad), t)
        keep = np.flatnonzero(~sick)
        return [lanes[i] for i in keep], pos[keep], v[keep]
