"""#25 row 8 end to end: ``nrd serve`` idle over real UDP on 127.0.0.1 against a sitl_mock process.

* the attack: a shared router at the autopilot's own address (nrd.bench.attacker.Relay, so the address pin cannot
  tell it) forwards the mock, whose RC offboard switch reads on since boot, and injects 1 s of forged RC_CHANNELS
  with the autopilot's ids, its next sequence numbers and its own RC_CHANNELS copied with the switch low, stamped
  5 ms after each real one (nrd.bench.attacker.forge "rc_low"); then only the real "on".  Before: the service saw
  off then on, an edge, and armed and took off.  Now the forged readings break the stream's rate: no edge, nothing
  armed (with RC starts explicitly allowed over unsigned UDP, so the rule, not the refusal, is what holds);
* the refusal: with the shipped config, RC starts over an unsigned UDP link are refused at start-up, said in
  ``nrd ctl status``; a real edge of the switch is then a refused start, and ``nrd ctl start`` still works.
"""

from __future__ import annotations

import asyncio
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nrd.app.config import DEFAULT_CONFIG
from nrd.bench.attacker import Relay, forge, free_udp_port
from nrd.service.control import ctl_request

pytestmark = pytest.mark.slow

NRD = [sys.executable, "-m", "nrd.cli"]


def _config(tmp_path: Path, allow_unsigned_udp: bool) -> Path:
    text = DEFAULT_CONFIG.read_text()
    old = "  rc_start_unsigned_udp: false"
    assert old in text
    path = tmp_path / "serve.yaml"
    path.write_text(text.replace(old, f"  rc_start_unsigned_udp: {'true' if allow_unsigned_udp else 'false'}"))
    return path


async def _status(sock: Path) -> dict:
    return await asyncio.to_thread(ctl_request, sock, {"cmd": "status"}, 5.0)


async def _wait(sock: Path, pred, timeout: float, what: str, proc) -> dict:
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"nrd serve exited ({proc.returncode}) waiting for {what}"
        if sock.exists():
            try:
                last = await _status(sock)
                if pred(last):
                    return last
            except OSError:
                pass
        await asyncio.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}; last status: {json.dumps(last)[:1500]}")


def _start(tmp_path: Path, *args: str, name: str):
    sock = tmp_path / f"{name}.sock"
    log = open(tmp_path / f"{name}.log", "w")
    p = subprocess.Popen(NRD + ["serve", "--log-root", str(tmp_path / "runs"), "--socket", str(sock), *args],
                         stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "NOTIFY_SOCKET": ""})
    return p, sock


def _stop(p) -> None:
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def test_forged_rc_channels_through_the_autopilots_address_arm_nothing(tmp_path):
    async def main():
        nrd_port = free_udp_port()
        relay = Relay(nrd_port)
        await relay.start()
        mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--remote", f"127.0.0.1:{relay.ap_port}",
                                 "--local-port", "0", "--duration", "60"],
                                stdout=open(tmp_path / "mock.log", "w"), stderr=subprocess.STDOUT)
        p, sock = _start(tmp_path, "--config", str(_config(tmp_path, True)), "--connect",
                         f"udpin:127.0.0.1:{nrd_port}", name="serve")
        try:
            s = await _wait(sock, lambda s: s["link"]["up"] and s["rc"]["switch"] == "on", 40, "the link, RC on", p)
            assert s["service"]["rc_start_refused"] is None  # allowed explicitly: the stream rule must hold
            assert relay.tap.last.get("RC_CHANNELS") is not None
            t_end = time.monotonic() + 1.0
            k = 0
            while time.monotonic() < t_end:  # 1 s: after each real RC_CHANNELS, a forged one with the switch low
                relay.inject(forge("rc_low", relay.tap, signed=False, k=k, params={"channel": 5, "low_us": 1000}))
                k += 1
                await asyncio.sleep(0.02)
            await asyncio.sleep(3.0)  # the real "on" only: an edge would start, arm and take off by now
            s = await _status(sock)
            assert s["service"]["missions"] == 0 and s["mission"] is None, s
            assert s["vehicle"]["armed"] is False
            assert s["service"]["rc_inconsistent"] > 0
            return k
        finally:
            _stop(p)
            mock.kill()
            mock.wait()
            relay.close()

    sent = asyncio.run(main())
    assert sent >= 30
    events = (tmp_path / "runs" / "service" / "events.jsonl").read_text()
    assert '"rc_inconsistent"' in events and '"start_accepted"' not in events


def test_rc_starts_over_unsigned_udp_are_refused_at_start_up_and_said_in_status(tmp_path):
    import yaml

    sc = tmp_path / "rc_script.yaml"
    sc.write_text(yaml.safe_dump({
        "name": "rc_script", "description": "RC present, offboard switch off at boot, on at 5 s",
        "rc": {"present": True, "offboard_switch_on": False},
        "events": [{"t_s": 5.0, "kind": "rc_offboard_switch", "switch_on": True}]}))

    async def main():
        p, sock = _start(tmp_path, "--scenario", str(sc), name="serve")  # embedded mock: unsigned udpin
        try:
            s = await _wait(sock, lambda s: s["link"]["up"], 40, "the link", p)
            why = s["service"]["rc_start_refused"]
            assert why and "unsigned UDP" in why and "service.rc_start_unsigned_udp: true" in why
            human = subprocess.run(NRD + ["ctl", "--socket", str(sock), "status"], capture_output=True, text=True,
                                   timeout=20).stdout
            assert "RC start REFUSED" in human
            await _wait(sock, lambda s: s["rc"]["switch"] == "on", 20, "the switch on", p)
            await asyncio.sleep(1.0)
            s = await _status(sock)
            assert s["service"]["missions"] == 0 and s["mission"] is None and s["vehicle"]["armed"] is False
        finally:
            _stop(p)

    asyncio.run(main())
    events = [json.loads(ln) for ln in (tmp_path / "runs" / "service" / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    assert "rc_start_refused" in kinds
    refused = [e for e in events if e["kind"] == "start_refused" and e.get("source") == "rc"]
    assert refused and "unsigned UDP" in refused[0]["reason"]  # the real edge, seen and refused
