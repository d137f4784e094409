"""nrd doctor end to end against the embedded sitl_mock over real UDP on 127.0.0.1 (one mock per scenario; the
probe in-process, four at a time), and nrd fly refusing a fail-level PX4 before anything is armed."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nrd.app.config import load_app_config
from nrd.doctor.checks import FAIL, PASS, WARN, run_checks
from nrd.doctor.probe import probe

pytestmark = pytest.mark.slow

#: what PX4's defaults give on the shipped config: COM_OF_LOSS_T 1.0 s (> 0.5 s), COM_OBL_RC_ACT 0 (Position,
#: a pilot-flown mode), and RC_MAP_OFFB_SW 0 because sitl_mock streams RC_CHANNELS once nrd requests them
DEFAULT_WARNS = {"offboard-loss-timeout", "offboard-loss-action", "rc-offboard-switch"}
#: the link checks: their level depends on the machine's load, a fail never
LINK = {"pose-stream", "stream-rates", "timesync", "message-loss"}


def _args(*argv):
    from nrd.doctor.cli import add_parser

    p = argparse.ArgumentParser(prog="nrd")
    add_parser(p.add_subparsers())
    return p.parse_args(["doctor", *argv])


def test_doctor_on_the_default_mock_passes_with_the_documented_warns(capsys):
    t0 = time.monotonic()
    args = _args("--json")
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    assert time.monotonic() - t0 < 15.0
    levels = {c["name"]: c["level"] for c in doc["checks"]}
    assert doc["ok"] and FAIL not in levels.values()
    assert {n for n, lv in levels.items() if lv == WARN} - LINK == DEFAULT_WARNS
    assert levels["serial-baud"] == PASS and levels["ekf2-vision"] == PASS and levels["battery"] == PASS
    assert doc["connect"].startswith("the embedded sitl_mock (udpin:127.0.0.1:")


def _mocap(cfg):
    return dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, source="natnet"))


#: scenario -> (config change, the checks that must fail, the checks that must warn)
BAD = {
    "doctor_offboard_loss_none": (None, {"offboard-loss-timeout", "offboard-loss-action"}, set()),
    "doctor_tiny_rate_limit": (None, {"rate-limits"}, set()),
    "doctor_no_vision": (_mocap, {"ekf2-ev-ctrl"}, set()),
    "doctor_bad_hover": (None, {"hover-throttle"}, set()),
    "doctor_rc_switch_unmapped": (None, set(), {"rc-offboard-switch"}),
    "doctor_battery_low": (None, {"battery"}, set()),
    "doctor_lossy_link": (None, {"message-loss"}, set()),
}


async def _all(cfg):
    names = list(BAD)
    out = {}
    for i in range(0, len(names), 4):  # four mocks at a time: ~5 s each batch
        batch = names[i:i + 4]
        cfgs = [BAD[n][0](cfg) if BAD[n][0] else cfg for n in batch]
        got = await asyncio.gather(*(probe(c, None, scenario=n, timeout_s=10.0) for c, n in zip(cfgs, batch)))
        for n, c, (params, link, vehicle) in zip(batch, cfgs, got):
            out[n] = run_checks(params, c, link, vehicle)
    return out


def test_each_bad_scenario_fails_or_warns_its_check():
    cfg = load_app_config(None)
    t0 = time.monotonic()
    results = asyncio.run(_all(cfg))
    assert time.monotonic() - t0 < 30.0
    for name, (_, fail, warn) in BAD.items():
        got = {r.name: r for r in results[name]}
        failed = {n for n, r in got.items() if r.level == FAIL}
        assert failed - (LINK - {"message-loss"}) == fail, (name, [got[n] for n in failed])
        for n in warn:
            assert got[n].level == WARN, (name, got[n])
        for n in fail | warn:
            assert got[n].fix, (name, got[n])
    lossy = {r.name: r for r in results["doctor_lossy_link"]}["message-loss"]
    assert "frames lost" in lossy.detail  # 15 % of the downlink dropped by the scenario
    hover = {r.name: r for r in results["doctor_bad_hover"]}["hover-throttle"]
    assert hover.fix.startswith("set MPC_THR_HOVER 0.47")


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_no_heartbeat_is_one_line_exit_2(capsys):
    args = _args("--connect", f"udpout:127.0.0.1:{_free_udp_port()}", "--timeout", "1")
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error: no autopilot HEARTBEAT within 1 s on udpout:127.0.0.1:") and err.count("\n") == 1


def test_fly_refuses_a_fail_level_px4_before_arming(tmp_path):
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "fly", "--traj", "hover", "--duration", "3", "--scenario",
                        "doctor_offboard_loss_none", "--json", "--log-root", str(tmp_path)],
                       capture_output=True, text=True, timeout=60)
    assert time.monotonic() - t0 < 15.0
    assert r.returncode == 2, r.stderr + r.stdout[-2000:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "aborted" and s["refused"].startswith("nrd doctor: offboard-loss-timeout")
    assert "offboard-loss-action: COM_OBL_RC_ACT is 5 (Hold)" in s["refused"]
    assert s["disarmed"] and {d["name"]: d["level"] for d in s["doctor"]}["offboard-loss-action"] == FAIL
    events = [json.loads(line) for line in (Path(s["log_dir"]) / "events.jsonl").read_text().splitlines()]
    assert not [e for e in events if e["kind"] == "command"]  # nothing commanded: no mode switch, no arm
    assert [e["kind"] for e in events if e["kind"] == "doctor"]
    assert all(p["phase"] != "arm" for p in (e for e in events if e["kind"] == "phase"))
