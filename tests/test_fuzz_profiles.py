"""Fuzzed profile JSON: the loader accepts a valid profile or refuses it with one line."""

import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nlk.plugin.errors import ProfileError
from nlk.plugin.profiles import load_profile

json_values = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6)
                           | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
                           lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=12), c, max_size=3),
                           max_leaves=6)
keys = st.sampled_from(["near_gain_p", "far_gain_i", "reaction_delay_s", "cut_m", "swing_m", "bogus",
                        "steering_ratio", "noise_std_deg", "perception_hz"])
sections = st.sampled_from(["driver", "path", "vehicle", "calibration", "label", "format", "x"])
profiles = st.dictionaries(sections, st.dictionaries(keys, json_values, max_size=3) | json_values, max_size=4)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=profiles)
def test_loader_accepts_or_refuses_with_one_line(tmp_path, data):
    path = tmp_path / "fuzz.json"
    path.write_text(json.dumps(data))
    try:
        p = load_profile(path)
    except ProfileError as exc:
        msg = str(exc)
        assert msg.startswith(str(path)) and "\n" not in msg
    else:
        assert p.driver is not None


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=40))
def test_garbage_text_refused(tmp_path, text):
    path = tmp_path / "g.json"
    path.write_text(text)
    try:
        load_profile(path)
    except ProfileError as exc:
        assert "\n" not in str(exc)
