"""Qualisys QTM RT server (TCP on 127.0.0.1, little-endian), the part of RT protocol 1.25 a 6DOF client uses.

Wire format (QTM RT protocol documentation, "Protocol structure" / "Data packet" / "6DOF data"; checked against
the ``qtm_rt`` 3.1.0 client's parser).  Every packet: ``size u32 (header included), type u32, body``; Error (0),
Command (1) and XML (2) bodies are NUL-terminated text, an Event (6) body is one byte.

* On connect: Command "QTM RT Interface connected".
* Commands (case-insensitive): ``Version 1.n`` -> "Version set to 1.n" (n <= 25); ``QTMVersion``, ``ByteOrder``;
  ``GetState`` -> Event 1 (EventConnected: real-time preview, not recording); ``GetParameters general|6d|3d|all``
  -> XML ``<QTM_Parameters_Ver_1.25>`` with ``<General>`` (``<Frequency>``) and ``<The_6D>`` (``<Bodies>``,
  ``<Body><Name>``); ``StreamFrames AllFrames|Frequency:n|FrequencyDivisor:n 6D|6DRes ...`` (no reply: the data
  packets follow), ``StreamFrames Stop``; ``GetCurrentFrame 6D|6DRes`` (the last frame, or NoMoreData (4));
  anything else -> Error "Parse error".
* Data (3): timestamp i64 (us, QTM's clock: capture time since start + :data:`TIMESTAMP_OFFSET_US`), frame number
  u32, component count u32; per component: size u32 (its 8-byte header included), type u32 (5 = 6D, 11 = 6DRes),
  body count i32 (every body of The_6D, in its order), 2D drop rate u16, 2D out-of-sync rate u16, per body:
  position float[3] in MILLIMETRES, rotation matrix float[9] column by column (``r11 r21 r31 r12 ...``), 6DRes:
  + residual float (mm).  An untracked body is
  all NaN (so is a body not captured in a multi-body frame).  The body's index in The_6D is its id for the client
  (the config's ``body_id`` only maps a frame to its body here).
"""

from __future__ import annotations

import asyncio
import math
import struct
from typing import Optional, Sequence
from xml.sax.saxutils import escape

from nrd.core.frames import rotmat_rows_from_quat

from sitl_mock.mocap.model import MocapConfig, MocapFrame

__all__ = ["QtmServer", "HOST", "RT_VERSION", "TIMESTAMP_OFFSET_US", "pack_packet", "pack_data", "pack_data_bodies",
           "parameters_xml",
           "rotmat_colmajor_from_quat", "PACKET_ERROR", "PACKET_COMMAND", "PACKET_XML", "PACKET_DATA",
           "PACKET_NO_MORE_DATA", "PACKET_EVENT", "COMPONENT_6D", "COMPONENT_6D_RES", "EVENT_CONNECTED"]

HOST = "127.0.0.1"
RT_VERSION = (1, 25)
PACKET_ERROR, PACKET_COMMAND, PACKET_XML, PACKET_DATA, PACKET_NO_MORE_DATA, PACKET_EVENT = 0, 1, 2, 3, 4, 6
COMPONENT_6D, COMPONENT_6D_RES = 5, 11
COMPONENTS = {"6d": COMPONENT_6D, "6dres": COMPONENT_6D_RES}
EVENT_CONNECTED = 1
#: QTM's timestamp of capture time 0 (us): a clock that did not start with the mock
TIMESTAMP_OFFSET_US = 1_000_000_000
QTM_VERSION_TEXT = "QTM Version is 2.17 (build 4000)"

_HEADER = struct.Struct("<II")
_DATA_HEAD = struct.Struct("<qII")
_COMPONENT_HEAD = struct.Struct("<IIihh")
_BODY = struct.Struct("<12f")
_BODY_RES = struct.Struct("<13f")
_NAN12 = (math.nan,) * 12


def pack_packet(packet_type: int, body: bytes) -> bytes:
    return _HEADER.pack(_HEADER.size + len(body), packet_type) + body


def _text(packet_type: int, text: str) -> bytes:
    return pack_packet(packet_type, text.encode("utf-8") + b"\0")


def rotmat_colmajor_from_quat(quat_wxyz) -> tuple[float, ...]:
    """R(q) as 9 values column by column (the inverse of :func:`nrd.core.frames.quat_from_rotmat_colmajor`)."""
    r = rotmat_rows_from_quat(*quat_wxyz)
    return (r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8])


def pack_data(frame: MocapFrame, components: tuple[int, ...], residual_mm: float) -> bytes:
    """A Data packet with ``components`` (6D / 6DRes) of one body."""
    return pack_data_bodies((frame,), components, (residual_mm,))


def pack_data_bodies(frames: Sequence[Optional[MocapFrame]], components: tuple[int, ...],
                     residuals_mm: Sequence[float]) -> bytes:
    """A Data packet with ``components`` of every body of one capture, in The_6D order: ``frames[i]`` is body i's
    frame (None: not captured, sent untracked, all NaN, as QTM sends a body it does not see); the stamp and frame
    number are the first captured one's."""
    rows = []
    for f, res in zip(frames, residuals_mm):
        if f is not None and f.tracking_valid:
            rows.append((tuple(1000.0 * v for v in f.pos) + rotmat_colmajor_from_quat(f.quat_wxyz), res))
        else:
            rows.append((_NAN12, math.nan))
    parts = []
    for c in components:
        if c == COMPONENT_6D_RES:
            body = b"".join(_BODY_RES.pack(*values, res) for values, res in rows)
        else:
            body = b"".join(_BODY.pack(*values) for values, _res in rows)
        parts.append(_COMPONENT_HEAD.pack(_COMPONENT_HEAD.size + len(body), c, len(rows), 0, 0) + body)
    first = next(f for f in frames if f is not None)
    stamp_us = round(first.t_capture_s * 1e6) + TIMESTAMP_OFFSET_US
    return pack_packet(PACKET_DATA, _DATA_HEAD.pack(stamp_us, first.frame_number & 0xFFFFFFFF, len(parts))
                       + b"".join(parts))


def parameters_xml(config: MocapConfig | Sequence[MocapConfig], sections) -> str:
    """``<QTM_Parameters_Ver_1.25>`` with the requested sections ('general', '6d', '3d'; 'all': every one); one
    ``<Body>`` per config (the first's rate)."""
    configs = (config,) if isinstance(config, MocapConfig) else tuple(config)
    config = configs[0]
    want = {s.lower() for s in sections}
    if "all" in want:
        want = {"general", "3d", "6d"}
    out = [f"<QTM_Parameters_Ver_{RT_VERSION[0]}.{RT_VERSION[1]}>"]
    if "general" in want:
        out.append(f"<General><Frequency>{config.rate_hz:g}</Frequency><Capture_Time>0</Capture_Time>"
                   "<Start_On_External_Trigger>False</Start_On_External_Trigger>"
                   "<Processing_Actions><Tracking>3D</Tracking><Track6DOF>True</Track6DOF></Processing_Actions>"
                   "</General>")
    if "3d" in want:
        out.append("<The_3D><AxisUpwards>+Z</AxisUpwards><Labels>0</Labels></The_3D>")
    if "6d" in want:
        out.append(f"<The_6D><Bodies>{len(configs)}</Bodies>")
        for c in configs:
            out.append(f"<Body><Name>{escape(c.body_name)}</Name><Enabled>true</Enabled>"
                       '<Color R="255" G="0" B="0"/><MaximumResidual>10</MaximumResidual>'
                       "<MinimumMarkersInBody>3</MinimumMarkersInBody><BoneLengthTolerance>5</BoneLengthTolerance>"
                       '<Filter Preset="No filter"/></Body>')
        out.append("<Euler><First>X</First><Second>Y</Second><Third>Z</Third></Euler></The_6D>")
    out.append(f"</QTM_Parameters_Ver_{RT_VERSION[0]}.{RT_VERSION[1]}>")
    return "".join(out)


class _Client(asyncio.Protocol):
    """One RT connection: parses packets, answers commands, holds its stream settings."""

    def __init__(self, server: "QtmServer"):
        self.server = server
        self.transport: Optional[asyncio.Transport] = None
        self._buf = b""
        self.components: Optional[tuple[int, ...]] = None  # streaming when not None
        self.divisor = 1
        self._count = 0

    def connection_made(self, transport) -> None:
        self.transport = transport
        self.server.clients.append(self)
        transport.write(_text(PACKET_COMMAND, "QTM RT Interface connected"))

    def connection_lost(self, exc) -> None:
        if self in self.server.clients:
            self.server.clients.remove(self)
        self.transport = None

    def data_received(self, data: bytes) -> None:
        self._buf += data
        while len(self._buf) >= _HEADER.size:
            size, packet_type = _HEADER.unpack_from(self._buf)
            if size < _HEADER.size:  # not an RT client: drop it
                self.transport.close()
                return
            if len(self._buf) < size:
                break
            body, self._buf = self._buf[_HEADER.size:size], self._buf[size:]
            if packet_type == PACKET_COMMAND:
                self._command(body.split(b"\0", 1)[0].decode("utf-8", "replace").strip())
            else:
                self._write(_text(PACKET_ERROR, "Parse error"))

    def _write(self, data: bytes) -> None:
        if self.transport is not None:
            self.transport.write(data)

    def _command(self, text: str) -> None:
        words = text.split()
        verb = words[0].lower() if words else ""
        args = [w.lower() for w in words[1:]]
        reply = None
        if verb == "version":
            reply = self._version(args)
        elif verb == "qtmversion" and not args:
            reply = _text(PACKET_COMMAND, QTM_VERSION_TEXT)
        elif verb == "byteorder" and not args:
            reply = _text(PACKET_COMMAND, "Byte order is little endian")
        elif verb == "getstate" and not args:
            reply = pack_packet(PACKET_EVENT, bytes([EVENT_CONNECTED]))
        elif verb == "getparameters" and args and set(args) <= {"all", "general", "3d", "6d"}:
            reply = _text(PACKET_XML, parameters_xml(self.server.configs, args))
        elif verb == "streamframes" and args == ["stop"]:
            self.components = None
        elif verb == "streamframes" and self._stream(args):
            pass
        elif verb == "getcurrentframe" and args and set(args) <= set(COMPONENTS):
            last = self.server.last_group
            reply = (pack_packet(PACKET_NO_MORE_DATA, b"") if last is None else
                     pack_data_bodies(last, tuple(COMPONENTS[a] for a in args), self.server.residuals_mm))
        else:
            reply = _text(PACKET_ERROR, "Parse error")
        if reply is not None:
            self._write(reply)

    @staticmethod
    def _version(args) -> bytes:
        if not args:
            return _text(PACKET_COMMAND, f"Version is {RT_VERSION[0]}.{RT_VERSION[1]}")
        major, _, minor = args[0].partition(".")
        if major == "1" and minor.isdigit() and 1 <= int(minor) <= RT_VERSION[1] and len(args) == 1:
            return _text(PACKET_COMMAND, f"Version set to 1.{int(minor)}")
        return _text(PACKET_ERROR, "Version NOT supported")

    def _stream(self, args) -> bool:
        """``streamframes <frames> <components>``: start streaming; False if not understood."""
        if len(args) < 2 or not set(args[1:]) <= set(COMPONENTS):
            return False
        frames, _, n = args[0].partition(":")
        rate = self.server.config.rate_hz
        if frames == "allframes" and not n:
            divisor = 1
        elif frames in ("frequency", "frequencydivisor") and n.isdigit() and int(n) > 0:
            divisor = int(n) if frames == "frequencydivisor" else max(1, round(rate / int(n)))
        else:
            return False
        self.components = tuple(COMPONENTS[a] for a in args[1:])
        self.divisor, self._count = divisor, 0
        return True

    def send(self, frames: Sequence[Optional[MocapFrame]], residuals_mm: Sequence[float]) -> None:
        if self.components is None:
            return
        self._count += 1
        if (self._count - 1) % self.divisor == 0:
            self._write(pack_data_bodies(frames, self.components, residuals_mm))


class QtmServer:
    """``await start()``; ``send(frame)`` for each frame due (``send_group(frames)``: the bodies of one capture);
    ``close()``.  ``port``: the TCP port bound.  ``config``: one MocapConfig, or one per 6DOF body (The_6D order;
    the first's rate)."""

    def __init__(self, config: MocapConfig | Sequence[MocapConfig], port: int = 0):
        self.configs = (config,) if isinstance(config, MocapConfig) else tuple(config)
        self.config = self.configs[0]
        self._index_by_id = {c.body_id: i for i, c in enumerate(self.configs)}
        self.requested_port = int(port)
        self.clients: list[_Client] = []
        self.last_group: Optional[tuple] = None  # the last capture's frames, one per body (None: not captured)
        self.residuals_mm = tuple(1000.0 * c.pos_noise_std_m for c in self.configs)
        self.residual_mm = self.residuals_mm[0]
        self._server: Optional[asyncio.AbstractServer] = None

    @property
    def last_frame(self) -> Optional[MocapFrame]:
        """The first body's frame of the last capture sent."""
        return None if self.last_group is None else self.last_group[0]

    @property
    def port(self) -> int:
        return self._server.sockets[0].getsockname()[1] if self._server is not None else 0

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        self._server = await loop.create_server(lambda: _Client(self), HOST, self.requested_port)

    def send(self, frame: MocapFrame) -> None:
        """Stream ``frame`` to every client that asked for frames."""
        self.send_group((frame,))

    def send_group(self, frames: Sequence[MocapFrame]) -> None:
        """Stream one capture: ``frames`` of some bodies (by ``body_id``); a body without one is sent all NaN."""
        if not frames:
            return
        if len(self.configs) == 1:
            group = (frames[0],)
        else:
            slots: list = [None] * len(self.configs)
            for f in frames:
                slots[self._index_by_id[f.body_id]] = f
            group = tuple(slots)
        self.last_group = group
        for client in list(self.clients):
            client.send(group, self.residuals_mm)

    def close(self) -> None:
        for client in list(self.clients):
            client.components = None
            if client.transport is not None:
                client.transport.close()
        if self._server is not None:
            self._server.close()
            self._server = None
