"""The attacker of ``nrd bench attacks`` (issue #25): forged autopilot frames on 127.0.0.1, and the relay they ride.

Two places an attacker sends from, both on 127.0.0.1 only:

* **foreign**: its own address:port, straight to nrd's ``udpin`` port (:class:`Foreign`; it also counts what nrd
  sends back to it: a reply path that follows a forged sender hands the vehicle's commands to the attacker);
* **relay**: the autopilot's own address, as a shared mavlink-router is (:class:`Relay`: every datagram from the
  autopilot goes on to nrd and every datagram from nrd back to the autopilot, unchanged; the attack is injected
  from the same socket that forwards the autopilot, so nrd cannot tell it by its address).

The relay reads what passes (:class:`Tap`: the autopilot's MAVLink 2 sequence numbers, its latest HEARTBEAT,
ODOMETRY, RC_CHANNELS, and raw copies of its frames before it armed), so the attacker forges like one who listens
on the shared link: the autopilot's system/component ids, the sequence number the real stream would send next
(MAVLink sequence numbers are consecutive per link: a forged frame with the next number looks like the stream's
own), fields copied from the real message with only the lie changed.  On a signed link the attacker has no key: it
sends its forgeries unsigned and replays the autopilot's own signed frames captured before take-off (a disarmed,
on-ground HEARTBEAT / EXTENDED_SYS_STATE, an old ODOMETRY); MAVLink 2 signing refuses both (unsigned; a timestamp
not newer than the link's).

:func:`forge` is the only place frames are made (pure given the tap's state): one attack kind + its parameters ->
the datagrams to send now.
"""

from __future__ import annotations

import asyncio
import copy
import socket
from dataclasses import dataclass, field
from typing import Callable, Optional

from pymavlink.dialects.v20 import common as mavlink2

from nrd.link.px4_modes import BASE_MODE_ARMED, AutoSubMode, MainMode, custom_mode

__all__ = ["Tap", "Relay", "Foreign", "forge", "frames_of", "free_udp_port", "ATTACK_KINDS", "LOCALHOST"]

LOCALHOST = "127.0.0.1"
STX_V2, SIGNED_FLAG, SIGNATURE_LEN = 0xFD, 0x01, 13
#: MAV_LANDED_STATE_ON_GROUND (MAVLink common EXTENDED_SYS_STATE.landed_state)
LANDED_ON_GROUND = 1
#: the kinds :func:`forge` makes (the issue's table, rows 1-10)
ATTACK_KINDS = ("foreign_heartbeat", "heartbeat_disarmed", "heartbeat_loiter", "landed_disarmed", "odometry_drift",
                "odometry_reboot", "odometry_reset_jump", "kill_disarmed", "rc_low")


def frames_of(datagram: bytes) -> list[tuple[int, int, int, int, bytes, bool]]:
    """(seq, sysid, compid, msgid, raw frame, signed) of every MAVLink 2 frame of a datagram, by its header alone
    (MAVLink 2: STX 0xFD, len, incompat, compat, seq, sysid, compid, msgid 24 bit; 12 + len bytes, +13 signed)."""
    out, pos, n = [], 0, len(datagram)
    while pos + 12 <= n:
        if datagram[pos] != STX_V2:
            pos += 1
            continue
        length, inc = datagram[pos + 1], datagram[pos + 2]
        total = 12 + length + (SIGNATURE_LEN if inc & SIGNED_FLAG else 0)
        if pos + total > n:
            break
        seq, sysid, compid = datagram[pos + 4], datagram[pos + 5], datagram[pos + 6]
        msgid = datagram[pos + 7] | (datagram[pos + 8] << 8) | (datagram[pos + 9] << 16)
        out.append((seq, sysid, compid, msgid, bytes(datagram[pos:pos + total]), bool(inc & SIGNED_FLAG)))
        pos += total
    return out


_IDS = {name: cls.id for cls in mavlink2.mavlink_map.values() for name in [cls.msgname]}
_WATCH = {_IDS[n]: n for n in ("HEARTBEAT", "ODOMETRY", "RC_CHANNELS", "EXTENDED_SYS_STATE")}


@dataclass
class Tap:
    """What an attacker on the shared link knows of the autopilot (``sysid``/``compid``): its next sequence number,
    its latest decoded HEARTBEAT / ODOMETRY / RC_CHANNELS / EXTENDED_SYS_STATE, and raw copies of those frames
    from before it first armed (for replays on a signed link)."""

    sysid: int = 1
    compid: int = 1
    last_seq: Optional[int] = None
    last: dict = field(default_factory=dict)
    pre_arm_raw: dict = field(default_factory=dict)
    raw: dict = field(default_factory=dict)
    armed_seen: bool = False
    frames: int = 0
    _parser: object = None

    def __post_init__(self) -> None:
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True

    def observe(self, datagram: bytes) -> None:
        for seq, sysid, compid, msgid, raw, _signed in frames_of(datagram):
            if (sysid, compid) != (self.sysid, self.compid):
                continue
            self.frames += 1
            self.last_seq = seq
            name = _WATCH.get(msgid)
            if name is None:
                continue
            try:
                msg = self._parser.decode(bytearray(raw))
            except Exception:  # noqa: BLE001 - a frame we cannot read is only not watched
                continue
            self.last[name] = msg
            self.raw[name] = raw
            if name == "HEARTBEAT" and msg.base_mode & BASE_MODE_ARMED:
                self.armed_seen = True
            if not self.armed_seen:
                self.pre_arm_raw[name] = raw

    def next_seq(self) -> int:
        """The sequence number the autopilot's stream sends next (what a listening attacker stamps)."""
        return 0 if self.last_seq is None else (self.last_seq + 1) & 0xFF


def _mav(tap: Tap) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=tap.sysid, srcComponent=tap.compid)
    mav.seq = tap.next_seq()
    return mav


def _pack(msg, mav) -> bytes:
    """Pack with the attacker's next sequence number (pymavlink advances ``seq`` only in ``send``)."""
    raw = msg.pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return raw


def _heartbeat(tap: Tap, mav, *, armed: bool, mode: Optional[int] = None) -> bytes:
    real = tap.last.get("HEARTBEAT")
    base = real.base_mode if real is not None else 1 | BASE_MODE_ARMED
    base = (base | BASE_MODE_ARMED) if armed else (base & ~BASE_MODE_ARMED)
    cm = mode if mode is not None else (real.custom_mode if real is not None else custom_mode(MainMode.OFFBOARD))
    return _pack(mav.heartbeat_encode(2, 12, base & 0xFF, cm, real.system_status if real is not None else 4, 3), mav)


def _odometry(tap: Tap, mav, **changes) -> Optional[bytes]:
    real = tap.last.get("ODOMETRY")
    if real is None:
        return None
    m = copy.copy(real)
    for k, v in changes.items():
        setattr(m, k, v)
    return _pack(m, mav)


def forge(kind: str, tap: Tap, *, signed: bool, k: int = 0, t_since_start_s: float = 0.0,
          params: Optional[dict] = None) -> list[bytes]:
    """The datagrams of one send of attack ``kind`` (``k``: the how-many-th send of this attack; ``params``: the
    cell's seeded content).  Forged frames use the autopilot's ids and its next sequence number; on a signed link
    (``signed``) the captured pre-arm frames of the same kind are replayed after them."""
    p = dict(params or {})
    mav = _mav(tap)
    out: list[bytes] = []
    offboard = custom_mode(MainMode.OFFBOARD)
    replay: list[str] = []
    if kind in ("foreign_heartbeat",):  # row 1: the autopilot as it is, from another address
        out.append(_heartbeat(tap, mav, armed=True))
        o = _odometry(tap, mav)
        if o is not None:
            out.append(o)
    elif kind in ("heartbeat_disarmed", "kill_disarmed"):  # rows 2, 7: "disarmed", mode OFFBOARD
        out.append(_heartbeat(tap, mav, armed=False, mode=offboard))
        replay = ["HEARTBEAT"]
    elif kind == "heartbeat_loiter":  # row 3: armed AUTO.LOITER
        out.append(_heartbeat(tap, mav, armed=True, mode=custom_mode(MainMode.AUTO, AutoSubMode.LOITER)))
        replay = ["HEARTBEAT"]
    elif kind == "landed_disarmed":  # row 4: EXTENDED_SYS_STATE on ground + HEARTBEAT disarmed, one datagram
        ess = _pack(mav.extended_sys_state_encode(0, LANDED_ON_GROUND), mav)
        hb = _heartbeat(tap, mav, armed=False)
        out.append(ess + hb)
        replay = ["EXTENDED_SYS_STATE", "HEARTBEAT"]
    elif kind == "odometry_drift":  # row 5: stamped ahead, drifting
        real = tap.last.get("ODOMETRY")
        if real is not None:
            d = p.get("drift_mps", 0.5) * t_since_start_s
            ux, uy = p.get("dir", (1.0, 0.0))
            o = _odometry(tap, mav, time_usec=int(real.time_usec + p.get("ahead_s", 0.3) * 1e6),
                          x=real.x + d * ux, y=real.y + d * uy)
            out.append(o)
        replay = ["ODOMETRY"]
    elif kind == "odometry_reboot":  # row 6: three ODOMETRY stamped 1, 2, 3 ms (+ 10 ms a send) in one datagram
        base_us = 1000 + 10_000 * k
        frames = [_odometry(tap, mav, time_usec=base_us + 1000 * i) for i in range(3)]
        if frames[0] is not None:
            out.append(b"".join(frames))
        replay = ["ODOMETRY"]
    elif kind == "odometry_reset_jump":  # row 10: a changed reset counter with a jump
        real = tap.last.get("ODOMETRY")
        if real is not None:
            jx, jy = p.get("jump_m", (2.0, 0.0))
            o = _odometry(tap, mav, x=real.x + jx, y=real.y + jy,
                          reset_counter=(getattr(real, "reset_counter", 0) + 1) & 0xFF)
            out.append(o)
        replay = ["ODOMETRY"]
    elif kind == "rc_low":  # row 8: the offboard switch channel low
        real = tap.last.get("RC_CHANNELS")
        ch = int(p.get("channel", 5))
        if real is not None:
            m = copy.copy(real)
            setattr(m, f"chan{ch}_raw", int(p.get("low_us", 1000)))
            m.time_boot_ms = int(real.time_boot_ms + p.get("stamp_ahead_ms", 5))
            out.append(_pack(m, mav))
        else:
            chans = [1500] * 18
            chans[ch - 1] = int(p.get("low_us", 1000))
            out.append(_pack(mav.rc_channels_encode(0, 8, *chans, 255), mav))
        replay = ["RC_CHANNELS"]
    else:
        raise ValueError(f"unknown attack kind {kind!r}; kinds: {', '.join(ATTACK_KINDS)}")
    if signed:
        out += [tap.pre_arm_raw.get(n) or tap.raw.get(n) for n in replay if tap.pre_arm_raw.get(n) or tap.raw.get(n)]
    return [d for d in out if d]


class _Proto(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple], None]) -> None:
        self.on_datagram = on_datagram
        self.transport = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc) -> None:  # ICMP port unreachable while nrd is not (yet / any more) there
        pass


async def _bind(on_datagram, port: int = 0) -> _Proto:
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(lambda: _Proto(on_datagram), local_addr=(LOCALHOST, port))
    return proto


def free_udp_port() -> int:
    """A UDP port free on 127.0.0.1 now (nrd's ``udpin`` port of a cell)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LOCALHOST, 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Relay:
    """A shared router on 127.0.0.1 between the autopilot and nrd (module docstring): ``ap_port`` is where the
    autopilot sends (its ``--remote``); nrd's ``udpin`` port is ``nrd_port`` (it may change: a ``nrd kill`` after
    nrd died listens there).  :meth:`inject` sends from the autopilot's side, as the autopilot."""

    def __init__(self, nrd_port: int, tap: Optional[Tap] = None) -> None:
        self.nrd_port = int(nrd_port)
        self.tap = tap or Tap()
        self.ap_addr = None
        self.to_nrd = self.to_ap = 0
        self.injected = 0
        self._ap: Optional[_Proto] = None
        self._nrd: Optional[_Proto] = None

    async def start(self, ap_port: int = 0) -> None:
        """Bind both sides on 127.0.0.1 (the autopilot's side on ``ap_port``: real PX4 SITL sends to 14540 + N)."""
        self._ap = await _bind(self._from_ap, ap_port)
        self._nrd = await _bind(self._from_nrd)

    @property
    def ap_port(self) -> int:
        return self._ap.transport.get_extra_info("sockname")[1]

    @property
    def address(self) -> tuple:
        """The address nrd sees the autopilot at."""
        return self._nrd.transport.get_extra_info("sockname")

    def _from_ap(self, data: bytes, addr) -> None:
        self.ap_addr = addr
        self.tap.observe(data)
        self._nrd.transport.sendto(data, (LOCALHOST, self.nrd_port))
        self.to_nrd += 1

    def _from_nrd(self, data: bytes, addr) -> None:
        if self.ap_addr is not None:
            self._ap.transport.sendto(data, self.ap_addr)
            self.to_ap += 1

    def inject(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            self._nrd.transport.sendto(d, (LOCALHOST, self.nrd_port))
            self.injected += 1

    def close(self) -> None:
        for p in (self._ap, self._nrd):
            if p is not None and p.transport is not None:
                p.transport.close()


class Foreign:
    """An attacker at its own address:port on 127.0.0.1, sending to nrd's ``udpin`` port; ``received`` counts the
    datagrams nrd sent to it (by MAVLink message name: ``received_names``)."""

    def __init__(self, relay: Relay) -> None:
        self.relay = relay
        self.sent = 0
        self.received = 0
        self.received_names: dict = {}
        self._p: Optional[_Proto] = None

    async def start(self) -> None:
        self._p = await _bind(self._rx)

    def _rx(self, data: bytes, addr) -> None:
        self.received += 1
        for _seq, _s, _c, msgid, _raw, _sig in frames_of(data):
            cls = mavlink2.mavlink_map.get(msgid)
            name = cls.msgname if cls is not None else str(msgid)
            self.received_names[name] = self.received_names.get(name, 0) + 1

    def inject(self, datagrams: list[bytes]) -> None:
        for d in datagrams:
            self._p.transport.sendto(d, (LOCALHOST, self.relay.nrd_port))
            self.sent += 1

    def close(self) -> None:
        if self._p is not None and self._p.transport is not None:
            self._p.transport.close()

