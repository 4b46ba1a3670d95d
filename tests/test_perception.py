"""Near and far angles: exact vs linear, tangent distance (eq. 32)."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.perception import perceive, tangent_distance
from nlk.plugin.road import ReferenceLine, arc_polyline


def _perceive(road, s, d, dpsi, v=30.0, Dn=7.5, Tp=2.0):
    s = np.atleast_1d(np.asarray(s, float))
    d = np.broadcast_to(np.asarray(d, float), s.shape)
    x, y = road.point_at(s, d)
    yaw = road.heading_at(s) + dpsi
    n = s.size
    return perceive(road.lines, np.full(n, road.id), x, y, yaw, np.full(n, v), Dn, Tp)


@pytest.mark.parametrize("R", [620.0, 750.0, 890.0, 300.0])
@pytest.mark.parametrize("d", [-1.0, 0.0, 0.8])
@pytest.mark.parametrize("left", [True, False])
def test_tangent_distance_matches_eq_32(R, d, left):
    road = ReferenceLine(arc_polyline(R, 2000.0, step_m=2.0, left=left), 4.0)
    a = _perceive(road, 500.0, d, 0.0)
    sign = 1.0 if left else -1.0
    R_vehicle = R - sign * d
    R0 = R - 2.0
    assert a.tangent_weight[0] == pytest.approx(1.0)
    assert_allclose(a.far_distance_m, tangent_distance(R_vehicle, R0), rtol=0.01)
    # the far point lies on the inner edge
    s_t, d_t = road.project(a.far_x_m, a.far_y_m)
    assert_allclose(d_t, sign * 2.0, atol=0.01)


def test_vanishing_point_on_a_straight():
    road = ReferenceLine([[0, 0], [2000, 0]])
    a = _perceive(road, 100.0, 0.5, 0.0, v=30.0, Tp=2.0)
    assert a.tangent_weight[0] == 0.0
    assert_allclose(a.far_distance_m, np.hypot(60.0, 0.5), rtol=1e-6)
    assert_allclose(a.far_rad, np.arctan2(-0.5, 60.0), rtol=1e-6)


def test_linear_and_exact_agree_below_two_degrees_on_straight():
    road = ReferenceLine([[0, 0], [3000, 0]])
    rng = np.random.default_rng(1)
    d = rng.uniform(-0.2, 0.2, 500)
    dpsi = rng.uniform(-0.02, 0.02, 500)
    a = _perceive(road, np.full(500, 1000.0), d, dpsi)
    for exact, lin in ((a.near_rad, a.near_lin_rad), (a.far_rad, a.far_lin_rad)):
        sel = (np.abs(exact) < np.deg2rad(2.0)) & (np.abs(exact) > np.deg2rad(0.2))
        assert sel.sum() > 100
        assert np.all(np.abs(lin[sel] - exact[sel]) <= 0.02 * np.abs(exact[sel]))


@pytest.mark.parametrize("R", [650.0, 890.0])
def test_linear_and_exact_agree_below_two_degrees_in_curve(R):
    road = ReferenceLine(arc_polyline(R, 3000.0, step_m=2.0), 4.0)
    rng = np.random.default_rng(2)
    d = rng.uniform(-0.3, 0.3, 300)
    dpsi = rng.uniform(-0.004, 0.004, 300)
    a = _perceive(road, np.full(300, 800.0), d, dpsi)
    sel = (np.abs(a.near_rad) < np.deg2rad(2.0)) & (np.abs(a.near_rad) > np.deg2rad(0.3))
    assert sel.sum() > 50
    assert np.all(np.abs(a.near_lin_rad[sel] - a.near_rad[sel]) <= 0.02 * np.abs(a.near_rad[sel]))
    # far angle at the tangent point: eq. 29 (Dfar / R) vs exact (arcsin form), up to 5 deg
    assert_allclose(a.far_lin_rad, a.far_rad, rtol=0.02)


def test_angles_signs_point_to_the_road():
    road = ReferenceLine([[0, 0], [3000, 0]])
    a = _perceive(road, 500.0, 1.0, 0.0)  # car left of centre: points lie to the right
    assert a.near_rad[0] < 0 and a.far_rad[0] < 0
    road = ReferenceLine(arc_polyline(650.0, 2000.0), 4.0)
    a = _perceive(road, 500.0, 0.0, 0.0)  # left curve: far point to the left
    assert a.far_rad[0] > 0 and a.side[0] == 1


def test_far_angle_continuous_into_and_out_of_a_curve():
    from nlk.plugin.road import sections_polyline

    road = ReferenceLine(sections_polyline([("straight", 500, 0), ("curve", 600, 650.0), ("straight", 600, 0)]), 4.0)
    s = np.arange(200.0, 1500.0, 0.33)
    a = _perceive(road, s, 0.0, 0.0, v=33.0)
    # no jumps: the far angle changes by less than 1 mrad per 0.33 m of travel
    assert np.max(np.abs(np.diff(a.far_rad))) < 0.001
    assert np.max(np.abs(np.diff(a.near_rad))) < 0.002
