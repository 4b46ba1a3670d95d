"""Linearised closed loop of driver and vehicle, for stability checks with python-control.

On a straight road the loop is: the road-frame vehicle (eq. 23, states beta, r, dpsi, d)
-> linearised near and far angles (vanishing point at ``far_preview_s * v``) -> reaction
delay (Pade approximation) -> the two PI controllers (one shared integral) ->
neuromuscular lag -> front wheel angle. Perception sampling adds on average half a
sampling period of delay, included in the delay. Its poles tell which gains can drive at
which speed before any simulation runs.
"""

from __future__ import annotations

import numpy as np

from .driver import DriverParams
from .errors import ProfileError
from .vehicle import VehicleParams, road_frame_ss


def closed_loop(driver: DriverParams, vehicle: VehicleParams, speed_mps: float, pade_order: int = 3):
    """The linearised closed loop as a python-control StateSpace (input: kappa)."""
    import control

    v = float(speed_mps)
    plant = road_frame_ss(vehicle, v, driver.near_distance_m, driver.far_preview_s * v)
    # plant inputs [delta_f, kappa]; outputs [theta_n, theta_f, d, dpsi]
    s = control.tf("s")
    pi = control.ss(np.array([[0.0]]), np.array([[driver.near_gain_i, driver.far_gain_i]]),
                    np.array([[1.0]]), np.array([[driver.near_gain_p, driver.far_gain_p]]))
    delay = driver.reaction_delay_s + 0.5 / driver.perception_hz
    num, den = control.pade(delay, pade_order) if delay > 0 else ([1.0], [1.0])
    dl = control.ss(control.tf(num, den))
    lag = control.ss(1 / (driver.neuromuscular_lag_s * s + 1)) if driver.neuromuscular_lag_s > 0 else control.ss(1)
    # delay both angles: build a 2-channel delay
    dl2 = control.append(dl, dl)
    drv = control.series(dl2, pi, lag)  # 2 inputs (angles) -> 1 output (delta)
    plant_sel = plant  # inputs delta_f, kappa
    # closed loop: delta = drv(theta_n, theta_f)
    sys = control.interconnect(
        [control.ss(plant_sel.A, plant_sel.B, plant_sel.C, plant_sel.D, name="veh",
                    inputs=["delta", "kappa"], outputs=["tn", "tf", "d", "dpsi"]),
         control.ss(drv.A, drv.B, drv.C, drv.D, name="drv", inputs=["tn", "tf"], outputs=["delta"])],
        inplist=["kappa"], outlist=["d", "dpsi", "delta"])
    return sys


def closed_loop_poles(driver: DriverParams, vehicle: VehicleParams, speed_mps: float) -> np.ndarray:
    """Poles of the linearised closed loop at a speed (1/s, complex)."""
    return np.asarray(closed_loop(driver, vehicle, speed_mps).poles())


def check_stability(driver: DriverParams, vehicle: VehicleParams | None = None,
                    speeds_mps=np.arange(10.0, 45.1, 2.5), where: str = "profile") -> float:
    """Refuse a driver that cannot hold the lane: returns the worst real part of the poles.

    Raises
    ------
    ProfileError
        Naming the lowest speed (m/s) at which the closed loop is unstable.
    """
    vehicle = VehicleParams() if vehicle is None else vehicle
    worst = -np.inf
    for v in speeds_mps:
        re = float(np.max(closed_loop_poles(driver, vehicle, v).real))
        worst = max(worst, re)
        if re >= 0.0:
            raise ProfileError(
                f"{where}: the driver-vehicle loop is unstable at {v:.1f} m/s (pole real part {re:+.3f} 1/s); "
                "lower the gains or the delay")
    return worst
