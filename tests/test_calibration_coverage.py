"""Do the fit's 95 % intervals cover the truth? Round trips on NLK's own reference human.

Each round trip draws a driver around one of the built-in profiles (every candidate
parameter of the fit moved by 0.3 of its spread between drivers, a stable loop), records
its reference human on the four-curve road of test_calib_fit.py, fits it from the built-in
starts and counts, over the parameters the fit reports as determined, how many 95 %
intervals hold the driver's true value (the reference human's delay and lag included). The
issue's floor is 90 % over 20 round trips (``-m long``; measured 168 of 174, 96.6 %; the misses
are mostly ``cut_m`` of aggressive drivers, fitted shallower than drawn); the default suite runs one.
"""

import dataclasses

import numpy as np
import pytest

from nlk.calibration.evaluation import PARAMS, make_profile
from nlk.calibration.fit import DEFAULT_FIT, fit_profile
from nlk.calibration.reference_human import ReferenceHuman, record
from nlk.plugin.logs.geometry import build_geometry
from nlk.plugin.profiles import load_profile
from nlk.plugin.stability import slowest_decay_per_s
from test_calib_fit import SHORT

SPEC = {p[1]: p for p in PARAMS}
#: Spread of the drawn drivers around the built-ins, in prior scales.
SPREAD = 0.3


def drawn_human(seed: int) -> ReferenceHuman:
    """The reference human of round trip ``seed`` (styles in turn)."""
    base = load_profile(("balanced", "cautious", "aggressive")[seed % 3])
    rng = np.random.default_rng(seed)
    while True:
        x = []
        for k in DEFAULT_FIT:
            group, _, lo, hi, _, scale = SPEC[k]
            v = getattr(base.driver if group == "driver" else base.path, k)
            x.append(float(np.clip(v + SPREAD * scale * rng.standard_normal(), lo, hi)))
        prof = make_profile(base, DEFAULT_FIT, x)
        prof = dataclasses.replace(prof, driver=prof.driver.replace(noise_std_deg=base.driver.noise_std_deg,
                                                                    wander_std_m=base.driver.wander_std_m))
        if slowest_decay_per_s(prof.driver) > 0.15:
            return ReferenceHuman(prof)


def round_trip(seed: int):
    """``(covered, fitted, misses)`` of one round trip."""
    h = drawn_human(seed)
    geo = build_geometry(record([h], SHORT, [29.06], seed=seed)[0])
    res = fit_profile(None, geometry=geo, max_nfev=4, noise=False)
    covered, misses = 0, []
    fitted = [p for p in res.parameters if p.fitted]
    for p in fitted:
        truth = getattr(h.profile.driver if p.group == "driver" else h.profile.path, p.name)
        if p.covers(truth):
            covered += 1
        else:
            misses.append((p.name, truth, p.value, p.ci95))
    return covered, len(fitted), misses


def test_one_round_trip_covers_the_truth():
    covered, fitted, misses = round_trip(2)
    print(covered, "of", fitted, misses)
    assert fitted >= 6                      # the log determines most of the path and gains
    assert covered >= 0.9 * fitted, misses


@pytest.mark.long
def test_intervals_cover_the_truth_in_90_percent_of_20_round_trips():
    total = covered = 0
    for seed in range(20):
        c, n, misses = round_trip(seed)
        print(f"round trip {seed}: {c} of {n} intervals cover the truth", misses)
        covered, total = covered + c, total + n
    print(f"coverage {covered}/{total} = {covered / total:.3f}")
    assert covered >= 0.9 * total
