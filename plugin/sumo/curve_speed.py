"""Slowing for curves: an ego does not enter a curve faster than a person would.

SUMO sets the egos' speeds (the adapter owns only the lateral motion) and has no notion of
curvature: it drives a 30 m radius ramp loop or the bend behind an imported junction at the
lane's speed limit, 20 m/s and more, where the lateral acceleration would be 13 m/s^2. A
person brakes before such a place; the driver model, kept at SUMO's speed, cannot follow the
line there and swerves out of its lane. So at each ego's glance the curvature of its line
ahead (over :data:`HORIZON_S` at its speed) is read, and where keeping the speed would need
more lateral acceleration than :data:`CURVE_ACCEL_MPS2`, SUMO is asked to slow the ego
(``vehicle.slowDown``) to the speed of that place, braking at :data:`BRAKE_MPS2`. Curves
that need less (every curve of the test highway and of ordinary roads at their limits) are
left to SUMO's speed.
"""

from __future__ import annotations

import numpy as np

#: Lateral acceleration (m/s^2) a person accepts in a curve; above it the ego is slowed.
CURVE_ACCEL_MPS2 = 4.0
#: Deceleration (m/s^2) to the speed of a curve ahead (a firm, planned braking).
BRAKE_MPS2 = 2.5
#: How far ahead (s at the current speed, at least :data:`MIN_AHEAD_M`) curves are looked for.
HORIZON_S = 4.0
#: Shortest distance ahead (m) that is looked at.
MIN_AHEAD_M = 30.0
#: Spacing of the curvature samples ahead (m).
SAMPLE_M = 2.0
#: Margin (m/s) below the braking curve from which the speed is held to it.
TOLERANCE_MPS = 0.5


def ahead_m(speed_mps) -> np.ndarray:
    """Distances (m) ahead at which the curvature is read for egos at ``speed_mps`` (shape
    (N, M); each row the same samples, those beyond an ego's horizon repeat its last)."""
    v = np.asarray(speed_mps, float)
    reach = np.maximum(HORIZON_S * v, MIN_AHEAD_M)
    steps = np.arange(0.0, float(reach.max(initial=MIN_AHEAD_M)) + SAMPLE_M, SAMPLE_M)
    return np.minimum(steps[None, :], reach[:, None])


def curve_slowdown(kappa, ahead, speed_mps, accel_mps2: float = CURVE_ACCEL_MPS2,
                   brake_mps2: float = BRAKE_MPS2):
    """Which egos must slow for a curve ahead, and to what.

    Parameters
    ----------
    kappa : array_like, shape (N, M)
        Curvature (1/m) of each ego's line at the distances ``ahead``.
    ahead : array_like, shape (N, M)
        Distances ahead (m, :func:`ahead_m`).
    speed_mps : array_like, shape (N,)
        The egos' speeds (m/s).
    accel_mps2, brake_mps2 : float
        Accepted lateral acceleration and the braking to the curve's speed (m/s^2).

    Returns
    -------
    rows : ndarray of int
        The egos within :data:`TOLERANCE_MPS` of (or above) the speed that lets them reach
        every place ahead at its speed braking at ``brake_mps2``, and faster than that place's.
    target_mps, over_s : ndarray
        For those, the speed of their tightest place (m/s) and the time to reach it at
        ``brake_mps2`` (s, for ``slowDown``).
    """
    k = np.abs(np.asarray(kappa, float))
    d = np.asarray(ahead, float)
    v = np.asarray(speed_mps, float)
    v_place = np.sqrt(accel_mps2 / np.maximum(k, 1e-9))              # the speed of each place
    v_allow = np.sqrt(v_place ** 2 + 2.0 * brake_mps2 * d)            # the speed to brake to it from here
    j = np.argmin(v_allow, axis=1)
    n = np.arange(len(v))
    allow, place = v_allow[n, j], v_place[n, j]
    # within the tolerance of the braking curve (or in the curve, at its speed) the speed is held
    rows = np.flatnonzero((v > allow - TOLERANCE_MPS) & (v > place + 0.1 * TOLERANCE_MPS))
    target = place[rows]
    over = np.maximum((v[rows] - target) / brake_mps2, 0.1)
    return rows, target, over


def slow_for_curves(api, lines, ids, line_ids, s_m, speed_mps, counters: dict,
                    accel_mps2: float = CURVE_ACCEL_MPS2) -> None:
    """At their glance, ask SUMO to slow the egos ``ids`` (on ``line_ids`` at arc lengths
    ``s_m`` of the reference lines ``lines``, at ``speed_mps``) that are too fast for a curve
    ahead (:func:`curve_slowdown` with ``accel_mps2``); counts them in
    ``counters["curve_slowdowns"]``."""
    if not len(ids):
        return
    d = ahead_m(speed_mps)
    line = np.broadcast_to(np.asarray(line_ids, int)[:, None], d.shape)
    kappa = lines.curvature_at(line, np.asarray(s_m, float)[:, None] + d)
    rows, target, over = curve_slowdown(kappa, d, speed_mps, accel_mps2)
    for r, v, t in zip(rows.tolist(), target.tolist(), over.tolist()):
        api.vehicle.slowDown(ids[r], v, t)
    counters["curve_slowdowns"] += len(rows)
