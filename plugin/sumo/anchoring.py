"""Lane chains of the egos and the re-anchoring of the model line to SUMO's lane.

Each ego keeps two lane sequences (see :mod:`nlk.plugin.sumo.ego_table`): the model chain,
whose line the model drives on, and the SUMO chain, which holds SUMO's lane. Here:

- where an ego's route goes (:meth:`Anchoring.route`);
- the cached position of SUMO's lane and of the model's lane in their chains
  (:meth:`Anchoring.sync_sumo_lane`, :meth:`Anchoring.sync_model_lane`);
- following SUMO's lane as the vehicle moves on: along the chain, onto a lane SUMO chose
  itself (its own lane change, a TraCI request, ``moveTo``), or not at all (a tight junction
  turn the chain stops before, a lane the chain does not hold: the ego is to be handed back;
  :meth:`Anchoring.follow_sumo_lanes`);
- continuing a line near its end with a line reaching further, for the same lane
  (:meth:`Anchoring.continue_model_lines`, :meth:`Fleet.switch_line`).
"""

from __future__ import annotations

from itertools import compress
from operator import ne

import numpy as np

from .lane_change_policy import continuation
from .membership import Event, HandbackReason


class Anchoring:
    """The egos' lane chains.

    Parameters
    ----------
    api : module
        ``libsumo`` or ``traci`` (routes are read from it).
    net : LaneNetwork
    table : EgoTable
    events : list of Event
        Receives the ``lane_change`` events of changes SUMO made itself.
    settings : AdapterSettings
        ``lane_change_s``: the duration over which the driver follows a lane change SUMO made.
    """

    def __init__(self, api, net, table, events: list, settings) -> None:
        self.api = api
        self.net = net
        self.table = table
        self.events = events
        self.settings = settings

    def route(self, vid: str, lane_id: str) -> tuple:
        """(route edges, index of lane_id's edge in it) or (None, None)."""
        route = self.api.vehicle.getRoute(vid)
        ri = int(self.api.vehicle.getRouteIndex(vid))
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

    def sync_sumo_lane(self, i: int) -> None:
        """Cache the line, start and length factor of ego i's SUMO lane (after its SUMO chain or
        its position in it changed)."""
        tab = self.table
        ch, j = tab.sumo_chain[i], tab.sumo_lane_k[i]
        tab.sumo_line[i], tab.sumo_lane_start_m[i], tab.sumo_lane_factor[i] = ch.line, ch.starts[j], ch.factors[j]

    def sync_model_lane(self, i: int) -> None:
        """Cache the arc-length range of the lane ego i's model is on (after its model chain or
        its position in it changed)."""
        tab = self.table
        ch, j = tab.model_chain[i], tab.model_lane_k[i]
        tab.model_lane_from_m[i] = ch.starts[j] if j > 0 else -np.inf
        tab.model_lane_to_m[i] = ch.starts[j + 1] if j + 1 < len(ch.starts) else np.inf

    def follow_sumo_lanes(self, fleet, lanes: list, t: float) -> tuple:
        """Follow the lanes SUMO has the egos on (this step's ``lanes``, by row) where they
        changed. Returns ``(rows, hand-backs)`` of the egos that cannot be followed."""
        tab = self.table
        lost, lost_why = [], []
        before = tab.sumo_lane_id
        for i in compress(range(len(lanes)), map(ne, lanes, before)):     # (the few changed)
            ln, old = lanes[i], before[i]
            tab.written_offset_m[i] = np.nan       # on a new lane: write the offset again
            if not ln:                             # SUMO has it on no lane (parking, teleporting)
                lost.append(i)
                lost_why.append(HandbackReason.NO_LANE.handback())
                continue
            j = tab.sumo_chain[i].pos.get(ln, -1)
            if j < 0:
                # off its lane sequence: the bounds from the bodies beside were judged on another lane
                tab.beside_low_m[i], tab.beside_high_m[i] = -np.inf, np.inf
                sch = tab.sumo_chain[i]
                turn = sch.tight_turn
                if turn and (ln == turn or (old == sch.lanes[-1] and
                                            self.net.lane(ln).edge != self.net.lane(old).edge)):
                    # on the turn its lane sequence stops before, or already past it (a short
                    # turn can be crossed within one SUMO step)
                    lost.append(i)
                    if sch.tight_shape:
                        why = HandbackReason.SHARP_SHAPE.handback(turn=turn, radius_m=sch.tight_turn_radius_m)
                    elif sch.tight_jog_m > 0.0:
                        why = HandbackReason.LANE_JOG.handback(turn=turn, shift_m=sch.tight_jog_m)
                    else:
                        why = HandbackReason.JUNCTION_TURN.handback(turn=turn, radius_m=sch.tight_turn_radius_m)
                    lost_why.append(why)
                    continue
                # SUMO moved it to another lane: its own lane change, a TraCI request, moveTo
                if not self.sumo_lane_change(fleet, i, ln, t):
                    lost.append(i)
                    lost_why.append(HandbackReason.LANE_NOT_IN_SEQUENCE.handback(lane=ln))
                continue
            sch = tab.sumo_chain[i]
            jog_m = sch.jog_m(j, tab.sumo_lane_k[i])
            if jog_m > 0.0 and sch is not tab.model_chain[i]:
                # through a jog in a lane change: the lines of the two lanes part by the jog's shift
                lost.append(i)
                lost_why.append(HandbackReason.LANE_JOG.handback(turn=ln, shift_m=jog_m))
                continue
            tab.sumo_lane_k[i] = j
            self.sync_sumo_lane(i)
        tab.sumo_lane_id = list(lanes)
        return lost, lost_why

    def sumo_lane_change(self, fleet, i: int, lane_id: str, t: float) -> bool:
        """SUMO put ego i on ``lane_id`` itself: follow that lane from now on (continuous)."""
        tab = self.table
        ch = tab.model_chain[i]
        if lane_id in ch.pos:     # our own lane change already crossed, or a junction continuation
            tab.sumo_chain[i] = ch
            tab.sumo_lane_k[i] = ch.pos[lane_id]
            self.sync_sumo_lane(i)
            return True
        if lane_id.startswith(":"):
            return False
        route, ri = self.route(tab.ids[i], lane_id)
        if route is None:
            return False
        new = self.net.chain_from(lane_id, route, ri,
                                  prefer=continuation(self.api.vehicle.getBestLanes(tab.ids[i]), lane_id))
        old_s = tab.sumo_chain[i]
        tab.base_m[i] += old_s.starts[min(tab.sumo_lane_k[i], len(old_s.starts) - 1)]
        tab.model_chain[i] = tab.sumo_chain[i] = new
        tab.model_lane_k[i] = tab.sumo_lane_k[i] = 0
        self.sync_sumo_lane(i)
        self.sync_model_lane(i)
        fleet.change_line(np.array([i]), np.array([new.line]), self.settings.lane_change_s)
        tab.changing[i] = True
        self.events.append(Event(t, tab.ids[i], "lane_change", "by SUMO"))
        return True

    def continue_model_lines(self, fleet, s_cg, t: float) -> tuple:
        """Continue lines near their end (``s_cg``: the centres of gravity on the model lines),
        and past a jog (:attr:`~nlk.plugin.sumo.lanes.Chain.shift`) with a line in SUMO's frame
        there: the model's pose moves by the jog's shift, its place on its road kept, and the
        log keeps its own frame (``log_shift_*``; a ``jog`` event). Returns the shift of each
        SUMO line's origin (m), and ``(rows, hand-backs)`` of egos that met a jog in a lane
        change (their two lines part there)."""
        tab = self.table
        soff = np.zeros(tab.n)
        lost, lost_why = [], []
        moved = ((s_cg >= tab.model_lane_to_m) | (s_cg < tab.model_lane_from_m)).nonzero()[0]
        if not moved.size:
            return soff, lost, lost_why
        switch_idx, switch_line = [], []
        for i in moved.tolist():
            ch = tab.model_chain[i]
            j = ch.lane_at(s_cg[i])
            tab.model_lane_k[i] = j
            self.sync_model_lane(i)
            jog = ch.shift[j] if ch.jogged and ch.shift[j].any() else None
            if jog is not None and tab.sumo_chain[i] is not ch:
                lost.append(i)
                lost_why.append(HandbackReason.LANE_JOG.handback(turn=ch.lanes[j], shift_m=float(np.hypot(*jog))))
                continue
            if jog is not None or self.net.needs_continuation(ch, j):
                route, ri = self.route(tab.ids[i], ch.lanes[j])
                if route is None:
                    continue
                new, off = self.net.continue_chain(
                    ch, j, route, ri, continuation(self.api.vehicle.getBestLanes(tab.ids[i]), ch.lanes[j]))
                if jog is not None:
                    d = new.shift[new.pos[ch.lanes[j]]] - jog
                    fleet.translate(i, d[0], d[1])
                    tab.log_shift_x_m[i] -= d[0]
                    tab.log_shift_y_m[i] -= d[1]
                    self.events.append(Event(t, tab.ids[i], "jog", f"{float(np.hypot(*d)):.1f} m at {ch.lanes[j]}"))
                tab.model_chain[i] = new
                if tab.sumo_chain[i] is ch:
                    soff[i] = off
                    tab.sumo_chain[i] = new
                    tab.sumo_lane_k[i] = new.pos.get(ch.lanes[tab.sumo_lane_k[i]], 0)
                    self.sync_sumo_lane(i)
                tab.base_m[i] += off
                tab.model_lane_k[i] = new.lane_at(s_cg[i] - off)
                self.sync_model_lane(i)
                switch_idx.append(i)
                switch_line.append(new.line)
        if switch_idx:
            # same lane, a line reaching further ahead: position, offset and any lane-change
            # ramp are kept by the core
            fleet.switch_line(np.array(switch_idx), np.array(switch_line))
        return soff, lost, lost_why
