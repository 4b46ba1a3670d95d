"""Kinked lane shapes (imported networks): rounded as a driver takes them, reported when
still too sharp for the speed limit; `round_corners` itself checked without SUMO."""

import logging
import os
import subprocess

import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.road import arc_polyline, round_corners
from sumo_nets import plain_network


def _dist_to_polyline(q, v):
    a, b = q[:-1], q[1:]
    ab = b - a
    u = np.clip(np.einsum("ij,ij->i", v - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return np.hypot(*(a + u[:, None] * ab - v).T).min()


def _headings(p):
    d = np.diff(p, axis=0)
    return np.arctan2(d[:, 1], d[:, 0])


def test_round_corners_removes_a_kink_within_the_deviation():
    p = np.array([[0.0, 0.0], [600.0, 0.0], [1200.0, 42.0], [1800.0, 42.0]])
    q, src, corners = round_corners(p, max_deviation_m=1.0)
    assert_allclose(q[0], p[0]) and assert_allclose(q[-1], p[-1])
    steps = np.abs(np.angle(np.exp(1j * np.diff(_headings(q)))))
    assert steps.max() < np.radians(0.5)
    # the arc passes within 1 m of each kink vertex and never further than that from the polyline
    for v in p[1:3]:
        assert 0.99 < _dist_to_polyline(q, v) <= 1.0 + 1e-3     # + the sagitta of 1 m chords
    th = np.arctan2(42.0, 600.0)
    assert [c[0] for c in corners] == [1, 2]
    assert_allclose([c[1] for c in corners], [th, -th], rtol=1e-12)
    assert_allclose(corners[0][2], 1.0 / (1.0 / np.cos(th / 2) - 1.0), rtol=1e-12)
    assert src.min() == 0 and src.max() == 3 and np.all(np.diff(src) >= 0)


def test_round_corners_leaves_a_sampled_curve_on_its_circle():
    r = 620.0
    p = arc_polyline(r, 600.0, 5.0)          # a left arc from the origin, heading +x
    q, _, _ = round_corners(p, max_deviation_m=1.0)
    centre = np.array([0.0, r])
    assert np.abs(np.hypot(*(q - centre).T) - r).max() < 0.01
    assert np.abs(np.hypot(*(p - centre).T) - r).max() < 1e-6


def test_round_corners_merges_close_vertices_of_a_split_kink():
    """A kink split over a short junction lane (two vertices 1.2 m apart) is one corner."""
    p = np.array([[0.0, 0.0], [600.0, 0.0], [601.2, 0.08], [1200.0, 160.0]])
    _, _, corners = round_corners(p, max_deviation_m=1.0)
    assert len(corners) == 1 and abs(np.degrees(corners[0][1]) - np.degrees(np.arctan2(160.0, 600.0))) < 0.5


def _round_corners_loop(points, max_deviation_m: float = 1.0, merge_m: float = 4.0, step_m: float = 1.0):
    """Reference: the first, vertex-by-vertex implementation of round_corners."""
    pts = np.asarray(points, float)
    n = len(pts)
    if n < 3:
        return pts.copy(), np.arange(n), []
    keep = [0]
    for k in range(1, n - 1):
        if np.hypot(*(pts[k] - pts[keep[-1]])) >= merge_m:
            keep.append(k)
    if np.hypot(*(pts[n - 1] - pts[keep[-1]])) < merge_m and len(keep) > 1:
        keep.pop()
    keep.append(n - 1)
    idx = np.array(keep)
    p = pts[idx]
    if len(p) < 3:
        return p, idx, []
    seg = np.diff(p, axis=0)
    L = np.hypot(seg[:, 0], seg[:, 1])
    h = np.arctan2(seg[:, 1], seg[:, 0])
    turn = np.angle(np.exp(1j * (h[1:] - h[:-1])))          # turning angle at vertices 1..m-2
    out, src, corners = [p[0]], [idx[0]], []
    for k in range(1, len(p) - 1):
        th = float(turn[k - 1])
        a = abs(th)
        if a < 1e-6:
            out.append(p[k])
            src.append(idx[k])
            continue
        t_half = np.tan(a / 2.0)
        r_dev = max_deviation_m / (1.0 / np.cos(a / 2.0) - 1.0)
        r_fit = 0.5 * min(L[k - 1], L[k]) / t_half
        r = min(r_dev, r_fit)
        if a > np.radians(1.0):
            corners.append((int(idx[k]), th, float(r)))
        T = r * t_half                                       # tangent length
        u0 = seg[k - 1] / L[k - 1]
        a0 = p[k] - u0 * T                                   # arc start (on the incoming segment)
        nrm = np.array([-u0[1], u0[0]]) * np.sign(th)        # towards the arc centre
        c = a0 + nrm * r
        phi0 = np.arctan2(a0[1] - c[1], a0[0] - c[0])
        m = max(int(np.ceil(r * a / step_m)), 1)
        ang = phi0 + np.sign(th) * a * np.arange(m + 1) / m
        arc = c + r * np.column_stack([np.cos(ang), np.sin(ang)])
        out.extend(arc)
        src.extend([idx[k]] * len(arc))
    out.append(p[-1])
    src.append(idx[-1])
    return np.array(out), np.array(src), corners


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_round_corners_matches_the_vertex_loop_reference(seed):
    """The vectorised round_corners equals the vertex-by-vertex reference on random polylines
    (kinks, near-straight runs, vertices closer than the merge distance)."""
    rng = np.random.default_rng(seed)
    cases = [np.cumsum(rng.normal(size=(400, 2)) * [6.0, 1.5] + [4.0, 0.0], axis=0),
             np.cumsum(rng.uniform(0.2, 3.0, size=(200, 2)) * [1.0, rng.choice([-1, 1])], axis=0),
             np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0], [30.0, 0.0]])]
    for p in cases:
        q, src, corners = round_corners(p, max_deviation_m=0.7)
        q0, src0, corners0 = _round_corners_loop(p, max_deviation_m=0.7)
        assert q.shape == q0.shape
        assert_allclose(q, q0, rtol=0, atol=1e-9)
        assert np.array_equal(src, src0)
        assert [c[0] for c in corners] == [c[0] for c in corners0]
        assert_allclose([c[1:] for c in corners], [c[1:] for c in corners0], rtol=1e-12, atol=1e-12)


libsumo = pytest.importorskip("libsumo")


def _kinked_network(tmp, rise_m):
    return plain_network(
        tmp, "k",
        f'<node id="A" x="0" y="0"/><node id="B" x="600" y="0"/><node id="C" x="1200" y="{rise_m}"/>'
        f'<node id="D" x="1800" y="{rise_m}"/>',
        '<edge id="ab" from="A" to="B" numLanes="2" speed="33.5"/>'
        '<edge id="bc" from="B" to="C" numLanes="2" speed="33.5"/>'
        '<edge id="cd" from="C" to="D" numLanes="2" speed="33.5"/>',
        '<vType id="car" lcStrategic="0" lcSpeedGain="0" lcKeepRight="0"/>'
        '<route id="r" edges="ab bc cd"/><vehicle id="ego" type="car" route="r" depart="0" departSpeed="max" '
        'departLane="0"><param key="nlk.profile" value="aggressive"/></vehicle>')


def _drive(cfg, tmp):
    """Drive ``cfg`` with NLK (seed 1): the ego's log and the controller."""
    df, c, _ = _drive_tracked(cfg, tmp)
    return df, c


def test_slight_junction_kinks_are_driven_smoothly(tmp_path, caplog):
    """Two 4 degree kinks at 33.5 m/s (typical of imported shapes): the driver stays within
    0.6 m of the lane centre with under 10 degrees of steering, and nothing is reported
    (unrounded, the same kinks threw the car 2.2 m off the centre with 14 degrees)."""
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        df, c = _drive(_kinked_network(tmp_path, 42.0), tmp_path)
    assert np.abs(df.lateral_offset_m).max() < 0.6
    assert np.abs(df.steering_wheel_deg).max() < 10.0
    assert not [r for r in caplog.records if "lane shapes" in r.getMessage()]
    assert [e.kind for e in c.events] == ["attach", "arrived"]


def test_sharp_junction_kink_is_reported_once(tmp_path, caplog):
    """Two 15 degree kinks at 33.5 m/s cannot be driven in the lane: each is reported once,
    with the place and the lateral acceleration it needs; the run completes."""
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        df, c = _drive(_kinked_network(tmp_path, 160.0), tmp_path)
    msgs = [r.getMessage() for r in caplog.records if "lane shapes" in r.getMessage()]
    assert len(msgs) == 2 and all("turn by 14.9 deg" in m and "m/s^2" in m for m in msgs), msgs
    assert ("ego", "arrived") in [(e.vehicle, e.kind) for e in c.events]


def test_tight_junction_turn_is_left_to_sumo_and_the_ego_taken_back(tmp_path, caplog):
    """A right-angle turn at a junction (radius well under 40 m): the lane sequence ends
    before it, SUMO drives the turn (one warning naming it), NLK takes the ego back on the
    next edge and it arrives; the ego never leaves its lane."""
    cfg = plain_network(
        tmp_path, "t", '<node id="A" x="0" y="0"/><node id="B" x="300" y="0"/><node id="C" x="300" y="300"/>',
        '<edge id="ab" from="A" to="B" numLanes="1" speed="14"/><edge id="bc" from="B" to="C" numLanes="1" speed="14"/>',
        '<route id="r" edges="ab bc"/><vehicle id="ego" route="r" depart="0" departSpeed="max">'
        '<param key="nlk.profile" value="balanced"/></vehicle>')
    with caplog.at_level(logging.WARNING, logger="nlk.sumo"):
        df, c = _drive(cfg, tmp_path)
    kinds = [e.kind for e in c.events]
    assert kinds == ["attach", "handback", "retake", "arrived"], c.events
    from nlk.plugin.sumo import HandbackReason
    assert c.events[1].cause is HandbackReason.JUNCTION_TURN
    assert c.events[1].reason.startswith("junction turn ':B_0_0'") and "m radius" in c.events[1].reason
    msgs = [r.getMessage() for r in caplog.records if r.getMessage().startswith("NLK: vehicle ego")]
    assert len(msgs) == 1 and "junction turn" in msgs[0]
    assert np.abs(df.lateral_offset_m).max() < 1.0


def _lane_added(tmp, lanes_after):
    """600 m of 2 lanes, then 600 m of ``lanes_after`` lanes (netconvert adds them on the right);
    one balanced ego departing on the right lane."""
    return plain_network(
        tmp, "j", '<node id="a" x="0" y="0"/><node id="b" x="600" y="0"/><node id="c" x="1200" y="0"/>',
        '<edge id="A" from="a" to="b" numLanes="2" speed="27.8"/>'
        f'<edge id="B" from="b" to="c" numLanes="{lanes_after}" speed="27.8"/>',
        '<route id="r" edges="A B"/><vehicle id="ego" route="r" depart="0" departLane="0" departSpeed="max">'
        '<param key="nlk.profile" value="balanced"/></vehicle>')


def _drive_tracked(cfg, tmp):
    """Drive ``cfg`` with NLK (seed 1): the ego's log, the controller, and SUMO's (x, y, lane,
    lateral lane position) of the ego at each step."""
    from nlk.plugin.sumo import LogRecorder, NLKController
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log"])
    lid, sumo = None, []
    try:
        rec = LogRecorder(tmp / "logs", keep=True)
        c = NLKController(libsumo, recorder=rec, seed=1)
        lid = libsumo.addStepListener(c)
        while libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()
            if "ego" in libsumo.vehicle.getIDList():
                x, y = libsumo.vehicle.getPosition("ego")
                sumo.append((x, y, libsumo.vehicle.getLaneID("ego"), libsumo.vehicle.getLateralLanePosition("ego")))
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    return rec.frames()["ego"], c, sumo


def test_a_jog_in_the_lane_shapes_is_driven_through_with_the_lane_markings(tmp_path):
    """Where a lane is added on the right, netconvert connects the right lane to the new one: a
    junction lane that shifts it 3.2 m sideways within 8 m and heads on (a jog; SUMO moves its
    own vehicles so). The ego follows SUMO onto the new lane without a hand-back, and its
    driver sees the lane markings run on: it steers as on the same road without the added
    lane, the log keeps its frame (no jump), and SUMO has the body on the new lane's centre."""
    (tmp_path / "jog").mkdir()
    (tmp_path / "plain").mkdir()
    cfg = _lane_added(tmp_path / "jog", 3)
    df, c, sumo = _drive_tracked(cfg, tmp_path / "jog")
    plain, c_plain, _ = _drive_tracked(_lane_added(tmp_path / "plain", 2), tmp_path / "plain")
    assert [e.kind for e in c_plain.events] == ["attach", "arrived"]
    assert [e.kind for e in c.events] == ["attach", "jog", "arrived"], c.events
    assert c.events[1].reason.startswith("3.") and "B_0" in c.events[1].reason
    assert len(df) == len(plain) and df.x_m.iloc[-1] > 1100.0        # steered to the end
    # the driver kept its lane as where no lane is added: no swerve at the jog
    assert_allclose(df.steering_wheel_deg, plain.steering_wheel_deg, atol=0.1)
    assert_allclose(df.lateral_offset_m, plain.lateral_offset_m, atol=0.02)
    # the log's frame runs on through the jog (the lane markings do): no jump, on A_0's line
    assert np.hypot(np.diff(df.x_m), np.diff(df.y_m)).max() < 0.5
    assert_allclose(df.y_m, plain.y_m, atol=0.02)
    # SUMO has the body on B_0, 3.2 m to the right, as far from its centre as the log says
    after = [(y, lat) for x, y, ln, lat in sumo if ln == "B_0" and x > 650.0]
    assert len(after) >= 15       # (SUMO steps of 1 s)
    assert_allclose([y for y, _ in after], -8.0, atol=0.3)
    assert max(abs(lat) for _, lat in after) < 0.3


def _urban(tmp):
    import sumo
    home = sumo.SUMO_HOME
    subprocess.run([os.path.join(home, "bin", "netgenerate"), "--rand", "--rand.iterations", "60", "-L", "2",
                    "--default.speed", "16", "--tls.guess", "true", "--seed", "3", "-o", "u.net.xml"],
                   cwd=tmp, check=True, capture_output=True)
    import sys
    subprocess.run([sys.executable, os.path.join(home, "tools", "randomTrips.py"), "-n", "u.net.xml", "-o",
                    "u.trips.xml", "-e", "600", "-p", "1.5", "--seed", "4", "--validate", "--fringe-factor", "5"],
                   cwd=tmp, check=True, capture_output=True)
    (tmp / "u.sumocfg").write_text(
        '<configuration><input><net-file value="u.net.xml"/><route-files value="u.trips.xml"/></input>'
        '<processing><lateral-resolution value="0.25"/></processing></configuration>')
    return tmp / "u.sumocfg"


def _urban_run(tmp, duration_s, share=0.5, seed=1):
    from nlk.plugin.sumo import NLKController
    cfg = tmp / "u.sumocfg"
    if not cfg.exists():
        _urban(tmp)
    err = tmp / f"err{share}.log"
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log", "--collision.action", "warn", "--step-length", "0.1",
                   "--error-log", str(err)])
    lid = None
    try:
        c = NLKController(libsumo, ego_share=share, profiles=("balanced", "cautious", "aggressive"),
                          use_params=False, seed=seed)
        lid = libsumo.addStepListener(c)
        worst = 0.0
        while libsumo.simulation.getTime() < duration_s and libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()
            for v in c.egos:
                worst = max(worst, abs(libsumo.vehicle.getLateralLanePosition(v)))
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    text = err.read_text()
    return c, worst, text.count("emergency braking"), text.count("collision")


def _allowed():
    """The hand-backs designed for urban driving (tight turns, ...)."""
    from nlk.plugin.sumo import HandbackReason as R
    return {R.JUNCTION_TURN, R.LANE_JOG, R.STOPPED_OVER_LINE, R.NO_ROOM, R.LEFT_LANE, R.TELEPORTED,
            R.LANE_NOT_IN_SEQUENCE}


def _check_urban(tmp, duration_s, seeds=(1,)):
    base = _urban_run(tmp, duration_s, share=0.0)
    for seed in seeds:
        c, worst, emergency, collisions = _urban_run(tmp, duration_s, seed=seed)
        print(f"\nurban, {duration_s:g} s, controller seed {seed}: emergency brakings {emergency}, collisions "
              f"{collisions} (SUMO alone {base[2]}, {base[3]})")
        # what SUMO's own vehicles and junction model make of the egos: no more collisions and
        # emergency brakings than SUMO alone has (+1 for chance)
        assert collisions <= base[3] and emergency <= base[2] + 1, (seed, emergency, collisions, base[2:])
        _check_events(c, worst)


def _check_events(c, worst):
    kinds = {e.kind for e in c.events}
    assert {"attach", "handback", "retake", "arrived"} <= kinds
    bad = [e for e in c.events if e.kind == "handback" and e.cause not in _allowed()]
    assert not bad, bad[:5]                 # (a model fault or a non-finite offset among them)
    assert worst <= 3.2 + 1e-6      # never written beyond max(lane width 3.2 m, 3 m)


def test_random_urban_network_short(tmp_path):
    """netgenerate's random urban network with traffic lights, random trips, half the vehicles
    NLK-steered, 150 s at 0.1 s steps: no crash, only the designed hand-backs (red lights, tight
    turns), no ego written off its lane, and no more collisions or emergency brakings than the
    same demand without NLK (before the egos' bodies were kept inside junction lanes with foes,
    25 emergency brakings against 1 in 10 minutes)."""
    _check_urban(tmp_path, 150.0)


@pytest.mark.long
def test_random_urban_network_ten_minutes(tmp_path):
    """The same over 10 minutes, for each of the controller seeds 1-5 (one seed alone has
    misled before: a collision in 1 of 8 such runs so far, see docs/reliability.md)."""
    _check_urban(tmp_path, 700.0, seeds=(1, 2, 3, 4, 5))
