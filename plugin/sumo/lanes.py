"""Lane sequences ("chains") along a vehicle's route and the shared reference lines.

A chain is the sequence of lanes a vehicle keeps without changing lanes: the lane it is
on, then through the junction-internal lanes to the lanes of the next route edges (the
connection keeping the lane index where one exists), up to ``ahead_m`` ahead, plus a few
lanes of history behind. The chain's centre polyline is one :class:`~nlk.plugin.road.RoadLines`
line; chains are cached by their lane ids (and the lane they were made from), so vehicles on
the same lanes share one line.

A jog (a junction lane that moves the lane sideways within a few metres and heads on, where
SUMO renumbers the lanes beside one added or dropped) is no place a driver steers: the lane
markings run on. A chain drives through it with the shift taken out of its line: the lanes
past it are moved back by the shift (:attr:`Chain.shift`). The line is in SUMO's frame at the
lane the chain was made from; past the jog the controller continues the ego on a line made
there, its pose moved by the shift (:meth:`~nlk.plugin.sumo.anchoring.Anchoring.continue_model_lines`).

Each line carries the drivable room beyond its left and right lane edge (the width of the
same-direction lane beside it, 0 at a road edge), the minimum over the normal lanes it covers.

The line is the chain's lane shapes smoothed as a whole (:func:`nlk.plugin.smoothing.smooth_polyline`:
smooth in curvature, within ``bound_m`` of SUMO's lane centre, ``corner_bound_m`` at real
corners). For each point of each line the network keeps the lateral offset of SUMO's lane centre
from it (:meth:`LaneNetwork.centre_offset_m`): the offset written to SUMO is the model's offset
less that one, so SUMO has the body where the model has it. Places that even smoothed are
tighter than the driver model previews (:data:`~nlk.plugin.smoothing.MIN_RADIUS_M`) end a chain
as a tight junction turn does: SUMO drives them (one warning per place).

SUMO positions on a lane are scaled by the lane's length geometry factor (line length of the
lane / lane length): ``s_line = start[j] + lanePos * factor[j]``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from ..driver import in_lane_limit_m
from ..road import RoadLines
from ..smoothing import BOUND_M, CORNER_ACCEL_MPS2, CORNER_BOUND_M, MIN_RADIUS_M, smooth_polyline

log = logging.getLogger("nlk.sumo")

#: Lateral acceleration (m/s^2) above which a smoothed place of the lane shapes is reported.
SHARP_LATERAL_ACCEL_MPS2 = CORNER_ACCEL_MPS2
#: How many such places get a warning each (the rest are logged at debug level).
SHARP_WARNINGS = 3
#: Junction turns with a smaller mean radius (m) are left to SUMO: a chain ends before them
#: (the near/far-point driver previews 20 m and more, beyond such a turn); the ego is handed
#: back there and taken back on the lane after the junction.
MIN_TURN_RADIUS_M = 40.0
#: Room (m) kept between the body and the edges of a junction lane that has foes.
JUNCTION_MARGIN_M = 0.2
#: Straight run-out (m) added after a lane sequence that ends, for the driver's preview.
RUN_OUT_M = 300.0
#: Jogs (junction lanes that shift the lane sideways and head on, where SUMO renumbers the
#: lanes beside an added or dropped one) up to this shift (m, two lane widths) are driven
#: through: the chain's line takes the shift out (:attr:`Chain.shift`); larger ones end a
#: chain as a tight turn does.
MAX_JOG_M = 7.0
#: A jog joins lanes that head at most this far apart (degrees; more is a bend)...
JOG_PARALLEL_DEG = 5.0
#: ... and an S-shaped one shifts the lane by more than this (m).
MIN_JOG_M = 0.05


class LaneShapeFault(Exception):
    """The lane shapes at ``lane`` cannot be driven by the driver model: smoothed, they turn
    with a radius of ``radius_m`` (m), tighter than it previews, at (``x_m``, ``y_m``)."""

    def __init__(self, lane: str, radius_m: float, x_m: float, y_m: float) -> None:
        super().__init__(f"the lane shapes at {lane} turn with a {radius_m:.0f} m radius at ({x_m:.1f}, {y_m:.1f})")
        self.lane, self.radius_m, self.x_m, self.y_m = lane, radius_m, x_m, y_m


@dataclass
class Lane:
    """A SUMO lane as NLK reads it."""

    id: str
    edge: str
    index: int
    shape: np.ndarray
    length: float       # SUMO's lane length (positions are measured in it)
    shape_len: float    # polyline length
    width: float
    internal: bool
    links: list         # (to_lane, via_lane) of the lane's connections


@dataclass
class Chain:
    """A lane sequence and its line (see the module docstring)."""

    lanes: tuple
    starts: np.ndarray   # arc length of each lane's start on the line (m)
    factors: np.ndarray  # shape length / lane length
    line: int
    length: float
    base_m: float = 0.0  # distance along the driven lane sequence of the line's start (logs)
    at_route_end: bool = False
    pos: dict = field(default_factory=dict)
    tight_turn: str = ""  # the junction turn the chain stops before (left to SUMO), or ""
    tight_turn_radius_m: float = np.inf   # its mean radius
    tight_shape: bool = False   # that lane is not a junction turn but lane shapes too sharp to drive
    tight_jog_m: float = 0.0    # > 0: that junction lane is no turn but shifts the lane sideways (m)
    #: per lane, what is added to SUMO's coordinates of that lane to place it on the line (m;
    #: shape (n, 2)): zero at the lane the chain was built from; past a jog the lanes are
    #: moved back by the jog's shift, so the line runs on as the lane markings do
    shift: np.ndarray | None = None

    @property
    def jogged(self) -> bool:
        """The chain drives through a jog (:attr:`shift` is not zero everywhere)."""
        return self.shift is not None and bool(self.shift.any())

    def jog_m(self, a: int, b: int) -> float:
        """How far (m) the line's frame moves between its lanes ``a`` and ``b``: the shift of the
        jogs between them (0 without one)."""
        return float(np.hypot(*(self.shift[a] - self.shift[b]))) if self.jogged else 0.0

    def index_of(self, lane_id: str, hint: int = 0) -> int:
        j = self.pos.get(lane_id, -1)
        return j

    def lane_at(self, s: float) -> int:
        """Index of the lane at arc length ``s`` (m) of the line (the first or last beyond the ends)."""
        j = int(np.searchsorted(self.starts, s, side="right")) - 1     # (np.clip of a scalar costs some 6 us)
        return min(max(j, 0), len(self.lanes) - 1)


class LaneNetwork:
    """Lane geometry read lazily through a SUMO API module (libsumo or traci), and chains."""

    def __init__(self, api, lines: RoadLines | None = None, ahead_m: float = 3000.0,
                 min_ahead_m: float = 1500.0, back_m: float = 400.0, corner_deviation_m: float = CORNER_BOUND_M,
                 bound_m: float = BOUND_M) -> None:
        self.api = api
        self.corner_deviation_m = float(corner_deviation_m)
        self.bound_m = float(bound_m)
        self.lines = RoadLines(1.0) if lines is None else lines
        self.ahead_m = float(ahead_m)
        self.min_ahead_m = float(min_ahead_m)
        self.back_m = float(back_m)
        self._lanes: dict[str, Lane] = {}
        self._chains: dict[tuple, Chain] = {}
        self._lane_count: dict[str, int] = {}
        self.by_line: dict[int, Chain] = {}
        self._behind: dict = {}
        self._neighbours: dict = {}
        self._conflict_lim: dict = {}
        self._warned_corners: set = set()
        self.sharp_corners = 0          # places reported by _warn_sharp
        self._turn_radius: dict = {}
        self._jog: dict = {}
        self.faults: dict = {}          # lane id -> LaneShapeFault: shapes too sharp to drive there
        self._centre = np.zeros(0)      # SUMO's centre from each line's grid points (m; RoadLines' rows)

    # ------------------------------------------------------------------ lanes
    def lane(self, lane_id: str) -> Lane:
        ln = self._lanes.get(lane_id)
        if ln is None:
            L = self.api.lane
            shape = np.asarray(L.getShape(lane_id), float)[:, :2]
            length = float(L.getLength(lane_id))
            seg = np.hypot(*np.diff(shape, axis=0).T) if len(shape) > 1 else np.zeros(0)
            links = [(lk[0], lk[4]) for lk in L.getLinks(lane_id)]
            edge = L.getEdgeID(lane_id)
            ln = Lane(lane_id, edge, int(lane_id.rsplit("_", 1)[1]), shape, length, float(seg.sum()),
                      float(L.getWidth(lane_id)), lane_id.startswith(":"), links)
            self._lanes[lane_id] = ln
        return ln

    def lane_count(self, edge: str) -> int:
        n = self._lane_count.get(edge)
        if n is None:
            n = self._lane_count[edge] = int(self.api.edge.getLaneNumber(edge))
        return n

    def neighbour(self, lane_id: str, direction: int) -> str | None:
        """The lane beside ``lane_id`` on its edge (+1 left, -1 right), None if there is none
        or on a junction lane (cached)."""
        key = (lane_id, direction)
        try:
            return self._neighbours[key]
        except KeyError:
            pass
        ln = self.lane(lane_id)
        k = ln.index + direction
        nb = None
        if not ln.internal and 0 <= k < self.lane_count(ln.edge):
            nb = f"{ln.edge}_{k}"
        self._neighbours[key] = nb
        return nb

    def _room(self, ln: Lane, direction: int) -> float:
        """Width of the lane beside ``ln`` on the same edge (same direction), 0 if none or closed to cars."""
        k = ln.index + direction
        if not 0 <= k < self.lane_count(ln.edge):
            return 0.0
        nb = self.lane(f"{ln.edge}_{k}")
        allowed = self.api.lane.getAllowed(nb.id)
        if allowed and "passenger" not in allowed:
            return 0.0
        return nb.width

    def clearances(self, lanes) -> tuple[float, float]:
        """(left, right) drivable room beyond the edges of a lane sequence (m).

        Conservative: the minimum over the normal lanes the sequence covers (junction-internal
        lanes have no neighbours of their own; the lanes before and after them decide).
        """
        left = right = np.inf
        for ln in lanes:
            if ln.internal:
                continue
            left = min(left, self._room(ln, +1))
            right = min(right, self._room(ln, -1))
        return (0.0 if not np.isfinite(left) else float(left)), (0.0 if not np.isfinite(right) else float(right))

    def _warn_sharp(self, places, raw, u_raw, owner, lanes) -> None:
        """Report places where the lane shapes, even smoothed (within ``corner_deviation_m`` of
        the lane centre at a corner), need more than ``SHARP_LATERAL_ACCEL_MPS2`` at the speed
        limit there (the network's shapes, not the driver, then cause large lateral excursions):
        one warning each for the first ``SHARP_WARNINGS``, then at debug level (``sharp_corners``
        counts)."""
        for pl in places:
            k = int(np.clip(np.searchsorted(u_raw, pl.u_m, side="right") - 1, 0, len(owner) - 1))
            x, y = float(np.interp(pl.u_m, u_raw, raw[:, 0])), float(np.interp(pl.u_m, u_raw, raw[:, 1]))
            key = (round(x, 0), round(y, 0))
            if key in self._warned_corners:
                continue
            self._warned_corners.add(key)
            self.sharp_corners += 1
            level = logging.WARNING if self.sharp_corners <= SHARP_WARNINGS else logging.DEBUG
            log.log(level, "NLK: the lane shapes at %s turn by %.1f deg at (%.1f, %.1f): smoothed within "
                    "%.1f m of the lane centre that still needs %.1f m/s^2 of lateral acceleration at "
                    "%.1f m/s; drivers will leave the lane centre there (smooth the network's "
                    "junction shapes, e.g. netconvert --junctions.corner-detail)%s",
                    lanes[int(owner[k])].id, np.degrees(abs(_turn(raw, u_raw, pl.u0_m - 10.0, pl.u1_m + 10.0))),
                    x, y, self.corner_deviation_m, pl.accel_mps2, pl.speed_mps,
                    "; further places are logged at debug level" if self.sharp_corners == SHARP_WARNINGS else "")

    def _fault(self, lane: Lane, place, raw, u_raw) -> LaneShapeFault:
        """Record (and report, once per place) that ``lane``'s shapes are too sharp to drive."""
        x, y = float(np.interp(place.u_m, u_raw, raw[:, 0])), float(np.interp(place.u_m, u_raw, raw[:, 1]))
        f = self.faults.get(lane.id)
        if f is None:
            f = self.faults[lane.id] = LaneShapeFault(lane.id, place.radius_m, x, y)
            log.warning("NLK: the lane shapes at %s turn at (%.1f, %.1f) with a radius of %.0f m, even within "
                        "%.1f m of the lane centre: tighter than the driver model previews (%.0f m); SUMO's "
                        "own lateral model drives the vehicles there (smooth the network's shapes, e.g. "
                        "netconvert --junctions.corner-detail, or --geometry.min-radius.fix)",
                        lane.id, x, y, place.radius_m, self.corner_deviation_m, MIN_RADIUS_M)
        return f

    def lane_fault(self, lane_id: str) -> LaneShapeFault | None:
        """The fault found on ``lane_id``'s shapes, or None."""
        return self.faults.get(lane_id)

    def conflict_offset_limit_m(self, lane_id: str, body_width_m: float) -> float:
        """Largest lateral offset (m) written to SUMO on ``lane_id``: on a junction lane that
        crosses or merges with others (it has internal foes) the body stays inside the lane
        with ``JUNCTION_MARGIN_M`` to spare, because SUMO's junction model treats a body
        reaching out of such a lane as a conflict with its foes (emergency braking); inf on
        every other lane."""
        key = (lane_id, float(body_width_m))
        lim = self._conflict_lim.get(key)
        if lim is None:
            lim = np.inf
            ln = self.lane(lane_id)
            if ln.internal:
                foes = self.api.lane.getInternalFoes(lane_id)
                if foes:
                    lim = max(float(in_lane_limit_m(ln.width, body_width_m, JUNCTION_MARGIN_M)), 0.1)
            self._conflict_lim[key] = lim
        return lim

    def connection_radius_m(self, from_lane: str, via_lane: str) -> float:
        """Mean radius (m) of the junction connection from ``from_lane`` through internal lane
        ``via_lane`` (and the internal lanes after it) when it turns by more than 30 degrees:
        the heading change from the end of ``from_lane`` to the end of the last internal lane
        (kinks included) over their length; inf otherwise (cached)."""
        key = (from_lane, via_lane)
        r = self._turn_radius.get(key)
        if r is None:
            a = self.lane(from_lane).shape
            h0 = np.arctan2(*(a[-1] - a[-2])[::-1]) if len(a) > 1 else 0.0
            total, turn, cur, hops = 0.0, 0.0, self.lane(via_lane), 0
            h_prev = h0
            while cur.internal and hops < 16:
                pts = cur.shape
                if len(pts) > 1:
                    d = np.diff(pts, axis=0)
                    d = d[np.hypot(d[:, 0], d[:, 1]) > 1e-3]    # (a zero-length junction lane has no heading)
                if len(pts) > 1 and len(d):
                    h = np.arctan2(d[:, 1], d[:, 0])
                    turn += float(np.sum(np.angle(np.exp(1j * np.diff(np.concatenate([[h_prev], h]))))))
                    h_prev = h[-1]
                total += cur.shape_len
                if not cur.links:
                    break
                cur = self.next_lane(cur)
                hops += 1
            r = total / abs(turn) if abs(turn) > np.radians(30.0) else np.inf
            # a jog: the lane after the junction heads on as the lane before it did (within
            # JOG_PARALLEL_DEG), so the junction lanes turn out and back, shifting the lane
            # sideways (lanes added or dropped beside it renumber the lanes), not a turn: by more
            # than 30 degrees on the way, or in an S of shift h (less the sideways move of that
            # small turn, L sin(turn)) within the junction lanes' length L that would need a
            # radius of L^2 / 4h under MIN_TURN_RADIUS_M (each half an arc)
            jog = 0.0
            if not cur.internal and len(cur.shape) > 1 and len(a) > 1:
                d_out = cur.shape[1] - cur.shape[0]
                net = np.angle(np.exp(1j * (np.arctan2(d_out[1], d_out[0]) - h0)))
                if abs(net) < np.radians(JOG_PARALLEL_DEG):
                    u = np.array([np.cos(h0), np.sin(h0)])
                    w = cur.shape[0] - a[-1]
                    h = float(abs(u[0] * w[1] - u[1] * w[0])) - total * abs(float(np.sin(net)))
                    if np.isfinite(r):
                        jog = max(h, 0.0)
                    elif h > MIN_JOG_M and total ** 2 / (4.0 * h) < MIN_TURN_RADIUS_M:
                        jog, r = h, total ** 2 / (4.0 * h)
            self._turn_radius[key] = r
            self._jog[key] = jog
        return r

    def connection_jog_m(self, from_lane: str, via_lane: str) -> float:
        """Sideways shift (m) of the lane through the junction connection from ``from_lane``
        through ``via_lane`` when the lane after its junction lanes heads on within
        ``JOG_PARALLEL_DEG`` of the lane before and the junction lanes turn by more than 30
        degrees on the way, or shift it in an S tighter than ``MIN_TURN_RADIUS_M`` (a jog, not
        a turn; its radius is then that S's); 0 for a turn or a connection without a jog."""
        self.connection_radius_m(from_lane, via_lane)
        return self._jog[(from_lane, via_lane)]

    def _driven_jog(self, from_lane: str, via_lane: str) -> bool:
        """The connection is a jog (:meth:`connection_jog_m`) that chains drive through."""
        return self.connection_radius_m(from_lane, via_lane) < MIN_TURN_RADIUS_M and \
            0.0 < self.connection_jog_m(from_lane, via_lane) <= MAX_JOG_M

    def _unjogged(self, lanes: list, ref: int) -> tuple[list, np.ndarray]:
        """The shapes of ``lanes`` with each driven jog taken out, and :attr:`Chain.shift`
        (zero at ``lanes[ref]``): a jog's junction lanes run straight on along the heading of
        the lane before them, for their (SUMO) length, and the lanes after them are moved by
        what separates that end from SUMO's start of the next lane."""
        shapes = [ln.shape for ln in lanes]
        acc = np.zeros((len(lanes), 2))     # relative to lanes[0]
        k = 0
        while k < len(lanes):
            ln = lanes[k]
            if not (k + 1 < len(lanes) and not ln.internal and lanes[k + 1].internal and len(ln.shape) > 1
                    and self._driven_jog(ln.id, lanes[k + 1].id)):
                if k + 1 < len(lanes):
                    acc[k + 1] = acc[k]
                k += 1
                continue
            u = ln.shape[-1] - ln.shape[-2]
            u = u / max(float(np.hypot(*u)), 1e-9)
            p = ln.shape[-1]
            m = k + 1
            while m < len(lanes) and lanes[m].internal:
                acc[m] = acc[k]
                q = p + u * max(lanes[m].length, 1e-3)     # (SUMO moves its vehicles by its length)
                shapes[m] = np.array([p, q])        # (SUMO's frame of the lane before)
                p = q
                m += 1
            if m < len(lanes):
                acc[m] = acc[k] + (p - lanes[m].shape[0])
            k = m
        shift = acc - acc[ref]
        return [sh + d for sh, d in zip(shapes, shift)], shift

    def next_lane(self, ln: Lane) -> Lane:
        """The lane an internal lane continues into (its first link)."""
        return self.lane(ln.links[0][1] or ln.links[0][0])

    def after_junction(self, ln: Lane) -> Lane:
        """The first normal lane after internal lane ``ln`` (``ln`` itself if it is normal or
        its internal lanes end without a link)."""
        hops = 0
        while ln.internal and ln.links and hops < 16:
            ln = self.next_lane(ln)
            hops += 1
        return ln

    def behind(self, lane_id: str, range_m: float) -> list:
        """Lanes that lead into ``lane_id`` (through junction-internal lanes), up to
        ``range_m`` back: ``(lane id, position of that lane's end in lane_id's coordinates)``
        pairs (the end is at 0 or before: a position q on that lane is ``end - length + q``
        on ``lane_id``). Cached: the network does not change during a run."""
        key = (lane_id, float(range_m))
        hit = self._behind.get(key)
        if hit is not None:
            return hit
        out, todo, seen = [], [(lane_id, 0.0)], {lane_id}
        while todo:
            cur, start = todo.pop()          # `start`: where `cur` begins on lane_id
            if -start >= range_m:
                continue
            for pid in self._incoming(cur):
                if pid in seen:
                    continue
                seen.add(pid)
                out.append((pid, start))
                todo.append((pid, start - self.lane(pid).length))
        self._behind[key] = out
        return out

    def _incoming(self, lane_id: str) -> list:
        """Lanes with a connection (or internal continuation) into ``lane_id``."""
        ln = self.lane(lane_id)
        api = self.api
        if ln.internal:
            # an internal lane is entered from the normal lanes whose link goes through it
            junction = lane_id[1:].rsplit("_", 2)[0]
            edges = api.junction.getIncomingEdges(junction)
        else:
            edges = api.junction.getIncomingEdges(api.edge.getFromJunction(ln.edge))
        out = []
        for e in edges:
            for k in range(self.lane_count(e)):
                cand = self.lane(f"{e}_{k}")
                for to, via in cand.links:
                    if ln.internal and via == lane_id:
                        out.append(cand.id)
                    elif not ln.internal and to == lane_id:
                        # through the internal lane(s) when there are any
                        out.append(via if via else cand.id)
        # internal lanes of a connection are entered from each other: a via lane found above
        # may itself be the last of a chain of internal lanes; good enough for gaps
        return list(dict.fromkeys(out))

    # ------------------------------------------------------------------ chains
    def _ahead(self, start: str, route, ri: int, need_m: float, prefer=frozenset()):
        """Lanes after ``start`` along the route until ``need_m`` of length is collected:
        (lane ids, the route ends there, (id, mean radius, shapes too sharp) of the place it stops
        before (a tight junction turn, or lane shapes too sharp to drive) or ("", inf, False)).

        Of the connections to the next route edge, one onto a lane of ``prefer`` (the lanes
        SUMO will take the vehicle on, :func:`~nlk.plugin.sumo.lane_change_policy.continuation`)
        is followed; among the rest, the one that continues the lane most straight (a lane
        added beside at a junction joins at an angle), then the one keeping the lane index."""
        out = []
        got = 0.0
        cur = self.lane(start)
        end, tight = False, ("", np.inf, False, 0.0)
        while got < need_m:
            if cur.internal:
                if not cur.links:
                    end = True
                    break
                nxt = self.next_lane(cur)
            else:
                if ri + 1 >= len(route):
                    end = True
                    break
                target = route[ri + 1]
                cands = [(to, via) for to, via in cur.links if to.rsplit("_", 1)[0] == target]
                if not cands:
                    break
                if len(cands) > 1 and prefer:
                    cands = [c for c in cands if c[0] in prefer] or cands
                if len(cands) > 1:
                    to, via = min(cands, key=lambda c: (round(self._join_turn(cur, c[1] or c[0]), 2),
                                                        abs(int(c[0].rsplit("_", 1)[1]) - cur.index)))
                else:
                    to, via = cands[0]
                nxt = self.lane(via or to)
            if nxt.internal and not cur.internal:
                r = self.connection_radius_m(cur.id, nxt.id)
                if r < MIN_TURN_RADIUS_M and not self._driven_jog(cur.id, nxt.id):
                    # a turn the driver model cannot preview, or a jog too wide: SUMO takes it
                    tight = (nxt.id, r, False, self.connection_jog_m(cur.id, nxt.id))
                    break
            f = self.faults.get(nxt.id)
            if f is not None:
                tight = (nxt.id, f.radius_m, True, 0.0)  # shapes too sharp to drive: SUMO takes them
                break
            if not nxt.internal:
                ri = ri + 1
            out.append(nxt.id)
            got += nxt.shape_len
            cur = nxt
        return out, end, tight

    def _join_turn(self, cur: Lane, via_id: str) -> float:
        """Heading change (rad, absolute) from the end of lane ``cur`` into lane ``via_id`` (over
        its first 10 m)."""
        a = cur.shape
        b = self.lane(via_id).shape
        if len(a) < 2 or len(b) < 2:
            return 0.0
        ua = a[-1] - a[-2]
        u_b = np.cumsum(np.hypot(*np.diff(b, axis=0).T))
        k = int(min(np.searchsorted(u_b, 10.0), len(b) - 2)) + 1
        ub = b[k] - b[0]
        if not (np.hypot(*ua) > 1e-3 and np.hypot(*ub) > 1e-3):
            return 0.0
        return float(abs(np.angle(np.exp(1j * (np.arctan2(ub[1], ub[0]) - np.arctan2(ua[1], ua[0]))))))

    def chain_from(self, lane_id: str, route, ri: int, history=(), base_m: float = 0.0,
                   prefer=frozenset()) -> Chain:
        """The chain starting with ``history`` lanes then ``lane_id`` (route index ``ri``),
        through the lanes of ``prefer`` where a lane splits (see :meth:`_ahead`).

        Raises :class:`LaneShapeFault` when ``lane_id`` itself has shapes too sharp to drive."""
        f = self.faults.get(lane_id)
        if f is not None:
            raise f
        ahead, end, tight = self._ahead(lane_id, route, ri, self.ahead_m, prefer)
        ids = tuple(history) + (lane_id,) + tuple(ahead)
        ch = self._chains.get(ids)
        if ch is not None and ch.jogged:
            # through a jog the line's frame is SUMO's at the vehicle's lane (Chain.shift)
            ch = self._chains.get((ids, len(history)))
        if ch is None:
            ch = self._build(ids, len(history), end, tight)
            if ch.jogged:
                self._chains[(ids, len(history))] = ch
        # base distance is per vehicle (kept by the controller); return the shared chain
        return ch

    def _build(self, ids: tuple, n_history: int, end: bool, tight: tuple) -> Chain:
        """Smooth the lanes ``ids`` into one line and make their chain (``n_history`` lanes
        behind the vehicle's; the route ends after them, or ``tight``: the place they stop
        before); a lane found too sharp to drive cuts the chain before it."""
        lanes = [self.lane(i) for i in ids]
        if n_history and lanes[0].internal and any(
                self._driven_jog(f, ids[0]) for f in self._incoming(ids[0]) if not self.lane(f).internal):
            # behind the vehicle a jog's junction lanes without the lane before them: dropped
            return self._build(ids[1:], n_history - 1, end, tight)
        shapes, shift = self._unjogged(lanes, n_history)
        raw = np.concatenate(shapes)
        owner = np.repeat(np.arange(len(lanes)), [len(sh) for sh in shapes])
        raw_w = np.array([ln.width for ln in lanes])[owner]
        speed = np.array([float(self.api.lane.getMaxSpeed(ln.id)) for ln in lanes])[owner]
        u_raw = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(raw, axis=0).T))])
        sm = smooth_polyline(raw, speed, bound_m=self.bound_m, corner_bound_m=self.corner_deviation_m)
        if sm.faults:
            # the first lane too sharp to drive: behind the vehicle, drop it with the lanes before;
            # its own lane, no chain; ahead, the chain stops before it (SUMO drives it)
            place = sm.faults[0]
            k = int(owner[min(int(np.searchsorted(u_raw, place.u_m, side="right")) - 1, len(owner) - 1)])
            fault = self._fault(lanes[k], place, raw - shift[owner], u_raw)
            if k < n_history:
                return self._build(ids[k + 1:], n_history - k - 1, end, tight)
            if k == n_history:
                raise fault
            return self._build(ids[:k], n_history, False, (ids[k], fault.radius_m, True, 0.0))
        self._warn_sharp(sm.sharp, raw - shift[owner], u_raw, owner, lanes)
        pts = sm.points
        widths = raw_w[sm.segment]
        if (end or tight[0]) and len(pts) > 1:
            # the sequence ends (route end, or a place left to SUMO): a straight run-out along its
            # last heading, for the driver's preview only (a far point clamped to the line's last
            # vertex would swing the steering as the vehicle nears it)
            u = pts[-1] - pts[-2]
            u = u / max(float(np.hypot(*u)), 1e-9)
            pts = np.vstack([pts, pts[-1] + u * RUN_OUT_M])
            widths = np.append(widths, widths[-1])
        left, right = self.clearances(lanes)
        line = self.lines.add(pts, widths, name="lanes " + ",".join(ids[:3]) + ("..." if len(ids) > 3 else ""),
                              left_clearance_m=left, right_clearance_m=right)
        self._keep_centre(line, sm)
        first = np.array([np.searchsorted(owner, j) for j in range(len(lanes))])
        starts = sm.s_at(u_raw[first])
        starts[0] = 0.0
        starts = np.maximum.accumulate(starts)
        s_last = float(sm.s_at(u_raw[-1]))
        ends = np.append(starts[1:], max(s_last, starts[-1]))
        factors = np.array([(e - s0) / ln.length if ln.length > 0 else 0.0
                            for s0, e, ln in zip(starts, ends, lanes)])
        ch = Chain(ids, starts, factors, line, float(self.lines.length[line]), 0.0, end,
                   {i: k for k, i in enumerate(ids)}, *tight, shift=shift)
        self._chains.setdefault(ids, ch)
        self.by_line[line] = ch
        return ch

    def _keep_centre(self, line: int, sm) -> None:
        """Keep the offset of SUMO's lane centre from ``line`` at its grid points (the smoothed
        line ``sm`` it was made from; beyond its end, the last value)."""
        lines = self.lines
        off, cnt = int(lines.offset[line]), int(lines.count[line])
        if len(self._centre) < off + cnt:
            grown = np.zeros(max(off + cnt, 2 * len(self._centre)))
            grown[:len(self._centre)] = self._centre
            self._centre = grown
        s = lines.S[off:off + cnt]
        self._centre[off:off + cnt] = np.interp(s, sm.s_m, sm.centre_offset_m)

    def centre_offset_m(self, line, s) -> np.ndarray:
        """Lateral offset (m, positive left) of SUMO's lane centre from ``line`` (ints) at arc
        lengths ``s`` (m): an offset ``d`` from the line is ``d - centre_offset_m`` from SUMO's
        centre (0 on lines not made here)."""
        g = self.lines.grid_index(line, s)
        if len(self._centre) <= int(np.max(g, initial=0)):
            grown = np.zeros(max(int(np.max(g, initial=0)) + 1, 2 * len(self._centre)))
            grown[:len(self._centre)] = self._centre
            self._centre = grown
        return self._centre[g]

    def continue_chain(self, ch: Chain, j: int, route, ri: int, prefer=frozenset()) -> tuple[Chain, float]:
        """A new chain for a vehicle that entered lane ``j`` of ``ch`` near the line's end
        (``prefer``: as for :meth:`chain_from`).

        Returns the new chain and the arc length on the old line of the new line's start.
        """
        k = j
        while k > 0 and ch.starts[j] - ch.starts[k] < self.back_m:
            k -= 1
        new = self.chain_from(ch.lanes[j], route, ri, history=ch.lanes[k:j], prefer=prefer)
        return new, float(ch.starts[k])

    def needs_continuation(self, ch: Chain, j: int) -> bool:
        return (not ch.at_route_end) and not ch.tight_turn and ch.length - ch.starts[j] < self.min_ahead_m


def _turn(raw: np.ndarray, u_raw: np.ndarray, u0: float, u1: float) -> float:
    """Turn (rad, signed, within +-pi) of the polyline ``raw`` (arc lengths ``u_raw``) from arc
    length ``u0`` to ``u1`` (m): the heading of the segment at ``u1`` less that at ``u0``."""
    d = np.diff(raw, axis=0)
    real = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) > 1e-3)
    if not len(real):
        return 0.0
    start = u_raw[:-1][real]
    h = np.arctan2(d[real, 1], d[real, 0])
    a, b = (h[int(np.clip(np.searchsorted(start, x, side="right") - 1, 0, len(real) - 1))] for x in (u0, u1))
    return float(np.angle(np.exp(1j * (b - a))))
