"""nrd doctor and nrd identify on real PX4 firmware (PX4 SITL, SIH quadrotor X, configs/sih.yaml).

doctor: every parameter it reads as real PX4 answers PARAM_REQUEST_READ, its verdicts on a nominal PX4 (no fail; the
hover check against SIH's own mass; no frame lost on 127.0.0.1, the undecoded ids counted, against a raw capture of
the same link) and on a misconfigured one (Hold on offboard loss, a 30 deg/s roll-rate limit, SIH_MASS 1.15: failed,
failed, warned for the 1.0 kg config, passed for a 1.15 kg one).  identify: a short flight on a perturbed PX4 (SIH_MASS
1.15, MC_ROLL/PITCHRATE_K 0.6, nrd not told) writes a config whose numbers match the simulator's, drag (no legs flown)
falling back to the base with a warning; then nr-plus flown with the written config on the same PX4."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import socket
import time

import pytest

from nrd.app.config import load_app_config
from nrd.doctor.checks import FAIL, PASS, WARN, run_checks
from nrd.doctor.probe import probe

from .conftest import SIH_CONFIG, fly_summary, nrd, sih_config

#: the link checks: their level depends on the machine's load, never on PX4's parameters
LINK = {"pose-stream", "stream-rates", "timesync"}
#: PX4 main's values of what the doctor reads, as SITL's SIH quadx has them (its parameter reference)
PX4_SITL_VALUES = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0,
                   "MC_YAWRATE_MAX": 200.0, "MPC_THR_HOVER": 0.5, "HTE_THR_RANGE": 0.2, "MPC_TILTMAX_AIR": 45.0,
                   "EKF2_EV_CTRL": 0, "EKF2_HGT_REF": 1, "EKF2_EV_DELAY": 0.0, "RC_MAP_OFFB_SW": 0,
                   "SYS_AUTOSTART": 10040, "SYS_HITL": 0, "SIH_VEHICLE_TYPE": 0, "SIH_MASS": 1.0, "SIH_T_MAX": 5.0}


def _raw_capture(port: int, seconds: float) -> tuple:
    """(frames, frames missing, frames of ids pymavlink lacks) from PX4's datagrams on ``port``: a header walk of
    each datagram (whole MAVLink 2 frames, as PX4 sends them) and the plain sum of sequence steps - 1 per sender,
    nothing shared with nrd.doctor.seqcount."""
    from pymavlink.dialects.v20 import common as mavlink

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", port))
    s.settimeout(0.2)
    last, frames, missing, unknown = {}, 0, 0, 0
    t_end = time.monotonic() + seconds
    try:
        while time.monotonic() < t_end:
            try:
                d = s.recv(65536)
            except socket.timeout:
                continue
            i = 0
            while i + 12 <= len(d) and d[i] == 0xFD:
                seq, sender, msgid = d[i + 4], (d[i + 5], d[i + 6]), d[i + 7] | d[i + 8] << 8 | d[i + 9] << 16
                if sender in last:
                    missing += ((seq - last[sender]) & 0xFF) - 1
                last[sender] = seq
                frames += 1
                unknown += msgid not in mavlink.mavlink_map
                i += 12 + d[i + 1] + (13 if d[i + 2] & 1 else 0)
    finally:
        s.close()
    return frames, missing, unknown


def _checks(params, cfg, link, vehicle) -> dict:
    return {r.name: r for r in run_checks(params, cfg, link, vehicle)}


def test_doctor_on_real_px4_nominal_passes_and_a_misconfigured_one_is_flagged(px4_sitl, tmp_path):
    cfg = load_app_config(SIH_CONFIG)
    px4 = px4_sitl()
    params, link, vehicle = asyncio.run(probe(cfg, px4.connect, timeout_s=10.0))
    # every parameter the doctor reads is one this PX4 has (SITL has no TELEM2: no SER_TEL2_BAUD), at PX4's values
    assert {n for n, v in params.items() if v is None} == {"SER_TEL2_BAUD"}
    assert {n: params[n] for n in PX4_SITL_VALUES} == pytest.approx(PX4_SITL_VALUES)
    got = _checks(params, cfg, link, vehicle)
    assert not [r for r in got.values() if r.level == FAIL], got
    assert {n for n, r in got.items() if r.level == WARN} - LINK == {"offboard-loss-timeout", "offboard-loss-action"}
    assert got["hover-throttle"].level == PASS and "SIH flies SIH_MASS 1 kg" in got["hover-throttle"].detail
    # every frame counted: ~9 % of PX4's are of ids nrd does not decode, and none is lost on 127.0.0.1
    assert got["message-loss"].level == PASS and link.lost <= 0.01 * link.received, got["message-loss"]
    assert link.undecoded > 0.03 * link.received
    frames, missing, unknown = _raw_capture(14540 + px4.instance, 2.0)  # the same link, counted independently
    assert frames > 300 and missing <= 0.01 * frames and unknown > 0.03 * frames
    assert abs(unknown / frames - link.undecoded / link.received) < 0.05
    px4.stop()

    bad = px4_sitl(COM_OBL_RC_ACT=5, MC_ROLLRATE_MAX=30, SIH_MASS=1.15)
    params, link, vehicle = asyncio.run(probe(cfg, bad.connect, timeout_s=10.0))
    assert (params["COM_OBL_RC_ACT"], params["MC_ROLLRATE_MAX"], params["SIH_MASS"]) == pytest.approx((5, 30, 1.15))
    got = _checks(params, cfg, link, vehicle)
    assert {n for n, r in got.items() if r.level == FAIL} == {"offboard-loss-action", "rate-limits"}, got
    assert got["offboard-loss-action"].fix == "set COM_OBL_RC_ACT 4 (Land)"
    assert got["hover-throttle"].level == WARN and "+15.0 %" in got["hover-throttle"].detail  # the config's 1.0 kg
    heavy = dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, mass_kg=1.15))
    assert _checks(params, heavy, link, vehicle)["hover-throttle"].level == PASS  # the right mass passes


def test_identify_on_perturbed_px4_writes_a_config_with_its_numbers(px4_sitl, tmp_path):
    px4 = px4_sitl(SIH_MASS=1.15, MC_ROLLRATE_K=0.6, MC_PITCHRATE_K=0.6)
    # a short flight: no legs (the drag falls back to the base, said so), shorter phases
    base = sih_config(tmp_path, identify={"hover_s": 1.5, "recover_s": 0.8, "leg_length_m": 0.0},
                      mission={"takeoff_duration_s": 2.0, "settle_s": 1.0, "return_duration_s": 2.0,
                               "transient_s": 1.0})
    out = tmp_path / "sih_identified.yaml"
    r = nrd("identify", "--config", base, "--connect", px4.connect, "--out", str(out), "--thrust-known", "--json",
            "--log-root", str(tmp_path / "runs"))
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:] + px4.console()[-1500:]
    rep = json.loads(r.stdout)
    assert rep["ok"] and rep["out"] == str(out) and rep["problems"] == []
    assert set(rep["fallbacks"]) == {"drag_x", "drag_y"}  # not excited: the only numbers not identified
    ident = load_app_config(out)
    shipped = load_app_config(SIH_CONFIG)
    assert ident.vehicle.mass_kg == pytest.approx(1.15, rel=0.03)  # SIH_MASS, the 4 x 5 N curve given
    for i in (1, 2):  # roll/pitch: ~54 ms at MC_ROLLRATE_K 1, x 1 / 0.6 = ~90 ms
        assert 0.070 <= ident.nr_plus.actuator_tau_s[i] <= 0.110
    assert 0.2 <= ident.nr_plus.actuator_tau_s[3] <= 0.5  # yaw: fitted inside the grid now (~0.3 s)
    assert ident.nr_plus.drag_n_per_mps == shipped.nr_plus.drag_n_per_mps
    print(f"identified on PX4 (SIH_MASS 1.15, rate K 0.6): mass {ident.vehicle.mass_kg} kg, lag "
          f"{dict(zip('Tpqr', ident.nr_plus.actuator_tau_s))}, dead {dict(zip('Tpqr', ident.nr_plus.actuator_dead_s))}")
    # the chain a user runs next: nr-plus flown with what identify wrote, on the same PX4 (landed, disarmed again)
    s = fly_summary(px4, tmp_path, "--traj", "lemniscate", "--controller", "nr-plus", "--duration", "6",
                    config=str(out))
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s.get("abort_reason")
    assert s["rmse_m"] is not None and s["rmse_m"] < 0.3
