"""Motion-capture model: what an OptiTrack / Qualisys system streams of the TRUE body pose (pure, no I/O, no clock).

A capture happens on the grid ``t_k = k / rate_hz`` (k = 0, 1, ...); frame ``k`` describes the truth held at
``t_k`` (zero-order hold of the states passed to :meth:`MocapModel.step`) and is sent at
``t_send = t_k + latency_s (+ mocap_latency_spike extra) + |N(0, jitter_std_s^2)|``, clamped to the previous send
time (a mocap system never reorders its frames).  The pose is re-expressed in the stream's world frame with
:func:`nrd.core.frames.mocap_from_ned` / :func:`nrd.core.frames.quat_mocap_from_ned_frd` (the only sign flips),
then:

* position ``+ N(0, pos_noise_std_m^2)`` per axis;
* attitude ``q = q_true (x) q_yaw (x) exp(delta / 2)``: ``q_yaw`` the rigid body's creation error, a rotation by
  ``yaw_offset_deg`` about the stream's UP axis (right-handed: positive is counter-clockwise seen from above, so
  the NED yaw read back is the true yaw MINUS the offset), ``delta ~ N(0, att_noise_std_rad^2)`` per body axis.

Random numbers: one uniform (frame loss) and 7 standard normals (jitter, position, attitude) per capture, drawn in
blocks, whether or not the frame is lost or the noise is zero: the sequence depends only on the seed and k.

Events (scenario ``events``; the model applies them from the list it is given, at the capture time):
``mocap_dropout`` (no frames), ``mocap_tracking_loss`` (frames sent, ``tracking_valid`` False and pose NaN, as
QTM sends an untracked body; the NatNet server encodes it its own way), ``mocap_latency_spike`` (``latency_s``
extra), each over ``[t_s, t_s + duration_s)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Iterable, Optional, Sequence

import numpy as np

from nrd.core.config import ConfigError, bounded, check_ranges, one_of
from nrd.core.frames import MOCAP_UP_AXES, mocap_from_ned, quat_mocap_from_ned_frd, quat_multiply_tuple

__all__ = ["MocapConfig", "MocapFrame", "MocapModel", "MOCAP_EVENT_KINDS", "PROTOCOL_FRAMES", "PROTOCOLS",
           "group_captures", "stream_frame"]

#: scenario event kinds the model applies
MOCAP_EVENT_KINDS = ("mocap_dropout", "mocap_tracking_loss", "mocap_latency_spike")
#: each protocol's default world frame: Motive streams Y-up unless told otherwise, QTM is Z-up
PROTOCOL_FRAMES = {"natnet": "y-up", "qtm": "z-up"}
PROTOCOLS = tuple(PROTOCOL_FRAMES)
#: captures per block of random numbers
_BLOCK = 256
_NAN3 = (math.nan,) * 3
_NAN4 = (math.nan,) * 4


@dataclass(frozen=True)
class MocapConfig:
    """The mocap system (scenario YAML section ``mocap``)."""

    rate_hz: float = bounded(120.0, 1.0, 1000.0, unit="Hz", doc="capture rate")
    latency_s: float = bounded(0.004, 0.0, 1.0, unit="s", doc="capture -> send")
    jitter_std_s: float = bounded(0.0005, 0.0, 0.1, unit="s", doc="send time + |N(0, std^2)|")
    frame: Optional[str] = one_of(None, MOCAP_UP_AXES, doc="streamed world frame; null: the protocol's default")
    yaw_offset_deg: float = bounded(0.0, -180.0, 180.0, unit="deg",
                                    doc="rigid body created yawed: streamed attitude turned about the up axis")
    pos_noise_std_m: float = bounded(0.0002, 0.0, 0.1, unit="m", doc="position noise per axis")
    att_noise_std_rad: float = bounded(0.001, 0.0, 0.5, unit="rad", doc="attitude noise per body axis")
    body_name: str = "nrd_quad"
    body_id: int = bounded(1, 0, 2**31 - 1, doc="NatNet rigid-body id")
    clock_hz: int = bounded(10_000_000, 1000, 10**12, unit="Hz", doc="NatNet high-resolution clock")
    drop_probability: float = bounded(0.0, 0.0, 1.0, doc="independent frame loss")

    def __post_init__(self) -> None:
        if self.frame is None:  # check_ranges refuses the None of the choice: check the rest on a copy
            check_ranges(dataclasses.replace(self, frame=MOCAP_UP_AXES[0]))
        else:
            check_ranges(self)
        name = self.body_name
        if not isinstance(name, str) or not 0 < len(name) <= 63 or not all(c.isalnum() or c in "_-. " for c in name):
            raise ConfigError("", "body_name", f"{name!r}: 1..63 letters, digits, '_', '-', '.' or spaces")


def stream_frame(config: MocapConfig, protocol: str) -> str:
    """The world frame a ``protocol`` ('natnet' | 'qtm') server streams in: ``config.frame`` or its default."""
    if protocol not in PROTOCOL_FRAMES:
        raise ValueError(f"mocap protocol {protocol!r}: choose one of {', '.join(PROTOCOLS)}")
    return config.frame or PROTOCOL_FRAMES[protocol]


@dataclass(frozen=True, slots=True)
class MocapFrame:
    """One streamed frame: ``pos`` (m) and ``quat_wxyz`` (body attitude) in the stream's world frame; NaN when
    ``tracking_valid`` is False.  Times are mock seconds."""

    frame_number: int
    t_capture_s: float
    t_send_s: float
    body_id: int
    body_name: str
    pos: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]
    tracking_valid: bool


@dataclass
class _Window:
    start_s: float
    end_s: float
    extra_s: float = 0.0


class MocapModel:
    """Frames of the truth on the capture grid (see the module docstring).  ``frame``: 'y-up' | 'z-up'."""

    def __init__(self, config: MocapConfig, rng: np.random.Generator, frame: str, events: Iterable = ()):
        if frame not in MOCAP_UP_AXES:
            raise ValueError(f"mocap frame {frame!r}: choose one of {', '.join(MOCAP_UP_AXES)}")
        self.config = config
        self.frame = frame
        self._rng = rng
        self._rate = float(config.rate_hz)
        self._k = 0
        self._last_send_s = -math.inf
        self._held: Optional[tuple] = None
        self._last_t_s = -math.inf
        self._uniform: list[float] = []
        self._normal: list[list[float]] = []
        self._i = _BLOCK
        half = math.radians(config.yaw_offset_deg) / 2.0
        up = (0.0, 1.0, 0.0) if frame == "y-up" else (0.0, 0.0, 1.0)
        self._q_yaw = None if half == 0.0 else (math.cos(half), *(math.sin(half) * u for u in up))
        self._windows: dict[str, list[_Window]] = {k: [] for k in MOCAP_EVENT_KINDS}
        for ev in events:
            if ev.kind in self._windows:
                extra = float(getattr(ev, "latency_s", 0.0))
                self._windows[ev.kind].append(_Window(ev.t_s, ev.t_s + ev.duration_s, extra))
        self.captured = 0
        self.dropped = 0

    @property
    def next_capture_s(self) -> float:
        return self._k / self._rate

    def step(self, t_s: float, pos_ned_m: Sequence[float], quat_wxyz_ned_frd: Sequence[float]) -> list[MocapFrame]:
        """Record the truth at ``t_s`` (non-decreasing) and return every frame captured at or before ``t_s``."""
        if t_s < self._last_t_s:
            raise ValueError(f"mocap step times must not decrease: {t_s} s after {self._last_t_s} s")
        self._last_t_s = t_s
        current = (pos_ned_m, quat_wxyz_ned_frd)
        held = self._held or current
        self._held = current
        out = []
        limit = t_s * self._rate + 1e-9
        while self._k <= limit:
            t_c = self._k / self._rate
            frame = self._capture(self._k, t_c, *(current if t_c >= t_s - 1e-12 else held))
            if frame is not None:
                out.append(frame)
            self._k += 1
        return out

    # --- one capture ------------------------------------------------------------------------

    def _draw(self) -> tuple[float, list[float]]:
        if self._i >= _BLOCK:
            self._uniform = self._rng.random(_BLOCK).tolist()
            self._normal = self._rng.standard_normal((_BLOCK, 7)).tolist()
            self._i = 0
        i = self._i
        self._i += 1
        return self._uniform[i], self._normal[i]

    def _active(self, kind: str, t_c: float) -> list[_Window]:
        windows = self._windows[kind]
        return [w for w in windows if w.start_s <= t_c < w.end_s] if windows else windows

    def _capture(self, k: int, t_c: float, pos_ned_m, quat_ned_frd) -> Optional[MocapFrame]:
        cfg = self.config
        u, n = self._draw()
        self.captured += 1
        if u < cfg.drop_probability or self._active("mocap_dropout", t_c):
            self.dropped += 1
            return None
        latency = cfg.latency_s + sum(w.extra_s for w in self._active("mocap_latency_spike", t_c))
        t_send = max(t_c + latency + abs(n[0]) * cfg.jitter_std_s, self._last_send_s)
        self._last_send_s = t_send
        if self._active("mocap_tracking_loss", t_c):
            return MocapFrame(k, t_c, t_send, cfg.body_id, cfg.body_name, _NAN3, _NAN4, False)
        x, y, z = mocap_from_ned(pos_ned_m, self.frame)
        sp = cfg.pos_noise_std_m
        pos = (x + sp * n[1], y + sp * n[2], z + sp * n[3])
        q = quat_mocap_from_ned_frd(quat_ned_frd, self.frame)
        if self._q_yaw is not None:
            q = quat_multiply_tuple(q, self._q_yaw)
        sa = cfg.att_noise_std_rad
        if sa > 0.0:
            q = quat_multiply_tuple(q, _quat_exp(0.5 * sa * n[4], 0.5 * sa * n[5], 0.5 * sa * n[6]))
        w, qx, qy, qz = q
        norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
        return MocapFrame(k, t_c, t_send, cfg.body_id, cfg.body_name, pos,
                          (w / norm, qx / norm, qy / norm, qz / norm), True)


def group_captures(per_body: Sequence[Sequence[MocapFrame]]) -> list[tuple[MocapFrame, ...]]:
    """Several bodies' frames (each body's own :meth:`MocapModel.step` list, every model stepped to the same time on
    the same capture grid) as one tuple per capture, in frame-number order, bodies in ``per_body`` order.  A body
    whose model dropped that capture is absent from its tuple; a capture every model dropped gives none.  One
    capture is one multi-body frame (Motive and QTM send every rigid body in one frame): it goes out when its last
    body is due, ``max(t_send_s)``."""
    if len(per_body) == 1:
        return [(f,) for f in per_body[0]]
    groups: dict[int, list[MocapFrame]] = {}
    for frames in per_body:
        for f in frames:
            groups.setdefault(f.frame_number, []).append(f)
    return [tuple(groups[k]) for k in sorted(groups)]


def _quat_exp(hx: float, hy: float, hz: float) -> tuple[float, float, float, float]:
    """exp((0, h)) = (cos|h|, sin|h| h / |h|): the rotation by 2 h."""
    a = math.sqrt(hx * hx + hy * hy + hz * hz)
    if a < 1e-12:
        return (1.0, hx, hy, hz)
    s = math.sin(a) / a
    return (math.cos(a), s * hx, s * hy, s * hz)
