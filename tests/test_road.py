"""Reference lines: arc length, curvature, projection, errors."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.errors import RoadError
from nlk.plugin.road import ReferenceLine, RoadLines, arc_polyline, sections_polyline


@pytest.mark.parametrize("R,step", [(620.0, 2.0), (890.0, 2.0), (650.0, 0.5), (50.0, 1.0)])
@pytest.mark.parametrize("left", [True, False])
def test_circular_arc_curvature(R, step, left):
    pts = arc_polyline(R, 600.0, step_m=step, left=left, start=(100.0, -50.0), heading_rad=0.7)
    road = ReferenceLine(pts)
    g = road.grid
    inner = (g["s"] > 5.0) & (g["s"] < road.length_m - 5.0)
    expected = (1.0 if left else -1.0) / R
    assert_allclose(g["k"][inner], expected, rtol=0.005)
    assert_allclose(road.length_m, 600.0, rtol=1e-4)


def test_straight_then_arc_heading_continuous():
    pts = sections_polyline([("straight", 200, 0), ("curve", 300, 400.0), ("straight", 200, 0)], step_m=1.0)
    road = ReferenceLine(pts)
    h = road.grid["h"]
    assert np.max(np.abs(np.diff(h))) < 0.01
    assert_allclose(h[-1] - h[0], 300 / 400.0, rtol=1e-3)


def test_projection_round_trip_below_one_mm():
    rng = np.random.default_rng(3)
    pts = sections_polyline([("straight", 300, 0), ("curve", 500, -620.0), ("straight", 100, 0),
                             ("curve", 400, 700.0)], step_m=2.0)
    road = ReferenceLine(pts, 4.0)
    s = rng.uniform(0, road.length_m, 2000)
    d = rng.uniform(-3.0, 3.0, 2000)
    x, y = road.point_at(s, d)
    s2, d2 = road.project(x, y)
    assert np.max(np.abs(s2 - s)) < 1e-3
    assert np.max(np.abs(d2 - d)) < 1e-3
    # hinted projection (tracked vehicles) gives the same
    s3, d3 = road.project(x, y, s_hint=s + rng.uniform(-3, 3, s.size), hint_is_close=True)
    assert np.max(np.abs(s3 - s)) < 1e-3 and np.max(np.abs(d3 - d)) < 1e-3


def test_offset_sign_is_left_positive():
    road = ReferenceLine([[0, 0], [100, 0]])
    s, d = road.project(np.array([50.0]), np.array([1.5]))
    assert_allclose([s[0], d[0]], [50.0, 1.5])


def test_beyond_ends_extends_straight():
    road = ReferenceLine([[0, 0], [100, 0]])
    x, y = road.point_at(np.array([-10.0, 120.0]), 0.0)
    assert_allclose(x, [-10.0, 120.0])
    assert_allclose(y, [0.0, 0.0], atol=1e-12)


def test_many_lines_in_one_set():
    lines = RoadLines()
    a = lines.add([[0, 0], [100, 0]])
    b = lines.add(arc_polyline(300.0, 200.0))
    s, d = lines.project(np.array([a, b]), np.array([50.0, 0.0]), np.array([1.0, 0.0]),
                         s_hint=np.array([40.0, 5.0]))
    assert_allclose(s, [50.0, 0.0], atol=1e-6)
    assert_allclose(lines.curvature_at(np.array([a, b]), np.array([50.0, 100.0])), [0.0, 1 / 300.0], rtol=1e-3)


@pytest.mark.parametrize("points,msg", [
    ([[0, 0]], "at least two distinct points"),
    ([[0, 0], [0, 0]], "at least two distinct points"),
    ([[0, 0], [np.nan, 1]], "non-finite"),
    ([0, 1, 2], "an \\(N, 2\\) array"),
])
def test_bad_polylines_are_refused(points, msg):
    with pytest.raises(RoadError, match=msg):
        ReferenceLine(points, name="my lane")


def test_bad_width_is_refused():
    with pytest.raises(RoadError, match="lane width must be positive"):
        ReferenceLine([[0, 0], [10, 0]], lane_width_m=-1.0)


def test_edge_samples_match_the_edge_formula():
    """The precomputed lane edges (one gather) equal centre -+ half the width along the normal."""
    from nlk.plugin.road import RoadLines, arc_polyline
    lines = RoadLines(1.0)
    a = lines.add(arc_polyline(300.0, 400.0, 2.0), 3.5)
    b = lines.add(np.column_stack([np.linspace(0, 500, 51), np.linspace(0, 100, 51)]), np.linspace(3.0, 4.0, 51))
    rng = np.random.default_rng(4)
    line = np.array([a, b, a, b])
    s = rng.uniform(0, 390, (4, 7))
    g = lines.grid_index(line[:, None], s)
    for side in (-1.0, 0.0, 1.0):
        ex, ey = lines.edge_samples(g, np.full(4, side))
        h, w = lines.H[g], lines.W[g]
        np.testing.assert_allclose(ex, lines.X[g] - side * 0.5 * w * np.sin(h), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ey, lines.Y[g] + side * 0.5 * w * np.cos(h), rtol=0, atol=1e-12)
    # mixed sides per row
    ex, ey = lines.edge_samples(g, np.array([1.0, -1.0, 0.0, 1.0]))
    np.testing.assert_allclose(ex[1], lines.X[g[1]] + 0.5 * lines.W[g[1]] * np.sin(lines.H[g[1]]), atol=1e-12)


def test_lines_added_one_at_a_time_match_lines_built_at_once():
    """The incremental build (buffers growing by doubling, built lines untouched) answers
    every lookup exactly as one build of all lines."""
    rng = np.random.default_rng(3)
    polys = []
    for i in range(9):
        R = rng.uniform(60.0, 900.0)
        polys.append((arc_polyline(R, rng.uniform(30.0, 700.0), step_m=rng.uniform(0.5, 3.0),
                                   left=bool(i % 2), start=tuple(rng.uniform(-500, 500, 2)),
                                   heading_rad=rng.uniform(-3, 3)), rng.uniform(2.5, 4.5)))
    one = RoadLines()
    for pts, w in polys:
        one.add(pts, w)
        assert one._cap >= one._used == one.count.sum()
    bulk = RoadLines()
    for pts, w in polys:
        bulk.add(pts, w, build=False)
    bulk.build()
    assert one._cap > bulk._cap == bulk._used            # growth left room; bulk is exact
    line = rng.integers(0, len(polys), 400)
    s = rng.uniform(-20.0, 1.05, 400) * one.length[line]
    for a, b in zip(one.frame(line, s), bulk.frame(line, s)):
        assert_allclose(a, b, rtol=0, atol=0)
    x, y = one.point_at(line, s, rng.uniform(-2, 2, 400))
    for a, b in zip(one.project(line, x, y), bulk.project(line, x, y)):
        assert_allclose(a, b, rtol=0, atol=1e-12)
    ahead = s[:, None] + np.arange(3.0)
    side = rng.integers(-1, 2, 400).astype(float)
    got = one.edge_samples(one.grid_index(line[:, None], ahead), side)
    want = bulk.edge_samples(bulk.grid_index(line[:, None], ahead), side)
    for a, b in zip(got, want):
        assert_allclose(a, b, rtol=0, atol=0)
    for i in range(len(polys)):
        for k in ("s", "x", "h", "k", "w"):
            assert_allclose(one.grid(i)[k], bulk.grid(i)[k], rtol=0, atol=0)
