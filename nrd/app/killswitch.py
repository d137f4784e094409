"""``nrd kill --connect URL``: force-disarm over a MAVLink link, independent of the daemon.

MAV_CMD_COMPONENT_ARM_DISARM (400) with param1 = 0 and param2 = 21196: PX4 disarms even in flight
(PX4_MAVLINK.md).  The target is the system/component of the first PX4 autopilot HEARTBEAT; on udpin every
address that heartbeats as the target is a *claimant* (issue #25 row 7: :class:`KillWitnesses`).  An unsigned link
cannot tell the vehicle from a forger with its ids, and a kill that pins the first claimant sends the force-disarm
to whoever heartbeats first (``nrd bench attacks``: a forger at 10 Hz took it, the vehicle stayed armed), so the
force-disarm goes to every claimant (a forger gains nothing from it) and each claimant's answers are its own
evidence.  The command is re-sent every :data:`RESEND_S` (confirmation counting up, MAVLink command protocol)
until every claimant has both acknowledged it (COMMAND_ACK ACCEPTED) and reported disarmed in consistent
HEARTBEATs after that ACK (:class:`KillEvidence`: :data:`CONFIRM_HEARTBEATS` of them spread over at least
:data:`CONFIRM_SPAN_S`, PX4's HEARTBEAT being 1 Hz, none armed), or the timeout passes; a refusal (DENIED, ...)
does not stop the re-sending (PX4 may accept it a moment later); once ACCEPTED the kill waits up to
:data:`CONFIRM_GRACE_S` past the timeout for those HEARTBEATs.  Only then is the result DISARMED; with several
claimants the report names each and what it said.  The tool
speaks as component :data:`KILL_COMPONENT` (MAV_COMP_ID_ONBOARD_COMPUTER2) of the companion's system, so its
frames are never mistaken for the daemon's (191).
"""

from __future__ import annotations

import asyncio
import time
from dataclasses import dataclass, field
from typing import Optional

from nrd.link.codec import MavCodec
from nrd.link.mavlink_ids import (FORCE_DISARM_MAGIC, MAV_AUTOPILOT_PX4, MAV_TYPE_GCS,
                                  MAV_TYPE_ONBOARD_CONTROLLER, MavCmd, result_name)
from nrd.link.px4_modes import BASE_MODE_ARMED
from nrd.link.transport import make_transport

__all__ = ["CONFIRM_HEARTBEATS", "CONFIRM_SPAN_S", "KILL_COMPONENT", "RESEND_S", "KillEvidence", "KillResult",
           "KillWitnesses", "force_disarm"]

_ARM_DISARM = int(MavCmd.COMPONENT_ARM_DISARM)
_NOT_AUTOPILOTS = (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)  # HEARTBEAT types that are never the target
KILL_COMPONENT = 192
RESEND_S = 0.2
#: disarmed HEARTBEATs of the pinned autopilot after its accepted COMMAND_ACK, and the time they must span at least
#: (PX4 sends HEARTBEAT at 1 Hz: two of them 0.5 s apart are two real reports, not one burst)
CONFIRM_HEARTBEATS = 2
CONFIRM_SPAN_S = 0.5
#: once ACCEPTED, how long past the timeout the kill still waits (without re-sending) for the confirming HEARTBEATs:
#: two 1 Hz periods, so a short --timeout does not cut a confirmation that is on its way
CONFIRM_GRACE_S = 2.2


@dataclass
class KillEvidence:
    """What the pinned autopilot said about the force-disarm; pure (times injected).  The rule (module docstring):
    confirmed = its COMMAND_ACK ACCEPTED, then :data:`CONFIRM_HEARTBEATS` disarmed HEARTBEATs of it spanning at
    least :data:`CONFIRM_SPAN_S`; an armed HEARTBEAT after the ACK starts the count again.  Messages of any other
    system/component are counted in ``ignored`` and never evidence."""

    target: Optional[tuple] = None
    ack: Optional[int] = None  #: the last COMMAND_ACK result of the target for MAV_CMD 400
    t_accepted: Optional[float] = None  #: the first ACCEPTED
    disarmed_t: list = field(default_factory=list)  #: disarmed HEARTBEATs of the target since ACCEPTED (or re-arm)
    armed_after_ack: int = 0
    last_armed: Optional[bool] = None  #: the target's latest HEARTBEAT (before or after the ACK)
    ignored: int = 0

    def heartbeat(self, src: tuple, t: float, armed: bool) -> None:
        """A PX4 autopilot HEARTBEAT from ``src`` (the first one names the target)."""
        if self.target is None:
            self.target = src
        if src != self.target:
            self.ignored += 1
            return
        self.last_armed = armed
        if self.t_accepted is None or t < self.t_accepted:
            return
        if armed:
            self.armed_after_ack += 1
            self.disarmed_t.clear()
        else:
            self.disarmed_t.append(t)

    def command_ack(self, src: tuple, t: float, result: int) -> None:
        """A COMMAND_ACK for MAV_CMD 400 from ``src``."""
        if src != self.target:
            self.ignored += 1
            return
        self.ack = int(result)
        if self.ack == 0 and self.t_accepted is None:  # MAV_RESULT_ACCEPTED
            self.t_accepted = t

    @property
    def confirmed(self) -> bool:
        d = self.disarmed_t
        return (self.t_accepted is not None and len(d) >= CONFIRM_HEARTBEATS
                and d[-1] - d[0] >= CONFIRM_SPAN_S - 1e-9)


@dataclass
class KillWitnesses:
    """Every claimant of the target (module docstring), each with its own :class:`KillEvidence`; pure.

    ``addr`` is the datagram's source on udpin, None on a link with one peer (serial, udpout): one claimant."""

    target: Optional[tuple] = None
    by_addr: dict = field(default_factory=dict)  #: address -> KillEvidence, in the order first heard
    ignored: int = 0  #: messages of other systems/components

    def heartbeat(self, addr, src: tuple, t: float, armed: bool) -> None:
        if self.target is None:
            self.target = src
        if src != self.target:
            self.ignored += 1
            return
        self.by_addr.setdefault(addr, KillEvidence()).heartbeat(src, t, armed)

    def command_ack(self, addr, src: tuple, t: float, result: int) -> None:
        ev = self.by_addr.get(addr)
        if ev is None or src != self.target:
            self.ignored += 1
            return
        ev.command_ack(src, t, result)

    @property
    def confirmed(self) -> bool:
        """Every claimant confirmed (the vehicle is one of them)."""
        return bool(self.by_addr) and all(ev.confirmed for ev in self.by_addr.values())

    @property
    def any_accepted(self) -> bool:
        return any(ev.t_accepted is not None for ev in self.by_addr.values())

    def first(self) -> KillEvidence:
        """The first claimant heard (the only one on a link with one peer)."""
        return next(iter(self.by_addr.values())) if self.by_addr else KillEvidence(target=self.target)


@dataclass(frozen=True)
class KillResult:
    """What happened: PX4's last answer, whether its HEARTBEATs confirmed disarmed after an accepted ACK
    (:class:`KillEvidence`), how many sends it took, and the other senders heard (dropped unread)."""

    ack: Optional[int]
    heartbeat_disarmed: bool  #: the confirmation rule of KillEvidence held (ACK ACCEPTED + consistent HEARTBEATs)
    target: Optional[tuple]
    sends: int
    seconds: float
    disarmed_heartbeats: int = 0  #: disarmed HEARTBEATs of the target after the accepted ACK
    last_armed: Optional[bool] = None  #: the target's latest HEARTBEAT said armed
    peer: Optional[tuple] = None  #: udpin: the address of the only claimant (None with several or none)
    others: tuple = ()  #: ((address, what it said), ...): claimants beyond the first (udpin), each sent the kill
    claimants: int = 0  #: addresses that heartbeat as the target

    @property
    def disarmed(self) -> bool:
        return self.heartbeat_disarmed

    def _others(self) -> str:
        if not self.others:
            return ""
        named = "; ".join(f"{a[0]}:{a[1]}: {what}" if isinstance(a, tuple) else f"{a}: {what}"
                          for a, what in self.others)
        return (f"; {self.claimants} senders claim to be {self.target[0]}/{self.target[1]} (an unsigned link cannot "
                f"tell which is the vehicle: the force-disarm went to each; sign the link, README 'MAVLink 2 "
                f"signing'); also {named}")

    @property
    def text(self) -> str:
        if self.target is None:
            return "NO AUTOPILOT (no PX4 HEARTBEAT seen: is the link right?)" + self._others()
        who = f"{self.target[0]}/{self.target[1]}" + (f" at {self.peer[0]}:{self.peer[1]}" if self.peer else "")
        ack = result_name(self.ack) if self.ack is not None else "no COMMAND_ACK"
        how = f"{self.sends} sends in {self.seconds:.2f} s"
        if self.heartbeat_disarmed:
            return (f"DISARMED ({who}: COMMAND_ACK ACCEPTED and {self.disarmed_heartbeats} HEARTBEATs disarmed "
                    f"after it; {how}){self._others()}")
        if self.ack == 0:
            hb = ("its HEARTBEAT still armed" if self.last_armed else
                  f"{self.disarmed_heartbeats} of {CONFIRM_HEARTBEATS} disarmed HEARTBEATs {CONFIRM_SPAN_S:g} s apart "
                  "after it")
            return f"NOT CONFIRMED ({who}: COMMAND_ACK ACCEPTED, {hb}; {how}){self._others()}"
        state = ("HEARTBEAT still armed" if self.last_armed else
                 "HEARTBEAT says disarmed, not confirmed by an accepted COMMAND_ACK" if self.last_armed is False
                 else "no HEARTBEAT")
        return f"NOT CONFIRMED ({who}: {ack}, {state} after {how}){self._others()}"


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
    wit = KillWitnesses()

    def on_bytes(data, t):
        msgs = codec.feed(data, datagram=transport.datagram)
        addr = transport.last_addr if getattr(transport, "kind", "") == "udpin" else None
        for m in msgs:
            kind = m.get_type()
            src = (m.get_srcSystem(), m.get_srcComponent())
            if kind == "HEARTBEAT" and m.autopilot == MAV_AUTOPILOT_PX4 and m.type not in _NOT_AUTOPILOTS:
                wit.heartbeat(addr, src, t, bool(int(m.base_mode) & BASE_MODE_ARMED))
            elif kind == "COMMAND_ACK" and m.command == _ARM_DISARM:
                wit.command_ack(addr, src, t, int(m.result))

    transport = make_transport(connect, on_bytes)
    await transport.open()
    t0 = time.monotonic()
    sends = 0
    try:
        end = t0 + timeout_s
        while True:
            now = time.monotonic()
            if wit.confirmed or now >= end + (CONFIRM_GRACE_S if wit.any_accepted else 0.0):
                break
            target = wit.target
            if target is not None and now < end:
                frame = codec.pack("COMMAND_LONG", target_system=target[0], target_component=target[1],
                                   command=_ARM_DISARM, confirmation=min(sends, 255), param1=0.0,
                                   param2=float(FORCE_DISARM_MAGIC), param3=0.0, param4=0.0, param5=0.0,
                                   param6=0.0, param7=0.0)
                for addr in list(wit.by_addr):  # every claimant (module docstring)
                    if addr is None:
                        transport.send(frame)
                    else:
                        transport.send_to(frame, addr)
                sends += 1
            await asyncio.sleep(RESEND_S)
    finally:
        transport.close()
        if store is not None:
            store.save(codec.signing_timestamp)
    ev = wit.first()
    addrs = [a for a in wit.by_addr if a is not None]
    others = tuple((a, _said(wit.by_addr[a])) for a in addrs[1:])
    return KillResult(ev.ack, wit.confirmed, wit.target, sends, time.monotonic() - t0, len(ev.disarmed_t),
                      ev.last_armed, addrs[0] if addrs else None, others,
                      len(wit.by_addr))


def _said(ev: KillEvidence) -> str:
    """One claimant's answers, for the report."""
    if ev.confirmed:
        return f"COMMAND_ACK ACCEPTED and {len(ev.disarmed_t)} HEARTBEATs disarmed after it"
    ack = result_name(ev.ack) if ev.ack is not None else "no COMMAND_ACK"
    return f"{ack}, its HEARTBEAT {'armed' if ev.last_armed else 'disarmed' if ev.last_armed is False else 'unheard'}"


def force_disarm(connect: str, timeout_s: float = 3.0, system_id: int = 1,
                 signing_key_file: Optional[str] = None) -> KillResult:
    """Force-disarm over ``connect`` (module docstring), signed with ``signing_key_file`` if given."""
    return asyncio.run(_force_disarm(connect, timeout_s, system_id, signing_key_file))
