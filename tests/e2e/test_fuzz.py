"""Fuzz the link of a flying daemon (issue #14): random and mutated frames into ``nrd fly``'s UDP port.

The real daemon (``python -m nrd.cli fly --connect udpin:127.0.0.1:P``) flies a hover in real time against a
sitl_mock endpoint run in this process (the autopilot 1/1, sending from its own UDP socket), while a fuzzer
thread sends, from a third socket, bounded in time and rate and from a fixed seed:

(a) ``random``: random bytes with extra start markers (no valid known frame in them);
(b) ``foreign``: valid MAVLink 2 frames with random message ids and random field bytes from other senders,
    1..3 a datagram, sometimes with junk around them;
(c) ``mutated``: copies of the autopilot's real frames with bit flips, truncation, a wrong length byte, a
    wrong CRC or a corrupted header (no valid known frame in them);
(d) ``spoof``: other systems claiming to be a PX4 vehicle armed in AUTO.LOITER, ODOMETRY and
    LOCAL_POSITION_NED tens of metres away, COMMAND_LONGs to the companion (force disarm, land, mode),
    landed state, an empty battery, the RC offboard switch off, COMMAND_ACKs and TIMESYNCs.

(a) and (c) start 0.5 s before the autopilot, into a daemon that has no target yet, straight from the fuzzer's
socket; once the daemon has acquired its target (and pinned the autopilot's address, issue #25 row 1: datagrams
from any other address are then dropped unread) every category goes through a stand-in router (:class:`_Relay`,
mavlink-router's rule: every endpoint's datagrams to nrd from one address), as a second node sharing the autopilot's
link would; (b) and (d) only then (the default config is unpinned: the first PX4 HEARTBEAT is the target, so a spoofed
one before the autopilot's would win, as documented; ``link.target_system`` pins it).  The fuzz stops after
FUZZ_MAX_S (boot, take-off, settle, tracking and part of the return), before the daemon's last count.

One flight (a module fixture, ~35 s wall time), four checks:

* the daemon exits normally, no traceback, and the mission completes, landed and disarmed, as precisely as
  without the fuzz, with no guard event;
* nothing foreign is used: the target is 1/1; every foreign message is counted as foreign and ignored; no
  foreign pose, COMMAND_ACK or command takes effect; after the peer is pinned nothing goes to the fuzzer;
* the counters account for every byte: the daemon's transport received exactly every fuzz datagram plus a
  prefix of the autopilot's; the codec's frames, unknown ids, bad CRCs, parse errors and garbage bytes equal
  what an independent reference scanner (tests/e2e/fuzz_frames.py) makes of those bytes; accepted frames +
  garbage = bytes received;
* frame loss: the autopilot's stream lost nothing (reference), and the codec's ``dropped`` says so (it once
  reported ~36,000 here: unknown-id frames, whose CRC cannot be checked, moved the sequence bookkeeping;
  tests/unit/test_link_codec.py::test_a_corrupt_unknown_id_copy_reports_no_phantom_loss).
"""

from __future__ import annotations

import asyncio
import glob
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from nrd.pose.px4_odometry import Px4PoseSource
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock

from .fuzz_frames import Generator, Scan, decode_fields, scan, sequence_gaps
from .quick import quick_boot_scenario

pytestmark = pytest.mark.slow

SEED = 20261218
RATE_HZ = 300.0  # fuzz datagrams per second
PRE_S = 0.5  # junk alone before the autopilot starts (the daemon has no target yet)
FUZZ_MAX_S = 18.0  # the fuzz stops after this (the flight takes ~28 s), or when the autopilot has disarmed
DURATION_S = 8  # tracking time of the hover
CATEGORIES = ("random", "mutated", "foreign", "spoof")
PHASE2_CYCLE = ("random", "foreign", "mutated", "spoof", "foreign", "random", "spoof", "mutated", "foreign", "spoof")
#: what the state cache handles from its target only (a foreign one must be ignored: ``ignored_source``)
#: (the pose messages: those PX4's pose source is fed, ATTITUDE too since its cross-check)
TARGET_ONLY = {"EXTENDED_SYS_STATE", "SYS_STATUS", "BATTERY_STATUS", "RC_CHANNELS", "PARAM_VALUE",
               *Px4PoseSource.message_types}
MAV_AUTOPILOT_INVALID, MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER = 8, 6, 18


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _udp_bound(port: int) -> bool:
    """Is 127.0.0.1:port bound (by the daemon)?  Read-only look at /proc/net/udp: never races its bind."""
    want = f"0100007F:{port:04X}"
    try:
        with open("/proc/net/udp") as f:
            return any(line.split()[1] == want for line in f.readlines()[1:])
    except OSError:
        return False


def wait_bound(proc, port: int, timeout_s: float = 30.0) -> None:
    """Until the daemon ``proc`` has bound 127.0.0.1:``port`` (:func:`_udp_bound`); fails if it exits first or
    ``timeout_s`` passes."""
    deadline = time.monotonic() + timeout_s
    while not _udp_bound(port):
        assert proc.poll() is None, f"nrd exited before binding: {proc.communicate()}"
        assert time.monotonic() < deadline, "nrd did not bind its UDP port"
        time.sleep(0.02)


class _Autopilot:
    """A MockEndpoint on its own event loop in a thread; records every datagram its transport accepted."""

    def __init__(self, endpoint: MockEndpoint):
        self.endpoint = endpoint
        self.sent: list[bytes] = []
        self.ready = threading.Event()
        self.error = None
        self.port = None
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self):
        async def go():
            await self.endpoint.start()
            tr = self.endpoint.transport
            send = tr.send

            def recording_send(data):
                ok = send(data)
                if ok:
                    self.sent.append(bytes(data))
                return ok

            tr.send = recording_send
            self.port = tr.local_address[1]
            self.ready.set()
            try:
                await self.endpoint.run(120.0)
            finally:
                self.endpoint.close()

        try:
            asyncio.run(go())
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc
            self.ready.set()

    def start(self):
        self.thread.start()
        assert self.ready.wait(5.0) and self.error is None, self.error

    def stop(self):
        self.endpoint.stop()
        self.thread.join(5.0)


class _Relay:
    """A stand-in router between the autopilot and nrd: the autopilot's datagrams and the fuzzer's (phase 2) reach
    nrd from ONE address (the pinned one), in the order received; nrd's replies go to the autopilot only."""

    def __init__(self, nrd_port: int):
        self.nrd = ("127.0.0.1", nrd_port)
        self.ap_in, self.fuzz_in, self.out = (_bound_udp() for _ in range(3))
        self.ap_addr = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._main, daemon=True)
        self.thread.start()

    def port(self, sock) -> int:
        return sock.getsockname()[1]

    def _main(self):
        import select

        socks = [self.ap_in, self.fuzz_in, self.out]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65536)
                except OSError:
                    continue
                try:
                    if sock is self.out:
                        if self.ap_addr is not None:
                            self.ap_in.sendto(data, self.ap_addr)
                    else:
                        if sock is self.ap_in:
                            self.ap_addr = addr
                        self.out.sendto(data, self.nrd)
                except OSError:
                    pass

    def stop(self):
        self._stop.set()
        self.thread.join(2.0)
        for sock in (self.ap_in, self.fuzz_in, self.out):
            sock.close()


def _bound_udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


class _Fuzzer:
    """Sends fuzz datagrams (made as it goes, one seeded generator per category) to the daemon at RATE_HZ on
    absolute deadlines; keeps every datagram it sent, and what the daemon sent back to it."""

    def __init__(self, port: int, real_frames: list[bytes], mock: SitlMock, target_seen: threading.Event,
                 relay_port: int):
        self.port = port
        self.relay_port = relay_port  #: phase 2 goes through the stand-in router (module docstring)
        self.mock = mock
        self.target_seen = target_seen
        seq: dict = {}
        gens = [Generator(SEED + i, real_frames, seq) for i in range(len(CATEGORIES))]
        self.make = {"random": gens[0].random_bytes, "mutated": gens[1].mutated, "foreign": gens[2].foreign,
                     "spoof": gens[3].spoof}
        self.finish = gens[0].finish  # encodes with the shared sequence numbers
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.sent: list[tuple[str, bytes]] = []  # (category, datagram), in order
        self.n_direct = 0  # the first n_direct went straight to nrd's port, the rest through the relay
        self.send_errors = 0
        self.received: list[tuple[float, bytes]] = []  # (time, datagram) the daemon sent to the fuzzer
        self.t_phase2 = None
        self.t_start = None
        self.t_end = None
        self.stop_reason = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._main, daemon=True)

    def _main(self):
        t0 = self.t_start = time.monotonic()
        k = 0
        was_armed = False
        while True:
            now = time.monotonic()
            if self._stop.is_set():
                self.stop_reason = "stopped"
                break
            if now - t0 >= FUZZ_MAX_S:
                self.stop_reason = "time bound"
                break
            armed = self.mock.armed
            if was_armed and not armed:
                self.stop_reason = "autopilot disarmed"
                break
            was_armed = was_armed or armed
            if self.target_seen.is_set() and self.t_phase2 is None:
                self.t_phase2 = now
            if self.t_phase2 is None:
                cat = ("random", "mutated")[k % 2]
            else:
                cat = PHASE2_CYCLE[k % len(PHASE2_CYCLE)]
            d = self.finish(self.make[cat]())
            try:
                direct = self.t_phase2 is None
                self.sock.sendto(d, ("127.0.0.1", self.port if direct else self.relay_port))
                self.sent.append((cat, d))
                self.n_direct += direct
            except OSError:
                self.send_errors += 1
            self._drain()
            k += 1
            wait = t0 + k / RATE_HZ - time.monotonic()
            if wait > 0:
                time.sleep(wait)
        self.t_end = time.monotonic()

    def _drain(self):
        while True:
            try:
                data = self.sock.recv(65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            self.received.append((time.monotonic(), data))

    def start(self):
        self.thread.start()

    def stop(self):
        self._stop.set()
        self.thread.join(5.0)
        self._drain()
        self.sock.close()


def _events(run_dir: Path) -> list[dict]:
    p = run_dir / "events.jsonl"
    if not p.exists():
        return []
    out = []
    for line in p.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass  # a line being written
    return out


def _find_run_dir(root: Path):
    hits = glob.glob(str(root / "*" / "events.jsonl"))
    return Path(hits[0]).parent if hits else None


def _real_frames(scenario) -> list[bytes]:
    """The autopilot's own frames (2 s of a lockstep sitl_mock): the material of the mutations."""
    return [f for _, f in SitlMock("x500v2_paper", scenario).advance(2.0)]


class _Flight:
    """Everything one fuzzed flight left: the summary, its events, what each side sent, the reference scans."""


@pytest.fixture(scope="module")
def fuzzed_flight(tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("fuzz")
    t_test0 = time.monotonic()
    scenario = load_scenarios(str(quick_boot_scenario(tmp_path)))
    port = _free_udp_port()
    log_root = tmp_path / "runs"
    log_root.mkdir()

    mock = SitlMock("x500v2_paper", scenario)
    relay = _Relay(port)
    relay_out_port = relay.port(relay.out)
    autopilot = _Autopilot(MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                             remote_port=relay.port(relay.ap_in))))
    target_seen = threading.Event()
    fuzzer = _Fuzzer(port, _real_frames(scenario), mock, target_seen, relay.port(relay.fuzz_in))

    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.pop("MAV_IGNORE_CRC", None)
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--traj", "hover", "--duration", str(DURATION_S),
                             "--json", "--connect", f"udpin:127.0.0.1:{port}", "--log-root", str(log_root)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=str(Path(__file__).resolve().parents[2]))
    out = err = ""
    run_dir = None
    try:
        wait_bound(proc, port)
        # the daemon listens: junk first, into a daemon that has no autopilot yet; then the autopilot
        fuzzer.start()
        time.sleep(PRE_S)
        autopilot.start()
        deadline = time.monotonic() + 15.0
        while not target_seen.is_set():
            assert proc.poll() is None, "nrd exited before acquiring its target"
            assert time.monotonic() < deadline, "nrd never acquired its target"
            run_dir = run_dir or _find_run_dir(log_root)
            if run_dir is not None and any(e.get("kind") == "link" and e.get("event") == "target_acquired"
                                           for e in _events(run_dir)):
                target_seen.set()
            else:
                time.sleep(0.05)
        out, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        fuzzer.stop()
        autopilot.stop()
        relay.stop()

    f = _Flight()
    f.relay_port = relay_out_port
    f.wall_s = time.monotonic() - t_test0
    f.proc, f.out, f.err = proc, out, err
    f.fuzzer, f.autopilot = fuzzer, autopilot
    try:
        n_dropped = json.loads(out)["transport"]["rx_foreign_dropped"]
    except (ValueError, KeyError):
        n_dropped = 0
    # the direct datagrams sent after the daemon pinned the autopilot's address (before this test saw it) were
    # dropped unread (issue #25 row 1): the last n_dropped direct ones, loopback keeps the order
    n = fuzzer.n_direct
    f.dropped = [d for _, d in fuzzer.sent[n - n_dropped:n]]
    f.delivered = fuzzer.sent[:n - n_dropped] + fuzzer.sent[n:]
    f.by_cat = {c: [d for cat, d in f.delivered if cat == c] for c in CATEGORIES}
    f.fuzz_bytes = sum(len(d) for _, d in f.delivered)
    f.fuzz_scans = [scan(d) for _, d in f.delivered]  # the reference reading of each datagram, in send order
    f.fuzz_scan = {c: Scan() for c in CATEGORIES}
    for (cat, _), sc in zip(f.delivered, f.fuzz_scans):
        f.fuzz_scan[cat].add(sc)
    report = {
        "wall_s": round(f.wall_s, 1),
        "fuzz_s": round(fuzzer.t_end - fuzzer.t_start, 2),
        "fuzz_before_target_s": round(fuzzer.t_phase2 - fuzzer.t_start, 2) if fuzzer.t_phase2 else None,
        "fuzz_stop": fuzzer.stop_reason,
        "fuzz_datagrams": len(fuzzer.sent),
        "fuzz_dropped_unread": len(f.dropped),
        "fuzz_bytes": f.fuzz_bytes,
        "per_category": {c: {"datagrams": len(f.by_cat[c]), "bytes": sum(map(len, f.by_cat[c])),
                             "frames": len(f.fuzz_scan[c].frames), "unknown": len(f.fuzz_scan[c].unknown),
                             "bad_crc": f.fuzz_scan[c].bad_crc, "parse_errors": f.fuzz_scan[c].parse_errors,
                             "garbage": f.fuzz_scan[c].garbage_bytes} for c in CATEGORIES},
        "autopilot_datagrams": len(autopilot.sent),
        "autopilot_bytes": sum(map(len, autopilot.sent)),
        "fuzzer_received_from_nrd": len(fuzzer.received),
    }
    print("\nfuzz:", json.dumps(report))
    try:
        f.summary = s = json.loads(out)
    except ValueError:
        f.summary = None  # test_fuzzed_daemon_flies_the_mission says why; the others cannot run
        return f
    f.run_dir = Path(s["log_dir"])
    f.events = _events(f.run_dir)
    print("transport:", json.dumps(s["transport"]))
    print("link:", json.dumps({k: v for k, v in s["link"].items() if not k.startswith(("vehicle_", "timesync_"))}))
    print("vehicle_state:", json.dumps(s["vehicle_state"]))
    print("foreign_messages:", sum(s["foreign_messages"].values()), "in", len(s["foreign_messages"]), "keys")
    print("flight:", json.dumps({k: s.get(k) for k in ("outcome", "abort_reason", "rmse_m", "landed", "disarmed",
                                                          "guard_events", "sim_time_s")}))
    # what reached the daemon: every fuzz datagram and a prefix of the autopilot's (it kept sending after the
    # daemon's last count); the prefix length is what the transport counted beyond the fuzz
    f.k = s["transport"]["rx_chunks"] - len(f.delivered)
    f.ap_sent = autopilot.sent[:max(f.k, 0)]
    f.ap_scans = [scan(d) for d in f.ap_sent]
    f.ap_scan = Scan()
    for sc in f.ap_scans:
        f.ap_scan.add(sc)
    print(f"fixture: flight {f.wall_s:.1f} s, with the reference scans {time.monotonic() - t_test0:.1f} s")
    return f


def test_fuzzed_daemon_flies_the_mission(fuzzed_flight):
    """No crash, no traceback, the mission as without the fuzz; the fuzz really overlapped the flight."""
    f = fuzzed_flight
    assert f.autopilot.error is None, f.autopilot.error
    assert f.proc.returncode == 0 and "Traceback" not in f.err, f.err[-3000:] + f.out[-3000:]
    s = f.summary
    assert s is not None, f.out[-3000:]
    assert f.fuzzer.send_errors == 0
    assert json.loads((f.run_dir / "summary.json").read_text())["transport"] == s["transport"]
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], (s["outcome"], s["abort_reason"])
    assert s["guard_events"] == [], s["guard_events"]
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.03  # the unfuzzed hover: ~0.01 m; a foreign pose: metres
    assert s["transport"]["callback_errors"] == 0 and s["vehicle_state"]["malformed"] == 0
    # the fuzz ran through boot, take-off and tracking, every category
    assert f.fuzzer.t_phase2 is not None and len(f.fuzzer.sent) >= 0.6 * FUZZ_MAX_S * RATE_HZ
    assert all(len(f.by_cat[c]) > 200 for c in CATEGORIES)


def _flown(f):
    if f.summary is None:
        pytest.fail("the fuzzed flight left no summary (test_fuzzed_daemon_flies_the_mission)")
    return f


def test_nothing_foreign_is_used(fuzzed_flight):
    f = _flown(fuzzed_flight)
    s = f.summary
    vs, link = s["vehicle_state"], s["link"]
    targets = [e for e in f.events if e.get("kind") == "link" and e.get("event") == "target_acquired"]
    assert [(e["sysid"], e["compid"]) for e in targets] == [(1, 1)], targets
    foreign_frames = [fr for c in ("foreign", "spoof") for fr in f.fuzz_scan[c].frames]
    assert foreign_frames and all((fr.sysid, fr.compid) != (1, 1) for fr in foreign_frames)
    # the junk categories held no message at all (the generator guarantees it; the reference scan confirms)
    assert not f.fuzz_scan["random"].frames and not f.fuzz_scan["mutated"].frames
    # every foreign message (all sent after the target was known) is counted as foreign and none is used
    # (STATUSTEXT is logged with its sender instead of counted)
    assert sum(s["foreign_messages"].values()) == sum(fr.name != "STATUSTEXT" for fr in foreign_frames)
    assert vs["ignored_source"] == sum(fr.name in TARGET_ONLY for fr in foreign_frames)
    heartbeats = [decode_fields(fr.msgid, fr.payload) for fr in foreign_frames if fr.name == "HEARTBEAT"]
    assert vs["foreign_heartbeats"] == sum(h["autopilot"] != MAV_AUTOPILOT_INVALID and
                                           h["type"] not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)
                                           for h in heartbeats)
    assert vs["autopilot_reboots"] == 0 and vs["ignored_no_target"] == 0
    # every pose nrd used is the autopilot's: at most one per ODOMETRY (or, before ODOMETRY flows, per
    # LOCAL_POSITION_NED of the fallback) it sent; no other source
    n_pose_msgs = sum(fr.name in ("ODOMETRY", "LOCAL_POSITION_NED") for fr in f.ap_scan.frames)
    assert 0 < vs["poses"] <= n_pose_msgs and vs["other_source_poses"] == 0
    assert vs["used"] <= len(f.ap_scan.frames)
    # a COMMAND_LONG to the companion is answered UNSUPPORTED, never obeyed (the mission above completed);
    # every COMMAND_LONG that arrived is counted
    assert link["commands_received"] == sum(fr.name == "COMMAND_LONG" for fr in f.ap_scan.frames + foreign_frames)
    # every command result nrd recorded is one the autopilot sent (a foreign COMMAND_ACK never completes one)
    results = Counter((e["command"], e["result"]) for e in f.events
                      if e.get("kind") == "link" and e.get("event") == "command_result")
    acks = Counter((a["command"], a["result"]) for a in (decode_fields(fr.msgid, fr.payload)
                                                          for fr in f.ap_scan.frames if fr.name == "COMMAND_ACK"))
    assert results and not results - acks, (results, acks)
    assert link["commands_acked"] == sum(results.values()) and link["commands_timed_out"] == 0
    # replies go to the autopilot only: once the target was known (the peer pinned), nothing reached the fuzzer
    late = [r for r in f.fuzzer.received if r[0] > f.fuzzer.t_phase2 + 0.5]
    assert late == [], f"{len(late)} datagrams from nrd reached the fuzzer after the peer was pinned"
    # before that, udpin answers the last sender (documented): the junk got at most nrd's own HEARTBEATs,
    # never a setpoint or a command
    early = [fr for _, d in f.fuzzer.received for fr in scan(d).frames]
    assert all((fr.sysid, fr.compid, fr.name) == (1, 191, "HEARTBEAT") for fr in early), [fr.name for fr in early]
    peers = [e["detail"] for e in f.events if e.get("kind") == "transport" and e.get("event") == "peer"]
    assert peers and peers[-1] == f"127.0.0.1:{f.relay_port}", peers  # the autopilot's router
    assert all(not scan(d).frames for d in f.dropped)  # what was dropped was phase 1's junk


def test_counters_account_for_every_byte(fuzzed_flight):
    f = _flown(fuzzed_flight)
    tr, link = f.summary["transport"], f.summary["link"]
    # transport: exactly every fuzz datagram plus the first k of the autopilot's, nothing lost, nothing extra
    assert 0 < f.k <= len(f.autopilot.sent), (f.k, len(f.autopilot.sent))
    assert tr["rx_bytes"] == f.fuzz_bytes + sum(map(len, f.ap_sent)), (tr["rx_bytes"], f.fuzz_bytes)
    assert tr["rx_dropped_chunks"] == 0 and tr["errors"] == 0
    # the direct junk that arrived after the pin was dropped unread, and only it
    assert tr["rx_foreign_dropped_bytes"] == sum(map(len, f.dropped)) and len(f.dropped) < 0.2 * len(f.delivered)
    # the codec was fed exactly those bytes, and classified them as the reference scanner does
    assert link["bytes_received"] == tr["rx_bytes"]
    assert f.ap_scan.bad_crc == f.ap_scan.parse_errors == f.ap_scan.garbage_bytes == 0
    assert all((fr.sysid, fr.compid) == (1, 1) for fr in f.ap_scan.frames + f.ap_scan.unknown)
    expect = Scan()
    for c in CATEGORIES:
        expect.add(f.fuzz_scan[c])
    expect.add(f.ap_scan)
    got = {k: link[k] for k in ("frames_received", "unknown_msgid", "bad_crc", "parse_errors", "garbage_bytes")}
    want = {"frames_received": len(expect.frames), "unknown_msgid": len(expect.unknown), "bad_crc": expect.bad_crc,
            "parse_errors": expect.parse_errors, "garbage_bytes": expect.garbage_bytes}
    assert got == want
    # the identity: every byte is in an accepted frame or counted as garbage (a datagram leaves nothing pending)
    assert link["bytes_received"] == expect.accepted_bytes + link["garbage_bytes"]
    assert link["messages_received"] == link["frames_received"] == link["vehicle_messages"]
    # the fuzz produced every kind of rejection, so the identity was exercised
    assert expect.bad_crc > 100 and expect.parse_errors > 100 and len(expect.unknown) > 10


def test_verified_streams_lost_nothing(fuzzed_flight):
    """The reference for the frame-loss counters: the autopilot's frames, in the order it sent them, count up
    by one (nothing lost on loopback; a frame a datagram)."""
    f = _flown(fuzzed_flight)
    ordered = [fr for sc in f.ap_scans for fr in sc.frames + sc.unknown]
    assert len(ordered) == len(f.ap_sent)
    assert sequence_gaps(ordered) == (0, 0)


def test_no_phantom_frame_loss(fuzzed_flight):
    """No datagram was lost (test_counters_account_for_every_byte): the link's 'dropped' must be what the
    verified frames' sequence numbers say (the autopilot's: none, test above; the fuzz senders': at most a
    frame or two that junk in the same datagram swallowed)."""
    f = _flown(fuzzed_flight)
    link = f.summary["link"]
    verified = [fr for sc in f.fuzz_scans for fr in sc.frames]
    fuzz_dropped, fuzz_late = sequence_gaps(verified)
    print(f"\nframe loss: nrd dropped={link['dropped']} out_of_order={link['out_of_order']}; verified frames: "
          f"autopilot 0/0, fuzz senders {fuzz_dropped}/{fuzz_late}")
    assert link["dropped"] == fuzz_dropped
