"""MavSession: the companion's side of the MAVLink conversation with PX4, sans I/O.

Bytes come in through :meth:`MavSession.on_bytes` (with their receive time) and
leave only through the ``send_bytes`` callable; time is passed in (``tick(t)``)
or read from the injected clock (``send``/``command``).  The same object runs on
wall time over UDP/serial and on simulated time in lockstep with sitl_mock.

What it does (PX4_MAVLINK.md; MAVLink command and heartbeat protocols):

* decodes with the :class:`~nrd.link.codec.MavCodec` and feeds every message to the
  vehicle-state cache (:class:`VehicleLike`; nrd's is :class:`nrd.telemetry.state.VehicleState`,
  which learns the target from the autopilot's HEARTBEAT and routes the pose messages to
  its PX4 pose source, :mod:`nrd.pose.px4_odometry`); gives that cache the link's
  TIMESYNC estimator (``set_link_timesync``, if it has one) for the PX4 pose-time mapping.
  The session is below telemetry: it imports nothing from nrd.telemetry;
* sends our HEARTBEAT (type MAV_TYPE_ONBOARD_CONTROLLER 18, autopilot
  MAV_AUTOPILOT_INVALID 8, base_mode 0, custom_mode 0, system_status ACTIVE 4) on an
  absolute ``1 / heartbeat_hz`` grid from the first tick ("a companion should send
  its own at 1 Hz or more");
* once the target is known: TIMESYNC requests at ``timesync_hz``
  (:class:`~nrd.link.timesync.TimeSync`; PX4's own requests are answered only if
  ``answer_timesync``), and one MAV_CMD_SET_MESSAGE_INTERVAL (511; param1 message id,
  param2 interval us, -1 = stop) per entry of ``stream_rates_hz``.  ACCEPTED ends a
  request; TEMPORARILY_REJECTED is retried every ``stream_retry_s`` up to
  ``max_stream_attempts`` requests; any other result (PX4 answers FAILED for
  HEARTBEAT) is a refusal, reported once and never retried; no ACK at all is
  retried every ``stream_retry_s`` for as long as the session runs (the uplink may
  come back).  After the autopilot's HEARTBEAT was missing for ``relink_after_s``
  (a reboot resets PX4's intervals) the accepted streams are requested again;
* commands (COMMAND_LONG): sent at once with confirmation 0 (COMMAND_ACK carries only the
  command id, so a command waits while another with the same id is in flight); without a COMMAND_ACK
  (same command id, from the target, addressed to us or to 0) within
  ``command_timeout_s`` the command is sent again with confirmation + 1, up to
  ``command_retries`` times, then reported failed.  MAV_RESULT_IN_PROGRESS (5)
  stops the resends and waits ``in_progress_timeout_s`` for the final ACK.
  A COMMAND_LONG addressed to our own sysid/compid (not broadcast) is answered
  UNSUPPORTED (3); the ones PX4 broadcasts (gimbal, gripper) are ignored, as the
  recording shows none needs an answer.

Events (:meth:`MavSession.drain_events`, for the flight log's events.jsonl): ``(t, kind, fields)``
with kind ``target_acquired`` (sysid, compid, autopilot, type), ``command_result`` (every final
COMMAND_ACK: command, command_name, result, result_name, latency_s, attempts, retries),
``command_in_progress`` (the first IN_PROGRESS ACK), ``command_failed`` (no final ACK after all
attempts or IN_PROGRESS timed out: command, command_name, reason, attempts),
``command_superseded``, ``stream_accepted``, ``stream_refused`` (SET_MESSAGE_INTERVAL refused:
name, result, result_name, reason), ``stream_no_ack``, ``relink`` (gap_s), ``timesync_converged``
(offset_s, rtt_s) and ``timesync_reset``.  At most ``max_undrained_events`` wait to be drained;
beyond that the oldest is dropped and counted (``counters['events_dropped']``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Callable, Mapping, Optional, Protocol

from nrd.core.clock import SupportsNow
from nrd.link.codec import MavCodec, message_class
from nrd.link.mavlink_ids import (MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE, MAV_TYPE_ONBOARD_CONTROLLER, MavCmd,
                                  MavResult, result_name)
from nrd.link.timesync import TimeSync

__all__ = [
    "CommandHandle",
    "MavSession",
    "StreamRequest",
    "VehicleLike",
    "DEFAULT_STREAM_RATES_HZ",
    "DEFAULT_MAX_UNDRAINED_EVENTS",
]

#: HEARTBEAT.mavlink_version (MAVLink 2)
MAVLINK_VERSION = 3
#: events waiting for drain_events at most (the daemon drains every tick)
DEFAULT_MAX_UNDRAINED_EVENTS = 1000

#: streams the daemon needs: ODOMETRY at the control rate (PX4 >= 1.14: NED pose + velocity),
#: ATTITUDE_QUATERNION for the LOCAL_POSITION_NED fallback, landed state and battery for the guard
#: (the last three at PX4's onboard defaults, pinned in case the link's MAV_x_MODE differs).
DEFAULT_STREAM_RATES_HZ: Mapping[str, float] = MappingProxyType(
    {"ODOMETRY": 100.0, "ATTITUDE_QUATERNION": 50.0, "EXTENDED_SYS_STATE": 5.0, "SYS_STATUS": 5.0})


class VehicleLike(Protocol):
    """What the session needs of the vehicle-state cache (nrd.telemetry.state.VehicleState is one)."""

    heartbeat: Any  #: the target's latest HEARTBEAT record (``t_recv``), None before the first
    counters: Mapping[str, int]

    @property
    def target(self) -> Optional[tuple[int, int]]: ...

    def update(self, msg: Any, t_recv: float) -> bool: ...


def _command_name(command: int) -> str:
    try:
        return MavCmd(command).name
    except ValueError:
        return f"MAV_CMD({command})"


@dataclass
class CommandHandle:
    """One COMMAND_LONG and its fate.

    ``result`` is the final MAV_RESULT (None until a final COMMAND_ACK arrives;
    IN_PROGRESS only sets ``in_progress``/``progress``); ``failed_reason`` is set when
    no final ACK came after all attempts.  ``done`` = either.
    """

    command: int
    params: tuple[float, ...]
    target: tuple[int, int]
    t_sent: Optional[float]  #: first send (None while queued behind a command with the same id)
    timeout_s: float
    retries: int
    t_last_sent: float = math.nan
    attempts: int = 0  #: frames sent (confirmation of the last one = attempts - 1)
    result: Optional[int] = None
    result_param2: int = 0
    t_ack: Optional[float] = None
    in_progress: bool = False
    progress: Optional[int] = None
    t_progress: Optional[float] = None
    failed_reason: Optional[str] = None

    @property
    def done(self) -> bool:
        return self.result is not None or self.failed_reason is not None

    @property
    def accepted(self) -> bool:
        return self.result == MavResult.ACCEPTED

    @property
    def confirmation(self) -> int:
        return max(0, self.attempts - 1)

    @property
    def result_name(self) -> str:
        return "NO_ACK" if self.failed_reason is not None and self.result is None else result_name(self.result)

    @property
    def latency_s(self) -> Optional[float]:
        """First send to final ACK."""
        return None if self.t_ack is None or self.t_sent is None else self.t_ack - self.t_sent


@dataclass
class StreamRequest:
    """State of one SET_MESSAGE_INTERVAL request: pending -> requested -> accepted | refused (| retry)."""

    name: str
    msg_id: int
    rate_hz: float
    state: str = "pending"  #: pending, requested, retry, accepted, refused
    result: Optional[int] = None
    attempts: int = 0
    t_next: float = -math.inf
    reason: Optional[str] = None
    handle: Optional[CommandHandle] = field(default=None, repr=False)

    @property
    def interval_us(self) -> float:
        """param2: 1e6 / rate_hz, or -1 (stop the stream) for rate 0."""
        return -1.0 if self.rate_hz == 0 else 1e6 / self.rate_hz


class _Schedule:
    """Absolute-deadline periodic timer: due at t0, t0 + T, ...; resyncs after a stall of > T."""

    def __init__(self, rate_hz: float) -> None:
        self.period = 1.0 / rate_hz if rate_hz > 0 else math.inf
        self.next: Optional[float] = None

    def due(self, t: float) -> bool:
        if self.period == math.inf:
            return False
        if self.next is None:
            self.next = t + self.period
            return True
        if t + 1e-9 < self.next:
            return False
        self.next += self.period
        if self.next <= t:
            self.next = t + self.period
        return True


_TARGET_FIELDS: dict[type, tuple[bool, bool]] = {}


def _targets_of(cls: type) -> tuple[bool, bool]:
    """(has target_system, has target_component) of a message class, looked up once per class."""
    t = _TARGET_FIELDS.get(cls)
    if t is None:
        t = _TARGET_FIELDS[cls] = ("target_system" in cls.fieldnames, "target_component" in cls.fieldnames)
    return t


class MavSession:
    """See the module docstring.  ``counters`` merges codec, session, vehicle and timesync counts."""

    def __init__(
        self,
        codec: MavCodec,
        send_bytes: Callable[[bytes], Any],
        clock: SupportsNow,
        vehicle: VehicleLike,
        *,
        heartbeat_hz: float = 1.0,
        timesync_hz: float = 10.0,
        stream_rates_hz: Mapping[str, float] = DEFAULT_STREAM_RATES_HZ,
        command_timeout_s: float = 0.5,
        command_retries: int = 3,
        stream_retry_s: float = 1.0,
        max_stream_attempts: int = 5,
        in_progress_timeout_s: float = 5.0,
        relink_after_s: float = 3.0,
        answer_timesync: bool = False,
        timesync: Optional[TimeSync] = None,
        max_undrained_events: int = DEFAULT_MAX_UNDRAINED_EVENTS,
        perf_counter: Callable[[], float] = time.perf_counter,
    ) -> None:
        if not heartbeat_hz >= 1.0:
            raise ValueError(f"heartbeat_hz must be >= 1 (PX4 expects a companion HEARTBEAT at 1 Hz or more), "
                             f"got {heartbeat_hz}")
        if not timesync_hz >= 0.0:
            raise ValueError(f"timesync_hz must be >= 0 (0 = off), got {timesync_hz}")
        if not command_timeout_s > 0.0 or command_retries < 0:
            raise ValueError(f"need command_timeout_s > 0 and command_retries >= 0, got {command_timeout_s}, "
                             f"{command_retries}")
        if int(max_undrained_events) < 1:
            raise ValueError(f"max_undrained_events must be >= 1, got {max_undrained_events}")
        self.codec = codec
        self.send_bytes = send_bytes
        self.perf = perf_counter  #: times receive work for the daemon's stage breakdown (nrd.daemon.stages)
        self._rx_parse_s = 0.0
        self._rx_apply_s = 0.0
        self.clock = clock
        self.vehicle = vehicle
        self.command_timeout_s = float(command_timeout_s)
        self.command_retries = int(command_retries)
        self.stream_retry_s = float(stream_retry_s)
        self.max_stream_attempts = int(max_stream_attempts)
        self.in_progress_timeout_s = float(in_progress_timeout_s)
        self.relink_after_s = float(relink_after_s)
        self.timesync = timesync if timesync is not None else TimeSync(answer_requests=answer_timesync)
        if answer_timesync:
            self.timesync.answer_requests = True
        bind = getattr(vehicle, "set_link_timesync", None)
        if callable(bind):
            bind(self.timesync)  # the PX4 pose source maps its stamps with this link's TIMESYNC
        self._timesync_converged = False
        self._timesync_resets = 0
        self._timesync_restarts = 0
        self._hb = _Schedule(heartbeat_hz)
        self._ts = _Schedule(timesync_hz)
        self.streams: dict[str, StreamRequest] = {}
        for name, hz in stream_rates_hz.items():
            cls = message_class(name)  # ValueError for a name the dialect lacks
            hz = float(hz)
            if not (hz == 0.0 or 0.0 < hz <= 1000.0):
                raise ValueError(f"stream_rates_hz[{name!r}] = {hz}: expected 0 (stop) or 0 < rate <= 1000 Hz")
            self.streams[cls.msgname] = StreamRequest(cls.msgname, int(cls.id), hz)
        #: who claimed to be an autopilot on the link (the shell's nrd.telemetry.foreign.AutopilotRoster), or None
        self.autopilot_roster: Any = None
        self.pending: list[CommandHandle] = []  #: sent, waiting for their final ACK
        self.queued: list[CommandHandle] = []  #: waiting for an earlier command with the same id
        self.commands: deque[CommandHandle] = deque(maxlen=256)  #: recent commands, oldest first
        self.events: deque[tuple[float, str, dict]] = deque(maxlen=1000)  #: recent events, oldest first
        self._new_events: deque[tuple[float, str, dict]] = deque(maxlen=int(max_undrained_events))
        self._c = {
            "heartbeats_sent": 0,
            "timesync_sent": 0,
            "commands_sent": 0,
            "command_resends": 0,
            "commands_acked": 0,
            "commands_refused": 0,
            "commands_timed_out": 0,
            "acks_unmatched": 0,
            "commands_received": 0,
            "send_errors": 0,
            "messages_received": 0,
            "events": 0,
            "events_dropped": 0,
        }

    # ------------------------------------------------------------------ events / counters

    def _event(self, t: float, kind: str, **fields: Any) -> None:
        ev = (t, kind, fields)
        self.events.append(ev)
        if len(self._new_events) == self._new_events.maxlen:
            self._c["events_dropped"] += 1  # the oldest undrained event goes
        self._new_events.append(ev)
        self._c["events"] += 1

    def drain_events(self) -> list[tuple[float, str, dict]]:
        """Session events since the last call, oldest first: (t, kind, fields) (module docstring).

        At most ``max_undrained_events`` wait; older ones were dropped (``counters['events_dropped']``).
        """
        out = list(self._new_events)
        self._new_events.clear()
        return out

    @property
    def counters(self) -> dict[str, int]:
        out = self.codec.counters.as_dict()
        out.update(self._c)
        out.update({f"vehicle_{k}": v for k, v in self.vehicle.counters.items()})
        out.update({f"timesync_{k}": v for k, v in self.timesync.counters.items()})
        return out

    # ------------------------------------------------------------------ output

    def _emit(self, frame: bytes) -> bytes:
        try:
            self.send_bytes(frame)
        except OSError:
            self._c["send_errors"] += 1  # the transport's problem; the guard sees the consequences
        return frame

    def _target_or_raise(self) -> tuple[int, int]:
        target = self.vehicle.target
        if target is None:
            raise RuntimeError("the autopilot's target system is not known yet (no autopilot HEARTBEAT received)")
        return target

    def send(self, name: str, **fields: Any) -> bytes:
        """Encode and send message ``name``; ``target_system``/``target_component`` are filled with the
        autopilot's ids where the message has them and the caller gave none.  Returns the frame."""
        cls = message_class(name)
        has_ts, has_tc = _targets_of(cls)
        if (has_ts and "target_system" not in fields) or (has_tc and "target_component" not in fields):
            sysid, compid = self._target_or_raise()
            if has_ts:
                fields.setdefault("target_system", sysid)
            if has_tc:
                fields.setdefault("target_component", compid)
        return self._emit(self.codec.pack(cls.msgname, **fields))

    def command(self, command_id: int, *params: float, timeout_s: Optional[float] = None,
                retries: Optional[int] = None, supersede: bool = False) -> CommandHandle:
        """Send COMMAND_LONG ``command_id`` (params 1..7, missing ones 0) to the autopilot now.

        While a command with the same id is in flight the new one waits for it (COMMAND_ACK
        names only the command id).  ``supersede=True`` (the kill path: force-disarm must not
        wait behind an arm) abandons those instead (``failed_reason`` 'superseded') and sends
        at once; an ACK still on its way for the old one is then credited to the new one.
        """
        t = float(self.clock.now())
        if supersede:
            for old in [h for h in self.pending + self.queued if h.command == int(command_id)]:
                old.failed_reason = f"MAV_CMD {old.command}: superseded by a newer command with the same id"
                (self.pending if old in self.pending else self.queued).remove(old)
                self._event(t, "command_superseded", command=old.command, command_name=_command_name(old.command),
                            attempts=old.attempts)
        return self._issue(int(command_id), params, t, timeout_s, retries)

    def _issue(self, command_id: int, params, t: float, timeout_s=None, retries=None) -> CommandHandle:
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        h = CommandHandle(command_id, p, self._target_or_raise(), None,
                          self.command_timeout_s if timeout_s is None else float(timeout_s),
                          self.command_retries if retries is None else int(retries))
        self.commands.append(h)
        if any(x.command == command_id for x in self.pending):
            self.queued.append(h)  # COMMAND_ACK names only the command id: one in flight per id
        else:
            self._start(h, t)
        return h

    def _start(self, h: CommandHandle, t: float) -> None:
        h.t_sent = t
        self._send_command(h, t)
        self.pending.append(h)
        self._c["commands_sent"] += 1

    def _finished(self, h: CommandHandle, t: float) -> None:
        self.pending.remove(h)
        for q in self.queued:
            if q.command == h.command:
                self.queued.remove(q)
                self._start(q, t)
                break

    def _send_command(self, h: CommandHandle, t: float) -> None:
        p = h.params
        frame = self.codec.pack("COMMAND_LONG", target_system=h.target[0], target_component=h.target[1],
                                command=h.command, confirmation=min(h.attempts, 255), param1=p[0], param2=p[1],
                                param3=p[2], param4=p[3], param5=p[4], param6=p[5], param7=p[6])
        h.attempts += 1
        h.t_last_sent = t
        self._emit(frame)

    # ------------------------------------------------------------------ input

    def on_bytes(self, data: bytes, t_recv: float, datagram: bool = False) -> list:
        """Decode received bytes (any chunking; ``datagram`` = whole frames) and apply every message."""
        return self.apply(self.parse(data, datagram), t_recv)

    def parse(self, data: bytes, datagram: bool = False) -> list:
        """Decode received bytes without applying them (:meth:`apply` does): the shell looks at a udpin re-pin
        candidate first (nrd.link.peer_pin)."""
        t0 = self.perf()
        msgs = self.codec.feed(data, datagram=datagram)
        self._rx_parse_s += self.perf() - t0
        return msgs

    def apply(self, msgs: list, t_recv: float) -> list:
        """Apply decoded messages (:meth:`parse`) received at ``t_recv``; returns them."""
        t1 = self.perf()
        for msg in msgs:
            self._on_message(msg, t_recv)
        self._rx_apply_s += self.perf() - t1
        return msgs

    def take_rx_times(self) -> tuple[float, float]:
        """(parse s, apply s) spent in :meth:`on_bytes` since the last call: bytes to messages, messages to state."""
        out = (self._rx_parse_s, self._rx_apply_s)
        self._rx_parse_s = self._rx_apply_s = 0.0
        return out

    def _on_message(self, msg, t: float) -> None:
        self._c["messages_received"] += 1
        kind = msg.get_type()
        v = self.vehicle
        had_target = v.target is not None
        if kind == "HEARTBEAT" and v.heartbeat is not None and v.target == (msg.get_srcSystem(), msg.get_srcComponent()):
            gap = t - v.heartbeat.t_recv
            if gap > self.relink_after_s:
                self._relink(t, gap)
        v.update(msg, t)
        target = v.target
        if target is None:
            return
        if not had_target:
            self._event(t, "target_acquired", sysid=target[0], compid=target[1],
                        autopilot=int(getattr(msg, "autopilot", -1)), type=int(getattr(msg, "type", -1)))
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "COMMAND_ACK":
            if src == target:
                self._on_ack(msg, t)
        elif kind == "TIMESYNC":
            if src == target:
                reply = self.timesync.on_timesync(msg.tc1, msg.ts1, t)
                if reply is not None:
                    self._emit(self.codec.pack("TIMESYNC", **reply))
                self._timesync_events(t)
        elif kind == "COMMAND_LONG":
            self._c["commands_received"] += 1
            if (msg.target_system, msg.target_component) == (self.codec.source_system, self.codec.source_component):
                self._emit(self.codec.pack("COMMAND_ACK", command=msg.command, result=int(MavResult.UNSUPPORTED),
                                           progress=0, result_param2=0, target_system=src[0],
                                           target_component=src[1]))

    def _on_ack(self, msg, t: float) -> None:
        ts, tc = int(getattr(msg, "target_system", 0)), int(getattr(msg, "target_component", 0))
        if ts not in (0, self.codec.source_system) or tc not in (0, self.codec.source_component):
            self._c["acks_unmatched"] += 1
            return
        command, result = int(msg.command), int(msg.result)
        for h in self.pending:
            if h.command == command:
                break
        else:
            self._c["acks_unmatched"] += 1
            return
        if result == MavResult.IN_PROGRESS:
            if not h.in_progress:
                self._event(t, "command_in_progress", command=h.command, command_name=_command_name(h.command),
                            progress=int(getattr(msg, "progress", 0)))
            h.in_progress, h.progress, h.t_progress = True, int(getattr(msg, "progress", 0)), t
            return
        h.result, h.t_ack = result, t
        h.result_param2 = int(getattr(msg, "result_param2", 0))
        self._finished(h, t)
        self._c["commands_acked"] += 1
        if result != MavResult.ACCEPTED:
            self._c["commands_refused"] += 1
        self._event(t, "command_result", command=h.command, command_name=_command_name(h.command), result=result,
                    result_name=result_name(result), latency_s=h.latency_s, attempts=h.attempts,
                    retries=h.confirmation)

    def _timesync_events(self, t: float) -> None:
        ts = self.timesync
        resets = int(ts.counters.get("resets", 0))
        if resets != self._timesync_resets:
            self._timesync_resets = resets
            self._event(t, "timesync_reset", resets=resets)
        restarts = int(ts.counters.get("restarts", 0))
        if restarts != self._timesync_restarts:  # the state cache saw the autopilot's clock step (its stamps)
            self._timesync_restarts = restarts
            self._event(t, "timesync_restart", restarts=restarts)
        if ts.converged != self._timesync_converged:
            self._timesync_converged = ts.converged
            if ts.converged:
                self._event(t, "timesync_converged", offset_s=ts.offset_s, rtt_s=ts.rtt_s)

    def _relink(self, t: float, gap: float) -> None:
        for sr in self.streams.values():
            if sr.state in ("accepted", "requested", "retry"):
                sr.state, sr.t_next, sr.attempts = "pending", t, 0
        self._event(t, "relink", gap_s=gap)

    # ------------------------------------------------------------------ periodic work

    def tick(self, t: float) -> None:
        """Periodic duties at time ``t``: HEARTBEAT, TIMESYNC, stream requests, command resends."""
        t = float(t)
        if self._hb.due(t):
            self._emit(self.codec.pack("HEARTBEAT", type=MAV_TYPE_ONBOARD_CONTROLLER, autopilot=MAV_AUTOPILOT_INVALID,
                                       base_mode=0, custom_mode=0, system_status=MAV_STATE_ACTIVE,
                                       mavlink_version=MAVLINK_VERSION))
            self._c["heartbeats_sent"] += 1
        self._resend_commands(t)
        if self.vehicle.target is None:
            return
        if self._ts.due(t):
            self._emit(self.codec.pack("TIMESYNC", **self.timesync.request(t)))
            self._c["timesync_sent"] += 1
        self._streams_tick(t)

    def _resend_commands(self, t: float) -> None:
        for h in list(self.pending):
            if h.in_progress:
                if t - h.t_progress >= self.in_progress_timeout_s:
                    self._fail(h, t, f"MAV_CMD {h.command}: IN_PROGRESS, no final COMMAND_ACK within "
                                     f"{self.in_progress_timeout_s} s")
            elif t - h.t_last_sent >= h.timeout_s - 1e-9:
                if h.attempts <= h.retries:
                    self._send_command(h, t)
                    self._c["command_resends"] += 1
                else:
                    self._fail(h, t, f"MAV_CMD {h.command}: no COMMAND_ACK after {h.attempts} attempts "
                                     f"({h.timeout_s} s each)")

    def _fail(self, h: CommandHandle, t: float, reason: str) -> None:
        h.failed_reason = reason
        self._finished(h, t)
        self._c["commands_timed_out"] += 1
        self._event(t, "command_failed", command=h.command, command_name=_command_name(h.command), reason=reason,
                    attempts=h.attempts)

    def _streams_tick(self, t: float) -> None:
        for sr in self.streams.values():
            if sr.state == "requested":
                h = sr.handle
                if not h.done:
                    continue
                sr.result = h.result
                if h.result == MavResult.ACCEPTED:
                    sr.state, sr.reason = "accepted", None
                    self._event(t, "stream_accepted", name=sr.name, rate_hz=sr.rate_hz)
                elif h.result is None:  # no ACK at all: keep asking, the uplink may come back
                    sr.state, sr.t_next, sr.reason = "retry", t + self.stream_retry_s, h.failed_reason
                    self._event(t, "stream_no_ack", name=sr.name, attempts=sr.attempts)
                elif h.result == MavResult.TEMPORARILY_REJECTED and sr.attempts < self.max_stream_attempts:
                    sr.state, sr.t_next = "retry", t + self.stream_retry_s
                    sr.reason = f"TEMPORARILY_REJECTED (request {sr.attempts} of {self.max_stream_attempts})"
                else:
                    sr.state = "refused"
                    sr.reason = (f"SET_MESSAGE_INTERVAL {sr.name} ({sr.msg_id}) at {sr.rate_hz} Hz refused: "
                                 f"{result_name(h.result)} after {sr.attempts} request(s)")
                    self._event(t, "stream_refused", name=sr.name, result=h.result, result_name=result_name(h.result),
                                reason=sr.reason)
            if sr.state in ("pending", "retry") and t >= sr.t_next:
                sr.handle = self._issue(int(MavCmd.SET_MESSAGE_INTERVAL), (sr.msg_id, sr.interval_us, 0, 0, 0, 0, 0), t)
                sr.attempts += 1
                sr.state = "requested"

    # ------------------------------------------------------------------ queries

    @property
    def target(self) -> Optional[tuple[int, int]]:
        return self.vehicle.target

    @property
    def streams_settled(self) -> bool:
        """Every stream request was answered (accepted or refused)."""
        return all(sr.state in ("accepted", "refused") for sr in self.streams.values())

    def refused_streams(self) -> dict[str, str]:
        """name -> reason of every refused stream request."""
        return {n: sr.reason or "" for n, sr in self.streams.items() if sr.state == "refused"}
