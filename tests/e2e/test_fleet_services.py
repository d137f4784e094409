"""A fleet of three ``nrd serve`` services (each with its built-in sitl_mock, its own control socket: on a lab's
vehicles each on its own Pi, reached over an SSH-forwarded socket) coordinated by ``nrd fleet fly`` from the
ground: held starts, one shared start time, all land together; a service that stops answering mid-flight lands
the other two."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from .quick import FLEET_MISSION, short_config

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
NAMES = ("alpha", "bravo", "charlie")


@pytest.fixture(scope="module")
def services(tmp_path_factory):
    root = tmp_path_factory.mktemp("services")
    short = str(short_config(root, mission=FLEET_MISSION))  # PX4 already booted, settle 0.5 s (tests/e2e/quick.py)
    procs = {}
    for n in NAMES:
        procs[n] = subprocess.Popen([sys.executable, "-m", "nrd.cli", "serve", "--socket", str(root / f"{n}.sock"),
                                     "--log-root", str(root / f"runs-{n}"), "--config", short, "--quiet"], cwd=str(REPO),
                                    stdout=subprocess.DEVNULL, stderr=open(root / f"{n}.log", "wb"))
    fleet = yaml.safe_load((REPO / "configs" / "fleets" / "circle3.yaml").read_text())
    fleet["name"] = "services3"
    for v in fleet["vehicles"]:
        v.update(service=str(root / f"{v['name']}.sock"), config=short, target_system=1)
    path = root / "fleet.yaml"
    path.write_text(yaml.safe_dump(fleet, sort_keys=False))
    _wait_until_linked(root)
    yield root, path, procs
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs.values():
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()


def _wait_until_linked(root: Path, timeout_s: float = 60.0) -> None:
    """Every service up and hearing its autopilot (a loaded machine starts three services and mocks slowly)."""
    import asyncio

    from nrd.fleet.remote import request

    deadline = time.monotonic() + timeout_s
    for n in NAMES:
        while True:
            try:
                st = asyncio.run(request(root / f"{n}.sock", {"cmd": "status"}, timeout_s=5.0))
                if st.get("link", {}).get("up"):
                    break
            except (OSError, asyncio.TimeoutError, ValueError):
                pass
            assert time.monotonic() < deadline, f"service {n} never heard its autopilot"
            time.sleep(0.5)


def _json(out: str, err: str) -> dict:
    assert out.strip(), f"nrd fleet fly printed no summary:\n{err[-3000:]}"
    return json.loads(out)


def _fleet(root: Path, path: Path, duration: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "nrd.cli", "fleet", "fly", "--fleet", str(path), "--duration",
                             str(duration), "--json", "--log-root", str(root / "ground")], cwd=str(REPO),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_three_services_fly_the_formation_from_one_shared_start(services):
    root, path, _ = services
    proc = _fleet(root, path, 6.0)
    out, err = proc.communicate(timeout=150)
    s = _json(out, err)
    assert s["mode"] == "services" and s["outcome"] == "completed", (s["abort_reason"], err[-2000:])
    for name, v in s["vehicles"].items():
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["rmse_m"] is not None and v["rmse_m"] < 0.3
    starts = set()
    for n in NAMES:
        ev = [json.loads(x) for f in (root / f"runs-{n}").glob("*/events.jsonl") for x in f.read_text().splitlines()]
        starts |= {round(e["t"], 2) for e in ev if e.get("kind") == "fleet" and e.get("what") == "start_tracking"}
    assert len(starts) == 1, f"the services started tracking at different times: {starts}"
    assert s["min_separation_m"] >= 0.5


def test_a_service_that_stops_answering_lands_the_other_two(services):
    root, path, procs = services
    proc = _fleet(root, path, 20.0)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            time.sleep(0.5)
            phases = [json.loads(f.read_text()).get("phase") for f in (root / "runs-bravo").glob("*/summary.json")]
            if "track" in phases:
                break
        procs["bravo"].send_signal(signal.SIGKILL)  # the vehicle's computer is gone
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    s = _json(out, err)
    assert s["outcome"] == "aborted" and s["aborted_by"] == "bravo", (s["abort_reason"], err[-2000:])
    assert "stopped answering" in s["vehicles"]["bravo"]["abort_reason"]
    for name in ("alpha", "charlie"):
        v = s["vehicles"][name]
        assert v["landed"] is True and v["disarmed"] is True, (name, v)
        assert v["abort_reason"].startswith("fleet_abort: bravo: "), v["abort_reason"]


def test_a_held_fleet_mission_whose_coordinator_went_silent_takes_its_safe_path(services):
    """fleet_start and then nothing (the ground computer died): the mission, still held on the ground, ends by
    itself after FLEET_SILENCE_S; nothing was armed.  (Polled with plain ``status``: a fleet_* request would count
    as the coordinator's voice.)"""
    import asyncio

    from nrd.fleet.remote import request
    from nrd.service.supervisor import FLEET_SILENCE_S

    root, _, _ = services
    sock = root / "alpha.sock"
    placement = {"trajectory": "circle_horizontal", "origin_room_ned_m": [1.8, 0.0, 0.0]}
    answer = asyncio.run(request(sock, {"cmd": "fleet_start", "placement": placement, "duration_s": 6.0,
                                        "controller": None}))
    assert answer["ok"], answer
    t0 = time.monotonic()
    deadline = t0 + FLEET_SILENCE_S + 20.0
    st: dict = {}
    while time.monotonic() < deadline:
        time.sleep(1.0)
        st = asyncio.run(request(sock, {"cmd": "status"}, timeout_s=5.0))
        last = st.get("last_mission") or {}
        if st.get("mission") is None and "coordinator went silent" in str(last.get("abort_reason")):
            break
    else:
        raise AssertionError(f"the held mission did not end by itself: {st}")
    assert time.monotonic() - t0 >= FLEET_SILENCE_S - 1.0
    assert last.get("disarmed") is True and st["vehicle"]["armed"] is False
