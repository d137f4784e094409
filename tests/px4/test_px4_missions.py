"""Full missions on real PX4 firmware (PX4 SITL, SIH quadrotor X, configs/sih.yaml): the daemon over UDP and over a
serial pty, each controller, a perturbed vehicle, a takeover, the guard handing the vehicle back to PX4's commander,
the kill switch over the link and the service. Bounds are what a correct mission must show on any machine
(completed, landed and disarmed as PX4's own commander reports; tracking within a band measured on PX4 with a wide
margin), not benchmark figures (`nrd bench px4` measures those, docs/px4.md)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

from nrd.bench.pty_bridge import PtyBridge

from .conftest import REPO, SIH_CONFIG, Mav, fly_summary, nrd, sih_config

NRD = [sys.executable, "-m", "nrd.cli"]


def _completed(s: dict) -> None:
    assert s["outcome"] == "completed", s.get("abort_reason")
    assert s["landed"] and s["disarmed"]
    assert not [e for e in s["guard_events"] if e["kind"] in ("command_gap", "low_rate")]


def test_nr_mission_over_udp(px4_sitl, tmp_path):
    px4 = px4_sitl()
    s = fly_summary(px4, tmp_path, "--traj", "lemniscate", "--controller", "nr", "--duration", "8")
    _completed(s)
    # measured on PX4 SITL: 0.12-0.13 m (docs/px4.md); a diverging or mis-signed loop is metres
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.3
    assert s["link"]["vehicle_autopilot_reboots"] == 0 and s["link"]["bad_crc"] == 0


def test_px4_ff_mission_over_a_serial_pty(px4_sitl, tmp_path):
    """PX4 on a serial device (one end of a pty pair, as a flight controller's TELEM2), nrd on the other end;
    px4-ff: PX4's own position control with feed-forward."""
    with PtyBridge(tmp_path / "ttyPX4", tmp_path / "ttyNRD") as bridge:
        px4 = px4_sitl(serial=f"{bridge.path_a}:921600")
        # sih.yaml's 4 s take-off: PX4's own position control ramps its climb in (its take-off state machine,
        # MPC_TKO_RAMP_T, MPC_TKO_SPEED) and fell 1.01 m behind conftest's 2 s one (measured; the guard's bound is 1 m)
        s = fly_summary(px4, tmp_path, "--traj", "lemniscate", "--controller", "px4-ff", "--duration", "8",
                        config=sih_config(tmp_path, mission={"takeoff_duration_s": 4.0}),
                        connect=f"{bridge.path_b}:921600")
        assert bridge.bytes_a_to_b > 100_000 and bridge.bytes_b_to_a > 10_000  # the mission really went over it
    _completed(s)
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.4
    assert s["link"]["bad_crc"] == 0 and s["link"]["garbage_bytes"] == 0


def test_nr_plus_on_a_heavier_vehicle_with_slower_rate_loops_nrd_not_told(px4_sitl, tmp_path):
    """Mass +15 % and roll/pitch rate gain x0.6 on PX4; nrd flies configs/sih.yaml as shipped (1.0 kg)."""
    px4 = px4_sitl(SIH_MASS=1.15, MC_ROLLRATE_K=0.6, MC_PITCHRATE_K=0.6)
    s = fly_summary(px4, tmp_path, "--traj", "lemniscate", "--controller", "nr-plus", "--duration", "8")
    _completed(s)
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.3
    assert s["max_abs_rate_rad_s"] <= 0.8 + 1e-9


def test_takeover_of_a_px4_already_flying(px4_sitl, tmp_path):
    """Another program arms PX4 and takes off in AUTO.TAKEOFF; `nrd fly --takeover` holds where it finds the
    vehicle, switches to OFFBOARD without arming, flies the mission and lands; without --takeover it refuses."""
    px4 = px4_sitl()
    mav = Mav(px4)
    try:
        assert mav.command(400, 1.0) == 0  # arm
        assert mav.command(22, 0, 0, 0, float("nan"), float("nan"), float("nan"), float("nan")) == 0  # NAV_TAKEOFF
        mav.wait(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < -1.2, 20, "climbing above 1.2 m")
    finally:
        mav.close()
    refused = nrd("fly", "--config", SIH_CONFIG, "--connect", px4.connect, "--traj", "hover", "--duration", "3",
                  "--json", "--log-root", str(tmp_path / "runs"))
    assert refused.returncode != 0, refused.stdout[-2000:]
    why = json.loads(refused.stdout)
    assert why["outcome"] == "aborted" and "--takeover" in why["abort_reason"], why.get("abort_reason")
    assert "already armed and in air" in why["abort_reason"]
    s = fly_summary(px4, tmp_path, "--traj", "hover", "--duration", "3", "--takeover")
    _completed(s)


def test_the_guard_hands_the_vehicle_to_px4s_commander_which_lands_it(px4_sitl, tmp_path):
    """A tracking-error bound below what nr flies (0.03 m) trips the guard while tracking: nrd aborts with NAV_LAND
    and PX4's own commander lands and disarms the vehicle, confirmed by PX4, never reported as a clean flight."""
    px4 = px4_sitl()
    config = sih_config(tmp_path, guard={"max_tracking_error_m": 0.03})
    s = fly_summary(px4, tmp_path, "--traj", "circle_horizontal", "--controller", "nr", "--duration", "10",
                    config=config, ok=False)
    assert s["outcome"] == "aborted" and "tracking" in (s["abort_reason"] or ""), s["abort_reason"]
    assert s["landed"] and s["disarmed"]
    assert [e for e in s["guard_events"] if "tracking" in e["kind"]]


def test_kill_over_the_link_disarms_px4_in_the_air(px4_sitl, tmp_path):
    """nrd dies mid-air (SIGKILL); `nrd kill --connect` force-disarms PX4 in flight and reports DISARMED only once
    PX4 says so; a plain peer then reads PX4's HEARTBEAT disarmed."""
    px4 = px4_sitl()
    p = subprocess.Popen(NRD + ["fly", "--config", sih_config(tmp_path), "--connect", px4.connect, "--traj", "hover",
                                "--duration", "30", "--json", "--log-root", str(tmp_path / "runs")],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=str(REPO))
    try:
        deadline = time.monotonic() + 40
        runs = tmp_path / "runs"
        while time.monotonic() < deadline:  # wait until the mission is tracking (its summary says the phase)
            found = list(runs.glob("*/summary.json"))
            if found:
                try:
                    if json.loads(found[0].read_text()).get("phase") in ("track",):
                        break
                except (ValueError, OSError):
                    pass
            time.sleep(0.5)
        else:
            raise AssertionError("the mission never reached tracking")
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    r = nrd("kill", "--connect", px4.connect, "--timeout", "5")
    assert r.returncode == 0 and "DISARMED" in r.stdout, r.stdout + r.stderr
    mav = Mav(px4)
    try:
        assert mav.armed() is False
    finally:
        mav.close()


def test_serve_and_ctl_start_fly_a_mission_on_px4(px4_sitl, tmp_path):
    px4 = px4_sitl()
    sock = tmp_path / "ctl.sock"
    log = open(tmp_path / "serve.log", "w")
    p = subprocess.Popen(NRD + ["serve", "--config", sih_config(tmp_path), "--connect", px4.connect, "--log-root",
                                str(tmp_path / "runs"), "--socket", str(sock)], stdout=log,
                         stderr=subprocess.STDOUT, cwd=str(REPO), env={**__import__("os").environ,
                                                                       "NOTIFY_SOCKET": ""})

    def status() -> dict | None:
        r = subprocess.run(NRD + ["ctl", "--socket", str(sock), "status", "--json"], capture_output=True,
                           text=True, timeout=10)
        return json.loads(r.stdout) if r.returncode == 0 else None

    def wait(pred, timeout, what):
        deadline = time.monotonic() + timeout
        last = None
        while time.monotonic() < deadline:
            assert p.poll() is None, f"nrd serve exited ({p.returncode}) waiting for {what}"
            last = status() if sock.exists() else None
            if last is not None and pred(last):
                return last
            time.sleep(0.3)
        raise AssertionError(f"timed out waiting for {what}: {json.dumps(last)[:1500]}")

    try:
        wait(lambda s: s["link"]["up"], 30, "the link")
        r = subprocess.run(NRD + ["ctl", "--socket", str(sock), "start", "--traj", "hover", "--duration", "3"],
                           capture_output=True, text=True, timeout=15)
        assert r.returncode == 0 and "accepted" in r.stdout, r.stdout + r.stderr
        s = wait(lambda s: s["mission"] is None and s["last_mission"], 90, "the mission's end")
        assert s["last_mission"]["outcome"] == "completed", s["last_mission"]
        assert s["vehicle"]["armed"] is False
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            p.wait(30)
        log.close()
