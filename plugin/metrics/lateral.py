"""Lateral-position measures of a drive: SDLP and time to line crossing (one definition each).

Definitions (used by ``nlk demo``, ``nlk run``'s ``summary.csv``, ``nlk analyze`` and the
calibration's behaviour check):

- **SDLP**, standard deviation of lateral position (m): the sample standard deviation
  (``ddof=1``) of the lateral offset of the centre of gravity from the lane centre over the
  samples given (e.g. the straights, or one curve). NaN for fewer than two samples.
- **Lateral speed** (m/s): the rate of change of that offset over time, by central
  differences (one-sided at the ends, :func:`numpy.gradient` over the sample times), on
  each stretch of one kept lane on its own: at a lane change the offset jumps to the new
  lane's centre, which is no motion. NaN on a stretch of one sample.
- **Time to line crossing**, TLC (s): the time until the side of the body toward which
  the car moves (the centre of gravity's offset plus half the body width, ``body_width_m``,
  1.8 m by default) reaches that lane edge, at the present lateral speed (first order: no
  acceleration, no curvature of the path). 0 where that side is already on or beyond the
  edge; capped at ``cap_s`` (20 s), which is also its value when the car does not move
  sideways. Per sample; a curve or a drive reports its minimum or median.
- **SDLP over windows** (m, :func:`window_sdlp`): where drives of different length and road
  are compared, the offset is cut into whole windows of ``window_s`` (10 s) in which every
  sample is kept; the SDLP is the root of the mean of the windows' variances (``ddof=1``, each
  about its own mean), so neither the drive's length nor a mean offset that changes between
  windows (a curve cut) adds to it. 10 s is about one window on each of the test highway's
  400 m straights at motorway speed.
"""

from __future__ import annotations

import numpy as np

#: Body width of the TLC when none is given (m): the default vehicle's.
BODY_WIDTH_M = 1.8
#: Largest reported time to line crossing (s); also the TLC of a car that does not move sideways.
TLC_CAP_S = 20.0
#: Window of :func:`window_sdlp` (s).
SDLP_WINDOW_S = 10.0


def sdlp(d_m) -> float:
    """Standard deviation of lateral position (m): the sample standard deviation
    (``ddof=1``) of the lateral offsets ``d_m`` (m); NaN for fewer than two samples."""
    d = np.asarray(d_m, float)
    return float(np.std(d, ddof=1)) if d.size > 1 else float("nan")


def sdlp_windows(d_m, keep, rate_hz: float, window_s: float = SDLP_WINDOW_S) -> tuple[np.ndarray, np.ndarray]:
    """The windows of :func:`window_sdlp`: ``(first_rows, variances)`` of each whole window of
    ``window_s`` (s) inside a run of kept samples (``keep``, bool per sample at ``rate_hz``),
    windows laid end to end from each run's start; the variance (m^2, ``ddof=1``) is about the
    window's own mean."""
    d = np.asarray(d_m, float)
    keep = np.asarray(keep, bool) & np.isfinite(d)
    n = int(round(float(window_s) * float(rate_hz)))
    if n < 2 or d.size < n:
        return np.zeros(0, int), np.zeros(0)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(np.int8), [0]])))
    runs = zip(edges[0::2], edges[1::2])
    first = np.concatenate([np.arange(a, b - n + 1, n) for a, b in runs] + [np.zeros(0, int)]).astype(int)
    if not first.size:
        return first, np.zeros(0)
    rows = first[:, None] + np.arange(n)[None, :]
    return first, np.var(d[rows], axis=1, ddof=1)


def window_sdlp(d_m, keep, rate_hz: float, window_s: float = SDLP_WINDOW_S) -> float:
    """SDLP over whole windows of ``window_s`` (s) of kept samples (m; module docstring):
    the root mean of the windows' variances; NaN without a whole window."""
    _, var = sdlp_windows(d_m, keep, rate_hz, window_s)
    return float(np.sqrt(np.mean(var))) if var.size else float("nan")


def lateral_speed_mps(d_m, time_s, lane_index=None) -> np.ndarray:
    """Rate of the lateral offset (m/s, positive to the left) per sample.

    Parameters
    ----------
    d_m : array_like, shape (N,)
        Lateral offset of the centre of gravity from the kept lane's centre (m).
    time_s : array_like, shape (N,)
        Increasing sample times (s).
    lane_index : array_like, shape (N,), optional
        The kept lane; each stretch of one lane gets its own derivative (none across a
        lane change). Default: one stretch.

    Returns
    -------
    ndarray, shape (N,)
        Central differences over the sample times (one-sided at a stretch's ends); NaN on
        a stretch of one sample.
    """
    d = np.asarray(d_m, float)
    t = np.asarray(time_s, float)
    out = np.full(d.shape, np.nan)
    if lane_index is None:
        bounds = [0, d.size]
    else:
        li = np.asarray(lane_index)
        bounds = [0, *(np.flatnonzero(np.diff(li) != 0) + 1), d.size]
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a > 1:
            out[a:b] = np.gradient(d[a:b], t[a:b])
    return out


def time_to_line_crossing_s(d_m, lateral_speed, lane_width_m, body_width_m: float = BODY_WIDTH_M,
                            cap_s: float = TLC_CAP_S) -> np.ndarray:
    """Time to line crossing per sample (s), as defined in the module docstring.

    Parameters
    ----------
    d_m : array_like
        Lateral offset of the centre of gravity (m, positive left).
    lateral_speed : array_like
        Its rate (m/s, positive left), e.g. :func:`lateral_speed_mps`.
    lane_width_m : float or array_like
        Width of the kept lane (m).
    body_width_m : float
        Width of the vehicle's body (m).
    cap_s : float
        Largest value returned (s).

    Returns
    -------
    ndarray
        TLC (s) in ``[0, cap_s]``; NaN where the offset or the speed is NaN.
    """
    d = np.asarray(d_m, float)
    v = np.asarray(lateral_speed, float)
    free = 0.5 * np.asarray(lane_width_m, float) - 0.5 * body_width_m
    room = np.maximum(np.where(v > 0, free - d, free + d), 0.0)
    speed = np.abs(v)
    t = np.full(np.broadcast(d, v, free).shape, float(cap_s))
    np.divide(room, speed, out=t, where=speed > 0)
    return np.where(np.isnan(d) | np.isnan(v), np.nan, np.minimum(t, cap_s))
