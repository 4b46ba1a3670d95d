"""The lane-change policy of NLK drivers in SUMO, as plain functions: data in, decision out.

Nothing here calls SUMO: the callers (:mod:`nlk.plugin.sumo.lane_changes`,
:mod:`nlk.plugin.sumo.wishes`, :mod:`nlk.plugin.sumo.gaps`) read SUMO and pass the readings
in. The decisions:

- which lane change SUMO's lane-change model wishes, from the bits of
  ``vehicle.getLaneChangeState`` (:func:`wish_towards`, :func:`judge_state`);
- tactical wishes (speed gain, keep right, cooperation) must persist ``PERSIST_S`` first,
  strategic ones (the route needs another lane) start at once (:func:`held_want`);
- how long a strategic change may take with the room left before the lane ends, or that there
  is no room for a person's change (:func:`route_room`, :func:`room_for_changes`);
- gap acceptance: the gap to the vehicle ahead and behind on the target lane, now and at the
  crossing at constant speeds, against SUMO's secure gap (:func:`nearest_around`,
  :func:`gap_short`, :func:`gap_block`), and what a blocked driver does
  (:func:`when_blocked`, :func:`ease_off`);
- curve cutting beside traffic: whether a vehicle is near on the lane beside
  (:func:`lane_busy`).
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

from traci import constants as tc

# SUMO's lane-change state bits (the same in libsumo and TraCI)
LCA_LEFT, LCA_RIGHT = tc.LCA_LEFT, tc.LCA_RIGHT
LCA_STRATEGIC = tc.LCA_STRATEGIC
#: The reasons of SUMO's wishes that are kept: strategic, cooperative, speed gain, keep right.
LCA_REASONS = tc.LCA_STRATEGIC | tc.LCA_COOPERATIVE | tc.LCA_SPEEDGAIN | tc.LCA_KEEPRIGHT
LCA_BLOCKED = tc.LCA_BLOCKED
#: The bit of the second state of ``getLaneChangeState`` that makes it the one read (see
#: :func:`wish_towards`): 512, SUMO's LCA_BLOCKED_BY_LEFT_LEADER (part of LCA_BLOCKED).
SECOND_STATE_BIT = tc.LCA_BLOCKED_BY_LEFT_LEADER
#: (direction, SUMO's bit for it) of the two sides, left first.
SIDES = ((1, LCA_LEFT), (-1, LCA_RIGHT))

#: How long a tactical wish must persist before the change starts (s).
PERSIST_S = 0.3
# gap acceptance (times SUMO's secure gap): a lane change starts with 15 % more, and goes on
# (is not aborted, crosses the lane line) with at least 90 %: SUMO's Krauss follower brakes
# harder than its comfortable deceleration only below about that at 0.1 s steps
START_GAP_FACTOR = 1.15
GO_GAP_FACTOR = 0.9
#: How far ahead and behind on the target lane gaps are looked for (m).
GAP_RANGE_M = 200.0


class Wish(NamedTuple):
    """What SUMO's lane-change model wishes: ``want`` +1 (left), -1 (right) or 0 (nothing to
    start); ``strategic``: the route needs it; ``blocked``: a strategic wish SUMO sees blocked."""

    want: int
    strategic: bool
    blocked: bool


NO_WISH = Wish(0, False, False)


class GapBlock(enum.Enum):
    """Which vehicle's gap keeps a lane change from starting (or going on)."""

    LEADER = "leader"
    FOLLOWER = "follower"


class Gap(NamedTuple):
    """A gap on the target lane: bumper to bumper less the rear's minGap (m), the rear's secure
    gap from SUMO's car-following model (m), and the speeds of the rear and front vehicle (m/s)."""

    gap_m: float
    secure_m: float
    rear_speed_mps: float
    front_speed_mps: float


class Room(NamedTuple):
    """Room for a strategic change: ``duration_s`` of the change, or None when a person's change
    does not fit (hand the vehicle to SUMO); the figures the decision used."""

    duration_s: float | None
    room_m: float
    changes: int
    speed_mps: float


class Blocked(NamedTuple):
    """What a driver whose change is blocked does: slow down to ``slow_to_mps`` over
    ``slow_over_s`` (None: not), from now until ``make_room_until_s``; read the wish again from
    ``wish_after_s`` on (None: at the next glance)."""

    slow_to_mps: float | None
    slow_over_s: float
    make_room_until_s: float
    wish_after_s: float | None


# ------------------------------------------------------------------------------ wishes
def wish_towards(state: tuple, direction: int, bit: int, found: tuple = NO_WISH) -> tuple:
    """``found`` (want, strategic, blocked) updated by SUMO's lane-change ``state`` (the pair
    ``getLaneChangeState`` returns: the state of SUMO's lane-change model, and the state with
    TraCI's requests) towards ``direction`` (SUMO's ``bit`` for it): a wish for that side only,
    for one of the reasons kept, not blocked, is a want (strategic when the route needs it); a
    blocked strategic one marks ``blocked``.

    The second state is read when it has :data:`SECOND_STATE_BIT` (512), else the first. 512
    is SUMO's LCA_BLOCKED_BY_LEFT_LEADER, not LCA_TRACI (128), so a second state read is always
    a blocked one; this is the rule the adapter was tuned and measured with, kept as it is.
    """
    s = state[1] if state[1] & SECOND_STATE_BIT else state[0]
    if (s & bit) and (s & LCA_REASONS) and not (s & (LCA_LEFT + LCA_RIGHT - bit)):
        if s & LCA_BLOCKED:
            return Wish(found[0], found[1], found[2] or bool(s & LCA_STRATEGIC))
        return Wish(direction, bool(s & LCA_STRATEGIC), found[2])
    return found


def judge_state(state: tuple) -> tuple:
    """(left, right): :func:`wish_towards` of ``state`` towards each side, or None where it is
    neither a want nor a blocked strategic wish."""
    out = []
    for direction, bit in SIDES:
        f = wish_towards(state, direction, bit, NO_WISH)
        out.append(f if (f[0] or f[2]) else None)
    return tuple(out)


def held_want(want: int, strategic: bool, since_s: float, t_s: float, persist_s: float = PERSIST_S) -> tuple:
    """Persistence of a tactical wish: ``(want now, since_s, forget)``.

    A tactical ``want`` (not ``strategic``) counts once it has lasted ``persist_s`` since
    ``since_s`` (NaN: it begins now, at ``t_s``); a strategic one counts at once; no want
    ``forget``s a pending tactical wish (its ``since_s`` is to be cleared).
    """
    if want and not strategic:
        if math.isnan(since_s):
            since_s = t_s
        if t_s - since_s < persist_s - 1e-9:
            return 0, since_s, False
        return want, since_s, False
    return want, since_s, not want


# ------------------------------------------------------------------------------ room
def route_room(best_lanes, lane_id: str, pos_m: float) -> tuple:
    """(distance left on ``lane_id`` before the route needs another lane (m), signed number of
    lane changes SUMO needs) from SUMO's best lanes (``vehicle.getBestLanes``) at lane
    position ``pos_m``; (inf, 0) if ``lane_id`` is not among them."""
    for b in best_lanes:
        if b[0] == lane_id:
            return float(b[1]) - float(pos_m), int(b[3])
    return math.inf, 0


def continuation(best_lanes, lane_id: str) -> frozenset:
    """The lanes SUMO will take from ``lane_id`` along the vehicle's route (the best
    continuation of ``vehicle.getBestLanes`` for that lane; empty if it is not among them):
    where a lane splits at a junction, SUMO follows them."""
    for b in best_lanes:
        if b[0] == lane_id:
            return frozenset(b[5])
    return frozenset()


def room_for_changes(room_m: float, changes: int, speed_mps: float, lead_s: float, lane_change_s: float,
                     min_lane_change_s: float, min_ramp_m: float = 0.0) -> Room:
    """How long each of ``changes`` strategic lane changes may take with ``room_m`` left at
    ``speed_mps``: each needs the driver's preview lead ``lead_s`` plus its ramp (at least
    ``min_ramp_m`` of road, :data:`nlk.plugin.fleet.MIN_RAMP_M`), with 1 s of margin before
    the lane's end; at most ``lane_change_s``, and no room (``duration_s`` None) when less
    than ``min_lane_change_s`` fits, or less than the shortest ramps at walking pace."""
    n = max(abs(changes), 1)
    v = max(float(speed_mps), 1.0)
    fit = (room_m / v - 1.0) / n - lead_s
    if fit < min_lane_change_s or room_m < n * (lead_s * v + float(min_ramp_m)) + v:
        return Room(None, room_m, n, v)
    return Room(min(lane_change_s, fit), room_m, n, v)


# ------------------------------------------------------------------------------ gaps
def nearest_around(p_m: float, ego: str, groups, range_m: float = GAP_RANGE_M) -> tuple:
    """The nearest vehicle ahead and behind lane position ``p_m``, other than ``ego``, within
    ``range_m``: ``(lead, back)``, each ``(position, id)`` or None. ``groups``: pairs of
    ([(id, lane position)], offset of that lane's start on the target lane's axis)."""
    lead = back = None
    hi, lo = p_m + range_m, p_m - range_m
    for here, off in groups:
        for nid, x in here:
            x += off
            if nid == ego:
                continue
            if p_m <= x <= hi:
                if lead is None or (x, nid) < lead:
                    lead = (x, nid)
            elif lo <= x < p_m and (back is None or (x, nid) > back):
                back = (x, nid)
    return lead, back


def gap_short(gap: Gap, t_cross_s: float, factor: float, headway_s: float = 0.0) -> bool:
    """Whether ``gap`` now or ``t_cross_s`` from now (at constant speeds) is below ``factor``
    times the secure gap plus ``headway_s`` times the rear's speed."""
    g, secure, v_rear, v_front = gap
    return min(g, g + (v_front - v_rear) * t_cross_s) < factor * (secure + headway_s * v_rear)


def gap_block(lead: Gap | None, back: Gap | None, t_cross_s: float, factor: float,
              headway_s: float = 0.0) -> GapBlock | None:
    """What keeps a lane change from starting (``factor`` ``START_GAP_FACTOR``) or going on
    (``GO_GAP_FACTOR``) to the crossing ``t_cross_s`` from now: the gap behind the vehicle
    ahead on the target lane (``lead``, the ego is the rear), else the gap in front of the
    vehicle behind (``back``, the ego is the front); None when both are fine (or absent)."""
    tc = max(float(t_cross_s), 0.0)
    if lead is not None and gap_short(lead, tc, factor, headway_s):
        return GapBlock.LEADER
    if back is not None and gap_short(back, tc, factor, headway_s):
        return GapBlock.FOLLOWER
    return None


def when_blocked(block: GapBlock, strategic: bool, t_s: float, speed_mps: float, make_room_until_s: float) -> Blocked:
    """No gap yet (the wish is read again at the next glance): a driver who must change (the
    route needs it) and has a car beside-ahead (``block`` LEADER) slows down by 1.5 m/s (at
    most 20 %) over 2 s to drop in behind it, again every 3 s while needed; a tactical wish is
    read again in 0.5 s."""
    slow, until = None, make_room_until_s
    if strategic and block is GapBlock.LEADER and t_s >= make_room_until_s:
        until = t_s + 3.0
        slow = max(float(speed_mps) - 1.5, 0.8 * float(speed_mps))
    return Blocked(slow, 2.0, until, None if strategic else t_s + 0.5)


def ease_off(speed_mps: float, lead_speed_mps: float, gap_m: float, secure_m: float) -> tuple | None:
    """After an aborted change, back in its lane behind the vehicle it was leaving: a driver
    faster than that leader within twice the secure gap eases off to its speed (less 0.5 m/s)
    at up to 3 m/s^2: ``(speed, over_s)`` for ``slowDown``, or None."""
    v, v_l = speed_mps, lead_speed_mps
    if v > v_l and gap_m < 2.0 * secure_m:
        return max(v_l - 0.5, 0.0), max((v - v_l + 0.5) / 3.0, 0.5)
    return None


# ------------------------------------------------------------------------------ curve cutting
#: Margin (m) before and after the ego's body within which a vehicle on a lane beside is beside it.
BESIDE_MARGIN_M = 5.0
#: How far ahead in time (s, at the closing speed) a vehicle on a lane beside counts as coming beside.
BESIDE_AHEAD_S = 3.0


def alongside(vehicles, p_m: float, ego_length_m: float, speed_mps: float, ego: str, length_of,
              speed_of) -> list:
    """Ids of ``vehicles`` ([(id, lane position of the front)] on a lane beside, same edge),
    other than ``ego``, whose bodies are beside the ego's (front at lane position ``p_m``,
    length ``ego_length_m``; :data:`BESIDE_MARGIN_M` before and after it) or that it closes in
    on (speed ``speed_mps``) within :data:`BESIDE_AHEAD_S`; ``length_of(id)`` and ``speed_of(id)``
    give a vehicle's length (m) and speed (m/s)."""
    lo, near = p_m - ego_length_m - BESIDE_MARGIN_M, p_m + BESIDE_MARGIN_M
    out = []
    for nid, x in vehicles:
        if nid == ego or x < lo:
            continue
        rear_ahead = x - length_of(nid) - near          # (m) from the zone beside the ego
        if rear_ahead <= 0.0 or rear_ahead <= BESIDE_AHEAD_S * (speed_mps - speed_of(nid)):
            out.append(nid)
    return out


def beside_bound_m(side: int, lane_width_m: float, other_width_m: float, lateral_m: float, width_m: float,
                   ego_width_m: float, clearance_m: float) -> float:
    """The ego's largest (``side`` +1: a vehicle on the lane to its left) or smallest (-1:
    to its right) lateral offset from its lane's centre (m, + left) at which its body
    (``ego_width_m``) keeps ``clearance_m`` from the body (``width_m``) of a vehicle on the
    lane beside (``other_width_m`` wide; the ego's lane ``lane_width_m``) at SUMO's lateral
    offset ``lateral_m`` from that lane's centre. For a vehicle beside on the ego's own lane
    (:func:`side_in_lane`) both widths are 0."""
    centre = side * 0.5 * (lane_width_m + other_width_m) + lateral_m
    edge = centre - side * 0.5 * width_m
    return edge - side * (clearance_m + 0.5 * ego_width_m)


#: How far (m) SUMO may have an ego's body beyond the bounds that keep its lateral gap to the
#: bodies beside (:func:`beside_hold_m`): the model aims within them, and its steering's lag, or
#: SUMO's kinked lane centre beside the smoothed line, may take the body up to this much
#: closer before the placement moves it (at least 0.35 m of SUMO's default 0.6 m minGapLat
#: remain). On the Berlin ring (three seeds, 600 s) 0.1, 0.25 and 0.4 m all halved the hard
#: brakings; 0.25 m is the middle one.
BESIDE_SLACK_M = 0.25


def _middle_where_squeezed(low_m, high_m) -> tuple:
    """Bounds from the bodies beside (m, arrays; -inf / inf where none), both at their middle
    where they cross (the bodies squeeze the ego from both sides; only where both are finite)."""
    lo, hi = np.asarray(low_m, float), np.asarray(high_m, float)
    squeezed = lo > hi
    with np.errstate(invalid="ignore"):
        mid = 0.5 * (lo + hi)
    return np.where(squeezed, mid, lo), np.where(squeezed, mid, hi)


#: Most (m) the placement moves the body SUMO has from where the model has it
#: (:func:`beside_hold_m`): the logs keep the model's offset, and a larger hold would move the
#: body across its lane where the bounds beside ask for that (two vehicles standing abreast in
#: one lane, a jam).
BESIDE_HOLD_MAX_M = 0.3
#: Fastest change (m/s) of that hold: it sets in and lets go at a lateral speed a car has, not
#: in a jump when the bounds beside change from one glance to the next.
BESIDE_HOLD_RATE_MPS = 1.0


def beside_hold_m(offset_m, low_m, high_m, held_m, dt_s: float, slack_m: float = BESIDE_SLACK_M,
                  most_m: float = BESIDE_HOLD_MAX_M, rate_mps: float = BESIDE_HOLD_RATE_MPS):
    """How far (m, arrays) the placement moves the offsets from SUMO's lane centre written to
    SUMO (``offset_m``, the model's) so that the body is within ``slack_m`` of the bounds from
    the bodies beside (``low_m``, ``high_m``: :func:`beside_bound_m`, -inf / inf where none;
    where they squeeze the body from both sides, within ``slack_m`` of their middle): from the
    last hold ``held_m`` by at most ``rate_mps`` over ``dt_s``, and never more than ``most_m``."""
    d = np.asarray(offset_m, float)
    lo, hi = _middle_where_squeezed(low_m, high_m)
    lo, hi = lo - slack_m, hi + slack_m
    want = np.minimum(np.maximum(d, lo), hi) - d
    held = np.asarray(held_m, float)
    step = rate_mps * max(float(dt_s), 0.0)
    return np.clip(np.clip(want, held - step, held + step), -most_m, most_m)


def body_caps(cap_low_m, cap_high_m, body_low_m, body_high_m) -> tuple:
    """The offset caps (m, arrays) once the bounds from the bodies beside (``body_low_m``,
    ``body_high_m``: :func:`beside_bound_m`, -inf / inf where none) are added to the caps at
    the lane lines (``cap_low_m``, ``cap_high_m``: a lane beside too busy to cut into).

    Where the bodies squeeze the ego from both sides, it keeps the middle. A body outranks a
    lane line: where the gap to a body needs the ego beyond a lane-line cap, it moves as far
    as the gap needs and no further (both caps at that bound)."""
    lo, hi = _middle_where_squeezed(body_low_m, body_high_m)
    return (np.minimum(np.maximum(cap_low_m, lo), hi), np.maximum(np.minimum(cap_high_m, hi), lo))


def side_in_lane(lateral_m: float, width_m: float, ego_lateral_m: float, ego_width_m: float) -> int:
    """Which side of the ego (+1 left, -1 right) a vehicle on the ego's own lane is on, from
    SUMO's lateral offsets of both (m, + left) and their widths (m): 0 when their bodies
    overlap laterally (a leader or follower in line, not a vehicle beside; in SUMO's sub-lane
    model a vehicle beside may share the lane, passing half over a line)."""
    apart = lateral_m - ego_lateral_m
    if abs(apart) < 0.5 * (width_m + ego_width_m):
        return 0
    return 1 if apart > 0.0 else -1


def lane_busy(vehicles, p_m: float, speed_mps: float, ego: str) -> bool:
    """Whether one of ``vehicles`` ([(id, lane position)] on the lane beside), other than
    ``ego``, is between ``1.5 s * v + 10 m`` behind and ``3 s * v + 10 m`` ahead of lane
    position ``p_m`` (same edge): a person then does not cut a curve into that lane."""
    lo, hi = p_m - 1.5 * speed_mps - 10.0, p_m + 3.0 * speed_mps + 10.0
    for nid, x in vehicles:
        if lo <= x <= hi and nid != ego:
            return True
    return False
