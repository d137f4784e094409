"""nrd identify -> nrd fly --controller nr-plus with the result, in real time against the embedded sitl_mock over
UDP on 127.0.0.1 (issue #16): the identification flight completes, the written config carries the identified
numbers, and nr-plus flies a mission with it."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
import yaml

from nrd.app.config import DEFAULT_CONFIG

from .quick import quick_boot_scenario

pytestmark = pytest.mark.slow


def test_identify_then_fly_nr_plus_with_the_identified_config(tmp_path):
    base = yaml.safe_load(DEFAULT_CONFIG.read_text())
    # a shorter flight for CI: no legs (the drag keeps the base value, said so), shorter phases
    base["identify"].update(hover_s=1.5, recover_s=0.8, leg_length_m=0.0)
    base["mission"].update(takeoff_duration_s=2.0, settle_s=1.0, return_duration_s=2.0, transient_s=1.0,
                           default_duration_s=3.0)
    base["sim"]["scenario"] = str(quick_boot_scenario(tmp_path))  # PX4 already booted (tests/e2e/quick.py)
    cfg = tmp_path / "base.yaml"
    cfg.write_text(yaml.safe_dump(base, sort_keys=False))
    out = tmp_path / "vehicle.yaml"
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "identify", "--config", str(cfg), "--out", str(out),
                        "--log-root", str(tmp_path / "runs"), "--json"], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stdout[-1500:] + r.stderr[-1500:]
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["flight"]["outcome"] == "completed" and rep["out"] == str(out)
    assert rep["thrust_scale"]["value"] == pytest.approx(1.0, abs=0.01)  # the config's mass and curve are right
    assert 0.0 < rep["link_rtt_ms"] < 20.0
    text = out.read_text()
    assert "# identified: [thrust, p, q, r]" in text
    ident = yaml.safe_load(text)
    assert ident["nr_plus"]["actuator_dead_s"][1] == pytest.approx(rep["dead_s"]["p"]["value"], abs=1e-4)
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fly", "--config", str(out), "--controller", "nr-plus",
                        "--traj", "hover", "--duration", "3", "--log-root", str(tmp_path / "runs"), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-1500:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "completed" and s["controller"] == "nr-plus" and s["landed"] and s["disarmed"]
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.05  # over the last 2 s (transient 1 s)
