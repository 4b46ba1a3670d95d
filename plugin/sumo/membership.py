"""Which SUMO vehicles NLK steers: choosing egos, taking them over, handing them back to SUMO's
own lateral model and taking them back.

Every hand-back has a :class:`HandbackReason`; its message (in the one warning per vehicle
and in the ``handback`` :class:`Event`) is built from the reason's template, and decisions
(whether a retake must wait for SUMO's own lane change, whether a take-over is a retake) are
made on the reason, never on the message.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import zlib
from dataclasses import dataclass
from typing import NamedTuple

from ..driver import in_lane_limit_m
from ..errors import NLKError
from ..profiles import Profile, load_profile
from ..vehicle import VehicleParams
from .frames import front_to_cg_m
from .lane_change_policy import continuation, route_room
from .lanes import LaneShapeFault

log = logging.getLogger("nlk.sumo")

PARAM_KEY = "nlk.profile"


class HandbackReason(enum.Enum):
    """Why an ego is handed back to SUMO (or not taken over); the value is the message
    template, filled by :meth:`handback`."""

    ARRIVED = "arrived"
    TELEPORTED = "teleported by SUMO"
    REMOVED = "removed from the simulation (by another client?)"
    MODEL_FAULT = "model state not finite or not sane (a fault in the model)"
    NO_LANE = "on no lane (SUMO gives it no lane: parking or teleporting)"
    STOPPED_OVER_LINE = "stopped with its body over a lane line ({offset_m:+.1f} m from the centre of a {width_m:.1f} m lane)"
    OFFSET_NOT_FINITE = "model lateral offset not finite"
    JUMPED = "SUMO position {shift_m:+.1f} m from the model's"
    LEFT_LANE = "left its lane ({offset_m:+.1f} m from the centre of a {width_m:.1f} m lane)"
    JUNCTION_TURN = "junction turn {turn!r} of {radius_m:.0f} m radius (tighter than the driver model previews)"
    LANE_JOG = ("junction lane {turn!r} shifts the lane {shift_m:.1f} m sideways and heads on (a jog in SUMO's "
                "lane shapes, as where lanes are added or dropped; no turn a driver follows)")
    #: Reported once per place by the lane network, not per vehicle (see :data:`QUIET`).
    SHARP_SHAPE = ("lane shapes at {turn!r} too sharp to drive ({radius_m:.0f} m radius smoothed, tighter than "
                   "the driver model previews)")
    LANE_NOT_IN_SEQUENCE = "on lane {lane!r}, which its lane sequence does not contain"
    NO_ROOM = ("no room to change lanes as a person would ({room_m:.0f} m left for {changes} lane change(s) "
               "at {speed_mps:.1f} m/s)")
    ON_JUNCTION = "on junction lane {lane!r}"
    NOT_ON_ROUTE = "lane {lane!r} is not on its route"
    NO_LANE_SEQUENCE = "lane sequence from {lane} cannot be built ({error})"
    #: Not yet moving when it departed or was to be taken back: taken over quietly once it moves.
    SLOW = "slower than the speed to take it over"

    def handback(self, **fields) -> "Handback":
        """This reason with its message (the template filled with ``fields``)."""
        return Handback(self, self.value.format(**fields))


#: Hand-backs logged at info level: their place is reported once, not each vehicle there.
QUIET = frozenset({HandbackReason.SHARP_SHAPE})


def sumo_body(vehicle: VehicleParams, width_m: float, length_m: float) -> VehicleParams:
    """``vehicle`` with the body SUMO gives the vehicle (its vType's width and length, m,
    within the parameters' ranges): the driver keeps that body in the lane. Its dynamics stay
    the profile's vehicle."""
    fields = {f.name: f for f in dataclasses.fields(VehicleParams)}
    lo_w, hi_w = fields["width_m"].metadata["range"]
    lo_l, hi_l = fields["length_m"].metadata["range"]
    return vehicle.replace(width_m=min(max(float(width_m), lo_w), hi_w), length_m=min(max(float(length_m), lo_l), hi_l))


class Handback(NamedTuple):
    """A hand-back: its reason and its message."""

    reason: HandbackReason
    message: str


@dataclass
class Event:
    """Something that happened to a vehicle, at SUMO time ``time_s``.

    ``kind``: attach, handback, retake, arrived, late, lane_change, jog. ``reason``: for a
    hand-back its message, for a lane change "left in 6.0 s", "right in 4.2 s", "by SUMO" or
    "aborted (...)", for a jog its shift and the lane after it ("3.3 m at E2_0"). ``cause``: for
    a hand-back its :class:`HandbackReason`.
    """

    time_s: float
    vehicle: str
    kind: str
    reason: str = ""
    cause: HandbackReason | None = None


class Handed(NamedTuple):
    """A vehicle handed back: its profile, why, and since when (SUMO time, s)."""

    profile: Profile
    reason: HandbackReason
    since_s: float


class Admitted(NamedTuple):
    """A vehicle found fit to steer, as read from SUMO at take-over."""

    vid: str
    profile: Profile
    chain: object
    s_front_m: float        # arc length of the front bumper on the chain's line
    d_front_m: float        # SUMO's lateral offset of the front bumper
    speed_mps: float
    front_to_cg_m: float
    vehicle: VehicleParams  # its profile's vehicle with SUMO's body (width and length)


#: Lateral offset (m) within which a vehicle whose body is wider than its lane counts as
#: inside it (:func:`body_over_line`): centred, up to rounding.
OVER_LINE_SLACK_M = 0.05


def body_over_line(offset_m: float, lane_width_m: float, body_width_m: float) -> bool:
    """Whether a body ``body_width_m`` wide at SUMO's lateral offset ``offset_m`` from its lane's
    centre reaches over a line of its lane (``lane_width_m``; all m). A body wider than its lane
    is over a line only when it is off centre by more than :data:`OVER_LINE_SLACK_M`."""
    return abs(offset_m) > max(float(in_lane_limit_m(lane_width_m, body_width_m, 0.0)), OVER_LINE_SLACK_M)


class Membership:
    """The egos' comings and goings.

    Parameters
    ----------
    api : module
        ``libsumo`` or ``traci`` (or a traci connection, or a wrapper).
    reads : StepReads
        For the subscriptions under TraCI and the errors SUMO refuses calls with.
    settings : AdapterSettings
        ``seed``, ``ego_share``, ``use_params``, ``resume_speed_mps``.
    profiles : sequence of str or Profile
        Profiles for egos given by id and for ``ego_share``.
    egos : mapping of id to profile, or sequence of ids, optional
        As :class:`~nlk.plugin.sumo.controller.NLKController` takes them.
    """

    def __init__(self, api, reads, settings, profiles, egos, counters: dict | None = None) -> None:
        self.api = api
        self.reads = reads
        self.settings = settings
        self._profile_cache: dict = {}
        self.profiles = [self.profile(p) for p in profiles]
        if egos is None:
            self.wanted: dict = {}
        elif isinstance(egos, dict):
            self.wanted = {str(k): self.profile(v) for k, v in egos.items()}
        else:
            self.wanted = {str(v): self.profiles[i % len(self.profiles)] for i, v in enumerate(egos)}
        self.events: list[Event] = []
        self.warned: set = set()
        self.handed: dict = {}      # id -> Handed
        self._decided: dict = {}    # id -> profile or None (not an ego)
        self._lcmode: dict = {}     # id -> SUMO's lane-change mode before NLK took it
        #: the controller's counters; ``deferred_over_line``: take-overs put off because SUMO had
        #: the body over a line of its lane (see admit)
        self.counters = {"deferred_over_line": 0} if counters is None else counters

    # ------------------------------------------------------------------ profiles
    def profile(self, spec) -> Profile:
        """A profile by built-in name, path or Profile (each loaded once)."""
        key = spec if isinstance(spec, str) else id(spec)
        p = self._profile_cache.get(key)
        if p is None:
            p = self._profile_cache[key] = load_profile(spec)
        return p

    def want(self, vid: str, profile) -> Profile:
        """Steer ``vid`` with ``profile`` (from when it is next taken over)."""
        prof = self.wanted[vid] = self.profile(profile)
        self._decided.pop(vid, None)
        return prof

    def ego_profile(self, vid: str):
        """The profile vehicle ``vid`` is steered with, or None (not an ego); decided once."""
        if vid in self._decided:
            return self._decided[vid]
        prof = self.wanted.get(vid)
        V = self.api.vehicle
        s = self.settings
        if prof is None and s.use_params:
            try:
                spec = V.getParameter(vid, PARAM_KEY)
                if not spec:
                    spec = self.api.vehicletype.getParameter(V.getTypeID(vid), PARAM_KEY)
            except self.reads.refused:      # gone again (removed by another step listener)
                return None
            if spec:
                try:
                    prof = self.profile(spec)
                except NLKError as exc:
                    self.warn_once(vid, f"profile {spec!r} cannot be loaded ({exc}); left to SUMO")
        if prof is None and s.ego_share > 0 and self.profiles:
            h = zlib.crc32(f"{s.seed}:{vid}".encode()) / 2 ** 32
            if h < s.ego_share:
                prof = self.profiles[zlib.crc32(vid.encode()) % len(self.profiles)]
        self._decided[vid] = prof
        return prof

    # ------------------------------------------------------------------ reports
    def warn_once(self, vid: str, msg: str) -> None:
        """One warning per vehicle (further ones at debug level)."""
        if vid not in self.warned:
            self.warned.add(vid)
            log.warning("NLK: vehicle %s: %s", vid, msg)
        else:
            log.debug("NLK: vehicle %s: %s", vid, msg)

    def handed_back(self, vid: str, prof, why: Handback, t: float) -> None:
        """Record that ``vid`` is left to SUMO (one warning, or for a reason in :data:`QUIET` an
        info line; a ``handback`` event)."""
        self.handed[vid] = Handed(prof, why.reason, t)
        if why.reason in QUIET:
            log.info("NLK: vehicle %s: %s: handed back to SUMO's lateral model", vid, why.message)
        else:
            self.warn_once(vid, f"{why.message}: handed back to SUMO's lateral model")
        self.events.append(Event(t, vid, "handback", why.message, why.reason))

    # ------------------------------------------------------------------ taking over
    def admit(self, ids, profs, t: float, route_of, chain_from) -> list:
        """Read the vehicles ``ids`` to be taken over (profiles ``profs``) and return those fit
        to steer as :class:`Admitted`, SUMO's own lane changing switched off for them; the
        others are left to SUMO (one warning, or quietly while they are slow or while SUMO has
        the body over a line of its lane: ``counters["deferred_over_line"]`` counts those).
        ``route_of(vid, lane)`` gives (route, index) or (None, None), ``chain_from(lane,
        route, index, prefer=)`` the lane sequence (through the lanes SUMO will take)."""
        V, refused = self.api.vehicle, self.reads.refused
        out = []
        for vid, prof in zip(ids, profs):
            try:
                lane = V.getLaneID(vid)
                p = V.getLanePosition(vid)
                sp = V.getSpeed(vid)
                lat = V.getLateralLanePosition(vid)
                length = V.getLength(vid)
                width = V.getWidth(vid)
                best = self.reads.best_lanes(vid)
            except refused as exc:      # gone again (arrived at once, removed by another listener)
                self.warn_once(vid, f"cannot be read ({exc}); left to SUMO")
                continue
            why = None
            if not lane or lane.startswith(":"):
                why = HandbackReason.ON_JUNCTION.handback(lane=lane)
            elif sp < self.settings.resume_speed_mps:
                self.handed[vid] = Handed(prof, HandbackReason.SLOW, t - 1.0)   # quietly: taken when it is moving
                continue
            elif body_over_line(lat, self.api.lane.getWidth(lane), width):
                # SUMO has its body over a line of its lane (its own lane change or merge under
                # way): taken when the body is inside the lane, not started with a departure (a
                # body wider than its lane, when it is centred)
                self.counters["deferred_over_line"] += 1
                self.handed.setdefault(vid, Handed(prof, HandbackReason.SLOW, t - 1.0))
                continue
            route, ri = (None, None) if why else route_of(vid, lane)
            if why is None and route is None:
                why = HandbackReason.NOT_ON_ROUTE.handback(lane=lane)
            if why:
                self.handed_back(vid, prof, why, t)
                continue
            try:
                ch = chain_from(lane, route, ri, prefer=continuation(best, lane))
            except LaneShapeFault as exc:       # (reported once for the place)
                self.handed_back(vid, prof, HandbackReason.SHARP_SHAPE.handback(turn=lane, radius_m=exc.radius_m), t)
                continue
            except Exception as exc:    # noqa: BLE001
                # The one broad guard of the adapter: the lane sequence is built from the geometry
                # of the user's network (any imported network), where an unforeseen shape must
                # leave that one vehicle to SUMO with a warning, never end the user's simulation.
                self.handed_back(vid, prof, HandbackReason.NO_LANE_SEQUENCE.handback(lane=lane, error=exc), t)
                continue
            vp = sumo_body(prof.vehicle(), width, length)
            out.append(Admitted(vid, prof, ch, ch.starts[0] + p * ch.factors[0], lat, sp,
                                float(front_to_cg_m(length, vp.cg_to_front_m, vp.cg_to_rear_m)), vp))
            if self._lcmode.get(vid) is None:
                self._lcmode[vid] = V.getLaneChangeMode(vid)
            V.setLaneChangeMode(vid, 0)
            self.reads.subscribe(vid)
        return out

    def taken(self, ids, t: float) -> None:
        """The vehicles ``ids`` are steered from now on (``attach`` or ``retake`` events)."""
        handed = self.handed
        for vid in ids:
            was = handed.pop(vid, None)
            kind = "retake" if was is not None and was.reason is not HandbackReason.SLOW else "attach"
            self.events.append(Event(t, vid, kind))

    # ------------------------------------------------------------------ handing back
    def release(self, vid: str, prof, why: Handback, t: float) -> None:
        """Ego ``vid`` is no longer steered: it arrived, or is handed back to SUMO's lateral
        model (its subscription ended, its lane-change mode restored)."""
        if why.reason is HandbackReason.ARRIVED:
            log.info("NLK: vehicle %s arrived", vid)
            self.events.append(Event(t, vid, "arrived"))
            self._lcmode.pop(vid, None)
            return
        self.handed_back(vid, prof, why, t)
        try:
            self.reads.unsubscribe(vid)
            mode = self._lcmode.get(vid)
            if mode is not None:
                self.api.vehicle.setLaneChangeMode(vid, mode)
        except self.reads.refused:      # it is gone (removed): nothing to restore
            pass

    def arrived(self, vid: str) -> None:
        """Vehicle ``vid`` left the simulation: forget that it was handed back."""
        self.handed.pop(vid, None)

    def retakes(self, t: float, new_ids: list, new_prof: list, lane_fault=None) -> None:
        """Append to ``new_ids`` (``new_prof``) the vehicles handed back at least 1 s ago that can
        be steered again: present, on a normal lane (one without a ``lane_fault(lane)``, if
        given), moving; after no room to change lanes, also back on a lane that continues along
        the route and near its centre (SUMO's own lane change done)."""
        V, resume = self.api.vehicle, self.settings.resume_speed_mps
        present = None
        for vid, (prof, reason, since) in list(self.handed.items()):
            if t - since < 1.0 or vid in new_ids:
                continue
            if present is None:
                present = set(V.getIDList())
            if vid not in present:
                continue
            lane = V.getLaneID(vid)
            if lane.startswith(":") or V.getSpeed(vid) < resume:
                continue
            if lane_fault is not None and lane_fault(lane) is not None:
                continue
            if reason is HandbackReason.NO_ROOM:
                # SUMO's own lane change first: back on a lane that continues along the route
                if route_room(V.getBestLanes(vid), lane, V.getLanePosition(vid))[1] != 0 or \
                        abs(V.getLateralLanePosition(vid)) > 0.5:
                    continue
            new_ids.append(vid)
            new_prof.append(prof)

    def check_late(self, t: float) -> None:
        """Wanted egos still waiting for insertion: one warning each (and a ``late`` event)."""
        for vid in self.api.simulation.getPendingVehicles():
            if vid in self.wanted and vid not in self.warned:
                self.warn_once(vid, f"departs late (still waiting for insertion at {t:g} s); "
                                    "NLK takes over when it departs")
                self.events.append(Event(t, vid, "late"))
