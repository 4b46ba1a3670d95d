"""Free-run evaluation of candidate profiles on a log's curves: the output error of the fit.

- The log's road is rebuilt from its reference points (:mod:`nlk.plugin.logs.geometry`);
  every complete curve gives a *window* (:func:`curve_windows`): from ``before_m`` before
  the curve to ``after_m`` after it (never closer than ``end_clear_m`` to the end of the
  log, where the rebuilt road ends). Windows alternate between the *estimation* part
  (curves 1, 3, 5, ...) and the *validation* part (curves 2, 4, ...), like the seed's SIT
  flow (:func:`split_windows`); the fit's objective cuts the estimation windows into pieces
  of about :data:`SHOOTING_HORIZON_S` (:func:`shooting_windows`, multiple shooting).
- A candidate parameter vector (:data:`PARAMS`) is a profile (:func:`make_profile`,
  noise-free unless noise levels are given). :func:`evaluate` runs candidates in free run
  with the recorded speed on windows (:func:`~.closedloop.run_windows`, one fleet) and
  gives the simulated and recorded :data:`CHANNELS` side by side; :func:`evaluate_parts`
  does it for the logs of a multi-log fit (:class:`LogPart`).
- A log's vehicle and steering ratio (:func:`make_part`): the sidecar's, else the ratio
  estimated from the log (:func:`estimate_steering_ratio`: steering wheel vs. the front
  wheel angle the yaw rate needs, in curves).
- Match % (seed eq. 37, :func:`match_percent`) with L1 and L2 norms per channel
  (:func:`match_table`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from nlk.plugin.errors import NLKError
from nlk.plugin.logs.geometry import LogGeometry, yaw_rate_of
from nlk.plugin.profiles import Profile
from nlk.plugin.vehicle import VehicleParams

from .closedloop import Window, recorded_on, run_windows, vehicle_of

#: Channels of the output error: (key in run/recording, label, unit).
CHANNELS = (("near", "near angle", "rad"), ("far", "far angle", "rad"), ("d", "lateral offset", "m"),
            ("sw", "steering wheel angle", "deg"))

#: Fitted parameters: (group, name, lower, upper, finite-difference step, prior scale).
PARAMS = (
    ("driver", "near_gain_p", 0.0, 1.0, 0.01, 0.05),
    ("driver", "near_gain_i", 0.0, 1.0, 0.01, 0.05),
    ("driver", "far_gain_p", 0.0, 2.0, 0.02, 0.2),
    ("driver", "far_gain_i", 0.0, 0.5, 0.01, 0.05),
    ("driver", "far_anticipation", 0.0, 1.5, 0.03, 0.3),
    ("driver", "feedforward_gain", 0.0, 2.0, 0.03, 0.3),
    ("driver", "feedforward_time_s", 0.0, 3.0, 0.1, 0.5),
    ("driver", "near_distance_m", 3.0, 25.0, 0.5, 5.0),
    ("driver", "far_preview_s", 0.5, 6.0, 0.2, 1.0),
    ("driver", "reaction_delay_s", 0.0, 0.5, 0.03, 0.1),
    ("driver", "neuromuscular_lag_s", 0.01, 0.5, 0.02, 0.1),
    ("path", "cut_m", -1.0, 2.5, 0.05, 1.0),
    ("path", "swing_m", -0.5, 2.0, 0.05, 1.0),
    ("path", "exit_m", -1.5, 2.0, 0.05, 1.0),
    ("path", "exit_swing_m", -0.5, 2.0, 0.05, 1.0),
    ("path", "lead_s", 0.0, 5.0, 0.1, 1.0),
    ("path", "edge_margin_m", -0.3, 1.2, 0.03, 0.3),
    ("path", "lane_line_crossing_m", 0.0, 2.0, 0.05, 0.5),
    ("path", "approach_m", 20.0, 300.0, 10.0, 50.0),
    ("path", "exit_length_m", 20.0, 300.0, 10.0, 50.0),
    ("path", "reference_radius_m", 50.0, 5000.0, 50.0, 300.0),
)


def match_percent(y, yhat, norm: int = 2) -> float:
    """Seed eq. 37: ``(1 - ||y - yhat|| / ||y - mean(y)||) * 100`` with the L1 or L2 norm."""
    y = np.asarray(y, float)
    yhat = np.asarray(yhat, float)
    ordr = 1 if norm == 1 else 2
    den = np.linalg.norm(y - y.mean(), ordr)
    if den == 0:
        return math.nan
    return float((1.0 - np.linalg.norm(y - yhat, ordr) / den) * 100.0)


def curve_windows(geo: LogGeometry, before_m: float = 250.0, after_m: float = 150.0,
                  end_clear_m: float = 150.0) -> list[Window]:
    """One window per complete curve of the log: from ``before_m`` before the curve to
    ``after_m`` after it, a curve ending within ``end_clear_m`` of the end of its segment's
    road left out (m; see the module docstring)."""
    out = []
    for c in geo.curves:
        if not c.complete:
            continue
        seg = geo.segments[c.segment]
        s = geo.s[seg.start:seg.stop]
        s_end = np.nanmax(s) - end_clear_m
        if c.end_m > s_end:
            continue
        m = (s >= c.start_m - before_m) & (s <= min(c.end_m + after_m, s_end))
        rows = np.flatnonzero(m)
        if rows.size < 50:
            continue
        out.append(Window(seg.index, seg.start + int(rows[0]), seg.start + int(rows[-1]) + 1, (c.index,)))
    return out


#: Length of the multiple-shooting pieces of the fit's objective (s), see :mod:`.fit`.
SHOOTING_HORIZON_S = 10.0


def shooting_windows(geo: LogGeometry, windows, horizon_s: float) -> list[Window]:
    """``windows`` cut into consecutive pieces of about ``horizon_s`` (s) each (a window
    shorter than 1.5 ``horizon_s`` stays whole; ``inf``: all whole)."""
    t = geo.cols["time_s"]
    out = []
    for w in windows:
        dur = t[w.stop - 1] - t[w.start]
        k = max(int(round(dur / horizon_s)), 1)
        edges = np.searchsorted(t[w.start:w.stop], t[w.start] + np.arange(1, k) * dur / k) + w.start
        b = np.concatenate([[w.start], edges, [w.stop]]).astype(int)
        out += [Window(w.segment, int(a), int(c), w.curves) for a, c in zip(b[:-1], b[1:]) if c - a >= 3]
    return out


def no_curve_message(name: str) -> str:
    return (f"{name}: calibration needs at least 2 complete curves (curvature above 1/5000 m over at least "
            f"30 m, driven from at least 250 m before to 150 m after them, without a lane change): "
            f"one to estimate the profile and one to validate it; this log has ")


def split_windows(geo: LogGeometry):
    """Estimation and validation windows (alternating curves), or an NLKError."""
    ws = curve_windows(geo)
    n_all = len(geo.curves)
    if len(ws) < 2:
        raise NLKError(no_curve_message(geo.name) + (f"{n_all} curve(s), {len(ws)} usable" if n_all
                                                     else "no curve at all (a straight road)")
                       + "; record a drive through curves")
    return ws[0::2], ws[1::2]


def estimate_steering_ratio(geo: LogGeometry, vehicle: VehicleParams) -> float:
    """Steering ratio from the log: steering wheel angle over the front wheel angle that the
    measured yaw rate needs in steady cornering, ``delta_f = r (L + K v^2) / v``."""
    c = geo.cols
    v = c["speed_mps"]
    r = yaw_rate_of(c, smooth=True)
    delta = r * (vehicle.wheelbase_m + vehicle.understeer_gradient * v * v) / np.maximum(v, 1.0)
    sel = np.isfinite(geo.kappa) & (np.abs(geo.kappa) > 5e-4) & (v > 5.0)
    if sel.sum() < 100:
        raise NLKError(f"{geo.name}: the sidecar gives no vehicle.steering_ratio and the log has too little "
                       "cornering to estimate it; add it to NAME.meta.json")
    sw = np.deg2rad(c["steering_wheel_deg"][sel])
    ratio = float(np.sum(sw * delta[sel]) / np.sum(delta[sel] ** 2))
    lo, hi = {f.name: f for f in dataclasses.fields(VehicleParams)}["steering_ratio"].metadata["range"]
    if not lo <= ratio <= hi:
        raise NLKError(f"{geo.name}: the steering ratio estimated from the log's yaw rate in curves is {ratio:.2f}, "
                       f"outside [{lo:g}, {hi:g}] (steering_wheel_deg and yaw_rad/yaw_rate_radps do not agree); "
                       "give vehicle.steering_ratio in NAME.meta.json")
    return ratio


def make_profile(base: Profile, names, x, noise_std_deg: float = 0.0, name: str | None = None,
                 steering_ratio: float | None = None, noise: dict | None = None) -> Profile:
    """``base`` with the parameters ``names`` set to ``x``.

    Noise-free (no motor noise, no aim-point wander) unless ``noise`` gives
    ``noise_std_deg``, ``noise_time_s``, ``wander_std_m``, ``wander_time_s``.
    """
    d_ch, p_ch = {"noise_std_deg": float(noise_std_deg), "wander_std_m": 0.0}, {}
    if noise:
        d_ch.update({k: float(v) for k, v in noise.items()})
    groups = {p[1]: p[0] for p in PARAMS}
    for k, v in zip(names, x):
        (d_ch if groups[k] == "driver" else p_ch)[k] = float(v)
    prof = dataclasses.replace(base, driver=base.driver.replace(**d_ch), path=base.path.replace(**p_ch),
                               name=name or base.name)
    if steering_ratio is not None:
        vo = dict(prof.vehicle_overrides)
        vo["steering_ratio"] = float(steering_ratio)
        prof = dataclasses.replace(prof, vehicle_overrides=vo)
    return prof


def noise_free(profile: Profile) -> Profile:
    """``profile`` without motor noise and aim-point wander: its deterministic response."""
    return make_profile(profile, (), ())


@dataclass
class Evaluation:
    """Simulated and recorded channels of some windows for several candidates.

    ``sim[key]`` has shape (T, P) (concatenated over windows and logs), ``rec[key]`` (T,);
    ``parts`` maps a log name to its slice of the rows.
    """

    sim: dict
    rec: dict
    runs: list = field(default_factory=list)
    parts: dict = field(default_factory=dict)
    windows_rows: list = field(default_factory=list)


def evaluate(geo: LogGeometry, windows, profiles, vehicle, stepper=None, record_every: int = 10,
             seed: int = 0, warmup_s: float | None = None) -> Evaluation:
    """Free-run every profile on every window; concatenate channels over the windows
    (``warmup_s``: see :func:`~nlk.calibration.closedloop.run_windows`)."""
    runs = run_windows(geo, windows, profiles, vehicle=vehicle, record_every=record_every, stepper=stepper,
                       seed=seed, warmup_s=warmup_s)
    sim = {k: np.concatenate([o[k] for o in runs], axis=0) for k, _, _ in CHANNELS}
    recs = [recorded_on(geo, w, o["t"]) for w, o in zip(windows, runs)]
    rec = {k: np.concatenate([r[k] for r in recs]) for k in list(recs[0])}
    sim["t"] = np.concatenate([o["t"] for o in runs])
    for k in ("x", "y", "s"):
        sim[k] = np.concatenate([o[k] for o in runs], axis=0)
    bounds = np.cumsum([0] + [len(o["t"]) for o in runs])
    return Evaluation(sim, rec, runs, {geo.name: slice(0, int(bounds[-1]))},
                      [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])])


@dataclass
class LogPart:
    """One log of a (multi-log) fit: its geometry, windows and vehicle."""

    geo: LogGeometry
    estimation: list
    validation: list
    vehicle: VehicleParams
    steering_ratio: float
    steering_ratio_source: str
    #: the estimation windows cut into the multiple-shooting pieces of the fit's objective
    shooting: list

    @property
    def name(self) -> str:
        return self.geo.name


def make_part(geo: LogGeometry, vehicle: VehicleParams | None = None,
              horizon_s: float = SHOOTING_HORIZON_S) -> LogPart:
    """Split a log's curves, cut the estimation curves into pieces of ``horizon_s`` (s;
    :func:`shooting_windows`) and find the vehicle and steering ratio (sidecar, else
    estimated)."""
    if not horizon_s > 0:
        raise ValueError(f"fit_profile: horizon_s must be positive, got {horizon_s}")
    est, val = split_windows(geo)
    veh = vehicle if vehicle is not None else vehicle_of(geo)
    v = geo.meta.get("vehicle") if isinstance(geo.meta, dict) else None
    if isinstance(v, dict) and v.get("steering_ratio"):
        ratio, src = float(v["steering_ratio"]), "sidecar"
    else:
        ratio, src = estimate_steering_ratio(geo, veh), "estimated from yaw rate in curves"
    return LogPart(geo, est, val, veh.replace(steering_ratio=ratio), ratio, src,
                   shooting_windows(geo, est, horizon_s))


def evaluate_parts(parts, which: str, profiles, seed: int = 0) -> Evaluation:
    """:func:`evaluate` on the ``which`` (``"estimation"`` / ``"validation"``) windows of
    every log, concatenated (one fleet per log)."""
    evs = [(pt.name, evaluate(pt.geo, getattr(pt, which), profiles, pt.vehicle, seed=seed))
           for pt in parts if getattr(pt, which)]
    if len(evs) == 1:
        return evs[0][1]
    sim = {k: np.concatenate([e.sim[k] for _, e in evs], axis=0) for k in evs[0][1].sim}
    rec = {k: np.concatenate([e.rec[k] for _, e in evs]) for k in evs[0][1].rec}
    out, rows, off = {}, [], 0
    for name, e in evs:
        n = len(e.sim["t"])
        out[name] = slice(off, off + n)
        rows += [slice(r.start + off, r.stop + off) for r in e.windows_rows]
        off += n
    return Evaluation(sim, rec, [o for _, e in evs for o in e.runs], out, rows)


def match_table(ev: Evaluation, column: int = 0, rows=slice(None)) -> dict:
    """Match % (L1, L2) per channel for candidate ``column`` (over ``rows``)."""
    return {label: {"L1": round(match_percent(ev.rec[k][rows], ev.sim[k][rows, column], 1), 2),
                    "L2": round(match_percent(ev.rec[k][rows], ev.sim[k][rows, column], 2), 2)}
            for k, label, _ in CHANNELS}


def drive_match(recording, drive, rows=None) -> dict:
    """Match % (L1, L2) of a whole drive against a recording of the same road, per channel.

    Both are logs (paths, :class:`~nlk.plugin.logs.Log`, dicts of columns) or their
    :class:`LogGeometry`; the near and far angles are measured from each log the same way
    (:func:`~nlk.plugin.logs.geometry.build_geometry`), the lateral offset is the log's own
    and the steering wheel angle the recorded one. The drive is read at the recording's
    times (linear interpolation); samples outside the drive or without an angle (lane
    changes, the log's ends) are left out; ``rows`` (indices of the recording) restricts the
    comparison to them, e.g. the validation curves. E.g. the fitted profile driven without
    noise over the log (``nlk simulate PROFILE --like LOG --noise off``) against the log, or
    the generator's noise-free rerun against it (the ceiling).
    """
    from nlk.plugin.logs.geometry import build_geometry

    a = recording if isinstance(recording, LogGeometry) else build_geometry(recording)
    b = drive if isinstance(drive, LogGeometry) else build_geometry(drive)
    ta, tb = a.cols["time_s"], b.cols["time_s"]
    pairs = {"near": (a.near, b.near), "far": (a.far, b.far), "d": (a.d, b.d),
             "sw": (a.cols["steering_wheel_deg"], b.cols["steering_wheel_deg"])}
    inside = (ta >= tb[0]) & (ta <= tb[-1])
    got = {k: (ya, np.interp(ta, tb, yb)) for k, (ya, yb) in pairs.items()}
    ok = inside & np.all([np.isfinite(ya) & np.isfinite(yb) for ya, yb in got.values()], axis=0)
    if rows is not None:
        ok &= np.isin(np.arange(len(ta)), np.asarray(rows, int))
    if ok.sum() < 2:
        raise NLKError(f"{b.name}: does not overlap {a.name} in time; drive_match compares a drive of "
                       "the recording's road and speed trace with it")
    return {label: {"L1": round(match_percent(got[k][0][ok], got[k][1][ok], 1), 2),
                    "L2": round(match_percent(got[k][0][ok], got[k][1][ok], 2), 2)}
            for k, label, _ in CHANNELS}
