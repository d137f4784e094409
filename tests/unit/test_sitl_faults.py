"""Every shipped scenario's fault, in lockstep through the in-memory link with the scenario's impairments."""

from __future__ import annotations

import math

import pytest

from sitl_mock.lockstep import Lockstep
from sitl_mock.sim import SitlMock
from tests.conformance.companion import ScriptedCompanion


class Linked:
    """The harness's autopilot interface on top of Lockstep: bytes cross the impaired link both ways."""

    def __init__(self, mock: SitlMock):
        self.mock = mock
        self.bench = Lockstep(mock)

    def receive(self, data: bytes, t_s: float) -> None:
        self.bench.companion_send(data, t_s)

    def advance(self, t_s: float):
        self.bench.run_until(t_s)
        return self.bench.companion_receive(t_s)


def _hover_fields(t, latest, hover=0.4903, z_sp=-2.0):
    lp, att = latest.get("LOCAL_POSITION_NED"), latest.get("ATTITUDE")
    z, vz = (lp.z, lp.vz) if lp else (0.0, 0.0)
    roll, pitch = (att.roll, att.pitch) if att else (0.0, 0.0)
    target = max(z_sp, -max(0.0, t - 6.0))
    thrust = (hover + 0.2 * (z - target) + 0.16 * vz) / max(math.cos(roll) * math.cos(pitch), 0.5)
    return dict(body_roll_rate=-2.0 * roll, body_pitch_rate=-2.0 * pitch, thrust=min(max(thrust, 0.1), 0.85))


def _fly(scenario: str, until_s: float = 24.0, vehicle: str = "sih_quadx", arm: bool = True):
    mock = SitlMock(vehicle, scenario, seed=1)
    c = ScriptedCompanion(Linked(mock), step_s=0.002)
    c.stream_attitude_target(_hover_fields, start_s=4.5)
    c.command_at(5.5, 176, 1, 6, 0)
    if arm:
        c.command_at(6.0, 400, 1)
    c.run_until(until_s)
    return mock, c


def _in(c, name, t0, t1):
    return [r for r in c.messages(name) if t0 <= r.t_s < t1]


def test_nominal_flight_reaches_hover():
    mock, c = _fly("nominal", 14.0)
    assert c.mode == "OFFBOARD" and c.armed
    assert abs(c.latest["LOCAL_POSITION_NED"].z + 2.0) < 0.05


def test_pose_dropout_stops_pose_streams_only():
    mock, c = _fly("pose_dropout", 24.5)
    assert not _in(c, "ODOMETRY", 20.05, 22.95) and not _in(c, "LOCAL_POSITION_NED", 20.05, 22.95)
    assert _in(c, "ATTITUDE", 20.05, 22.95) and _in(c, "HEARTBEAT", 20.05, 22.95)
    assert _in(c, "ODOMETRY", 23.05, 24.5)


def test_heartbeat_stop_silences_heartbeat_only():
    mock, c = _fly("heartbeat_loss", 26.0)
    assert not _in(c, "HEARTBEAT", 20.01, 24.99) and _in(c, "ATTITUDE", 20.01, 24.99)
    assert _in(c, "HEARTBEAT", 25.0, 26.0)


def test_rc_offboard_switch_off_hands_control_to_px4():
    mock, c = _fly("rc_offboard_off", 22.0)
    ch5 = [(r.t_s, r.msg.chan5_raw) for r in c.messages("RC_CHANNELS")]
    assert ch5 and all(v == 2000 for t, v in ch5 if t < 19.99) and all(v == 1000 for t, v in ch5 if t > 20.01)
    assert mock.mode == (3, 0)  # POSCTL: PX4 in control
    assert c.armed


def test_battery_low_reported():
    mock, c = _fly("battery_low", 21.0)
    assert c.latest["SYS_STATUS"].battery_remaining == 12
    early = _in(c, "SYS_STATUS", 10.0, 19.0)[-1].msg
    assert early.battery_remaining >= 95 and early.voltage_battery < 4 * 4200  # sags with load


def test_motor_degraded_changes_the_plant():
    mock, c = _fly("motor_degraded", 17.0)
    assert mock.model.rotor_thrust_scale[0] == pytest.approx(0.75) and mock.nominal_model.rotor_thrust_scale[0] == 1.0
    rolls = [abs(r.msg.roll) for r in _in(c, "ATTITUDE", 15.0, 17.0)]
    assert max(rolls) > 0.01  # the weak front-right rotor upsets the attitude the companion must hold


def test_arm_rejected():
    mock, c = _fly("arm_rejected", 8.0)
    acks = [r.msg for r in c.messages("COMMAND_ACK") if r.msg.command == 400]
    assert acks and acks[0].result == 1 and not mock.armed


def test_mode_rejected():
    mock, c = _fly("mode_rejected", 8.0, arm=False)
    acks = [r.msg for r in c.messages("COMMAND_ACK") if r.msg.command == 176]
    assert acks and acks[0].result == 1 and c.mode == "AUTO.LOITER"


def test_uplink_outage_triggers_px4_failsafe_and_recovery():
    mock, c = _fly("link_outage", 24.0)
    modes = c.mode_changes()
    assert any(m == "AUTO.RTL" and 21.0 < t < 22.6 for t, m in modes), modes
    assert c.mode == "OFFBOARD"  # back by itself when the stream returns (rec. §7b)


def test_lossy_link_is_counted_and_flight_continues():
    mock, c = _fly("link_lossy", 14.0)
    assert c.mode == "OFFBOARD" and c.armed
    assert mock.codec.counters.dropped > 0 or mock.codec.counters.bad_crc > 0
    assert abs(c.latest["LOCAL_POSITION_NED"].z + 2.0) < 0.1


def test_latency_shows_in_command_round_trip():
    mock, c = _fly("link_latency", 8.0)
    ack = next(r for r in c.messages("COMMAND_ACK") if r.msg.command == 176)
    assert ack.t_s - 5.5 >= 2 * 0.02 - 4 * 0.005  # 20 ms each way, 5 ms jitter


@pytest.mark.parametrize("scenario,ratio", [("mass_mismatch", 1.10), ("thrust_mismatch", 1 / 0.92)])
def test_model_mismatch_changes_hover_thrust(scenario, ratio):
    mock, c = _fly(scenario, 14.0)
    sent = [m for t, m in c.sent if m.get_type() == "SET_ATTITUDE_TARGET" and t > 11.0]
    mean = sum(m.thrust for m in sent) / len(sent)
    assert mean == pytest.approx(0.4903 * ratio, rel=0.02)  # linear SIH rotors: hover throttle scales with m/k


def test_wind_pushes_the_vehicle():
    mock, c = _fly("wind_gusts", 14.0)
    assert c.latest["LOCAL_POSITION_NED"].x < -0.2  # 2 m/s from the north, no position loop in the companion
