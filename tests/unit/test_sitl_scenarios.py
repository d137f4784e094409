"""Scenario files: every shipped one loads, they compose, bad files give clear errors."""

import pytest

from nrd.core.config import ConfigError
from sitl_mock.scenarios import Scenario, list_scenarios, load_scenarios


@pytest.mark.parametrize("name", list_scenarios())
def test_every_shipped_scenario_loads_and_says_what_to_expect(name):
    s = load_scenarios(name)
    assert s.name == name and s.expects and s.outcome and s.description


def test_default_and_composition():
    assert load_scenarios(None) == Scenario()
    s = load_scenarios("realistic,pose_dropout")
    assert s.name == "realistic+pose_dropout"
    assert s.estimator.delay_s == 0.005 and [e.kind for e in s.events] == ["pose_dropout"]
    assert s.link.uplink.latency_s == 0.0075


def test_events_sorted_by_time(tmp_path):
    p = tmp_path / "s.yaml"
    p.write_text("events:\n  - {t_s: 5, kind: battery_soc, soc: 0.2}\n  - {t_s: 1, kind: pose_dropout, duration_s: 1}\n")
    assert [e.t_s for e in load_scenarios(str(p)).events] == [1.0, 5.0]


@pytest.mark.parametrize("text,needle", [
    ("wind: {mean_ned_mps: [1, 2]}", "wind.mean_ned_mps: expected a list of 3"),
    ("events:\n  - {t_s: 1, kind: explode}", "events[0].kind: 'explode' is not allowed"),
    ("link: {uplink: {loss: 1.5}}", "link.uplink.loss: 1.5 is out of range"),
    ("estimator: {delay_s: -1}", "estimator.delay_s: -1.0 s is out of range"),
    ("vehicel: {}", "vehicel: unknown key"),
    ("events:\n  - {kind: pose_dropout}", "events[0].t_s: required key is missing"),
])
def test_bad_scenarios_name_file_key_and_range(tmp_path, text, needle):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as exc:
        load_scenarios(str(p))
    assert needle in str(exc.value) and "bad.yaml" in str(exc.value)


def test_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(ConfigError, match="shipped scenarios: .*pose_dropout"):
        load_scenarios("no_such_scenario")
