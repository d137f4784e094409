"""The control socket's protocol: one JSON object per line, one request and one answer per connection.  Pure.

Requests (``nrd ctl``)::

    {"cmd": "status"}
    {"cmd": "start", "traj": NAME, "controller": NAME|null, "period_s": S|null, "duration_s": S|null}
    {"cmd": "abort"}

Answers: ``{"ok": true, ...}`` or ``{"ok": false, "error": "<one sentence naming the problem and the fix>"}``.
A request line is at most :data:`MAX_REQUEST_BYTES`; anything malformed is answered with an error, never a crash.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Optional

__all__ = ["Request", "RequestError", "parse_request", "encode", "MAX_REQUEST_BYTES", "COMMANDS"]

MAX_REQUEST_BYTES = 4096
COMMANDS = ("status", "start", "abort")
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
