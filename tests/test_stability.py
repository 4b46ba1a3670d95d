"""Linearised closed loop: two implementations agree; unstable profiles are refused."""

import json

import control
import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.driver import DriverParams
from nlk.plugin.errors import ProfileError
from nlk.plugin.profiles import builtin_profiles, load_profile
from nlk.plugin.stability import closed_loop, closed_loop_poles, pade_ss
from nlk.plugin.vehicle import VehicleParams


@pytest.mark.parametrize("v", [10.0, 25.0, 45.0])
def test_numpy_loop_matches_python_control_interconnect(v):
    for p in builtin_profiles():
        fast = np.sort_complex(closed_loop_poles(p.driver, p.vehicle(), v))
        ref = np.sort_complex(np.asarray(closed_loop(p.driver, p.vehicle(), v).poles()))
        assert_allclose(fast, ref, atol=1e-9)


@pytest.mark.parametrize("delay", [0.05, 0.175, 0.6])
def test_pade_matches_python_control(delay):
    A, B, C, D = pade_ss(delay, 3)
    ours = control.ss(A, B, C, D)
    num, den = control.pade(delay, 3)
    ref = control.tf(num, den)
    for w in (0.1, 1.0, 10.0):
        assert_allclose(ours(1j * w), ref(1j * w), rtol=1e-10)


def test_builtins_stable_10_to_45():
    for p in builtin_profiles():
        for v in np.arange(10.0, 45.01, 2.5):
            assert np.max(closed_loop_poles(p.driver, p.vehicle(), v).real) < 0


def test_unstable_profile_refused_on_load_with_speed(tmp_path):
    path = tmp_path / "wild.json"
    path.write_text(json.dumps({"driver": {"near_gain_p": 0.6, "near_gain_i": 1.0, "far_gain_p": 0.05}}))
    with pytest.raises(ProfileError, match=r"wild\.json: the driver-vehicle loop is unstable at \d+\.\d m/s"):
        load_profile(path)


def test_no_lag_case():
    poles = closed_loop_poles(DriverParams(neuromuscular_lag_s=0.0), VehicleParams(), 30.0)
    assert np.all(np.isfinite(poles))


def test_slowest_decay_is_the_worst_pole_over_all_speeds_and_never_raises():
    from nlk.plugin.stability import CHECK_SPEEDS_MPS, check_stability, slowest_decay_per_s

    p = load_profile("cautious")
    decay = slowest_decay_per_s(p.driver, p.vehicle())
    assert decay == pytest.approx(-check_stability(p.driver, p.vehicle()), abs=1e-12)
    by_speed = [np.max(closed_loop_poles(p.driver, p.vehicle(), v).real) for v in CHECK_SPEEDS_MPS]
    assert decay == pytest.approx(-max(by_speed), abs=1e-12)
    assert 0.2 < decay < 0.3
    # a loop that diverges at high speed only: negative, and not an error
    bad = DriverParams(near_gain_p=0.5, near_gain_i=0.5, far_gain_p=0.05)
    assert slowest_decay_per_s(bad) < 0
    assert slowest_decay_per_s(bad, speeds_mps=(10.0,)) == pytest.approx(
        -np.max(closed_loop_poles(bad, VehicleParams(), 10.0).real), abs=1e-12)
