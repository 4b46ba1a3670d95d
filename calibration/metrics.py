"""Lane-keeping metrics of one drive: per curve and on straights.

Pure numpy on arrays (arc length, offset, steering, position); the same functions serve
the foundation's acceptance tests, the SUMO run summary and ``nlk analyze``.

Definitions (documented, used everywhere):

- Curve phases (the seed's Fig. 4.6): *entering* the first quarter of the curve's arc,
  *taking* the middle half, *exiting* the last quarter.
- Mean inside offset: mean of ``sign * d`` over the curve (m; positive toward the inside).
- Apex: the point of the inner lane edge at the middle of the curve; closest approach: the
  smallest distance from the centre of gravity to it while in the curve (m).
- Swing: the largest outward offset ``-min(sign * d)`` in the ``approach_m`` before the
  curve (m; positive outward).
- Steering statistics over the *taking* phase (deg).
- Straights: the parts of the road at least ``clear_m`` from every curve; SDLP is the
  standard deviation of the lateral offset there (m).
"""

from __future__ import annotations

import numpy as np


def curve_phase_masks(s, start_m, end_m):
    """Boolean masks (entering, taking, exiting) of samples s in a curve [start, end]."""
    L = end_m - start_m
    s = np.asarray(s)
    ent = (s >= start_m) & (s < start_m + 0.25 * L)
    tak = (s >= start_m + 0.25 * L) & (s < end_m - 0.25 * L)
    ext = (s >= end_m - 0.25 * L) & (s <= end_m)
    return ent, tak, ext


def curve_metrics(s, d, steering_deg, x, y, curve, apex_xy, approach_m: float = 100.0) -> dict:
    """Metrics of one curve.

    Parameters
    ----------
    s, d : ndarray
        Arc length (m) and lateral offset (m, positive left) per sample.
    steering_deg : ndarray
        Steering wheel angle (deg).
    x, y : ndarray
        Centre-of-gravity position (m).
    curve : mapping
        With ``start_m``, ``end_m``, ``sign`` (+1 left, -1 right).
    apex_xy : tuple of float
        The apex point (m).
    approach_m : float
        Length before the curve searched for the swing (m).
    """
    a, b, sg = curve["start_m"], curve["end_m"], curve["sign"]
    inside = (s >= a) & (s <= b)
    pre = (s >= a - approach_m) & (s < a)
    _, tak, _ = curve_phase_masks(s, a, b)
    di = sg * d
    dist = np.hypot(x[inside] - apex_xy[0], y[inside] - apex_xy[1])
    sw = steering_deg[tak]
    first_half = inside & (s < 0.5 * (a + b))
    second_half = inside & (s >= 0.5 * (a + b))
    return {
        "mean_inside_offset_m": float(np.mean(di[inside])) if inside.any() else float("nan"),
        "max_inside_offset_m": float(np.max(di[inside])) if inside.any() else float("nan"),
        "first_half_inside_m": float(np.mean(di[first_half])) if first_half.any() else float("nan"),
        "second_half_inside_m": float(np.mean(di[second_half])) if second_half.any() else float("nan"),
        "apex_approach_m": float(np.min(dist)) if dist.size else float("nan"),
        "swing_out_m": float(-np.min(di[pre])) if pre.any() else float("nan"),
        "steering_mean_deg": float(np.mean(sw)) if sw.size else float("nan"),
        "steering_abs_mean_deg": float(np.mean(np.abs(sw))) if sw.size else float("nan"),
        "steering_std_deg": float(np.std(sw, ddof=1)) if sw.size > 1 else float("nan"),
    }


def straight_mask(s, curves, clear_m: float = 100.0):
    """Samples at least ``clear_m`` from every curve."""
    s = np.asarray(s)
    m = np.ones(s.shape, bool)
    for c in curves:
        m &= ~((s > c["start_m"] - clear_m) & (s < c["end_m"] + clear_m))
    return m


def straight_metrics(s, d, curves, clear_m: float = 100.0, start_m: float | None = None,
                     end_m: float | None = None) -> list[dict]:
    """SDLP and mean offset of each straight stretch between curves (m)."""
    bounds = []
    s = np.asarray(s)
    lo = s.min() if start_m is None else start_m
    hi = s.max() if end_m is None else end_m
    edges = [lo] + [v for c in curves for v in (c["start_m"] - clear_m, c["end_m"] + clear_m)] + [hi]
    out = []
    for i in range(0, len(edges), 2):
        a, b = (edges[i] + (clear_m if i == 0 and False else 0.0)), edges[i + 1] if i + 1 < len(edges) else hi
        if b - a < 50.0:
            continue
        m = (s >= a) & (s < b)
        if m.sum() < 10:
            continue
        bounds.append((a, b))
        out.append({"start_m": float(a), "end_m": float(b), "sdlp_m": float(np.std(d[m], ddof=1)),
                    "mean_offset_m": float(np.mean(d[m])), "mean_abs_offset_m": float(np.mean(np.abs(d[m])))})
    return out


def sdlp(d) -> float:
    """Standard deviation of lateral position (m)."""
    return float(np.std(np.asarray(d), ddof=1))
