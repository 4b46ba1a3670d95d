"""The lane-change policy of NLK drivers in SUMO (nlk.plugin.sumo.lane_change_policy): plain
functions, snapshots in and decisions out, tested without SUMO. The real-SUMO runs that drive
them are in tests/test_sumo_controller.py and tests/test_sumo_gaps.py."""

import math

import numpy as np
from numpy.testing import assert_allclose

import pytest

from nlk.plugin.sumo import lane_change_policy as P
from nlk.plugin.sumo.lane_change_policy import Gap, GapBlock, Wish

L, R, S, B, X = P.LCA_LEFT, P.LCA_RIGHT, P.LCA_STRATEGIC, P.LCA_BLOCKED, P.SECOND_STATE_BIT
SPEED_GAIN, KEEP_RIGHT, COOPERATIVE = 32, 64, 16


# ------------------------------------------------------------------------------ wishes
@pytest.mark.parametrize("state, direction, expect", [
    ((L | SPEED_GAIN, 0), 1, Wish(1, False, False)),            # tactical, left
    ((R | KEEP_RIGHT, 0), -1, Wish(-1, False, False)),          # tactical, right
    ((L | COOPERATIVE, 0), 1, Wish(1, False, False)),
    ((R | S, 0), -1, Wish(-1, True, False)),                    # strategic: the route needs it
    ((L | S | B, 0), 1, Wish(0, False, True)),                  # strategic but blocked: no want, marked
    ((L | SPEED_GAIN | B, 0), 1, P.NO_WISH),                     # tactical and blocked: nothing
    ((L, 0), 1, P.NO_WISH),                                      # no reason kept
    ((L | R | S, 0), 1, P.NO_WISH),                              # both sides at once: not a wish
    ((R | S, 0), 1, P.NO_WISH),                                  # the other side's bit
    # the second state is read when it has bit 512 (SUMO's LCA_BLOCKED_BY_LEFT_LEADER), and is
    # then blocked: a strategic wish in it only marks blocked, a tactical one is nothing
    ((L | SPEED_GAIN, X | R | S), -1, Wish(0, False, True)),
    ((L | SPEED_GAIN, X | R | SPEED_GAIN), -1, P.NO_WISH),
    ((L | SPEED_GAIN, X | R | S), 1, P.NO_WISH),
    ((L | SPEED_GAIN, R | S), 1, Wish(1, False, False)),        # without it, the first state
])
def test_wish_towards_decodes_sumo_s_bits(state, direction, expect):
    bit = L if direction > 0 else R
    assert P.wish_towards(state, direction, bit) == expect


def test_a_blocked_strategic_wish_keeps_a_want_found_before():
    """Side by side: a want found on the first side is kept while the second only marks blocked."""
    found = P.wish_towards((L | SPEED_GAIN, 0), 1, L)
    assert P.wish_towards((R | S | B, 0), -1, R, found) == Wish(1, False, True)


def test_judge_state_gives_both_sides_or_none():
    assert P.judge_state((L | S, 0)) == (Wish(1, True, False), None)
    assert P.judge_state((R | S | B, 0)) == (None, Wish(0, False, True))
    assert P.judge_state((L | R | SPEED_GAIN, 0)) == (None, None)
    assert P.judge_state((0, 0)) == (None, None)


# ------------------------------------------------------------------------------ persistence
def test_a_tactical_wish_must_persist_before_it_counts():
    want, since, forget = P.held_want(1, False, math.nan, 10.0)
    assert (want, since, forget) == (0, 10.0, False)             # begins now, does not count yet
    assert P.held_want(1, False, since, 10.2) == (0, 10.0, False)
    assert P.held_want(1, False, since, 10.0 + P.PERSIST_S) == (1, 10.0, False)
    assert P.held_want(-1, False, since, 12.0) == (-1, 10.0, False)


def test_a_strategic_wish_counts_at_once_and_no_wish_forgets():
    want, since, forget = P.held_want(1, True, math.nan, 10.0)
    assert want == 1 and math.isnan(since) and forget is False
    want, since, forget = P.held_want(0, False, 9.0, 10.0)
    assert want == 0 and forget is True                         # a pending tactical wish ended


# ------------------------------------------------------------------------------ room
def test_route_room_reads_sumo_s_best_lanes():
    best = (("e_0", 500.0, 0.0, -1, True, ("f_0",)), ("e_1", 900.0, 0.0, 0, True, ("f_1",)))
    assert P.route_room(best, "e_0", 120.0) == (380.0, -1)
    assert P.route_room(best, "e_1", 120.0) == (780.0, 0)
    assert P.route_room(best, "g_0", 120.0) == (math.inf, 0)


def test_room_for_changes_shrinks_the_change_or_gives_up():
    # plenty: the usual duration
    r = P.room_for_changes(900.0, -1, 30.0, 1.0, 6.0, 3.0)
    assert r.duration_s == 6.0 and r.changes == 1
    # (200 / 30 - 1) / 1 - 1 = 4.67 s: shortened
    r = P.room_for_changes(200.0, 1, 30.0, 1.0, 6.0, 3.0)
    assert r.duration_s == pytest.approx(200.0 / 30.0 - 2.0)
    # two changes in 150 m: (5 - 1) / 2 - 1 = 1 s < 3 s: no room (and the figures of the message)
    r = P.room_for_changes(150.0, -2, 30.0, 1.0, 6.0, 3.0)
    assert r.duration_s is None and (r.room_m, r.changes, r.speed_mps) == (150.0, 2, 30.0)
    # standing still counts as 1 m/s; no change needed counts as one
    r = P.room_for_changes(20.0, 0, 0.0, 1.0, 6.0, 3.0)
    assert r.speed_mps == 1.0 and r.changes == 1 and r.duration_s == 6.0
    assert P.room_for_changes(math.inf, 1, 30.0, 1.0, 6.0, 3.0).duration_s == 6.0
    # standing near a lane's end: the time fits (1 m/s), the shortest ramp at walking pace does not
    assert P.room_for_changes(20.0, 1, 0.0, 1.0, 6.0, 3.0, min_ramp_m=15.0).duration_s is not None
    assert P.room_for_changes(12.0, 1, 0.0, 1.0, 6.0, 3.0).duration_s is not None
    assert P.room_for_changes(12.0, 1, 0.0, 1.0, 6.0, 3.0, min_ramp_m=15.0).duration_s is None
    assert P.room_for_changes(30.0, -2, 0.5, 1.0, 6.0, 3.0, min_ramp_m=15.0).duration_s is None   # < 2 x 16 + 1 m


# ------------------------------------------------------------------------------ gaps
def test_nearest_around_finds_the_vehicle_ahead_and_behind_on_the_target_axis():
    target = [("a", 150.0), ("b", 60.0), ("ego", 100.0)]
    after = [("c", 5.0)]              # a lane starting 300 m along the target's axis: x = 305
    before = [("d", 80.0)]            # a lane ending at the target's start, 120 m long: x = -40
    lead, back = P.nearest_around(100.0, "ego", [(target, 0.0), (after, 300.0), (before, -120.0)])
    assert lead == (150.0, "a") and back == (60.0, "b")
    lead, back = P.nearest_around(100.0, "ego", [(after, 300.0), (before, -120.0)])
    assert lead is None and back == (-40.0, "d")                # 305 m is beyond 200 m
    lead, back = P.nearest_around(100.0, "ego", [([("x", 100.0), ("y", 100.0)], 0.0)], 50.0)
    assert lead == (100.0, "x") and back is None                # level counts as ahead; ties by id


def test_gap_too_short_now_blocks():
    lead = Gap(10.0, 20.0, 30.0, 30.0)
    assert P.gap_block(lead, None, 0.0, 1.0) is GapBlock.LEADER
    back = Gap(10.0, 20.0, 30.0, 30.0)
    assert P.gap_block(None, back, 0.0, 1.0) is GapBlock.FOLLOWER
    assert P.gap_block(None, None, 5.0, P.START_GAP_FACTOR) is None


def test_gap_too_short_at_the_crossing_blocks():
    """A gap fine now that closes before the crossing (constant speeds) blocks; one that opens does not."""
    closing = Gap(30.0, 20.0, 30.0, 25.0)              # the ego behind a slower leader
    assert P.gap_block(closing, None, 0.0, 1.0) is None
    assert P.gap_block(closing, None, 3.0, 1.0) is GapBlock.LEADER          # 30 - 5 * 3 = 15 < 20
    opening = Gap(25.0, 20.0, 25.0, 30.0)
    assert P.gap_block(opening, None, 10.0, 1.0) is None
    # a time in the past is now
    assert P.gap_block(Gap(30.0, 20.0, 25.0, 30.0), None, -5.0, 1.0) is None


def test_start_needs_more_than_going_on():
    """A change starts with 1.15 times the secure gap and goes on with 0.9 times: in between the
    same gap blocks a start but not a change under way (no start-abort flicker)."""
    back = Gap(20.0, 20.0, 32.0, 30.0)                 # follower closing at 2 m/s
    assert P.gap_block(None, back, 1.0, P.START_GAP_FACTOR) is GapBlock.FOLLOWER     # 18 < 23
    assert P.gap_block(None, back, 1.0, P.GO_GAP_FACTOR) is None                     # 18 >= 18
    assert P.gap_block(None, back, 1.5, P.GO_GAP_FACTOR) is GapBlock.FOLLOWER        # 17 < 18


def test_leader_is_judged_before_follower_and_headway_counts():
    short = Gap(5.0, 20.0, 30.0, 30.0)
    assert P.gap_block(short, short, 0.0, 1.0) is GapBlock.LEADER
    fine = Gap(25.0, 20.0, 30.0, 30.0)
    assert P.gap_block(fine, None, 0.0, 1.0) is None
    assert P.gap_block(fine, None, 0.0, 1.0, headway_s=0.5) is GapBlock.LEADER      # 25 < 20 + 15
    assert P.gap_block(None, fine, 0.0, 1.0, headway_s=0.5) is GapBlock.FOLLOWER


def test_a_blocked_strategic_driver_drops_back_behind_the_leader_every_3_s():
    b = P.when_blocked(GapBlock.LEADER, True, 10.0, 30.0, 0.0)
    assert b.slow_to_mps == 28.5 and b.slow_over_s == 2.0 and b.make_room_until_s == 13.0
    assert b.wish_after_s is None                                  # read again at the next glance
    again = P.when_blocked(GapBlock.LEADER, True, 11.0, 29.0, b.make_room_until_s)
    assert again.slow_to_mps is None and again.make_room_until_s == 13.0
    assert P.when_blocked(GapBlock.LEADER, True, 5.0, 5.0, 0.0).slow_to_mps == 4.0      # at most 20 %
    # a car behind: nothing to drop back for; a tactical wish: glance again in 0.5 s
    assert P.when_blocked(GapBlock.FOLLOWER, True, 10.0, 30.0, 0.0).slow_to_mps is None
    t = P.when_blocked(GapBlock.LEADER, False, 10.0, 30.0, 0.0)
    assert t.slow_to_mps is None and t.wish_after_s == 10.5


def test_ease_off_after_an_abort_only_when_faster_and_close():
    assert P.ease_off(32.0, 30.0, 30.0, 20.0) == (29.5, pytest.approx(2.5 / 3.0))
    assert P.ease_off(30.2, 30.0, 30.0, 20.0) == (29.5, 0.5)
    assert P.ease_off(29.0, 30.0, 10.0, 20.0) is None                  # slower than the leader
    assert P.ease_off(32.0, 30.0, 45.0, 20.0) is None                  # beyond twice the secure gap


def test_lane_busy_window_and_self():
    v, p = 20.0, 500.0               # window: 460 m to 570 m
    assert P.lane_busy([("a", 461.0)], p, v, "ego")
    assert P.lane_busy([("a", 569.0)], p, v, "ego")
    assert not P.lane_busy([("a", 455.0), ("b", 575.0)], p, v, "ego")
    assert not P.lane_busy([("ego", 500.0)], p, v, "ego")


# ------------------------------------------------------------------------------ glances
@pytest.mark.parametrize("intent_hz, step_s", [(4.0, 0.1), (4.0, 0.01), (3.0, 0.1), (4.0, 0.2)])
def test_each_ego_glances_at_intent_hz_staggered_over_the_egos(intent_hz, step_s):
    """Each ego reads SUMO's wishes exactly ``intent_hz`` times a second on average (also when a
    glance does not fall on a whole number of steps), and the egos' glances are spread over the
    steps (each step close to the mean share of them), not all at once."""
    import numpy as np

    from nlk.plugin.sumo.wishes import WishReader

    w = WishReader(net=None, hot=None)
    w.schedule(intent_hz, step_s)
    n, steps = 97, int(round(10.0 / step_s))          # 10 s
    due = np.array([w.glance_due(k, n) for k in range(1, steps + 1)])
    per_ego = due.sum(axis=0)
    assert np.all(np.abs(per_ego - intent_hz * 10.0) <= 1), per_ego
    per_step = due.sum(axis=1)
    share = n * intent_hz * step_s
    assert np.all(np.abs(per_step - share) <= 1.5), (per_step.min(), per_step.max(), share)


def test_glances_every_step_when_the_rate_is_off_or_above_a_step():
    from nlk.plugin.sumo.wishes import WishReader

    for hz, step in ((0.0, 0.1), (20.0, 0.1)):
        w = WishReader(net=None, hot=None)
        w.schedule(hz, step)
        assert w.glance_due(3, 5).tolist() == [True] * 5
    assert WishReader(None, None).glance_due(1, 0).shape == (0,)


# ------------------------------------------------------------------------------ beside
def test_alongside_takes_the_vehicles_beside_and_those_closed_in_on():
    lengths = {"beside": 5.0, "ahead_slow": 5.0, "ahead_fast": 5.0, "behind": 5.0, "far_behind": 5.0, "truck": 16.0}
    speeds = {"beside": 20.0, "ahead_slow": 20.0, "ahead_fast": 35.0, "behind": 20.0, "far_behind": 20.0, "truck": 25.0}
    # the ego's front at 100 m, 5 m long, at 30 m/s: beside from 90 m (rear - 5 m) to 105 m (front + 5 m)
    lane = [("beside", 102.0), ("ahead_slow", 130.0), ("ahead_fast", 112.0), ("behind", 91.0),
            ("far_behind", 89.0), ("truck", 150.0), ("ego", 100.0)]
    got = P.alongside(lane, 100.0, 5.0, 30.0, "ego", lengths.__getitem__, speeds.__getitem__)
    # ahead_slow: rear 20 m past the zone, closing at 10 m/s: within 3 s; ahead_fast pulls away;
    # the truck's rear (134 m) is 29 m past the zone, closing at 5 m/s: 15 m in 3 s
    assert sorted(got) == ["ahead_slow", "behind", "beside"]


def test_beside_bound_keeps_the_gap_to_the_body_beside():
    # a 1.8 m car centred on the 3.5 m lane to the left: its right edge 0.85 m beyond the line
    hi = P.beside_bound_m(+1, 3.5, 3.5, 0.0, 1.8, 1.8, 0.6)
    assert hi == pytest.approx(1.75 + 0.85 - 0.6 - 0.9)
    # the same car 0.5 m over the line (its centre 1.35 m right of its lane's centre)
    hi = P.beside_bound_m(+1, 3.5, 3.5, -1.35, 1.8, 1.8, 0.6)
    assert hi == pytest.approx(1.75 - 0.5 - 0.6 - 0.9)
    # mirrored: a 2.5 m truck on a 3.75 m lane to the right, 0.2 m toward the ego
    lo = P.beside_bound_m(-1, 3.5, 3.75, +0.2, 2.5, 1.8, 0.6)
    assert lo == pytest.approx(-(1.75 + 1.875 - 0.2 - 1.25) + 0.6 + 0.9)



def test_side_in_lane_tells_a_car_beside_from_one_in_line():
    # the ego (1.0 m) at the centre; a 1.0 m car 1.1 m to the left: beside, on the left
    assert P.side_in_lane(1.1, 1.0, 0.0, 1.0) == 1
    # the same car seen by an ego 0.6 m left of the centre: their bodies overlap, in line
    assert P.side_in_lane(1.1, 1.0, 0.6, 1.0) == 0
    # a 2.5 m truck 1.9 m to the right of a 1.8 m ego: 0.25 m apart, beside on the right
    assert P.side_in_lane(-1.9, 2.5, 0.25, 1.8) == -1
    # a car in the same lane beside: its bound is the beside bound with no lane widths
    hi = P.beside_bound_m(+1, 0.0, 0.0, 1.1, 1.0, 1.0, 0.6)
    assert hi == pytest.approx(1.1 - 0.5 - 0.6 - 0.5)


def test_a_body_beside_outranks_the_cap_at_a_lane_line():
    inf = np.inf
    # a lane line on the left capped at +0.1 m (a busy lane), a truck on the right needing
    # the ego at +0.5 m: the ego goes to +0.5 m, not beyond
    lo, hi = P.body_caps(np.array([-inf]), np.array([0.1]), np.array([0.5]), np.array([inf]))
    assert_allclose(np.r_[lo, hi], [0.5, 0.5], atol=1e-12)
    # no conflict: the tighter of each pair
    lo, hi = P.body_caps(np.array([-0.3]), np.array([0.1]), np.array([-0.6]), np.array([0.05]))
    assert_allclose(np.r_[lo, hi], [-0.3, 0.05], atol=1e-12)
    # bodies on both sides closer than both gaps: the middle between their bounds
    lo, hi = P.body_caps(np.array([-inf]), np.array([inf]), np.array([0.4]), np.array([-0.2]))
    assert_allclose(np.r_[lo, hi], [0.1, 0.1], atol=1e-12)
    # nothing beside: the lane-line caps unchanged
    lo, hi = P.body_caps(np.array([-0.2]), np.array([inf]), np.array([-inf]), np.array([inf]))
    assert_allclose(np.r_[lo, hi], [-0.2, inf], atol=1e-12)


def test_the_placement_holds_the_body_within_the_slack_of_the_bounds_beside():
    inf = np.inf
    d = np.array([-0.40, 0.00, 0.30, 0.25, 0.9])
    lo = np.array([0.16, -inf, -inf, 0.40, -inf])
    hi = np.array([inf, inf, 0.10, -0.20, inf])
    zero = np.zeros(5)
    # a body beside on the right asks >= 0.16 m: the lagging body is moved to 0.06 m; nothing
    # beside: not moved; a body on the left: to 0.2 m; squeezed from both sides: within the
    # slack of the middle (0.1 m); nothing beside: not moved
    held = P.beside_hold_m(d, lo, hi, zero, 1.0, slack_m=0.1, most_m=1.0, rate_mps=10.0)
    assert_allclose(d + held, [0.06, 0.0, 0.2, 0.2, 0.9], atol=1e-12)
    # never more than most_m from the model's offset
    held = P.beside_hold_m(d, lo, hi, zero, 1.0, slack_m=0.0, most_m=0.3, rate_mps=10.0)
    assert_allclose(held, [0.3, 0.0, -0.2, -0.15, 0.0], atol=1e-12)
    # it sets in at rate_mps from the last hold, and lets go as gradually
    held = P.beside_hold_m(d, lo, hi, zero, 0.1, slack_m=0.0, most_m=1.0, rate_mps=1.0)
    assert_allclose(held, [0.1, 0.0, -0.1, -0.1, 0.0], atol=1e-12)
    released = P.beside_hold_m(d, np.full(5, -inf), np.full(5, inf), np.full(5, 0.25), 0.1, rate_mps=1.0)
    assert_allclose(released, np.full(5, 0.15), atol=1e-12)


def test_continuation_is_the_best_lanes_of_the_vehicle_s_lane():
    best = (("e_0", 500.0, 0.0, 0, True, ("e_0", "f_0", "g_1")), ("e_1", 300.0, 0.0, -1, True, ("e_1", "f_2")))
    assert P.continuation(best, "e_0") == {"e_0", "f_0", "g_1"}
    assert P.continuation(best, "e_1") == {"e_1", "f_2"}
    assert P.continuation(best, "x_0") == frozenset()
