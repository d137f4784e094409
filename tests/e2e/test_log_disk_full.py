"""#25 row 9: the log disk fills during a mission.  A failing log never touches the flight.

The disk is injected, not filled: every file the flight log opens (``nrd.records.flightlog``'s ``open``) shares one
:class:`FullDisk`, which starts refusing every write with ``OSError(ENOSPC)`` once the events file has recorded the
``track`` phase (mid-flight, whatever the machine's speed).  ``nrd fly`` (in process, real UDP on 127.0.0.1 against
the embedded sitl_mock process) must complete its mission, landed and disarmed by PX4's (the mock's) own report,
with ``log_degraded`` in the summary and one warning on stderr; ``nrd serve`` must stay up after such a mission and
answer ``status``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json

import pytest

from nrd.app.config import load_app_config
from nrd.records import flightlog
from tests.unit.full_disk import FullDisk

from .quick import quick_boot_scenario

pytestmark = pytest.mark.slow


def _short_cfg(tmp_path):
    """The default config with a short mission on a mock whose PX4 is already booted (tests/e2e/quick.py)."""
    cfg = load_app_config(None)
    m = dataclasses.replace(cfg.mission, takeoff_duration_s=1.5, settle_s=0.5, return_duration_s=1.0)
    sim = dataclasses.replace(cfg.sim, scenario=str(quick_boot_scenario(tmp_path)))
    return dataclasses.replace(cfg, mission=m, sim=sim)


def test_nrd_fly_completes_and_lands_when_the_log_disk_fills_mid_track(tmp_path, monkeypatch, capsys):
    from nrd.app.runner import run_fly
    from nrd.trajectories import make_trajectory

    disk = FullDisk()
    monkeypatch.setattr(flightlog, "open", disk.open, raising=False)
    summary = run_fly(_short_cfg(tmp_path), make_trajectory("hover"), "nr", duration_s=1.5, run_root=tmp_path)
    err = capsys.readouterr().err
    assert disk.full.is_set() and disk.refused > 0  # the disk did fill, in the track phase
    assert summary["outcome"] == "completed", summary.get("abort_reason")
    assert summary["landed"] is True and summary["disarmed"] is True  # the mock's (PX4's) own report
    assert summary["log_degraded"] is True and summary["log_bytes_lost"] >= 0
    assert "No space left on device" in summary["log_write_error"]
    assert err.count("logging degraded") == 1, err  # said once on stderr
    assert "summary.json" in err  # the final summary could not be written: said, the summary is returned


def test_nrd_serve_stays_up_after_a_mission_whose_log_disk_filled(tmp_path, monkeypatch):
    from nrd.service.protocol import Request
    from nrd.service.serve import serve

    disk = FullDisk()
    monkeypatch.setattr(flightlog, "open", disk.open, raising=False)
    seen: dict = {}

    async def main():
        ready = asyncio.get_running_loop().create_future()
        task = asyncio.ensure_future(serve(_short_cfg(tmp_path), run_root=tmp_path / "runs", socket_path=tmp_path / "s.sock",
                                           on_ready=lambda s: ready.set_result(s)))
        service = await asyncio.wait_for(ready, 30)
        try:
            for _ in range(300):
                if service.ready and service.state.pose is not None:
                    break
                await asyncio.sleep(0.1)
            answer = service.start(Request("start", "hover", None, None, 1.5), source="ctl")
            assert answer["ok"], answer
            for _ in range(600):
                if service.missions >= 1:
                    break
                assert not task.done(), "nrd serve exited during the mission"
                await asyncio.sleep(0.1)
            await asyncio.sleep(0.5)
            assert not task.done(), "nrd serve exited after the mission"
            seen["status"] = service.handle(Request("status"))
        finally:
            service.signal("SIGTERM")
        seen["last"] = await asyncio.wait_for(task, 30)

    asyncio.run(main())
    assert disk.full.is_set()
    status = seen["status"]
    assert status["ok"] and status["service"]["missions"] == 1
    last = seen["last"]
    assert last["outcome"] == "completed" and last["landed"] and last["disarmed"], {k: last.get(k) for k in ("outcome", "abort_reason", "landed", "disarmed", "log_dir")}
    assert last["log_degraded"] is True
    json.dumps(status)
