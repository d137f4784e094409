"""The doctor's shell: open the link, ask PX4 for the parameters, measure the link, close everything.

Read-only: what goes out is the session's own HEARTBEAT, TIMESYNC and SET_MESSAGE_INTERVAL (MAV_CMD 511)
and PARAM_REQUEST_READ, nothing that arms or commands.  The checks themselves are pure
(:mod:`nrd.doctor.checks`).

* :func:`probe`: ``nrd doctor`` -- the HEARTBEAT, every parameter of :data:`nrd.doctor.checks.PARAMS`
  (PARAM_REQUEST_READ re-asked every 0.5 s until a PARAM_VALUE or PARAM_ERROR answers), then the achieved
  stream rates over a window after the stream requests settled, the TIMESYNC round trips and the
  autopilot's sequence-number gaps over every frame it sent, decoded by nrd or not (:class:`LinkMeter`, wrapped
  around the session's ``on_bytes``; :mod:`nrd.doctor.seqcount`).
* :func:`preflight_doctor`: the parameter checks only, on an open session (``nrd fly``), ticking it while
  it waits; :func:`preflight_problem`: the same, synchronously on what a state cache already holds
  (``nrd serve``, whose idle loop asks with a :class:`ParamReader`).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any, Iterable, Optional

from nrd.doctor.checks import PARAMS, FAIL, LinkReport, VehicleSnapshot, failures, param_checks

__all__ = ["DoctorError", "ParamReader", "LinkMeter", "probe", "preflight_doctor", "preflight_problem",
           "snapshot", "TICK_S", "PARAM_RETRY_S"]

#: the session is ticked at 50 Hz while the doctor waits
TICK_S = 0.02
#: a PARAM_REQUEST_READ not answered is asked again after this long
PARAM_RETRY_S = 0.5


class DoctorError(ValueError):
    """A user-facing error of the doctor (no HEARTBEAT, the embedded mock died): one line, exit 2."""


def _name(raw) -> str:
    return (raw.decode("ascii", "replace") if isinstance(raw, (bytes, bytearray)) else str(raw)).rstrip("\x00")


class ParamReader:
    """PARAM_REQUEST_READ of ``names`` (param_index -1, by name), re-asked every ``retry_s`` while unanswered;
    after ``give_up_s`` of asking, a name is no longer asked (it reads as absent)."""

    def __init__(self, names: Iterable[str] = PARAMS, retry_s: float = PARAM_RETRY_S, give_up_s: float = 10.0):
        self.names = tuple(names)
        self.retry_s = float(retry_s)
        self.give_up_s = float(give_up_s)
        self._t_last = -float("inf")
        self._t_first: Optional[float] = None
        self.errors: set = set()  #: names PX4 answered with PARAM_ERROR (it does not have them)

    def missing(self, params) -> list:
        return [n for n in self.names if n not in params and n not in self.errors]

    def tick(self, t: float, session: Any, state: Any) -> None:
        params = getattr(state, "params", None)
        if state.target is None or params is None:
            return
        todo = self.missing(params)
        if self._t_first is None:
            self._t_first = t
        if not todo or t - self._t_last < self.retry_s or t - self._t_first > self.give_up_s:
            return
        self._t_last = t
        for name in todo:
            session.send("PARAM_REQUEST_READ", param_id=name.encode(), param_index=-1)

    def values(self, params) -> dict:
        """name -> value as PX4 sent it, None for one it does not have (or never answered)."""
        return {n: params.get(n) for n in self.names}


class LinkMeter:
    """Everything the target autopilot sends, seen through the session: (t, name, seq) per decoded message, the
    TIMESYNC round trips (each new ``session.timesync.last``) and PARAM_ERROR names; with ``scan``, also every
    frame's header from the raw bytes, decoded by nrd or not (:class:`nrd.doctor.seqcount.FrameScanner`), for
    the loss count (:meth:`loss`).

    It replaces the session's ``on_bytes`` by a wrapper (the transport's callback looks it up per datagram),
    so nothing in nrd.link changes; :meth:`detach` puts the original back."""

    def __init__(self, session: Any, state: Any, reader: Optional[ParamReader] = None, scan: bool = False) -> None:
        from nrd.doctor.seqcount import FrameScanner

        self.session, self.state, self.reader = session, state, reader
        self.frames: list = []  # (t, name, seq)
        self.headers: list = []  # FrameHeader of every frame on the link (scan)
        self.rtts: list = []  # (t, rtt_s)
        self._scanner = FrameScanner() if scan else None
        self._last_sample = session.timesync.last
        self._orig = session.on_bytes
        session.on_bytes = self._on_bytes

    def detach(self) -> None:
        if self.session.__dict__.get("on_bytes") == self._on_bytes:
            del self.session.on_bytes

    def _on_bytes(self, data: bytes, t_recv: float, datagram: bool = False) -> list:
        if self._scanner is not None:
            self.headers += self._scanner.feed(data, datagram=datagram)
        msgs = self._orig(data, t_recv, datagram=datagram)
        target = self.state.target
        for m in msgs:
            if target is None or (m.get_srcSystem(), m.get_srcComponent()) != target:
                continue
            kind = m.get_type()
            self.frames.append((t_recv, kind, m.get_seq()))
            if kind == "PARAM_ERROR" and self.reader is not None:
                self.reader.errors.add(_name(m.param_id))
        last = self.session.timesync.last
        if last is not None and last is not self._last_sample:
            self._last_sample = last
            if last.rtt_s >= 0.0:
                self.rtts.append((t_recv, last.rtt_s))
        return msgs

    def counts(self, t0: float, t1: float) -> dict:
        out: dict = {}
        for t, kind, _ in self.frames:
            if t0 <= t < t1:
                out[kind] = out.get(kind, 0) + 1
        return out

    def loss(self, sysid: int) -> tuple:
        """(received, lost, undecoded) over every frame system ``sysid`` sent (each of its components by its own
        sequence numbers: :func:`nrd.doctor.seqcount.count_frames`); undecoded: those of ids nrd's dialect lacks."""
        from nrd.doctor.seqcount import count_frames

        mine = [h for h in self.headers if h.sysid == sysid]
        received, lost = count_frames(((h.sysid, h.compid), h.seq, h.verified) for h in mine)
        return received, lost, sum(1 for h in mine if not h.verified)


def snapshot(state: Any, t: float, rc_timeout_s: float) -> VehicleSnapshot:
    """The vehicle as the state cache holds it at ``t``."""
    hb = state.heartbeat
    rc = state.rc_channels
    values = getattr(rc, "channels_us", None) if rc is not None else None
    if values is None and isinstance(rc, tuple) and rc:
        values = rc[0]  # (channels_us, t_recv), as RcChannels is
    rc_present = bool(values and state.age("rc", t) <= rc_timeout_s and any(0 < v < 65535 for v in values))
    bat = state.battery
    return VehicleSnapshot(autopilot=getattr(hb, "autopilot", None), type=getattr(hb, "type", None),
                           target=state.target, mode=state.mode_name, armed=getattr(hb, "armed", None),
                           battery_pct=getattr(bat, "remaining_pct", None), rc_present=rc_present)


async def _tick_for(session, clock, seconds: float, each=None, until=None) -> None:
    """Tick the session at 50 Hz for ``seconds`` (``each(t)`` every tick), or until ``until()`` is true."""
    t_end = clock.now() + seconds
    while True:
        t = clock.now()
        session.tick(t)
        if each is not None:
            each(t)
        if t >= t_end or (until is not None and until()):
            return
        await clock.sleep_until(min(t_end, t + TICK_S))


async def probe(cfg: Any, connect: Optional[str], *, timeout_s: float = 8.0, vehicle: Optional[str] = None,
                scenario: Optional[str] = None, window_s: float = 3.0, settle_s: float = 3.0):
    """(params, LinkReport, VehicleSnapshot) of the autopilot on ``connect`` (None: the embedded sitl_mock,
    as ``nrd fly`` starts it).  DoctorError if no HEARTBEAT comes within ``timeout_s``."""
    from nrd.app.wiring import check_embedded_mock_inputs, embedded_mock, open_link, vehicle_state
    from nrd.core.clock import WallClock
    from nrd.link.connection import parse_connection

    spec = parse_connection(connect) if connect is not None else None  # ValueError: one line, exit 2
    if connect is None:  # the embedded mock's inputs first: a clear error, not a mock that dies
        check_embedded_mock_inputs(cfg, vehicle, scenario)
    clock = WallClock()
    state = vehicle_state(cfg, clock)
    transport, session = open_link(cfg, clock, state, connect, on_received=lambda: None, on_event=lambda ev: None)
    reader = ParamReader(PARAMS)
    meter = LinkMeter(session, state, reader, scan=True)
    mock, tmp = None, None
    try:
        await transport.open()
        label = connect
        if connect is None:
            tmp = tempfile.TemporaryDirectory(prefix="nrd-doctor-")
            port = transport.local_address[1]
            label = f"the embedded sitl_mock (udpin:127.0.0.1:{port})"
            mock = embedded_mock(cfg, port, timeout_s + settle_s + window_s + 30.0, Path(tmp.name) / "sitl_mock.log",
                                 vehicle=vehicle, scenario=scenario)  # as nrd fly starts it
        t0 = clock.now()

        def linked() -> bool:
            if mock is not None and mock.proc.poll() is not None:
                raise DoctorError(f"the embedded sitl_mock exited ({mock.proc.returncode}): {mock.last_error()}")
            return state.target is not None and state.heartbeat is not None

        await _tick_for(session, clock, timeout_s, until=linked)
        if not linked():
            raise DoctorError(f"no autopilot HEARTBEAT within {timeout_s:g} s on {label} "
                              f"({clock.now() - t0:.1f} s waited): check the link (cable, baud rate, --connect)")
        ask = lambda t: reader.tick(t, session, state)  # noqa: E731
        await _tick_for(session, clock, settle_s, each=ask,
                        until=lambda: session.streams_settled and not reader.missing(state.params))
        await _tick_for(session, clock, 0.2, each=ask)  # PX4 applies the new intervals
        t_w0 = clock.now()
        await _tick_for(session, clock, window_s, each=ask)
        t_w1 = clock.now()
        received, lost, undecoded = meter.loss(state.target[0])
        link = LinkReport(connect=label, serial_baud=spec.baud if spec is not None and spec.kind == "serial" else None,
                          requested_hz=dict(cfg.link.stream_rates_hz), counts=meter.counts(t_w0, t_w1),
                          window_s=t_w1 - t_w0, refused=session.refused_streams(),
                          rtts_s=tuple(r for _, r in meter.rtts), received=received, lost=lost, undecoded=undecoded)
        return reader.values(state.params), link, snapshot(state, clock.now(), cfg.guard.rc_timeout_s)
    finally:
        meter.detach()
        transport.close()
        if mock is not None:
            mock.stop()
        if tmp is not None:
            tmp.cleanup()


async def preflight_doctor(cfg: Any, session: Any, state: Any, clock: Any, timeout_s: float = 3.0, *,
                           link_wait_s: float = 5.0) -> list:
    """The parameter checks (:func:`nrd.doctor.checks.param_checks`) before a mission, on an open session.

    Ticks the session at 50 Hz (HEARTBEAT, TIMESYNC, stream requests: nothing that arms) while it waits up to
    ``link_wait_s`` for the autopilot's HEARTBEAT (none: [] -- the mission's own link wait reports it), then
    up to ``timeout_s`` for the parameters (PARAM_REQUEST_READ every 0.5 s; unanswered: absent, a warn) and
    the battery.  The FAIL results are what stops the mission.
    """
    reader = ParamReader(PARAMS)
    meter = LinkMeter(session, state, reader)
    try:
        await _tick_for(session, clock, link_wait_s, until=lambda: state.target is not None)
        if state.target is None:
            return []
        t_hb = clock.now()

        def done() -> bool:
            return not reader.missing(state.params) and state.battery is not None and clock.now() - t_hb >= 0.5

        await _tick_for(session, clock, timeout_s, each=lambda t: reader.tick(t, session, state), until=done)
        return param_checks(reader.values(state.params), cfg, snapshot(state, clock.now(), cfg.guard.rc_timeout_s))
    finally:
        meter.detach()


def preflight_problem(cfg: Any, state: Any, t: float, reader: Optional[ParamReader] = None) -> Optional[str]:
    """The parameter checks on what ``state`` already holds (``nrd serve``'s start): their FAIL results as one
    reason, or None.  A parameter not read yet is absent: a warn, never a refusal."""
    names = reader.names if reader is not None else PARAMS
    have = getattr(state, "params", None) or {}
    params = {n: have.get(n) for n in names}
    bad = failures(param_checks(params, cfg, snapshot(state, t, cfg.guard.rc_timeout_s)))
    return refusal(bad)


def refusal(results) -> Optional[str]:
    """One line of the FAIL results (name: detail; fix), or None when there is none."""
    bad = [r for r in results if r.level == FAIL]
    if not bad:
        return None
    return "nrd doctor: " + "; ".join(f"{r.name}: {r.detail} (fix: {r.fix})" for r in bad)
