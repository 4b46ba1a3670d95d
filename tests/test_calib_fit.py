"""Closed-loop fit, noise ceiling, NARX, label round trip (short logs; full length: -m long)."""

import numpy as np
import pytest

from nlk.calibration.fit import fit_profile, noise_ceiling, split_windows
from nlk.calibration.label import label
from nlk.calibration.narx import identify
from nlk.calibration.reference_human import ReferenceHuman, record
from nlk.calibration.roadlog import build_geometry
from nlk.plugin.road import sections_polyline

PROFILES = ("balanced", "cautious", "aggressive")
#: 4 curves: 2 to estimate, 2 to validate (about 2.5 minutes at 65 mph)
SHORT = sections_polyline([("straight", 500, 0), ("curve", 880, 740.0), ("straight", 400, 0),
                           ("curve", 880, -650.0), ("straight", 400, 0), ("curve", 880, 860.0),
                           ("straight", 400, 0), ("curve", 880, -700.0), ("straight", 400, 0)])


@pytest.fixture(scope="module")
def short_logs():
    hs = [ReferenceHuman(p) for p in PROFILES]
    logs = record(hs, SHORT, [29.06] * 3, seed=7)
    return {p: (h, lg, build_geometry(lg)) for p, h, lg in zip(PROFILES, hs, logs)}


@pytest.mark.parametrize("name", PROFILES)
def test_label_round_trip(short_logs, name):
    _, _, geo = short_logs[name]
    assert label(geo)["label"] == name


# cautious: on two validation curves its near-angle and offset ceilings are about 20 % (the
# jagged steering buries its small cut in noise) and a short fit misses them by more than 5
# points; its full-length check is in test_calib_long.py
@pytest.mark.parametrize("name", ["balanced", "aggressive"])
def test_fit_within_5_points_of_ceiling(short_logs, name):
    h, _, geo = short_logs[name]
    res = fit_profile(None, geometry=geo, max_nfev=4, noise=False)
    ceil = noise_ceiling(geo, h)
    print(name, "fit", res.validation, "ceiling", ceil)
    for ch in ("near angle", "far angle", "lateral offset"):
        assert res.validation[ch]["L2"] >= ceil[ch]["L2"] - 5.0, ch
    assert res.start == name


def test_noise_levels_estimated(short_logs):
    h, _, geo = short_logs["cautious"]
    res = fit_profile(None, geometry=geo, max_nfev=2)
    # the cautious driver's motor noise is 0.9 deg; the human adds perception noise and inattention
    assert 0.4 < res.noise_std_deg < 2.0
    assert 0.0 < res.wander_std_m < 0.3
    assert res.profile.driver.noise_std_deg == pytest.approx(res.noise_std_deg)


def test_narx_free_run(short_logs):
    _, _, geo = short_logs["aggressive"]
    est, val = split_windows(geo)
    ident = identify(geo, est, val)
    print({k: v["validation"] for k, v in ident.items()})
    assert ident["narx"]["validation"]["L2"] > 60.0
    assert ident["hammerstein_wiener"]["validation"]["L2"] > 50.0


def test_multi_log_fit(short_logs):
    geos = [short_logs["balanced"][2], build_geometry(record([ReferenceHuman("balanced")], SHORT, [33.5],
                                                             seed=3)[0])]
    geos[1].name = "second.csv"
    res = fit_profile(None, geometry=geos, max_nfev=1, noise=False)
    assert set(res.per_log) == {geos[0].name, "second.csv"}
    assert res.n_estimation == 4 and res.n_validation == 4
    for v in res.per_log.values():
        assert v["validation"]["far angle"]["L2"] > 50
