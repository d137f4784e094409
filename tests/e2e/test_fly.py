"""nrd fly end to end: the real daemon process over real UDP on 127.0.0.1 against the built-in sitl_mock
process, in real time; a serial-PTY mission; SIGTERM mid-flight takes the safe path."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from .quick import quick_boot_scenario, short_config

pytestmark = pytest.mark.slow


def _nrd(*args, timeout=120, **kw):
    return subprocess.run([sys.executable, "-m", "nrd.cli", *args], capture_output=True, text=True, timeout=timeout,
                          **kw)


@pytest.mark.parametrize("traj,duration,bound", [("hover", 6, 0.02), ("lemniscate", 10, 0.2)])
def test_fly_against_the_embedded_mock_over_udp(tmp_path, traj, duration, bound):
    r = _nrd("fly", "--traj", traj, "--duration", str(duration), "--json", "--log-root", str(tmp_path))
    assert r.returncode == 0, r.stderr + r.stdout[-3000:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    assert s["rmse_m"] is not None and s["rmse_m"] < bound
    # timing is the machine's (nrd bench loop measures it); what must hold on a busy CI machine too is that the
    # setpoint stream never had a gap or ran below half the loop rate (issue #14)
    assert not [e for e in s["guard_events"] if e["kind"] in ("command_gap", "low_rate")]
    assert s["loop_jitter_ms"]["p99"] is not None and s["latency_ms"]["median"] is not None
    assert s["connect"].startswith("embedded sitl_mock -> udpin:127.0.0.1:")


def test_fly_nr_plus_over_udp(tmp_path):
    """nr-plus in real time: TIMESYNC-based latency compensation, the table of reference inputs, the same guard."""
    # a short mission (tests/e2e/quick.py), the RMSE after the default 5 s of tracking as before
    r = _nrd("fly", "--config", str(short_config(tmp_path, mission={"transient_s": 5.0})), "--traj", "lemniscate",
             "--duration", "10", "--controller", "nr-plus", "--json", "--log-root", str(tmp_path))
    assert r.returncode == 0, r.stderr + r.stdout[-3000:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    assert s["controller"] == "nr-plus" and s["rmse_m"] < 0.03  # nr: ~0.05 m on this row
    assert s["max_abs_rate_rad_s"] <= 0.8 + 1e-9


def test_fly_pose_scheduled_over_udp(tmp_path):
    """--schedule pose: a tick per new pose; the command follows the pose by well under a period."""
    r = _nrd("fly", "--config", str(short_config(tmp_path)), "--traj", "hover", "--duration", "6", "--schedule", "pose",
             "--json", "--log-root", str(tmp_path))
    assert r.returncode == 0, r.stderr + r.stdout[-3000:]
    s = json.loads(r.stdout)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    # the tick follows the pose: the median pose-to-command latency is below the 10 ms period however busy the
    # machine (a deadline tick would wait up to a period; nrd bench loop measures it: 0.88 ms p99 idle)
    assert s["latency_ms"]["median"] < 10.0


def test_sigterm_mid_flight_lands(tmp_path):
    p = subprocess.Popen([sys.executable, "-m", "nrd.cli", "fly", "--config", str(short_config(tmp_path)), "--traj",
                          "circle_horizontal", "--duration", "30", "--json", "--log-root", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(10.0)  # start ~2 s, PX4 up (0.5 s), stream, OFFBOARD, arm, take off (2 s), settle: tracking
        p.send_signal(signal.SIGTERM)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    s = json.loads(out)
    assert s["outcome"] == "aborted" and "SIGTERM" in s["abort_reason"]
    assert s["landed"] and s["disarmed"], err


def test_fly_over_a_serial_pty(tmp_path):
    mock = subprocess.Popen([sys.executable, "-m", "sitl_mock", "--pty", "--vehicle", "x500v2_paper",
                             "--scenario", str(quick_boot_scenario(tmp_path)), "--duration", "90"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        line = mock.stdout.readline()
        path = line.split(" on ")[1].split(";")[0].strip()
        assert path.startswith("/dev/")
        r = _nrd("fly", "--config", str(short_config(tmp_path)), "--traj", "hover", "--duration", "5",
                 "--connect", f"{path}:921600", "--json", "--log-root", str(tmp_path))
        assert r.returncode == 0, r.stderr + r.stdout[-3000:]
        s = json.loads(r.stdout)
        assert s["outcome"] == "completed" and s["landed"] and s["disarmed"]
    finally:
        mock.terminate()
        mock.wait(10)
