"""Issue 17's acceptance: calibration on logs of the independent driver (``-m long``).

The six logs of :func:`nlk.calibration.independent_driver.make_independent_logs` (MacAdam's
preview driver on its own tyre vehicle, three styles x 65 and 75 mph, one clothoid road of
3.25-3.75 m lanes) are calibrated as a user would (:func:`nlk.calibration.calibrate.calibrate`).
They are a test of robustness to model mismatch: none of the fit's defaults was tuned on them.
The figures are printed (``-s``) for the report.
"""

import json

import pytest

from nlk.calibration.behaviour import BY_CLASS
from nlk.calibration.calibrate import calibrate
from nlk.calibration.closedloop import simulate_like
from nlk.calibration.evaluation import drive_match, noise_free
from nlk.calibration.independent_driver import LOG_SET, make_independent_logs
from nlk.calibration.label import label
from nlk.plugin.logs.geometry import build_geometry

pytestmark = pytest.mark.long

CHANNELS = ("near angle", "far angle", "lateral offset")
#: The issue's floors: points below the noise-free ceiling (whole log, L2), per style.
CEILING_GAP = {"balanced": 8.0, "aggressive": 8.0, "cautious": 12.0}


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory):
    out = tmp_path_factory.mktemp("independent")
    made = make_independent_logs(out, seed=17)
    res = {}
    for (style, mph), rec, free in zip(LOG_SET, made["recordings"], made["noise_free"]):
        geo = build_geometry(rec)
        summ = calibrate([rec], out=out / f"{style}_{mph}.json", say=lambda *a: None)
        prof = summ["profile"]
        fit_m = drive_match(geo, simulate_like(noise_free(prof), rec, geometry=geo))
        ceil_m = drive_match(geo, free)
        res[(style, mph)] = {"label": label(geo), "calibration": prof.calibration, "fit": fit_m, "ceiling": ceil_m}
        print(json.dumps({"log": rec.name, "label": res[(style, mph)]["label"]["label"],
                          "confidence": res[(style, mph)]["label"]["confidence"],
                          "fit_L2": {k: fit_m[k]["L2"] for k in CHANNELS},
                          "ceiling_L2": {k: ceil_m[k]["L2"] for k in CHANNELS},
                          "inside_by_class": {k: (round(v["log"], 3), round(v["mean"], 3)) for k, v in
                                              prof.calibration["behaviour_per_log"][rec.name][BY_CLASS].items()},
                          "fitted": list(prof.calibration["fitted_parameters"]),
                          "shortfalls": prof.calibration["shortfalls"]}), flush=True)
    return res


def test_the_report_compares_with_the_generators_ceiling(calibrated):
    """calibrate finds the independent driver's rerun from the sidecar: its Match % on the
    validation curves is the ceiling beside the fit, and a gap of more than 8 points is
    reported in words."""
    for (style, mph), r in calibrated.items():
        cal = r["calibration"]
        (name,) = cal["noise_ceiling_per_log"]
        ceil = cal["noise_ceiling_per_log"][name]
        val = cal["match_percent_validation"]
        for ch in CHANNELS:
            assert 0 < ceil[ch]["L2"] < 100
            said = any(s.startswith(f"{name}, {ch}: Match % L2") for s in cal["shortfalls"])
            assert said == (val[ch]["L2"] < ceil[ch]["L2"] - 8.0), (style, mph, ch)


def _cases(failing: dict):
    """LOG_SET as parameters; the logs in ``failing`` (key: measured reason) are strict xfails."""
    return [pytest.param(k, id=f"{k[0]}_{k[1]}", marks=pytest.mark.xfail(reason=failing[k], strict=True))
            if k in failing else pytest.param(k, id=f"{k[0]}_{k[1]}") for k in LOG_SET]


_BALANCED_LABEL = ("measured (issue 17): labelled cautious (0.66 at 65 mph, 0.63 at 75): the driver's inside "
                   "offset (0.24 m) and jaggedness (0.56 deg) lie between the balanced and cautious profiles' "
                   "(0.39 / 0.31 and 0.11 / 0.62) on this road")


@pytest.mark.parametrize("key", _cases({("balanced", 65): _BALANCED_LABEL, ("balanced", 75): _BALANCED_LABEL}))
def test_label_with_confidence(calibrated, key):
    lab = calibrated[key]["label"]
    assert lab["label"] == key[0] and lab["confidence"] >= 0.8, lab


@pytest.mark.parametrize("key", _cases({
    ("aggressive", 65): "measured (issue 17): 4 of 9 classes off (left 1000-1200 m 0.31 m too little, left 400-600 m "
                        "0.20 m too deep, left 200-400 m and right 800-1000 m 0.11 m too little)",
    ("aggressive", 75): "measured (issue 17): 2 of 9 classes 0.22 m too little (left 1000-1200 m, right 600-800 m)",
    ("balanced", 65): "measured (issue 17): left 800-1000 m 0.17 m too deep",
    ("balanced", 75): "measured (issue 17): 2 of 9 classes off (left 1000-1200 m 0.21 m too little, left 400-600 m "
                      "0.11 m too deep)",
    ("cautious", 75): "measured (issue 17): left 400-600 m 0.104 m too little"}))
def test_inside_offset_per_curve_class(calibrated, key):
    cal = calibrated[key]["calibration"]
    (check,) = cal["behaviour_per_log"].values()
    gaps = {k: v["mean"] - v["log"] for k, v in check[BY_CLASS].items()}
    assert gaps and all(abs(g) <= 0.1 for g in gaps.values()), gaps


@pytest.mark.parametrize("key", _cases({
    ("aggressive", 65): "measured (issue 17): 51.2 / 89.3 / 52.7 against a ceiling of 77.2 / 93.0 / 78.1: the "
                        "two-point model family does not follow MacAdam's aggressive preview driver",
    ("aggressive", 75): "measured (issue 17): 53.2 / 90.5 / 54.4 against 73.5 / 92.6 / 74.2"}))
def test_noise_free_drive_reaches_the_ceiling(calibrated, key):
    fit, ceil = calibrated[key]["fit"], calibrated[key]["ceiling"]
    for ch in CHANNELS:
        assert fit[ch]["L2"] >= ceil[ch]["L2"] - CEILING_GAP[key[0]], (ch, fit[ch], ceil[ch])
