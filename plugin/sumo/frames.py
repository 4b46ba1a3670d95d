"""The one conversion between SUMO's vehicle pose and the model's pose.

SUMO reports the centre of the front bumper as a vehicle's position and its angle in
navigational degrees (0 = north, clockwise). The NLK model (and nlk-log/1) uses the centre
of gravity and mathematical radians (0 = +x, counter-clockwise). :func:`sumo_to_model` and
:func:`model_to_sumo` are the only place where the two meet; both work on arrays.
"""

from __future__ import annotations

import numpy as np


def front_to_cg_m(length_m, cg_to_front_m, cg_to_rear_m):
    """Distance from the front bumper to the centre of gravity (m).

    The axles are centred in the body: front overhang = (length - wheelbase) / 2, so the
    distance is ``overhang + lf = (length + lf - lr) / 2``.
    """
    return 0.5 * (np.asarray(length_m, float) + np.asarray(cg_to_front_m, float) - np.asarray(cg_to_rear_m, float))


def sumo_to_model(x_front, y_front, angle_deg, front_to_cg):
    """SUMO (front bumper, navigational degrees) -> model (centre of gravity, yaw rad)."""
    yaw = np.deg2rad(90.0 - np.asarray(angle_deg, float))
    yaw = (yaw + np.pi) % (2.0 * np.pi) - np.pi
    f = np.asarray(front_to_cg, float)
    return np.asarray(x_front, float) - f * np.cos(yaw), np.asarray(y_front, float) - f * np.sin(yaw), yaw


def model_to_sumo(x_cg, y_cg, yaw_rad, front_to_cg):
    """Model (centre of gravity, yaw rad) -> SUMO (front bumper, navigational degrees in [0, 360))."""
    yaw = np.asarray(yaw_rad, float)
    f = np.asarray(front_to_cg, float)
    ang = (90.0 - np.rad2deg(yaw)) % 360.0
    return np.asarray(x_cg, float) + f * np.cos(yaw), np.asarray(y_cg, float) + f * np.sin(yaw), ang
