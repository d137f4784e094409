"""nrd.control.actuator_lag.CompiledActuatorModel (numba's kernels, issue #27) against the plain-Python
ActuatorModel: the same answers, bit for bit, after any sequence of operations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.control.actuator_lag import ActuatorModel, CompiledActuatorModel, LagParams
from nrd.control.compiled import kernels

K = kernels()
needs_kernels = pytest.mark.skipif(K is None, reason="numba's kernels are not available here (the plain-Python path "
                                                      "runs; nrd doctor says why)")

LAG = LagParams((0.004, 0.038, 0.038, 0.1), (0.0125, 0.051, 0.051, 0.0))  # yaw: a pure delay
U0 = (16.0, 0.0, 0.0, 0.0)

_OPS = st.lists(st.tuples(st.sampled_from(["tick", "resend", "burst", "ask", "ask_next", "many", "peek", "pending",
                                           "history", "tau", "reset"]),
                          st.floats(-0.06, 0.06, allow_nan=False)),
                min_size=1, max_size=80)


def _pair():
    a, b = ActuatorModel(LAG, U0), CompiledActuatorModel(LAG, U0, K)
    for m in (a, b):
        m.reset(U0, 0.0)
    return a, b


def _same_pending(pa, pb) -> None:
    w0a, acta, tea, cca, na = pa
    w0b, actb, teb, ccb, nb = pb
    assert w0a.tolist() == w0b.tolist() and acta.tolist() == actb.tolist() and na.tolist() == nb.tolist()
    for i in range(4):
        n = int(na[i])
        assert tea[i, :n].tolist() == teb[i, :n].tolist() and cca[i, :n].tolist() == ccb[i, :n].tolist()
    for arr in pb[:4]:  # the kernel's compiled types: C-ordered float64
        assert arr.flags.c_contiguous and arr.dtype == np.float64


@needs_kernels
@settings(max_examples=150, deadline=None)
@given(_OPS)
def test_any_sequence_of_operations_gives_the_same_floats(ops):
    """Ticks (applied + command), commands re-sent with earlier stamps (the override rule), bursts without a tick
    (the arrays grow), questions about the past (the kept states, interpolated), ahead (peek) and at the next tick's
    time (applied() then takes the kept answer), several at once (applied_many), the pending arrays, the free response, a new tau, a reset: every
    answer and state equal, float for float."""
    a, b = _pair()
    t, t_ask = 0.0, 0.0
    for k, (op, v) in enumerate(ops):
        c = (16.0 + 10.0 * v, v, -v, 0.1 * k)
        if op == "tick":
            t = round(t + 0.01, 10)
            assert a.applied(t) == b.applied(t)
            a.command(t, c)
            b.command(t, c)
        elif op == "resend":  # a command stamped before the last one: the later-stamped ones give way
            for m in (a, b):
                m.command(t + v, c)
        elif op == "burst":
            for j in range(20):
                for m in (a, b):
                    m.command(t + 0.001 * j, (c[0] + j, c[1], c[2], c[3]))
        elif op in ("ask", "ask_next"):
            t_ask = t + v if op == "ask" else round(t + 0.01, 10)
            assert a.applied_at(t_ask) == b.applied_at(t_ask)
        elif op == "many":  # the latency compensation's stage inputs in one call: applied_at of each
            times = [t + v, t + 0.5 * v, t, t + 0.004, t + 0.01]
            assert b.applied_many(np.array(times)).tolist() == [list(a.applied_at(x)) for x in times]
        elif op == "peek":
            assert a.peek(t + abs(v)) == b.peek(t + abs(v))
        elif op == "pending":
            _same_pending(a.pending_arrays(t), b.pending_arrays(t))
        elif op == "history":
            grid = (0.0, 0.02, 0.05, 0.11, 0.3)
            assert a.history_array(t, grid).tolist() == b.history_array(t, grid).tolist()
        elif op == "tau":
            lag = LagParams(LAG.dead_s, (0.0125, 0.051 * (1.0 + 10.0 * abs(v)), 0.051, 0.0))
            a.set_params(lag)
            b.set_params(lag)
        else:
            t = 1.0 + v
            a.reset(c, t)
            b.reset(c, t)
        assert a._t == b._t and list(a._w) == b._w


@needs_kernels
def test_a_model_never_moved_answers_its_start_and_keeps_no_state():
    """Before the first applied(): no time, nothing kept (ActuatorModel's -inf start), the start input everywhere."""
    a, b = ActuatorModel(LAG, U0), CompiledActuatorModel(LAG, U0, K)
    for m in (a, b):
        m.command(0.0, (20.0, 1.0, 0.0, 0.0))
    for t in (-1.0, 0.0, 0.05):
        assert a.applied_at(t) == b.applied_at(t) == U0
    assert a.applied(0.01) == b.applied(0.01) == U0  # the first applied() only sets the time
    assert a.applied(0.05) == b.applied(0.05)
    assert b.applied(0.05)[0] > U0[0] and math.isfinite(b.applied(0.05)[1])


@needs_kernels
def test_the_ring_keeps_the_last_64_states_as_the_deque():
    """Past 64 ticks the oldest state is dropped, in both: a question about a dropped time gets the oldest kept."""
    a, b = _pair()
    for k in range(1, 200):
        t = 0.01 * k
        for m in (a, b):
            m.applied(t)
            m.command(t, (16.0 + math.sin(k), math.cos(k), 0.0, 0.0))
    for t in (0.0, 1.0, 1.355, 1.36, 1.5, 1.985, 1.99, 2.5):
        assert a.applied_at(t) == b.applied_at(t)
