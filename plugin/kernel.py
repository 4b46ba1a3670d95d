"""The compiled closed-loop step: perception, driver and vehicle of every vehicle, fused.

:meth:`nlk.plugin.fleet.Fleet.step` in numpy costs ~150 array operations per 100 Hz step
whatever the number of vehicles; at the few hundred vehicles of a SUMO scenario that
per-operation overhead, not arithmetic, is the cost (~1 µs per vehicle and step). This
module runs the same arithmetic as one compiled loop per vehicle (numba), ``nsub`` steps at
a time, operation by operation in the order of the numpy code, so both give the same
numbers to rounding (cross-checked in ``tests/test_kernel.py`` to 1e-9 after hundreds of
steps). Where the loop computes a quantity a cheaper way it says so: the exact ZOH in real
arithmetic, cos and sin of the course by rotation, the angle wrap skipped inside (-3, 3),
and on a straight ahead the tangent-point search skipped (its blend weight is 0).
Any split of the steps into calls gives identical numbers (tested). The numpy code stays
the reference (``Fleet(kernel="numpy")``): it is what the docstrings describe and what the
kernel is tested against.

Nothing is compiled at import; the first call compiles (a few seconds) and caches the
machine code next to this file (``cache=True``) or in ``NUMBA_CACHE_DIR``.

Threads: one by default. ``NLK_THREADS=N`` shares the vehicles of fleets of at least
``PARALLEL_MIN_VEHICLES`` among N of numba's threads (same numbers, tested). It shortens a
big SUMO run on an otherwise idle machine (numba's OpenMP threads spin between SUMO steps,
so they keep a core busy), and slows parameter sweeps that already run one process per core;
hence opt-in.
"""

from __future__ import annotations

import math
import os
import types

import numpy as np
from numba import njit, prange

from .perception import CURVATURE_FADE, STRAIGHT_CURVATURE, TANGENT_MAX_PREVIEW_S, TANGENT_MIN_DISTANCE_M
from .errors import SettingError
from .road import TRACK_TOLERANCE_M
from .vehicle import SANE_BETA_RAD, SANE_YAW_RATE_RADPS

# columns of RoadLines.grid_table: S X Y H K W DX DY DH DW IS K2
_S, _X, _Y, _H, _K, _W, _DX, _DY, _DH, _DW, _IS, _K2 = range(12)
#: angles columns (the fields of perception.Angles, in order)
ANGLE_FIELDS = ("s_m", "d_m", "dpsi_rad", "kappa", "near_rad", "far_rad", "near_lin_rad", "far_lin_rad",
                "far_distance_m", "tangent_weight", "side", "far_s_m", "near_x_m", "near_y_m", "far_x_m",
                "far_y_m", "ref_x_m", "ref_y_m", "ref_heading_rad")
_PI = math.pi
#: The kernel computes each vehicle's cos and sin of its course afresh every this many steps,
#: and turns the last ones by the change of course in between (see ``_advance``).
COURSE_EXACT_EVERY = 100
#: Fleets at least this large use ``NLK_THREADS`` threads (see the module docstring).
PARALLEL_MIN_VEHICLES = 64


def threads() -> int:
    """The number of threads the kernel may use: ``NLK_THREADS`` (default 1)."""
    raw = os.environ.get("NLK_THREADS", "1")
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise SettingError(f"environment NLK_THREADS={raw!r}: expected a whole number of threads >= 1 "
                           "(unset it for one thread)")
    return n


@njit(cache=True, inline="always")
def _wrap(a):
    """perception.wrap_angle for one angle: the same formula (a floating-point modulo, slow
    next to the rest of the perception), skipped for an angle inside (-3, 3), already wrapped,
    whose result it would only round."""
    if -3.0 < a < 3.0:
        return a
    return (a + _PI) % (2.0 * _PI) - _PI


@njit(cache=True, inline="always")
def _tick(c, n):
    """``(c + 1) % n`` for a counter 0 <= c < n, without the division (a wrapping counter)."""
    c += 1
    return 0 if c == n else c


@njit(cache=True, inline="always")
def _sign(a):
    if a > 0.0:
        return 1.0
    if a < 0.0:
        return -1.0
    return 0.0


@njit(cache=True)
def _frame(G, off, n2, length, inv_ds, line, s):
    """RoadLines.frame for one (line, s): x, y, heading, curvature, width."""
    L = length[line]
    sc = min(max(s, 0.0), L)
    extra = s - sc
    i = min(int(sc * inv_ds), n2[line])
    g = off[line] + i
    f = min((sc - G[g, _S]) * G[g, _IS], 1.0)
    h = G[g, _H] + f * G[g, _DH]
    x = G[g, _X] + f * G[g, _DX]
    y = G[g, _Y] + f * G[g, _DY]
    if extra != 0.0:        # beyond an end: straight on (inside, extra * cos(h) adds 0)
        x += extra * math.cos(h)
        y += extra * math.sin(h)
    k = (G[g, _K] if f < 0.5 else G[g, _K2]) * (1.0 if extra == 0.0 else 0.0)
    w = G[g, _W] + f * G[g, _DW]
    return x, y, h, k, w


@njit(cache=True)
def _window_search(G, off, cnt, length, ds, line, x, y, s_hint, window_m):
    """RoadLines._window_search for one point."""
    w = int(math.ceil(window_m / ds))
    n = cnt[line]
    i0 = min(max(int(math.floor(min(max(s_hint, 0.0), length[line]) / ds)), 0), n - 2)
    best, gj, tj = np.inf, 0, 0.0
    for c in range(-w, w + 1):
        cand = min(max(i0 + c, 0), n - 2)
        g = off[line] + cand
        ax, ay = G[g, _X], G[g, _Y]
        ex, ey = G[g + 1, _X] - ax, G[g + 1, _Y] - ay
        seg2 = ex * ex + ey * ey
        px, py = x - ax, y - ay
        t = (px * ex + py * ey) / seg2
        first = cand == 0
        last = cand == n - 2
        t = min(t, 1.0) if first else max(t, 0.0)
        if last:
            t = max(t, 0.0)
        if not first and not last:
            t = min(max(t, 0.0), 1.0)
        dx, dy = px - t * ex, py - t * ey
        d2 = dx * dx + dy * dy
        if d2 < best:
            best, gj, tj = d2, g, t
    return G[gj, _S] + tj * (G[gj + 1, _S] - G[gj, _S])


# Hot functions called per vehicle are leaves: they call no compiled function that takes
# arrays (numba then counts references to every array argument on each call, ~10 ns an
# array even when the call sits in a branch never taken). The slow path of the tracking
# projection is therefore called from the loops themselves, which own the arrays.
@njit(cache=True)
def _project_near(G, off, n2, length, inv_ds, line, x, y, s0):
    """The first step of RoadLines.project(..., hint_is_close=True) for one point:
    ``(s, d, along)``; ``along`` (m) beyond ``TRACK_TOLERANCE_M`` calls for
    :func:`_project_search`."""
    px, py, h, k, _ = _frame(G, off, n2, length, inv_ds, line, s0)
    c, sn = math.cos(h), math.sin(h)
    rx, ry = x - px, y - py
    d = ry * c - rx * sn
    along = rx * c + ry * sn
    s = s0 + along / max(1.0 - k * d, 0.2)
    return s, d, along


@njit(cache=True)
def _project_search(G, off, cnt, n2, length, inv_ds, ds, line, x, y, s0, window_m=8.0):
    """RoadLines.project with a hint that may be far (for the tracking projection, further
    than ``TRACK_TOLERANCE_M``): the search within ``window_m`` of ``s0`` and two Newton
    steps, ``(s, d)``."""
    s = _window_search(G, off, cnt, length, ds, line, x, y, s0, window_m)
    d = 0.0
    for it in range(3):
        px, py, h, k, _ = _frame(G, off, n2, length, inv_ds, line, s)
        c, sn = math.cos(h), math.sin(h)
        rx, ry = x - px, y - py
        d = ry * c - rx * sn
        if it == 2:
            break
        along = rx * c + ry * sn
        s = s + along / max(1.0 - k * d, 0.2)
    return s, d


@njit(cache=True)
def _path_index(s, inv_ds, p_off, p_cnt):
    j = int(np.rint(s * inv_ds))
    return p_off + min(max(j, 0), p_cnt - 1)


@njit(cache=True, inline="always")
def _smootherstep(t):
    t = min(max(t, 0.0), 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


@njit(cache=True)
def _extra(s, e_from, e_s0, e_len):
    u = (s - e_s0) / e_len
    return e_from * (1.0 - _smootherstep(u))


@njit(cache=True, inline="always")
def _sample(base, last, s, dmin, dmax, U, j, inv_ds):
    """Grid index of tangent-search sample j (RoadLines.grid_index of s + the j-th distance)."""
    return base + min(max(int(np.rint((s + (dmin + (dmax - dmin) * U[j])) * inv_ds)), 0), last)


@njit(cache=True)
def _perceive_one(i, v, G, E, off, cnt, n2, length, inv_ds, ds, cap, U,
                  line, x, y, yaw, s, d, Dn, Tp, ang, gs, scratch):
    """perception.perceive for vehicle i at its projection (``s``, ``d``) on its line
    (:func:`_project_near`, :func:`_project_search`); writes row i of ``ang`` (columns
    ANGLE_FIELDS). ``gs`` (int, 3) and ``scratch`` (4, 3) are work space. A leaf (see
    :func:`_project_near`)."""
    ln = line[i]
    dmin = TANGENT_MIN_DISTANCE_M
    dmax = max(TANGENT_MAX_PREVIEW_S * v, dmin + 10.0)
    dvp = max(Tp * v, dmin)
    qx0, qy0, h, kap, _ = _frame(G, off, n2, length, inv_ds, ln, s)
    qx1, qy1, _, _, _ = _frame(G, off, n2, length, inv_ds, ln, s + Dn)
    qx2, qy2, _, qk2, _ = _frame(G, off, n2, length, inv_ds, ln, s + dvp)
    _, _, qh3, _, _ = _frame(G, off, n2, length, inv_ds, ln, s + dmin)
    _, _, qh4, _, _ = _frame(G, off, n2, length, inv_ds, ln, s + dmax)
    dpsi = _wrap(yaw - h)
    cyaw, syaw = math.cos(yaw), math.sin(yaw)
    dx, dy = qx1 - x, qy1 - y
    near = math.atan2(dy * cyaw - dx * syaw, dx * cyaw + dy * syaw)
    near_lin = -d / Dn - dpsi + kap * Dn / 2.0
    dx, dy = qx2 - x, qy2 - y
    v_bear = math.atan2(dy * cyaw - dx * syaw, dx * cyaw + dy * syaw)
    v_range = math.sqrt(dx * dx + dy * dy)
    v_s = s + dvp
    far_lin_v = -d / dvp - dpsi + qk2 * dvp / 2.0
    kmean = (qh4 - qh3) / (dmax - dmin)
    side = _sign(kmean) if abs(kmean) > STRAIGHT_CURVATURE else 0.0
    if side == 0.0:
        # a straight ahead: the blend weight of the tangent point is 0, so the far point is
        # the preview point (the numpy code's blend of the two gives these numbers; the
        # tangent search it multiplies by 0 is skipped)
        far, far_dist, far_s, far_lin = v_bear, v_range, v_s, far_lin_v
        fx, fy, wt = qx2, qy2, 0.0
    else:
        # the tangent-point search along the inner edge: the extreme bearing of the edge
        # samples; while every sample is ahead the bearing is monotonic in left / fwd, so no
        # arctangent per sample (as in the numpy code)
        nc = U.shape[0]
        base = off[ln]
        last = cnt[ln] - 1
        block = int(side + 1.0) * cap
        jbest, best, ahead = 0, np.inf, True
        for j in range(nc):
            g = _sample(base, last, s, dmin, dmax, U, j, inv_ds)
            ddx, ddy = E[g + block, 0] - x, E[g + block, 1] - y
            fw = ddx * cyaw + ddy * syaw
            if not fw > 0.0:
                ahead = False
                break
            val = side * ((ddy * cyaw - ddx * syaw) / fw)
            if val < best:
                best, jbest = val, j
        if not ahead:       # a sample beside or behind (a hairpin): compare bearings
            jbest, best = 0, np.inf
            for j in range(nc):
                g = _sample(base, last, s, dmin, dmax, U, j, inv_ds)
                ddx, ddy = E[g + block, 0] - x, E[g + block, 1] - y
                val = side * math.atan2(ddy * cyaw - ddx * syaw, ddx * cyaw + ddy * syaw)
                if val < best:
                    best, jbest = val, j
        jc = min(max(jbest, 1), nc - 2)
        for m in range(3):      # the samples jc - 1 .. jc + 1 again
            g = _sample(base, last, s, dmin, dmax, U, jc - 1 + m, inv_ds)
            gs[m] = g
            scratch[2, m], scratch[3, m] = E[g + block, 0], E[g + block, 1]
            ddx, ddy = scratch[2, m] - x, scratch[3, m] - y
            scratch[0, m] = ddx * cyaw + ddy * syaw
            scratch[1, m] = ddy * cyaw - ddx * syaw
        # (scratch's rows read by index: a row view per name costs reference counting)
        b0 = math.atan2(scratch[1, 0], scratch[0, 0])
        b1 = math.atan2(scratch[1, 1], scratch[0, 1])
        b2 = math.atan2(scratch[1, 2], scratch[0, 2])
        tang0 = math.sin(G[gs[0], _H] - yaw - b0)
        tang1 = math.sin(G[gs[1], _H] - yaw - b1)
        tang2 = math.sin(G[gs[2], _H] - yaw - b2)
        y0, y1, y2 = side * b0, side * b1, side * b2
        denom = y0 - 2.0 * y1 + y2
        delta = 0.5 * (y0 - y2) / denom if abs(denom) > 1e-15 else 0.0
        delta = min(max(delta, -1.0), 1.0)
        first = tang0 * tang1 <= 0.0
        fa = tang0 if first else tang1
        fb = tang1 if first else tang2
        a = 0 if first else 1      # index into the samples jc - 1 .. jc + 1
        den = fa - fb
        u = fa / (1.0 if den == 0 else den) if abs(den) > 1e-15 else 0.5
        u = min(max(u, 0.0), 1.0)
        da, db = G[gs[a], _S] - s, G[gs[a + 1], _S] - s
        t_dist = da + u * (db - da)
        exa, eya, exb, eyb = scratch[2, a], scratch[3, a], scratch[2, a + 1], scratch[3, a + 1]
        ax_, ay_, bx_, by_ = exa - x, eya - y, exb - x, eyb - y
        ra = math.sqrt(ax_ * ax_ + ay_ * ay_)
        rb = math.sqrt(bx_ * bx_ + by_ * by_)
        t_range = ra + u * (rb - ra)
        t_s = s + t_dist
        k_t = G[gs[1], _K]
        t_x = exa + u * (exb - exa)
        t_y = eya + u * (eyb - eya)
        uu = min(max((abs(kmean) - STRAIGHT_CURVATURE) / CURVATURE_FADE, 0.0), 1.0)
        wt = uu * uu * (3.0 - 2.0 * uu)
        fx = wt * t_x + (1.0 - wt) * qx2
        fy = wt * t_y + (1.0 - wt) * qy2
        t_bear = side * (y1 - 0.25 * (y0 - y2) * delta)
        far = wt * t_bear + (1.0 - wt) * v_bear
        far_dist = wt * t_range + (1.0 - wt) * v_range
        far_s = wt * t_s + (1.0 - wt) * v_s
        ak = abs(k_t)
        far_lin_t = side * t_range * ak / (1.0 - side * d * ak) - dpsi
        far_lin = wt * far_lin_t + (1.0 - wt) * far_lin_v
    ang[i, 0], ang[i, 1], ang[i, 2], ang[i, 3] = s, d, dpsi, kap
    ang[i, 4], ang[i, 5], ang[i, 6], ang[i, 7] = near, far, near_lin, far_lin
    ang[i, 8], ang[i, 9], ang[i, 10], ang[i, 11] = far_dist, wt, side, far_s
    ang[i, 12], ang[i, 13], ang[i, 14], ang[i, 15] = qx1, qy1, fx, fy
    ang[i, 16], ang[i, 17], ang[i, 18] = qx0, qy0, h


@njit(cache=True)
def _phases(step_count, every):
    """``step_count % every`` (ints, shape (N,)), one division per run of equal ``every``
    (the vehicles share a few perception rates; a division costs more than a driver step)."""
    out = np.empty(every.shape[0], np.int64)
    last, phase = -1, 0
    for i in range(every.shape[0]):
        if every[i] != last:
            last = every[i]
            phase = step_count % last
        out[i] = phase
    return out


@njit(cache=True)
def _e_over(x):
    """(e^x - 1) / x for real x (1 + x/2 near 0)."""
    if abs(x) < 1e-12:
        return 1.0 + 0.5 * x
    return math.expm1(x) / x


@njit(cache=True)
def zoh_one(i, mass, inertia, lf, lr, cf, cr, v, dt, Ad, Bd):
    """vehicle.lateral_matrices + discretize_zoh_2x2 for vehicle i at speed v: writes Ad[i], Bd[i].

    The same closed form in real arithmetic: with ``M = A dt = m I + N`` and ``N^2 = q^2 I``,
    ``q`` is real (two real eigenvalues, cosh and sinh) or ``i w`` (an oscillatory pair, cos
    and sin; then ``E(m + i w)`` and ``E(m - i w)`` are conjugates, ``C`` is the real part of
    the first and ``S`` its imaginary part over ``w``). Computed every SUMO step for every
    vehicle whose speed changed, hence no complex functions (a third of the cost)."""
    m_, J = mass[i], inertia[i]
    a, b, c_f, c_r = lf[i], lr[i], cf[i], cr[i]
    A00 = -(c_f + c_r) / (m_ * v)
    A01 = -1.0 + (c_r * b - c_f * a) / (m_ * v * v)
    A10 = (c_r * b - c_f * a) / J
    A11 = -(c_r * b * b + c_f * a * a) / (J * v)
    B0 = c_f / (m_ * v)
    B1 = c_f * a / J
    M00, M01, M10, M11 = A00 * dt, A01 * dt, A10 * dt, A11 * dt
    m = 0.5 * (M00 + M11)
    det = M00 * M11 - M01 * M10
    disc = m * m - det
    q = math.sqrt(abs(disc))
    if q < 1e-7:                # repeated eigenvalue: the limits
        chr_ = 1.0 + 0.5 * disc
        shr = 1.0 + disc / 6.0
        Cr = _e_over(m)
        S = 0.5 + m / 3.0 if abs(m) < 1e-5 else (m * math.exp(m) - math.expm1(m)) / (m * m)
    elif disc > 0.0:            # real eigenvalues m +- q
        chr_ = math.cosh(q)
        shr = math.sinh(q) / q
        ep, em_ = _e_over(m + q), _e_over(m - q)
        Cr = 0.5 * (ep + em_)
        S = (ep - em_) / (2.0 * q)
    else:                       # an oscillatory pair m +- i q
        cq, sq = math.cos(q), math.sin(q)
        chr_ = cq
        shr = sq / q
        z = complex(m, q)
        if abs(z) < 1e-3:       # series: e^z - 1 loses digits to cancellation here
            e = 1.0 + z * (0.5 + z * (1.0 / 6.0 + z * (1.0 / 24.0 + z / 120.0)))
            Cr, S = e.real, e.imag / q
        else:
            g = math.exp(m)
            re, im = g * cq - 1.0, g * sq
            den = m * m + q * q
            Cr = (re * m + im * q) / den
            S = ((im * m - re * q) / den) / q
    em = math.exp(m)
    N00, N11 = M00 - m, M11 - m
    Ad[i, 0, 0] = em * (chr_ + shr * N00)
    Ad[i, 0, 1] = em * (shr * M01)
    Ad[i, 1, 0] = em * (shr * M10)
    Ad[i, 1, 1] = em * (chr_ + shr * N11)
    Bd[i, 0] = dt * ((Cr + S * N00) * B0 + S * M01 * B1)
    Bd[i, 1] = dt * (S * M10 * B0 + (Cr + S * N11) * B1)


@njit(cache=True)
def _touch(G, E, off, cnt, length, inv_ds, cap, line, v, s_m, nsub, dt, near_distance, far_preview, ang,
           p_off, p_cnt, path_lead, ff_time, path_grid, path_kappa, path_lower, path_upper, every, phases):
    """Read (and sum) the road table rows the next ``nsub`` steps of every vehicle will read
    (the frames' rows only at the steps that perceive, ``(every - phases) % every`` onwards).

    Nothing is computed from them: this pass only brings those rows into the cache before
    the closed loop needs them. The loads here are independent of each other, so the core
    overlaps their cache misses; in the loop each sits on a chain of dependent ones (a
    projection, then frames at its result, then the edge samples). Inside SUMO, whose own
    step evicts the tables between two calls, this cut the kernel's time from 3.6 to 3.3 µs
    per vehicle and SUMO step (``nlk bench sumo``, 0.1 s steps, 200 vehicles). Returns the
    sum (so the reads are not optimised away)."""
    acc = 0.0
    for i in range(s_m.shape[0]):
        ln = line[i]
        base = off[ln]
        last = cnt[ln] - 1
        vi = v[i]
        s0 = s_m[i]
        adv = vi * nsub * dt + 2.0
        dmin = TANGENT_MIN_DISTANCE_M
        dmax = max(TANGENT_MAX_PREVIEW_S * vi, dmin + 10.0)
        dvp = max(far_preview[i] * vi, dmin)
        # the frames: at the steps that perceive, the rows of the projection, the near and far
        # points and the tangent-point search's ends (a row is 1.5 cache lines: its first and
        # last column)
        pe = every[i]
        k = (pe - phases[i]) % pe
        while k < nsub:
            sk = s0 + vi * dt * k
            for o in (0.0, near_distance[i], dvp, dmin, dmax):
                r = min(max(int((sk + o) * inv_ds), 0), last)
                acc += G[base + r, 0] + G[base + r, 11]
            k += pe
        # the rows around the last tangent point (its search reads their headings)
        r0 = min(max(int((ang[i, 11] - 2.0) * inv_ds), 0), last)
        r1 = min(max(int((ang[i, 11] + adv) * inv_ds) + 1, 0), last)
        for r in range(r0, r1 + 1):
            acc += G[base + r, 0] + G[base + r, 11]
        side = ang[i, 10]
        if side != 0.0:     # (on a straight the edge is not searched; NaN: a block in range)
            block = (2 if side > 0.0 else 0) * cap
            r0 = min(max(int((s0 + dmin - 1.0) * inv_ds), 0), last)
            r1 = min(max(int((s0 + dmax + adv) * inv_ds) + 1, 0), last)
            for r in range(r0, r1 + 1, 4):
                acc += E[base + block + r, 0]
        po, pc = p_off[i], p_cnt[i]
        lead = path_lead[i] * vi
        for o in (lead, lead + near_distance[i], ff_time[i] * vi):
            j0 = po + min(max(int((s0 + o - 1.0) * inv_ds), 0), pc - 1)
            j1 = po + min(max(int((s0 + o + adv) * inv_ds) + 1, 0), pc - 1)
            for j in range(j0, j1 + 1, 8):
                acc += path_grid[j] + path_kappa[j] + path_lower[j] + path_upper[j]
    return acc


def _advance(nsub, step_count, dt, v, rows, perceive_now,
            G, E, off, cnt, length, inv_ds, ds, cap, U,
            line, near_distance, far_preview, far_anticipation, path_lead, ff_time, ff_gain, steer_gain,
            perception_every, perception_noise, offset_cap, inattentive, any_hold, any_extra,
            p_off, p_cnt, path_grid, path_kappa, path_lower, path_upper, e_from, e_s0, e_len, ff_span,
            s_m, d_m, e_near, e_far, feedforward, desired_offset, ang,
            buf, head, delay_steps, chunk, chunk_pos, short, extra, noise_a, noise_b, wander_a, wander_b,
            error_clamp, kin_dt, kif_dt, kpn, kpf, integral_limit, max_delta, max_rate, lag_alpha, integral,
            delta_f, noise, wander,
            Ad, Bd, v_cached, mass, inertia, cf, cr, kin_speed, lf_m, lr_m,
            x_m, y_m, yaw_rad, beta_rad, yaw_rate, course_prev, cs, ok):
    """``nsub`` closed-loop steps of every vehicle (Fleet.step ``nsub`` times at speeds ``v``);
    every state array is updated in place. ``ok[i]`` (bool, shape (N,)) tells whether vehicle
    i's state was healthy (finite and sane, :func:`healthy`) before and is after the steps. A
    vehicle whose state is not finite is not stepped (its state is left as it was: a road
    lookup at a NaN position would read out of range); one finite but insane is stepped, as
    by the numpy code. With ``perceive_now``: only the perception step of
    vehicles ``rows``, out of its schedule (Fleet.change_line: vehicles on new lines). The
    vehicles are independent: :func:`advance` runs them one after the other,
    :func:`advance_parallel` shares them among numba's threads, with the same numbers."""
    n2 = cnt - 2
    blen = buf.shape[1]
    n = s_m.shape[0]
    gs_all = np.empty((n, 3), np.int64)        # work space, one row per vehicle (no allocation
    scratch_all = np.empty((n, 4, 3))          # per vehicle inside the loop)
    m = rows.shape[0] if perceive_now else n
    touched = 0.0
    if not perceive_now:
        healthy(x_m, y_m, yaw_rad, beta_rad, yaw_rate, delta_f, d_m, ok, False)
    phases = _phases(step_count, perception_every)
    if not perceive_now and nsub > 0:
        touched = _touch(G, E, off, cnt, length, inv_ds, cap, line, v, s_m, nsub, dt, near_distance, far_preview,
                         ang, p_off, p_cnt, path_lead, ff_time, path_grid, path_kappa, path_lower, path_upper,
                         perception_every, phases)
    head_slot = head % blen
    exact_first = step_count % COURSE_EXACT_EVERY
    for r in prange(m):
        i = rows[r] if perceive_now else np.int64(r)
        if not perceive_now and not ok[i] and not _finite_one(i, x_m, y_m, yaw_rad, beta_rad, yaw_rate, delta_f,
                                                              s_m):
            continue        # a NaN position would index the road tables out of range: not stepped
        gs = gs_all[i]
        scratch = scratch_all[i]
        vi = v[i]
        vk = max(vi, kin_speed[i])
        if vk != v_cached[i]:       # the exact ZOH of the lateral model at this speed
            zoh_one(i, mass, inertia, lf_m, lr_m, cf, cr, vk, dt, Ad, Bd)
            v_cached[i] = vk
        # the step counters of the loop, kept as wrapping counters (an integer modulo costs
        # more than the rest of a driver step): the perception phase, the delay line's write
        # and read slots and the course's exact-recompute phase
        pe = perception_every[i]
        phase = phases[i]
        hk = head_slot
        dk = hk - delay_steps[i]
        if dk < 0:
            dk += blen
        if not 0 <= dk < blen:      # (a delay longer than the line: as the modulo would)
            dk = (hk - delay_steps[i]) % blen
        exact = exact_first
        # the vehicle's state and parameters in locals for its steps, its state written back
        # after them: the compiler cannot tell the arrays apart, so every store to one would
        # make it load all the others again (the same operations in the same order as on the
        # arrays: the same numbers)
        x, y, yaw, beta, yr, s_cur = x_m[i], y_m[i], yaw_rad[i], beta_rad[i], yaw_rate[i], s_m[i]
        integ, dl, nz, wd = integral[i], delta_f[i], noise[i], wander[i]
        en_now, ef_now, ff_now = e_near[i], e_far[i], feedforward[i]
        cprev, cs0, cs1 = course_prev[i], cs[i, 0], cs[i, 1]
        na, nb, wa, wb = noise_a[i], noise_b[i], wander_a[i], wander_b[i]
        clamp, kin, kif, kp_n, kp_f = error_clamp[i], kin_dt[i], kif_dt[i], kpn[i], kpf[i]
        ilim, mdelta, mrate, alpha = integral_limit[i], max_delta[i], max_rate[i], lag_alpha[i]
        a00, a01, a10, a11, bd0, bd1 = Ad[i, 0, 0], Ad[i, 0, 1], Ad[i, 1, 0], Ad[i, 1, 1], Bd[i, 0], Bd[i, 1]
        hold = any_hold and inattentive[i]
        kinematic = vi < kin_speed[i]
        lf_i, lr_i = lf_m[i], lr_m[i]
        sr = short[i]
        cp = chunk_pos[i]
        for k in range(nsub):
            # perception, at its own rate
            if perceive_now or phase == 0:
                ln = line[i]
                sp, dp, along = _project_near(G, off, n2, length, inv_ds, ln, x, y, s_cur)
                if abs(along) > TRACK_TOLERANCE_M:
                    sp, dp = _project_search(G, off, cnt, n2, length, inv_ds, ds, ln, x, y, s_cur)
                _perceive_one(i, vi, G, E, off, cnt, n2, length, inv_ds, ds, cap, U, line, x, y, yaw, sp, dp,
                              near_distance[i], far_preview[i], ang, gs, scratch)
                a = ang[i]
                s, d = a[0], a[1]
                s_cur = s
                s_m[i], d_m[i] = s, d
                Dn = near_distance[i]
                lead = path_lead[i] * vi
                s_here = s + lead
                s_near = s + lead + Dn
                wnd = wd
                po, pc = p_off[i], p_cnt[i]
                clo, chi = offset_cap[i, 0], offset_cap[i, 1]
                j = _path_index(s_here, inv_ds, po, pc)
                d_here = min(max(path_grid[j] + wnd, max(path_lower[j], clo)), min(path_upper[j], chi))
                j = _path_index(s_near, inv_ds, po, pc)
                d_near = min(max(path_grid[j] + wnd, max(path_lower[j], clo)), min(path_upper[j], chi))
                if any_extra:
                    d_here = d_here + _extra(s_here, e_from[i], e_s0[i], e_len[i])
                    d_near = d_near + _extra(s_near, e_from[i], e_s0[i], e_len[i])
                h = a[18]
                yaw_p = h + math.atan2(d_near - d_here, Dn)
                px = a[16] - d_here * math.sin(h)
                py = a[17] + d_here * math.cos(h)
                near_p = _wrap(math.atan2(a[13] - py, a[12] - px) - yaw_p)
                far_p = _wrap(math.atan2(a[15] - py, a[14] - px) - yaw_p)
                desired_offset[i] = d_here
                s_ff = s + ff_time[i] * vi
                kp = path_kappa[_path_index(s_ff, inv_ds, po, pc)]
                if any_extra:
                    h2 = ff_span
                    kp = kp + (_extra(s_ff + h2, e_from[i], e_s0[i], e_len[i])
                               - 2.0 * _extra(s_ff, e_from[i], e_s0[i], e_len[i])
                               + _extra(s_ff - h2, e_from[i], e_s0[i], e_len[i])) / (h2 * h2)
                ff_now = ff_gain[i] * (steer_gain[i, 0] + steer_gain[i, 1] * vi * vi) * kp
                en_now = a[4] + perception_noise[i, 0] - near_p
                ef_now = a[5] + perception_noise[i, 1] - (1.0 - far_anticipation[i]) * far_p
                feedforward[i], e_near[i], e_far[i] = ff_now, en_now, ef_now
            if perceive_now:
                break
            # driver
            buf[i, hk, 0] = en_now
            buf[i, hk, 1] = ef_now
            buf[i, hk, 2] = ff_now
            en, ef, ff = buf[i, dk, 0], buf[i, dk, 1], buf[i, dk, 2]
            if sr < 0:
                w0, w1 = chunk[i, cp + k, 0], chunk[i, cp + k, 1]
            else:
                w0, w1 = extra[sr, k, 0], extra[sr, k, 1]
            nz = na * nz + nb * w0
            wd = wa * wd + wb * w1
            di = kin * min(max(en, -clamp), clamp) + kif * min(max(ef, -clamp), clamp)
            integral_before = integ
            if abs(dl) >= mdelta and _sign(di) == _sign(dl):
                di = 0.0
            integ = min(max(integ + di, -ilim), ilim)
            u = kp_n * en + kp_f * ef + integ + ff + nz
            stp = min(max(alpha * (u - dl), -mrate), mrate)
            new = min(max(dl + stp, -mdelta), mdelta)
            if hold:
                new = dl
                integ = integral_before
            dl = new
            # vehicle
            b0, r0 = beta, yr
            b1 = a00 * b0 + a01 * r0 + bd0 * new
            r1 = a10 * b0 + a11 * r0 + bd1 * new
            if kinematic:
                L = lf_i + lr_i
                t = math.tan(new)
                b1 = math.atan(lr_i / L * t)
                r1 = vi * t / L
            yaw_mid = yaw + 0.25 * dt * (r0 + r1)
            course = yaw_mid + 0.5 * (b0 + b1)
            # cos and sin of the course: the last step's (kept per vehicle) turned by the
            # change of course (well under 0.01 rad) with a Taylor rotation, exact to rounding;
            # computed afresh every COURSE_EXACT_EVERY steps (counted from the fleet's first
            # step, so any split into calls gives the same numbers) and after a jump
            dc = course - cprev
            if exact == 0 or not abs(dc) < 0.01:
                cc, sc = math.cos(course), math.sin(course)
            else:
                d2 = dc * dc
                cd = 1.0 - d2 * (0.5 - d2 * (1.0 / 24.0 - d2 / 720.0))
                sd = dc * (1.0 - d2 * (1.0 / 6.0 - d2 * (1.0 / 120.0 - d2 / 5040.0)))
                cc, sc = cs0 * cd - cs1 * sd, cs1 * cd + cs0 * sd
            cprev = course
            cs0, cs1 = cc, sc
            x = x + vi * dt * cc
            y = y + vi * dt * sc
            yaw = yaw + 0.5 * dt * (r0 + r1)
            beta = b1
            yr = r1
            s_cur = s_cur + vi * dt
            phase, hk, dk = _tick(phase, pe), _tick(hk, blen), _tick(dk, blen)
            exact = _tick(exact, COURSE_EXACT_EVERY)
        if perceive_now:
            continue        # (the perception's outputs are written; the state is as it was)
        x_m[i], y_m[i], yaw_rad[i], beta_rad[i], yaw_rate[i], s_m[i] = x, y, yaw, beta, yr, s_cur
        integral[i], delta_f[i], noise[i], wander[i] = integ, dl, nz, wd
        course_prev[i], cs[i, 0], cs[i, 1] = cprev, cs0, cs1
    if not perceive_now:
        healthy(x_m, y_m, yaw_rad, beta_rad, yaw_rate, delta_f, d_m, ok, True)
    return touched


# (the tests below are combined with ``&``, not ``and``: numba compiles a short-circuit chain
# in a function of arrays about twenty times slower, ~70 ns a vehicle; the results are equal)
@njit(cache=True, inline="always")
def _finite_one(i, x, y, yaw, beta, r, delta, other):
    """Whether vehicle i's pose, motion, steering and ``other[i]`` (d or s) are all finite."""
    return (math.isfinite(x[i]) & math.isfinite(y[i]) & math.isfinite(yaw[i]) & math.isfinite(beta[i])
            & math.isfinite(r[i]) & math.isfinite(delta[i]) & math.isfinite(other[i]))


@njit(cache=True, inline="always")
def _healthy_one(i, x, y, yaw, beta, r, delta, d):
    """Whether vehicle i's state is finite and sane (Fleet.healthy)."""
    return (_finite_one(i, x, y, yaw, beta, r, delta, d) & (abs(beta[i]) < SANE_BETA_RAD)
            & (abs(r[i]) < SANE_YAW_RATE_RADPS))


def _twin(fn, name):
    """``fn`` under another name (its own numba cache entry: the cache is keyed by name)."""
    twin = types.FunctionType(fn.__code__, fn.__globals__, name, fn.__defaults__, fn.__closure__)
    twin.__qualname__ = name
    twin.__doc__ = fn.__doc__
    return twin


#: the closed loop, one vehicle after the other (``prange`` is ``range`` here)
advance = njit(cache=True)(_twin(_advance, "advance"))
#: the same loop with the vehicles shared among numba's threads
advance_parallel = njit(cache=True, parallel=True)(_twin(_advance, "advance_parallel"))


@njit(cache=True)
def healthy(x, y, yaw, beta, r, delta, d, out, still=False):
    """Fleet.healthy in one pass: ``out[i]`` whether vehicle i's state is finite and sane (with
    ``still``: and ``out[i]`` was True)."""
    for i in range(x.shape[0]):
        was = out[i] if still else True
        out[i] = was & _healthy_one(i, x, y, yaw, beta, r, delta, d)


@njit(cache=True)
def _frame_many(G, off, n2, length, inv_ds, line, s, out):
    for i in range(s.shape[0]):
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = _frame(G, off, n2, length, inv_ds, line[i], s[i])


@njit(cache=True)
def _track_many(G, off, cnt, n2, length, inv_ds, ds, line, x, y, s_hint, out):
    for i in range(x.shape[0]):
        s, d, along = _project_near(G, off, n2, length, inv_ds, line[i], x[i], y[i], s_hint[i])
        if abs(along) > TRACK_TOLERANCE_M:
            s, d = _project_search(G, off, cnt, n2, length, inv_ds, ds, line[i], x[i], y[i], s_hint[i])
        out[0, i], out[1, i] = s, d


@njit(cache=True)
def _reanchor(G, off, cnt, n2, length, inv_ds, ds, sline, s_sumo, front_to_cg, line, s_m, x, y, yaw, max_shift,
              shift, d_front):
    for i in range(x.shape[0]):
        # the front bumper: frames.model_to_sumo's position (tested against it)
        fx = x[i] + front_to_cg[i] * math.cos(yaw[i])
        fy = y[i] + front_to_cg[i] * math.sin(yaw[i])
        if not (math.isfinite(fx) and math.isfinite(fy) and math.isfinite(s_sumo[i]) and math.isfinite(s_m[i])):
            shift[i] = d_front[i] = np.nan      # (a lookup at NaN would read out of range)
            continue
        s_f, d, along = _project_near(G, off, n2, length, inv_ds, sline[i], fx, fy, s_sumo[i])
        if abs(along) > TRACK_TOLERANCE_M:
            s_f, d = _project_search(G, off, cnt, n2, length, inv_ds, ds, sline[i], fx, fy, s_sumo[i])
        sh = s_sumo[i] - s_f
        shift[i], d_front[i] = sh, d
        if not (math.isfinite(sh) and abs(sh) <= max_shift):
            continue
        _, _, h, k, _ = _frame(G, off, n2, length, inv_ds, line[i], s_m[i])
        x[i] = x[i] + sh * math.cos(h)
        y[i] = y[i] + sh * math.sin(h)
        yaw[i] = yaw[i] + k * sh
        s_m[i] = s_m[i] + sh


@njit(cache=True)
def _paths_leaving_lane(G, off, n2, length, inv_ds, line, s_m, v, path_lead, p_off, p_cnt, path_grid, body_w,
                        margin, idx, cap, rows, dstar, inside):
    m = 0
    for r in range(idx.shape[0]):
        i = idx[r]
        s = s_m[i]
        d = path_grid[_path_index(s + path_lead[i] * v[r], inv_ds, p_off[i], p_cnt[i])]
        w = _frame(G, off, n2, length, inv_ds, line[i], s)[4]
        lim = max(0.5 * w - 0.5 * body_w[i] - margin[i], 0.0)
        if abs(d) > lim:
            rows[m], dstar[m], inside[m] = i, d, lim
            m += 1
        else:
            cap[i, 0], cap[i, 1] = -np.inf, np.inf
    return m


def paths_leaving_lane(lines, line, s_m, speed_mps, path_lead, path_off, path_cnt, path_grid, body_width_m,
                       edge_margin_m, idx, offset_cap_m):
    """Fleet.paths_leaving_lane in one compiled pass (same arithmetic as its numpy code):
    ``speed_mps`` and ``idx`` have one entry per vehicle asked, every other array one per
    vehicle of the fleet; ``offset_cap_m`` (N, 2) is written in place."""
    idx = _as(idx, np.shape(idx)[0], np.int64)
    k = idx.shape[0]
    rows, dstar, inside = np.empty(k, np.int64), np.empty(k), np.empty(k)
    m = _paths_leaving_lane(lines.grid_table, lines.offset, lines._n2, lines.length, lines._inv_ds, line, s_m,
                            _as(speed_mps, k, float), path_lead, path_off, path_cnt, path_grid, body_width_m,
                            edge_margin_m, idx, offset_cap_m, rows, dstar, inside)
    return rows[:m], dstar[:m], inside[:m]


@njit(cache=True)
def _off_lane(G, off, n2, length, inv_ds, line, s, d, min_m, max_m, out):
    m = 0
    for i in range(s.shape[0]):
        di = d[i]
        if not math.isfinite(di) or not math.isfinite(s[i]):
            out[m] = i
            m += 1
            continue
        lim = min(max(_frame(G, off, n2, length, inv_ds, line[i], s[i])[4], min_m), max_m)
        if not abs(di) < lim:
            out[m] = i
            m += 1
    return m


def off_lane(lines, line, s, d, min_m, max_m):
    """Positions k whose offset ``d[k]`` (m) is not finite or not below the lane's width at
    (``line[k]``, ``s[k]``), clipped to [``min_m``, ``max_m``] (m): the fronts that have left
    their lane (ints, ascending; usually none)."""
    n = np.shape(s)[0]
    out = np.empty(n, np.int64)
    m = _off_lane(lines.grid_table, lines.offset, lines._n2, lines.length, lines._inv_ds, _as(line, n, np.int64),
                  _as(s, n, float), _as(d, n, float), float(min_m), float(max_m), out)
    return out[:m]


def reanchor(lines, sline, s_sumo, front_to_cg, line, s_m, x, y, yaw, max_shift_m):
    """Move each vehicle along its line so its front bumper is at arc length ``s_sumo`` of line
    ``sline`` (where SUMO has it), keeping its offset and heading error; in place.

    The front bumper (``front_to_cg`` m ahead of the centre of gravity at (``x``, ``y``),
    heading ``yaw``) is projected on ``sline`` near ``s_sumo``; the shift is ``s_sumo`` less
    that arc length. The vehicle is translated by the shift along its own line ``line`` at its
    arc length ``s_m`` and turned by the line's curvature times the shift, and ``s_m`` grows by
    the shift. A vehicle whose shift is not finite or over ``max_shift_m`` is left as it is.
    ``s_m``, ``x``, ``y``, ``yaw`` must be contiguous float arrays of their own (written in
    place). Returns ``(shift, d_front)``: the shift (m) and the front's offset from ``sline``
    (m, left positive), shape (N,) each.
    """
    n = np.shape(x)[0]
    shift, d_front = np.empty(n), np.empty(n)
    _reanchor(lines.grid_table, lines.offset, lines.count, lines._n2, lines.length, lines._inv_ds,
              lines.spacing_m, _as(sline, n, np.int64), _as(s_sumo, n, float), _as(front_to_cg, n, float),
              _as(line, n, np.int64), s_m, x, y, yaw, float(max_shift_m), shift, d_front)
    return shift, d_front


def _as(a, n, dtype):
    """``a`` as a writable contiguous (n,) array of ``dtype`` (one compiled signature for all)."""
    a = np.asarray(a, dtype)
    if a.shape != (n,):
        a = np.broadcast_to(a, (n,))
    if not (a.flags.c_contiguous and a.flags.writeable):
        a = np.array(a, dtype)
    return a


def frame(lines, line, s):
    """``lines.frame(line, s)`` (x, y, heading, curvature, width) for 1-D arrays, compiled."""
    n = np.shape(s)[0]
    out = np.empty((5, n))
    _frame_many(lines.grid_table, lines.offset, lines._n2, lines.length, lines._inv_ds, _as(line, n, np.int64),
                _as(s, n, float), out)
    return out[0], out[1], out[2], out[3], out[4]


@njit(cache=True)
def _hinted_many(G, off, cnt, n2, length, inv_ds, ds, line, x, y, s_hint, window_m, out):
    for i in range(x.shape[0]):
        out[0, i], out[1, i] = _project_search(G, off, cnt, n2, length, inv_ds, ds, line[i], x[i], y[i], s_hint[i],
                                               window_m)


def project_hinted(lines, line, x, y, s_hint, window_m):
    """``lines.project(line, x, y, s_hint, window_m)`` (s, d) for 1-D arrays, compiled: the
    nearest point within ``window_m`` (m) of each hint, refined by two Newton steps."""
    n = np.shape(x)[0]
    out = np.empty((2, n))
    _hinted_many(lines.grid_table, lines.offset, lines.count, lines._n2, lines.length, lines._inv_ds,
                 lines.spacing_m, _as(line, n, np.int64), _as(x, n, float), _as(y, n, float), _as(s_hint, n, float),
                 float(window_m), out)
    return out[0], out[1]


def track(lines, line, x, y, s_hint):
    """``lines.project(line, x, y, s_hint, hint_is_close=True)`` (s, d) for 1-D arrays, compiled."""
    n = np.shape(x)[0]
    out = np.empty((2, n))
    _track_many(lines.grid_table, lines.offset, lines.count, lines._n2, lines.length, lines._inv_ds,
                lines.spacing_m, _as(line, n, np.int64), _as(x, n, float), _as(y, n, float), _as(s_hint, n, float),
                out)
    return out[0], out[1]
