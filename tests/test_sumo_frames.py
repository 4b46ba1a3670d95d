import numpy as np

from nlk.plugin.sumo.frames import front_to_cg_m, model_to_sumo, sumo_to_model


def test_known_values():
    # heading east (SUMO 90 deg): the centre of gravity is 2 m behind (west of) the front bumper
    x, y, yaw = sumo_to_model(10.0, 5.0, 90.0, 2.0)
    assert np.allclose([x, y, yaw], [8.0, 5.0, 0.0])
    x, y, yaw = sumo_to_model(0.0, 0.0, 0.0, 1.0)        # north
    assert np.allclose([x, y, yaw], [0.0, -1.0, np.pi / 2])
    x, y, yaw = sumo_to_model(0.0, 0.0, 270.0, 1.0)      # west
    assert np.allclose([x, y], [1.0, 0.0]) and np.isclose(abs(yaw), np.pi)


def test_round_trip_arrays():
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-1e4, 1e4, 100), rng.uniform(-1e4, 1e4, 100)
    yaw = rng.uniform(-np.pi, np.pi, 100)
    f = front_to_cg_m(5.0, 1.185, 1.106)
    assert np.isclose(f, 2.5395)
    xf, yf, ang = model_to_sumo(x, y, yaw, f)
    assert np.all((ang >= 0) & (ang < 360))
    x2, y2, yaw2 = sumo_to_model(xf, yf, ang, f)
    assert np.allclose(x2, x, atol=1e-9) and np.allclose(y2, y, atol=1e-9)
    assert np.allclose(np.angle(np.exp(1j * (yaw2 - yaw))), 0.0, atol=1e-12)
