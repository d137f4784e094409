"""The shell's operator paths: escalating signals, checkpointed summaries, the embedded mock's lifecycle.

Signals are delivered in lockstep through the same :class:`nrd.app.signals.SignalEscalation`
that real SIGINT/SIGTERM/SIGUSR1 use (run_sim ``signals=``).  Times: the mission streams
1 s, enters OFFBOARD, arms, takes off for ``takeoff_duration_s`` and settles before
tracking; a signal at 12 s arrives in the air.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from nrd.app.config import load_app_config
from nrd.app.runner import EmbeddedMock, run_sim
from nrd.app.signals import SignalEscalation
from nrd.trajectories import make_trajectory

CFG = load_app_config(None)


class _Recorder:
    def __init__(self):
        self.calls = []

    def request_stop(self, reason):
        self.calls.append(("stop", reason))

    def request_land(self, reason):
        self.calls.append(("land", reason))

    def request_kill(self):
        self.calls.append(("kill", None))


def test_escalation_steps_stop_land_then_force_disarm():
    d = _Recorder()
    esc = SignalEscalation(d)
    assert [esc("SIGINT"), esc("SIGTERM"), esc("SIGINT"), esc("SIGINT")] == ["stop", "land", "force_disarm",
                                                                          "force_disarm"]
    assert [c[0] for c in d.calls] == ["stop", "land", "kill", "kill"]
    assert esc("SIGUSR1") == "force_disarm"  # nrd kill: always at once
    with pytest.raises(ValueError, match="SIGINT"):
        esc("SIGHUP")


def _events(summary):
    with open(os.path.join(summary["log_dir"], "events.jsonl"), encoding="utf-8") as f:
        return [json.loads(line) for line in f]


def _first(events, kind, **match):
    return next(e for e in events if e["kind"] == kind and all(e.get(k) == v for k, v in match.items()))


def test_one_signal_holds_then_lands(tmp_path):
    s = run_sim(CFG, make_trajectory("hover"), duration_s=20.0, run_root=tmp_path, signals=[(12.0, "SIGINT")])
    assert s["outcome"] != "completed" and s["landed"] and s["disarmed"]
    ev = _events(s)
    land = _first(ev, "command", command=21)
    assert land["t"] - 12.0 > 0.9  # the safe path holds ~1 s before MAV_CMD_NAV_LAND


def test_a_second_signal_lands_at_once_and_repeats_never_restart_the_hold(tmp_path):
    sigs = [(12.0, "SIGINT"), (12.3, "SIGINT")]
    s = run_sim(CFG, make_trajectory("hover"), duration_s=20.0, run_root=tmp_path, signals=sigs)
    assert s["landed"] and s["disarmed"]
    ev = _events(s)
    land = _first(ev, "command", command=21)
    assert 12.3 <= land["t"] < 12.3 + 0.05  # within the next ticks after the second signal
    assert [g["kind"] for g in s["guard_events"]] == ["operator_land"]


def test_a_third_signal_force_disarms(tmp_path):
    sigs = [(12.0, "SIGTERM"), (12.2, "SIGTERM"), (12.4, "SIGTERM")]
    s = run_sim(CFG, make_trajectory("hover"), duration_s=20.0, run_root=tmp_path, signals=sigs)
    ev = _events(s)
    kill = next(e for e in ev if e["kind"] == "command" and e["command"] == 400 and e["params"][1] == 21196)
    assert 12.4 <= kill["t"] < 12.45
    assert s["guard_events"][-1]["kind"] == "kill"
    acks = [e for e in ev if e["kind"] == "link" and e.get("event") == "command_result" and e["command"] == 400
            and e["t"] >= kill["t"]]
    assert [a["result_name"] for a in acks] == ["ACCEPTED"]  # PX4 (the mock's commander) acknowledged it
    # the summary's word is PX4's: the mission waited for a HEARTBEAT that says disarmed (issue #14: it said false)
    assert s["disarmed"] is True
    done = [e for e in ev if e["kind"] == "phase" and e["phase"] == "done"]
    # held over time (#25 row 2: the summary says what PX4 reported consistently): 1.1-2.1 s after the first
    assert done[-1]["note"] == "force disarm confirmed by a HEARTBEAT" and done[-1]["t"] - kill["t"] <= 2.2


def test_summary_is_checkpointed_at_each_phase_change(tmp_path):
    """A flight that dies mid-track (here: an exception from the progress hook) leaves a valid summary."""
    def boom(line):
        if "track" in line:
            raise KeyboardInterrupt  # stands in for a crash the process does not survive
    with pytest.raises(KeyboardInterrupt):
        run_sim(CFG, make_trajectory("hover"), duration_s=20.0, run_root=tmp_path, on_progress=boom)
    (run,) = list(tmp_path.iterdir())
    summary = json.loads((run / "summary.json").read_text())
    assert summary["partial"] is True and summary["phase"] == "settle"  # the last checkpoint before track
    assert summary["mode"] == "sim" and summary["controller"] == "nr"


def test_final_summary_is_not_partial(tmp_path):
    s = run_sim(CFG, make_trajectory("hover"), duration_s=3.0, run_root=tmp_path)
    on_disk = json.loads((tmp_path / os.path.basename(s["log_dir"]) / "summary.json").read_text())
    assert on_disk["partial"] is False and on_disk["outcome"] == s["outcome"]


def test_an_early_exit_of_the_embedded_mock_stops_the_mission_with_its_error(tmp_path):
    class Fake(EmbeddedMock):
        def __init__(self, log_path):
            self.log_path = log_path
            self._log = open(log_path, "wb")
            self.proc = subprocess.Popen([sys.executable, "-c", "import sys; print('nrd-sitl: error: bad airframe');"
                                          " sys.exit(2)"], stdout=self._log, stderr=subprocess.STDOUT)
            self.failure = None

    import asyncio

    mock = Fake(tmp_path / "sitl_mock.log")
    d = _Recorder()
    asyncio.run(asyncio.wait_for(mock.watch(d, poll_s=0.01), 10.0))
    mock.stop()
    assert d.calls == [("stop", mock.failure)]
    assert "exited (2)" in mock.failure and "bad airframe" in mock.failure


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux-only")
def test_the_embedded_mock_dies_with_nrd(tmp_path):
    """SIGKILL the parent: the mock gets SIGTERM from the kernel (no orphan left flying)."""
    script = textwrap.dedent(f"""
        import sys, time
        from nrd.app.runner import EmbeddedMock
        m = EmbeddedMock("x500", None, 9, 60.0, {str(tmp_path / 'mock.log')!r})
        print(m.proc.pid, flush=True)
        time.sleep(60)
    """)
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        child = int(parent.stdout.readline())
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                os.kill(child, 0)
            except ProcessLookupError:
                break
            time.sleep(0.05)
        else:
            os.kill(child, signal.SIGKILL)
            pytest.fail("the embedded mock outlived its parent")
    finally:
        if parent.poll() is None:
            parent.kill()
