"""asyncio byte transports for MAVLink: UDP (udpin/udpout), serial (termios) and PTY.

All transports share one small interface (:class:`Transport`):

* ``await open()`` -- bind / open the device (errors of the *first* open raise
  ``OSError``: a wrong path or a busy port is a configuration error);
* ``send(data) -> bool`` -- never blocks: the bytes are written, queued, or
  dropped and counted (False) when the link is down or the queue is full; a
  ``send`` is never split across a drop, so frames are never torn by the queue;
* received bytes go to ``on_bytes(data, t_recv)`` or, without a callback, to the
  async iterator ``async for data, t_recv in transport``;
* ``close()`` (idempotent), ``counters`` (:class:`TransportCounters`), ``peer``;
* state changes are reported through ``on_event(TransportEvent)``.

``t_recv`` comes from the injected ``clock`` (default ``time.monotonic``, the only
place a clock is read), sampled right after the read returns.

UDP uses ``loop.create_datagram_endpoint`` with an unconnected socket: ``udpin``
binds HOST:PORT and replies to the address of the last datagram received (as
PX4's SITL offboard link expects of a companion on 14540) until the autopilot's
address is pinned, then only to it and drops every other sender's datagrams
(:mod:`nrd.link.peer_pin`); ``udpout`` sends to the fixed HOST:PORT and accepts
replies from anyone.

Serial opens the device with ``os.open`` (non-blocking, no controlling tty),
puts it in raw mode (``cfmakeraw`` flags: 8N1, no parity, no flow control, no
echo/canonical/signals, ``VMIN=1 VTIME=0``) at the requested termios rate and
reads in ``loop.add_reader`` callbacks (no polling).  A full output buffer is
drained by an ``add_writer`` callback.  When the device disappears (``EIO``,
``ENXIO``, ``ENODEV``, hang-up read of 0 bytes, ...) the fd is closed and reopened
with exponential backoff (:class:`ReopenPolicy`); every attempt is counted and
reported, nothing raises into the event loop.

``pty`` creates a pseudo-terminal pair, serves the master end and keeps one slave
fd open itself (so the master never sees a hang-up while the peer closes and
reopens ``slave_path``); the peer opens ``slave_path`` as a serial device.  A PTY
has no baud rate: it does not emulate a serial line's throughput.
"""

from __future__ import annotations

import asyncio
import errno
import logging
import os
import socket
import termios
import time
from dataclasses import asdict, dataclass
from typing import Callable, Optional, Union

from nrd.core.config import bounded, check_ranges

from .connection import ConnectionSpec, parse_connection
from .peer_pin import CANDIDATE, DROP, PeerPin

__all__ = [
    "Transport",
    "UdpTransport",
    "SerialTransport",
    "PtyTransport",
    "TransportCounters",
    "TransportEvent",
    "ReopenPolicy",
    "make_transport",
    "configure_raw",
    "termios_speed",
]

log = logging.getLogger(__name__)

Clock = Callable[[], float]
OnBytes = Callable[[bytes, float], None]
OnEvent = Callable[["TransportEvent"], None]

_READ_SIZE = 65536


@dataclass(frozen=True)
class ReopenPolicy:
    """Backoff of serial reopen attempts: ``delay(k) = min(max_s, initial_s * factor**(k-1))``."""

    initial_s: float = bounded(0.1, 0.0, 60.0, lo_open=True, unit="s")
    factor: float = bounded(2.0, 1.0, 10.0)
    max_s: float = bounded(2.0, 0.0, 600.0, lo_open=True, unit="s")
    max_attempts: int = bounded(0, 0, 1_000_000, doc="0 = retry forever")

    def __post_init__(self) -> None:
        check_ranges(self)

    def delay(self, attempt: int) -> float:
        """Wait before reopen attempt ``attempt`` (1, 2, ...)."""
        return min(self.max_s, self.initial_s * self.factor ** (attempt - 1))


@dataclass
class TransportCounters:
    rx_bytes: int = 0
    rx_chunks: int = 0
    rx_dropped_chunks: int = 0  #: iterator mode: chunks dropped because nobody consumed them
    tx_bytes: int = 0  #: bytes handed to the OS
    tx_chunks: int = 0  #: send() calls accepted
    tx_dropped_chunks: int = 0  #: send() calls refused (link down, no peer yet, queue full)
    tx_dropped_bytes: int = 0
    errors: int = 0  #: OS errors that did not close the link (e.g. ICMP errors on UDP)
    callback_errors: int = 0  #: exceptions raised by on_bytes/on_event (logged, swallowed)
    lost: int = 0  #: times the device disappeared
    reopen_attempts: int = 0
    reopens: int = 0  #: successful reopens
    peer_changes: int = 0  #: udpin: the reply address changed
    rx_foreign_dropped: int = 0  #: udpin: datagrams from an address other than the pinned autopilot's, never parsed
    rx_foreign_dropped_bytes: int = 0
    peer_repins: int = 0  #: udpin: the pin moved to a new address (the autopilot silent, then its HEARTBEAT there)

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class TransportEvent:
    """``kind``: opened, peer, pinned, repinned, foreign_dropped, lost, reopen_failed, reopened, gave_up, closed."""

    kind: str
    detail: str
    t: float
    attempt: int = 0


def termios_speed(baud: int) -> int:
    """termios speed constant ``B<baud>``; ValueError when this platform lacks it."""
    const = getattr(termios, f"B{baud}", None)
    if const is None:
        raise ValueError(f"baud {baud} is not supported by this platform's termios")
    return const


def configure_raw(fd: int, baud: Optional[int]) -> None:
    """Raw 8N1 mode (the flags of cfmakeraw), no flow control, at ``baud`` (None: keep the speed)."""
    iflag, oflag, cflag, lflag, ispeed, ospeed, cc = termios.tcgetattr(fd)
    iflag &= ~(
        termios.IGNBRK | termios.BRKINT | termios.PARMRK | termios.ISTRIP | termios.INLCR
        | termios.IGNCR | termios.ICRNL | termios.IXON | termios.IXOFF | termios.IXANY | termios.INPCK
    )
    oflag &= ~termios.OPOST
    lflag &= ~(termios.ECHO | termios.ECHONL | termios.ICANON | termios.ISIG | termios.IEXTEN)
    cflag &= ~(termios.CSIZE | termios.PARENB | termios.CSTOPB | getattr(termios, "CRTSCTS", 0))
    cflag |= termios.CS8 | termios.CREAD | termios.CLOCAL
    if baud is not None:
        ispeed = ospeed = termios_speed(baud)
    cc = list(cc)
    cc[termios.VMIN] = 1
    cc[termios.VTIME] = 0
    termios.tcsetattr(fd, termios.TCSANOW, [iflag, oflag, cflag, lflag, ispeed, ospeed, cc])


class Transport:
    """Common part: callbacks, counters, events, iterator mode."""

    kind = "?"
    #: True when every chunk holds whole MAVLink frames (UDP): feed it with ``MavCodec.feed(data, datagram=True)``.
    datagram = False

    def __init__(
        self,
        on_bytes: Optional[OnBytes] = None,
        *,
        clock: Clock = time.monotonic,
        on_event: Optional[OnEvent] = None,
        rx_queue: int = 1024,
        tx_buffer_limit: int = 256 * 1024,
    ) -> None:
        self._on_bytes = on_bytes
        self._on_event = on_event
        self._clock = clock
        self.counters = TransportCounters()
        self.tx_buffer_limit = int(tx_buffer_limit)
        self._queue: Optional[asyncio.Queue] = asyncio.Queue(maxsize=rx_queue) if on_bytes is None else None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._closed = False
        self.events: list[TransportEvent] = []  # last few events, for diagnostics
        self._max_events = 64

    # -- to override
    async def open(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    def send(self, data: bytes) -> bool:  # pragma: no cover - interface
        raise NotImplementedError

    def send_to(self, data: bytes, addr) -> bool:
        """``data`` to ``addr`` where the link has addresses (udpin); elsewhere its one peer: :meth:`send`."""
        return self.send(data)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._close_impl()
        if self._queue is not None:
            try:
                self._queue.put_nowait(None)
            except asyncio.QueueFull:
                self._queue.get_nowait()
                self._queue.put_nowait(None)
        self._event("closed", "")

    def _close_impl(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError

    @property
    def peer(self) -> Optional[tuple]:
        return None

    @property
    def is_open(self) -> bool:
        raise NotImplementedError  # pragma: no cover

    @property
    def closed(self) -> bool:
        return self._closed

    # -- shared helpers
    def _event(self, kind: str, detail: str, attempt: int = 0) -> None:
        ev = TransportEvent(kind, detail, self._clock(), attempt)
        self.events.append(ev)
        if len(self.events) > self._max_events:
            del self.events[0]
        if self._on_event is not None:
            try:
                self._on_event(ev)
            except Exception:  # noqa: BLE001 - never into the event loop
                self.counters.callback_errors += 1
                log.exception("%s transport: on_event callback failed", self.kind)

    def _received(self, data: bytes) -> None:
        t = self._clock()
        c = self.counters
        c.rx_bytes += len(data)
        c.rx_chunks += 1
        if self._on_bytes is not None:
            try:
                self._on_bytes(data, t)
            except Exception:  # noqa: BLE001 - never into the event loop
                c.callback_errors += 1
                log.exception("%s transport: on_bytes callback failed", self.kind)
        elif not self._closed:
            q = self._queue
            if q.full():
                q.get_nowait()
                c.rx_dropped_chunks += 1
            q.put_nowait((data, t))

    def _drop(self, data: bytes) -> bool:
        self.counters.tx_dropped_chunks += 1
        self.counters.tx_dropped_bytes += len(data)
        return False

    def __aiter__(self):
        if self._queue is None:
            raise TypeError("this transport delivers to its on_bytes callback; it has no iterator")
        return self

    async def __anext__(self) -> tuple[bytes, float]:
        item = await self._queue.get()
        if item is None:
            self._queue.put_nowait(None)  # keep later iterators finished as well
            raise StopAsyncIteration
        return item

    async def __aenter__(self):
        await self.open()
        return self

    async def __aexit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------- UDP
class _UdpProtocol(asyncio.DatagramProtocol):
    def __init__(self, owner: "UdpTransport") -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr) -> None:
        try:
            self.owner._datagram(data, addr)
        except Exception:  # noqa: BLE001
            self.owner.counters.callback_errors += 1
            log.exception("udp transport: datagram handling failed")

    def error_received(self, exc: Exception) -> None:
        self.owner.counters.errors += 1
        log.debug("udp transport: %s", exc)

    def connection_lost(self, exc: Optional[Exception]) -> None:
        if exc is not None:
            self.owner.counters.errors += 1


class UdpTransport(Transport):
    """``udpin`` (bind, reply to the autopilot) or ``udpout`` (send to a fixed peer).

    udpin's peer (:class:`nrd.link.peer_pin.PeerPin`, issue #25 row 1): until :meth:`pin_peer` is called it
    follows the last sender (PX4 SITL talks first); the session's shell pins it to the address the autopilot's
    frames come from (``pin_peer(last_addr)``, again on every such datagram: the autopilot heard).  From then on a
    datagram from any other address is dropped before anyone parses it and counted (``rx_foreign_dropped``; an
    event ``foreign_dropped`` for each of the first 16 such addresses), and never takes the replies (a fuzzer or a
    forger with the autopilot's ids used to get every setpoint).  Only when the autopilot has been silent for
    ``pin_silence_s`` is another address's datagram delivered as a *candidate* (``candidate`` True while it is
    delivered, and only with ``accept_candidates``): the shell parses it without applying it, and if it holds the
    autopilot's HEARTBEAT calls ``pin_peer(addr, heartbeat=True)`` (the pin moves: event ``repinned``, counted in
    ``peer_repins``), else :meth:`refuse`.  Each change of the peer is an event (``peer``), counted in
    ``peer_changes``.
    """

    datagram = True

    def __init__(self, mode: str, host: str, port: int, on_bytes: Optional[OnBytes] = None, *, local_port: int = 0,
                 pin_silence_s: float = 3.0, accept_candidates: bool = False, **kw) -> None:
        if mode not in ("udpin", "udpout"):
            raise ValueError(f"mode must be 'udpin' or 'udpout', got {mode!r}")
        super().__init__(on_bytes, **kw)
        self.pin = PeerPin(float(pin_silence_s))  #: udpin: which address is the autopilot (nrd.link.peer_pin)
        self.accept_candidates = bool(accept_candidates)
        self.candidate = False  #: the datagram being delivered is a re-pin candidate (class docstring)
        #: udpin: called with (data, addr, t) for every datagram refused unread (diagnostics only; bound its work)
        self.on_refused: Optional[Callable[[bytes, tuple, float], None]] = None
        self.kind = mode
        self.host = host
        self.port = port
        self.local_port = local_port
        self._transport: Optional[asyncio.DatagramTransport] = None
        self._peer: Optional[tuple] = None
        self._pinned = False
        self.last_addr: Optional[tuple] = None  #: address of the datagram being delivered (udpin)

    async def open(self) -> None:
        if self._transport is not None or self._closed:
            raise RuntimeError("transport already opened" if self._transport else "transport is closed")
        loop = asyncio.get_running_loop()
        self._loop = loop
        spec = f"{self.kind}:{self.host}:{self.port}"
        try:
            if self.kind == "udpin":
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), local_addr=(self.host, self.port), family=socket.AF_INET
                )
            else:
                infos = await loop.getaddrinfo(self.host, self.port, family=socket.AF_INET, type=socket.SOCK_DGRAM)
                if not infos:
                    raise OSError(f"cannot resolve {self.host!r}")
                self._peer = infos[0][4]
                transport, _ = await loop.create_datagram_endpoint(
                    lambda: _UdpProtocol(self), local_addr=("0.0.0.0", self.local_port), family=socket.AF_INET
                )
        except OSError as exc:
            inbound = self.kind == "udpin" or isinstance(exc, socket.gaierror)
            raise _bind_error(exc, spec, self.host if inbound else "0.0.0.0",
                              self.port if self.kind == "udpin" else self.local_port) from None
        self._transport = transport
        self._event("opened", f"{self.kind} local {self.local_address}")

    @property
    def local_address(self) -> Optional[tuple]:
        """(host, port) the socket is bound to (the ephemeral port when PORT was 0)."""
        return self._transport.get_extra_info("sockname") if self._transport is not None else None

    @property
    def peer(self) -> Optional[tuple]:
        """udpin: address of the last datagram received; udpout: the fixed destination."""
        return self._peer

    @property
    def is_open(self) -> bool:
        return self._transport is not None and not self._closed

    def _datagram(self, data: bytes, addr) -> None:
        self.last_addr = addr
        if self.kind != "udpin":
            self._received(data)
            return
        verdict = self.pin.classify(addr, self._clock())
        if verdict == DROP or (verdict == CANDIDATE and not self.accept_candidates):
            self.refuse(addr, data)
            return
        if addr != self._peer and not self._pinned:
            self._set_peer(addr)
        self.candidate = verdict == CANDIDATE
        try:
            self._received(data)
        finally:
            self.candidate = False

    def refuse(self, addr, data: bytes) -> None:
        """udpin: a datagram from ``addr`` that is not the pinned autopilot's: counted, never used (class docstring)."""
        pin = self.pin
        first = addr not in pin.dropped_by_addr and len(pin.dropped_by_addr) < 16
        pin.refuse(addr, self._clock(), len(data))
        self.counters.rx_foreign_dropped += 1
        self.counters.rx_foreign_dropped_bytes += len(data)
        if self.on_refused is not None:
            try:
                self.on_refused(data, addr, self._clock())
            except Exception:  # noqa: BLE001 - never into the event loop
                self.counters.callback_errors += 1
                log.exception("udp transport: on_refused callback failed")
        if first:
            peer = self._peer
            self._event("foreign_dropped", f"{addr[0]}:{addr[1]} (not the autopilot at {peer[0]}:{peer[1]}): its "
                                           "datagrams are dropped unread")

    def _set_peer(self, addr) -> None:
        if self._peer is not None:
            self.counters.peer_changes += 1
        self._peer = addr
        self._event("peer", f"{addr[0]}:{addr[1]}")

    def pin_peer(self, addr, heartbeat: bool = False) -> Optional[str]:
        """udpin: a datagram from ``addr`` held the autopilot's frames (``heartbeat``: its HEARTBEAT): pin it the
        first time, keep it (the autopilot heard), or move the pin after silence; ``"pinned"``, ``"repinned"`` or
        None (nrd.link.peer_pin.PeerPin.heard; class docstring)."""
        if self.kind != "udpin" or addr is None:
            return None
        t = self._clock()
        silent_s = t - self.pin.t_heard
        change = self.pin.heard(addr, t, heartbeat)
        if change is None:
            return None
        self._pinned = True
        if addr != self._peer:
            self._set_peer(addr)
        if change == "repinned":
            self.counters.peer_repins += 1
            self._event("repinned", f"{addr[0]}:{addr[1]}: the autopilot's HEARTBEAT from a new address after "
                                    f"{silent_s:.1f} s of silence (> {self.pin.silence_s:g} s)")
        else:
            self._event("pinned", f"{addr[0]}:{addr[1]}: the autopilot's address; other senders are dropped")
        return change

    def send(self, data: bytes) -> bool:
        tr = self._transport
        if tr is None or self._closed or self._peer is None or tr.is_closing():
            return self._drop(data)
        if tr.get_write_buffer_size() + len(data) > self.tx_buffer_limit:
            return self._drop(data)
        try:
            tr.sendto(data, self._peer)
        except OSError as exc:  # pragma: no cover - sendto queues instead of raising on EAGAIN
            self.counters.errors += 1
            log.debug("udp send failed: %s", exc)
            return self._drop(data)
        self.counters.tx_chunks += 1
        self.counters.tx_bytes += len(data)
        return True

    def send_to(self, data: bytes, addr) -> bool:
        """udpin: ``data`` to ``addr`` (not the peer; ``nrd kill`` answers every claimant); udpout: :meth:`send`."""
        tr = self._transport
        if self.kind != "udpin":
            return self.send(data)
        if tr is None or self._closed or addr is None or tr.is_closing():
            return self._drop(data)
        try:
            tr.sendto(data, addr)
        except OSError:  # pragma: no cover - sendto queues instead of raising on EAGAIN
            self.counters.errors += 1
            return self._drop(data)
        self.counters.tx_chunks += 1
        self.counters.tx_bytes += len(data)
        return True

    def _close_impl(self) -> None:
        if self._transport is not None:
            self._transport.close()


# ---------------------------------------------------------------------- fd based
class _FdTransport(Transport):
    """Non-blocking fd with add_reader/add_writer and a bounded output queue."""

    def __init__(self, on_bytes: Optional[OnBytes] = None, **kw) -> None:
        super().__init__(on_bytes, **kw)
        self._fd: Optional[int] = None
        self._txbuf = bytearray()
        self._writing = False

    @property
    def is_open(self) -> bool:
        return self._fd is not None and not self._closed

    @property
    def fd(self) -> Optional[int]:
        return self._fd

    def _attach(self, fd: int) -> None:
        self._fd = fd
        self._loop.add_reader(fd, self._on_readable)

    def _detach(self) -> None:
        fd, self._fd = self._fd, None
        if fd is None:
            return
        loop = self._loop
        loop.remove_reader(fd)
        if self._writing:
            loop.remove_writer(fd)
            self._writing = False
        if self._txbuf:
            # a partly written frame cannot be completed on a new connection
            self.counters.tx_dropped_bytes += len(self._txbuf)
            self._txbuf.clear()
        try:
            os.close(fd)
        except OSError:
            pass

    def _on_readable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            data = os.read(fd, _READ_SIZE)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:  # EIO/ENXIO/ENODEV...: the device is gone
            self._failed(exc)
            return
        if not data:
            self._failed(OSError(errno.EIO, "end of file (hang-up)"))
            return
        self._received(data)

    def send(self, data: bytes) -> bool:
        fd = self._fd
        if fd is None or self._closed:
            return self._drop(data)
        n = len(data)
        if self._txbuf:
            if len(self._txbuf) + n > self.tx_buffer_limit:
                return self._drop(data)
            self._txbuf += data
            self.counters.tx_chunks += 1
            return True
        try:
            written = os.write(fd, data)
        except (BlockingIOError, InterruptedError):
            written = 0
        except OSError as exc:
            self._drop(data)
            self._failed(exc)
            return False
        self.counters.tx_chunks += 1
        self.counters.tx_bytes += written
        if written < n:
            if n - written > self.tx_buffer_limit:  # pragma: no cover - only for sends larger than the limit
                self.counters.tx_dropped_bytes += n - written
                return True
            self._txbuf += memoryview(data)[written:]
            self._loop.add_writer(fd, self._on_writable)
            self._writing = True
        return True

    def _on_writable(self) -> None:
        fd = self._fd
        if fd is None:
            return
        try:
            written = os.write(fd, self._txbuf)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            self._failed(exc)
            return
        self.counters.tx_bytes += written
        del self._txbuf[:written]
        if not self._txbuf:
            self._loop.remove_writer(fd)
            self._writing = False

    def _failed(self, exc: BaseException) -> None:
        """The fd broke: subclasses reopen or give up."""
        self.counters.errors += 1
        log.warning("%s transport: %s", self.kind, exc)
        self._detach()

    @property
    def tx_queued(self) -> int:
        """Bytes waiting for the fd to accept them."""
        return len(self._txbuf)


class LinkOpenError(OSError):
    """A refused bind or open, said in one line naming the link and the fix (its errno kept; ``str`` is the line
    alone, without "[Errno N]")."""

    def __str__(self) -> str:
        return self.strerror or super().__str__()


_LINK_ERRORS: dict = {}


def _link_error(err: int, msg: str) -> OSError:
    """A :class:`LinkOpenError` that is also the OSError subclass of ``err`` (FileNotFoundError for ENOENT, ...)."""
    base = type(OSError(err, msg))
    cls = _LINK_ERRORS.get(base)
    if cls is None:
        cls = _LINK_ERRORS[base] = (LinkOpenError if base is OSError
                                     else type("LinkOpenError", (LinkOpenError, base), {}))
    return cls(err, msg)


def _bind_error(exc: OSError, spec: str, host: str, port: int) -> OSError:
    """A refused bind as one line naming the link, the cause and the fix (issue #25 rows 13, 15;
    :mod:`nrd.link.port_owner`): the holder of a busy port, an address of another host, a name that does not
    resolve, a privileged port.  The errno is kept."""
    from . import port_owner

    if isinstance(exc, socket.gaierror):
        return _link_error(errno.EADDRNOTAVAIL, f"{spec}: cannot resolve the host name {host!r} ({exc.strerror}); "
                                                "give an IP address (udpin:0.0.0.0:PORT listens on every interface, "
                                                "udpout:IP:PORT sends to one autopilot) or fix the name")
    if exc.errno == errno.EADDRINUSE:
        try:
            ip = socket.gethostbyname(host)
        except OSError:
            ip = host
        holders, sockets, unreadable = port_owner.udp_port_holders(ip, port)
        return _link_error(exc.errno, port_owner.port_busy_message(spec, port, holders, sockets, unreadable))
    if exc.errno == errno.EADDRNOTAVAIL:
        return _link_error(exc.errno, port_owner.not_local_message(spec, host))
    if exc.errno == errno.EACCES and 0 < port < 1024:
        return _link_error(exc.errno, f"{spec}: port {port} is privileged (below 1024) and needs root; use a port of "
                                  "1024 or more (PX4 SITL's offboard port is 14540)")
    return _link_error(exc.errno, f"{spec}: cannot bind {host}:{port} ({exc.strerror or exc})")


def _device_error(exc: OSError, device: str) -> OSError:
    """A refused open of a serial device as one line naming the device and the fix (issue #25 rows 13, 15)."""
    from . import port_owner

    if exc.errno == errno.ENOENT:
        msg = (f"{device}: no such serial device; check the name (ls /dev/serial/by-id/ lists the plugged-in ones) "
               "and the cable")
    elif exc.errno == errno.EACCES:
        msg = (f"{device}: permission denied; add this user to the device's group (ls -l {device}; usually dialout: "
               "sudo usermod -aG dialout $USER, then log in again)")
    elif exc.errno == errno.EBUSY:  # TIOCEXCL set by the program that has it open
        holders, unreadable = port_owner.device_holders(device, os.getpid(), skip_pty_creator=False)
        msg = port_owner.device_busy_message(device, holders, unreadable, "in exclusive mode, TIOCEXCL")
    else:
        msg = f"{device}: cannot open the serial device ({exc.strerror or exc})"
    return _link_error(exc.errno, msg)


def _exclusive(fd: int, device: str, check_holders: bool = True) -> None:
    """One program per serial port: an advisory ``flock`` (what pyserial's ``exclusive=True`` takes, so MAVProxy
    and friends see it too), no other process with the device open (/proc, :func:`nrd.link.port_owner.device_holders`:
    ``cat``, ``screen`` or a GCS take no lock, and root passes TIOCEXCL) and TIOCEXCL (the kernel then refuses
    further opens, except to root).  A held port closes ``fd`` and raises EBUSY naming the holders.  The /proc walk
    (a few ms per hundred processes) is skipped by a reopen in flight (``check_holders`` False): it runs on the
    event loop, and the flock still holds."""
    import fcntl

    from . import port_owner

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        holders, unreadable = port_owner.device_holders(device, skip_pty_creator=False)
        raise _link_error(errno.EBUSY, port_owner.device_busy_message(device, holders, unreadable,
                                                                        "an exclusive lock")) from None
    holders, unreadable = port_owner.device_holders(device, os.getpid()) if check_holders and os.isatty(fd) \
        else ([], 0)
    if holders:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)
        raise _link_error(errno.EBUSY, port_owner.device_busy_message(device, holders, unreadable))
    if 136 <= os.major(os.fstat(fd).st_rdev) <= 143:
        return  # a PTY slave (sitl_mock's, tests'): its master side may have to reopen it; the flock is enough
    try:
        fcntl.ioctl(fd, termios.TIOCEXCL)
    except OSError:
        pass  # not a tty that supports it: the flock still holds


class SerialTransport(_FdTransport):
    """A serial device (``/dev/ttyAMA0:921600``) or a PTY slave; reopened with backoff if it disappears."""

    kind = "serial"

    def __init__(self, device: str, baud: int, on_bytes: Optional[OnBytes] = None, *, reopen: ReopenPolicy = ReopenPolicy(), **kw) -> None:
        super().__init__(on_bytes, **kw)
        termios_speed(baud)  # fail early on an unsupported rate
        self.device = device
        self.baud = baud
        self.reopen = reopen
        self._reopen_task: Optional[asyncio.Task] = None

    @property
    def peer(self) -> Optional[tuple]:
        return (self.device, self.baud)

    def _open_fd(self, check_holders: bool = True) -> int:
        try:
            fd = os.open(self.device, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK | os.O_CLOEXEC)
        except OSError as exc:
            raise _device_error(exc, self.device) from None
        _exclusive(fd, self.device, check_holders)
        try:
            configure_raw(fd, self.baud)
        except (termios.error, ValueError) as exc:
            os.close(fd)
            err = exc.args[0] if isinstance(exc, termios.error) and exc.args else errno.ENOTTY
            if err == errno.ENOTTY:
                raise _link_error(err, f"{self.device}: not a serial port (a tty), cannot set raw mode at {self.baud} "
                                   "baud; give the autopilot's serial device, e.g. /dev/ttyAMA0:921600 or "
                                   "/dev/serial/by-id/...:57600") from None
            raise OSError(err, f"{self.device}: cannot set raw mode at {self.baud} baud ({exc})") from None
        return fd

    async def open(self) -> None:
        if self._fd is not None or self._closed:
            raise RuntimeError("transport already opened" if self._fd is not None else "transport is closed")
        self._loop = asyncio.get_running_loop()
        self._attach(self._open_fd())
        self._event("opened", f"{self.device} at {self.baud} baud")

    def _failed(self, exc: BaseException) -> None:
        super()._failed(exc)
        if self._closed:
            return
        self.counters.lost += 1
        self._event("lost", f"{self.device}: {exc}")
        if self._reopen_task is None or self._reopen_task.done():
            self._reopen_task = self._loop.create_task(self._reopen_loop())

    async def _reopen_loop(self) -> None:
        attempt = 0
        try:
            while not self._closed:
                attempt += 1
                if self.reopen.max_attempts and attempt > self.reopen.max_attempts:
                    self._event("gave_up", f"{self.device}: {attempt - 1} reopen attempts failed", attempt - 1)
                    return
                await asyncio.sleep(self.reopen.delay(attempt))
                if self._closed:
                    return
                self.counters.reopen_attempts += 1
                try:
                    fd = self._open_fd(check_holders=False)
                except OSError as exc:
                    self._event("reopen_failed", f"{self.device}: {exc.strerror or exc}", attempt)
                    continue
                self._attach(fd)
                self.counters.reopens += 1
                self._event("reopened", f"{self.device} after {attempt} attempt(s)", attempt)
                return
        except asyncio.CancelledError:
            return
        except Exception:  # noqa: BLE001 - never into the event loop
            self.counters.callback_errors += 1
            log.exception("serial transport: reopen loop failed")

    def _close_impl(self) -> None:
        if self._reopen_task is not None and not self._reopen_task.done():
            self._reopen_task.cancel()
        if self._loop is not None:
            self._detach()


class PtyTransport(_FdTransport):
    """Master end of a new pseudo-terminal; the peer opens :attr:`slave_path` (raw mode)."""

    kind = "pty"

    def __init__(self, on_bytes: Optional[OnBytes] = None, **kw) -> None:
        super().__init__(on_bytes, **kw)
        self._slave_fd: Optional[int] = None
        self.slave_path: Optional[str] = None

    @property
    def peer(self) -> Optional[tuple]:
        return (self.slave_path,) if self.slave_path else None

    async def open(self) -> None:
        if self._fd is not None or self._closed:
            raise RuntimeError("transport already opened" if self._fd is not None else "transport is closed")
        self._loop = asyncio.get_running_loop()
        master, slave = os.openpty()
        try:
            configure_raw(slave, None)  # the line discipline (echo, canonical mode) lives on the slave side
            os.set_blocking(master, False)
            os.set_inheritable(master, False)
            os.set_inheritable(slave, False)
            self.slave_path = os.ttyname(slave)
        except Exception:
            os.close(master)
            os.close(slave)
            raise
        self._slave_fd = slave
        self._attach(master)
        self._event("opened", f"pty slave {self.slave_path}")

    def _failed(self, exc: BaseException) -> None:
        super()._failed(exc)  # cannot happen while the slave fd is held; the link stays down
        if not self._closed:
            self.counters.lost += 1
            self._event("lost", f"pty: {exc}")

    def _close_impl(self) -> None:
        if self._loop is not None:
            self._detach()
        if self._slave_fd is not None:
            try:
                os.close(self._slave_fd)
            except OSError:
                pass
            self._slave_fd = None


def make_transport(
    spec: Union[ConnectionSpec, str],
    on_bytes: Optional[OnBytes] = None,
    *,
    clock: Clock = time.monotonic,
    on_event: Optional[OnEvent] = None,
    reopen: ReopenPolicy = ReopenPolicy(),
    **kw,
) -> Transport:
    """The (unopened) transport for a connection string or :class:`ConnectionSpec`."""
    if isinstance(spec, str):
        spec = parse_connection(spec)
    if spec.kind in ("udpin", "udpout"):
        return UdpTransport(spec.kind, spec.host, spec.port, on_bytes, clock=clock, on_event=on_event, **kw)
    kw.pop("pin_silence_s", None)
    kw.pop("accept_candidates", None)
    if spec.kind == "serial":
        return SerialTransport(spec.device, spec.baud, on_bytes, clock=clock, on_event=on_event, reopen=reopen, **kw)
    return PtyTransport(on_bytes, clock=clock, on_event=on_event, **kw)
