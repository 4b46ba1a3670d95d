"""Lane changes of the egos in SUMO, driven by the NLK driver: started from SUMO's wishes (or
requests), watched until the front crosses the lane line, switched there, or aborted.

The decisions are :mod:`nlk.plugin.sumo.lane_change_policy`'s; the wishes come from
:class:`~nlk.plugin.sumo.wishes.WishReader`, the gaps from :class:`~nlk.plugin.sumo.gaps.GapJudge`.
The driver steers across with :meth:`Fleet.change_line` (the preferred path carries the offset
to the new lane and removes it over the change's duration); SUMO's lane is switched with
``vehicle.moveTo`` when the front is nearer the target lane's centre than its own.
"""

from __future__ import annotations

import math

import numpy as np

from .. import kernel
from ..driver import in_lane_limit_m
from ..fleet import MIN_RAMP_M
from .frames import model_to_sumo
from .lane_change_policy import (BESIDE_AHEAD_S, BESIDE_MARGIN_M, GO_GAP_FACTOR, PERSIST_S, START_GAP_FACTOR,
                                 alongside, beside_bound_m, body_caps, continuation, ease_off, held_want,
                                 lane_busy, room_for_changes, route_room, side_in_lane, when_blocked)
from .membership import Event, HandbackReason

#: A squeezed ego (:meth:`LaneChanges._slow_where_squeezed`) faster than the body beside by
#: more than this (m/s) is slowed to its speed.
SQUEEZE_SPEED_MARGIN_MPS = 0.5


class LaneChanges:
    """The egos' lane changes.

    Parameters
    ----------
    api : module
        ``libsumo`` or ``traci`` (``slowDown``, ``moveTo``).
    net, table, reads, wishes, gaps, anchoring
        The adapter's parts this works with (:class:`LaneNetwork`, :class:`EgoTable`,
        :class:`StepReads`, :class:`WishReader`, :class:`GapJudge`, :class:`Anchoring`).
    events : list of Event
    counters : dict
        Counts ``lane_changes`` and ``lane_changes_aborted``.
    warn_once : callable
        ``warn_once(vehicle id, message)``: one warning per vehicle.
    settings : AdapterSettings
        ``lane_change_s``, ``min_lane_change_s``.
    """

    def __init__(self, api, net, table, reads, wishes, gaps, anchoring, events: list, counters: dict, warn_once,
                 settings) -> None:
        self.api = api
        self.net = net
        self.table = table
        self.reads = reads
        self.wishes = wishes
        self.gaps = gaps
        self.anchoring = anchoring
        self.events = events
        self.counters = counters
        self.warn_once = warn_once
        self.settings = settings
        self.persist_s = PERSIST_S
        self.requests: dict = {}        # id -> +1 / -1: a change asked for (request_lane_change)
        self.moved: list = []           # (id, offset on the new lane) of this step's moveTo

    def target(self, i: int) -> str | None:
        """The lane ego i's running lane change goes to, beside its SUMO lane (None on a junction)."""
        tab = self.table
        return self.net.neighbour(tab.sumo_lane_id[i], int(tab.change_dir[i]))

    # ------------------------------------------------------------------ curve cutting
    def keep_out_of_occupied_lanes(self, fleet, glance, lanes, pos) -> None:
        """Egos whose preferred path would take the body over a lane line, into the room of an
        adjacent lane where a vehicle is near (:func:`lane_busy`), keep inside their lane
        instead (as a person does not cut a curve into an occupied lane): their offset is
        capped at the in-lane limit on that side until a later glance finds the lane free.
        Judged at each ego's glance (``glance``, bool per ego)."""
        tab = self.table
        idx = (glance & ~tab.changing).nonzero()[0]
        if not idx.size:
            return
        # (those whose path stays in the lane lose any cap)
        speed = tab.speed_mps
        rows, dstar, inside = fleet.paths_leaving_lane(idx, speed[idx])
        if not rows.size:
            return
        cap = fleet.offset_cap_m
        neighbour, on, ids, inf = self.net.neighbour, self.reads.lane_vehicles, tab.ids, math.inf
        for i, d, lim, vk in zip(rows.tolist(), dstar.tolist(), inside.tolist(), speed[rows].tolist()):
            lane = lanes[i]
            if lane[:1] == ":":
                continue                # on a junction lane: judged after it
            side = 1 if d > 0 else -1
            other = neighbour(lane, side)
            busy = other is not None and lane_busy(on(other), float(pos[i]), vk, ids[i])
            bound = side * lim if busy else side * inf
            cap[i] = (-inf, bound) if side > 0 else (bound, inf)

    def keep_clear_of_neighbours(self, fleet, glance, lanes, pos) -> None:
        """Egos keep SUMO's lateral gap (their vType's ``minGapLat``) to the bodies of the
        vehicles beside them, or that they close in on, on the lanes to the left and right
        (:func:`alongside`: a SUMO vehicle driving half over the line, a wide truck) and on
        their own lane (:func:`side_in_lane`: in the sub-lane model a SUMO vehicle passes an
        ego that keeps off its lane's centre within the lane), as SUMO's own vehicles keep it
        and a person shies away: the offset cap of :meth:`keep_out_of_occupied_lanes` is
        tightened so that the aimed body keeps the gap (where both sides squeeze it, the
        middle). Judged at each ego's glance (``glance``, bool per ego), after that method."""
        tab = self.table
        # the bounds kept for the placement's hold (beside_hold_m): none while a lane change runs
        tab.beside_low_m[tab.changing] = -math.inf
        tab.beside_high_m[tab.changing] = math.inf
        idx = (glance & ~tab.changing).nonzero()[0]
        if not idx.size:
            return
        tab.beside_low_m[idx] = -math.inf
        tab.beside_high_m[idx] = math.inf
        net, reads, ids, inf = self.net, self.reads, tab.ids, math.inf
        length_of = self._length_of
        rows, lows, highs = [], [], []
        for i in idx.tolist():
            lane = lanes[i]
            length_e, _, _, width_e, clear = reads.vinfo(ids[i])
            p, v = float(pos[i]), float(tab.speed_mps[i])
            bounds = []     # (side, bound) per body beside
            for judged, off in self._judged_lanes(i, lane, p, v):
                w_lane = net.lane(judged).width
                for side in (1, -1):
                    other = net.neighbour(judged, side)
                    if other is None:
                        continue
                    w_other = net.lane(other).width
                    there = reads.lane_vehicles(other)
                    if off:
                        there = [(nid, x + off) for nid, x in there]
                    for nid in alongside(there, p, length_e, v, ids[i], length_of, reads.speed_of):
                        bounds.append((side, beside_bound_m(side, w_lane, w_other, reads.lateral_of(nid),
                                                            reads.vinfo(nid)[3], width_e, clear), nid))
            if lane[:1] == ":":
                own = []        # (on a junction lane, the vehicles on it are in line)
            else:
                own = alongside(reads.lane_vehicles(lane), p, length_e, v, ids[i], length_of, reads.speed_of)
            if own:
                lat_e = reads.lateral_of(ids[i])
                for nid in own:
                    lat, w = reads.lateral_of(nid), reads.vinfo(nid)[3]
                    side = side_in_lane(lat, w, lat_e, width_e)
                    if side:
                        bounds.append((side, beside_bound_m(side, 0.0, 0.0, lat, w, width_e, clear), nid))
            lo = max((b for side, b, _ in bounds if side < 0), default=-inf)
            hi = min((b for side, b, _ in bounds if side > 0), default=inf)
            if bounds:
                rows.append(i)
                lows.append(lo)
                highs.append(hi)
                self._slow_where_squeezed(i, lane, v, width_e, bounds, lo > hi)
        if not rows:
            return
        r = np.array(rows)
        tab.beside_low_m[r], tab.beside_high_m[r] = lows, highs
        # SUMO's offsets are from its lane centre, the model's from its line: d = d_sumo + offset
        co = self.net.centre_offset_m(fleet.line[r], fleet.s_m[r])
        lo, hi = np.array(lows) + co, np.array(highs) + co
        cap = fleet.offset_cap_m
        cap[r, 0], cap[r, 1] = body_caps(cap[r, 0], cap[r, 1], lo, hi)
        self.counters["neighbour_caps"] += len(rows)

    def _slow_where_squeezed(self, i: int, lane: str, speed_mps: float, width_m: float, bounds: list,
                             both: bool) -> None:
        """Ego ``i`` (``speed_mps``, body ``width_m``, on ``lane``) cannot keep the gap to a body
        beside within its lane (``bounds``: (side, bound, id) in SUMO's frame; ``both``: the
        bodies on the two sides leave no room between them): as a person who cannot pass a car
        leaning into their lane brakes rather than scrape it, SUMO is asked to slow it to the
        slowest such body's speed, at the vehicle's own deceleration (``counters["squeeze_slowdowns"]``)."""
        lim = max(float(in_lane_limit_m(self.net.lane(lane).width, width_m, 0.0)), 0.0)
        tight = [nid for side, b, nid in bounds if both or (side < 0 and b > lim) or (side > 0 and b < -lim)]
        if not tight:
            return
        target = min(self.reads.speed_of(nid) for nid in tight)
        if speed_mps <= target + SQUEEZE_SPEED_MARGIN_MPS:
            return
        V = self.api.vehicle
        vid = self.table.ids[i]
        V.slowDown(vid, target, (speed_mps - target) / max(float(V.getDecel(vid)), 0.5))
        self.counters["squeeze_slowdowns"] += 1

    def _judged_lanes(self, i: int, lane: str, p_m: float, speed_mps: float) -> list:
        """The lanes whose neighbours ego ``i`` (on ``lane`` at position ``p_m``) is judged
        against: ``(lane, position of its start on the ego's lane)`` for its own lane (not a
        junction lane) and the first normal lane after it along its lane sequence, when that
        starts within reach (:data:`BESIDE_MARGIN_M` plus :data:`BESIDE_AHEAD_S` at its speed):
        a queue on the lane beside the one it is about to enter is beside it within seconds,
        and on a junction lane it has no lane beside of its own."""
        out = [] if lane[:1] == ":" else [(lane, 0.0)]
        ch = self.table.sumo_chain[i]
        k = ch.pos.get(lane, -1)
        if k < 0:
            return out
        net = self.net
        reach = p_m + BESIDE_MARGIN_M + BESIDE_AHEAD_S * speed_mps
        off = net.lane(lane).length
        for nxt in ch.lanes[k + 1:]:
            if off > reach:
                break
            if nxt[:1] != ":":
                out.append((nxt, off))
                break
            off += net.lane(nxt).length
        return out

    def _length_of(self, vid: str) -> float:
        return self.reads.vinfo(vid)[0]

    # ------------------------------------------------------------------ starting
    def start_wished(self, fleet, t: float, lanes, pos, glance) -> tuple:
        """Start the lane changes SUMO wants (or that were requested) of the egos whose glance
        is due (``glance``, bool per ego; see :meth:`WishReader.glance_due`).

        Strategic changes (the route needs another lane) start at once; their duration shrinks
        with the distance left (:func:`room_for_changes`); tactical ones once they persist
        (:func:`held_want`); each only with acceptable gaps. Returns ``(rows, hand-backs)`` of
        the egos with no room left to change lanes as a person would (to be handed to SUMO's
        own lane-change model).
        """
        tab, gaps, net, V, settings = self.table, self.gaps, self.net, self.api.vehicle, self.settings
        gaps.new_phase()
        start_idx, start_chain, start_dur, give_up, why = [], [], [], [], []
        # a stopped ego waits (its model is not stepped): its lane change starts once it moves;
        # one that the route needs off its lane with no room left for the change at walking
        # pace is handed to SUMO, which merges it as it merges its own vehicles
        moving = tab.speed_mps >= settings.stop_speed_mps
        due = glance & (t >= tab.wish_after_s) & ~tab.changing
        cand = due.nonzero()[0].tolist()
        ids, requests, since = tab.ids, self.requests, tab.tactical_since_s
        if requests:
            row_of = {v: i for i, v in enumerate(ids)}
            cand = sorted(set(cand) | {row_of[v] for v in requests
                                       if v in row_of and not tab.changing[row_of[v]] and moving[row_of[v]]})
            due_l = due.tolist()
            read, forget = None, []
        else:
            # the usual case: the wishes of all candidates are read in one pass; the loop below
            # runs only for the few with one (or with a blocked strategic one)
            read, forget = self.wishes.read(ids, cand, lanes, since)
            cand = sorted(read)
        for i in cand:
            vid = ids[i]
            lane_i = lanes[i]
            if read is not None:
                r = read[i]
                want, strategic, blocked = self.wishes.wish(vid, lane_i) if r is None else r
                judged = True
            else:
                want = requests.pop(vid, 0) if requests else 0
                strategic = blocked = False
                judged = not want and due_l[i] and lane_i[:1] != ":"
                if judged:
                    want, strategic, blocked = self.wishes.wish(vid, lane_i)
            if judged:
                want, since[i], drop = held_want(want, strategic, since[i], t, self.persist_s)
                if drop:
                    forget.append(i)        # (each ego is a candidate once: set after the loop)
            dur = settings.lane_change_s
            lead = float(fleet.profiles[i].path.lead_s)
            if strategic or blocked:
                rem, n = route_room(self.reads.best_lanes(vid), lane_i, pos[i])
                room = room_for_changes(rem, n, tab.speed_mps[i], lead, dur, settings.min_lane_change_s, MIN_RAMP_M)
                if room.duration_s is None:
                    give_up.append(i)
                    why.append(HandbackReason.NO_ROOM.handback(room_m=room.room_m, changes=room.changes,
                                                               speed_mps=room.speed_mps))
                    continue
                dur = room.duration_s
            if not want or not moving[i]:
                continue
            if tab.model_chain[i].jog_m(tab.sumo_lane_k[i], tab.model_lane_k[i]) > 0.0:
                continue        # in a jog (the front past it, the centre not yet): the lines part there
            target = net.neighbour(lane_i, want)
            if target is None:
                continue
            block = gaps.block(i, target, lead + 0.5 * dur, START_GAP_FACTOR)
            if block is not None:
                act = when_blocked(block, strategic, t, tab.speed_mps[i], tab.make_room_until_s[i])
                if act.slow_to_mps is not None:
                    tab.make_room_until_s[i] = act.make_room_until_s
                    V.slowDown(vid, act.slow_to_mps, act.slow_over_s)
                if act.wish_after_s is not None:
                    tab.wish_after_s[i] = act.wish_after_s
                continue
            route, ri = self.anchoring.route(vid, target)
            if route is None:
                continue
            start_idx.append(i)
            start_chain.append(net.chain_from(target, route, ri,
                                              prefer=continuation(self.reads.best_lanes(vid), target)))
            start_dur.append(dur)
            tab.change_dir[i] = want
            tab.change_strategic[i] = strategic
        if forget:
            since[forget] = np.nan
        if start_idx:
            self._start(fleet, t, lanes, start_idx, start_chain, start_dur)
        return give_up, why

    def _start(self, fleet, t: float, lanes, rows, chains, durations) -> None:
        """Egos ``rows`` steer onto the lines of ``chains`` over ``durations`` (s)."""
        tab = self.table
        idx = np.array(rows)
        hint = fleet.s_m[idx].copy()    # base + s is the same on parallel lanes
        for k, (i, ch, dur) in enumerate(zip(rows, chains, durations)):
            old = tab.model_chain[i]
            moved = old.starts[old.pos.get(lanes[i], tab.model_lane_k[i])]
            tab.base_m[i] += moved
            hint[k] -= moved
            tab.model_chain[i] = ch
            tab.model_lane_k[i] = 0
            self.anchoring.sync_model_lane(i)
            tab.changing[i] = True
            tab.tactical_since_s[i] = np.nan
            fleet.offset_cap_m[i] = (-np.inf, np.inf)      # judged again on the new lane
            self.events.append(Event(t, tab.ids[i], "lane_change",
                                     f"{'left' if tab.change_dir[i] > 0 else 'right'} in {dur:.1f} s"))
        durs = np.array(durations)
        lines_new = np.array([c.line for c in chains])
        for d in np.unique(durs):      # Fleet.change_line takes one duration per call
            m = durs == d
            fleet.change_line(idx[m], lines_new[m], float(d), s_hint=hint[m])
        self.counters["lane_changes"] += len(rows)

    # ------------------------------------------------------------------ running changes
    def watch(self, fleet, t: float) -> None:
        """Abort running lane changes whose gap closes before the front crosses the lane line."""
        tab = self.table
        self.gaps.new_phase()
        pending = [i for i in tab.changing.nonzero()[0].tolist() if tab.sumo_chain[i] is not tab.model_chain[i]]
        if not pending:
            return
        left = fleet.ramp_time_left_s(np.array(pending), 0.5)
        ok = self.gaps.ok
        bad = [i for i, tl in zip(pending, left.tolist()) if not ok(i, self.target(i), tl, GO_GAP_FACTOR)]
        if bad:
            self.abort(fleet, bad, t)

    def abort(self, fleet, idx, t: float) -> None:
        """Steer egos ``idx`` (lane change started, lane line not crossed) back to their SUMO lane."""
        tab = self.table
        idx = [int(i) for i in idx]
        hint = fleet.s_m[idx].copy()
        for k, i in enumerate(idx):
            ch, sch = tab.model_chain[i], tab.sumo_chain[i]
            # keep the distance along the route: base + s is the same on parallel lanes
            moved = ch.starts[min(tab.model_lane_k[i], len(ch.starts) - 1)] - sch.starts[tab.sumo_lane_k[i]]
            tab.base_m[i] += moved
            hint[k] -= moved
            tab.model_chain[i] = sch
            tab.model_lane_k[i] = tab.sumo_lane_k[i]
            self.anchoring.sync_model_lane(i)
            tab.changing[i] = False
            tab.wish_after_s[i] = t + 3.0
            tab.tactical_since_s[i] = np.nan
            self.events.append(Event(t, tab.ids[i], "lane_change", "aborted (the gap on the target lane closed)"))
        fleet.change_line(np.array(idx), np.array([tab.sumo_chain[i].line for i in idx]),
                          self.settings.min_lane_change_s, s_hint=hint)
        self.counters["lane_changes_aborted"] += len(idx)
        for i in idx:
            self._drop_back_behind_leader(i)

    def _drop_back_behind_leader(self, i: int) -> None:
        """Ego i steers back into its lane behind the vehicle it was leaving: with its body
        beside that vehicle, SUMO's sub-lane model no longer counted it as its leader and may
        have let it speed up; returning faster than the leader into less than the secure gap
        makes SUMO brake hard. So the driver eases off to the leader's speed first
        (:func:`ease_off`), as a person who aborts an overtaking does."""
        tab, reads = self.table, self.reads
        vid, lane = tab.ids[i], tab.sumo_lane_id[i]
        p, v = reads.lane_pos(vid), float(tab.speed_mps[i])
        ahead = [(x, nid) for nid, x in reads.lane_vehicles(lane) if nid != vid and x > p]
        if not ahead:
            return
        x_l, lead = min(ahead)
        v_l = reads.speed_of(lead)
        slow = ease_off(v, v_l, *reads.gap_secure(vid, p, v, lead, x_l, v_l))
        if slow is not None:
            self.api.vehicle.slowDown(vid, *slow)

    def cross_lane_lines(self, fleet, t: float, idx, chg, fronts, s_f, d_f) -> None:
        """Placement of egos ``idx`` with running lane changes at ``chg`` (positions in ``idx``):
        switch SUMO's lane (``moveTo``) for those whose front is now nearer the target lane's
        centre, if the gaps still hold (else abort); end the changes whose ramp is done.

        ``fronts``: (x, y) of the front bumpers of ``idx`` if computed, else None; ``s_f`` and
        ``d_f``: the fronts' arc length and offset on the SUMO lane's line, updated for the
        egos switched.
        """
        tab, lines, V = self.table, fleet.lines, self.api.vehicle
        veh = fleet.vehicle
        crossed = np.array([tab.sumo_chain[i] is tab.model_chain[i] for i in idx[chg]], bool)
        kk = chg[~crossed]
        if kk.size:
            # the front's offset to the target lane: switch SUMO's lane once it is the nearer
            ii = idx[kk]
            f2cg = tab.front_to_cg_m
            if fronts is not None:
                fxk, fyk = fronts[0][kk], fronts[1][kk]
            else:
                fxk, fyk, _ = model_to_sumo(veh.x_m[ii], veh.y_m[ii], veh.yaw_rad[ii], f2cg[ii])
            st, dt_ = kernel.track(lines, fleet.line[ii], fxk, fyk, fleet.s_m[ii] + f2cg[ii])
            cross = np.flatnonzero(np.abs(dt_) < np.abs(d_f[kk])).tolist()
            # the gaps once more, for all before any moveTo (a moved vehicle is not in a
            # consistent state for its neighbours' queries until the next SUMO step)
            self.gaps.new_phase()
            ok = [self.gaps.ok(int(ii[m]), self.target(int(ii[m])), 0.0, GO_GAP_FACTOR) for m in cross]
            self.gaps.new_phase()
            if not all(ok):
                self.abort(fleet, [int(ii[m]) for m, g in zip(cross, ok) if not g], t)
            ids = tab.ids
            for m in [m for m, g in zip(cross, ok) if g]:
                k, i = int(kk[m]), int(ii[m])
                ch = tab.model_chain[i]
                j = ch.lane_at(st[m])
                lane = ch.lanes[j]
                p = (st[m] - ch.starts[j]) / ch.factors[j] if ch.factors[j] > 0 else 0.0
                p = min(max(p, 0.0), self.net.lane(lane).length)
                try:
                    V.moveTo(ids[i], lane, float(p))
                except self.reads.refused as exc:
                    self.warn_once(ids[i], f"lane change to {lane} refused by SUMO ({exc})")
                    continue
                self.moved.append((ids[i], float(dt_[m])))
                tab.sumo_chain[i] = ch
                tab.sumo_lane_k[i] = j
                self.anchoring.sync_sumo_lane(i)
                tab.sumo_lane_id[i] = lane
                tab.written_offset_m[i] = np.nan       # moveTo put it at the new lane's centre
                s_f[k], d_f[k] = st[m], dt_[m]
        kk = chg[crossed]
        if kk.size:
            ii = idx[kk]
            done = ii[fleet.extra_offset_at(fleet.s_m[ii], ii) == 0.0]
            tab.changing[done] = False
            tab.wish_after_s[done] = t + np.where(tab.change_strategic[done], 0.5, 2.0)
