"""nrd doctor's checks (nrd.doctor.checks), pure: every check's pass, warn and fail from hand-built parameters.

The independent facts: PX4 main's defaults (written out here, not read from sitl_mock; as PX4 SITL (main, 2026-08)
answered PARAM_REQUEST_LIST: COM_OF_LOSS_T 1.0 s, COM_OBL_RC_ACT 0 Position, MC_ROLL/PITCH/YAWRATE_MAX 220/220/200
deg/s, MPC_THR_HOVER 0.5, HTE_THR_RANGE 0.2 (no MPC_USE_HTE any more), MPC_TILTMAX_AIR 45 deg, EKF2_EV_CTRL 0,
EKF2_HGT_REF 1, EKF2_EV_DELAY 0 ms, RC_MAP_OFFB_SW 0; SER_TEL2_BAUD 921600 on a Pixhawk, absent in SITL; SIH's
SIH_MASS 1.0 kg, SIH_T_MAX 5 N, SIH_VEHICLE_TYPE 0, SYS_AUTOSTART 10040, SYS_HITL 0), the paper's thrust fit (hover of
1.69 kg at throttle 0.4709), SIH's rotor model (4 x SIH_T_MAX u) and MAVLink's uint8 sequence numbers.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import pytest

from nrd.app.config import load_app_config
from nrd.doctor import checks as C
from nrd.doctor.checks import FAIL, PASS, WARN, LinkReport, VehicleSnapshot

PX4_MAIN_DEFAULTS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0, "MC_ROLLRATE_MAX": 220.0, "MC_PITCHRATE_MAX": 220.0,
                     "MC_YAWRATE_MAX": 200.0, "MPC_THR_HOVER": 0.5, "HTE_THR_RANGE": 0.2, "MPC_TILTMAX_AIR": 45.0,
                     "EKF2_EV_CTRL": 0, "EKF2_HGT_REF": 1, "EKF2_EV_DELAY": 0.0, "SER_TEL2_BAUD": 921600,
                     "RC_MAP_OFFB_SW": 0}
#: PX4 SITL's SIH quadx (airframe 10040) adds these (and has no SER_TEL2_BAUD)
SIH_DEFAULTS = {"SYS_AUTOSTART": 10040, "SYS_HITL": 0, "SIH_VEHICLE_TYPE": 0, "SIH_MASS": 1.0, "SIH_T_MAX": 5.0}
#: the paper's fit th = 0.00705385 F + 0.0807474 sqrt(F) + 0.0252576 at F = 1.69 kg * 9.80665 m/s^2
PAPER_HOVER = 0.00705385 * 16.5732 + 0.0807474 * 16.5732 ** 0.5 + 0.0252576


@pytest.fixture(scope="module")
def cfg():
    return load_app_config(None)  # configs/sim.yaml


@pytest.fixture(scope="module")
def mocap_cfg(cfg):
    return dataclasses.replace(cfg, pose=dataclasses.replace(cfg.pose, source="natnet"))


GOOD_VEHICLE = VehicleSnapshot(autopilot=12, type=2, target=(1, 1), mode="AUTO.LOITER", armed=False, battery_pct=95,
                               rc_present=False)


def _good_link(cfg, **kw):
    req = dict(cfg.link.stream_rates_hz)
    counts = {n: int(3 * hz) for n, hz in req.items() if hz > 0 and n != "RC_CHANNELS"}
    base = dict(connect="udpin:127.0.0.1:14540", requested_hz=req, counts=counts, window_s=3.0,
                rtts_s=(0.001, 0.0012, 0.0015, 0.002), received=1000, lost=0)
    base.update(kw)
    return LinkReport(**base)


def test_sitl_mock_serves_px4_mains_defaults():
    from sitl_mock.px4.params import Px4Params

    values = Px4Params().to_param_values()
    assert {n: values[n] for n in PX4_MAIN_DEFAULTS} == PX4_MAIN_DEFAULTS
    assert set(C.PARAMS) == set(PX4_MAIN_DEFAULTS) | set(SIH_DEFAULTS)
    assert "MPC_USE_HTE" not in values  # PX4 main has none ("Unknown param name: MPC_USE_HTE")


# --- offboard loss -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("t,level", [(0.5, PASS), (0.3, PASS), (1.0, WARN), (0.7, WARN), (1.5, FAIL), (5.0, FAIL),
                                     (0.25, FAIL), (0.0, FAIL)])
def test_offboard_loss_timeout(t, level):
    r = C.offboard_loss_timeout(t, 0.25, 0.8)
    assert r.level == level and "COM_OF_LOSS_T" in r.detail
    if level != PASS:
        assert r.fix == "set COM_OF_LOSS_T 0.5"


def test_offboard_loss_timeout_states_the_held_rotation():
    # PX4's default 1.0 s at nrd's 0.8 rad/s barrier: 0.8 rad = 45.8 deg of rotation before PX4 acts
    assert "46 deg" in C.offboard_loss_timeout(1.0, 0.25, 0.8).detail


@pytest.mark.parametrize("act,level", [(4, PASS), (3, WARN), (0, WARN), (1, WARN), (5, FAIL), (2, FAIL), (6, FAIL),
                                       (7, FAIL), (9, FAIL)])
def test_offboard_loss_action(act, level):
    r = C.offboard_loss_action(act)
    assert r.level == level and f"COM_OBL_RC_ACT is {act}" in r.detail
    if level != PASS:
        assert r.fix == "set COM_OBL_RC_ACT 4 (Land)"


def test_absent_parameters_warn_never_fail(cfg):
    out = C.param_checks({}, cfg, GOOD_VEHICLE)
    assert not C.failures(out)
    absent = [r for r in out if "not present on this PX4" in r.detail]
    assert {r.name for r in absent} == {"offboard-loss-timeout", "offboard-loss-action", "rate-limits",
                                        "hover-throttle", "tilt-limit"}
    assert all(r.level == WARN for r in absent)


# --- limits ------------------------------------------------------------------------------------------------


def test_rate_limits_pass_at_px4_defaults_and_fail_below_the_barrier():
    barrier = (0.8, 0.8, 0.8)  # configs/sim.yaml controller.rate_limit_radps
    assert C.rate_limits((220.0, 220.0, 200.0), barrier).level == PASS
    r = C.rate_limits((20.0, 220.0, 200.0), barrier)
    assert r.level == FAIL and "MC_ROLLRATE_MAX 20 deg/s" in r.detail and "MC_PITCHRATE_MAX" not in r.detail
    assert "set MC_ROLLRATE_MAX >= 46" in r.fix and "controller.rate_limit_radps[0] <= 0.349" in r.fix
    assert C.rate_limits((220.0, 220.0, None), barrier).level == WARN
    assert C.rate_limits((None, None, None), barrier).level == WARN


def test_rate_limit_barrier_includes_nr_plus(cfg):
    limits = C._barrier(cfg)
    assert limits == tuple(max(a, b) for a, b in zip(cfg.controller.rate_limit_radps,
                                                     cfg.nr_plus.apply(cfg.controller).rate_limit_radps))


@pytest.mark.parametrize("hover,level", [(0.5, PASS), (0.44, PASS), (0.62, PASS), (0.64, WARN), (0.3, WARN),
                                         (0.7, FAIL), (0.25, FAIL)])
def test_hover_throttle_against_pxs_estimator_bounds(cfg, hover, level):
    """Not SIH: MPC_THR_HOVER is where PX4's estimator starts, HTE_THR_RANGE 0.2 how far it may go: the model's 0.4709
    outside [h - 0.2, h + 0.2] (clamped to 0..0.8 / 0.2..0.9) fails, more than 0.15 from h warns."""
    model = cfg.vehicle.build_thrust_model().hover_throttle(cfg.vehicle.mass_kg)
    assert model == pytest.approx(PAPER_HOVER, abs=1e-3)  # README: hover at u = 0.4709
    r = C.hover_throttle(hover, model, cfg.vehicle.mass_kg, 0.2)
    assert r.level == level, r
    if level != PASS:
        assert r.fix.startswith("set MPC_THR_HOVER 0.47")
    else:
        assert "does not check vehicle.mass_kg" in r.detail  # it says what it compares


def test_hte_bounds_are_px4s_clamps():
    assert C.hte_bounds(0.5, 0.2) == pytest.approx((0.3, 0.7))
    assert C.hte_bounds(0.75, 0.2) == pytest.approx((0.55, 0.9))  # the top clamped to 0.9
    assert C.hte_bounds(0.1, 0.2) == pytest.approx((0.0, 0.3))  # the bottom clamped to 0
    assert C.hte_bounds(0.1, 0.05) == pytest.approx((0.05, 0.2))  # the top at least 0.2


def test_hover_throttle_without_the_estimator_compares_mpc_thr_hover_itself():
    assert C.hover_throttle(0.5, 0.47, 1.69).level == PASS
    assert C.hover_throttle(0.55, 0.47, 1.69).level == WARN
    assert C.hover_throttle(0.7, 0.47, 1.69).level == FAIL


def _sih(**kw):
    return {**PX4_MAIN_DEFAULTS, **SIH_DEFAULTS, **kw}


def test_sih_hover_from_the_simulators_rotor_model():
    u, m, how = C.sih_hover(_sih())
    assert u == pytest.approx(1.0 * 9.80665 / (4 * 5.0)) and m == 1.0 and "SIH_MASS 1 kg" in how  # 0.4903
    assert C.sih_hover(_sih(SIH_MASS=1.15))[0] == pytest.approx(1.15 * 9.80665 / 20.0)  # 0.5639
    assert C.sih_hover(_sih(SIH_VEHICLE_TYPE=4))[0] == pytest.approx((9.80665 / 30.0) ** 0.5)  # hex: 6 T u^2 = m g
    assert C.sih_hover(_sih(SIH_VEHICLE_TYPE=1)) is None  # fixed wing: no hover
    assert C.sih_hover(_sih(SYS_AUTOSTART=4001)) is None  # SIH compiled in, but gz flies the vehicle
    assert C.sih_hover(_sih(SYS_AUTOSTART=1100, SYS_HITL=2)) is not None  # SIH on a flight controller
    assert C.sih_hover(PX4_MAIN_DEFAULTS) is None  # no SIH parameters


@pytest.mark.parametrize("config_mass,sih_mass,level", [(1.0, 1.0, PASS), (1.0, 1.15, WARN), (1.15, 1.15, PASS),
                                                        (1.0, 1.3, FAIL), (1.2, 1.15, PASS)])
def test_hover_throttle_on_sih_compares_the_simulators_mass(config_mass, sih_mass, level):
    """On SIH the truth is the simulator's: 4 x 5 N linear, as configs/sih.yaml's thrust model; SIH_MASS 1.15 with a
    config saying 1.0 kg is 15 % of thrust off (warn), the right 1.15 kg passes; MPC_THR_HOVER (0.5) plays no part."""
    cfg = load_app_config("sih")
    cfg = dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, mass_kg=config_mass))
    r = {x.name: x for x in C.param_checks(_sih(SIH_MASS=sih_mass), cfg, GOOD_VEHICLE)}["hover-throttle"]
    assert r.level == level, r
    e = sih_mass / config_mass - 1.0  # the thrust curve is right: the error is the mass ratio's
    assert f"{100 * e:+.1f} %" in r.detail and f"SIH_MASS {sih_mass:g} kg" in r.detail
    if level != PASS:
        assert r.fix.startswith(f"set vehicle.mass_kg and controller.mass_kg {sih_mass:g} (SIH_MASS)")


def test_tilt_limit():
    assert C.tilt_limit(45.0, 45.0).level == PASS
    assert C.tilt_limit(60.0, 45.0).level == PASS
    r = C.tilt_limit(35.0, 45.0)
    assert r.level == FAIL and r.fix == "set vehicle.max_tilt_deg 35 in the config, or MPC_TILTMAX_AIR 45"


# --- EKF2 vision ---------------------------------------------------------------------------------------------


def test_ekf2_not_used_without_mocap(cfg):
    out = C.ekf2_vision(PX4_MAIN_DEFAULTS, mocap=False, relay=True, timesync_answered=False)
    assert [(r.name, r.level) for r in out] == [("ekf2-vision", PASS)] and "not used" in out[0].detail


def test_ekf2_at_px4_defaults_with_mocap_fails_ev_ctrl_and_warns_height():
    out = {r.name: r for r in C.ekf2_vision(PX4_MAIN_DEFAULTS, mocap=True, relay=True, timesync_answered=True)}
    assert out["ekf2-ev-ctrl"].level == FAIL and "EKF2_EV_CTRL is 0" in out["ekf2-ev-ctrl"].detail
    assert out["ekf2-ev-ctrl"].fix == "set EKF2_EV_CTRL 15 (at least 3)"
    assert out["ekf2-hgt-ref"].level == WARN and out["ekf2-hgt-ref"].fix == "set EKF2_HGT_REF 3"
    assert out["ekf2-ev-delay"].level == PASS  # nrd answers PX4's TIMESYNC: the stamps carry the capture time


def test_ekf2_set_up_for_vision_passes():
    lab = {**PX4_MAIN_DEFAULTS, "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3}
    assert all(r.level == PASS for r in C.ekf2_vision(lab, mocap=True, relay=True, timesync_answered=True))
    horizontal_only = {**lab, "EKF2_EV_CTRL": 1}  # bit 1 (vertical position) missing
    assert C.ekf2_vision(horizontal_only, mocap=True, relay=True, timesync_answered=True)[0].level == FAIL


def test_ekf2_delay_without_timesync_warns_at_zero_and_names_the_latency():
    lab = {**PX4_MAIN_DEFAULTS, "EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3}
    d = C.ekf2_vision(lab, mocap=True, relay=True, timesync_answered=False, one_way_ms=20.0)[2]
    assert d.level == WARN and d.fix == "set EKF2_EV_DELAY 20"
    ok = C.ekf2_vision({**lab, "EKF2_EV_DELAY": 21.0}, mocap=True, relay=True, timesync_answered=False,
                       one_way_ms=20.0)[2]
    assert ok.level == PASS


def test_ekf2_not_used_when_the_relay_is_off():
    out = C.ekf2_vision(PX4_MAIN_DEFAULTS, mocap=True, relay=False, timesync_answered=False)
    assert out[0].level == PASS and "pose.relay false" in out[0].detail


# --- serial, RC, battery ---------------------------------------------------------------------------------------


def test_serial_baud():
    assert C.serial_baud(None, 921600, 100.0).level == PASS
    assert C.serial_baud(921600, 921600, 100.0).level == PASS
    r = C.serial_baud(460800, 921600, 30.0)  # frames decode at 460800: nrd is not on TELEM2
    assert r.level == WARN and "another port than TELEM2" in r.detail
    assert C.serial_baud(115200, 115200, 100.0).level == WARN
    assert C.serial_baud(115200, 115200, 30.0).level == PASS
    assert C.serial_baud(921600, None, 100.0).level == PASS  # PX4 SITL's --serial: MAVLink on the device itself


def test_rc_offboard_switch():
    assert C.rc_offboard_switch(0, False, 5, False).level == PASS  # no RC, not required
    assert C.rc_offboard_switch(0, False, 5, True).level == FAIL
    assert C.rc_offboard_switch(5, True, 5, False).level == PASS
    unmapped = C.rc_offboard_switch(0, True, 5, False)  # PX4's default 0 with RC present
    assert unmapped.level == WARN and unmapped.fix == "set RC_MAP_OFFB_SW 5"
    other = C.rc_offboard_switch(7, True, 5, False)
    assert other.level == FAIL and other.fix == "set RC_MAP_OFFB_SW 5, or guard.rc_offboard_channel 7"
    assert C.rc_offboard_switch(None, True, 5, False).level == WARN


@pytest.mark.parametrize("pct,level", [(None, WARN), (25, FAIL), (29.9, FAIL), (30, WARN), (49, WARN), (50, PASS),
                                       (100, PASS)])
def test_battery(pct, level):
    assert C.battery(pct, 20.0).level == level


# --- link --------------------------------------------------------------------------------------------------------


def test_pose_stream():
    assert C.pose_stream("ODOMETRY", 100.0, 300, 3.0, 20.0).level == PASS
    assert C.pose_stream("ODOMETRY", 100.0, 210, 3.0, 20.0).level == WARN  # 70 Hz < 80 %
    r = C.pose_stream("ODOMETRY", 100.0, 57, 3.0, 20.0)  # 19 Hz < guard.min_pose_rate_hz
    assert r.level == FAIL and "guard.min_pose_rate_hz 20 Hz" in r.detail


def test_stream_rates_allow_one_message_at_the_window_edges():
    req = {"BATTERY_STATUS": 1.0, "SYS_STATUS": 5.0, "ATTITUDE": 0.0}
    assert C.stream_rates(req, {"BATTERY_STATUS": 2, "SYS_STATUS": 14}, 3.0, {}).level == PASS
    short = C.stream_rates(req, {"BATTERY_STATUS": 3, "SYS_STATUS": 5}, 3.0, {})
    assert short.level == WARN and "SYS_STATUS 1.7/5 Hz" in short.detail
    refused = C.stream_rates(req, {"BATTERY_STATUS": 3, "SYS_STATUS": 15}, 3.0, {"SYS_STATUS": "DENIED"})
    assert refused.level == WARN and "SYS_STATUS refused (DENIED)" in refused.detail


def test_percentile():
    assert C.percentile([3, 1, 2], 50) == 2
    assert C.percentile([0, 10], 95) == pytest.approx(9.5)
    with pytest.raises(ValueError):
        C.percentile([], 50)


def test_timesync():
    assert C.timesync(()).level == WARN
    assert C.timesync([0.001, 0.002, 0.0015]).level == PASS
    assert C.timesync([0.030] * 5).level == WARN  # median above 20 ms
    assert C.timesync([0.001 + 0.001 * i for i in range(20)]).level == WARN  # jitter above 10 ms
    assert C.timesync([0.150] * 5).level == FAIL
    assert C.timesync([0.001] * 10 + [0.25] * 10).level == FAIL  # jitter above 100 ms


@pytest.mark.parametrize("seqs,expect", [([0, 1, 2, 3], (4, 0)), ([254, 255, 0, 1], (4, 0)), ([0, 1, 5], (3, 3)),
                                         ([0, 1, 1, 2], (4, 0)), ([0, 2, 1, 3], (4, 0)), ([250, 4], (2, 9)),
                                         ([], (0, 0))])
def test_count_seq_gaps(seqs, expect):
    assert C.count_seq_gaps(seqs) == expect


def test_message_loss():
    assert C.message_loss(0, 0).level == WARN
    assert C.message_loss(1000, 0).level == PASS
    assert C.message_loss(99, 1).level == PASS  # exactly 1 %
    assert C.message_loss(98, 2).level == WARN
    assert C.message_loss(80, 20).level == FAIL


def test_autopilot():
    assert C.autopilot(GOOD_VEHICLE).level == PASS
    assert C.autopilot(dataclasses.replace(GOOD_VEHICLE, autopilot=3)).level == WARN  # ArduPilot
    assert C.autopilot(dataclasses.replace(GOOD_VEHICLE, armed=True)).level == WARN


# --- all together ------------------------------------------------------------------------------------------------


def test_px4_defaults_with_the_shipped_config_warn_only_on_the_offboard_loss(cfg):
    out = C.run_checks(PX4_MAIN_DEFAULTS, cfg, _good_link(cfg), GOOD_VEHICLE)
    assert [r.name for r in out] == ["autopilot", "offboard-loss-timeout", "offboard-loss-action", "rate-limits",
                                     "hover-throttle", "tilt-limit", "ekf2-vision", "serial-baud",
                                     "rc-offboard-switch", "battery", "pose-stream", "stream-rates", "timesync",
                                     "message-loss"]
    assert {r.name for r in out if r.level != PASS} == {"offboard-loss-timeout", "offboard-loss-action"}
    assert C.worst_level(out) == WARN
    assert all(r.fix for r in out if r.level != PASS)


def test_recommended_px4_settings_pass_everything(cfg):
    good = {**PX4_MAIN_DEFAULTS, "COM_OF_LOSS_T": 0.5, "COM_OBL_RC_ACT": 4}
    out = C.run_checks(good, cfg, _good_link(cfg), GOOD_VEHICLE)
    assert C.worst_level(out) == PASS, [r for r in out if r.level != PASS]


def test_the_mocap_config_fails_on_px4_defaults(mocap_cfg):
    out = C.run_checks(PX4_MAIN_DEFAULTS, mocap_cfg, _good_link(mocap_cfg), GOOD_VEHICLE)
    assert [r.name for r in C.failures(out)] == ["ekf2-ev-ctrl"]


def test_preflight_refusal_line_names_each_failure_and_its_fix(cfg):
    from nrd.doctor.probe import refusal

    bad = {**PX4_MAIN_DEFAULTS, "COM_OBL_RC_ACT": 5, "MC_ROLLRATE_MAX": 20.0}
    why = refusal(C.param_checks(bad, cfg, GOOD_VEHICLE))
    assert why.startswith("nrd doctor: ") and "offboard-loss-action" in why and "rate-limits" in why
    assert "(fix: set COM_OBL_RC_ACT 4 (Land))" in why
    assert refusal(C.param_checks(PX4_MAIN_DEFAULTS, cfg, GOOD_VEHICLE)) is None


# --- the command's output and exit codes (the probe stubbed: the e2e tests run the real one) --------------------


def _args(**kw):
    from nrd.doctor.cli import add_parser

    p = argparse.ArgumentParser(prog="nrd")
    add_parser(p.add_subparsers())
    argv = ["doctor"] + [x for k, v in kw.items() for x in ((f"--{k}",) if v is True else (f"--{k}", str(v)))]
    return p.parse_args(argv)


def _stub_probe(monkeypatch, params, link_kw=None, error=None):
    import nrd.doctor.probe as probe_mod

    async def fake(cfg, connect, **kw):
        if error is not None:
            raise error
        return params, _good_link(cfg, **(link_kw or {})), GOOD_VEHICLE

    monkeypatch.setattr(probe_mod, "probe", fake)


def test_cli_human_output_and_exit_codes(monkeypatch, capsys):
    _stub_probe(monkeypatch, PX4_MAIN_DEFAULTS)
    args = _args()
    assert args.func(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("PASS autopilot: ")
    assert any(line.startswith("WARN offboard-loss-action: COM_OBL_RC_ACT is 0") for line in out)
    assert "  fix: set COM_OBL_RC_ACT 4 (Land)" in out
    # + pose_sources (#26) + compiled_kernels (#27: nr uses the linear predictor, a pass wherever it runs)
    assert out[-1] == "nrd doctor on udpin:127.0.0.1:14540: OK: 14 pass, 2 warn, 0 fail"
    _stub_probe(monkeypatch, {**PX4_MAIN_DEFAULTS, "MPC_THR_HOVER": 0.75})
    assert args.func(args) == 1
    assert "FAIL hover-throttle: " in capsys.readouterr().out


def test_cli_json_is_one_object(monkeypatch, capsys):
    _stub_probe(monkeypatch, PX4_MAIN_DEFAULTS, {"lost": 500})
    args = _args(json=True)
    assert args.func(args) == 1
    doc = json.loads(capsys.readouterr().out)
    assert doc["ok"] is False and doc["counts"]["fail"] == 1
    assert {c["name"]: c["level"] for c in doc["checks"]}["message-loss"] == FAIL


def test_cli_user_errors_are_one_line_exit_2(monkeypatch, capsys, tmp_path):
    from nrd.doctor.probe import DoctorError

    _stub_probe(monkeypatch, {}, error=DoctorError("no autopilot HEARTBEAT within 1 s on udpin:127.0.0.1:9"))
    args = _args(connect="udpin:127.0.0.1:9")
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err == "nrd: error: no autopilot HEARTBEAT within 1 s on udpin:127.0.0.1:9\n"
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: {mass_kg: -1}\n")
    args = _args(config=bad)
    assert args.func(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("nrd: error: ") and err.count("\n") == 1 and "Traceback" not in err
    args = _args(connect="udpin:127.0.0.1:9", scenario="nominal")
    assert args.func(args) == 2 and "--vehicle and --scenario" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["sim", "sih", "x500v2"])
def test_every_shipped_config_has_no_fail_on_px4_defaults(name):
    from nrd.app.config import CONFIGS_DIR

    cfg = load_app_config(str(CONFIGS_DIR / f"{name}.yaml"))
    out = C.param_checks(PX4_MAIN_DEFAULTS, cfg, GOOD_VEHICLE)
    assert not C.failures(out), C.failures(out)
    assert {r.name for r in out if r.level == WARN} == {"offboard-loss-timeout", "offboard-loss-action"}


# --- which pose sources this install can use (issue #26) ------------------------------------------------------

def test_pose_sources_names_the_usable_and_the_missing_with_their_install():
    avail = {"px4": None, "natnet": None, "qtm": "qtm_rt not installed: pip install 'nrd[qtm]'",
             "vicon": "motioncapture not installed: pip install 'nrd[vicon]'"}
    ok = C.pose_sources(avail, "natnet")
    assert ok.level == PASS and "usable here: px4, natnet" in ok.detail and "vicon (motioncapture" in ok.detail
    bad = C.pose_sources(avail, "vicon")
    assert bad.level == FAIL and "pose.source vicon cannot fly" in bad.detail
    assert "pip install 'nrd[vicon]'" in bad.fix and "px4, natnet" in bad.fix


def test_pose_source_availability_looks_libraries_up_without_importing(monkeypatch):
    import importlib.util

    from nrd import pose

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name == "motioncapture" else real(name, *a))
    avail = pose.pose_source_availability()
    assert set(avail) == set(pose.POSE_SOURCES)  # every registered source is judged
    assert avail["px4"] is None  # needs nothing beyond nrd
    assert avail["vicon"].startswith("motioncapture not installed: pip install 'nrd[vicon]'")
    assert set(pose.POSE_LIBRARIES) == set(pose.POSE_SOURCES)  # a new source names its library


# --- which code the predictor runs (issue #27) ---------------------------------------------------------------

def test_compiled_kernels_passes_on_numba_and_on_the_linear_predictor_and_warns_for_nr_plus_without():
    numba = {"name": "numba", "reason": "numba 0.68.1, cache /c", "load_s": 0.4}
    python = {"name": "python", "reason": "numba is not installed (No module named 'numba')", "load_s": 0.0}
    ok = C.compiled_kernels(numba, "nr-plus", "nonlinear")
    assert ok.level == PASS and "numba 0.68.1" in ok.detail and "0.40 s" in ok.detail
    lin = C.compiled_kernels(python, "nr", "linear")
    assert lin.level == PASS and "linear predictor" in lin.detail
    slow = C.compiled_kernels(python, "nr-plus", "nonlinear")
    assert slow.level == "warn" and "plain-Python path: numba is not installed" in slow.detail
    assert "pip install numba" in slow.fix and "nrd bench controller" in slow.fix
