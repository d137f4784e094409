"""A PX4 pose stream cannot be taken over by stamps (issue #25 row 5), end to end over UDP on 127.0.0.1.

What a shared mavlink-router looks like: a relay between sitl_mock and the daemon (``nrd fly --connect
udpin:127.0.0.1:P``) forwards every datagram both ways from ONE socket, so every frame the daemon hears comes from
the relay's address (helper A's pinned peer cannot tell them apart), and once the vehicle is airborne it adds, after
each real ODOMETRY, a forged one with the autopilot's ids (1/1): stamped 0.3 s ahead, its position drifting 0.5 m/s
North from the real one (velocity + 0.5 m/s, so the forgery is consistent with itself).  Before the fix the
daemon took the forged frames and dropped the real ones as out of order, flew on the fakes and moved the real
vehicle South out of the geofence unseen.

Judged on sitl_mock's true state (sampled by the relay) and the daemon's own record:

* the daemon never flew on a forged pose: every pose in ticks.csv is within 0.25 m North of the hover point (the
  forged ones run away at 0.5 m/s), and every forged frame that reached it was rejected (``pose_rejected_stamp``);
* it saw the conflict: guard event ``pose_conflict`` (PX4 holds, then lands), counted in summary.json;
* the mock's true position stays inside the geofence, and the vehicle ends on the ground, disarmed.
"""

from __future__ import annotations

import csv
import json
import os
import select
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from nrd.flight.guard import GuardConfig
from nrd.link.codec import MavCodec
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock

from .quick import quick_boot_scenario, short_config
from .test_fuzz import _Autopilot, _free_udp_port, wait_bound

pytestmark = pytest.mark.slow

LEAD_US = 300_000  # the forged stamps' lead (the issue's 0.3 s)
DRIFT_MPS = 0.5  # the forged position's drift North (the 0.5 m/s)
AIRBORNE_M = 0.5  # the attack starts once the true vehicle is this high


class _Relay:
    """mavlink-router's shape: one socket towards the daemon, one towards the autopilot, both ways; plus the
    forger, sending from the daemon-side socket (the same address as the autopilot's traffic)."""

    def __init__(self, nrd_port: int, mock: SitlMock):
        self.nrd = ("127.0.0.1", nrd_port)
        self.mock = mock
        self.to_nrd = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_nrd.bind(("127.0.0.1", 0))
        self.to_ap = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.to_ap.bind(("127.0.0.1", 0))
        self.ap_side_port = self.to_ap.getsockname()[1]
        self.ap_addr = None
        self.reader = MavCodec(255, 190)
        self.forger = MavCodec(1, 1)  # the autopilot's ids
        self.t_attack = None
        self.forged = 0
        self.real_odometry = 0
        self.truth: list[tuple[float, tuple, bool]] = []  # (wall, true NED position, armed)
        self.stop_flag = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def start(self):
        self.thread.start()

    def stop(self):
        self.stop_flag.set()
        self.thread.join(5.0)
        self.to_nrd.close()
        self.to_ap.close()

    def _sample_truth(self):
        st = self.mock.state
        self.truth.append((time.monotonic(), tuple(st.pos_ned_m), bool(self.mock.commander.armed)))

    def _run(self):
        while not self.stop_flag.is_set():
            ready, _, _ = select.select([self.to_nrd, self.to_ap], [], [], 0.05)
            for sock in ready:
                data, addr = sock.recvfrom(65536)
                if sock is self.to_ap:
                    self.ap_addr = addr
                    self.to_nrd.sendto(data, self.nrd)
                    self._after_autopilot(data)
                elif self.ap_addr is not None:
                    self.to_ap.sendto(data, self.ap_addr)

    def _after_autopilot(self, data: bytes):
        self._sample_truth()
        if self.t_attack is None and -self.mock.state.pos_ned_m[2] > AIRBORNE_M:
            self.t_attack = time.monotonic()
        for msg in self.reader.feed(data, datagram=True):
            if msg.get_type() != "ODOMETRY" or msg.get_srcSystem() != 1:
                continue
            self.real_odometry += 1
            if self.t_attack is None:
                continue
            e = time.monotonic() - self.t_attack
            frame = self.forger.pack(
                "ODOMETRY", time_usec=msg.time_usec + LEAD_US, frame_id=msg.frame_id,
                child_frame_id=msg.child_frame_id, x=msg.x + DRIFT_MPS * e, y=msg.y, z=msg.z, q=list(msg.q),
                vx=msg.vx + DRIFT_MPS, vy=msg.vy, vz=msg.vz, rollspeed=msg.rollspeed, pitchspeed=msg.pitchspeed,
                yawspeed=msg.yawspeed, pose_covariance=list(msg.pose_covariance),
                velocity_covariance=list(msg.velocity_covariance), reset_counter=msg.reset_counter,
                estimator_type=msg.estimator_type, quality=msg.quality)
            self.to_nrd.sendto(frame, self.nrd)
            self.forged += 1


def _run_dir(root: Path) -> Path:
    dirs = [p for p in root.iterdir() if p.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


@pytest.fixture(scope="module")
def takeover_flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("takeover")
    scenario = load_scenarios(str(quick_boot_scenario(tmp)))
    port = _free_udp_port()
    log_root = tmp / "runs"
    log_root.mkdir()
    mock = SitlMock("x500v2_paper", scenario)
    relay = _Relay(port, mock)
    autopilot = _Autopilot(MockEndpoint(mock, EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1",
                                                             remote_port=relay.ap_side_port)))
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    t0 = time.monotonic()
    # a short mission; a 0.3 s pose timeout so that a stall of this busy 2-core machine is not a stale pose
    config = short_config(tmp, (("  pose_timeout_s: 0.1 ", "  pose_timeout_s: 0.3 "),))
    proc = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", str(config), "--traj", "hover",
                             "--duration", "4", "--json", "--connect", f"udpin:127.0.0.1:{port}",
                             "--log-root", str(log_root)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=str(Path(__file__).resolve().parents[2]))
    try:
        wait_bound(proc, port)
        relay.start()
        autopilot.start()
        out, err = proc.communicate(timeout=60)
        # the vehicle 1 s after nrd ended: where PX4 (the mock) left it
        t_end = time.monotonic()
        while time.monotonic() < t_end + 1.0:
            time.sleep(0.1)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        autopilot.stop()
        relay.stop()
    wall = time.monotonic() - t0
    assert out.strip(), f"no summary; stderr:\n{err[-3000:]}"
    summary = json.loads(out)
    run = _run_dir(log_root)
    with open(run / "ticks.csv", newline="") as f:
        ticks = list(csv.DictReader(f))
    events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines() if line.strip()]
    print("\ntakeover:", json.dumps({"wall_s": round(wall, 1), "forged": relay.forged, "real": relay.real_odometry,
                                     "outcome": summary.get("outcome"), "guard": summary.get("guard_events"),
                                     "vehicle_state": {k: v for k, v in summary["vehicle_state"].items()
                                                       if k.startswith("pose")}}))
    return summary, ticks, events, relay, err


def test_the_daemon_never_flies_on_the_forged_poses(takeover_flight):
    summary, ticks, _, relay, err = takeover_flight
    assert "Traceback" not in err, err[-3000:]
    assert relay.t_attack is not None and relay.forged >= 20, "the attack never started"
    vs = summary["vehicle_state"]
    assert vs["pose_rejected_stamp"] >= 10  # the forged frames, stamped 0.3 s ahead of PX4's clock
    assert vs["pose_out_of_order"] <= 2  # the real ones are not locked out
    x0 = float(ticks[0]["px"])
    flying = [t for t in ticks if t["armed"] in ("1", "True", "true")]
    assert flying
    worst = max(abs(float(t["px"]) - x0) for t in flying)
    assert worst < 0.25, f"nrd's pose ran {worst:.2f} m North: it flew on forged frames"


def test_the_conflict_is_a_guard_event_that_holds_and_lands(takeover_flight):
    summary, _, events, _, _ = takeover_flight
    kinds = [e["kind"] for e in summary.get("guard_events") or []]
    assert "pose_conflict" in kinds, summary.get("guard_events")
    ev = next(e for e in summary["guard_events"] if e["kind"] == "pose_conflict")
    assert ev["action"] == "px4_hold_land"
    assert summary["vehicle_state"]["pose_conflicts"] >= 1


def test_the_true_vehicle_stays_inside_the_geofence_and_ends_landed(takeover_flight):
    _, _, _, relay, _ = takeover_flight
    fence = GuardConfig()
    outside = [(t, p) for t, p, _ in relay.truth if fence.fence_violation(p) is not None]
    assert not outside, f"the true vehicle left the geofence: {outside[:3]}"
    _, p_last, armed_last = relay.truth[-1]
    assert not armed_last and -p_last[2] < 0.1, (p_last, armed_last)
