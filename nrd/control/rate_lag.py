"""In-flight estimate of the rate loop's time constant (roll and pitch), from the commands sent and the measured rates.  Pure.

nr-plus predicts with a model of PX4's rate loop, dead time d plus a first-order lag tau per channel
(:mod:`nrd.control.actuator_lag`).  A vehicle whose loop is slower than its config says (PX4's
MC_ROLLRATE_K / MC_PITCHRATE_K 0.6: tau 38 -> 90 ms on PX4 SITL, ``nrd identify``) leaves ~50 ms of lag the
prediction does not know, past the ~20-28 ms the 0.3 s horizon tolerates (docs/stability.md section 7): the
horizontal circle rides the rate box in a limit cycle.  A model too slow hurts as well (tau 90 ms on the 38 ms
loop leaves 2 ms of margin), so the estimate must be the plant's, not merely larger.

The command reaching the autopilot and the body rate the autopilot reports (ODOMETRY.rollspeed / pitchspeed,
its filtered gyro) are the rate loop's input and output: identifying that loop is an open-loop problem even
in closed-loop flight (the command is known exactly, whatever produced it).  Multiple models:

* candidates tau_j = s_j tau0 (tau0 the config's p, q tau; s_j geometric, ``ratio`` apart, from ``1 / span_down``
  to ``span_up``), dead time the config's;
* each candidate's response w_j to the commands sent, exact for the piecewise-constant delayed command:
  over a stretch of length h with command c active, w <- c + (w - c) exp(-h / tau_j);
* at each new pose (time t_p, measured rates m): residual r_j = hp(m) - hp(w_j(t_p)) per axis, hp = the signal
  minus its own first-order low-pass (``highpass_s``: a gyro bias, the loop's steady gain 1.04 of MC_*RATE_I's
  zero, a hover's offsets do not count), and cost J_j = low-pass (``window_s``) of r_j^2 summed over p and q;
* estimate s_hat = exp(the vertex of the parabola through log s and J at the best candidate and its
  neighbours), the applied factor s moving toward it with the time constant ``adapt_s``, only while adapting
  (in the air), after a full ``window_s`` of data, and while the rates are excited: the low-pass of hp(w)^2
  for the nominal candidate above ``excitation_radps``^2 (a hover teaches nothing and holds s).

``factor`` is s; nr-plus predicts with tau0 s on p and q (:meth:`nrd.control.nr_plus.NRPlusController.set_rate_tau`).
The slow adaptation (``adapt_s`` = 3 s against the tracking loop's 0.6 /s integral mode and its 1.7 Hz
critical mode) keeps the frozen-parameter analysis of docs/stability.md section 10 valid.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Optional, Sequence

import numpy as np

__all__ = ["RateLagEstimator", "candidate_factors"]

#: poses between two evaluations of the cost's minimum (10: every 0.1 s at 100 Hz; the factor moves every pose)
_TARGET_EVERY = 10


def candidate_factors(span_down: float, span_up: float, ratio: float) -> np.ndarray:
    """s_j: geometric from 1 / span_down to span_up, ``ratio`` apart, 1 among them."""
    for name, v in (("span_down", span_down), ("span_up", span_up), ("ratio", ratio)):
        if not (math.isfinite(v) and v > 1.0):
            raise ValueError(f"{name} must be > 1, got {v}")
    lo = -math.floor(math.log(span_down) / math.log(ratio) + 1e-9)
    hi = math.floor(math.log(span_up) / math.log(ratio) + 1e-9)
    return ratio ** np.arange(lo, hi + 1, dtype=float)


class RateLagEstimator:
    """s (the factor on the config's p, q time constant) from commanded and measured body rates (module docstring)."""

    def __init__(self, dead_s: Sequence[float], tau_s: Sequence[float], *, adapt_s: float = 3.0,
                 window_s: float = 4.0, highpass_s: float = 1.0, excitation_radps: float = 0.05,
                 span_down: float = 2.0, span_up: float = 4.0, ratio: float = 2.0 ** 0.25, kernels=None):
        """``dead_s`` / ``tau_s``: the config's [p, q] dead time and time constant (s, tau > 0).  ``kernels``:
        the compiled :mod:`nrd.control.kernels` (:func:`nrd.control.compiled.kernels`) to run each pose's
        arithmetic as :func:`~nrd.control.kernels.rate_lag_step`, or None for the numpy reference path (the two agree
        to rounding: tests/unit/test_rate_lag.py)."""
        if len(dead_s) != 2 or len(tau_s) != 2 or not all(math.isfinite(v) and v >= 0.0 for v in dead_s) \
                or not all(math.isfinite(v) and v > 0.0 for v in tau_s):
            raise ValueError(f"dead_s must be 2 numbers >= 0 and tau_s 2 numbers > 0 (s), got {dead_s}, {tau_s}")
        for name, v in (("adapt_s", adapt_s), ("window_s", window_s), ("highpass_s", highpass_s),
                        ("excitation_radps", excitation_radps)):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be > 0, got {v}")
        self.dead = (float(dead_s[0]), float(dead_s[1]))
        self.tau0 = np.asarray(tau_s, dtype=float)
        self.s = candidate_factors(span_down, span_up, ratio)
        self.log_s = np.log(self.s)
        self._nominal = int(np.argmin(np.abs(self.log_s)))
        self.tau = self.s[:, None] * self.tau0[None, :]  # (K, 2)
        self._inv_tau = 1.0 / self.tau
        self.adapt_s, self.window_s, self.highpass_s = float(adapt_s), float(window_s), float(highpass_s)
        self.excitation2 = float(excitation_radps) ** 2
        self.factor = 1.0
        self._step = getattr(kernels, "rate_lag_step", None)
        self.reset()

    def reset(self) -> None:
        """Forget the data (the factor found so far is kept: it describes the vehicle, not the flight)."""
        self._cmd: list[deque] = [deque(), deque()]  # per axis (t_effective, command), in time order
        self._active = [0.0, 0.0]
        self._w: Optional[np.ndarray] = None  # (K, 2) candidates' rate at _t
        self._t: Optional[float] = None
        self._m_lp = [0.0, 0.0]
        self._w_lp = np.zeros_like(self.tau)
        self.cost = np.zeros(len(self.s))
        self.excitation = 0.0
        self._seen_s = 0.0
        self._target: Optional[float] = None  # log s_hat, recomputed every _TARGET_EVERY updates
        self._n_since = 0

    @property
    def estimate(self) -> float:
        """s_hat: the factor the cost points at now (1 before any data)."""
        J = self.cost
        j = int(np.argmin(J))
        if self._seen_s <= 0.0:
            return 1.0
        if 0 < j < len(J) - 1:
            x0, x1, x2 = self.log_s[j - 1:j + 2]
            y0, y1, y2 = J[j - 1:j + 2]
            den = (x0 - x1) * (x0 - x2) * (x1 - x2)
            a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / den
            b = (x2 * x2 * (y0 - y1) + x1 * x1 * (y2 - y0) + x0 * x0 * (y1 - y2)) / den
            if a > 0.0:
                return float(math.exp(min(max(-b / (2.0 * a), x0), x2)))
        return float(self.s[j])

    @property
    def tau_s(self) -> tuple[float, float]:
        """The p, q time constants to predict with: tau0 s (s)."""
        return (float(self.tau0[0] * self.factor), float(self.tau0[1] * self.factor))

    def command(self, t_a: float, p: float, q: float) -> None:
        """Rates (p, q) commanded, reaching the autopilot at ``t_a``; each acts from t_a + d on."""
        if not (math.isfinite(p) and math.isfinite(q)):
            return
        for i, c in ((0, p), (1, q)):
            h = self._cmd[i]
            te = t_a + self.dead[i]
            while h and h[-1][0] >= te:  # a re-sent command overrides later-stamped ones
                h.pop()
            h.append((te, float(c)))

    def _advance(self, t1: float) -> None:
        """The candidates' rates from _t to t1 through the delayed commands (exact per stretch; both axes in one
        array operation per stretch where their dead times are equal, as PX4's roll and pitch)."""
        w, t = self._w, self._t
        hp, hq = self._cmd
        act = self._active
        if self.dead[0] == self.dead[1]:
            while hp and hp[0][0] <= t1:
                te, cp = hp.popleft()
                cq = hq.popleft()[1]
                if te > t:
                    c = np.array(act)
                    w = c + (w - c) * np.exp((t - te) * self._inv_tau)
                    t = te
                act = [cp, cq]
            if t1 > t:
                c = np.array(act)
                w = c + (w - c) * np.exp((t - t1) * self._inv_tau)
        else:
            for i in range(2):
                h, col, ti = self._cmd[i], w[:, i], t
                while h and h[0][0] <= t1:
                    te, c = h.popleft()
                    if te > ti:
                        col = act[i] + (col - act[i]) * np.exp((ti - te) * self._inv_tau[:, i])
                        ti = te
                    act[i] = c
                if t1 > ti:
                    col = act[i] + (col - act[i]) * np.exp((ti - t1) * self._inv_tau[:, i])
                w = w.copy()
                w[:, i] = col
        self._w, self._t, self._active = w, t1, act

    def _compiled_step(self, t_p: float, m_hp_p: float, m_hp_q: float, a_hp: float, a_c: float) -> float:
        """The arithmetic of :meth:`update` from the candidates' advance on, as one compiled call (in place);
        the commands that take over by ``t_p`` leave their queues here, as in :meth:`_advance`."""
        flat: list = []
        counts, starts = [0, 0], [0.0, 0.0]
        act = self._active
        for i, h in enumerate(self._cmd):
            times, values = [], []
            while h and h[0][0] <= t_p:
                te, c = h.popleft()
                times.append(te)
                values.append(c)
            counts[i], starts[i] = len(times), float(act[i])
            flat += times
            flat += values
            if values:
                act[i] = values[-1]
        ex = self._step(self._w, self._w_lp, self.cost, self._inv_tau, float(self._t), float(t_p),
                        np.array(flat, dtype=float), counts[0], counts[1], starts[0], starts[1],
                        float(m_hp_p), float(m_hp_q), float(a_hp), float(a_c), self._nominal)
        self._t = t_p
        return ex

    def update(self, t_p: float, rates_frd_radps: Optional[Sequence[float]], adapt: bool = True) -> float:
        """The factor s after the pose of time ``t_p`` (s, the controller's clock) with body rates
        ``rates_frd_radps`` (p, q, r; None or non-finite: nothing learnt).  ``adapt=False`` holds s."""
        if rates_frd_radps is None or len(rates_frd_radps) < 2:
            return self.factor
        mp, mq = float(rates_frd_radps[0]), float(rates_frd_radps[1])
        if not (math.isfinite(t_p) and math.isfinite(mp) and math.isfinite(mq)):
            return self.factor
        if self._w is None:
            first = [h[0][1] if h else 0.0 for h in self._cmd]
            self._active = [first[0], first[1]]
            self._w = np.tile(np.asarray(first, dtype=float), (len(self.s), 1))
            self._t = t_p
            self._m_lp = [mp, mq]
            self._w_lp = self._w.copy()
            return self.factor
        if t_p <= self._t:
            return self.factor
        dt = t_p - self._t
        a_hp = dt / (self.highpass_s + dt)
        a_c = dt / (self.window_s + dt)
        lp = self._m_lp
        lp[0] += a_hp * (mp - lp[0])
        lp[1] += a_hp * (mq - lp[1])
        if self._step is not None:
            ex = self._compiled_step(t_p, mp - lp[0], mq - lp[1], a_hp, a_c)
        else:
            self._advance(t_p)
            self._w_lp += a_hp * (self._w - self._w_lp)
            hp_w = self._w - self._w_lp
            r = np.array((mp - lp[0], mq - lp[1])) - hp_w
            self.cost += a_c * ((r * r).sum(axis=1) - self.cost)
            e0, e1 = hp_w[self._nominal]
            ex = float(e0 * e0 + e1 * e1)
        self.excitation += a_c * (ex - self.excitation)
        self._seen_s += dt
        if adapt and self._seen_s >= self.window_s and self.excitation >= self.excitation2:
            self._n_since += 1
            if self._target is None or self._n_since >= _TARGET_EVERY:  # the cost's minimum moves slowly
                self._target, self._n_since = math.log(self.estimate), 0
            k = dt / (self.adapt_s + dt)
            self.factor = math.exp(math.log(self.factor) + k * (self._target - math.log(self.factor)))
        return self.factor
