"""Seeded link-impairment model: latency, jitter, loss, duplication, reordering, garbage.

Pure and deterministic: :meth:`Impairment.schedule` maps one frame and its send
time to the deliveries it causes, drawing randomness only from the numpy
``Generator`` passed in.  Model, per frame (every probability independent,
Bernoulli per frame):

* **loss** with probability ``loss``: nothing is delivered.
* **delay** ``d = latency_s + J`` with ``J ~ N(0, jitter_s^2)`` (``jitter_kind``
  ``gaussian``) or ``J ~ U(-jitter_s, +jitter_s)`` (``uniform``, std
  ``jitter_s / sqrt(3)``), clipped at 0 (a frame never arrives before it is sent,
  so the mean exceeds ``latency_s`` when the jitter is comparable to it).
* **FIFO**: the channel does not reorder by itself: ``t_deliver = max(t_send + d,
  t_last)``, ``t_last`` being the previous in-order delivery (as a serial line or
  a single network path).  Jitter therefore never reorders frames.
* **reorder** with probability ``reorder``: the frame is held back by an extra
  ``U(0, reorder_window_s)`` and leaves the FIFO, so frames sent after it within
  the window overtake it.  Only enabled when ``reorder > 0``.
* **duplicate** with probability ``duplicate``: a second copy goes through the FIFO
  (after the original unless the original was reordered) with its own delay draw.
* **garbage** with probability ``garbage``: ``U{1..garbage_max_bytes}`` uniformly
  random bytes are prepended to the delivery (line noise between frames).
* **corrupt** with probability ``corrupt``: one uniformly chosen byte of the frame is
  XORed with a random non-zero mask (the receiver should count a bad CRC).

Each frame consumes a fixed block of 8 uniforms and 2 normals (then a variable
number only for garbage/corruption contents), so changing one probability keeps
the other draws of the same seed unchanged.  All parameters default to 0: the
identity channel, which draws nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from nrd.core.config import ConfigError, bounded, check_ranges, one_of

__all__ = ["ImpairmentConfig", "Impairment", "ImpairmentCounters"]


@dataclass(frozen=True)
class ImpairmentConfig:
    """One direction of a link's impairments (YAML section via nrd.core.config.from_mapping)."""

    latency_s: float = bounded(0.0, 0.0, 10.0, unit="s", doc="constant one-way delay")
    jitter_s: float = bounded(0.0, 0.0, 10.0, unit="s", doc="gaussian std or uniform half-width of the delay")
    jitter_kind: str = one_of("gaussian", ("gaussian", "uniform"))
    loss: float = bounded(0.0, 0.0, 1.0, doc="probability a frame is lost")
    duplicate: float = bounded(0.0, 0.0, 1.0, doc="probability a frame is delivered twice")
    reorder: float = bounded(0.0, 0.0, 1.0, doc="probability a frame is held back and overtaken")
    reorder_window_s: float = bounded(0.0, 0.0, 10.0, unit="s", doc="maximum extra hold of a reordered frame")
    garbage: float = bounded(0.0, 0.0, 1.0, doc="probability random bytes precede a frame")
    garbage_max_bytes: int = bounded(16, 1, 4096, unit="B")
    corrupt: float = bounded(0.0, 0.0, 1.0, doc="probability one byte of the frame is flipped")

    def __post_init__(self) -> None:
        check_ranges(self)
        if isinstance(self.garbage_max_bytes, float) or isinstance(self.garbage_max_bytes, bool):
            raise ConfigError("", "garbage_max_bytes", f"expected a whole number, got {self.garbage_max_bytes!r}")
        if self.jitter_kind not in ("gaussian", "uniform"):
            raise ConfigError("", "jitter_kind", f"{self.jitter_kind!r} is not allowed; choose one of gaussian, uniform")
        if self.reorder > 0.0 and self.reorder_window_s <= 0.0:
            raise ConfigError("", "reorder_window_s", "must be > 0 when reorder > 0 (how long a reordered frame is held)")

    @property
    def is_identity(self) -> bool:
        """True when the channel delivers every frame unchanged at its send time."""
        return not (self.latency_s or self.jitter_s or self.loss or self.duplicate or self.reorder or self.garbage or self.corrupt)


@dataclass
class ImpairmentCounters:
    frames: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    garbage_frames: int = 0
    garbage_bytes: int = 0
    corrupted: int = 0


@dataclass
class Impairment:
    """Stateful (FIFO tail) but deterministic impairment of one direction."""

    config: ImpairmentConfig = field(default_factory=ImpairmentConfig)
    rng: np.random.Generator | None = None
    counters: ImpairmentCounters = field(default_factory=ImpairmentCounters)
    _t_last: float = field(default=float("-inf"), init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.config.is_identity and not isinstance(self.rng, np.random.Generator):
            raise ValueError("an impairment with non-zero parameters needs a seeded numpy Generator (rng=np.random.default_rng(seed))")

    def _delay(self, u: float, z: float) -> float:
        cfg = self.config
        if cfg.jitter_kind == "gaussian":
            d = cfg.latency_s + cfg.jitter_s * z
        else:
            d = cfg.latency_s + cfg.jitter_s * (2.0 * u - 1.0)
        return d if d > 0.0 else 0.0

    def schedule(self, frame: bytes, t_send: float) -> list[tuple[float, bytes]]:
        """Deliveries ``[(t_deliver, bytes), ...]`` caused by sending ``frame`` at ``t_send``."""
        cfg = self.config
        c = self.counters
        c.frames += 1
        if cfg.is_identity:
            self._t_last = max(self._t_last, t_send)
            return [(t_send, frame)]
        rng = self.rng
        u = rng.random(8).tolist()  # Python floats: delivery times stay plain floats
        z = rng.standard_normal(2).tolist()
        if u[0] < cfg.loss:
            c.lost += 1
            return []
        data = frame
        if u[4] < cfg.corrupt and len(frame) > 0:
            c.corrupted += 1
            buf = bytearray(frame)
            buf[int(rng.integers(len(buf)))] ^= int(rng.integers(1, 256))
            data = bytes(buf)
        if u[3] < cfg.garbage:
            n = int(rng.integers(1, cfg.garbage_max_bytes + 1))
            c.garbage_frames += 1
            c.garbage_bytes += n
            data = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes() + data
        t_nominal = t_send + self._delay(u[5], z[0])
        out: list[tuple[float, bytes]] = []
        if u[2] < cfg.reorder:
            c.reordered += 1
            out.append((t_nominal + cfg.reorder_window_s * u[7], data))
        else:
            t = max(t_nominal, self._t_last)
            self._t_last = t
            out.append((t, data))
        if u[1] < cfg.duplicate:
            c.duplicated += 1
            t2 = max(t_send + self._delay(u[6], z[1]), self._t_last)
            self._t_last = t2
            out.append((t2, data))
        return out
