"""Qualisys QTM over its RT protocol, through ``qtm-rt`` (asyncio-native; ``pip install nrd[qtm]``).

QTM RT rules used (QTM RT protocol documentation, what qtm-rt implements):

* ``await qtm_rt.connect(host, port=22223, version="1.25")`` (22223: the little-endian
  port); ``get_parameters(["6d"])`` is XML whose ``The_6D/Body/Name`` elements list
  the 6DOF bodies, in the order their data come in a frame;
  ``stream_frames(components=["6d"], on_packet=...)`` streams every frame.
* A frame: ``packet.timestamp`` (microseconds: the capture time in QTM's clock),
  ``packet.framenumber``, ``packet.get_6d()`` -> per body ``(position mm, rotation
  matrix 9 floats column by column)``; a body QTM cannot track has NaN for all of them.
* The RT stream carries no latency report (QTM shows its real-time latency in its
  status bar): ``pose.processing_latency_s`` is added to the capture-to-receive time
  measured from the stamps (:mod:`nrd.pose.capture_clock`).

Server pinning (issue #25): the frames come over the one TCP connection nrd opened to the configured server
(``stream_frames`` without the ``udp`` option), so no other sender can put a frame into the stream; ``server`` is
that connection's peer (checked against ``pose.address`` once connected), and ``counters['foreign_dropped']``
stays 0 here (it counts what NatNet's UDP sockets drop: :mod:`nrd.pose.natnet_source`).
"""

from __future__ import annotations

import asyncio
import math
import xml.etree.ElementTree as ET
from typing import Any, Optional

from nrd.core.frames import quat_from_rotmat_colmajor
from nrd.pose.mocap import MocapPoseSource, MocapSample, PoseSourceError
from nrd.pose.natnet_source import parse_address, resolve_ip

__all__ = ["QtmPoseSource", "DEFAULT_PORT", "body_names"]

#: QTM's RT port for little-endian clients
DEFAULT_PORT = 22223


def body_names(xml_text: str) -> list[str]:
    """The 6DOF body names of a ``getparameters 6d`` answer, in stream order."""
    try:
        root = ET.fromstring(xml_text)
    except ET.ParseError as exc:
        raise PoseSourceError(f"QTM's 6D parameters are not XML: {exc}") from None
    return [(b.findtext("Name") or "").strip() for b in root.iter("Body") if b.find("Name") is not None]


class QtmPoseSource(MocapPoseSource):
    """QTM's 6DOF body ``body`` as nrd poses (module docstring)."""

    name = "qtm"

    def __init__(self, sink: Any, clock: Any = None, *, address: str = f"127.0.0.1:{DEFAULT_PORT}",
                 connect_timeout_s: float = 3.0, first_frame_timeout_s: float = 3.0, **kw: Any) -> None:
        super().__init__(sink, clock, **kw)
        self.host, self.port = parse_address(address, DEFAULT_PORT, "QTM")
        self.connect_timeout_s = float(connect_timeout_s)
        self.first_frame_timeout_s = float(first_frame_timeout_s)
        self._conn = None
        self._index: Optional[int] = None
        self._first = asyncio.Event()
        self.server: Optional[tuple] = None  #: the connected peer (module docstring)
        self.counters["foreign_dropped"] = 0

    async def start(self) -> None:
        if self._conn is not None:
            return  # started already (idempotent: the shell starts it early, the daemon's runner again)
        try:
            import qtm_rt
        except ImportError:
            raise PoseSourceError("pose.source qtm needs the qtm-rt client library: pip install 'nrd[qtm]'") from None
        try:
            conn = await asyncio.wait_for(qtm_rt.connect(self.host, port=self.port, version="1.25",
                                                         timeout=self.connect_timeout_s), self.connect_timeout_s)
        except asyncio.TimeoutError:
            conn = None
        if conn is None:
            raise PoseSourceError(f"no QTM RT server at {self.host}:{self.port} within {self.connect_timeout_s:g} s: "
                                  "is QTM running with real-time output on (Project options > Real-Time Output) and "
                                  "is the address right (--pose qtm:HOST[:PORT], 22223 = little-endian)?")
        self._conn = conn
        try:
            transport = getattr(getattr(conn, "_protocol", None), "transport", None)
            peer = transport.get_extra_info("peername") if transport is not None else None
            self.server = tuple(peer[:2]) if peer else None
            want = resolve_ip(self.host)
            if self.server is not None and want is not None and self.server != (want, self.port):
                raise PoseSourceError(f"QTM at {self.host}:{self.port}: the connection went to "
                                      f"{self.server[0]}:{self.server[1]}, not the configured server")
            xml = await conn.get_parameters(["6d"])
            names = body_names(xml.decode("utf-8", "replace") if isinstance(xml, bytes) else str(xml))
            if self.body not in names:
                raise PoseSourceError(f"QTM tracks no 6DOF body named {self.body!r}; it has "
                                      f"{', '.join(repr(n) for n in names) or 'none'}: set pose.body to one of them")
            self._index = names.index(self.body)
            try:  # qtm-rt answers streamframes with the first data packet: no frame is its timeout
                await asyncio.wait_for(conn.stream_frames(components=["6d"], on_packet=self._on_packet),
                                       self.first_frame_timeout_s)
                await asyncio.wait_for(self._first.wait(), self.first_frame_timeout_s)
            except asyncio.TimeoutError:
                raise PoseSourceError(f"no QTM frame from {self.host}:{self.port} within "
                                      f"{self.first_frame_timeout_s:g} s: is QTM measuring (preview or capture)?") \
                    from None
        except PoseSourceError:
            await self.stop()
            raise
        except Exception as exc:  # qtm_rt.QRTCommandException and friends
            await self.stop()
            raise PoseSourceError(f"QTM at {self.host}:{self.port}: {exc}") from None

    async def stop(self) -> None:
        conn, self._conn = self._conn, None
        if conn is not None and conn.has_transport():
            try:
                await asyncio.wait_for(conn.stream_frames_stop(), 1.0)
            except Exception:  # the connection may already be gone
                pass
            conn.disconnect()

    def _on_packet(self, packet: Any) -> None:
        t_recv = self.clock.now()
        got = packet.get_6d()
        if got is None or self._index is None:
            return
        _info, bodies = got
        if self._index >= len(bodies):
            return
        pos, rot = bodies[self._index]
        m9 = tuple(float(v) for v in rot.matrix)
        p_mm = (float(pos.x), float(pos.y), float(pos.z))
        valid = all(math.isfinite(v) for v in p_mm + m9)
        q = quat_from_rotmat_colmajor(m9) if valid else (math.nan,) * 4
        sample = MocapSample(t_recv, packet.timestamp * 1e-6, (p_mm[0] * 1e-3, p_mm[1] * 1e-3, p_mm[2] * 1e-3), q,
                             valid, self.body, int(packet.framenumber), None)
        self._first.set()
        self.on_sample(sample)
