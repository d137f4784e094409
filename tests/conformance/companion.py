"""A scripted MAVLink companion that drives any autopilot object in simulated time.

The autopilot (sitl_mock's ``SitlMock``, a fake in the tests, ...) needs two methods:

* ``receive(data: bytes, t_s: float) -> None``: one MAVLink frame arriving at PX4 time t_s;
* ``advance(t_s: float) -> list[tuple[float, bytes]]``: simulate up to t_s and return
  the frames emitted meanwhile, each with its send time.

The harness is independent of nrd's daemon: frames are encoded and decoded by
pymavlink only (``development`` dialect = common.xml + CURRENT_MODE etc.; pass
``dialect=pymavlink.dialects.v20.common`` to restrict it).  Defaults mirror the
recording companion (README of px4_reference): sys 255 / comp 190, HEARTBEAT at
1 Hz as MAV_TYPE_GCS (6), autopilot INVALID (8), base 0, custom 0, state ACTIVE (4);
SET_ATTITUDE_TARGET to 1/1 with type_mask 128 and q = (1, 0, 0, 0).

Time loop (fixed step ``step_s``, default 2 ms), per tick at time t:
1. everything due at <= t is sent (HEARTBEAT, streams, scheduled messages and
   commands) with ``autopilot.receive(frame, t)``; stream callbacks see every
   message received up to t;
2. ``autopilot.advance(t + step_s)``; the returned frames are decoded and recorded
   with their send times; COMMAND_ACKs are matched to pending commands;
3. t += step_s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Mapping, Protocol, Sequence

try:
    from pymavlink.dialects.v20 import development as _default_dialect
except ImportError:  # pragma: no cover
    from pymavlink.dialects.v20 import common as _default_dialect

__all__ = [
    "Autopilot",
    "Command",
    "PX4_AUTO_SUB_MODES",
    "PX4_MAIN_MODES",
    "Received",
    "ScriptedCompanion",
    "do_set_mode_params",
    "px4_custom_mode",
    "px4_mode_name",
]

# --------------------------------------------------------------------------- PX4 modes

#: PX4 main modes (px4_custom_mode.h), HEARTBEAT.custom_mode bits 16-23.
PX4_MAIN_MODES: dict[int, str] = {
    1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD",
    7: "STABILIZED", 8: "RATTITUDE",
}
#: PX4 AUTO sub modes, HEARTBEAT.custom_mode bits 24-31.
PX4_AUTO_SUB_MODES: dict[int, str] = {
    1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND",
    8: "FOLLOW_TARGET", 9: "PRECLAND", 10: "VTOL_TAKEOFF",
}


def px4_mode_name(custom_mode: int) -> str:
    """PX4 custom_mode = main << 16 | sub << 24 -> 'OFFBOARD', 'AUTO.LOITER', ...

    AUTO modes are 'AUTO.<sub>'; other main modes are their name (sub 0) or
    'NAME.<sub>'; unknown values 'MODE(main.sub)'.
    """
    main, sub = (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF
    name = PX4_MAIN_MODES.get(main)
    if name is None:
        return f"MODE({main}.{sub})"
    if main == 4:
        return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, f'SUB{sub}')}"
    return name if sub == 0 else f"{name}.{sub}"


def _mode_parts(name: str) -> tuple[int, int]:
    main_name, _, sub_name = name.partition(".")
    mains = {v: k for k, v in PX4_MAIN_MODES.items()}
    if main_name not in mains:
        raise ValueError(f"unknown PX4 mode {name!r}; main modes: {sorted(mains)}")
    main = mains[main_name]
    if main == 4:
        subs = {v: k for k, v in PX4_AUTO_SUB_MODES.items()}
        if sub_name not in subs:
            raise ValueError(f"unknown PX4 AUTO sub mode {name!r}; allowed: {sorted(subs)}")
        return main, subs[sub_name]
    return main, int(sub_name) if sub_name else 0


def px4_custom_mode(name: str) -> int:
    """Inverse of px4_mode_name: 'AUTO.RTL' -> 0x05040000."""
    main, sub = _mode_parts(name)
    return (main << 16) | (sub << 24)


def do_set_mode_params(name: str) -> tuple[float, float, float]:
    """MAV_CMD_DO_SET_MODE params 1-3 for a PX4 mode: (1 = custom mode enabled, main, sub)."""
    main, sub = _mode_parts(name)
    return 1.0, float(main), float(sub)


# --------------------------------------------------------------------------- harness types


class Autopilot(Protocol):
    """What the harness drives (sitl_mock's SitlMock)."""

    def receive(self, data: bytes, t_s: float) -> None: ...

    def advance(self, t_s: float) -> Iterable[tuple[float, bytes]]: ...


@dataclass(frozen=True)
class Received:
    """A message the autopilot emitted, with its send time (PX4 time, s)."""

    t_s: float
    msg: Any

    @property
    def name(self) -> str:
        return self.msg.get_type()


@dataclass
class Command:
    """A COMMAND_LONG the harness sends (once, confirmation 0) and the ACKs it got."""

    command: int
    params: tuple[float, ...]
    target: tuple[int, int]
    t_due: float
    t_sent: float | None = None
    acks: list[Received] = field(default_factory=list)

    @property
    def ack(self) -> Received | None:
        """The first final ACK (result != IN_PROGRESS), else the last ACK."""
        for a in self.acks:
            if a.msg.result != 5:
                return a
        return self.acks[-1] if self.acks else None

    @property
    def result(self) -> int | None:
        a = self.ack
        return None if a is None else a.msg.result

    @property
    def latency_s(self) -> float | None:
        a = self.ack
        return None if a is None or self.t_sent is None else a.t_s - self.t_sent


class _Sink:
    """File-like target for pymavlink's MAVLink.send: keeps the last frame."""

    def __init__(self):
        self.last = b""

    def write(self, buf):
        self.last = bytes(buf)


@dataclass
class _Stream:
    make: Callable[[float, Mapping[str, Any]], Any]
    period_s: float
    start_s: float
    stop_s: float
    n: int = 0

    def due(self) -> float:
        return self.start_s + self.n * self.period_s


_EPS = 1e-9


class ScriptedCompanion:
    """Drives an autopilot in fixed steps; records every message it emits.

    Public state: ``t_s`` (current time), ``received`` (list of Received),
    ``sent`` (list of (t_s, message)), ``commands`` (list of Command),
    ``n_bad`` / ``unknown`` (undecodable frames), ``latest`` ({name: last message}).
    """

    def __init__(self, autopilot: Autopilot, *, step_s: float = 0.002, t0_s: float = 0.0,
                 system_id: int = 255, component_id: int = 190, target: tuple[int, int] = (1, 1),
                 heartbeat_hz: float | None = 1.0, heartbeat_type: int = 6, dialect: Any = None):
        if not step_s > 0:
            raise ValueError(f"step_s must be > 0, got {step_s}")
        self.autopilot = autopilot
        self.dialect = dialect or _default_dialect
        self.step_s = float(step_s)
        self.t0_s = float(t0_s)
        self._k = 0
        self.system_id, self.component_id = system_id, component_id
        self.target = tuple(target)
        self._sink = _Sink()
        self.mav = self.dialect.MAVLink(self._sink, srcSystem=system_id, srcComponent=component_id)
        self._parser = self.dialect.MAVLink(None)
        self._parser.robust_parsing = True
        self.received: list[Received] = []
        self._by_name: dict[str, list[Received]] = {}
        self.latest: dict[str, Any] = {}
        self.sent: list[tuple[float, Any]] = []
        self.commands: list[Command] = []
        self._scheduled: list[tuple[float, int, Any]] = []  # (t_due, order, message or Command)
        self._order = 0
        self._streams: dict[str, _Stream] = {}
        self.n_bad = 0
        self.unknown: dict[int, int] = {}
        self.heartbeat_type = heartbeat_type
        if heartbeat_hz:
            self.stream("HEARTBEAT", lambda t, latest: self._heartbeat(), heartbeat_hz, start_s=self.t0_s)

    # ------------------------------------------------------------------ time

    @property
    def t_s(self) -> float:
        return self.t0_s + self._k * self.step_s

    def step(self) -> None:
        """One tick: send what is due now, advance the autopilot one step, record its frames."""
        t = self.t_s
        self._send_due(t)
        t_next = self.t0_s + (self._k + 1) * self.step_s
        for t_frame, data in self.autopilot.advance(t_next) or ():
            self._record(float(t_frame), data)
        self._k += 1

    def run_until(self, t_s: float) -> None:
        """Step until the current time reaches t_s."""
        while self.t_s < t_s - _EPS:
            self.step()

    def run_for(self, duration_s: float) -> None:
        self.run_until(self.t_s + duration_s)

    def wait_for(self, predicate: Callable[[Received], bool], timeout_s: float,
                 name: str | None = None) -> Received | None:
        """Step until a message received from now on satisfies predicate (and has ``name``).

        Returns it, or None after timeout_s.
        """
        t_end = self.t_s + timeout_s
        n0 = len(self.received)
        while True:
            for r in self.received[n0:]:
                if (name is None or r.name == name) and predicate(r):
                    return r
            n0 = len(self.received)
            if self.t_s >= t_end - _EPS:
                return None
            self.step()

    def wait_until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Step until condition() is true (checked every tick); False after timeout_s."""
        t_end = self.t_s + timeout_s
        while not condition():
            if self.t_s >= t_end - _EPS:
                return False
            self.step()
        return True

    # ------------------------------------------------------------------ sending

    def send(self, msg) -> bytes:
        """Encode msg (own sys/comp, next seq) and deliver it to the autopilot now."""
        self.mav.send(msg)
        data = self._sink.last
        self.sent.append((self.t_s, msg))
        self.autopilot.receive(data, self.t_s)
        return data

    def send_at(self, t_s: float, msg) -> None:
        """Schedule a one-shot message."""
        self._schedule(t_s, msg)

    def stream(self, name: str, make: Callable[[float, Mapping[str, Any]], Any], rate_hz: float,
               start_s: float | None = None, stop_s: float = math.inf) -> None:
        """Send make(t, latest) every 1/rate_hz s from start_s (None = now) until stop_s.

        make returns a MAVLink message or None (nothing sent that tick).  A stream
        with the same name is replaced.
        """
        start = self.t_s if start_s is None else float(start_s)
        self._streams[name] = _Stream(make, 1.0 / rate_hz, start, stop_s)

    def stop_stream(self, name: str) -> None:
        """Stop a stream now ('SET_ATTITUDE_TARGET', 'HEARTBEAT' = companion link silent, ...)."""
        self._streams.pop(name, None)

    def stream_attitude_target(self, fields: Callable[[float, Mapping[str, Any]], Mapping[str, Any] | None],
                               rate_hz: float = 100.0, start_s: float | None = None,
                               stop_s: float = math.inf) -> None:
        """SET_ATTITUDE_TARGET stream from a callback (t, latest messages) -> fields.

        fields: body_roll_rate, body_pitch_rate, body_yaw_rate (rad/s, FRD), thrust
        (0..1), optional type_mask (default 128 = attitude ignored), q (w, x, y, z;
        default identity), target_system/target_component (default ``target``).
        None skips the tick.
        """
        def make(t, latest):
            f = fields(t, latest)
            return None if f is None else self.attitude_target(t, **f)

        self.stream("SET_ATTITUDE_TARGET", make, rate_hz, start_s, stop_s)

    def attitude_target(self, t_s: float, *, body_roll_rate: float = 0.0, body_pitch_rate: float = 0.0,
                        body_yaw_rate: float = 0.0, thrust: float = 0.0, type_mask: int = 128,
                        q: Sequence[float] = (1.0, 0.0, 0.0, 0.0), target_system: int | None = None,
                        target_component: int | None = None):
        """A SET_ATTITUDE_TARGET message (time_boot_ms = companion ms)."""
        return self.mav.set_attitude_target_encode(
            int(round(t_s * 1000)) & 0xFFFFFFFF,
            self.target[0] if target_system is None else target_system,
            self.target[1] if target_component is None else target_component,
            type_mask, list(q), body_roll_rate, body_pitch_rate, body_yaw_rate, thrust)

    def command_at(self, t_s: float | None, command: int, *params: float,
                   target: tuple[int, int] | None = None) -> Command:
        """Schedule a COMMAND_LONG (sent once, confirmation 0) at t_s (None = now); params padded to 7."""
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        if len(p) != 7:
            raise ValueError(f"COMMAND_LONG has 7 params, got {len(params)}")
        cmd = Command(int(command), p, tuple(target or self.target), self.t_s if t_s is None else float(t_s))
        self.commands.append(cmd)
        self._schedule(cmd.t_due, cmd)
        return cmd

    def command(self, command: int, *params: float, timeout_s: float = 1.0,
                target: tuple[int, int] | None = None) -> Command:
        """Send a COMMAND_LONG now and step until its ACK arrives or timeout_s passes."""
        cmd = self.command_at(None, command, *params, target=target)
        self.wait_ack(cmd, timeout_s)
        return cmd

    def wait_ack(self, cmd: Command, timeout_s: float) -> int | None:
        """Step until cmd has a final ACK; its result, or None on timeout."""
        self.wait_until(lambda: cmd.ack is not None and cmd.result != 5, timeout_s)
        return cmd.result

    def set_mode(self, mode: str, *, timeout_s: float = 1.0) -> Command:
        """MAV_CMD_DO_SET_MODE (176) to a PX4 mode name, waiting for the ACK."""
        return self.command(176, *do_set_mode_params(mode), timeout_s=timeout_s)

    def arm(self, arm: bool = True, *, force: bool = False, timeout_s: float = 1.0) -> Command:
        """MAV_CMD_COMPONENT_ARM_DISARM (400): p1 = 1/0, p2 = 21196 when forced."""
        return self.command(400, 1.0 if arm else 0.0, 21196.0 if force else 0.0, timeout_s=timeout_s)

    # ------------------------------------------------------------------ received

    def messages(self, name: str | None = None) -> list[Received]:
        """Every received message (of one name), in order."""
        return list(self.received) if name is None else list(self._by_name.get(name, []))

    def first_after(self, name: str, t_s: float,
                    predicate: Callable[[Any], bool] | None = None) -> Received | None:
        """First message ``name`` sent at or after t_s whose msg satisfies predicate."""
        for r in self._by_name.get(name, []):
            if r.t_s >= t_s - _EPS and (predicate is None or predicate(r.msg)):
                return r
        return None

    def rates(self, t0_s: float, t1_s: float) -> dict[str, float]:
        """Messages per second with send time in [t0_s, t1_s), by name."""
        counts: dict[str, int] = {}
        for r in self.received:
            if t0_s <= r.t_s < t1_s:
                counts[r.name] = counts.get(r.name, 0) + 1
        return {k: v / (t1_s - t0_s) for k, v in sorted(counts.items())}

    def _autopilot_heartbeats(self) -> list[Received]:
        return [r for r in self._by_name.get("HEARTBEAT", [])
                if r.msg.get_srcSystem() == self.target[0] or self.target[0] == 0]

    @property
    def mode(self) -> str | None:
        """Mode from the autopilot's latest HEARTBEAT."""
        hb = self._autopilot_heartbeats()
        return px4_mode_name(hb[-1].msg.custom_mode) if hb else None

    @property
    def armed(self) -> bool | None:
        hb = self._autopilot_heartbeats()
        return bool(hb[-1].msg.base_mode & 128) if hb else None

    def mode_changes(self, source: str = "HEARTBEAT") -> list[tuple[float, str]]:
        """(t, mode) whenever custom_mode changes in HEARTBEAT or CURRENT_MODE."""
        out, prev = [], None
        msgs = self._autopilot_heartbeats() if source == "HEARTBEAT" else self._by_name.get(source, [])
        for r in msgs:
            if r.msg.custom_mode != prev:
                out.append((r.t_s, px4_mode_name(r.msg.custom_mode)))
                prev = r.msg.custom_mode
        return out

    def statustexts(self) -> list[tuple[float, int, str]]:
        """(t, severity, text) with chunks of one id joined in chunk_seq order."""
        out: list[list] = []
        last_id = last_seq = None
        for r in self._by_name.get("STATUSTEXT", []):
            m = r.msg
            if out and m.id == last_id and m.chunk_seq > last_seq:
                out[-1][2] += m.text
            else:
                out.append([r.t_s, m.severity, m.text])
            last_id, last_seq = m.id, m.chunk_seq
        return [tuple(x) for x in out]

    # ------------------------------------------------------------------ internals

    def _heartbeat(self):
        # autopilot MAV_AUTOPILOT_INVALID (8), base 0, custom 0, MAV_STATE_ACTIVE (4)
        return self.mav.heartbeat_encode(self.heartbeat_type, 8, 0, 0, 4)

    def _schedule(self, t_s: float, item) -> None:
        self._order += 1
        self._scheduled.append((float(t_s), self._order, item))
        self._scheduled.sort(key=lambda x: (x[0], x[1]))

    def _send_due(self, t: float) -> None:
        for name, s in list(self._streams.items()):
            while s.due() <= t + _EPS:
                if s.due() >= s.stop_s - _EPS:
                    del self._streams[name]
                    break
                s.n += 1
                msg = s.make(t, self.latest)
                if msg is not None:
                    self.send(msg)
        while self._scheduled and self._scheduled[0][0] <= t + _EPS:
            _, _, item = self._scheduled.pop(0)
            if isinstance(item, Command):
                item.t_sent = self.t_s
                self.send(self.mav.command_long_encode(item.target[0], item.target[1], item.command, 0,
                                                       *item.params))
            else:
                self.send(item)

    def _record(self, t_frame: float, data: bytes) -> None:
        for msg in self._parser.parse_buffer(bytes(data)) or ():
            name = msg.get_type()
            if name == "BAD_DATA":
                self.n_bad += 1
                continue
            if name.startswith("UNKNOWN_"):
                self.unknown[int(name[8:])] = self.unknown.get(int(name[8:]), 0) + 1
            r = Received(t_frame, msg)
            self.received.append(r)
            self._by_name.setdefault(name, []).append(r)
            self.latest[name] = msg
            if name == "COMMAND_ACK" and msg.target_system in (0, self.system_id):
                for c in self.commands:
                    if c.t_sent is not None and c.command == msg.command and (c.ack is None or c.result == 5):
                        c.acks.append(r)
                        break
