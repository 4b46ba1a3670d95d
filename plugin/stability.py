"""Linearised closed loop of driver and vehicle, for stability checks with python-control.

On a straight road the loop is: the road-frame vehicle (eq. 23, states beta, r, dpsi, d)
-> linearised near and far angles (vanishing point at ``far_preview_s * v``) -> reaction
delay (Pade approximation) -> the two PI controllers (one shared integral) ->
neuromuscular lag -> front wheel angle. Perception sampling adds on average half a
sampling period of delay, included in the delay. Its poles tell which gains can drive at
which speed before any simulation runs.
"""

from __future__ import annotations

import functools

import numpy as np

from .driver import DriverParams
from .errors import ProfileError
from .vehicle import VehicleParams, road_frame_matrices, road_frame_ss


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


def closed_loop_poles(driver: DriverParams, vehicle: VehicleParams, speed_mps: float,
                      pade_order: int = 3) -> np.ndarray:
    """Poles of the linearised closed loop at a speed (1/s, complex).

    Builds the closed-loop state matrix directly (plant, Pade delay, shared PI integral,
    neuromuscular lag) with numpy; :func:`closed_loop` builds the same loop with
    python-control's interconnect, and a test checks that both give the same poles.
    """
    v = float(speed_mps)
    Ap, B4, C4, _ = road_frame_matrices(vehicle, v, driver.near_distance_m, driver.far_preview_s * v)
    Bp, Cp = B4[:, 0], C4[:2]
    delay = driver.reaction_delay_s + 0.5 / driver.perception_hz
    if delay > 0:
        Ad1, Bd1, Cd1, Dd1 = pade_ss(delay, pade_order)
    else:
        Ad1, Bd1, Cd1, Dd1 = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1))
    k = Ad1.shape[0]
    Ad = np.kron(np.eye(2), Ad1)
    Bd = np.kron(np.eye(2), Bd1)
    Cd = np.kron(np.eye(2), Cd1)
    Dd = np.kron(np.eye(2), Dd1)
    Kp = np.array([driver.near_gain_p, driver.far_gain_p])
    Ki = np.array([driver.near_gain_i, driver.far_gain_i])
    TN = driver.neuromuscular_lag_s
    n = 4 + 2 * k + 2
    A = np.zeros((n, n))
    ip, idl, ii, il = slice(0, 4), slice(4, 4 + 2 * k), 4 + 2 * k, 5 + 2 * k
    # u_d = Cd x_d + Dd Cp x_p (delayed angles)
    A[ip, ip] = Ap
    A[ip, il] = Bp
    A[idl, ip] = Bd @ Cp
    A[idl, idl] = Ad
    A[ii, idl] = Ki @ Cd
    A[ii, ip] = Ki @ Dd @ Cp
    if TN > 0:
        A[il, idl] = (Kp @ Cd) / TN
        A[il, ip] = (Kp @ Dd @ Cp) / TN
        A[il, ii] = 1.0 / TN
        A[il, il] = -1.0 / TN
        return np.linalg.eigvals(A)
    # no lag: delta = Kp u_d + I algebraically; substitute into the plant
    A2 = np.delete(np.delete(A, il, 0), il, 1)
    A2[ip, idl] += np.outer(Bp, Kp @ Cd)
    A2[ip, ip] += np.outer(Bp, Kp @ Dd @ Cp)
    A2[ip, ii] += Bp
    return np.linalg.eigvals(A2)


def pade_ss(delay_s: float, order: int = 3):
    """State-space (A, B, C, D) of the Pade approximation of a delay (same as
    ``control.pade`` followed by a state-space realisation; tested against it)."""
    from math import factorial

    n = int(order)
    c = [factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
         for k in range(n + 1)]
    num = np.array([(-1) ** k * c[k] * delay_s ** k for k in range(n + 1)])[::-1]
    den = np.array([c[k] * delay_s ** k for k in range(n + 1)])[::-1]
    num, den = num / den[0], den / den[0]
    # controllable canonical form of num/den (equal degrees: D = num[0])
    D = np.array([[num[0]]])
    rem = num[1:] - num[0] * den[1:]
    A = np.zeros((n, n))
    A[0, :] = -den[1:]
    A[1:, :-1] = np.eye(n - 1)
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = rem.reshape(1, n)
    return A, B, C, D


#: Speeds at which a profile's loop must be stable (m/s), as the issue asks: 10 to 45.
CHECK_SPEEDS_MPS = tuple(np.arange(10.0, 45.01, 2.5))


def check_stability(driver: DriverParams, vehicle: VehicleParams | None = None,
                    speeds_mps=CHECK_SPEEDS_MPS, where: str = "profile") -> float:
    """Refuse a driver that cannot hold the lane: returns the worst real part of the poles.

    Raises
    ------
    ProfileError
        Naming the lowest speed (m/s) at which the closed loop is unstable.
    """
    vehicle = VehicleParams() if vehicle is None else vehicle
    worst, speed = _worst_pole(driver, vehicle, tuple(float(v) for v in speeds_mps))
    if speed is not None:
        raise ProfileError(
            f"{where}: the driver-vehicle loop is unstable at {speed:.1f} m/s (pole real part {worst:+.3f} 1/s); "
            "lower the gains or the delay")
    return worst


def slowest_decay_per_s(driver: DriverParams, vehicle: VehicleParams | None = None,
                        speeds_mps=CHECK_SPEEDS_MPS) -> float:
    """Decay rate (1/s) of the loop's slowest mode, the worst over all ``speeds_mps``:
    minus the largest real part of its poles.

    Positive for a loop that holds the lane at every speed (``1 / value`` is then the time
    constant, s, of its slowest mode), negative if it diverges somewhere. Unlike
    :func:`check_stability` it never raises and it looks at every speed, so it varies
    continuously with the parameters (a fit can keep it above a margin).
    """
    vehicle = VehicleParams() if vehicle is None else vehicle
    return -_largest_real(driver, vehicle, tuple(float(v) for v in speeds_mps))


@functools.lru_cache(maxsize=4096)
def _largest_real_at(driver: DriverParams, vehicle: VehicleParams, speed_mps: float) -> float:
    """The largest real part of the loop's poles at one speed (1/s)."""
    return float(np.max(closed_loop_poles(driver, vehicle, speed_mps).real))


def _largest_real(driver: DriverParams, vehicle: VehicleParams, speeds: tuple) -> float:
    return max(_largest_real_at(driver, vehicle, v) for v in speeds)


@functools.lru_cache(maxsize=256)
def _worst_pole(driver: DriverParams, vehicle: VehicleParams, speeds: tuple):
    worst = -np.inf
    for v in speeds:
        re = _largest_real_at(driver, vehicle, v)
        if re >= 0.0:
            return re, v
        worst = max(worst, re)
    return worst, None
