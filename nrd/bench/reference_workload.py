"""A fixed CPython workload: the yardstick that makes a speed figure comparable across machines.  Pure.

The machines this project runs on differ 2-5x for the same code (issue 17), so ``nrd bench sim`` and
``nrd bench loop`` time this workload in the same run and report their figures against it as well.
It is the mix the simulator and the daemon are made of: scalar float arithmetic in small functions
(a rigid body's RK4 steps on tuples), named-tuple creation, dict lookups, ``struct`` packing and a
CRC-like byte loop -- and nothing from nrd or sitl_mock, so optimising those never moves the yardstick.

**Frozen**: changing this module changes every normalised figure ever reported; add a new workload
instead.  :data:`REFERENCE_S_2026_12_18` is its median on the 2-core reference machine that day.
"""

from __future__ import annotations

import math
import statistics
import struct
import time
from typing import NamedTuple

__all__ = ["REFERENCE_S_2026_12_18", "reference_workload", "time_reference"]

#: median wall time of :func:`reference_workload` on the 2-core reference machine, 2026-12-18
REFERENCE_S_2026_12_18 = 0.048


class _Body(NamedTuple):
    p: tuple
    v: tuple
    q: tuple


def _deriv(v, q, f, k):
    w, x, y, z = q
    ax = 2.0 * (x * z + w * y) * f - k * v[0]
    ay = 2.0 * (y * z - w * x) * f - k * v[1]
    az = (1.0 - 2.0 * (x * x + y * y)) * f - 9.81 - k * v[2]
    return (ax, ay, az)


def _step(b: _Body, f: float, h: float) -> _Body:
    k = 0.1
    v = b.v
    a1 = _deriv(v, b.q, f, k)
    v2 = tuple(vi + 0.5 * h * ai for vi, ai in zip(v, a1))
    a2 = _deriv(v2, b.q, f, k)
    v3 = tuple(vi + 0.5 * h * ai for vi, ai in zip(v, a2))
    a3 = _deriv(v3, b.q, f, k)
    v4 = tuple(vi + h * ai for vi, ai in zip(v, a3))
    a4 = _deriv(v4, b.q, f, k)
    vn = tuple(vi + h / 6.0 * (p + 2.0 * q + 2.0 * r + s) for vi, p, q, r, s in zip(v, a1, a2, a3, a4))
    pn = tuple(pi + h * vi for pi, vi in zip(b.p, vn))
    return _Body(pn, vn, b.q)


def _crc(data: bytes) -> int:
    acc = 0xFFFF
    for byte in data:
        t = (byte ^ (acc & 0xFF)) & 0xFF
        t = (t ^ (t << 4)) & 0xFF
        acc = (acc >> 8) ^ (t << 8) ^ (t << 3) ^ (t >> 4)
    return acc


def reference_workload(n: int = 3000) -> float:
    """``n`` rounds of: one RK4 step, a dict lookup, a struct pack and a CRC of the packed bytes.  A checksum."""
    body = _Body((0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (math.cos(0.05), math.sin(0.05), 0.0, 0.0))
    table = {i: float(i) for i in range(64)}
    pack = struct.Struct("<Qfffffff").pack
    total = 0
    for i in range(n):
        body = _step(body, 9.9 + table[i & 63] * 1e-3, 0.002)
        frame = pack(i, *body.p, *body.v, body.q[0])
        total += _crc(frame)
    return total + body.p[2]


def time_reference(repeat: int = 5) -> float:
    """Median wall time of :func:`reference_workload` over ``repeat`` runs (after one warm-up), seconds."""
    reference_workload(300)
    samples = []
    for _ in range(max(1, int(repeat))):
        t0 = time.perf_counter()
        reference_workload()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)
