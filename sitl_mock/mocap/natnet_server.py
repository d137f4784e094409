"""OptiTrack NatNet server (unicast UDP on 127.0.0.1), protocol 3.1 as Motive 2.x sends it.

Wire format (NatNet SDK 3.1 ``NatNetTypes.h`` / ``PacketClient.cpp``; checked against the ``natnet`` 0.3.0 client's
parser), little-endian.  Every packet: ``message id u16, payload size u16, payload``.

* ``NAT_CONNECT`` (0) -> ``NAT_SERVERINFO`` (1): app name char[256], server version u8[4], NatNet version u8[4],
  high-resolution clock frequency u64, data port u16, multicast u8 (0), multicast group u8[4].
* ``NAT_REQUEST_MODELDEF`` (4) -> ``NAT_MODELDEF`` (5): dataset count i32, then per dataset type i32 (1 = rigid
  body) and the rigid-body description: name (NUL-terminated), id i32, parent id i32 (-1), offset float[3], marker
  count i32 (0; 3.x puts marker positions and active labels here, names only from 4.0); one dataset per body.
* ``NAT_REQUEST`` (2) -> ``NAT_RESPONSE`` (3) with an i32 0; ``NAT_KEEPALIVE`` (10) ignored; ``NAT_DISCONNECT`` (9)
  forgets the client; anything else -> ``NAT_UNRECOGNIZED_REQUEST`` (100).
* ``NAT_FRAMEOFDATA`` (7), sent to the address each client's ``NAT_CONNECT`` came from: frame number i32; marker sets
  i32 0; unlabeled markers i32 0; rigid bodies i32 n (every body captured), per body: id i32, position float[3] (m),
  orientation float[4] (qx, qy, qz, qw: NatNet puts w LAST), mean marker error float (m), params i16 (bit 0: tracking
  valid; an untracked body is sent with its last tracked pose and the bit cleared); skeletons i32 0 (2.1+); labeled
  markers i32 0 (2.3+); force plates i32 0 (2.9+); devices i32 0 (2.11+); suffix: timecode u32, timecode sub u32,
  timestamp double (s since start, 2.7+), camera mid-exposure, data received and transmit stamps u64 in ticks of the
  high-resolution clock (3.0+), params i16 (0), end-of-data tag i32 (0).

Stamps: mid-exposure = capture time, transmit = send time, data received = capture + 70 % of capture-to-send.
"""

from __future__ import annotations

import asyncio
import struct
from typing import Optional, Sequence

from sitl_mock.mocap.model import MocapConfig, MocapFrame

__all__ = ["NatNetServer", "HOST", "NATNET_VERSION", "SERVER_VERSION", "pack_server_info", "pack_modeldef",
           "pack_modeldefs", "pack_frame_of_data", "pack_frame_of_bodies", "NAT_CONNECT", "NAT_SERVERINFO",
           "NAT_REQUEST", "NAT_RESPONSE",
           "NAT_REQUEST_MODELDEF", "NAT_MODELDEF", "NAT_FRAMEOFDATA", "NAT_DISCONNECT", "NAT_KEEPALIVE",
           "NAT_UNRECOGNIZED_REQUEST"]

HOST = "127.0.0.1"
NAT_CONNECT, NAT_SERVERINFO, NAT_REQUEST, NAT_RESPONSE = 0, 1, 2, 3
NAT_REQUEST_MODELDEF, NAT_MODELDEF, NAT_FRAMEOFDATA = 4, 5, 7
NAT_DISCONNECT, NAT_KEEPALIVE, NAT_UNRECOGNIZED_REQUEST = 9, 10, 100
#: Motive 2.3 speaking NatNet 3.1
SERVER_VERSION = (2, 3, 0, 0)
NATNET_VERSION = (3, 1, 0, 0)
#: Motive's default multicast group (reported; the stream itself is unicast)
MULTICAST_GROUP = (239, 255, 42, 99)
#: fraction of capture-to-send at which the frame is stamped "data received"
DATA_RECEIVED_FRACTION = 0.7

_HEADER = struct.Struct("<HH")
_RIGID_BODY = struct.Struct("<i3f4ffh")
_SUFFIX = struct.Struct("<IIdQQQhi")
_FRAME_HEAD = struct.Struct("<iiii")  # frame number, marker sets, unlabeled markers, rigid bodies
_FRAME_TAIL_COUNTS = struct.Struct("<iiii")  # skeletons, labeled markers, force plates, devices
#: the pose an untracked body is sent with before its first tracked frame
_ORIGIN_POSE = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def _packet(message_id: int, payload: bytes) -> bytes:
    return _HEADER.pack(message_id, len(payload)) + payload


def pack_server_info(clock_hz: int, data_port: int, app_name: str = "Motive") -> bytes:
    """``NAT_SERVERINFO`` (sSender_Server)."""
    name = app_name.encode("utf-8")[:255].ljust(256, b"\0")
    payload = (name + bytes(SERVER_VERSION) + bytes(NATNET_VERSION)
               + struct.pack("<QHB4B", int(clock_hz), int(data_port), 0, *MULTICAST_GROUP))
    return _packet(NAT_SERVERINFO, payload)


def pack_modeldef(body_name: str, body_id: int) -> bytes:
    """``NAT_MODELDEF`` with one rigid-body description (no markers, no parent)."""
    return pack_modeldefs(((body_name, body_id),))


def pack_modeldefs(bodies: Sequence[tuple[str, int]]) -> bytes:
    """``NAT_MODELDEF`` with one rigid-body description per ``(name, id)`` (no markers, no parent)."""
    parts = [struct.pack("<i", len(bodies))]
    for name, body_id in bodies:
        parts.append(struct.pack("<i", 1) + name.encode("utf-8") + b"\0"
                     + struct.pack("<ii3fi", int(body_id), -1, 0.0, 0.0, 0.0, 0))
    return _packet(NAT_MODELDEF, b"".join(parts))


def pack_frame_of_data(frame: MocapFrame, pos, quat_wxyz, mean_error_m: float, clock_hz: int) -> bytes:
    """``NAT_FRAMEOFDATA`` for one rigid body at ``pos``/``quat_wxyz`` (the pose to send: the frame's, or the last
    tracked one when ``frame.tracking_valid`` is False)."""
    return pack_frame_of_bodies(frame.frame_number, frame.t_capture_s, frame.t_send_s,
                                ((frame.body_id, pos, quat_wxyz, mean_error_m, frame.tracking_valid),), clock_hz)


def pack_frame_of_bodies(frame_number: int, t_capture_s: float, t_send_s: float, bodies, clock_hz: int) -> bytes:
    """``NAT_FRAMEOFDATA`` of one capture with every rigid body of ``bodies``: ``(id, pos, quat_wxyz, mean error m,
    tracking valid)`` each, in that order (Motive sends all its rigid bodies in one frame)."""
    t_c, t_s = t_capture_s, t_send_s
    mid = round(t_c * clock_hz)
    received = round((t_c + DATA_RECEIVED_FRACTION * (t_s - t_c)) * clock_hz)
    transmit = round(t_s * clock_hz)
    parts = [_FRAME_HEAD.pack(frame_number, 0, 0, len(bodies))]
    for body_id, pos, (w, x, y, z), mean_error_m, valid in bodies:
        parts.append(_RIGID_BODY.pack(body_id, pos[0], pos[1], pos[2], x, y, z, w, mean_error_m,
                                      0x01 if valid else 0x00))
    parts.append(_FRAME_TAIL_COUNTS.pack(0, 0, 0, 0))
    parts.append(_SUFFIX.pack(0, 0, t_c, mid, received, transmit, 0, 0))
    return _packet(NAT_FRAMEOFDATA, b"".join(parts))


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, server: "NatNetServer"):
        self.server = server

    def datagram_received(self, data: bytes, addr) -> None:
        self.server._on_request(data, addr)


class NatNetServer:
    """``await start()``; ``send(frame)`` for each frame due (``send_group(frames)``: the bodies of one capture);
    ``close()``.  ``port``: the command port bound.  ``config``: one MocapConfig, or one per rigid body (its
    ``body_name`` / ``body_id``; the first's ``clock_hz``)."""

    def __init__(self, config: MocapConfig | Sequence[MocapConfig], port: int = 0):
        self.configs = (config,) if isinstance(config, MocapConfig) else tuple(config)
        self.config = self.configs[0]
        self._error_by_id = {c.body_id: c.pos_noise_std_m for c in self.configs}
        self.requested_port = int(port)
        self.clients: list[tuple[str, int]] = []
        self.transport: Optional[asyncio.DatagramTransport] = None
        self._last_pose: dict[int, tuple] = {}  # body id -> its last tracked (pos, quat_wxyz)
        self.frames_sent = 0

    @property
    def port(self) -> int:
        return self.transport.get_extra_info("sockname")[1] if self.transport is not None else 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self.transport, _ = await loop.create_datagram_endpoint(lambda: _Protocol(self),
                                                                local_addr=(HOST, self.requested_port))

    def _reply(self, data: bytes, addr) -> None:
        if self.transport is not None:
            self.transport.sendto(data, addr)

    def _on_request(self, data: bytes, addr) -> None:
        if len(data) < _HEADER.size:
            return
        message_id, _ = _HEADER.unpack_from(data)
        cfg = self.config
        if message_id == NAT_CONNECT:
            if addr not in self.clients:
                self.clients.append(addr)
            self._reply(pack_server_info(cfg.clock_hz, self.port), addr)
        elif message_id == NAT_REQUEST_MODELDEF:
            self._reply(pack_modeldefs([(c.body_name, c.body_id) for c in self.configs]), addr)
        elif message_id == NAT_REQUEST:
            self._reply(_packet(NAT_RESPONSE, struct.pack("<i", 0)), addr)
        elif message_id == NAT_DISCONNECT:
            if addr in self.clients:
                self.clients.remove(addr)
        elif message_id != NAT_KEEPALIVE:
            self._reply(_packet(NAT_UNRECOGNIZED_REQUEST, b""), addr)

    def send(self, frame: MocapFrame) -> None:
        """Send ``frame`` to every connected client (nothing before the first NAT_CONNECT)."""
        self.send_group((frame,))

    def send_group(self, frames: Sequence[MocapFrame]) -> None:
        """One NAT_FRAMEOFDATA with the bodies of ``frames`` (one capture: the first's frame number and capture
        time, the latest send time); a body not in ``frames`` (not captured) is not in it."""
        bodies = []
        for f in frames:
            if f.tracking_valid:
                self._last_pose[f.body_id] = (f.pos, f.quat_wxyz)
                error = self._error_by_id.get(f.body_id, self.config.pos_noise_std_m)
            else:
                error = 0.0
            pos, quat = self._last_pose.get(f.body_id, _ORIGIN_POSE)
            bodies.append((f.body_id, pos, quat, error, f.tracking_valid))
        if self.transport is None or not self.clients or not frames:
            return
        first = frames[0]
        data = pack_frame_of_bodies(first.frame_number, first.t_capture_s, max(f.t_send_s for f in frames), bodies,
                                    self.config.clock_hz)
        for addr in self.clients:
            self.transport.sendto(data, addr)
        self.frames_sent += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None
