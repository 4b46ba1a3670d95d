"""The compiled kernel against the numpy reference it replaces, piece by piece and whole.

Every fast path of the closed loop is checked against the code it stands in for: the fused
Fleet step (``kernel="compiled"`` vs ``kernel="numpy"``), the road lookups, the exact ZOH,
the block reads of the noise streams, and the loop rewrites of the preferred path.
"""

import dataclasses
import re

import numba
import numpy as np
import pytest
from numpy.testing import assert_allclose

from nlk.plugin import kernel
from nlk.plugin.errors import SettingError
from nlk.plugin.curves import CURVE_CURVATURE, find_curves
from nlk.plugin.driver import DriverArray, _keyframe_curve, smootherstep
from nlk.plugin.fleet import Fleet
from nlk.plugin.profiles import builtin_profiles
from nlk.plugin.road import RoadLines, arc_polyline
from nlk.plugin.vehicle import VehicleParams, _as_arrays, discretize_zoh, discretize_zoh_2x2, lateral_matrices
from conftest import make_two_lane_road

STATE = {"vehicle": ("x_m", "y_m", "yaw_rad", "beta_rad", "yaw_rate_radps"),
         "driver": ("delta_f", "integral", "noise", "wander_m"),
         "fleet": ("s_m", "d_m", "e_near", "e_far", "feedforward", "desired_offset_m")}




def _fleet(kern, lines, a, b, n=12):
    profs = builtin_profiles()
    slow = dataclasses.replace(profs[1], name="slow perception",
                               driver=dataclasses.replace(profs[1].driver, perception_hz=12.5))
    mix = [profs[0], profs[1], profs[2], slow]
    f = Fleet(lines, [mix[i % 4] for i in range(n)], [a if i % 3 else b for i in range(n)],
              keys=[f"veh{i}" for i in range(n)], seed=11, kernel=kern)
    f.place(np.linspace(20.0, 600.0, n), np.linspace(-0.3, 0.3, n), 0.0, np.linspace(8.0, 33.0, n))
    return f


def _drive(kern, seed=0):
    """A run touching every branch: mixed perception rates, blocks of 1-10 steps, speeds
    below the kinematic threshold, lane changes with ramps, inattention, perception noise,
    offset caps."""
    rng = np.random.default_rng(seed)
    lines, a, b = make_two_lane_road()
    f = _fleet(kern, lines, a, b)
    n = f.n
    v = np.linspace(2.0, 34.0, n)
    for block in range(40):
        if block == 10:
            f.change_line([1, 4], [b, b], 4.0)          # onto the left lane: a ramp runs
        if block == 25:
            f.change_line([0], [a], 3.0)
        if block == 15:
            f.offset_cap_m[2:5] = (-0.1, 0.15)          # an occupied lane beside: capped paths
        if block == 33:
            f.offset_cap_m[2:5] = (-np.inf, np.inf)
        f.inattentive = rng.random(n) < 0.2 if block % 7 == 3 else np.zeros(n, bool)
        f.perception_noise_rad = rng.normal(0.0, 0.002, (n, 2)) if block % 5 == 1 else np.zeros((n, 2))
        f.advance(v * (1.0 + 0.02 * np.sin(block)), int(rng.integers(1, 11)))
    return f


def test_compiled_fleet_matches_the_numpy_reference():
    ref, fast = _drive("numpy"), _drive("compiled")
    assert ref.step_count == fast.step_count > 150
    for part, names in STATE.items():
        for name in names:
            r = getattr(ref if part == "fleet" else getattr(ref, part), name)
            c = getattr(fast if part == "fleet" else getattr(fast, part), name)
            assert_allclose(c, r, rtol=0, atol=1e-9, err_msg=f"{part}.{name}")
    for name in vars(ref.angles):
        assert_allclose(getattr(fast.angles, name), getattr(ref.angles, name), rtol=0, atol=1e-8, err_msg=name)
    assert np.array_equal(ref.driver._chunk_pos, fast.driver._chunk_pos)
    assert_allclose(fast.driver._delay_line(ref.driver._buf_len), ref.driver._delay_line(ref.driver._buf_len),
                    rtol=0, atol=1e-9)
    # the run did what it claims: lane-change ramps, slow vehicles, wandering offsets
    assert fast.angles is fast._ang_view                  # the compiled path ran
    assert np.any(fast._extra_from != 0.0) and fast.vehicle._kin_min > 2.0
    # straights ahead (no tangent search) and curves both ways, at the end
    assert {0.0, 1.0, -1.0} <= set(fast.angles.side.tolist())
    assert np.ptp(fast.d_m) > 0.1


def test_advance_equals_single_steps():
    lines, a, b = make_two_lane_road()
    one, block = _fleet("compiled", lines, a, b), _fleet("compiled", lines, a, b)
    v = np.full(one.n, 27.0)
    for _ in range(30):
        one.step(v)
    block.advance(v, 30)
    for name in STATE["vehicle"]:
        assert np.array_equal(getattr(one.vehicle, name), getattr(block.vehicle, name)), name
    assert np.array_equal(one.s_m, block.s_m)


@pytest.mark.parametrize("kern", ["compiled", "numpy"])
def test_held_vehicles_are_put_back_as_they_were(kern):
    """held_state/restore_state (an ego waiting at a stop): the held rows' state, perception
    and delay line are as before the steps, the other rows moved on."""
    lines, a, b = make_two_lane_road()
    f = _fleet(kern, lines, a, b)
    v = np.full(f.n, 20.0)
    f.advance(v, 7)
    rows = np.array([2, 5])
    held = f.held_state(rows)
    before = {(part, name): np.copy(getattr(f if part == "fleet" else getattr(f, part), name))
              for part, names in STATE.items() for name in names}
    angles = {k: np.copy(x) for k, x in vars(f.angles).items()}
    f.advance(v, 25)
    f.restore_state(held)
    others = np.setdiff1d(np.arange(f.n), rows)
    for (part, name), was in before.items():
        now = getattr(f if part == "fleet" else getattr(f, part), name)
        assert_allclose(now[rows], was[rows], rtol=0, atol=0, err_msg=f"{part}.{name}")
    assert np.all(f.s_m[others] > before[("fleet", "s_m")][others] + 4.0)    # 0.25 s at 20 m/s
    for k, x in vars(f.angles).items():
        assert_allclose(x[rows], angles[k][rows], rtol=0, atol=0, err_msg=k)
    line = f.driver._buf[rows]          # the delay line holds the current errors
    assert_allclose(line, np.broadcast_to(np.column_stack([f.e_near[rows], f.e_far[rows], f.feedforward[rows]])[:, None],
                                          line.shape), rtol=0, atol=0)
    f.advance(v, 5)                     # and steps on from there
    assert np.all(f.s_m[rows] > before[("fleet", "s_m")][rows] + 0.9)


def test_thread_count_does_not_change_the_numbers(monkeypatch):
    lines, a, b = make_two_lane_road()
    runs = []
    for threads in ("1", str(numba.config.NUMBA_NUM_THREADS)):
        monkeypatch.setenv("NLK_THREADS", threads)
        f = _fleet("compiled", lines, a, b, n=kernel.PARALLEL_MIN_VEHICLES + 16)
        f.advance(np.full(f.n, 30.0), 200)
        runs.append(f)
    for name in STATE["vehicle"]:
        assert np.array_equal(getattr(runs[0].vehicle, name), getattr(runs[1].vehicle, name)), name
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS      # restored after the call


@pytest.mark.parametrize("raw", ["0", "two", "-3", "1.5"])
def test_bad_thread_setting_is_refused_in_one_line(monkeypatch, raw):
    monkeypatch.setenv("NLK_THREADS", raw)
    lines, a, _ = make_two_lane_road()
    with pytest.raises(SettingError, match=rf"^environment NLK_THREADS='{re.escape(raw)}': expected a whole "
                                           r"number of threads >= 1 \(unset it for one thread\)$"):
        Fleet(lines, ["balanced"], [a])


def test_unknown_kernel_is_refused():
    lines, a, _ = make_two_lane_road()
    with pytest.raises(ValueError, match=r"Fleet: kernel must be one of 'compiled', 'numpy', got 'fortran'"):
        Fleet(lines, ["balanced"], [a], kernel="fortran")


def test_compiled_road_lookups_match_roadlines():
    lines, a, b = make_two_lane_road()
    rng = np.random.default_rng(4)
    line = rng.integers(0, 2, 500)
    s = rng.uniform(-30.0, lines.length[line] + 30.0)
    for got, want in zip(kernel.frame(lines, line, s), lines.frame(line, s)):
        assert_allclose(got, want, rtol=0, atol=1e-12)
    x, y = lines.point_at(line, s, rng.uniform(-2.0, 2.0, 500))
    # close hints (a tracked vehicle) and hints far enough off for the window search
    for err in (0.05, 6.0):
        hint = s + rng.uniform(-err, err, 500)
        for got, want in zip(kernel.track(lines, line, x, y, hint),
                             lines.project(line, x, y, s_hint=hint, hint_is_close=True)):
            assert_allclose(got, want, rtol=0, atol=1e-9)


@pytest.mark.parametrize("speed", [0.5, 3.0, 12.0, 33.5, 45.0, 80.0])
def test_compiled_zoh_matches_the_closed_form_and_expm(speed):
    rng = np.random.default_rng(int(speed * 10))
    params = [VehicleParams(mass_kg=rng.uniform(800, 3000), yaw_inertia_kgm2=rng.uniform(800, 6000),
                            cornering_stiffness_front_npr=rng.uniform(2e4, 2e5),
                            cornering_stiffness_rear_npr=rng.uniform(2e4, 2e5)) for _ in range(30)]
    p = _as_arrays(params)
    A, B = lateral_matrices(p, np.full(30, speed))
    Ad, Bd = discretize_zoh_2x2(A, B, 0.01)
    Ae, Be = discretize_zoh(A, B, 0.01)
    Ak, Bk = np.zeros((30, 2, 2)), np.zeros((30, 2))
    for i in range(30):
        a00, a01, a10, a11, Bk[i, 0], Bk[i, 1] = kernel.zoh_one(
            p["mass_kg"][i], p["yaw_inertia_kgm2"][i], p["cg_to_front_m"][i], p["cg_to_rear_m"][i],
            p["cornering_stiffness_front_npr"][i], p["cornering_stiffness_rear_npr"][i], speed, 0.01)
        Ak[i] = ((a00, a01), (a10, a11))
    assert_allclose(Ak, Ad, rtol=1e-12, atol=1e-15)
    assert_allclose(Bk, Bd, rtol=1e-11, atol=1e-16)
    assert_allclose(Ak, Ae, rtol=1e-11, atol=1e-14)
    assert_allclose(Bk, Be, rtol=1e-10, atol=1e-15)


def test_noise_blocks_are_the_stream_step_by_step():
    profs = builtin_profiles()

    def drivers():
        return DriverArray([profs[i % 3].driver for i in range(6)], [16.0] * 6, [500.0] * 6, [800.0] * 6,
                           0.01, 3, [f"k{i}" for i in range(6)])

    one, plan = drivers(), drivers()
    chunk = one._chunk.shape[1]
    for d in (one, plan):                # every phase of running out, including exhausted
        d._chunk_pos = np.array([0, chunk - 30, chunk - 10, chunk - 1, chunk, 5])
    for steps in (10, 7, 1, 30, chunk + 3, 3 * chunk + 5, 3):
        want = np.stack([one._white() for _ in range(steps)], axis=1)
        pos, short, extra = plan.white_plan(steps)
        got = np.empty_like(want)
        for i in range(6):
            got[i] = extra[short[i]] if short[i] >= 0 else plan._chunk[i, pos[i]:pos[i] + steps]
        assert np.array_equal(got, want), steps
        assert np.array_equal(one._chunk_pos, plan._chunk_pos)


def _find_curves_loop(s, kappa, smooth_m=20.0, threshold=CURVE_CURVATURE):
    """The run detection of find_curves as the element loop it was (reference)."""
    ds = s[1] - s[0]
    n = max(int(round(smooth_m / ds)), 1)
    k = np.convolve(np.pad(kappa, (n // 2, n - 1 - n // 2), mode="edge"), np.ones(n) / n, mode="valid")
    sign = np.where(k > threshold, 1, np.where(k < -threshold, -1, 0))
    runs, i = [], 0
    while i < len(s):
        if sign[i] == 0:
            i += 1
            continue
        j = i
        while j + 1 < len(s) and sign[j + 1] == sign[i]:
            j += 1
        runs.append((i, j, int(sign[i])))
        i = j + 1
    return runs


def test_find_curves_runs_match_the_element_loop():
    rng = np.random.default_rng(2)
    for _ in range(100):
        m = int(rng.integers(3, 600))
        s = np.arange(m) * 1.0
        kappa = np.repeat(rng.choice([-2e-3, 0.0, 1.5e-3], m // 9 + 1), 9)[:m] * rng.uniform(0.5, 2.0)
        got = find_curves(s, kappa, min_length_m=0.0, merge_gap_m=-1.0)
        want = _find_curves_loop(s, kappa)
        assert [(c.start_m, c.end_m, c.sign) for c in got] == \
            [(s[i], s[j], sg) for i, j, sg in want]


def test_keyframe_curve_slices_match_the_masks():
    s = np.arange(0.0, 300.0, 0.7)
    keys = [(10.0, 0.0), (55.5, 0.4), (55.5, 0.4), (120.0, -0.2), (299.0, 0.0)]
    want = np.zeros_like(s)
    for (s0, v0), (s1, v1) in zip(keys[:-1], keys[1:]):
        if s1 > s0:
            sel = (s >= s0) & (s < s1)
            want[sel] = v0 + (v1 - v0) * smootherstep((s[sel] - s0) / (s1 - s0))
    assert np.array_equal(_keyframe_curve(s, keys), want)


def test_arc_driven_by_both_kernels_keeps_the_lane():
    """A plain sanity run: on a 620 m arc both kernels keep a vehicle within 1 m of the centre,
    and after 3000 steps (the compiled one in calls of 7 steps, its cos and sin of the course
    turned between exact ones) their poses still agree to rounding."""
    lines = RoadLines()
    a = lines.add(arc_polyline(620.0, 1500.0, step_m=1.0), 4.0)
    got = {}
    for kern in ("numpy", "compiled"):
        f = Fleet(lines, ["balanced"], [a], seed=3, kernel=kern)
        f.place(10.0, 0.0, 0.0, 30.0)
        for _ in range(3000 // 7):
            f.advance(30.0, 7)
        f.advance(30.0, 3000 % 7)
        assert abs(float(f.d_m[0])) < 1.0, kern
        got[kern] = (f.vehicle.x_m[0], f.vehicle.y_m[0], f.vehicle.yaw_rad[0], f.d_m[0])
    assert_allclose(got["compiled"], got["numpy"], rtol=0, atol=1e-8)


def test_external_force_and_moment_compiled_equal_numpy():
    """A crosswind-like pulse (lateral force and yaw moment on some bodies, changed between
    calls, zero on the others) moves the cars alike in both kernels; without it the compiled
    numbers are bit-identical to a fleet that never had the input set."""
    lines, a, b = make_two_lane_road()
    runs = {}
    for kern in ("numpy", "compiled", "none"):
        f = _fleet("numpy" if kern == "numpy" else "compiled", lines, a, b)
        v = np.linspace(2.0, 34.0, f.n)
        for block in range(30):
            if kern != "none":
                on = (block >= 5) & (block < 18)
                f.vehicle.force_y_n = np.where(np.arange(f.n) % 3 == 0, 0.0, 1800.0 * on * np.sin(0.3 * block))
                f.vehicle.moment_z_nm = np.where(np.arange(f.n) % 4 == 1, -900.0 * on, 0.0)
            f.advance(v, 1 + block % 7)
        runs[kern] = f
    ref, fast, none = runs["numpy"], runs["compiled"], runs["none"]
    for part, names in STATE.items():
        for name in names:
            r = getattr(ref if part == "fleet" else getattr(ref, part), name)
            c = getattr(fast if part == "fleet" else getattr(fast, part), name)
            assert_allclose(c, r, rtol=0, atol=1e-9, err_msg=f"{part}.{name}")
    pushed = np.arange(fast.n) % 3 != 0
    moved = np.abs(fast.vehicle.y_m - none.vehicle.y_m) + np.abs(fast.vehicle.x_m - none.vehicle.x_m)
    assert np.all(moved[pushed | (np.arange(fast.n) % 4 == 1)] > 1e-4)
    assert np.array_equal(moved[~pushed & (np.arange(fast.n) % 4 != 1)], np.zeros(int(np.sum(
        ~pushed & (np.arange(fast.n) % 4 != 1)))))


def test_compiled_health_check_matches_the_numpy_one():
    """Fleet.healthy: the compiled pass and the numpy code flag the same vehicles, one fault each."""
    lines = RoadLines()
    a = lines.add(arc_polyline(620.0, 1500.0, step_m=1.0), 4.0)
    faults = [("x_m", np.nan), ("yaw_rate_radps", np.inf), ("beta_rad", 0.6), ("yaw_rate_radps", -5.5),
              ("delta_f", np.nan), ("d_m", -np.inf), ("yaw_rad", np.nan)]
    masks = {}
    for kern in ("numpy", "compiled"):
        f = Fleet(lines, ["balanced"] * 9, [a] * 9, seed=3, kernel=kern)
        f.place(np.linspace(10.0, 500.0, 9), 0.0, 0.0, 30.0)
        f.advance(30.0, 20)
        for i, (name, value) in enumerate(faults, start=1):
            owner = f.driver if name == "delta_f" else f if name == "d_m" else f.vehicle
            getattr(owner, name)[i] = value
        masks[kern] = f.healthy()
    expected = np.array([True] + [False] * len(faults) + [True])
    np.testing.assert_array_equal(masks["numpy"], expected)
    np.testing.assert_array_equal(masks["compiled"], expected)


def test_advance_reports_health_before_and_after_as_healthy_does():
    """Fleet.advance(..., health=True): the compiled kernel's in-loop checks give what
    Fleet.healthy gives before and after the steps, for both kernels; a vehicle that is
    insane before or turns insane during the steps is stepped as by the numpy code, and one
    whose state is not finite is reported and left as it was (not stepped)."""
    lines = RoadLines()
    a = lines.add(arc_polyline(620.0, 1500.0, step_m=1.0), 4.0)
    got = {}
    for kern in ("numpy", "compiled"):
        f = Fleet(lines, ["balanced"] * 6, [a] * 6, seed=3, kernel=kern)
        f.place(np.linspace(10.0, 500.0, 6), 0.0, 0.0, 30.0)
        assert f.advance(30.0, 5) is None
        np.testing.assert_array_equal(f.advance(30.0, 20, health=True), np.ones(6, bool))
        f.vehicle.yaw_rate_radps[3] = 5.5           # spinning: insane before the steps
        f.vehicle.yaw_rate_radps[4] = 1.2           # sane before, insane after (a spin builds up)
        before = f.healthy()
        assert before.tolist() == [True, True, True, False, True, True]
        ok = f.advance(30.0, 40, health=True)
        np.testing.assert_array_equal(ok, before & f.healthy())
        got[kern] = (ok, f.vehicle.x_m.copy(), f.driver.delta_f.copy())
        assert f.advance(30.0, 0, health=True).shape == (6,)
    np.testing.assert_array_equal(got["numpy"][0], got["compiled"][0])
    assert_allclose(got["compiled"][1], got["numpy"][1], rtol=0, atol=1e-9)
    assert_allclose(got["compiled"][2], got["numpy"][2], rtol=0, atol=1e-12)
    # not finite: reported, not stepped (a NaN position would index the tables out of range)
    f = Fleet(lines, ["balanced"] * 3, [a] * 3, seed=3)
    f.place(np.array([10.0, 200.0, 400.0]), 0.0, 0.0, 30.0)
    f.advance(30.0, 5)
    f.vehicle.y_m[1] = np.nan
    x1 = float(f.vehicle.x_m[1])
    ok = f.advance(30.0, 30, health=True)
    assert ok.tolist() == [True, False, True]
    assert f.vehicle.x_m[1] == x1 and np.isnan(f.vehicle.y_m[1])


def test_move_front_to_matches_the_numpy_composition():
    """Fleet.move_front_to against its definition in numpy: project the front bumper
    (frames.model_to_sumo) on the target line, shift along the own line by the difference,
    turn by the line's curvature; a shift beyond the limit moves nothing."""
    from nlk.plugin.sumo.frames import model_to_sumo

    lines, a, b = make_two_lane_road()
    n = 8
    f = Fleet(lines, ["balanced", "aggressive"] * 4, [a, b] * 4, seed=2)
    f.place(np.linspace(60.0, 520.0, n), np.linspace(-0.4, 0.4, n), 0.0, 25.0)     # (S-curves: <= 600 m)
    f.advance(25.0, 50)
    assert (np.abs(f.d_m) < 1.0).all()
    f2cg = np.linspace(2.0, 3.5, n)
    target = np.array([a, a, b, b] * (n // 4))          # own line, or the parallel one
    veh = f.vehicle
    x0, y0, yaw0, s0 = veh.x_m.copy(), veh.y_m.copy(), veh.yaw_rad.copy(), f.s_m.copy()
    fx, fy, _ = model_to_sumo(x0, y0, yaw0, f2cg)
    s_front, d_front = lines.project(target, fx, fy)        # (a search along the whole line)
    want_shift = np.linspace(-0.3, 0.4, n)
    want_shift[5] = 7.0                                       # over the limit: left alone
    s_goal = s_front + want_shift
    shift, d = f.move_front_to(target, s_goal, f2cg, max_shift_m=5.0)
    # the projection is the tracking one, from the goal as hint (as the adapter's few-mm hints)
    s_proj, d_proj = lines.project(target, fx, fy, s_goal, hint_is_close=True)
    assert_allclose(shift, s_goal - s_proj, rtol=0, atol=1e-9)
    assert_allclose(d, d_proj, rtol=0, atol=1e-9)
    assert_allclose(shift, want_shift, rtol=0, atol=1e-3)
    assert_allclose(d, d_front, rtol=0, atol=1e-3)
    _, _, h, k, _ = lines.frame(f.line, s0)
    moved = np.abs(want_shift) <= 5.0
    sh = np.where(moved, shift, 0.0)
    assert_allclose(veh.x_m, x0 + sh * np.cos(h), rtol=0, atol=1e-9)
    assert_allclose(veh.y_m, y0 + sh * np.sin(h), rtol=0, atol=1e-9)
    assert_allclose(veh.yaw_rad, yaw0 + k * sh, rtol=0, atol=1e-12)
    assert_allclose(f.s_m, s0 + sh, rtol=0, atol=1e-12)
    # the offset and the heading error on the own line are kept (mm-sized shifts)
    s_after, d_after = lines.project(f.line, veh.x_m, veh.y_m, f.s_m, hint_is_close=True)
    _, d_before = lines.project(f.line, x0, y0, s0, hint_is_close=True)
    assert_allclose(d_after[moved], d_before[moved], rtol=0, atol=2e-4)


def test_paths_leaving_lane_compiled_equals_numpy():
    """Fleet.paths_leaving_lane (the adapter's occupied-lane rule) gives the same vehicles,
    preferred offsets, in-lane limits and lifted caps with the compiled pass as with its numpy
    code, on curves where some paths cut across a lane line and some stay inside."""
    lines, a, b = make_two_lane_road()
    fleets = {k: _fleet(k, lines, a, b, n=24) for k in ("numpy", "compiled")}
    out = {}
    for k, f in fleets.items():
        f.place(np.linspace(40.0, 900.0, f.n), 0.0, 0.0, 25.0)
        f.offset_cap_m[:] = (-0.2, 0.3)
        idx = np.flatnonzero(np.arange(f.n) % 4 != 3)        # (the others are not asked)
        speed = np.linspace(20.0, 30.0, idx.size)
        out[k] = f.paths_leaving_lane(idx, speed) + (f.offset_cap_m.copy(),)
    (rn, dn, ln, cn), (rc, dc, lc, cc) = out["numpy"], out["compiled"]
    np.testing.assert_array_equal(rc, rn)
    assert_allclose(dc, dn, rtol=0, atol=1e-12)
    assert_allclose(lc, ln, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(cc, cn)
    assert 2 <= rn.size <= 16 and (ln >= 0).all() and (np.abs(dn) > ln).all()
    lifted = np.isinf(cn).all(axis=1)
    assert lifted.sum() == 18 - rn.size and not lifted[3::4].any() and not lifted[rn].any()


def test_off_lane_finds_the_fronts_beyond_the_clipped_width():
    """kernel.off_lane against its numpy definition: not finite, or |d| not below the lane
    width at (line, s) clipped to [min, max]; a NaN arc length is off lane (no lookup)."""
    from nlk.plugin import kernel

    lines, a, b = make_two_lane_road()
    n = 40
    rng = np.random.default_rng(3)
    line = np.where(rng.random(n) < 0.5, a, b)
    s = rng.uniform(0.0, 900.0, n)
    d = rng.uniform(-5.0, 5.0, n)
    d[3], s[7], d[11] = np.nan, np.nan, np.inf
    for lo, hi in ((3.0, 10.0), (3.6, 3.8), (0.0, 1.0)):
        w = lines.width_at(line, np.where(np.isfinite(s), s, 0.0))
        lim = np.minimum(np.maximum(w, lo), hi)
        want = np.flatnonzero(~(np.isfinite(d) & np.isfinite(s) & (np.abs(d) < lim)))
        np.testing.assert_array_equal(kernel.off_lane(lines, line, s, d, lo, hi), want)
        assert {3, 7, 11} <= set(want.tolist()) and 3 < want.size < n


def test_hinted_projection_compiled_equals_numpy():
    """kernel.project_hinted against RoadLines.project with a hint and a window: the same
    nearest point and Newton steps, for hints up to the window away, on both lines, beside
    the line and beyond its ends."""
    from nlk.plugin import kernel

    lines, a, b = make_two_lane_road()
    rng = np.random.default_rng(4)
    n = 60
    line = np.where(rng.random(n) < 0.5, a, b)
    s_true = rng.uniform(-20.0, 920.0, n)
    x, y = lines.point_at(line, np.clip(s_true, 0.0, 900.0), rng.uniform(-3.0, 3.0, n))
    hint = s_true + rng.uniform(-40.0, 40.0, n)
    s_np, d_np = lines.project(line, x, y, s_hint=hint, window_m=50.0)
    s_k, d_k = kernel.project_hinted(lines, line, x, y, hint, 50.0)
    assert_allclose(s_k, s_np, rtol=0, atol=1e-9)
    assert_allclose(d_k, d_np, rtol=0, atol=1e-9)
    inside = (s_true > 5.0) & (s_true < 500.0)      # (the points were found, before the S-bend)
    assert_allclose(s_np[inside], s_true[inside], rtol=0, atol=0.02)
    assert inside.sum() > 20 and (s_true < 0.0).sum() >= 1
