"""``nrd serve`` end to end against sitl_mock over real UDP on 127.0.0.1 (issue #15's "done when").

* systemd: a fake NOTIFY_SOCKET hears READY=1 once the link is up and WATCHDOG=1 paced at half of WATCHDOG_USEC;
  a wedged event loop (a blocking call on it, what a bug would do) stops the WATCHDOG for as long as it lasts;
* ``nrd ctl start``, ``status``, ``abort`` against a running ``nrd serve``; a second start refused; no mission
  without one (the RC switch on at boot is a level, not an edge); the socket 0660, removed on exit;
* the RC offboard switch: its rising edge starts the configured mission, flipping it back hands the vehicle to
  PX4 at once; an abort of a switch-started mission lands it;
* ``nrd serve`` restarted mid-air (SIGKILL) refuses to command the vehicle it finds flying, and says so.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from .quick import QUICK_BOOT, quick_boot_scenario, short_config

pytestmark = pytest.mark.slow

NRD = [sys.executable, "-m", "nrd.cli"]


def _ctl(sock: Path, *args: str, timeout: float = 10.0) -> subprocess.CompletedProcess:
    return subprocess.run(NRD + ["ctl", "--socket", str(sock), *args], capture_output=True, text=True,
                          timeout=timeout)


def _status(sock: Path) -> dict:
    r = _ctl(sock, "status", "--json")
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def _wait(sock: Path, pred, timeout: float, what: str, proc=None) -> dict:
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"nrd serve exited ({proc.returncode}) waiting for {what}")
        if sock.exists():
            r = _ctl(sock, "status", "--json")
            if r.returncode == 0:
                last = json.loads(r.stdout)
                if pred(last):
                    return last
        time.sleep(0.2)
    raise AssertionError(f"timed out waiting for {what}; last status: {json.dumps(last)[:1500]}")


def _serve(tmp_path: Path, *extra: str, name: str = "serve") -> tuple[subprocess.Popen, Path]:
    sock = tmp_path / f"{name}.sock"
    log = open(tmp_path / f"{name}.log", "w")
    p = subprocess.Popen(NRD + ["serve", "--log-root", str(tmp_path / "runs"), "--socket", str(sock), *extra],
                         stdout=log, stderr=subprocess.STDOUT, env={**os.environ, "NOTIFY_SOCKET": ""})
    return p, sock


def _stop(p: subprocess.Popen, timeout: float = 30.0) -> int:
    if p.poll() is None:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    return p.returncode


def _free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


# --- systemd notify + watchdog, in process -----------------------------------------------------------------


class _NotifyListener:
    """A fake systemd: receives sd_notify datagrams on a Unix socket, each stamped on arrival (own thread)."""

    def __init__(self, path: Path) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.settimeout(0.1)
        self.got: list[tuple[float, str]] = []
        self._stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            self.got.append((time.monotonic(), data.decode()))

    def times(self, key: str) -> list[float]:
        return [t for t, text in self.got if key in text.split("\n")]

    def close(self) -> None:
        self._stop = True
        self.thread.join(2)
        self.sock.close()


def test_notify_ready_and_watchdog_from_the_loop_which_stops_when_it_is_wedged(tmp_path):
    from nrd.app.config import load_app_config
    from nrd.service.sdnotify import SystemdNotifier
    from nrd.service.serve import serve

    from nrd.service.journal import JournalWriter

    listener = _NotifyListener(tmp_path / "notify.sock")
    journal_sink = _NotifyListener(tmp_path / "journal.sock")  # a fake journald: the same datagram receiver
    journal = JournalWriter(str(tmp_path / "journal.sock"), identifier="nrd-test", enabled=True)
    notifier = SystemdNotifier(str(tmp_path / "notify.sock"), env={"WATCHDOG_USEC": "400000"})
    assert notifier.watchdog_interval_s == pytest.approx(0.2)
    marks: dict = {}

    async def script(service) -> None:
        deadline = time.monotonic() + 30
        while not listener.times("READY=1") and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
        await asyncio.sleep(2.0)
        marks["wedge_start"] = time.monotonic()
        time.sleep(1.5)  # a blocking call on the event loop: the control loop is wedged
        marks["wedge_end"] = time.monotonic()
        await asyncio.sleep(1.5)
        from nrd.service.protocol import Request

        assert service.handle(Request("start", traj="hover", duration_s=5.0))["ok"]
        deadline = time.monotonic() + 30.0  # after the wedge the pose stream must be taken again (nrd.pose.source)
        while (service.daemon is None or service.daemon.mission.phase != "takeoff") and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        assert service.daemon is not None and service.daemon.mission.phase == "takeoff", service.last_error
        marks["mission_start"] = time.monotonic()  # the idle loop is off now: the mission's tick feeds the watchdog
        await asyncio.sleep(1.5)
        marks["mission_end"] = time.monotonic()
        service.signal("SIGTERM")  # the mission's safe path; the service ends once it has landed

    def on_ready(service) -> None:
        marks["task"] = asyncio.get_running_loop().create_task(script(service))

    try:
        asyncio.run(asyncio.wait_for(
            serve(load_app_config(short_config(tmp_path)), run_root=tmp_path / "runs", notifier=notifier, journal=journal,
                  socket_path=tmp_path / "c.sock", on_ready=on_ready), 90))
    finally:
        listener.close()
        journal_sink.close()
    entries = [text for _, text in journal_sink.got]
    assert any("NRD_EVENT=link_up" in e and "SYSLOG_IDENTIFIER=nrd-test" in e for e in entries), entries[:3]
    assert any("NRD_EVENT=service_stop" in e and "PRIORITY=6" in e for e in entries)
    assert any("NRD_EVENT=phase" in e and "NRD_MISSION=hover" in e for e in entries)  # the mission's events too
    ready = listener.times("READY=1")
    dogs = listener.times("WATCHDOG=1")
    assert len(ready) == 1, listener.got[:5]
    assert any(text.startswith("READY=1") and "STATUS=PX4 " in text for _, text in listener.got)
    before = [t for t in dogs if ready[0] <= t < marks["wedge_start"]]
    during = [t for t in dogs if marks["wedge_start"] + 0.05 < t < marks["wedge_end"] - 0.05]
    after = [t for t in dogs if marks["wedge_end"] < t < marks["mission_start"]]
    in_mission = [t for t in dogs if marks["mission_start"] <= t <= marks["mission_end"]]
    assert len(in_mission) >= 6 and max(b - a for a, b in zip(in_mission, in_mission[1:])) < 0.3
    gaps = [b - a for a, b in zip(before, before[1:])]
    print(f"watchdog: {len(before)} before the wedge (max gap {max(gaps):.3f} s), {len(during)} during, "
          f"{len(after)} after, {len(in_mission)} in 1.5 s of the mission")
    assert len(before) >= 6 and max(gaps) < 0.45  # paced at half of WATCHDOG_USEC, from the loop
    assert during == []  # a wedged loop feeds no watchdog: systemd's WatchdogSec restarts it
    assert len(after) >= 3  # and it resumes once the loop runs again
    assert any("STOPPING=1" in text for _, text in listener.got)


# --- nrd ctl against a running nrd serve ---------------------------------------------------------------------


# --- the RC offboard switch --------------------------------------------------------------------------------------


def _rc_scenario(tmp_path: Path, events: list[dict]) -> Path:
    """RC present, the switch off at boot, flipped by ``events``; PX4 already booted (tests/e2e/quick.py)."""
    path = tmp_path / "rc_script.yaml"
    path.write_text(yaml.safe_dump({
        "name": "rc_script", "description": "RC present, offboard switch off at boot, then flipped by the events",
        "rc": {"present": True, "offboard_switch_on": False}, "events": events,
        "commander": yaml.safe_load(QUICK_BOOT)["commander"]}))
    return path


def _rc_over_udp_config(tmp_path: Path) -> Path:
    """The shipped config with RC starts allowed over the embedded mock's unsigned UDP link (#25 row 8: refused
    there by default; tests/e2e/test_serve_rc_trust.py has the refusal and the forged-switch attack)."""
    from nrd.app.config import DEFAULT_CONFIG

    assert "  rc_start_unsigned_udp: false" in DEFAULT_CONFIG.read_text()
    return short_config(tmp_path, (("  rc_start_unsigned_udp: false", "  rc_start_unsigned_udp: true"),),
                        name="rc_udp.yaml")


def test_rc_switch_edge_starts_the_mission_and_flipping_it_back_hands_over_to_px4(tmp_path):
    sc = _rc_scenario(tmp_path, [{"t_s": 4.0, "kind": "rc_offboard_switch", "switch_on": True},
                                 {"t_s": 12.0, "kind": "rc_offboard_switch", "switch_on": False}])
    p, sock = _serve(tmp_path, "--scenario", str(sc), "--config", str(_rc_over_udp_config(tmp_path)))
    try:
        s = _wait(sock, lambda s: s["link"]["up"], 40, "the link", p)
        assert s["rc"]["switch"] in ("off", "unknown") and s["mission"] is None
        r = _ctl(sock, "start")  # with the switch off, a ctl start would be taken back by PX4 at once
        assert r.returncode == 1 and "offboard switch" in r.stderr
        s = _wait(sock, lambda s: s["mission"] is not None, 30, "the switch's start", p)
        assert s["mission"]["source"] == "rc" and s["mission"]["traj"].startswith("lemniscate")
        s = _wait(sock, lambda s: s["mission"] is None and s["last_mission"], 60, "the hand-back", p)
        last = s["last_mission"]
        assert last["outcome"] == "aborted" and "rc" in last["abort_reason"].lower()
        assert last["started_by"] == "rc"
        # PX4 has the vehicle (POSCTL in the air): nrd stopped commanding at once and starts nothing on its own
        assert s["vehicle"]["mode"] == "POSCTL" and s["vehicle"]["armed"] is True
        summary = json.loads((Path(last["log_dir"]) / "summary.json").read_text())
        kinds = [e["kind"] for e in summary.get("guard_events", [])]
        assert "rc_override" in kinds
        r = _ctl(sock, "start")
        assert r.returncode == 1 and "armed" in r.stderr  # flying under the pilot: refused
    finally:
        assert _stop(p) == 0


def test_an_rc_started_mission_aborted_by_ctl_lands_and_a_second_start_is_refused(tmp_path):
    sc = _rc_scenario(tmp_path, [{"t_s": 3.0, "kind": "rc_offboard_switch", "switch_on": True}])
    p, sock = _serve(tmp_path, "--scenario", str(sc), "--config", str(_rc_over_udp_config(tmp_path)))
    try:
        _wait(sock, lambda s: s["link"]["up"], 40, "the link", p)
        assert stat.S_IMODE(os.stat(sock).st_mode) == 0o660
        _wait(sock, lambda s: (s["mission"] or {}).get("phase") == "takeoff", 60, "the RC mission's take-off", p)
        r2 = _ctl(sock, "start", "--traj", "hover")
        assert r2.returncode == 1 and "a mission is in progress" in r2.stderr and "nrd ctl abort" in r2.stderr
        r = _ctl(sock, "abort")
        assert r.returncode == 0 and "safe path" in r.stdout, r.stderr
        s = _wait(sock, lambda s: s["mission"] is None and s["last_mission"], 60, "the landing", p)
        last = s["last_mission"]
        assert last["started_by"] == "rc" and last["outcome"] == "aborted" and "nrd ctl abort" in last["abort_reason"]
        assert last["landed"] is True and last["disarmed"] is True and s["vehicle"]["armed"] is False
        assert _ctl(sock, "abort").returncode == 1  # nothing left to abort
    finally:
        rc = _stop(p)
    assert rc == 0
    assert not sock.exists()  # the socket is removed on the way out
    events = [json.loads(ln) for ln in (tmp_path / "runs" / "service" / "events.jsonl").read_text().splitlines()]
    kinds = [e["kind"] for e in events]
    for k in ("service_start", "link_up", "rc_switch", "start_accepted", "start_refused", "mission_start", "abort",
              "mission_end", "service_stop"):
        assert k in kinds, k


# --- restarted mid-air -----------------------------------------------------------------------------------


def test_ctl_start_and_status_then_a_restart_mid_air_refuses_to_command_and_says_so(tmp_path):
    port = _free_udp_port()
    mock_log = open(tmp_path / "mock.log", "w")
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--remote", f"127.0.0.1:{port}", "--local-port", "0",
                             "--scenario", str(quick_boot_scenario(tmp_path)), "--duration", "150"],
                            stdout=mock_log, stderr=subprocess.STDOUT)
    connect = f"udpin:127.0.0.1:{port}"
    p2 = None
    try:
        config = str(short_config(tmp_path))  # a short mission (tests/e2e/quick.py)
        p1, sock = _serve(tmp_path, "--connect", connect, "--config", config, name="first")
        _wait(sock, lambda s: s["link"]["up"], 40, "the link", p1)
        time.sleep(2.0)
        s = _status(sock)
        # the dry-run default: the mock's RC switch reads on since boot, a level, not an edge: nothing starts
        assert s["rc"]["present"] and s["rc"]["switch"] == "on"
        assert s["service"]["missions"] == 0 and s["mission"] is None and s["vehicle"]["armed"] is False
        r = _ctl(sock, "start", "--traj", "lemniscate", "--duration", "30")
        assert r.returncode == 0 and "accepted" in r.stdout, r.stderr
        s = _wait(sock, lambda s: (s["mission"] or {}).get("phase") == "track", 40, "tracking", p1)
        assert s["vehicle"]["armed"] is True and s["vehicle"]["mode"] == "OFFBOARD"
        assert s["mission"]["source"] == "ctl" and s["mission"]["traj"].startswith("lemniscate")
        assert "phase track" in _ctl(sock, "status").stdout
        p1.send_signal(signal.SIGKILL)  # the service dies mid-air; systemd restarts it
        p1.wait(10)
        p2, sock2 = _serve(tmp_path, "--connect", connect, "--config", config, name="second")
        s = _wait(sock2, lambda s: s["link"]["up"] and s["service"]["refusing"], 40, "the refusal", p2)
        assert "when this service started" in s["service"]["refusing"] and "will not command" in \
            s["service"]["refusing"]
        r = _ctl(sock2, "start")
        assert r.returncode == 1 and "will not command it" in r.stderr
        assert s["mission"] is None and s["service"]["missions"] == 0
        human = _ctl(sock2, "status").stdout
        assert "REFUSING" in human
    finally:
        if p2 is not None:
            _stop(p2)
        mock.kill()
        mock.wait()


# --- the mocap relay runs all the time ------------------------------------------------------------------------


def test_serve_relays_motion_capture_to_px4_between_missions_and_flies_on_it(tmp_path):
    pytest.importorskip("natnet")
    p, sock = _serve(tmp_path, "--pose", "natnet", "--config", str(short_config(tmp_path)))
    try:
        s = _wait(sock, lambda s: s["link"]["up"] and (s["pose"]["relay"] or {}).get("vision_relayed", 0) > 0, 60,
                  "the relay", p)
        n0, up0 = s["pose"]["relay"]["vision_relayed"], s["service"]["uptime_s"]
        time.sleep(2.0)
        s = _status(sock)
        n1, up1 = s["pose"]["relay"]["vision_relayed"], s["service"]["uptime_s"]
        assert s["mission"] is None and s["pose"]["mocap"] == "natnet" and s["pose"]["source"] == "natnet"
        # no mission, yet PX4 gets the vision the whole time (at most the relay's 50 Hz; on a busy machine fewer)
        rate = (n1 - n0) / (up1 - up0)
        assert 10.0 < rate <= 52.0, (n0, n1, up0, up1)
        assert "natnet relayed to PX4" in _ctl(sock, "status").stdout
        assert _ctl(sock, "start", "--traj", "hover", "--duration", "3").returncode == 0
        s = _wait(sock, lambda s: s["mission"] is None and s["last_mission"], 60, "the hover", p)
        assert s["last_mission"]["outcome"] == "completed", s["last_mission"]
        summary = json.loads((Path(s["last_mission"]["log_dir"]) / "summary.json").read_text())
        assert summary["pose_source"] == "natnet" and summary["vision_relayed"] > 0
    finally:
        assert _stop(p) == 0
