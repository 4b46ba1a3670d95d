"""Slowing for curves (nlk.plugin.sumo.curve_speed): the rule on its own, and an ego on a
netconvert network with a 45 m bend that SUMO would drive at the lane's 22 m/s."""

import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin.sumo import curve_speed as C

libsumo = pytest.importorskip("libsumo")

from sumo_nets import plain_network  # noqa: E402


def test_a_curve_ahead_is_braked_for_in_time():
    d = C.ahead_m(np.array([20.0, 20.0, 20.0, 5.0]))
    assert d.shape[0] == 4 and d[0, -1] == pytest.approx(80.0) and d[3, -1] == pytest.approx(C.MIN_AHEAD_M)
    k = np.zeros_like(d)
    k[0, d[0] >= 70.0] = 1.0 / 50.0          # a 50 m bend 70 m ahead: 14.1 m/s there, braking from 20 takes 40 m
    k[1, d[1] >= 30.0] = 1.0 / 50.0          # the same bend 30 m ahead: too late to wait
    k[2] = 1.0 / 2000.0                      # a gentle curve: 0.2 m/s^2 at 20 m/s
    k[3] = 1.0 / 50.0                        # in the bend at 5 m/s
    rows, target, over = C.curve_slowdown(k, d, np.array([20.0, 20.0, 20.0, 5.0]), 4.0, 2.5)
    assert rows.tolist() == [1]
    assert_allclose(target, [np.sqrt(4.0 * 50.0)], rtol=1e-12)
    assert_allclose(over, [(20.0 - np.sqrt(200.0)) / 2.5], rtol=1e-12)
    # the ego 70 m away is slowed as soon as braking at 2.5 m/s^2 would no longer do
    rows, _, _ = C.curve_slowdown(k[:1], d[:1], np.array([24.0]), 4.0, 2.5)
    assert rows.tolist() == [0]


def _bend(tmp, curve_accel_mps2):
    """One balanced ego over a 90 deg bend of 45 m radius between straights (lane limit 22 m/s);
    its speeds on the bend's edge and its log."""
    from nlk.plugin.sumo import LogRecorder, NLKController

    a = np.linspace(0.0, np.pi / 2, 40)
    arc = np.c_[300.0 + 45.0 * np.sin(a), 45.0 * (1.0 - np.cos(a))]
    shape = " ".join(f"{x:.2f},{y:.2f}" for x, y in arc)
    cfg = plain_network(
        tmp, "bend",
        f'<node id="A" x="0" y="0"/><node id="B" x="300" y="0"/><node id="C" x="{arc[-1, 0]:.2f}" '
        f'y="{arc[-1, 1]:.2f}"/><node id="D" x="{arc[-1, 0]:.2f}" y="{arc[-1, 1] + 300:.2f}"/>',
        '<edge id="ab" from="A" to="B" numLanes="2" speed="22"/>'
        f'<edge id="bc" from="B" to="C" numLanes="2" speed="22" shape="{shape}"/>'
        '<edge id="cd" from="C" to="D" numLanes="2" speed="22"/>',
        '<vType id="car" lcStrategic="0" lcSpeedGain="0" lcKeepRight="0"/><route id="r" edges="ab bc cd"/>'
        '<vehicle id="ego" type="car" route="r" depart="0" departSpeed="max" departLane="0"/>', step_length_s=0.1)
    libsumo.start(["sumo", "-c", str(cfg), "--no-step-log"])
    lid = None
    try:
        rec = LogRecorder(tmp / "logs", keep=True)
        c = NLKController(libsumo, egos={"ego": "balanced"}, seed=1, recorder=rec, curve_accel_mps2=curve_accel_mps2)
        lid = libsumo.addStepListener(c)
        speeds = []
        while libsumo.simulation.getMinExpectedNumber() > 0:
            libsumo.simulationStep()
            if "ego" in libsumo.vehicle.getIDList() and libsumo.vehicle.getRoadID("ego") == "bc":
                speeds.append(libsumo.vehicle.getSpeed("ego"))
        c.close()
    finally:
        if lid is not None:
            libsumo.removeStepListener(lid)
        libsumo.close()
    return np.array(speeds), rec.frames()["ego"], c


def test_an_ego_slows_for_a_bend_sumo_would_take_at_the_limit(tmp_path):
    (tmp_path / "on").mkdir()
    (tmp_path / "off").mkdir()
    speeds, log, c = _bend(tmp_path / "on", C.CURVE_ACCEL_MPS2)
    fast, log_fast, _ = _bend(tmp_path / "off", 0.0)
    assert c.counters["curve_slowdowns"] > 0
    # SUMO alone keeps the limit through the bend: 10.8 m/s^2
    assert fast.min() > 21.5
    # slowed toward sqrt(4 * 45) = 13.4 m/s: in the bend's middle within 1 m/s of it
    mid = speeds[len(speeds) // 3: 2 * len(speeds) // 3]
    assert mid.max() < 14.5 and mid.min() > 12.0, mid
    # and it keeps nearer its lane centre than at 22 m/s
    assert np.abs(log.lateral_offset_m).max() < np.abs(log_fast.lateral_offset_m).max() - 0.2
    assert not any(e.kind == "handback" for e in c.events), c.events
