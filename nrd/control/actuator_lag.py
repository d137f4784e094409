"""Actuator response model: dead time plus first-order lag per input channel (FOPDT).

PX4 does not apply a commanded body rate or thrust at once.  On the companion
link its rate loop answers a body-rate step like

    w(t) = w0 + (c - w0) (1 - exp(-(t - t_c - d) / tau))   for t > t_c + d,

with dead time d ~ 38-39 ms and tau ~ 51 ms on PX4 SIH quadx (the rate-step
recording, ../shared/px4_reference, README section 11; sitl_mock reproduces it).
Thrust follows the motors' first-order response (motor time constant) after
PX4's one-loop delay.  Per channel [thrust, p, q, r]:

    w'(t) = (c(t - d) - w(t)) / tau.

:class:`ActuatorModel` is the controller's open-loop copy of that plant (a Smith
predictor's internal model): it knows every command it sent, so the *applied*
input w at any time up to now + d is known without a measurement.  All times are
in the controller's clock at the autopilot (send time + uplink delay).

Exact for piecewise-constant commands: over an interval of length s with a
constant delayed command c,  w+ = c + (w - c) exp(-s / tau).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["LagParams", "ActuatorModel", "CompiledActuatorModel", "step_response", "foh_lag_step"]


@dataclass(frozen=True)
class LagParams:
    """Dead time and time constant of each channel [thrust, p, q, r] (s); tau 0 = no lag."""

    dead_s: tuple[float, float, float, float]
    tau_s: tuple[float, float, float, float]

    def __post_init__(self):
        for name in ("dead_s", "tau_s"):
            v = getattr(self, name)
            if len(v) != 4 or not all(math.isfinite(x) and x >= 0.0 for x in v):
                raise ValueError(f"LagParams.{name} must be 4 finite numbers >= 0 s, got {v}")

    @classmethod
    def none(cls) -> "LagParams":
        return cls((0.0,) * 4, (0.0,) * 4)


def step_response(s: float, dead_s: float, tau_s: float) -> float:
    """Response at ``s`` to a unit command step at 0: ``1 - exp(-(s - d)/tau)`` for s > d, else 0
    (tau = 0: a pure delay, 1 from s = d on; so d = tau = 0 is the held input, 1 everywhere)."""
    if tau_s <= 0.0:
        return 1.0 if s >= dead_s else 0.0
    if s <= dead_s:
        return 0.0
    return 1.0 - math.exp(-(s - dead_s) / tau_s)


def foh_lag_step(w0: float, c0: float, c1: float, h: float, tau_s: float) -> float:
    """w after ``h`` s of ``w' = (c - w)/tau`` with c linear from c0 to c1 (exact).

    Particular solution ``c(s) - tau k`` with k = (c1 - c0)/h, so
    ``w(h) = c1 - tau k + (w0 - c0 + tau k) exp(-h / tau)``.
    """
    if tau_s <= 0.0:
        return c1
    k = (c1 - c0) / h
    e = math.exp(-h / tau_s)
    return c1 - tau_s * k + (w0 - c0 + tau_s * k) * e


class ActuatorModel:
    """The applied input w(t) of the FOPDT plant, from the commands the controller sent.

    ``command(t_a, c)`` records that command c takes over at autopilot time t_a;
    ``applied(t)`` is w(t) for any t (exact, piecewise-constant delayed commands);
    ``history_response(t0, offsets)`` is w(t0 + s) if no further command were sent
    after the last one (what the prediction's "history" part needs); ``applied_at(t)`` is
    w(t) also for a t before the model's time (from the states it passed
    through: what latency compensation integrates over).
    """

    #: states kept for :meth:`applied_at` (one a tick: 0.64 s at 100 Hz)
    PAST = 64

    def __init__(self, params: LagParams, u0: Sequence[float]):
        self.params = params
        self._plans: dict = {}  # history_array's decay factors per grid
        self.reset(u0)

    def reset(self, u0: Sequence[float], t: float = -math.inf) -> None:
        u0 = tuple(float(v) for v in u0)
        self._t = t  # time of self._w
        self._w = list(u0)
        self._past = deque(maxlen=self.PAST)  # (t, w) the state passed through, in time order
        if t != -math.inf:
            self._past.append((t, tuple(u0)))
        # per channel: (t_effective = t_a + d, command) in time order; the last one before _t is the active one
        self._hist = [deque([(-math.inf, u0[i])]) for i in range(4)]
        self._pending = None  # (t0, arrays) of the last pending_arrays, until the next command or reset
        self._at = None  # (t, w) of the last applied_at, until the state or the commands change

    def set_params(self, params: LagParams) -> None:
        """Time constants changed in flight (the dead times must stay: the recorded commands' effective times
        were placed with them); the state and the recorded commands are kept."""
        if tuple(params.dead_s) != tuple(self.params.dead_s):
            raise ValueError(f"set_params changes tau only: dead_s {params.dead_s} differs from {self.params.dead_s}")
        self.params = params
        self._plans = {}
        self._pending = self._at = None

    def command(self, t_a: float, c: Sequence[float]) -> None:
        """Command ``c`` reaches the autopilot at ``t_a``; it acts from ``t_a + d`` on (per channel)."""
        d = self.params.dead_s
        self._pending = self._at = None
        for i in range(4):
            h = self._hist[i]
            te = t_a + d[i]
            while len(h) > 1 and h[-1][0] >= te:  # a re-sent command overrides later-stamped ones
                h.pop()
            h.append((te, float(c[i])))

    def _advance(self, i: int, w: float, t0: float, t1: float) -> float:
        """w of channel i from t0 to t1 through the recorded delayed commands (in time order: the last one
        at or before t0 is active at t0, each later one before t1 takes over at its time)."""
        return _lag_through(w, t0, t1, self.params.tau_s[i], self._hist[i])

    def applied(self, t: float) -> tuple[float, float, float, float]:
        """w(t); also moves the model's state to t when t is later than it (history before is dropped)."""
        if self._t == -math.inf:
            self._t, self._at = t, None
            return tuple(self._w)
        if t <= self._t:
            return tuple(self._w)
        memo = self._at  # applied_at(t) of a later t is peek(t): the same advance (latency compensation asks t_a)
        w = list(memo[1]) if memo is not None and memo[0] == t else \
            [self._advance(i, self._w[i], self._t, t) for i in range(4)]
        self._w, self._t, self._at = w, t, None
        self._past.append((t, tuple(w)))
        for h in self._hist:  # keep the command active at t and everything after
            while len(h) > 1 and h[1][0] <= t:
                h.popleft()
        return tuple(w)

    def applied_at(self, t: float) -> tuple[float, float, float, float]:
        """w(t) at any t: :meth:`peek` from the model's time on; before it, linear between the two states
        the model passed through around t (one a tick; exact at those times), the oldest one before them.
        The last answer is kept until the state or the commands change (a tick asks for the pose's time 4 times)."""
        memo = self._at
        if memo is not None and memo[0] == t:
            return memo[1]
        w = self._applied_at(t)
        self._at = (t, w)
        return w

    def _applied_at(self, t: float) -> tuple[float, float, float, float]:
        if t >= self._t or not self._past:
            return self.peek(t)
        past = self._past
        later = (self._t, tuple(self._w))
        for k in range(len(past) - 1, -1, -1):
            tk, wk = past[k]
            if tk <= t:
                t1, w1 = later
                if t1 <= tk:
                    return wk
                f = (t - tk) / (t1 - tk)
                return tuple(a + f * (b - a) for a, b in zip(wk, w1))
            later = (tk, wk)
        return past[0][1]

    def peek(self, t: float) -> tuple[float, float, float, float]:
        """w(t) for t >= the model's time, without moving the state."""
        if t <= self._t or self._t == -math.inf:
            return tuple(self._w)
        return tuple(self._advance(i, self._w[i], self._t, t) for i in range(4))

    def history_response(self, t0: float, offsets: Sequence[float]) -> list[list[float]]:
        """Free response at t0 + s (s in ``offsets``, increasing, >= 0) with the commands already sent.

        Up to ``t0 + d_i`` the applied input of channel i is fixed by the commands
        recorded so far; a new command recorded at ``t0`` takes over at ``t0 + d_i``.
        This is the part of w that a new command does not change: the recorded
        response for s <= d_i, then its free decay ``w(d_i) exp(-(s - d_i)/tau_i)``.
        Returns ``out[j][i]`` (offset j, channel i).
        """
        return self.history_array(t0, offsets).tolist()

    def history_array(self, t0: float, offsets: Sequence[float]) -> np.ndarray:
        """:meth:`history_response` as an (len(offsets), 4) array.  The decay factors of a grid are computed
        once (the controller's grid is fixed) and kept per ``tuple(offsets)``."""
        key = tuple(offsets)
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = self._plan(key)
        w0 = self.applied(t0)
        out = np.empty((len(key), 4))
        for i, (early, j_late, decay) in enumerate(plan):
            d = self.params.dead_s[i]
            w, t = w0[i], t0
            for j in early:  # s <= d: the recorded response
                t1 = t0 + key[j]
                if t1 > t:
                    w, t = self._advance(i, w, t, t1), t1
                out[j, i] = w
            if j_late < len(key):
                w_d = self._advance(i, w, t, t0 + d) if t0 + d > t else w
                out[j_late:, i] = w_d * decay
        return out

    def pending_arrays(self, t0: float):
        """The model moved to ``t0`` (:meth:`applied`) as arrays for a compiled free response
        (:func:`nrd.control.kernels.rung_solve`): (w(t0) (4), the command active at t0 (4), the later ones' times
        and values (4, P) each, padded with inf / 0, and their counts (4, int64)).  The arrays of one t0 are
        made once until the next :meth:`command` (every rung of a tick reads the same); treat them as read-only."""
        if self._pending is not None and self._pending[0] == t0:
            return self._pending[1]
        w0 = self.applied(t0)
        hist = self._hist
        p = max(1, max(len(h) for h in hist) - 1)
        te, cc, active, count = [], [], [], []
        for h in hist:  # plain lists, one array each at the end (element stores into numpy cost ~0.1 us each)
            n = len(h) - 1
            entries = iter(h)
            active.append(next(entries)[1])
            count.append(n)
            for t_e, c in entries:
                te.append(t_e)
                cc.append(c)
            if n < p:
                te.extend([math.inf] * (p - n))
                cc.extend([0.0] * (p - n))
        arrays = (np.array(w0, dtype=float), np.array(active, dtype=float), np.array(te, dtype=float).reshape(4, p),
                  np.array(cc, dtype=float).reshape(4, p), np.array(count, dtype=np.int64))
        self._pending = (t0, arrays)
        return arrays

    def _plan(self, offsets: tuple) -> list:
        """Per channel: (indices with s <= d, first index with s > d, exp(-(s - d)/tau) from there on;
        0 for tau = 0: the pure delay has no free response)."""
        plan = []
        for d, tau in zip(self.params.dead_s, self.params.tau_s):
            early = [j for j, s in enumerate(offsets) if s <= d]
            j_late = len(early)
            late = np.asarray(offsets[j_late:], dtype=float)
            decay = np.exp(-(late - d) / tau) if tau > 0.0 else np.zeros(len(late))
            plan.append((early, j_late, decay))
        return plan


class CompiledActuatorModel(ActuatorModel):
    """:class:`ActuatorModel` with its state in arrays and a tick's operations (command, applied, applied_at,
    peek, pending_arrays) as numba kernels (``nrd.control.kernels.act_*``, handed in as ``kernels``): the same
    operations in the same order, so the same floats (tests/unit/test_actuator_compiled.py, any sequence of
    operations).  nr-plus's compiled path uses it; the plain-Python path keeps :class:`ActuatorModel`.
    :meth:`history_array` (the plain-Python path's free response) reads the same state through the kernels."""

    #: commands kept per channel before the arrays grow (a tick adds one; applied() drops the ones taken over)
    CAPACITY = 16

    def __init__(self, params: LagParams, u0: Sequence[float], kernels):
        self._k = kernels
        super().__init__(params, u0)

    def reset(self, u0: Sequence[float], t: float = -math.inf) -> None:
        u0 = tuple(float(v) for v in u0)
        self._st = np.array([float(t), *u0])
        self._pt = np.zeros(self.PAST)
        self._pw = np.zeros((self.PAST, 4))
        self._pm = np.zeros(2, dtype=np.int64)
        if t != -math.inf:
            self._pt[0], self._pw[0], self._pm[1] = t, u0, 1
        self._hte = np.full((4, self.CAPACITY), math.inf)
        self._hc = np.zeros((4, self.CAPACITY))
        self._hte[:, 0] = -math.inf
        self._hc[:, 0] = u0
        self._hn = np.ones(4, dtype=np.int64)
        self._dead = np.array(self.params.dead_s, dtype=float)
        self._tau = np.array(self.params.tau_s, dtype=float)
        self._out = np.empty(4)
        self._pending = None
        self._at = None

    @property
    def _t(self) -> float:
        return float(self._st[0])

    @property
    def _w(self) -> list:
        return self._st[1:].tolist()

    def set_params(self, params: LagParams) -> None:
        super().set_params(params)
        self._tau = np.array(params.tau_s, dtype=float)

    def command(self, t_a: float, c: Sequence[float]) -> None:
        self._pending = self._at = None
        c = np.array([float(c[0]), float(c[1]), float(c[2]), float(c[3])])
        while not self._k.act_command(self._hte, self._hc, self._hn, self._dead, float(t_a), c):
            grow = self._hte.shape[1]
            self._hte = np.concatenate([self._hte, np.full((4, grow), math.inf)], axis=1)
            self._hc = np.concatenate([self._hc, np.zeros((4, grow))], axis=1)

    def applied(self, t: float) -> tuple[float, float, float, float]:
        st = self._st
        if st[0] == -math.inf:
            st[0], self._at = t, None
            return tuple(st[1:].tolist())
        if t <= st[0]:
            return tuple(st[1:].tolist())
        memo = self._at
        kept = memo is not None and memo[0] == t
        self._k.act_move(st, self._hte, self._hc, self._hn, self._tau, self._pt, self._pw, self._pm, float(t),
                         np.array(memo[1]) if kept else self._out, kept)
        self._at = None
        return tuple(st[1:].tolist())

    def _applied_at(self, t: float) -> tuple[float, float, float, float]:
        out = self._out
        self._k.act_applied_at(self._st, self._hte, self._hc, self._hn, self._tau, self._pt, self._pw, self._pm,
                               float(t), out)
        return tuple(out.tolist())

    def applied_many(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 4): :meth:`applied_at` at each of ``times`` (float64), in one call (the latency
        compensation's stage inputs); the kept answer is not touched."""
        out = np.empty((times.shape[0], 4))
        self._k.act_applied_many(self._st, self._hte, self._hc, self._hn, self._tau, self._pt, self._pw, self._pm,
                                 times, out)
        return out

    def peek(self, t: float) -> tuple[float, float, float, float]:
        out = self._out
        self._k.act_peek(self._st, self._hte, self._hc, self._hn, self._tau, float(t), out)
        return tuple(out.tolist())

    def _advance(self, i: int, w: float, t0: float, t1: float) -> float:
        n = int(self._hn[i])
        return _lag_through(w, t0, t1, self.params.tau_s[i], list(zip(self._hte[i, :n].tolist(),
                                                                      self._hc[i, :n].tolist())))

    def pending_arrays(self, t0: float):
        """As :meth:`ActuatorModel.pending_arrays` (copies, C-ordered: the kernel's compiled types), the commands
        after the active one in ``te[i, :count[i]]``, ``cc[i, :count[i]]`` (what lies beyond is not read)."""
        if self._pending is not None and self._pending[0] == t0:
            return self._pending[1]
        self.applied(t0)
        arrays = (self._st[1:].copy(), self._hc[:, 0].copy(), self._hte[:, 1:].copy(), self._hc[:, 1:].copy(),
                  self._hn - 1)
        self._pending = (t0, arrays)
        return arrays


def _lag_through(w: float, t0: float, t1: float, tau: float, entries) -> float:
    """w from t0 to t1 through one channel's recorded (effective time, command) ``entries`` (time order; entry 0
    the active one; the last one at or before t0 is active at t0, each later one before t1 takes over at its time)."""
    active = entries[0][1]
    t = t0
    for te, c in entries:
        if te <= t0:
            active = c
        elif te >= t1:
            break
        else:
            w = _lag(w, active, te - t, tau)
            t, active = te, c
    return _lag(w, active, t1 - t, tau)


def _lag(w: float, c: float, s: float, tau: float) -> float:
    if s <= 0.0:
        return w
    if tau <= 0.0:
        return c
    return c + (w - c) * math.exp(-s / tau)
