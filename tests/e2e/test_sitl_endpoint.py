"""sitl_mock in real time over real transports on this machine only: UDP on 127.0.0.1 and a PTY.

A standard MAVLink client (pymavlink's generic ``mavutil`` connection) must see a
PX4 quadrotor with the right mode, armed state and position, and be able to fly it.
"""

from __future__ import annotations

import asyncio
import socket
import threading
import time

import pytest
from pymavlink import mavutil

from nrd.link import MavCodec
from nrd.link.transport import SerialTransport
from nrd.link.px4_modes import decode_custom_mode, mode_name
from sitl_mock.endpoint import EndpointConfig, MockEndpoint
from sitl_mock.scenarios import load_scenarios
from sitl_mock.sim import SitlMock

from .quick import quick_boot_scenario

pytestmark = pytest.mark.slow


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def quick_boot(tmp_path):
    return load_scenarios(str(quick_boot_scenario(tmp_path)))


class _Background:
    """Run a MockEndpoint on its own event loop in a thread."""

    def __init__(self, endpoint: MockEndpoint, duration_s: float):
        self.endpoint = endpoint
        self.ready = threading.Event()
        self.error = None
        self.thread = threading.Thread(target=self._main, args=(duration_s,), daemon=True)

    def _main(self, duration_s):
        async def go():
            await self.endpoint.start()
            self.ready.set()
            try:
                await self.endpoint.run(duration_s)
            finally:
                self.endpoint.close()

        try:
            asyncio.run(go())
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            self.error = exc
            self.ready.set()

    def __enter__(self):
        self.thread.start()
        assert self.ready.wait(5.0) and self.error is None, self.error
        return self

    def __exit__(self, *exc):
        self.endpoint.stop()
        self.thread.join(5.0)


def test_pymavlink_generic_client_flies_the_mock_over_udp(quick_boot):
    port = _free_udp_port()
    endpoint = MockEndpoint(SitlMock("sih_quadx", quick_boot),
                            EndpointConfig(transport="udp", local_port=0, remote_host="127.0.0.1", remote_port=port))
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    try:
        with _Background(endpoint, duration_s=30.0):
            hb = conn.wait_heartbeat(timeout=5)
            assert hb is not None and hb.type == 2 and hb.autopilot == 12
            assert mode_name(*decode_custom_mode(hb.custom_mode)) == "AUTO.LOITER" and not hb.base_mode & 128
            pos = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=2)
            assert pos is not None and abs(pos.z) < 0.01
            assert conn.target_system == 1  # learned from the HEARTBEAT, as any GCS does

            def setpoint(thrust):
                conn.mav.set_attitude_target_send(0, 1, 1, 128, [1, 0, 0, 0], 0.0, 0.0, 0.0, thrust)

            t_end = time.monotonic() + 1.1
            while time.monotonic() < t_end:
                setpoint(0.6)
                time.sleep(0.01)
            # the MAVLink command protocol, as a GCS follows it: re-sent (confirmation + 1) while unanswered; on a
            # busy 2-core machine (the real-PX4 group beside this one) a first answer has taken longer than 2 s
            ack = None
            for confirmation in range(3):
                conn.mav.command_long_send(1, 1, 176, confirmation, 1, 6, 0, 0, 0, 0, 0)
                ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
                if ack is not None:
                    break
                setpoint(0.6)
            assert ack is not None and ack.command == 176 and ack.result == 0
            conn.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 3.0
            armed_hb = None
            while time.monotonic() < deadline and armed_hb is None:
                setpoint(0.6)
                m = conn.recv_match(type=["HEARTBEAT", "COMMAND_ACK"], blocking=True, timeout=0.01)
                if m is not None and m.get_type() == "HEARTBEAT" and m.base_mode & 128:
                    armed_hb = m
            assert armed_hb is not None and mode_name(*decode_custom_mode(armed_hb.custom_mode)) == "OFFBOARD"
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                setpoint(0.6)  # 0.6 > hover 0.49: climbs
                time.sleep(0.01)
            pos = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=1)
            assert pos is not None and pos.z < -0.3 and pos.vz < 0.0
    finally:
        conn.close()
    assert endpoint.late_ticks <= 2


def test_pty_serial_link_answers_commands(quick_boot):
    endpoint = MockEndpoint(SitlMock("sih_quadx", quick_boot), EndpointConfig(transport="pty"))
    got = []
    codec = MavCodec(255, 190)

    async def client(path):
        serial = SerialTransport(path, 921600, lambda data, t: got.extend(codec.feed(data)))
        await serial.open()
        try:
            end = asyncio.get_running_loop().time() + 3.0
            while not any(m.get_type() == "HEARTBEAT" for m in got):
                assert asyncio.get_running_loop().time() < end, "no HEARTBEAT over the PTY"
                await asyncio.sleep(0.01)
            serial.send(codec.pack("COMMAND_LONG", target_system=1, target_component=1, command=512, confirmation=0,
                                   param1=148, param2=0, param3=0, param4=0, param5=0, param6=0, param7=0))
            while not any(m.get_type() == "AUTOPILOT_VERSION" for m in got):
                assert asyncio.get_running_loop().time() < end, "no AUTOPILOT_VERSION over the PTY"
                await asyncio.sleep(0.01)
        finally:
            serial.close()

    with _Background(endpoint, duration_s=10.0):
        asyncio.run(client(endpoint.address))
    acks = [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert acks and acks[0].command == 512 and acks[0].result == 0
    assert codec.counters.bad_crc == 0
