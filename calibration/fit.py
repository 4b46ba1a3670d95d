"""Closed-loop grey-box output-error fit of a driver profile to driving logs.

Method (research notes §4: calibrate by output error, report free-run fit):

1. Every complete curve of a log gives a *window*; windows alternate between estimation
   and validation, and a candidate parameter vector is run in free run with the recorded
   speed on them (:mod:`.evaluation`). The objective uses the estimation windows cut into
   pieces of about ``horizon_s`` (:data:`~.evaluation.SHOOTING_HORIZON_S`, 10 s; multiple
   shooting), each started from the recorded state after a warm-up. The residuals are the
   differences between simulated and recorded near angle, far angle, lateral offset and
   steering-wheel angle at 10 Hz, each channel divided by its recorded standard deviation.
   Over a whole 40 s window the residual is mostly the recording's own noise response,
   which no parameter explains and which the lightly damped loop carries for seconds; the
   fit then follows that noise (measured on the jagged cautious driver: validation Match %
   11 where its start point reached 22). Pieces of 10 s keep the output error (still a
   simulation, not a one-step prediction) and cut that variance.
2. ``scipy.optimize.least_squares`` (trust region, bounds) minimises them. The Jacobian is
   a forward difference computed in *one* fleet run: the base and every perturbed candidate
   are vehicles of the same vectorised Fleet. A weak prior toward the start profile keeps
   parameters the data cannot see (e.g. far preview on a road whose tangent points are
   always in range) from wandering. A log shows the loop at its own speeds only, so a
   hinge residual keeps the fitted loop decaying at :data:`MIN_DECAY_PER_S` or faster at
   every speed from 10 to 45 m/s, as fast as the built-in profiles' (the profile must
   drive any SUMO scenario, and every loader refuses a loop that diverges); a solver that
   still ends outside is pulled back toward its start.
   The candidates (:data:`DEFAULT_FIT`) are the driver's gains, distances and times and
   the preferred path's parameters, those that bound curve cutting included. Each is
   fitted only where the log determines it (:mod:`.uncertainty`: the Jacobian at the start
   narrows it to half its prior spread or less); the others are held at the start's value.
   The fit is assessed again at its solution and refitted with the parameters that became
   determined there (:data:`SELECTION_ROUNDS`). The same free parameters are then fitted
   from the other built-in starts (:data:`ALTERNATIVE_NFEV` iterations); the lowest end is
   the solution, and every 95 % interval is widened to cover the solutions whose data
   misfit is within the chi-square threshold of the best one.
3. The steering ratio is the sidecar's, else estimated from the log
   (:func:`~.evaluation.estimate_steering_ratio`). The motor-noise and wander levels of the
   fitted profile come from :mod:`.noise`: first from the residuals in the windows, then
   levels and time constants fitted to the whole logs' spread and steering reversals.
4. Match % (seed eq. 37) with L1 and L2 norms on the validation windows, in free run over
   each whole window.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from nlk.plugin.logs.geometry import LogGeometry, build_geometry
from nlk.plugin.profiles import Profile, load_profile
from nlk.plugin.stability import slowest_decay_per_s
from nlk.plugin.vehicle import VehicleParams

from .evaluation import (CHANNELS, PARAMS, SHOOTING_HORIZON_S, Evaluation, evaluate, evaluate_parts, make_part,
                         make_profile, match_table, split_windows)
from .noise import DRIVE_SEEDS, MOTOR_TIMES_S, WANDER_TIMES_S, estimate_noise, scale_noise_to_drive
from .uncertainty import CHI2_95_1DOF, ParameterEstimate, assess, parameter_lines, widen

#: Weight of the stability residual of :func:`fit_profile` (the residuals of the data are
#: scaled so that their sum of squares is about the mean squared normalised error, < 1).
STABILITY_WEIGHT = 1.0
#: Driver parameters the fit may free (a subset of :data:`~.evaluation.PARAMS`).
DRIVER_FIT = ("near_gain_p", "near_gain_i", "far_gain_p", "far_anticipation", "feedforward_gain",
              "feedforward_time_s", "near_distance_m", "far_preview_s", "reaction_delay_s",
              "neuromuscular_lag_s")
#: Path parameters the fit may free: the preferred path's shape and what bounds curve cutting
#: (the edge margin, the lane-line crossing, where the path starts to move before a curve
#: and how long it takes back after it, the radius below which curves are cut in full, the
#: path preview).
PATH_FIT = ("cut_m", "swing_m", "exit_m", "exit_swing_m", "edge_margin_m", "lane_line_crossing_m", "approach_m",
            "exit_length_m", "reference_radius_m", "lead_s")
#: The candidates of a fit; each is fitted when the log determines it (:mod:`.uncertainty`),
#: else held at the start profile's value.
DEFAULT_FIT = DRIVER_FIT + PATH_FIT
#: Most rounds of selecting the determined parameters and fitting them (:func:`fit_profile`).
SELECTION_ROUNDS = 2
#: Solver iterations of each fit from another built-in start (:func:`fit_profile`).
ALTERNATIVE_NFEV = 3

#: Least decay rate (1/s) of the fitted driver-vehicle loop's slowest mode, at every speed
#: of :data:`nlk.plugin.stability.CHECK_SPEEDS_MPS` (10-45 m/s): a time constant of at most
#: 5 s, as the built-in profiles have (0.21-0.25 1/s). A log shows the loop at its own
#: speeds only. Unconstrained, a fit to a cautious driver at 21 m/s found a loop that
#: diverged at 32.5 m/s (a profile every loader refuses); held at 0.05 1/s it weaved at
#: 35 m/s with a damping ratio of 0.03 (SDLP 0.67 m and 8 lane departures at 75 mph in
#: SUMO, where the built-in cautious profile keeps 0.21 m and none). At 0.2 1/s it drove
#: 0.26 m and none, and its validation Match % rose by 5 points: the margin also
#: regularises the fits of the jagged cautious samples (near angle 3.9 -> 9.2, ceiling 11.5).
MIN_DECAY_PER_S = 0.2


def effective_samples(ev: Evaluation, column: int = 0) -> float:
    """Effective number of independent samples of the residuals of candidate ``column``:
    per channel and window, length / (1 + 2 sum of the autocorrelation up to its first
    zero), summed over windows, averaged over channels."""
    out = []
    for k, _, _ in CHANNELS:
        n = 0.0
        for rows in ev.windows_rows:
            r = ev.rec[k][rows] - ev.sim[k][rows, column]
            r = r - r.mean()
            m = len(r)
            if m < 4 or not np.any(r):
                continue
            f = np.fft.rfft(r, 2 * m)
            ac = np.fft.irfft(f * np.conj(f))[:m]
            ac = ac / ac[0]
            z = np.flatnonzero(ac <= 0)
            tau = 1.0 + 2.0 * ac[1:(z[0] if z.size else m)].sum()
            n += m / max(tau, 1.0)
        out.append(n)
    return float(np.mean(out)) if out else 1.0


@dataclass
class FitResult:
    """What :func:`fit_profile` found (validation: free run, noise-free fitted profile).

    ``start`` is the built-in that fits the log best before the fit (the prior's centre and
    the held parameters' values), ``solved_from`` the start whose fit ended lowest (another
    built-in's start may reach a lower cost). ``names`` are all candidate parameters and
    ``x`` their values in the profile (held ones at the start's); ``parameters`` says for each what the log determines
    (:class:`~.uncertainty.ParameterEstimate`: value, 95 % interval, fitted or held).
    """

    profile: Profile
    names: tuple
    x: np.ndarray
    x0: np.ndarray
    estimation: dict
    validation: dict
    steering_ratio: float
    steering_ratio_source: str
    noise_std_deg: float
    noise_time_s: float
    n_estimation: int
    n_validation: int
    evaluations: int
    wall_time_s: float
    start: str
    cost: float
    validation_eval: Evaluation | None = None
    estimation_eval: Evaluation | None = None
    windows: tuple = ()
    wander_std_m: float = 0.0
    wander_time_s: float = 0.0
    noise: dict = field(default_factory=dict)
    stability: dict = field(default_factory=dict)
    per_log: dict = field(default_factory=dict)
    parts: list = field(default_factory=list)
    timing_s: dict = field(default_factory=dict)
    parameters: list = field(default_factory=list)
    solved_from: str = ""
    selection: list = field(default_factory=list)
    alternatives: list = field(default_factory=list)

    @property
    def fitted_names(self) -> tuple:
        """The parameters the fit moved (the others are held at the start's values)."""
        return tuple(p.name for p in self.parameters if p.fitted)

    def estimate(self, name: str) -> ParameterEstimate:
        """The :class:`~.uncertainty.ParameterEstimate` of one parameter."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise KeyError(name)


def fit_profile(log, start: str | Profile | None = None, names=DEFAULT_FIT, geometry=None,
                vehicle: VehicleParams | None = None, prior_weight: float | None = None, max_nfev: int = 8,
                name: str = "fitted", verbose=None, noise: bool = True,
                horizon_s: float = SHOOTING_HORIZON_S, min_decay_per_s: float | None = MIN_DECAY_PER_S,
                select: bool = True, rounds: int = SELECTION_ROUNDS) -> FitResult:
    """Fit a profile to one or several logs by closed-loop output error (module docstring).

    Parameters
    ----------
    log : Log, path or dict of columns, or a list of them
    start : Profile or name, optional
        Start point and prior; default the best of the built-in profiles on the
        estimation windows.
    names : sequence of str
        Candidate parameters (a subset of :data:`PARAMS`); each is fitted when the log
        determines it (``select``).
    geometry : LogGeometry or list of LogGeometry, optional
        Already built geometry of the log(s) (then ``log`` is ignored).
    vehicle : VehicleParams, optional
        Default: Table 2.2 with each sidecar's vehicle fields.
    prior_weight : float, optional
        Weight of the prior residuals (per parameter, in units of its prior scale).
        Default: from the data, ``sqrt(c0 / N_eff)`` with ``c0`` the start's cost and
        ``N_eff`` the effective number of independent residual samples (record length over
        twice the integrated autocorrelation time of the start's residuals): the weight a
        Gaussian prior with the scales of :data:`PARAMS` has against the likelihood of the
        data. Noisy logs (whose residuals are slow and large) lean more on the prior.
    max_nfev : int
        Largest number of Jacobian-sized iterations of the trust-region solver in the first
        round (later rounds: half of it, at least 2).
    noise : bool
        Estimate the noise levels (:func:`estimate_noise`) for the written profile.
    horizon_s : float
        Length of the multiple-shooting pieces of the objective (s); ``inf``: every
        estimation window in one free run.
    min_decay_per_s : float or None
        Least decay rate of the loop's slowest mode at every checked speed (1/s, default
        :data:`MIN_DECAY_PER_S`): a penalty residual keeps the solver inside, and a fit that
        still ends outside is pulled back toward the start (the largest share of its step
        that keeps the rate; :attr:`FitResult.stability`). ``None``: unconstrained (the
        result may be a profile the loaders refuse).
    select : bool
        Fit only the parameters the log determines (:mod:`.uncertainty`): assessed at the
        start, fitted, assessed again at the solution and refitted while the set changes
        (at most ``rounds`` fits); the others keep the start's values. ``False``: fit all
        of ``names`` (one round).
    rounds : int
        Most fits of the selection.
    """
    from scipy.optimize import least_squares

    t0 = time.perf_counter()
    say = verbose or (lambda *a: None)
    if geometry is None:
        logs = log if isinstance(log, (list, tuple)) else [log]
        geos = [build_geometry(lg) for lg in logs]
    else:
        geos = list(geometry) if isinstance(geometry, (list, tuple)) else [geometry]
    parts = [make_part(g, vehicle, horizon_s) for g in geos]
    names = tuple(names)
    spec = {p[1]: p for p in PARAMS}
    unknown = [k for k in names if k not in spec]
    if unknown:
        raise ValueError(f"fit_profile: no such fit parameter(s) {', '.join(unknown)}")
    groups = tuple(spec[k][0] for k in names)
    lo = np.array([spec[k][2] for k in names])
    hi = np.array([spec[k][3] for k in names])
    h = np.array([spec[k][4] for k in names])
    scale = np.array([spec[k][5] for k in names])
    n_eval = [0]

    def vec(prof):
        return np.array([getattr(prof.driver if spec[k][0] == "driver" else prof.path, k) for k in names])

    # start: the best built-in (or the one given)
    if start is None:
        cands = [load_profile(b) for b in ("balanced", "cautious", "aggressive")]
    else:
        cands = [load_profile(start)]
    cands0 = [make_profile(c, names, np.clip(vec(c), lo, hi)) for c in cands]
    ev = evaluate_parts(parts, "shooting", cands0)
    n_eval[0] += len(cands0)
    sig = {k: max(float(np.std(ev.rec[k])), 1e-9) for k, _, _ in CHANNELS}
    nrec = len(ev.rec["d"])
    w = 1.0 / math.sqrt(nrec * len(CHANNELS))

    def residual_cols(e: Evaluation):
        return np.concatenate([(e.sim[k] - e.rec[k][:, None]) / sig[k] for k, _, _ in CHANNELS], axis=0) * w

    R = residual_cols(ev)
    costs = np.sum(R * R, axis=0)
    best = int(np.argmin(costs))
    base = cands[best]
    x0 = np.clip(vec(base), lo, hi)
    if prior_weight is None:
        n_eff = effective_samples(ev, best)
        prior_weight = float(math.sqrt(costs[best] / max(n_eff, 1.0)))
    say(f"start: {base.name} (cost {costs[best]:.4g}, prior weight {prior_weight:.3g})")
    cache, jcache = {}, {}

    def decay(x):
        prof = make_profile(base, names, x)
        return slowest_decay_per_s(prof.driver, prof.vehicle())

    def stab(x):
        # a hinge: 0 while the loop decays at least at min_decay_per_s, 1 at the edge of instability
        if min_decay_per_s is None:
            return np.zeros(0)
        return np.array([STABILITY_WEIGHT * max(0.0, 1.0 - decay(x) / min_decay_per_s)])

    def step_of(x, i):
        return h[i] if x[i] + h[i] <= hi[i] else -h[i]

    def jacobian(x, cols):
        """Data residuals at ``x`` and their forward-difference Jacobian in the columns
        ``cols`` (the base and every perturbed candidate not yet computed at ``x`` in one
        fleet), with the effective sample size of the residuals."""
        key = x.tobytes()
        have = jcache.setdefault(key, {})
        need = [i for i in cols if i not in have]
        if need or "n_eff" not in have:
            xs = [x]
            for i in need:
                xi = x.copy()
                xi[i] += step_of(x, i)
                xs.append(xi)
            e = evaluate_parts(parts, "shooting", [make_profile(base, names, v) for v in xs])
            n_eval[0] += len(xs)
            Rm = residual_cols(e)
            cache[key] = Rm[:, 0]
            have.setdefault("n_eff", effective_samples(e, 0))
            for j, i in enumerate(need):
                have[i] = (Rm[:, j + 1] - Rm[:, 0]) / step_of(x, i)
        r = cache[key]
        J = np.column_stack([have[i] for i in cols]) if len(cols) else np.zeros((len(r), 0))
        return r, J, have["n_eff"]

    def solve(x_in, free, nfev):
        """least_squares over the parameters ``free`` (indices), the others held at ``x_in``;
        returns the solution and its total cost (data, prior and stability)."""
        def full(z):
            out = x_in.copy()
            out[free] = z
            return out

        def fun(z):
            x = full(z)
            key = x.tobytes()
            if key not in cache:
                e = evaluate_parts(parts, "shooting", [make_profile(base, names, x)])
                n_eval[0] += 1
                cache[key] = residual_cols(e)[:, 0]
            return np.concatenate([cache[key], prior_weight * (z - x0[free]) / scale[free], stab(x)])

        def jac(z):
            x = full(z)
            _, J, _ = jacobian(x, list(free))
            s0 = stab(x)
            Js = np.zeros((len(s0), len(free)))
            for j, i in enumerate(free):
                if len(s0):
                    xi = x.copy()
                    xi[i] += step_of(x, i)
                    Js[:, j] = (stab(xi) - s0) / step_of(x, i)
            return np.vstack([J, prior_weight * np.diag(1.0 / scale[free]), Js])

        sol = least_squares(fun, x_in[free], jac=jac, bounds=(lo[free], hi[free]), x_scale=scale[free],
                            max_nfev=nfev, method="trf", diff_step=None, xtol=1e-4, ftol=1e-5)
        return full(sol.x), float(sol.cost * 2)

    def assessed(x, fitted):
        r, J, n_eff = jacobian(x, list(range(len(names))))
        return assess(names, groups, x, x0, J, float(r @ r), n_eff, scale, lo, hi, fitted), float(r @ r), n_eff

    if select:
        est, _, _ = assessed(x0, np.zeros(len(names), bool))
        fitted = np.array([p.determined for p in est])
        say("determined at the start: " + ", ".join(n for n, f in zip(names, fitted) if f))
    else:
        fitted = np.ones(len(names), bool)
    x, cost, history = x0.copy(), float(costs[best]), []
    for rnd in range(max(int(rounds), 1) if select else 1):
        free = np.flatnonzero(fitted)
        if free.size:
            x, cost = solve(np.where(fitted, x, x0), free, max_nfev if rnd == 0 else max(2, max_nfev // 2))
        est, data_cost, n_eff = assessed(x, fitted)
        history.append({"round": rnd + 1, "fitted": [n for n, f in zip(names, fitted) if f], "cost": round(cost, 6)})
        more = np.array([p.determined for p in est]) & ~fitted
        say(f"round {rnd + 1}: fitted {int(fitted.sum())} of {len(names)} (cost {cost:.4g})"
            + (f"; also determined at its solution: {', '.join(n for n, f in zip(names, more) if f)}"
               if more.any() else ""))
        if not select or not more.any() or rnd + 1 == rounds:
            break
        fitted = fitted | more          # once fitted, a parameter stays fitted (no oscillation)
    # other explanations: the fit from the other built-in starts; one whose data misfit is
    # within the 95 % threshold of this one is as plausible, and the intervals cover both
    alternatives, start_name = [], base.name
    if start is None and select and fitted.any():
        free = np.flatnonzero(fitted)
        for j in np.argsort(costs):
            if j == best:
                continue
            xa, total_a = solve(np.where(fitted, np.clip(vec(cands[j]), lo, hi), x), free, ALTERNATIVE_NFEV)
            est_a, data_a, _ = assessed(xa, fitted)
            alternatives.append({"start": cands[j].name, "x": xa, "cost": total_a, "data_cost": data_a,
                                 "estimates": est_a})
            say(f"from {cands[j].name}: cost {total_a:.4g} (data {data_a:.4g} against {data_cost:.4g})")
        better = [a for a in alternatives if a["cost"] < cost]
        if better:
            top = min(better, key=lambda a: a["cost"])
            say(f"the fit from {top['start']} ends lower; it is the solution")
            alternatives = [a for a in alternatives if a is not top] + [
                {"start": base.name, "x": x, "cost": cost, "data_cost": data_cost, "estimates": est}]
            x, cost, est, data_cost = top["x"], top["cost"], top["estimates"], top["data_cost"]
            start_name = top["start"]
    stability = {"min_decay_per_s": min_decay_per_s, "step_kept": 1.0}
    if min_decay_per_s is not None:
        need = min(min_decay_per_s, decay(x0))   # a start of its own may decay slower
        if decay(x) < need:
            x, kept = _pull_back(x0, x, lambda xx: decay(xx) >= need)
            stability["step_kept"] = round(kept, 4)
            say(f"stability: the fit's loop decayed slower than {need:.3f} 1/s at some speed; "
                f"kept {kept:.0%} of its step from the start")
            est, data_cost, n_eff = assessed(x, fitted)
    threshold = CHI2_95_1DOF * data_cost / max(n_eff, 1.0)
    plausible = [a for a in alternatives if a["data_cost"] <= data_cost + threshold]
    est = widen(est, [a["estimates"] for a in plausible])
    stability["decay_per_s"] = round(decay(x), 4)
    t_fit = time.perf_counter() - t0
    say(f"fit: cost {cost:.4g} ({t_fit:.1f} s)")
    for line in parameter_lines(est):
        say("  " + line)
    ratio = parts[0].steering_ratio
    prof0 = make_profile(base, names, x, name=name, steering_ratio=ratio if len(parts) == 1 else None)
    ev_e = evaluate_parts(parts, "estimation", [prof0])
    ev_v = evaluate_parts(parts, "validation", [prof0])
    n_eval[0] += 2
    t1 = time.perf_counter()
    if noise:
        nz = scale_noise_to_drive(parts, prof0, estimate_noise(parts, prof0))
        nmw = len(MOTOR_TIMES_S) + len(WANDER_TIMES_S)
        n_eval[0] += 2 * nmw + 1 + DRIVE_SEEDS * nmw + len(MOTOR_TIMES_S) * len(WANDER_TIMES_S)
    else:
        nz = {"noise_std_deg": 0.0, "noise_time_s": base.driver.noise_time_s, "wander_std_m": 0.0,
              "wander_time_s": base.driver.wander_time_s}
    t_noise = time.perf_counter() - t1
    say(f"noise: motor {nz['noise_std_deg']:.2f} deg / {nz['noise_time_s']:.2f} s, wander "
        f"{nz['wander_std_m']:.3f} m / {nz['wander_time_s']:.1f} s ({t_noise:.1f} s)")
    fitted_prof = make_profile(base, names, x, name=name, steering_ratio=ratio if len(parts) == 1 else None,
                               noise={k: nz[k] for k in ("noise_std_deg", "noise_time_s", "wander_std_m",
                                                         "wander_time_s")})
    per_log = {pt.name: {"estimation": match_table(ev_e, rows=ev_e.parts[pt.name]) if pt.name in ev_e.parts else {},
                         "validation": match_table(ev_v, rows=ev_v.parts[pt.name]) if pt.name in ev_v.parts else {},
                         "curves": {"estimation": len(pt.estimation), "validation": len(pt.validation)},
                         "steering_ratio": pt.steering_ratio, "steering_ratio_source": pt.steering_ratio_source}
               for pt in parts}
    return FitResult(profile=fitted_prof, names=names, x=x, x0=x0, estimation=match_table(ev_e),
                     validation=match_table(ev_v), steering_ratio=ratio,
                     steering_ratio_source=parts[0].steering_ratio_source,
                     noise_std_deg=nz["noise_std_deg"], noise_time_s=nz["noise_time_s"],
                     n_estimation=sum(len(p.estimation) for p in parts),
                     n_validation=sum(len(p.validation) for p in parts), evaluations=n_eval[0],
                     wall_time_s=time.perf_counter() - t0, start=base.name, solved_from=start_name, cost=cost,
                     validation_eval=ev_v, estimation_eval=ev_e,
                     windows=(tuple(parts[0].estimation), tuple(parts[0].validation)),
                     wander_std_m=nz["wander_std_m"], wander_time_s=nz["wander_time_s"], noise=nz,
                     stability=stability,
                     per_log=per_log, parts=parts,
                     timing_s={"fit": round(t_fit, 2), "noise": round(t_noise, 2),
                               "total": round(time.perf_counter() - t0, 2)},
                     parameters=est, selection=history,
                     alternatives=[{"start": a["start"], "cost": round(a["cost"], 6),
                                    "data_cost": round(a["data_cost"], 6),
                                    "plausible": any(a is b for b in plausible),
                                    "values": {n: float(v) for n, v, f in zip(names, a["x"], fitted) if f}}
                                   for a in alternatives])


def _pull_back(x0: np.ndarray, x1: np.ndarray, ok, iterations: int = 12):
    """The point ``x0 + t (x1 - x0)`` with the largest ``t`` in [0, 1] that bisection finds
    with ``ok`` true (``ok(x0)`` must hold); returns it and ``t``."""
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(x0 + mid * (x1 - x0)):
            lo = mid
        else:
            hi = mid
    return x0 + lo * (x1 - x0), lo


def noise_ceiling(geo: LogGeometry, human, windows=None) -> dict:
    """Match % that a reference human's noise-free run reaches against its recording.

    ``human`` is a :class:`~nlk.calibration.reference_human.ReferenceHuman`; its
    noise-free part has the same delay, lag, vehicle and path, and no motor noise, wander,
    perception noise or inattention. ``windows`` default to the validation windows of
    :func:`split_windows`.
    """
    if windows is None:
        windows = split_windows(geo)[1]
    ev = evaluate(geo, windows, [human.noise_free_profile()], human.vehicle)
    return match_table(ev)
