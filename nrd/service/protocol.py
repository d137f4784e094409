"""The control socket's protocol: one JSON object per line, one request and one answer per connection.  Pure.

Requests (``nrd ctl``)::

    {"cmd": "status"}
    {"cmd": "start", "traj": NAME, "controller": NAME|null, "period_s": S|null, "duration_s": S|null}
    {"cmd": "abort"}

A fleet's coordinator (``nrd fleet fly`` with ``service:`` vehicles, nrd.fleet.remote) over the same socket (on
another computer: an SSH-forwarded Unix socket, ``ssh -N -L LOCAL.sock:/run/nrd/NAME/ctl.sock pi@NAME``)::

    {"cmd": "fleet_start", "placement": {...}, "duration_s": S|null, "controller": NAME|null}
        a mission on the placed trajectory (nrd.fleet.formation.PLACEMENT_KEYS), returning along its path,
        held on the ground (no OFFBOARD, no arming) and later at its start point until released
    {"cmd": "fleet_release"}          every vehicle streams: arm and take off (then settle, held)
    {"cmd": "fleet_track", "t_unix": T}   tracking starts at wall-clock time T (the computers' clocks synchronized)
    {"cmd": "fleet_guard", "kind": "fleet_abort"|"separation", "reason": TEXT}   land by the guard's safe path
    {"cmd": "fleet_state"}            the mission's phase, the pose, the clocks, the last summary

Answers: ``{"ok": true, ...}`` or ``{"ok": false, "error": "<one sentence naming the problem and the fix>"}``.
A request line is at most :data:`MAX_REQUEST_BYTES`; anything malformed is answered with an error, never a crash.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Optional

__all__ = ["Request", "RequestError", "parse_request", "encode", "MAX_REQUEST_BYTES", "COMMANDS", "FLEET_GUARD_KINDS"]

MAX_REQUEST_BYTES = 4096
COMMANDS = ("status", "start", "abort", "fleet_start", "fleet_release", "fleet_track", "fleet_guard", "fleet_state")
#: the guard events a fleet may raise on a vehicle (nrd.flight.guard.ACTIONS)
FLEET_GUARD_KINDS = ("fleet_abort", "separation")
_FLEET_START_KEYS = {"cmd", "placement", "duration_s", "controller"}
_MAX_REASON = 400
_START_KEYS = {"cmd", "traj", "controller", "period_s", "duration_s"}


class RequestError(ValueError):
    """A malformed control request (its text is the answer's ``error``)."""


@dataclass(frozen=True)
class Request:
    cmd: str
    traj: Optional[str] = None
    controller: Optional[str] = None
    period_s: Optional[float] = None
    duration_s: Optional[float] = None
    placement: Optional[dict] = None  #: fleet_start
    t_unix: Optional[float] = None  #: fleet_track
    kind: Optional[str] = None  #: fleet_guard
    reason: Optional[str] = None  #: fleet_guard


def _seconds(obj: dict, key: str) -> Optional[float]:
    v = obj.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0.1 <= v <= 3600.0:
        raise RequestError(f"{key} {v!r} is out of range; allowed: 0.1..3600 s or null")
    return float(v)


def parse_request(line: bytes) -> Request:
    """A :class:`Request` from one received line, or :class:`RequestError`."""
    if len(line) > MAX_REQUEST_BYTES:
        raise RequestError(f"request longer than {MAX_REQUEST_BYTES} bytes")
    try:
        obj = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RequestError(f"not a JSON request ({exc}); send one object per line, e.g. {{\"cmd\": \"status\"}}") \
            from None
    if not isinstance(obj, dict):
        raise RequestError("a request is a JSON object, e.g. {\"cmd\": \"status\"}")
    cmd = obj.get("cmd")
    if cmd not in COMMANDS:
        raise RequestError(f"unknown cmd {cmd!r}; allowed: {', '.join(COMMANDS)}")
    if cmd.startswith("fleet_"):
        return _fleet_request(cmd, obj)
    if cmd != "start":
        extra = sorted(set(obj) - {"cmd"})
        if extra:
            raise RequestError(f"{cmd} takes no arguments; got {', '.join(extra)}")
        return Request(cmd)
    extra = sorted(set(obj) - _START_KEYS)
    if extra:
        raise RequestError(f"unknown start argument(s) {', '.join(extra)}; allowed: traj, controller, period_s, "
                           "duration_s")
    traj, controller = obj.get("traj"), obj.get("controller")
    if traj is not None and (not isinstance(traj, str) or not traj):
        raise RequestError(f"traj {traj!r}: give a trajectory name (nrd trajectories lists them)")
    if controller is not None and (not isinstance(controller, str) or not controller):
        raise RequestError(f"controller {controller!r}: give a controller name or null")
    return Request("start", traj, controller, _seconds(obj, "period_s"), _seconds(obj, "duration_s"))


def _fleet_request(cmd: str, obj: dict) -> Request:
    allowed = {"fleet_start": _FLEET_START_KEYS, "fleet_track": {"cmd", "t_unix"},
               "fleet_guard": {"cmd", "kind", "reason"}}.get(cmd, {"cmd"})
    extra = sorted(set(obj) - allowed)
    if extra:
        raise RequestError(f"unknown {cmd} argument(s) {', '.join(extra)}; allowed: "
                           f"{', '.join(sorted(allowed - {'cmd'})) or 'none'}")
    if cmd == "fleet_start":
        placement = obj.get("placement")
        if not isinstance(placement, dict) or not isinstance(placement.get("trajectory"), str):
            raise RequestError("fleet_start needs a placement: an object with at least a trajectory name")
        if len(json.dumps(placement)) > MAX_REQUEST_BYTES // 2:
            raise RequestError("the placement is too large")
        controller = obj.get("controller")
        if controller is not None and (not isinstance(controller, str) or not controller):
            raise RequestError(f"controller {controller!r}: give a controller name or null")
        return Request(cmd, placement["trajectory"], controller, None, _seconds(obj, "duration_s"),
                       placement=dict(placement))
    if cmd == "fleet_track":
        t = obj.get("t_unix")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t) or t <= 0.0:
            raise RequestError(f"t_unix {t!r}: give the wall-clock time tracking starts at, s since 1970")
        return Request(cmd, t_unix=float(t))
    if cmd == "fleet_guard":
        kind, reason = obj.get("kind"), obj.get("reason")
        if kind not in FLEET_GUARD_KINDS:
            raise RequestError(f"kind {kind!r}: one of {', '.join(FLEET_GUARD_KINDS)}")
        if not isinstance(reason, str) or not reason or len(reason) > _MAX_REASON:
            raise RequestError(f"reason: a text of 1..{_MAX_REASON} characters")
        return Request(cmd, kind=kind, reason=reason)
    return Request(cmd)


def encode(answer: dict[str, Any]) -> bytes:
    """One answer line (NaN and infinities as null: strict JSON for any client)."""
    return (json.dumps(_finite(answer), separators=(",", ":"), default=str) + "\n").encode("utf-8")


def _finite(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {str(k): _finite(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_finite(x) for x in v]
    return v
