"""Fixtures for the tests that fly on real PX4 firmware (PX4 SITL, SIH quadrotor X; ../shared/px4-sitl/README.md).

Every test here is marked ``px4`` and ``slow`` and runs in the serial xdist group "service" (tests/conftest.py), one
after another and never beside another service flight. Where ``NRD_PX4_SITL`` is unset or names no PX4 SITL folder, each test is skipped with the reason
(a fresh clone tests itself; ``.ci/run`` sets it to ../shared/px4-sitl). ``px4_sitl`` is a factory: it starts a
fresh PX4 (parameters from the test: ``px4_sitl(SIH_MASS=1.15)``), waits for "Ready for takeoff" and stops it after
the test, keeping its console and .ulg under the test's tmp_path.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from nrd.bench.px4_sitl import Px4Sitl, px4_sitl_unavailable

REPO = Path(__file__).resolve().parents[2]
SIH_CONFIG = str(REPO / "configs" / "sih.yaml")
#: the mission phases a flight here shortens (configs/sih.yaml: take-off 4 s, settle 2 s, return 4 s): the tests
#: are of what PX4 answers while nrd tracks and lands, and the px4 group flies one after another (tests/conftest.py);
#: the RMSE keeps sih.yaml's 5 s transient, the landing is PX4's own
SHORT_MISSION = {"takeoff_duration_s": 2.0, "settle_s": 0.5, "return_duration_s": 2.0}


def pytest_collection_modifyitems(config, items):
    why = px4_sitl_unavailable()
    here = Path(__file__).parent
    for item in items:
        if here in item.path.parents:
            item.add_marker(pytest.mark.px4)
            item.add_marker(pytest.mark.slow)
            if why:
                item.add_marker(pytest.mark.skip(reason=f"real PX4 not available: {why}"))


@pytest.fixture
def px4_sitl(tmp_path):
    """Factory: ``px4 = px4_sitl(serial=None, **params)`` -> a started, ready :class:`Px4Sitl`."""
    started: list[Px4Sitl] = []

    def make(serial: str | None = None, ready: bool = True, **params) -> Px4Sitl:
        px4 = Px4Sitl(run_dir=tmp_path / f"px4-{len(started)}", params=params, serial=serial)
        px4.start()
        started.append(px4)
        if ready:
            px4.wait_ready()
        return px4

    yield make
    for px4 in started:
        px4.stop()


def nrd(*args, timeout=180, **kw) -> subprocess.CompletedProcess:
    """Run ``nrd ARGS`` (this checkout's) and return the finished process."""
    return subprocess.run([sys.executable, "-m", "nrd.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=str(REPO), **kw)


def fly_summary(px4: Px4Sitl, tmp_path: Path, *args, config: str | None = None, connect: str | None = None,
                timeout=180, ok: bool = True) -> dict:
    """``nrd fly --config CONFIG --connect PX4 ARGS --json``: the summary (asserting nrd exited 0, or non-zero
    where ``ok`` is False: an aborted mission). ``config`` None: sih.yaml with :data:`SHORT_MISSION`."""
    if config is None:
        config = sih_config(tmp_path)
    r = nrd("fly", "--config", config, "--connect", connect or px4.connect, "--json", "--log-root",
            str(tmp_path / "runs"), *args, timeout=timeout)
    assert (r.returncode == 0) == ok, (f"nrd fly exit code {r.returncode}, expected {'0' if ok else 'non-zero'}:\n"
                                       f"{r.stderr[-3000:]}\n{r.stdout[-2000:]}\n"
                                       f"PX4 console tail:\n{px4.console()[-1500:]}")
    return json.loads(r.stdout)


def sih_config(tmp_path: Path, **sections) -> str:
    """configs/sih.yaml with :data:`SHORT_MISSION` and some keys replaced (``guard={"max_tracking_error_m": 0.03}``),
    written under tmp_path."""
    import yaml

    cfg = yaml.safe_load(Path(SIH_CONFIG).read_text())
    cfg["mission"].update(SHORT_MISSION)
    for section, keys in sections.items():
        cfg[section].update(keys)
    path = tmp_path / f"sih_edited_{len(list(tmp_path.glob('sih_edited_*.yaml')))}.yaml"  # each call its own file
    path.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return str(path)


class Mav:
    """A plain pymavlink peer on PX4's offboard port (another program than nrd: a GCS script, a pilot's tool)."""

    def __init__(self, px4: Px4Sitl) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + px4.instance}", source_system=250,
                                            source_component=190)
        hb = self.m.wait_heartbeat(timeout=10)
        assert hb is not None, "no PX4 HEARTBEAT on the offboard port"
        self.target = (self.m.target_system, self.m.target_component)

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG until its COMMAND_ACK (re-sent every 0.5 s, 5 times); the result."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(5):
            self.m.mav.command_long_send(*self.target, cmd, confirmation, *p)
            ack = self.m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            while ack is not None and ack.command != cmd:
                ack = self.m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
            if ack is not None:
                return int(ack.result)
        raise AssertionError(f"no COMMAND_ACK for command {cmd}")

    def wait(self, pred, timeout: float, what: str):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.m.recv_match(blocking=True, timeout=0.5)
            if msg is not None and pred(msg):
                return msg
        raise AssertionError(f"timed out ({timeout} s) waiting for {what}")

    def armed(self, timeout: float = 3.0) -> bool:
        hb = self.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1, timeout, "a HEARTBEAT")
        return bool(hb.base_mode & 128)

    def close(self) -> None:
        self.m.close()


import time  # noqa: E402  (used by Mav)
