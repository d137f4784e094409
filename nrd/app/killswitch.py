"""``nrd kill --connect URL``: force-disarm over a MAVLink link, independent of the daemon.

MAV_CMD_COMPONENT_ARM_DISARM (400) with param1 = 0 and param2 = 21196: PX4 disarms even in flight
(PX4_MAVLINK.md).  The target is the first PX4 autopilot HEARTBEAT.  The command is re-sent every
:data:`RESEND_S` (confirmation counting up, MAVLink command protocol) until PX4 has both acknowledged it
(COMMAND_ACK ACCEPTED) and reported disarmed in a HEARTBEAT, or the timeout passes; a refusal
(DENIED, ...) does not stop the re-sending (PX4 may accept it a moment later).  The tool speaks as
component :data:`KILL_COMPONENT` (MAV_COMP_ID_ONBOARD_COMPUTER2) of the companion's system, so its
frames are never mistaken for the daemon's (191).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass
from typing import Optional

from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import (FORCE_DISARM_MAGIC, MAV_AUTOPILOT_PX4, MAV_TYPE_GCS,
                                  MAV_TYPE_ONBOARD_CONTROLLER, MavCmd, result_name)
from nrd.link.px4_modes import BASE_MODE_ARMED
from nrd.link.transport import make_transport

__all__ = ["KILL_COMPONENT", "RESEND_S", "KillResult", "force_disarm"]

_ARM_DISARM = int(MavCmd.COMPONENT_ARM_DISARM)
_NOT_AUTOPILOTS = (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)  # HEARTBEAT types that are never the target
KILL_COMPONENT = 192
RESEND_S = 0.2


@dataclass(frozen=True)
class KillResult:
    """What happened: PX4's last answer, whether a HEARTBEAT confirmed disarmed, and how many sends it took."""

    ack: Optional[int]
    heartbeat_disarmed: bool
    target: Optional[tuple]
    sends: int
    seconds: float

    @property
    def disarmed(self) -> bool:
        return self.heartbeat_disarmed

    @property
    def text(self) -> str:
        if self.target is None:
            return "NO AUTOPILOT (no PX4 HEARTBEAT seen: is the link right?)"
        ack = result_name(self.ack) if self.ack is not None else "no COMMAND_ACK"
        if self.heartbeat_disarmed:
            return f"DISARMED (HEARTBEAT says so; {ack}; {self.sends} sends in {self.seconds:.2f} s)"
        return f"NOT CONFIRMED ({ack}, HEARTBEAT still armed after {self.sends} sends in {self.seconds:.2f} s)"


async def _force_disarm(connect: str, timeout_s: float, system_id: int,
                        signing_key_file: Optional[str] = None) -> KillResult:
    store = None
    if signing_key_file is not None:  # a PX4 that requires signing ignores an unsigned kill
        from nrd.link.signing import TimestampStore, load_key

        store = TimestampStore(signing_key_file)
        codec = MavCodec(system_id, KILL_COMPONENT, signing_key=load_key(signing_key_file),
                         signing_timestamp=store.start())
    else:
        codec = MavCodec(system_id, KILL_COMPONENT)
    state = {"target": None, "ack": None, "disarmed": False, "hb_after_send": False}

    def on_bytes(data, t):
        for m in codec.feed(data, datagram=transport.datagram):
            kind = m.get_type()
            src = (m.get_srcSystem(), m.get_srcComponent())
            if kind == "HEARTBEAT" and m.autopilot == MAV_AUTOPILOT_PX4 and m.type not in _NOT_AUTOPILOTS:
                if state["target"] is None:
                    state["target"] = src
                if src == state["target"] and state["hb_after_send"]:
                    state["disarmed"] = not (int(m.base_mode) & BASE_MODE_ARMED)
            elif kind == "COMMAND_ACK" and m.command == _ARM_DISARM and src == state["target"]:
                state["ack"] = int(m.result)

    transport = make_transport(connect, on_bytes)
    await transport.open()
    t0 = time.monotonic()
    sends = 0
    try:
        end = t0 + timeout_s
        while time.monotonic() < end:
            if state["disarmed"]:  # a HEARTBEAT after the first send says disarmed: done
                break
            target = state["target"]
            if target is not None:
                transport.send(codec.pack("COMMAND_LONG", target_system=target[0], target_component=target[1],
                                          command=_ARM_DISARM, confirmation=min(sends, 255), param1=0.0,
                                          param2=float(FORCE_DISARM_MAGIC), param3=0.0, param4=0.0, param5=0.0,
                                          param6=0.0, param7=0.0))
                sends += 1
                state["hb_after_send"] = True
            await asyncio.sleep(RESEND_S)
    finally:
        transport.close()
        if store is not None:
            store.save(codec.signing_timestamp)
    return KillResult(state["ack"], bool(state["disarmed"]), state["target"], sends, time.monotonic() - t0)


def force_disarm(connect: str, timeout_s: float = 3.0, system_id: int = 1,
                 signing_key_file: Optional[str] = None) -> KillResult:
    """Force-disarm over ``connect`` (module docstring), signed with ``signing_key_file`` if given."""
    return asyncio.run(_force_disarm(connect, timeout_s, system_id, signing_key_file))
