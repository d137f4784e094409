"""OptiTrack Motive over NatNet, through the ``natnet`` client library (``pip install nrd[natnet]``).

The library (pure Python) receives on its own threads and calls back there; each
frame is decoded on that thread (the receive time read at once, the daemon's clock
is thread-safe: ``time.monotonic``) and handed to the event loop with
``loop.call_soon_threadsafe`` (the state cache is not thread-safe).

NatNet rules used (NatNet SDK 3.x/4.x, what the library parses):

* Unicast: ``NatNetClient(server_ip_address, local_ip_address, command_port,
  use_multicast=False)``; ``connect()`` sends NAT_CONNECT and waits for the
  NAT_SERVERINFO answer; the rigid bodies' names come in NAT_MODELDEF
  (``request_modeldef``), frames in NAT_FRAMEOFDATA.  Multicast (Motive's default
  239.255.42.99:1511) with ``multicast: true``.
* Rigid body: ``id_num``, ``pos`` (m, Motive's frame), ``rot`` **x, y, z, w**,
  ``tracking_valid`` (params bit 0; NatNet >= 2.6).
* Timing (NatNet >= 3.0): ``suffix.timestamp`` (s since Motive started: the capture
  stamp) and the high-resolution clock ticks ``stamp_camera_mid_exposure`` and
  ``stamp_transmit``: the latency report is ``(transmit - mid_exposure) / f``.
  The library does not expose the clock frequency f (NAT_SERVERINFO's
  HighResClockFrequency), so f is measured from the frames themselves: ticks of
  mid-exposure against ``timestamp`` over >= 0.5 s (``clock_hz`` in the config
  overrides it).  Until then frames carry no latency report.

Server pinning (issue #25): the library reads its two UDP sockets (commands, data; the data socket joins the
multicast group with ``multicast: true``) and would decode a datagram from anyone.  Each socket here admits only
the server (:class:`ServerPin`): datagrams from the configured server's IP (``pose.address``), on the command socket
from its command port, the data port its NAT_SERVERINFO reports or Motive's default (command port + 1), on the
data socket from the first port of it that streams; any other sender's
datagrams are dropped undecoded and counted (``counters['foreign_dropped']``, the summary's ``mocap``), the first
from each address said in an event ``mocap_foreign_dropped``.  A host name that does not resolve pins the first
sender.
"""

from __future__ import annotations

import asyncio
import math
import socket
from dataclasses import dataclass, field
from typing import Any, Optional

from nrd.pose.mocap import MocapPoseSource, MocapSample, PoseSourceError

__all__ = ["NatNetPoseSource", "DEFAULT_PORT", "ServerPin", "parse_address", "resolve_ip", "server_data_port"]

#: Motive's NatNet command port
DEFAULT_PORT = 1510


def parse_address(address: str, default_port: int, what: str) -> tuple[str, int]:
    """``HOST[:PORT]`` -> (host, port); PoseSourceError naming the fix for anything else."""
    text = str(address or "").strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = text, str(default_port)
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise PoseSourceError(f"{what} address {address!r}: expected HOST or HOST:PORT, e.g. 192.168.1.10:{default_port}")
    return host, int(port)


def resolve_ip(host: str) -> Optional[str]:
    """The IPv4 address of ``host``, or None when it does not resolve (then the first sender is pinned)."""
    try:
        return socket.gethostbyname(host)
    except OSError:
        return None


@dataclass
class ServerPin:
    """Which sender is the motion-capture server on one socket; pure.  ``host``: the configured server's IP (None:
    the first sender's); ``ports``: the server's ports admitted on this socket (empty: the first that answers from
    ``host`` is pinned)."""

    host: Optional[str] = None
    ports: set = field(default_factory=set)
    dropped: int = 0
    dropped_by_addr: dict = field(default_factory=dict)  #: the first 16 addresses refused -> datagrams

    def admit(self, addr) -> bool:
        """True for the server's datagrams; False (counted) for anyone else's."""
        if self.host is None:
            self.host = addr[0]
        if addr[0] == self.host:
            if not self.ports:
                self.ports.add(int(addr[1]))
            if addr[1] in self.ports:
                return True
        self.dropped += 1
        if addr in self.dropped_by_addr or len(self.dropped_by_addr) < 16:
            self.dropped_by_addr[addr] = self.dropped_by_addr.get(addr, 0) + 1
        return False


#: NAT_SERVERINFO (message 1): 4 header bytes, application name 256, two versions 4 + 4, the high-resolution clock
#: frequency u64, then the data port u16 (NatNet >= 3)
_NAT_SERVERINFO = 1
_DATA_PORT_AT = 4 + 256 + 4 + 4 + 8


def server_data_port(data: bytes) -> Optional[int]:
    """The data port a NAT_SERVERINFO reports, or None (another message, or too short: NatNet < 3)."""
    if len(data) >= _DATA_PORT_AT + 2 and int.from_bytes(data[0:2], "little") == _NAT_SERVERINFO:
        return int.from_bytes(data[_DATA_PORT_AT:_DATA_PORT_AT + 2], "little") or None
    return None


def _pinned_client_class(natnet: Any, source: "NatNetPoseSource") -> type:
    """The library's client with its socket read replaced by one that asks ``source`` whom to admit first."""
    from natnet.packet_buffer import PacketBuffer

    class PinnedNatNetClient(natnet.NatNetClient):
        # the library's own name-mangled reader (NatNetClient.__process_socket), same signature
        def _NatNetClient__process_socket(self, in_socket, recv_buffer_size: int = 64 * 1024,
                                          send_keep_alive: bool = False) -> bool:
            if send_keep_alive:
                self.send_request(self.NAT_KEEPALIVE)
            try:
                data, addr = in_socket.recvfrom(recv_buffer_size)
            except (BlockingIOError, socket.timeout):
                return False
            if not data or not source._admit(in_socket, addr, data):
                return False
            self._NatNetClient__process_message(PacketBuffer(data))
            return True

    return PinnedNatNetClient


class NatNetPoseSource(MocapPoseSource):
    """Motive's rigid body ``body`` (its name, or its id as digits) as nrd poses (module docstring)."""

    name = "natnet"

    def __init__(self, sink: Any, clock: Any = None, *, address: str = f"127.0.0.1:{DEFAULT_PORT}",
                 local_address: str = "127.0.0.1", multicast: bool = False, connect_timeout_s: float = 3.0,
                 first_frame_timeout_s: float = 3.0, clock_hz: Optional[float] = None, **kw: Any) -> None:
        super().__init__(sink, clock, **kw)
        self.host, self.port = parse_address(address, DEFAULT_PORT, "NatNet")
        self.local_address = local_address
        self.multicast = bool(multicast)
        self.connect_timeout_s = float(connect_timeout_s)
        self.first_frame_timeout_s = float(first_frame_timeout_s)
        self.clock_hz = float(clock_hz) if clock_hz else None
        self._client = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._body_id: Optional[int] = int(self.body) if self.body.isdigit() else None
        self._bodies: dict[str, int] = {}
        self._described = asyncio.Event()
        self._first = asyncio.Event()
        self._tick0: Optional[tuple[float, int]] = None  # (timestamp s, mid-exposure ticks) of the first frame
        self._hz = self.clock_hz
        self.counters["foreign_dropped"] = 0  # datagrams from anyone but the server (module docstring)
        self._pins: dict[int, ServerPin] = {}  # per socket (its fileno): the server's address on it

    async def start(self) -> None:
        if self._client is not None:
            return  # started already (idempotent: the shell starts it early, the daemon's runner again)
        try:
            import natnet
        except ImportError:
            raise PoseSourceError("pose.source natnet needs the natnet client library: pip install 'nrd[natnet]'") \
                from None
        self._loop = asyncio.get_running_loop()
        self._server_ip = resolve_ip(self.host)
        client = _pinned_client_class(natnet, self)(server_ip_address=self.host, local_ip_address=self.local_address,
                                                    command_port=self.port, use_multicast=self.multicast)
        client.on_data_description_received_event.handlers.append(self._on_descriptions)
        client.on_data_frame_received_event.handlers.append(self._on_frame)
        try:
            await self._loop.run_in_executor(None, client.connect, self.connect_timeout_s)
        except TimeoutError:
            raise PoseSourceError(
                f"no NatNet server answered at {self.host}:{self.port} within {self.connect_timeout_s:g} s: is Motive "
                "streaming (Edit > Settings > Streaming: Broadcast Frame Data on, Transmission Type Unicast, Local "
                "Interface this network) and is the address right (--pose natnet:HOST[:PORT])?") from None
        except OSError as exc:
            raise PoseSourceError(f"NatNet at {self.host}:{self.port}: {exc} (check pose.address and "
                                  "pose.local_address)") from None
        self._client = client
        client.run_async()
        try:
            client.request_modeldef()
            await asyncio.wait_for(self._described.wait(), self.first_frame_timeout_s)
        except asyncio.TimeoutError:
            await self.stop()
            raise PoseSourceError(f"Motive at {self.host}:{self.port} sent no rigid-body descriptions within "
                                  f"{self.first_frame_timeout_s:g} s (NAT_MODELDEF)") from None
        if self._body_id is None:
            if self.body not in self._bodies:
                names = ", ".join(f"{n!r} (id {i})" for n, i in sorted(self._bodies.items())) or "none"
                await self.stop()
                raise PoseSourceError(f"Motive streams no rigid body named {self.body!r}; it streams {names}: set "
                                      "pose.body to one of them (or create and name the rigid body in Motive)")
            self._body_id = self._bodies[self.body]
        try:
            await asyncio.wait_for(self._first.wait(), self.first_frame_timeout_s)
        except asyncio.TimeoutError:
            await self.stop()
            raise PoseSourceError(f"no NatNet frame of rigid body {self.body!r} (id {self._body_id}) from "
                                  f"{self.host}:{self.port} within {self.first_frame_timeout_s:g} s: is the "
                                  "rigid body enabled and streamed (Motive: Streaming > Rigid Bodies on)?") from None

    async def stop(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            loop = asyncio.get_running_loop()
            await loop.run_in_executor(None, client.shutdown)

    # --- the library's threads -----------------------------------------------------------------------

    def _admit(self, sock: Any, addr, data: bytes = b"") -> bool:
        """The library's reader asks: is this datagram the server's (module docstring)?  The first socket read is
        the command socket (``connect`` waits on it): Motive answers from its command port and may stream from its
        data port (NAT_SERVERINFO's, and Motive's default, command port + 1); the data socket (multicast) pins the
        first port of the server that streams."""
        key = sock.fileno()
        pin = self._pins.get(key)
        if pin is None:
            pin = self._pins[key] = ServerPin(self._server_ip, set() if self._pins else {self.port, self.port + 1})
        if pin.admit(addr):
            data_port = server_data_port(data)
            if data_port is not None:
                pin.ports.add(data_port)
            return True
        self.counters["foreign_dropped"] += 1
        if pin.dropped_by_addr.get(addr) == 1 and self._loop is not None:
            self._loop.call_soon_threadsafe(self._foreign, addr, pin.host, sorted(pin.ports))
        return False

    def _foreign(self, addr, host, ports) -> None:
        self._event("mocap_foreign_dropped", self.clock.now(), sender=f"{addr[0]}:{addr[1]}",
                    server=f"{host}:{'/'.join(map(str, ports))}")

    def _on_descriptions(self, descs: Any) -> None:
        bodies = {str(rb.name): int(rb.id_num) for rb in getattr(descs, "rigid_bodies", ()) if rb.name is not None}
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self._set_bodies, bodies)

    def _set_bodies(self, bodies: dict) -> None:
        self._bodies = bodies
        self._described.set()

    def _on_frame(self, frame: Any) -> None:
        t_recv = self.clock.now()
        bid = self._body_id
        if bid is None or self._loop is None:
            return
        for rb in frame.rigid_bodies or ():
            if int(rb.id_num) == bid:
                break
        else:
            return
        sfx = frame.suffix
        stamp = float(sfx.timestamp)
        latency = self._latency_s(stamp, sfx.stamp_camera_mid_exposure, sfx.stamp_transmit)
        x, y, z, w = rb.rot
        sample = MocapSample(t_recv, stamp, tuple(rb.pos), (w, x, y, z), bool(rb.tracking_valid)
                             if rb.tracking_valid is not None else True, self.body, int(frame.prefix.frame_number),
                             latency)
        self._loop.call_soon_threadsafe(self._deliver, sample)

    def _latency_s(self, stamp: float, mid: Optional[int], transmit: Optional[int]) -> Optional[float]:
        if mid is None or transmit is None:
            return None
        if self._hz is None:
            if self._tick0 is None:
                self._tick0 = (stamp, int(mid))
                return None
            dt = stamp - self._tick0[0]
            if dt < 0.5:
                return None
            self._hz = (int(mid) - self._tick0[1]) / dt
            if not math.isfinite(self._hz) or self._hz <= 0.0:
                self._hz, self._tick0 = None, None
                return None
        return (int(transmit) - int(mid)) / self._hz

    def _deliver(self, sample: MocapSample) -> None:
        self._first.set()
        self.on_sample(sample)
