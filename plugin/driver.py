"""The two-point PI driver (seed eq. 34 on both angle errors) and its preferred path.

Control law, per vehicle, front wheel angle delta_f (rad)::

    e_n = theta_n(t - tau) - theta_n*      e_f = theta_f(t - tau) - theta_f*
    u   = Kpn e_n + Kpf e_f + I + k_ff delta_ff(t - tau) + m(t)
    dI/dt = Kin e_n + Kif e_f              (anti-windup)
    T_N d(delta_f)/dt = u - delta_f        (neuromuscular lag; angle and rate limited)

This is the two-level structure of Donges (1978) that the seed cites: the two PI
controllers on the near and far angle errors are the compensatory level; ``delta_ff`` is
the anticipatory level, the steady-cornering steering ``(L + K v^2) kappa`` for the
curvature of the preferred path ``feedforward_time_s`` ahead (an internal model of the
car, gain ``k_ff``).

The integral of both PI controllers is held in one state ``I`` (the sum of the two
integrals), which gives the same output as two separate PI controllers but cannot drift
apart when the two errors cannot both vanish. With ``far_gain_i = 0`` this is the
Salvucci-Gray law (proportional on the far angle, PI on the near angle). The aim point
wanders: a slow random offset (``wander_std_m``, ``wander_time_s``) is added to the
preferred path. ``m(t)`` is coloured motor noise: white noise through a first-order filter with time constant
``noise_time_s``, scaled so its standard deviation at the steering wheel is
``noise_std_deg``, from a per-vehicle seeded random stream.

Desired angles come from the preferred path d*(s) (m, positive left), a lateral offset
built from the curves of the road ahead (:func:`preferred_offset`): swing out before a
bend, cut toward the apex, exit. The desired near and far angles are the angles of the
same near and far points seen from the *preferred pose* (on the path at the vehicle's s,
heading along it): ``theta* = theta(preferred pose)``. The driver keeps a share
``a = far_anticipation`` of the far angle as anticipation of the road ahead,
``theta_f* = (1 - a) theta_f(preferred pose)``, so ``e_f`` = path feedback + ``a theta_f``
(Salvucci's law is a = 1). Because the path is computed from the road geometry, a profile
drives any road.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass

import numpy as np

from .curves import find_curves
from .kernel_tables import (DP_ERROR_CLAMP, DP_INTEGRAL_LIMIT, DP_KIF_DT, DP_KIN_DT, DP_KPF, DP_KPN, DP_LAG_ALPHA,
                            DP_MAX_DELTA, DP_MAX_RATE, DP_NOISE_A, DP_NOISE_B, DP_RATIO, DP_WANDER_A, DP_WANDER_B,
                            DRIVER_PAR, DRIVER_STATE, DS_DELTA, DS_INTEGRAL, DS_NOISE, DS_WANDER, Column,
                            DriverTables, with_columns)
from .params import check_ranges, param


@dataclass(frozen=True)
class DriverParams:
    """Parameters of the two-point PI driver.

    Attributes
    ----------
    near_distance_m : float
        Distance of the near point ahead along the lane (m).
    far_preview_s : float
        Far preview time (s): the vanishing point (the far point on straights) lies
        ``far_preview_s * v`` ahead.
    near_gain_p : float
        Kpn, proportional gain on the near-angle error, front wheel angle per angle error
        (rad/rad).
    near_gain_i : float
        Kin, integral gain on the near-angle error (1/s).
    far_gain_p : float
        Kpf, proportional gain on the far-angle error (rad/rad).
    far_gain_i : float
        Kif, integral gain on the far-angle error (1/s).
    far_anticipation : float
        Share of the far angle used as anticipation of the road ahead (-): the desired
        far angle is ``(1 - far_anticipation)`` times the angle seen from the preferred
        pose. 1 is Salvucci's law (all of it drives the steering), 0 reacts to the far
        point only when the car leaves its path.
    feedforward_gain : float
        Gain of the anticipatory (open-loop) steering from the curvature of the path
        ahead (-): 1 is a perfect internal model of the car's steady cornering; less
        under-anticipates (the car runs wide and is corrected), more over-steers.
    feedforward_time_s : float
        How far ahead (in time) the curvature for the anticipatory steering is taken (s).
    integral_limit_deg : float
        Anti-windup clamp of the integral state, as front wheel angle (deg).
    integral_error_clamp_deg : float
        Angle errors are clamped to this size before they are integrated (deg); Salvucci
        clamps the near angle at 0.07 rad (4 deg), so large transients (a lane change) do
        not wind the integral up.
    reaction_delay_s : float
        Perception-to-action delay tau (s).
    neuromuscular_lag_s : float
        Time constant T_N of the first-order neuromuscular lag (s).
    noise_std_deg : float
        Standard deviation of the motor noise at the steering wheel (deg).
    noise_time_s : float
        Correlation time of the motor noise (s).
    wander_std_m : float
        Standard deviation of the slow wander of the driver's preferred lateral position
        (m): drivers do not perceive or correct small offsets, so where they aim drifts.
        Sets most of the SDLP on straights.
    wander_time_s : float
        Correlation time of that wander (s).
    perception_hz : float
        Rate at which the driver samples the near and far points (Hz).
    """

    near_distance_m: float = param(7.5, "m", 1.0, 40.0)
    far_preview_s: float = param(2.0, "s", 0.5, 8.0)
    near_gain_p: float = param(0.05, "rad/rad", 0.0, 5.0)
    near_gain_i: float = param(0.04, "1/s", 0.0, 10.0)
    far_gain_p: float = param(0.25, "rad/rad", 0.0, 5.0)
    far_gain_i: float = param(0.0, "1/s", 0.0, 10.0)
    far_anticipation: float = param(0.0, "-", 0.0, 2.0)
    feedforward_gain: float = param(1.0, "-", 0.0, 2.0)
    feedforward_time_s: float = param(0.4, "s", 0.0, 5.0)
    integral_limit_deg: float = param(20.0, "deg", 0.1, 45.0)
    integral_error_clamp_deg: float = param(4.0, "deg", 0.1, 90.0)
    reaction_delay_s: float = param(0.15, "s", 0.0, 1.0)
    neuromuscular_lag_s: float = param(0.10, "s", 0.0, 1.0)
    noise_std_deg: float = param(0.4, "deg", 0.0, 30.0)
    noise_time_s: float = param(0.3, "s", 0.01, 20.0)
    wander_std_m: float = param(0.07, "m", 0.0, 1.0)
    wander_time_s: float = param(4.0, "s", 0.1, 120.0)
    perception_hz: float = param(20.0, "Hz", 1.0, 100.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    def replace(self, **changes: float) -> "DriverParams":
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class PathParams:
    """Preferred-path model: how a driver places the car in and around curves.

    Offsets are toward the inside of the curve when positive. Each curve of the road
    (found from its curvature) contributes a smooth offset through key points: 0 at
    ``approach_m`` before the curve, ``-swing_m`` at a quarter of that before it, ``cut_m``
    from 25 % to 50 % of the curve (the apex), ``exit_m`` at 90 % and 0 at
    ``exit_length_m`` after it (quintic steps between key points, so the path's curvature
    is continuous). Cut, swing and exit scale with
    ``min(1, sqrt(reference_radius_m * |kappa|))`` (tighter curves are cut more, as
    preferred lateral acceleration grows with the square root of curvature). The offset
    is clipped so the body keeps ``edge_margin_m`` from the lane edges, or crosses a lane
    line by at most ``lane_line_crossing_m`` where an adjacent lane gives room.

    Attributes
    ----------
    cut_m : float
        Inside offset at the apex (m).
    swing_m : float
        Outward offset before the curve (m).
    exit_m : float
        Inside offset near the end of the curve (m); negative for a wide exit.
    exit_swing_m : float
        Outward offset after the curve (m), largest a quarter of ``exit_length_m`` after its
        end: with ``swing_m`` an out-in-out line (Spacek's swinging track).
    approach_m : float
        Distance before a curve at which the path starts to change (m).
    exit_length_m : float
        Distance after a curve over which the path returns to the centre (m).
    reference_radius_m : float
        Radius at and below which cut, swing and exit apply in full (m).
    edge_margin_m : float
        Clearance between the body and the lane edge the path keeps (m).
    lane_line_crossing_m : float
        How far the body may cross a lane line into an adjacent lane in the same direction
        (m); never beyond a road edge.
    lead_s : float
        Path preview (s): the driver aims for the preferred offset ``lead_s * v`` ahead.
        The anticipatory steering already makes up for the loop's lag, so 0 by default.
    """

    cut_m: float = param(0.8, "m", -2.0, 3.0)
    swing_m: float = param(0.0, "m", -2.0, 3.0)
    exit_m: float = param(0.4, "m", -3.0, 3.0)
    exit_swing_m: float = param(0.0, "m", -2.0, 3.0)
    approach_m: float = param(100.0, "m", 10.0, 1000.0)
    exit_length_m: float = param(80.0, "m", 10.0, 1000.0)
    reference_radius_m: float = param(600.0, "m", 10.0, 1e5)
    edge_margin_m: float = param(0.3, "m", -1.0, 2.0)
    lane_line_crossing_m: float = param(0.2, "m", 0.0, 2.0)
    lead_s: float = param(0.0, "s", 0.0, 10.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    def replace(self, **changes: float) -> "PathParams":
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


#: Total turn of a curve (rad, 20 deg) from which its preferred path has its full amplitude
#: (swing, cut, exit); bends turning less get proportionally less (smootherstep).
FULL_CUT_TURN_RAD = 0.35

#: Length scale (m, the standard deviation of a Gaussian) over which the preferred path is
#: smoothed after it is held within the lane's room (:func:`path_limits`): held there, a path
#: that cuts deeper than the room has corners, and the anticipatory steering, which reads the
#: path's curvature, would turn each into a steering pulse. At 12 m a path step of 1 m needs
#: at most about 1.5 m/s^2 more lateral acceleration at 30 m/s; a curve's keyframes, 25 m and
#: more apart, keep their shape.
PATH_SMOOTHING_M = 12.0


def smootherstep(t):
    """Quintic step 0 -> 1 on [0, 1] with zero first and second derivatives at both ends
    (so a path built from it has continuous curvature)."""
    t = np.clip(t, 0.0, 1.0)
    return t * t * t * (t * (6.0 * t - 15.0) + 10.0)


def _keyframe_curve(s, keys):
    """Quintic interpolation through (position, value) keys on a sorted grid ``s``, 0 outside
    (C2 continuous)."""
    out = np.zeros_like(s)
    for (s0, v0), (s1, v1) in zip(keys[:-1], keys[1:]):
        if s1 <= s0:
            continue
        # s is sorted: the points with s0 <= s < s1 are one slice
        a, b = np.searchsorted(s, [s0, s1], side="left")
        out[a:b] = v0 + (v1 - v0) * smootherstep((s[a:b] - s0) / (s1 - s0))
    return out


def in_lane_limit_m(width_m, body_width_m, edge_margin_m):
    """Largest lateral offset (m, either side) at which the body keeps ``edge_margin_m`` inside
    the edges of a lane of width ``width_m`` (negative when the lane is too narrow for that);
    array-friendly in all three arguments."""
    return 0.5 * np.asarray(width_m, float) - 0.5 * np.asarray(body_width_m, float) - edge_margin_m


def path_limits(width_m, path: PathParams, body_width_m: float = 1.8, left_clearance_m: float = 0.0,
                right_clearance_m: float = 0.0):
    """Lowest and highest lateral offset (m) the preferred path may take.

    The body keeps ``edge_margin_m`` inside the lane, and may cross a lane line by up to
    ``lane_line_crossing_m`` where there is room beyond it (an adjacent lane in the same
    direction).
    """
    base = in_lane_limit_m(width_m, body_width_m, path.edge_margin_m)
    upper = np.maximum(base + min(path.lane_line_crossing_m, left_clearance_m), 0.0)
    lower = -np.maximum(base + min(path.lane_line_crossing_m, right_clearance_m), 0.0)
    return lower, upper


def preferred_offset(s: np.ndarray, kappa: np.ndarray, width_m: np.ndarray, path: PathParams,
                     body_width_m: float = 1.8, left_clearance_m: float = 0.0,
                     right_clearance_m: float = 0.0) -> np.ndarray:
    """Preferred lateral offset d*(s) on a road grid (m, positive left).

    Parameters
    ----------
    s, kappa, width_m : ndarray, shape (M,)
        Arc-length grid (m), signed curvature (1/m) and lane width (m) of the line.
    path : PathParams
        The driver's preferred-path parameters.
    body_width_m : float
        Vehicle width (m), for the clearance to the lane edges.
    left_clearance_m, right_clearance_m : float
        Room beyond the lane's edges (m), see :func:`path_limits`.

    The sum of the curves' keyframes is held within :func:`path_limits`, then smoothed over
    :data:`PATH_SMOOTHING_M`: the path has no corners where it meets the limits.
    """
    d = np.zeros_like(s)
    for c in find_curves(s, kappa):
        a, b, sg = c.start_m, c.end_m, c.sign
        Lc = b - a
        scale = min(1.0, float(np.sqrt(path.reference_radius_m * abs(c.kappa))))
        # a slight bend (a few degrees, e.g. where imported lane shapes meet) is not cut as a
        # curve is: the path's amplitude grows with the bend's total turn up to FULL_CUT_TURN_RAD
        scale *= float(smootherstep(abs(c.kappa) * Lc / FULL_CUT_TURN_RAD))
        keys = [
            (a - path.approach_m, 0.0),
            (a - 0.25 * path.approach_m, -path.swing_m * scale),
            (a + 0.25 * Lc, path.cut_m * scale),
            (a + 0.50 * Lc, path.cut_m * scale),
            (a + 0.90 * Lc, path.exit_m * scale),
            (b + path.exit_length_m, 0.0),
        ]
        d += sg * _keyframe_curve(s, keys)
        if path.exit_swing_m:
            d -= sg * path.exit_swing_m * scale * _keyframe_curve(
                s, [(a + 0.90 * Lc, 0.0), (b + 0.25 * path.exit_length_m, 1.0), (b + path.exit_length_m, 0.0)])
    lower, upper = path_limits(width_m, path, body_width_m, left_clearance_m, right_clearance_m)
    d = np.minimum(np.maximum(d, lower), upper)
    if len(s) > 1:
        from scipy.ndimage import gaussian_filter1d
        ds = float(s[-1] - s[0]) / (len(s) - 1)
        d = gaussian_filter1d(d, PATH_SMOOTHING_M / ds, mode="nearest")
        # a mean of values within constant limits is within them; where the limits step
        # (a lane narrows) the smoothed path is held within them again
        d = np.minimum(np.maximum(d, lower), upper)
    return d


def vehicle_seed(seed: int, key: str) -> np.random.SeedSequence:
    """The seed sequence of one vehicle's random stream, from a run seed and a stable key."""
    return np.random.SeedSequence([int(seed) & 0xFFFFFFFF, zlib.crc32(key.encode("utf-8"))])


#: white-noise samples drawn per vehicle at a time (the stream is the same for any chunk size;
#: larger chunks mean fewer refills per SUMO step, 8 KB per vehicle at 512)
_NOISE_CHUNK = 512


@with_columns
class DriverArray:
    """Many two-point PI drivers stepped together at a fixed step ``dt_s``.

    Parameters
    ----------
    params : sequence of DriverParams
        One per vehicle.
    steering_ratio, max_steering_wheel_deg, max_steering_wheel_rate_degps : array, shape (N,)
        Vehicle steering properties.
    dt_s : float
        Step (s).
    seed : int
        Run seed.
    keys : sequence of str
        Stable per-vehicle keys (e.g. SUMO vehicle ids) naming each random stream.

    The state (``integral``, ``delta_f``, ``noise``, ``wander_m``) is one table, one row per
    vehicle (columns ``kernel_tables.DRIVER_STATE``), the per-vehicle constants derived from
    the parameters another (``kernel_tables.DRIVER_PAR``); the attributes are views of their
    columns (see :class:`~nlk.plugin.kernel_tables.Column`). ``P`` holds the parameters
    themselves, one array per field of :class:`DriverParams`.
    """

    integral = Column("_state", DS_INTEGRAL)
    delta_f = Column("_state", DS_DELTA)
    noise = Column("_state", DS_NOISE)
    wander_m = Column("_state", DS_WANDER)
    ratio = Column("_par", DP_RATIO)
    max_delta = Column("_par", DP_MAX_DELTA)
    max_rate = Column("_par", DP_MAX_RATE)
    lag_alpha = Column("_par", DP_LAG_ALPHA)
    noise_a = Column("_par", DP_NOISE_A)
    noise_b = Column("_par", DP_NOISE_B)
    wander_a = Column("_par", DP_WANDER_A)
    wander_b = Column("_par", DP_WANDER_B)
    integral_limit = Column("_par", DP_INTEGRAL_LIMIT)
    error_clamp = Column("_par", DP_ERROR_CLAMP)
    _kpn = Column("_par", DP_KPN)
    _kpf = Column("_par", DP_KPF)
    _kin_dt = Column("_par", DP_KIN_DT)
    _kif_dt = Column("_par", DP_KIF_DT)

    def __init__(self, params, steering_ratio, max_steering_wheel_deg, max_steering_wheel_rate_degps,
                 dt_s: float, seed: int, keys) -> None:
        self.params = list(params)
        n = len(self.params)
        self.n = n
        self.dt_s = float(dt_s)
        P = {f.name: np.array([getattr(p, f.name) for p in self.params], float)
             for f in dataclasses.fields(DriverParams)}
        self.P = P
        self._state = np.zeros((n, len(DRIVER_STATE)))
        self._par = np.zeros((n, len(DRIVER_PAR)))
        self._kpn, self._kpf = P["near_gain_p"], P["far_gain_p"]
        self._kin_dt, self._kif_dt = P["near_gain_i"] * self.dt_s, P["far_gain_i"] * self.dt_s
        self.ratio = np.asarray(steering_ratio, float)
        self.max_delta = np.deg2rad(np.asarray(max_steering_wheel_deg, float)) / self.ratio
        self.max_rate = np.deg2rad(np.asarray(max_steering_wheel_rate_degps, float)) / self.ratio * self.dt_s
        self.delay_steps = np.round(P["reaction_delay_s"] / self.dt_s).astype(int)
        self._buf_len = int(self.delay_steps.max(initial=0)) + 1
        # the delay line of each vehicle is contiguous (vehicle, step, input): one vehicle's
        # steps are read and written together
        self._buf = np.zeros((n, self._buf_len, 3))
        self._head = 0
        lag = P["neuromuscular_lag_s"]
        self.lag_alpha = np.where(lag > 0, 1.0 - np.exp(-self.dt_s / np.maximum(lag, 1e-12)), 1.0)
        a = np.exp(-self.dt_s / P["noise_time_s"])
        self.noise_a = a
        self.noise_b = np.sqrt(1.0 - a * a) * np.deg2rad(P["noise_std_deg"]) / self.ratio
        self.integral_limit = np.deg2rad(P["integral_limit_deg"])
        self.error_clamp = np.deg2rad(P["integral_error_clamp_deg"])
        self.keys = list(keys)
        self._rngs = [np.random.default_rng(vehicle_seed(seed, k)) for k in self.keys]
        self._chunk = np.zeros((n, _NOISE_CHUNK, 2))
        self._chunk_pos = np.full(n, _NOISE_CHUNK)
        self._cols = np.arange(n)
        aw = np.exp(-self.dt_s / P["wander_time_s"])
        self.wander_a = aw
        self.wander_b = np.sqrt(1.0 - aw * aw) * P["wander_std_m"]
        # start both noises in their stationary distributions
        w = self._white()
        self.noise = w[:, 0] * np.deg2rad(P["noise_std_deg"]) / self.ratio
        self.wander_m = w[:, 1] * P["wander_std_m"]

    def _white(self) -> np.ndarray:
        """The next two white-noise samples (motor, wander) of every vehicle's own stream, (N, 2)."""
        pos = self._chunk_pos
        if pos.max(initial=0) >= _NOISE_CHUNK:
            for i in np.flatnonzero(pos >= _NOISE_CHUNK):
                self._rngs[i].standard_normal(out=self._chunk[i])
                pos[i] = 0
        w = self._chunk[self._cols, pos]
        self._chunk_pos = pos + 1
        return w

    def white_plan(self, steps: int):
        """Take the next ``steps`` white-noise samples of every stream without copying them.

        Returns ``(pos, short, extra)``: vehicle i's samples are ``_chunk[i, pos[i] + k]``
        (k < steps) when ``short[i] < 0`` (those rows of ``_chunk`` are left as they are),
        else ``extra[short[i], k]`` (its chunk ran out on the way and was refilled; ``extra``
        has shape (M, steps, 2)). The stream positions advance by ``steps`` as after ``steps``
        calls of :meth:`_white`.
        """
        pos = self._chunk_pos.copy()
        need = (pos > _NOISE_CHUNK - steps).nonzero()[0]
        if not need.size:       # the usual case: every stream has the samples in its chunk
            self._chunk_pos += steps
            none = getattr(self, "_no_short", None)
            if none is None or none.shape != (self.n,):
                none = self._no_short = np.full(self.n, -1, dtype=np.int64)     # (only read)
            return pos, none, np.zeros((0, steps, 2))
        short = np.full(self.n, -1, dtype=np.int64)
        extra = np.zeros((len(need), steps, 2))
        for r, i in enumerate(need):
            got = max(_NOISE_CHUNK - int(pos[i]), 0)
            extra[r, :got] = self._chunk[i, _NOISE_CHUNK - got:]
            while got < steps:      # new chunks, as _white draws them when one runs out
                self._rngs[i].standard_normal(out=self._chunk[i])
                take = min(_NOISE_CHUNK, steps - got)
                extra[r, got:got + take] = self._chunk[i, :take]
                got += take
                self._chunk_pos[i] = take
            short[i] = r
        ok = short < 0
        self._chunk_pos[ok] = pos[ok] + steps
        return pos, short, extra

    def kernel_tables(self, steps: int, noise: bool = True) -> tuple:
        """The drivers' argument group of the compiled kernel for ``steps`` steps (a plain tuple,
        see :class:`~nlk.plugin.kernel_tables.DriverTables`): with ``noise``, the next ``steps``
        samples of every noise stream are taken (:meth:`white_plan`); without, none are (a
        perception step alone reads no noise)."""
        if noise:
            pos, short, extra = self.white_plan(steps)
        else:
            pos, short, extra = np.zeros(self.n, np.int64), np.full(self.n, -1, np.int64), np.zeros((0, 1, 2))
        return tuple(DriverTables(dstate=self._state, dpar=self._par, delay_steps=self.delay_steps, buf=self._buf,
                                  head=self._head, chunk=self._chunk, chunk_pos=pos, short=short, extra=extra))

    # per-vehicle arrays (first axis = vehicle) and lists, for take/concat
    _ARRAYS = ("_state", "_par", "delay_steps", "_chunk", "_chunk_pos")
    _LISTS = ("params", "keys", "_rngs")

    def _delay_line(self, length: int) -> np.ndarray:
        """The delay buffer rolled so that the newest entry is last, padded to ``length``."""
        rolled = np.roll(self._buf, -self._head, axis=1)
        if length > rolled.shape[1]:
            pad = np.repeat(rolled[:, :1], length - rolled.shape[1], axis=1)
            rolled = np.concatenate([pad, rolled], axis=1)
        return rolled

    def take(self, idx) -> "DriverArray":
        """A new DriverArray with the state of vehicles ``idx`` (in that order)."""
        idx = np.asarray(idx, int)
        out = object.__new__(DriverArray)
        out.dt_s = self.dt_s
        out.n = len(idx)
        out.P = {k: v[idx] for k, v in self.P.items()}
        for name in self._ARRAYS:       # (indexing with an index array copies)
            setattr(out, name, getattr(self, name)[idx])
        rows = idx.tolist()
        for name in self._LISTS:
            items = getattr(self, name)
            setattr(out, name, [items[i] for i in rows])
        out._buf_len = self._buf_len
        out._buf = self._buf[idx]       # the rows of idx, the head shared as before
        out._head = self._head
        out._cols = np.arange(out.n)
        return out

    @staticmethod
    def concat(a: "DriverArray", b: "DriverArray") -> "DriverArray":
        """One DriverArray holding the vehicles of ``a`` then ``b``."""
        out = object.__new__(DriverArray)
        out.dt_s = a.dt_s
        out.n = a.n + b.n
        out.P = {k: np.concatenate([a.P[k], b.P[k]]) for k in a.P}
        for name in DriverArray._ARRAYS:
            setattr(out, name, np.concatenate([getattr(a, name), getattr(b, name)]))
        for name in DriverArray._LISTS:
            setattr(out, name, list(getattr(a, name)) + list(getattr(b, name)))
        out._buf_len = max(a._buf_len, b._buf_len)
        out._buf = np.concatenate([a._delay_line(out._buf_len), b._delay_line(out._buf_len)], axis=0)
        out._head = 0
        out._cols = np.arange(out.n)
        return out

    def prime(self, inputs: np.ndarray) -> None:
        """Fill the delay line with (e_near, e_far, feedforward), shape (N, 3), e.g. at start."""
        self._buf[:] = inputs[:, None]

    def set_steering(self, delta_f_rad, integral=None) -> None:
        """Initialise the steering state (front wheel angle, rad) and the integral."""
        self.delta_f = delta_f_rad
        self.integral = self.delta_f if integral is None else integral

    def output_shortfall(self, delta_f_rad) -> np.ndarray:
        """How much more PI output (rad, shape (N,)) the last step needed for the front wheel
        to reach ``delta_f_rad`` through the neuromuscular lag from where it started (it now
        stands at :attr:`delta_f`); rate and angle limits aside."""
        return (np.asarray(delta_f_rad, float) - self.delta_f) / self.lag_alpha

    def shift_integral(self, d_rad) -> None:
        """Add ``d_rad`` (rad, shape (N,) or scalar) to the integral, within its limits."""
        self.integral = np.clip(self.integral + d_rad, -self.integral_limit, self.integral_limit)

    def step(self, e_near: np.ndarray, e_far: np.ndarray, feedforward: np.ndarray, hold=None) -> np.ndarray:
        """One step: push the current inputs, act on the delayed ones.

        Parameters
        ----------
        e_near, e_far : ndarray, shape (N,)
            Near and far angle errors (rad).
        feedforward : ndarray, shape (N,)
            Anticipatory front wheel angle (rad).
        hold : ndarray of bool, shape (N,), optional
            Drivers not attending: their steering wheel and integral stay as they are.

        Returns
        -------
        ndarray, shape (N,)
            Front wheel angles (rad).
        """
        buf = self._buf
        head = self._head
        buf[:, head, 0] = e_near
        buf[:, head, 1] = e_far
        buf[:, head, 2] = feedforward
        delayed = buf[self._cols, (head - self.delay_steps) % self._buf_len]
        en, ef, ff = delayed[:, 0], delayed[:, 1], delayed[:, 2]
        self._head = (head + 1) % self._buf_len
        w = self._white()
        self.noise = self.noise_a * self.noise + self.noise_b * w[:, 0]
        self.wander_m = self.wander_a * self.wander_m + self.wander_b * w[:, 1]
        c = self.error_clamp
        di = (self._kin_dt * np.minimum(np.maximum(en, -c), c)
              + self._kif_dt * np.minimum(np.maximum(ef, -c), c))
        integral_before = self.integral.copy()     # (a view of the state, written below)
        at_limit = np.abs(self.delta_f) >= self.max_delta
        if at_limit.any():
            # anti-windup: do not integrate further into a saturated steering angle
            di = np.where(at_limit & (np.sign(di) == np.sign(self.delta_f)), 0.0, di)
        lim = self.integral_limit
        self.integral = np.minimum(np.maximum(self.integral + di, -lim), lim)
        u = self._kpn * en + self._kpf * ef + self.integral + ff + self.noise
        rate = self.max_rate
        step = np.minimum(np.maximum(self.lag_alpha * (u - self.delta_f), -rate), rate)
        new = np.minimum(np.maximum(self.delta_f + step, -self.max_delta), self.max_delta)
        if hold is not None and hold.any():
            new = np.where(hold, self.delta_f, new)
            self.integral = np.where(hold, integral_before, self.integral)
        self.delta_f = new
        return new

    @property
    def steering_wheel_deg(self) -> np.ndarray:
        """Steering wheel angles (deg, positive left)."""
        return np.rad2deg(self.delta_f * self.ratio)
