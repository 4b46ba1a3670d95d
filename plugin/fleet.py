"""The closed loop of road, perception, driver and vehicle for many vehicles at once.

:class:`Fleet` is the one model core used everywhere: the offline simulator steps it over
a reference line, the SUMO controller steps it between SUMO steps, and calibration
simulates it over a log's road. Every per-vehicle quantity is an array; one
:meth:`Fleet.step` advances all vehicles by ``dt_s`` (100 Hz by default) with array
operations only. No SUMO module is imported here.
"""

from __future__ import annotations

import threading
from typing import NamedTuple, Sequence

import numpy as np

from .driver import DriverArray, in_lane_limit_m, smootherstep
from .kernel_tables import (ANGLE_FIELDS, FF_INATTENTIVE, FI_EVERY, FI_LINE, FI_PATH_CNT, FI_PATH_OFF, FLEET_FLAGS,
                            FLEET_INTS, FLEET_PAR, FLEET_STATE, FP_ANTICIPATION, FP_CAP_LOW, FP_EDGE_MARGIN,
                            FP_EXTRA_FROM, FP_EXTRA_LEN, FP_EXTRA_S0, FP_FF_GAIN, FP_FF_TIME, FP_LEAD, FP_NEAR,
                            FP_NOISE_NEAR, FP_PREVIEW, FP_WHEELBASE, FS_D, FS_DESIRED, FS_E_FAR, FS_E_NEAR, FS_FF,
                            FS_S, Column, FleetTables, with_columns)
from .paths import FF_SPAN_M, PathTable
from .perception import Angles, perceive, wrap_angle
from .profiles import Profile, load_profile
from .road import RoadLines
from .vehicle import VehicleFleet, VehicleParams, healthy_numpy, lateral_matrices


_KERNEL_LOCK = threading.Lock()
#: no rows (the kernel's ``rows`` when every vehicle steps; empty, so nothing can change it)
_NO_ROWS = np.zeros(0, np.int64)

#: The implementations of :meth:`Fleet.step` (see the ``kernel`` parameter).
KERNELS = ("compiled", "numpy")

#: Half width of the search around an ``s_hint`` of :meth:`Fleet.change_line` (m): a
#: distance along parallel lanes differs by at most the lane spacing times the turn angle.
HINT_WINDOW_M = 50.0
#: Shortest distance (m) over which a lane change (or the easing of a take-over) moves the aim
#: across: at walking pace a person still steers across over some car lengths, not within one
#: (a 6 s change at 0.6 m/s would be 3.6 m, a swerve at full lock).
MIN_RAMP_M = 15.0
#: Below this share of a ramp left (1 - smootherstep) a cap change ends the ramp instead of
#: being folded into it (:meth:`Fleet.keep_aim_through_caps`).
RAMP_LEFT_MIN = 0.05


def _rows_kept(n: int, removed) -> np.ndarray:
    """The rows 0..n-1 not in ``removed`` (ascending ints; as ``np.setdiff1d``, without its sort)."""
    keep = np.ones(n, bool)
    keep[np.asarray(removed, int)] = False
    return keep.nonzero()[0]


class HeldState(NamedTuple):
    """The moving state of some vehicles of a :class:`Fleet` (:meth:`Fleet.held_state`)."""

    idx: np.ndarray
    fleet: np.ndarray
    speed: np.ndarray
    driver: np.ndarray
    vehicle: np.ndarray
    table: np.ndarray | None
    angles: dict | None


@with_columns
class Fleet:
    """Many NLK-steered vehicles on reference lines.

    Parameters
    ----------
    lines : RoadLines
        Reference lines (lane centre lines) the vehicles keep.
    profiles : sequence of Profile or str
        One driver profile per vehicle (built-in names or JSON paths are loaded).
    line_ids : sequence of int
        The line each vehicle keeps.
    keys : sequence of str, optional
        Stable vehicle keys (e.g. SUMO ids) naming each vehicle's random stream; default
        ``"0", "1", ...``. The same key and seed give the same noise whatever the fleet.
    vehicle : VehicleParams or sequence of VehicleParams, optional
        Base vehicle (default: the seed's Table 2.2); profiles may override fields. A sequence
        gives each vehicle its own, as they are (e.g. its profile's vehicle with SUMO's body).
    seed : int
        Run seed.
    dt_s : float
        Internal step (s), 0.01 by default (100 Hz).
    kernel : {"compiled", "numpy"}
        How :meth:`step` is computed: ``"compiled"`` (default) runs perception, driver and
        vehicle of every vehicle as one compiled loop (:mod:`nlk.plugin.kernel`, numba);
        ``"numpy"`` runs the reference array code of :mod:`nlk.plugin.perception`,
        :mod:`nlk.plugin.driver` and :mod:`nlk.plugin.vehicle`. Both give the same numbers
        (to rounding, tested); the compiled one is 3-10 times faster (``nlk bench core``);
        ``NLK_THREADS`` sets its threads (:mod:`nlk.plugin.kernel`).

    The per-vehicle quantities are columns of tables, one row per vehicle (``kernel_tables``);
    the attributes below are views of them (:class:`~nlk.plugin.kernel_tables.Column`). Set
    between steps: ``inattentive`` (drivers not attending hold their steering),
    ``perception_noise_rad`` (N, 2: errors added to the perceived near and far angles, rad)
    and ``offset_cap_m`` (N, 2: bounds on the preferred path's offset, m; (-inf, inf) leaves
    the path's own limits; the SUMO adapter keeps a path from cutting into an occupied lane).
    """

    s_m = Column("_state", FS_S)
    d_m = Column("_state", FS_D)
    e_near = Column("_state", FS_E_NEAR)
    e_far = Column("_state", FS_E_FAR)
    feedforward = Column("_state", FS_FF)
    desired_offset_m = Column("_state", FS_DESIRED)
    near_distance = Column("_par", FP_NEAR)
    far_preview = Column("_par", FP_PREVIEW)
    far_anticipation = Column("_par", FP_ANTICIPATION)
    _path_lead = Column("_par", FP_LEAD)
    _ff_time = Column("_par", FP_FF_TIME)
    _ff_gain = Column("_par", FP_FF_GAIN)
    #: steady cornering: delta = (L + K v^2) kappa; L (m) and K (rad s^2/m) per vehicle
    _steer_gain = Column("_par", FP_WHEELBASE, 2)
    _edge_margin = Column("_par", FP_EDGE_MARGIN)
    perception_noise_rad = Column("_par", FP_NOISE_NEAR, 2)
    offset_cap_m = Column("_par", FP_CAP_LOW, 2)
    #: the lane-change ramp: the offset it removes (m), where it starts (m) and its length (m)
    _extra_from = Column("_par", FP_EXTRA_FROM)
    _extra_s0 = Column("_par", FP_EXTRA_S0)
    _extra_len = Column("_par", FP_EXTRA_LEN)
    line = Column("_ints", FI_LINE)
    perception_every = Column("_ints", FI_EVERY)
    _path_off = Column("_ints", FI_PATH_OFF)
    _path_cnt = Column("_ints", FI_PATH_CNT)
    inattentive = Column("_flags", FF_INATTENTIVE)

    def __init__(self, lines: RoadLines, profiles: Sequence[Profile | str], line_ids: Sequence[int],
                 keys: Sequence[str] | None = None, vehicle: VehicleParams | Sequence[VehicleParams] | None = None,
                 seed: int = 0, dt_s: float = 0.01, kernel: str = "compiled") -> None:
        if kernel not in KERNELS:
            raise ValueError(f"Fleet: kernel must be one of {', '.join(map(repr, KERNELS))}, got {kernel!r}")
        self.kernel = kernel
        if kernel == "compiled":
            from . import kernel as _kernel
            _kernel.threads()           # a bad NLK_THREADS is refused here, not mid-run
            _kernel.check_cache()
        self.lines = lines
        self.profiles = [load_profile(p) for p in profiles]
        n = len(self.profiles)
        self.n = n
        self._state = np.zeros((n, len(FLEET_STATE)))
        self._par = np.zeros((n, len(FLEET_PAR)))
        self._ints = np.zeros((n, len(FLEET_INTS)), np.int64)
        self._flags = np.zeros((n, len(FLEET_FLAGS)), bool)
        self.line = np.asarray(line_ids, dtype=int).reshape(n)
        self.keys = [str(i) for i in range(n)] if keys is None else [str(k) for k in keys]
        self.dt_s = float(dt_s)
        self.seed = int(seed)
        if vehicle is None or isinstance(vehicle, VehicleParams):
            self.vehicle_params = [p.vehicle(vehicle) for p in self.profiles]
        else:       # each vehicle its own (its profile's overrides not applied)
            self.vehicle_params = list(vehicle)
            if len(self.vehicle_params) != n:
                raise ValueError(f"Fleet: {len(self.vehicle_params)} vehicles' parameters for {n} vehicles")
        self.vehicle = VehicleFleet(self.vehicle_params, n, dt_s)
        vp = self.vehicle_params
        self.driver = DriverArray([p.driver for p in self.profiles],
                                  [v.steering_ratio for v in vp],
                                  [v.max_steering_wheel_deg for v in vp],
                                  [v.max_steering_wheel_rate_degps for v in vp],
                                  dt_s, seed, self.keys)
        P = self.driver.P
        self.near_distance = P["near_distance_m"]
        self.far_preview = P["far_preview_s"]
        self.far_anticipation = P["far_anticipation"]
        self._path_lead = [p.path.lead_s for p in self.profiles]
        self._edge_margin = [p.path.edge_margin_m for p in self.profiles]
        self._ff_gain = P["feedforward_gain"]
        self._ff_time = P["feedforward_time_s"]
        self._steer_gain = np.array([[v.wheelbase_m, v.understeer_gradient] for v in self.vehicle_params]).reshape(n, 2)
        self.perception_every = np.maximum(np.round(1.0 / (P["perception_hz"] * dt_s)).astype(int), 1)
        pe = self.perception_every
        self._uniform_every = int(pe[0]) if n and np.all(pe == pe[0]) else 0
        self._all = np.arange(n)
        self._ok = np.ones(n, bool)         # the kernel's health output (reused between calls)
        self._paths = PathTable(lines)
        self._assign_paths(np.arange(n))
        self.step_count = 0
        self.offset_cap_m = (-np.inf, np.inf)
        self._extra_len = 1.0
        self.angles: Angles | None = None
        self._speed = np.zeros(n)
        self._tracked = False

    # ------------------------------------------------------------------ preferred paths
    def _assign_paths(self, idx: np.ndarray) -> None:
        """Look up (or compute) the preferred-path rows for vehicles ``idx``."""
        for i in idx:
            self._path_off[i], self._path_cnt[i] = self._paths.rows(self.line[i], self.profiles[i].path,
                                                                    self.vehicle_params[i].width_m)

    def _path_index(self, s_m, idx):
        idx = slice(None) if idx is None else idx
        return self._paths.index(s_m, self._path_off[idx], self._path_cnt[idx])

    def in_lane_limit_m(self, width_m, idx) -> np.ndarray:
        """Largest offset (m, >= 0) at which vehicles ``idx`` keep their path's edge margin
        inside lanes of width ``width_m`` (see :func:`nlk.plugin.driver.in_lane_limit_m`)."""
        return np.maximum(in_lane_limit_m(width_m, self.vehicle._p["width_m"][idx], self._edge_margin[idx]), 0.0)

    def preferred_offset_at(self, s_m, idx=None) -> np.ndarray:
        """Preferred offset d* (m) of vehicles ``idx`` (default all) at arc lengths ``s_m``."""
        return self._paths.dstar[self._path_index(s_m, idx)]

    def preferred_offset_ahead(self, idx, speed_mps) -> np.ndarray:
        """Preferred offset d* (m) of vehicles ``idx`` where their path preview looks now (the
        path lead ahead at speeds ``speed_mps``)."""
        return self.preferred_offset_at(self.s_m[idx] + self._path_lead[idx] * speed_mps, idx)

    def _aim_offset(self, s_m, idx, wander) -> np.ndarray:
        """Preferred offset plus wander, within the path's limits and the vehicles' offset
        caps, plus any lane change (m)."""
        j = self._path_index(s_m, idx)
        cap = self.offset_cap_m if idx is None else self.offset_cap_m[idx]
        lo = np.maximum(self._paths.lower[j], cap[:, 0])
        hi = np.minimum(self._paths.upper[j], cap[:, 1])
        d = np.minimum(np.maximum(self._paths.dstar[j] + wander, lo), hi)
        return d + self.extra_offset_at(s_m, idx)

    # ------------------------------------------------------------------ state
    def place(self, s_m, d_m=0.0, dpsi_rad=0.0, speed_mps=30.0, yaw_rate_radps=None,
              steering_rad=None, ease_s=None) -> None:
        """Put every vehicle at Frenet (s, d) with heading error dpsi.

        Without ``yaw_rate_radps`` and ``steering_rad`` the vehicles start in the steady state
        of their profile on the path they drive: the lateral state (sideslip, yaw rate) and the
        front wheel angle of steady cornering on the preferred path's curvature at s, the course
        (heading plus sideslip) along the line turned by dpsi. With them (a recorded state, rad/s
        and front wheel rad, shape (N,) or scalar) the vehicle starts with that yaw rate and
        wheel angle, and the sideslip that the fast sideslip mode settles to for them. The
        integral is set so that the driver's PI output is that wheel angle, the neuromuscular
        lag is at rest there, and the delay line holds the current angle errors.

        ``ease_s`` (s): the driver's aim starts where the vehicle is and eases to its preferred
        offset over that time at its speed (as after a lane change, :meth:`change_line`), so a
        vehicle placed off its preferred offset (a SUMO vehicle taken over at SUMO's lateral
        position) starts in that steady state too, its errors those of a driver on its path.
        """
        if ease_s is not None:
            s = np.broadcast_to(np.asarray(s_m, float), (self.n,))
            v = np.broadcast_to(np.asarray(speed_mps, float), (self.n,))
            self._extra_from = 0.0
            aim = self._aim_offset(s, None, self.driver.wander_m)
            self._extra_from = np.broadcast_to(np.asarray(d_m, float), (self.n,)) - aim
            self._extra_s0 = s + self._path_lead * v
            self._extra_len = np.maximum(float(ease_s) * v, MIN_RAMP_M)
        delta = self.set_state(s_m, d_m, dpsi_rad, speed_mps, yaw_rate_radps, steering_rad)
        self._tracked = False
        self._perceive(np.arange(self.n), self._speed)
        self._tracked = True
        P = self.driver.P
        self.driver.prime(np.column_stack([self.e_near, self.e_far, self.feedforward]))
        self.driver.set_steering(delta, delta - P["near_gain_p"] * self.e_near - P["far_gain_p"] * self.e_far
                                 - self.feedforward)
        self.step_count = 0

    def set_state(self, s_m, d_m, dpsi_rad, speed_mps, yaw_rate_radps=None, steering_rad=None) -> np.ndarray:
        """Set the vehicles' pose and lateral state as :meth:`place` does (without a recorded
        state: steady cornering on the preferred path's curvature at s, the course along the
        line turned by dpsi), and nothing of the driver but its front wheel angle when
        ``steering_rad`` is given (rad).

        Between steps this forces the vehicles along a recorded trajectory while their
        drivers perceive, delay and integrate as usual (a warm-up before a free run).
        Returns the front wheel angles (rad, shape (N,)) of the state set.
        """
        n = self.n
        s = np.broadcast_to(np.asarray(s_m, float), (n,)).copy()
        d = np.broadcast_to(np.asarray(d_m, float), (n,)).copy()
        v = np.broadcast_to(np.asarray(speed_mps, float), (n,)).copy()
        x, y = self.lines.point_at(self.line, s, d)
        yaw = self.lines.heading_at(self.line, s) + np.asarray(dpsi_rad, float)
        # the curvature of the path driven: the preferred path's (the line's and the offset's)
        kap = self._paths.kappa[self._path_index(s, None)]
        vk = np.maximum(v, [p.kinematic_speed_mps for p in self.vehicle_params])
        A, B = lateral_matrices(self.vehicle._p, vk)
        a11, a12, a21, a22 = A[:, 0, 0], A[:, 0, 1], A[:, 1, 0], A[:, 1, 1]
        b1, b2 = B[:, 0], B[:, 1]
        if (yaw_rate_radps is None) != (steering_rad is None):
            raise ValueError("Fleet.place/set_state: give both yaw_rate_radps and steering_rad, or neither")
        if yaw_rate_radps is None:
            r = vk * kap
            # steady state: A [beta, r] + B delta = 0 with r = v kappa, solved for beta, delta
            det = a11 * b2 - b1 * a21
            beta = (b1 * a22 - a12 * b2) * r / det
            delta = (a21 * a12 - a11 * a22) * r / det
            yaw = yaw - beta        # the course (yaw plus sideslip) along the path
        else:
            r = np.broadcast_to(np.asarray(yaw_rate_radps, float), (n,)).copy()
            delta = np.broadcast_to(np.asarray(steering_rad, float), (n,)).copy()
            # d(beta)/dt = 0 for this r and delta (the sideslip mode is the fast one)
            beta = -(a12 * r + b1 * delta) / a11
            self.driver.delta_f = delta.copy()
        self.vehicle.set_pose(x, y, yaw, beta, r)
        self.s_m, self.d_m = s, d
        self._speed = v
        return delta

    def change_line(self, idx, new_line_ids, duration_s: float = 6.0, s_hint=None) -> None:
        """Switch vehicles to other lines (a lane change) and steer over smoothly.

        The offset relative to the new line is carried into the preferred path and removed
        over ``duration_s`` at the current speed (at least :data:`MIN_RAMP_M` of road), so the
        driver steers across as a person would instead of jumping to the new lane centre. ``s_hint`` (m on the new lines, within
        ``HINT_WINDOW_M`` of the truth), when known, saves the global search for the vehicles'
        positions.
        """
        idx = np.atleast_1d(np.asarray(idx, int))
        self.line[idx] = np.asarray(new_line_ids, int)
        x, y = self.vehicle.x_m[idx], self.vehicle.y_m[idx]
        if s_hint is not None and self.kernel == "compiled":
            from . import kernel

            s, d = kernel.project_hinted(self.lines, self.line[idx], x, y, s_hint, HINT_WINDOW_M)
        else:
            s, d = self.lines.project(self.line[idx], x, y, s_hint=s_hint, window_m=HINT_WINDOW_M)
        self.s_m[idx], self.d_m[idx] = s, d
        self._assign_paths(idx)
        # the offset to remove, as a function of distance along the new line (so the
        # driver's path preview sees the lane change coming)
        self._extra_from[idx] = d - self.preferred_offset_at(s, idx)
        # the ramp starts where the driver's path preview looks now, so all of it is seen
        self._extra_s0[idx] = s + self._path_lead[idx] * self._speed[idx]
        self._extra_len[idx] = np.maximum(float(duration_s) * self._speed[idx], MIN_RAMP_M)
        if self.kernel == "compiled" and self.angles is not None:
            self._perceive_compiled(idx)
        else:
            self._perceive(idx, self._speed[idx])

    def switch_line(self, idx, new_line_ids) -> None:
        """Re-reference vehicles to other lines of the SAME lane (e.g. a line extended
        further ahead): position, offset and behaviour are kept, only s is re-measured."""
        idx = np.atleast_1d(np.asarray(idx, int))
        s_old = self.s_m[idx].copy()
        self.line[idx] = np.asarray(new_line_ids, int)
        s, d = self.lines.project(self.line[idx], self.vehicle.x_m[idx], self.vehicle.y_m[idx])
        self.s_m[idx], self.d_m[idx] = s, d
        self._extra_s0[idx] += s - s_old
        self._assign_paths(idx)

    def _preview_s(self, idx) -> np.ndarray:
        """Arc length (m) where the path preview of vehicles ``idx`` looks now."""
        return self.s_m[idx] + self._path_lead[idx] * self._speed[idx]

    def aim_now_m(self, idx) -> np.ndarray:
        """The aim (m) of vehicles ``idx`` where their path preview looks now: preferred offset
        plus wander, within the path's limits and the offset caps, plus any remaining ramp."""
        idx = np.asarray(idx, int)
        return self._aim_offset(self._preview_s(idx), idx, self.driver.wander_m[idx])

    def keep_aim_through_caps(self, idx, before_m) -> None:
        """Vehicles ``idx`` easing to their path (a ramp left from a take-over, :meth:`place`
        with ``ease_s``) whose offset caps just changed keep the aim they had (``before_m``,
        their :meth:`aim_now_m` before the change) and ease from it to the new one over what
        is left of the ramp; without this the ramp, measured from the path as it was capped
        then, would jump by the change. Vehicles with no ramp left step to the new aim, as
        for any change of their caps."""
        idx = np.asarray(idx, int)
        if not idx.size or not self._extra_from[idx].any():
            return
        left = 1.0 - smootherstep((self._preview_s(idx) - self._extra_s0[idx]) / self._extra_len[idx])
        jump = self.aim_now_m(idx) - np.asarray(before_m, float)
        easing = (self._extra_from[idx] != 0.0) & (np.abs(jump) > 1e-9)
        fold = easing & (left > RAMP_LEFT_MIN)
        self._extra_from[idx[fold]] -= jump[fold] / left[fold]
        self._extra_from[idx[easing & ~fold]] = 0.0

    def extra_offset_at(self, s_m, idx=None) -> np.ndarray:
        """The remaining lane-change offset (m) of vehicles ``idx`` at arc lengths ``s_m``."""
        idx = slice(None) if idx is None else idx
        if not self._extra_from.any():
            return 0.0
        u = (np.asarray(s_m) - self._extra_s0[idx]) / self._extra_len[idx]
        return self._extra_from[idx] * (1.0 - smootherstep(u))

    def ramp_time_left_s(self, idx, fraction: float = 0.5) -> np.ndarray:
        """Time (s, at the current speeds, >= 0) until vehicles ``idx`` reach ``fraction`` of
        their lane-change ramp (0.5: the middle, where a change between equal lanes crosses
        the lane line); 0 for vehicles without a ramp."""
        idx = np.atleast_1d(np.asarray(idx, int))
        s_at = self._extra_s0[idx] + float(fraction) * self._extra_len[idx]
        left = (s_at - self.s_m[idx]) / np.maximum(self._speed[idx], 1.0)
        return np.where(self._extra_from[idx] != 0.0, np.maximum(left, 0.0), 0.0)

    # ------------------------------------------------------------------ membership
    _ARRAYS = ("_state", "_par", "_ints", "_flags", "_speed")
    _LISTS = ("profiles", "keys", "vehicle_params")

    def _refresh(self, keep=None) -> None:
        """Per-fleet derived state after a membership change; ``keep`` (the rows kept by
        :meth:`remove`) keeps the vehicles' path assignments instead of looking them up."""
        n = self.n
        pe = self.perception_every
        self._uniform_every = int(pe[0]) if n and np.all(pe == pe[0]) else 0
        self._all = np.arange(n)
        self._ok = np.ones(n, bool)
        if keep is None:
            self._assign_paths(self._all)

    def remove(self, idx) -> None:
        """Drop vehicles ``idx`` from the fleet (the others keep their state and order)."""
        keep = _rows_kept(self.n, idx)
        for name in self._ARRAYS:       # (indexing with an index array copies)
            setattr(self, name, getattr(self, name)[keep])
        rows = keep.tolist()
        for name in self._LISTS:
            items = getattr(self, name)
            setattr(self, name, [items[i] for i in rows])
        self.vehicle = self.vehicle.take(keep)
        self.driver = self.driver.take(keep)
        if self.angles is not None and self.angles is getattr(self, "_ang_view", None):
            self._angle_table(self._ang[keep])     # the kernel's table, its rows kept
        elif self.angles is not None:
            self.angles = Angles(**{k: v[keep] for k, v in vars(self.angles).items()})
        self.n = len(keep)
        self._refresh(keep)

    def extend(self, other: "Fleet") -> None:
        """Append the vehicles of ``other`` (same lines and dt, already placed)."""
        if other.lines is not self.lines or other.dt_s != self.dt_s:
            raise ValueError("Fleet.extend: fleets must share their RoadLines and dt_s")
        for name in self._ARRAYS:
            setattr(self, name, np.concatenate([getattr(self, name), getattr(other, name)]))
        for name in self._LISTS:
            setattr(self, name, list(getattr(self, name)) + list(getattr(other, name)))
        self.vehicle = VehicleFleet.concat(self.vehicle, other.vehicle)
        self.driver = DriverArray.concat(self.driver, other.driver)
        if self.angles is not None and other.angles is not None:
            self.angles = Angles(**{k: np.concatenate([v, getattr(other.angles, k)])
                                    for k, v in vars(self.angles).items()})
        else:
            self.angles = other.angles if self.n == 0 else self.angles
        self.n += other.n
        self._refresh()

    def _perceive(self, idx: np.ndarray, v: np.ndarray) -> None:
        veh = self.vehicle
        if len(idx) == self.n:
            a = perceive(self.lines, self.line, veh.x_m, veh.y_m, veh.yaw_rad, v, self.near_distance,
                         self.far_preview, s_hint=self.s_m, hint_is_close=self._tracked)
        else:
            a = perceive(self.lines, self.line[idx], veh.x_m[idx], veh.y_m[idx], veh.yaw_rad[idx], v,
                         self.near_distance[idx], self.far_preview[idx], s_hint=self.s_m[idx],
                         hint_is_close=self._tracked)
        self.s_m[idx], self.d_m[idx] = a.s_m, a.d_m
        Dn = self.near_distance[idx]
        full = len(idx) == self.n
        # the preferred pose: on the preferred path at s, heading along it
        lead = (self._path_lead if full else self._path_lead[idx]) * v
        s_here, s_near = a.s_m + lead, a.s_m + lead + Dn
        wander = self.driver.wander_m if full else self.driver.wander_m[idx]
        px, py, h = a.ref_x_m, a.ref_y_m, a.ref_heading_rad
        # the aim point wanders, within the path's clearance to the lane edges
        d_here = self._aim_offset(s_here, idx, wander)
        d_near = self._aim_offset(s_near, idx, wander)
        yaw_p = h + np.arctan2(d_near - d_here, Dn)
        px, py = px - d_here * np.sin(h), py + d_here * np.cos(h)
        # desired angles: as seen from the preferred pose; a share of the far angle is kept
        # as anticipation of the road ahead
        near_p = wrap_angle(np.arctan2(a.near_y_m - py, a.near_x_m - px) - yaw_p)
        far_p = wrap_angle(np.arctan2(a.far_y_m - py, a.far_x_m - px) - yaw_p)
        antic = self.far_anticipation if full else self.far_anticipation[idx]
        self.desired_offset_m[idx] = d_here
        # anticipatory steering: steady cornering for the preferred path's curvature ahead
        s_ff = a.s_m + (self._ff_time if full else self._ff_time[idx]) * v
        kp = self._paths.kappa[self._path_index(s_ff, idx)]
        if self._extra_from.any():
            h2 = FF_SPAN_M
            kp = kp + (self.extra_offset_at(s_ff + h2, idx) - 2.0 * self.extra_offset_at(s_ff, idx)
                       + self.extra_offset_at(s_ff - h2, idx)) / (h2 * h2)
        sg = self._steer_gain if full else self._steer_gain[idx]
        gain = self._ff_gain if full else self._ff_gain[idx]
        self.feedforward[idx] = gain * (sg[:, 0] + sg[:, 1] * v * v) * kp
        pn = self.perception_noise_rad if full else self.perception_noise_rad[idx]
        self.e_near[idx] = a.near_rad + pn[:, 0] - near_p
        self.e_far[idx] = a.far_rad + pn[:, 1] - (1.0 - antic) * far_p
        if len(idx) == self.n:
            self.angles = a
        elif self.angles is not None:
            for name in vars(a):
                getattr(self.angles, name)[idx] = getattr(a, name)

    def step(self, speed_mps) -> None:
        """Advance all vehicles by ``dt_s`` at the given speeds (m/s, shape (N,))."""
        self.advance(speed_mps, 1)

    def advance(self, speed_mps, steps: int, health: bool = False):
        """Advance all vehicles by ``steps`` steps of ``dt_s`` at speeds held (m/s, shape (N,)):
        the same as ``steps`` calls of :meth:`step`, in one call of the compiled kernel.

        With ``health``, returns which vehicles are healthy (bool, shape (N,)): their state was
        finite and sane (:meth:`healthy`) before the steps and is after (the compiled kernel
        checks both inside its call, so no extra passes). The compiled kernel does not step a
        vehicle whose state is not finite (the numpy code raises on one). Otherwise returns
        None.
        """
        v = speed_mps
        if not (isinstance(v, np.ndarray) and v.shape == (self.n,) and v.dtype == float):
            v = np.broadcast_to(np.asarray(v, float), (self.n,))
        steps = int(steps)
        if steps <= 0 or self.n == 0:
            self.step_count += max(steps, 0)
            return self.healthy() if health else None
        if self.kernel == "compiled" and self._tracked and self.angles is not None:
            self._advance_compiled(np.ascontiguousarray(v), steps)
            return self._ok.copy() if health else None
        ok = self.healthy() if health else None
        for _ in range(steps):
            self._step_numpy(v)
        return ok & self.healthy() if health else None

    def held_state(self, idx) -> "HeldState":
        """A copy of the moving state of vehicles ``idx`` (pose, lateral state, steering and the
        driver's integral and noises, the last perception), for :meth:`restore_state`."""
        idx = np.asarray(idx, int)
        table = self.angles is not None and self.angles is getattr(self, "_ang_view", None)
        angles = None if self.angles is None or table else {k: v[idx].copy() for k, v in vars(self.angles).items()}
        return HeldState(idx, self._state[idx], self._speed[idx], self.driver._state[idx], self.vehicle._state[idx],
                         self._ang[idx] if table else None, angles)

    def restore_state(self, held: "HeldState") -> None:
        """Put back the state that :meth:`held_state` copied (rows as they were then): a
        stopped driver holds the wheel, so its vehicle waits in the state it stopped in. Their
        delay lines hold their current errors, as after :meth:`place`."""
        i = held.idx
        self._state[i], self._speed[i] = held.fleet, held.speed
        self.driver._state[i], self.vehicle._state[i] = held.driver, held.vehicle
        if held.table is not None:
            self._ang[i] = held.table
        elif held.angles is not None:
            for k, v in held.angles.items():
                getattr(self.angles, k)[i] = v
        self.driver._buf[i] = np.column_stack([self.e_near[i], self.e_far[i], self.feedforward[i]])[:, None]

    def translate(self, idx, dx_m, dy_m) -> None:
        """Move vehicles ``idx`` by (``dx_m``, ``dy_m``) (m) in the plane, everything else kept:
        their world frame moved (a line of the same road drawn elsewhere, as past a jog in an
        outside simulator's lanes), not their motion; :meth:`switch_line` then re-measures s."""
        idx = np.atleast_1d(np.asarray(idx, int))
        self.vehicle.x_m[idx] += dx_m
        self.vehicle.y_m[idx] += dy_m

    def move_front_to(self, line, s_m, front_to_cg_m, max_shift_m: float = np.inf):
        """Move each vehicle along its own line so that its front bumper projects to arc length
        ``s_m`` of line ``line`` (ints and m, shape (N,)), keeping its lateral offset and heading
        error (a translation along the line and a turn by its curvature; for the mm-to-cm
        corrections that keep the model where an outside simulator has the vehicle).

        ``front_to_cg_m`` (m, shape (N,)) is the distance from the front bumper to the centre
        of gravity. A vehicle whose shift is not finite or larger than ``max_shift_m`` (m) is
        not moved. Returns ``(shift_m, d_front_m)``: the arc length each vehicle moved (m;
        positive forward) and its front's offset from ``line`` (m, left positive), shape (N,);
        NaN for a vehicle whose pose, arc length or goal is not finite (not moved).
        """
        veh = self.vehicle
        if self.kernel == "compiled":
            from . import kernel

            return kernel.reanchor(self.lines, line, s_m, front_to_cg_m, self._state, self._ints, veh._state,
                                   max_shift_m)
        n = self.n
        target = np.broadcast_to(np.asarray(line, int), (n,))
        goal = np.broadcast_to(np.asarray(s_m, float), (n,))
        f2cg = np.broadcast_to(np.asarray(front_to_cg_m, float), (n,))
        # the front bumper (frames.model_to_sumo's position), projected near the goal
        fx, fy = veh.x_m + f2cg * np.cos(veh.yaw_rad), veh.y_m + f2cg * np.sin(veh.yaw_rad)
        shift, d_front = np.full(n, np.nan), np.full(n, np.nan)
        ok = np.isfinite(fx) & np.isfinite(fy) & np.isfinite(goal) & np.isfinite(self.s_m)
        s_f, d_front[ok] = self.lines.project(target[ok], fx[ok], fy[ok], goal[ok], hint_is_close=True)
        shift[ok] = goal[ok] - s_f
        move = np.flatnonzero(np.isfinite(shift) & (np.abs(shift) <= max_shift_m))
        _, _, h, k, _ = self.lines.frame(self.line[move], self.s_m[move])
        sh = shift[move]
        veh.x_m[move] += sh * np.cos(h)
        veh.y_m[move] += sh * np.sin(h)
        veh.yaw_rad[move] += k * sh
        self.s_m[move] += sh
        return shift, d_front

    def paths_leaving_lane(self, idx, speed_mps):
        """Vehicles ``idx`` whose preferred path, where their preview looks now
        (:meth:`preferred_offset_ahead` at speeds ``speed_mps``, m/s), leaves the lane: its
        offset is beyond their in-lane limit (:meth:`in_lane_limit_m` of the lane's width at
        their position). The offset caps (``offset_cap_m``) of the others are lifted (set to
        (-inf, inf)). Returns ``(rows, dstar_m, inside_m)``: those vehicles (ints, in the order
        of ``idx``), their preferred offsets (m) and in-lane limits (m, >= 0)."""
        idx = np.asarray(idx, int)
        if self.kernel != "compiled":
            dstar = self.preferred_offset_ahead(idx, speed_mps)
            inside = self.in_lane_limit_m(self.lines.width_at(self.line[idx], self.s_m[idx]), idx)
            over = np.abs(dstar) > inside
            self.offset_cap_m[idx[~over]] = (-np.inf, np.inf)
            return idx[over], dstar[over], inside[over]
        from . import kernel

        return kernel.paths_leaving_lane(self.lines, self._state, self._par, self._ints, self._paths.table,
                                         self.vehicle._par, idx, speed_mps)

    def _advance_compiled(self, v: np.ndarray, steps: int) -> None:
        import numba

        from . import kernel

        drv = self.driver
        self._kernel_ready()
        self._speed = v
        noise = drv.kernel_tables(steps)
        want = min(kernel.threads(), numba.config.NUMBA_NUM_THREADS) if self.n >= kernel.PARALLEL_MIN_VEHICLES else 1
        if want == 1:
            self._launch(kernel.advance, steps, v, noise)
        else:
            before = numba.get_num_threads()
            with _KERNEL_LOCK:      # numba's thread pool takes one parallel launch at a time
                numba.set_num_threads(want)
                try:
                    self._launch(kernel.advance_parallel, steps, v, noise)
                finally:
                    numba.set_num_threads(before)
        drv._head = (drv._head + steps) % drv._buf_len
        self.step_count += steps

    def _kernel_ready(self) -> None:
        """Put the angles (set by the numpy code in ``place``) into the table the compiled kernel
        writes in place; the Angles fields become views of its columns."""
        if self.angles is not getattr(self, "_ang_view", None):
            self._angle_table(np.column_stack([getattr(self.angles, f) for f in ANGLE_FIELDS]))

    def _angle_table(self, table: np.ndarray) -> None:
        """Make ``table`` (N, len(ANGLE_FIELDS)) the kernel's angle table and the Angles
        fields views of its columns."""
        self._ang = np.ascontiguousarray(table, dtype=float)
        self._ang_view = Angles(**{f: self._ang[:, c] for c, f in enumerate(ANGLE_FIELDS)})
        self.angles = self._ang_view

    def _perceive_compiled(self, idx: np.ndarray) -> None:
        """:meth:`_perceive` of vehicles ``idx`` at their current speeds, by the kernel (its
        perception step alone; the noise streams are not read)."""
        from . import kernel

        self._kernel_ready()
        self._launch(kernel.advance, 1, self._speed, self.driver.kernel_tables(1, noise=False),
                     rows=np.ascontiguousarray(idx, dtype=np.int64), perceive_now=True)

    def _kernel_tables(self) -> tuple:
        """The fleet's argument group of the compiled kernel (a plain tuple, see
        :class:`~nlk.plugin.kernel_tables.FleetTables`)."""
        return tuple(FleetTables(fstate=self._state, fpar=self._par, fints=self._ints, fflags=self._flags,
                                 path=self._paths.table, ang=self._ang, ff_span=FF_SPAN_M))

    def _launch(self, advance, steps, v, driver, rows=_NO_ROWS, perceive_now=False) -> None:
        """The kernel call itself (``driver``: the drivers' group, DriverArray.kernel_tables)."""
        from .kernel_geometry import road_tables

        advance(steps, self.step_count, perceive_now, rows, v, road_tables(self.lines), self._kernel_tables(), driver,
                self.vehicle.kernel_tables(), self._ok)

    def _step_numpy(self, v: np.ndarray) -> None:
        """One step with the reference numpy code."""
        self._speed = v
        every = self._uniform_every
        if every:
            if self.step_count % every == 0:
                self._perceive(self._all, v)
        else:
            due = (self.step_count % self.perception_every) == 0
            if due.all():
                self._perceive(self._all, v)
            elif due.any():
                idx = np.flatnonzero(due)
                self._perceive(idx, v[idx])
        delta = self.driver.step(self.e_near, self.e_far, self.feedforward,
                                 self.inattentive if self.inattentive.any() else None)
        self.vehicle.step(delta, v)
        self.s_m = self.s_m + v * self.dt_s
        self.step_count += 1

    def healthy(self) -> np.ndarray:
        """Vehicles whose state is finite and physically sane (bool array, shape (N,); see
        :func:`nlk.plugin.vehicle.healthy_numpy`).

        A vehicle that fails this must not be placed in SUMO; the adapter hands it back to
        SUMO's own model and removes it from the fleet.
        """
        if self.kernel != "compiled":
            return healthy_numpy(self.vehicle, self.driver.delta_f, self.d_m)
        from .kernel import healthy

        ok = np.empty(self.n, bool)
        healthy(self.vehicle._state, self.driver._state, self._state, ok, False)
        return ok

    @property
    def steering_wheel_deg(self) -> np.ndarray:
        """Steering wheel angles (deg, positive left), shape (N,)."""
        return self.driver.steering_wheel_deg
