"""log.on_write_error (#25 row 9): the config key, and a lockstep mission whose log disk fills in the track phase:
``continue`` completes it, ``land`` takes the safe path; both end landed and disarmed with the log degraded."""

from __future__ import annotations

import dataclasses

import pytest

from nrd.app.config import load_app_config
from nrd.core.config import ConfigError
from nrd.records import flightlog
from nrd.records.log_settings import LogSettings
from tests.unit.full_disk import FullDisk


def test_on_write_error_is_validated_and_named(tmp_path):
    assert LogSettings().on_write_error == "continue"
    with pytest.raises(ConfigError, match="on_write_error.*'crash' is not one of continue, land"):
        LogSettings(on_write_error="crash")
    from nrd.app.config import DEFAULT_CONFIG

    bad = tmp_path / "bad.yaml"
    text = DEFAULT_CONFIG.read_text()
    bad.write_text(text.replace("on_write_error: continue", "on_write_error: halt"))
    with pytest.raises(ConfigError) as err:
        load_app_config(bad)
    assert "bad.yaml" in str(err.value) and "log.on_write_error" in str(err.value) and "halt" in str(err.value)


@pytest.mark.parametrize("rule", ["continue", "land"])
def test_a_log_disk_filling_mid_track_never_ends_the_flight_badly(tmp_path, monkeypatch, rule):
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    disk = FullDisk()
    monkeypatch.setattr(flightlog, "open", disk.open, raising=False)
    monkeypatch.setattr(flightlog, "SUMMARY_RETRY_S", 0.0)
    cfg = load_app_config(None)
    cfg = dataclasses.replace(cfg, log=LogSettings(on_write_error=rule))
    s = run_sim(cfg, make_trajectory("hover"), "nr", duration_s=4.0, seed=1, run_root=tmp_path)
    assert disk.full.is_set()
    assert s["landed"] is True and s["disarmed"] is True
    assert s["log_degraded"] is True and "No space left on device [ENOSPC]" in s["log_write_error"]
    assert s["log_bytes_lost"] > 0  # the rows after the disk filled are counted, not written
    if rule == "continue":
        assert s["outcome"] == "completed" and s["abort_reason"] is None
    else:
        assert s["outcome"] == "aborted" and "log.on_write_error land" in s["abort_reason"]
        assert s["sim_time_s"] < 27.0  # landed from the track: continue's whole mission is 30.1 s (lockstep, seed 1)
