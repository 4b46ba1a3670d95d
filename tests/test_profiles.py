"""Profiles: built-ins, JSON round trip, validation messages, stability refusal."""

import json

import pytest

from nlk.plugin.driver import DriverParams
from nlk.plugin.errors import ProfileError
from nlk.plugin.profiles import BUILTIN, load_profile, save_profile
from nlk.plugin.stability import check_stability


def test_builtins_load_with_labels():
    for name in BUILTIN:
        p = load_profile(name)
        assert p.name == name and p.label == name


def test_round_trip(tmp_path):
    p = load_profile("aggressive")
    path = save_profile(p, tmp_path / "agg.json")
    q = load_profile(path)
    assert q == p
    assert path.read_text() == save_profile(q, tmp_path / "again.json").read_text()


def _write(tmp_path, data, name="p.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return str(path)


@pytest.mark.parametrize("data,msg", [
    ({"driver": {"near_gain_pp": 0.1}}, r"p\.json: driver: unknown key 'near_gain_pp' \(did you mean 'near_gain_p'\?\)"),
    ({"driver": {"near_gain_p": "high"}}, r"p\.json: driver: key 'near_gain_p' must be a number, got str"),
    ({"driver": {"near_gain_p": True}}, r"key 'near_gain_p' must be a number, got bool"),
    ({"path": {"cut_m": 9.0}}, r"p\.json: path: PathParams\.cut_m = 9\.0 is out of range \[-2\.0, 3\.0\] m"),
    ({"colour": "red"}, r"p\.json: unknown key 'colour'"),
    ({"label": "sporty"}, r"p\.json: key 'label' is 'sporty', expected one of"),
    ({"format": "nlk-profile/9"}, r"key 'format' is 'nlk-profile/9'"),
    ({"vehicle": {"steering_ratio": 0.1}}, r"p\.json: vehicle: VehicleParams\.steering_ratio = 0\.1 is out of range"),
    ([1, 2], r"p\.json: a profile must be a JSON object"),
    ("{not json", r"p\.json: not valid JSON at line 1 column 2"),
    ({"driver": []}, r"p\.json: driver: expected a JSON object"),
])
def test_bad_profiles_one_line_errors(tmp_path, data, msg):
    with pytest.raises(ProfileError, match=msg) as exc:
        load_profile(_write(tmp_path, data))
    assert "\n" not in str(exc.value)


def test_missing_file_message(tmp_path):
    with pytest.raises(ProfileError, match="no such profile; give a built-in name"):
        load_profile(str(tmp_path / "nope.json"))


def test_partial_profile_takes_defaults(tmp_path):
    p = load_profile(_write(tmp_path, {"name": "mine", "driver": {"near_gain_p": 0.06}}))
    assert p.driver.near_gain_p == 0.06 and p.driver.far_gain_p == DriverParams().far_gain_p
    assert p.label == "custom"


def test_vehicle_override(tmp_path):
    p = load_profile(_write(tmp_path, {"vehicle": {"steering_ratio": 14.0}}))
    assert p.vehicle().steering_ratio == 14.0


def test_stability_check_refuses_unstable_driver():
    with pytest.raises(ProfileError, match=r"unstable at 10\.0 m/s"):
        check_stability(DriverParams(near_gain_p=0.5, near_gain_i=0.5, far_gain_p=0.05), where="x.json")
    assert check_stability(load_profile("balanced").driver) < 0


def test_parameters_are_frozen():
    p = load_profile("balanced")
    with pytest.raises(Exception):
        p.driver.near_gain_p = 1.0


@pytest.mark.parametrize("key", ["\n", "a\nb", "tab\there", "quote'd"])
def test_unknown_key_with_control_characters_stays_one_line(tmp_path, key):
    """A key with a newline (found by the fuzz test) is shown escaped: the error is one line."""
    p = tmp_path / "p.json"
    p.write_text(json.dumps({"driver": {key: 1.0}}))
    with pytest.raises(ProfileError) as e:
        load_profile(p)
    msg = str(e.value)
    assert "\n" not in msg and "\t" not in msg and msg.startswith(str(p)) and "unknown key" in msg
    assert repr(key) in msg
