"""The SUMO side of the adapter: which API, the errors it refuses calls with, the bound fast
calls, and what is read from SUMO each step.

Under libsumo egos are read with getters (cheaper than a vehicle subscription, which costs
SUMO work every step and, in libsumo 1.28, makes the next step raise when another script
removes the vehicle); under TraCI with one subscription read per step (a socket round trip per
getter would be far dearer). :class:`StepReads` keeps this step's readings (lane positions and
speeds of the egos, the vehicles on each lane asked for) so the gap checks make no second call.
"""

from __future__ import annotations

import sys
import types
from collections import deque

import numpy as np

# TraCI variable ids (the same values in libsumo)
VAR_LANE_ID, VAR_LANEPOSITION, VAR_SPEED = 0x51, 0x56, 0x40
VAR_DEPARTED, VAR_ARRIVED, VAR_TELEPORT_START = 0x74, 0x7A, 0x76
#: What the egos' subscription under TraCI asks for, and the simulation's.
EGO_VARS = (VAR_LANE_ID, VAR_LANEPOSITION, VAR_SPEED)
SIM_VARS = (VAR_DEPARTED, VAR_ARRIVED, VAR_TELEPORT_START)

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


def api_module(api):
    """``api`` itself, or (None) libsumo if it has a simulation loaded, else traci."""
    if api is not None:
        return api
    import libsumo
    if libsumo.simulation.isLoaded():
        return libsumo
    import traci
    return traci


def refusals(api) -> tuple:
    """The exception classes with which SUMO refuses one call and goes on (an unknown vehicle
    or lane, a move it does not allow): ``TraCIException`` of TraCI and of libsumo (libsumo
    has its own class and rebinds ``traci.exceptions.TraCIException`` to it on import, while
    TraCI's connection keeps raising the original). ``FatalTraCIError`` (the connection is
    gone, no simulation is loaded) is left out on purpose: the run is over and must say so."""
    import traci.connection
    import traci.exceptions
    found = [traci.connection.TraCIException, traci.exceptions.TraCIException,
             getattr(api, "TraCIException", None)]
    lib = sys.modules.get("libsumo")
    if lib is not None:
        found.append(getattr(lib, "TraCIException", None))
    out = []
    for cls in found:
        if isinstance(cls, type) and issubclass(cls, Exception) and cls not in out:
            out.append(cls)
    return tuple(out)


class StepReads:
    """This step's readings of the egos and of the vehicles around them.

    Parameters
    ----------
    api : module
        ``libsumo`` or ``traci`` (or a traci connection, or a wrapper).
    hot : namespace
        The bound calls of :func:`hot_calls`.
    getters : bool
        Read egos with getters (libsumo) rather than from a subscription (TraCI).
    """

    def __init__(self, api, hot, getters: bool) -> None:
        self.api = api
        self.hot = hot
        self.getters = bool(getters)
        self.refused = refusals(api)
        # this step's lane positions (m) and speeds (m/s) of the egos read, as lists, and the
        # row of each ego id in them (rebuilt when the ids change, not every step)
        self.pos_l: list = []
        self.spd_l: list = []
        self.row: dict = {}
        self._row_ids: list | None = None
        self._row_len = -1
        self.occupied: dict = {}        # this step's [(id, lane position)] per lane, as asked
        self._vinfo: dict = {}          # id -> vinfo(id), dropped on arrival

    # ------------------------------------------------------------------ egos
    def read(self, ids):
        """Lane id, lane position and speed of ``ids``, and the rows of those SUMO no longer
        knows (removed by another client or script): ``(lanes, pos, speed, missing)``."""
        self.occupied = {}
        missing = []
        if self.getters:
            hot = self.hot
            try:
                lanes = list(map(hot.getLaneID, ids))
                pos_l = list(map(hot.getLanePosition, ids))
                spd_l = list(map(hot.getSpeed, ids))
            except self.refused:        # (one is gone: ego by ego, to find which)
                lanes, pos_l, spd_l = [], [], []
                for i, v in enumerate(ids):
                    try:
                        ln, p, sp = hot.getLaneID(v), hot.getLanePosition(v), hot.getSpeed(v)
                    except self.refused:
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
                empty = {VAR_LANE_ID: "", VAR_LANEPOSITION: 0.0, VAR_SPEED: 0.0}
                rs = [empty if r is None else r for r in rs]
            lanes = [r[VAR_LANE_ID] for r in rs]
            pos_l = [r[VAR_LANEPOSITION] for r in rs]
            spd_l = [r[VAR_SPEED] for r in rs]
        # the egos' positions and speeds of this step, for the gap checks (no further call)
        self.pos_l, self.spd_l = pos_l, spd_l
        if ids is not self._row_ids or len(ids) != self._row_len:
            # (the list is kept, so its identity cannot pass to another; attaching extends it)
            self.row = {vid: k for k, vid in enumerate(ids)}
            self._row_ids, self._row_len = ids, len(ids)
        if missing:
            gone = set(missing)
            self.row = {vid: k for k, vid in enumerate(ids) if k not in gone}
            self._row_ids = None        # (this step's only)
        return lanes, np.array(pos_l, float), np.array(spd_l, float), missing

    def subscribe(self, vid: str) -> None:
        """Under TraCI: subscribe to ego ``vid``'s lane, lane position and speed."""
        if not self.getters:
            self.api.vehicle.subscribe(vid, list(EGO_VARS))

    def unsubscribe(self, vid: str) -> None:
        """Under TraCI: end ego ``vid``'s subscription."""
        if not self.getters:
            self.api.vehicle.unsubscribe(vid)

    # ------------------------------------------------------------------ around the egos
    def lane_vehicles(self, lane_id: str) -> list:
        """[(id, lane position)] of the vehicles on a lane at this step (one call per lane and
        step; egos' positions from this step's read)."""
        here = self.occupied.get(lane_id)
        if here is None:
            row, pos_l, lane_pos = self.row.get, self.pos_l, self.lane_pos
            here = self.occupied[lane_id] = [(nid, pos_l[r] if (r := row(nid)) is not None else lane_pos(nid))
                                             for nid in self.hot.getLastStepVehicleIDs(lane_id)]
        return here

    def lane_pos(self, vid: str) -> float:
        """Lane position of a vehicle (m): an ego's from this step's read (no call)."""
        r = self.row.get(vid)
        return float(self.pos_l[r]) if r is not None else float(self.api.vehicle.getLanePosition(vid))

    def speed_of(self, vid: str) -> float:
        """Speed of a vehicle (m/s): an ego's from this step's read (no call)."""
        r = self.row.get(vid)
        return float(self.spd_l[r]) if r is not None else float(self.api.vehicle.getSpeed(vid))

    def vinfo(self, vid: str) -> tuple:
        """(length, minGap, decel, width, minGapLat) of a vehicle (m, m, m/s^2, m, m), cached
        until it arrives (each is a round trip through TraCI)."""
        info = self._vinfo.get(vid)
        if info is None:
            V = self.api.vehicle
            info = self._vinfo[vid] = (float(V.getLength(vid)), float(V.getMinGap(vid)), float(V.getDecel(vid)),
                                       float(V.getWidth(vid)), float(V.getMinGapLat(vid)))
        return info

    def lateral_of(self, vid: str) -> float:
        """SUMO's lateral offset of a vehicle from its lane's centre (m, + left)."""
        return float(self.api.vehicle.getLateralLanePosition(vid))

    def forget(self, vid: str) -> None:
        """Drop what is kept about vehicle ``vid`` (it arrived)."""
        self._vinfo.pop(vid, None)

    def gap_secure(self, rear: str, x_rear: float, v_rear: float, front: str, x_front: float,
                   v_front: float) -> tuple:
        """(gap, secure gap) in m of vehicle ``rear`` behind ``front`` at lane positions
        ``x_rear`` < ``x_front`` (fronts, on one lane's axis) and speeds ``v_rear``, ``v_front``:
        bumper to bumper less the rear's minGap, and the rear's secure gap from SUMO's
        car-following model."""
        length_f, _, decel_f, _, _ = self.vinfo(front)
        gap = x_front - length_f - x_rear - self.vinfo(rear)[1]
        return gap, float(self.hot.getSecureGap(rear, v_rear, v_front, decel_f, front))

    def best_lanes(self, vid: str):
        """SUMO's best lanes of vehicle ``vid`` (``vehicle.getBestLanes``)."""
        return self.api.vehicle.getBestLanes(vid)

    # ------------------------------------------------------------------ writes
    def write_offsets(self, ids, offsets_m) -> None:
        """``setLateralLanePosition`` of each of ``ids`` to its offset (m, a list), in one C-level
        pass (``deque(map(...), 0)``: no Python loop)."""
        deque(map(self.hot.setLateralLanePosition, ids, offsets_m), 0)
