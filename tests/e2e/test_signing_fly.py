"""A signed flight end to end: nrd fly and its embedded sitl_mock over real UDP on 127.0.0.1, both signing with the
key of link.signing_key_file (issue #14: the codec could sign, but neither the daemon nor sitl_mock could enable it)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from nrd.link.signing import TimestampStore, write_new_key

from .quick import quick_boot_scenario

pytestmark = pytest.mark.slow


def test_a_signed_mission_flies_and_its_timestamp_is_kept(tmp_path):
    key = tmp_path / "nrd.key"
    write_new_key(key)
    cfg = tmp_path / "signed.yaml"
    text = open("configs/sim.yaml", encoding="utf-8").read().replace(
        "  signing_key_file: null ", f"  signing_key_file: {key} ")
    for k, v in (("takeoff_duration_s", "2.0"), ("settle_s", "0.5"), ("return_duration_s", "1.0")):  # a short mission
        text = "\n".join(f"  {k}: {v}" if line.startswith(f"  {k}:") else line for line in text.splitlines())
    cfg.write_text(text + "\n", encoding="utf-8")
    quick = quick_boot_scenario(tmp_path)
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fly", "--config", str(cfg), "--traj", "hover",
                        "--duration", "2", "--scenario", str(quick), "--json", "--log-root", str(tmp_path)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    assert s["link"]["unsigned_rejected"] == 0 and s["link"]["bad_signature"] == 0
    assert TimestampStore(key).stored() is not None
