"""``nrd kill --connect URL``: force-disarm over a MAVLink link, independent of the daemon.

MAV_CMD_COMPONENT_ARM_DISARM (400) with param1 = 0 and param2 = 21196: PX4 disarms
even in flight (PX4_MAVLINK.md).  The target comes from the autopilot's HEARTBEAT;
the command is repeated (confirmation counting up, MAVLink command protocol) until
a COMMAND_ACK arrives or the timeout passes.
"""

from __future__ import annotations

import asyncio
import time

from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import (FORCE_DISARM_MAGIC, MAV_AUTOPILOT_INVALID, MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER,
                                  MavCmd, result_name)
from nrd.link.transport import make_transport

__all__ = ["force_disarm"]

_ARM_DISARM = int(MavCmd.COMPONENT_ARM_DISARM)
_NOT_AUTOPILOTS = (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)  # HEARTBEAT types that are never the target


async def _force_disarm(connect: str, timeout_s: float) -> str:
    codec = MavCodec(1, 191)
    state = {"target": None, "ack": None}

    def on_bytes(data, t):
        for m in codec.feed(data, datagram=transport.datagram):
            kind = m.get_type()
            if (kind == "HEARTBEAT" and m.autopilot != MAV_AUTOPILOT_INVALID and m.type not in _NOT_AUTOPILOTS
                    and state["target"] is None):
                state["target"] = (m.get_srcSystem(), m.get_srcComponent())
            elif kind == "COMMAND_ACK" and m.command == _ARM_DISARM:
                state["ack"] = m.result

    transport = make_transport(connect, on_bytes)
    await transport.open()
    try:
        end = time.monotonic() + timeout_s
        confirmation = 0
        while time.monotonic() < end and state["ack"] is None:
            target = state["target"] or (1, 1)
            transport.send(codec.pack("COMMAND_LONG", target_system=target[0], target_component=target[1],
                                      command=_ARM_DISARM, confirmation=confirmation, param1=0.0,
                                      param2=float(FORCE_DISARM_MAGIC), param3=0.0, param4=0.0, param5=0.0, param6=0.0,
                                      param7=0.0))
            confirmation = min(confirmation + 1, 255)
            await asyncio.sleep(0.2)
    finally:
        transport.close()
    if state["ack"] is None:
        return "NO ACK (is the link right? no autopilot HEARTBEAT seen)" if state["target"] is None else "NO ACK"
    return result_name(state["ack"])


def force_disarm(connect: str, timeout_s: float = 3.0) -> str:
    """Send the force-disarm command; PX4's answer ('ACCEPTED', ...) or 'NO ACK'."""
    return asyncio.run(_force_disarm(connect, timeout_s))
