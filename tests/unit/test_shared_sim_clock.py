"""SharedSimClock (nrd.core.clock): several tasks in lockstep on one simulated time, against an event list computed
here by brute force (every deadline of every task, sorted).

The rule under test (the class docstring): time stands still while any participant runs; once every participant
sleeps, ``world(t)`` runs once to the earliest deadline t and every sleeper due at t wakes; a sleep until now or
earlier returns at once; :meth:`leave` lets the others go on; a ``wake`` flag ends a sleep at the first ``step_s``
increment after it was set.  Periods are dyadic fractions (k / 64 s, step 1 / 1024 s) so every sum is exact."""

from __future__ import annotations

import asyncio
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.core.clock import SharedSimClock, Wake

STEP = 1.0 / 1024.0


def _run(coro):
    return asyncio.run(coro)


async def _participant(clock, name, deadlines, log, awake_checks, yields=2):
    """Sleep until each deadline in turn; while awake, yield to the loop (other tasks run) and check time stands."""
    try:
        for d in deadlines:
            await clock.sleep_until(d)
            t_wake = clock.now()
            log.append((t_wake, name, d))
            for _ in range(yields):  # awake across loop passes: the clock must not move meanwhile
                await asyncio.sleep(0)
            awake_checks.append((name, t_wake, clock.now()))
    finally:
        clock.leave()


async def _fleet(periods, counts, t0=0.0):
    world = []
    clock = SharedSimClock(t0, world=world.append, step_s=STEP)
    plans = {f"v{i}": [t0 + (k + 1) * p for k in range(n)] for i, (p, n) in enumerate(zip(periods, counts))}
    log, awake = [], []
    for _ in plans:
        clock.join()
    await asyncio.gather(*(_participant(clock, name, ds, log, awake) for name, ds in plans.items()))
    return plans, log, awake, world, clock


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 40), st.integers(1, 12)), min_size=1, max_size=5),
       st.sampled_from([0.0, 3.5, 100.0]))
def test_property_every_task_wakes_at_its_deadlines_in_time_order(spec, t0):
    periods = [k / 64.0 for k, _ in spec]
    counts = [n for _, n in spec]
    plans, log, awake, world, clock = _run(_fleet(periods, counts, t0))
    # brute force: the event list of every (time, task) and the distinct times the world must be advanced to
    events = sorted((d, name) for name, ds in plans.items() for d in ds)
    distinct = sorted({d for d, _ in events})
    # each task woke exactly at each of its own deadlines, in its order
    for name, ds in plans.items():
        assert [t for t, n, _ in log if n == name] == ds
        assert all(t == d for t, n, d in log if n == name)
    # globally in time order, with the same multiset of wakes at every time
    times = [t for t, _, _ in log]
    assert times == sorted(times)
    assert Counter((t, n) for t, n, _ in log) == Counter(events)
    # time never moved while a participant was awake (before and after its synchronous work and yields)
    assert all(before == after for _, before, after in awake)
    # world(t): once per distinct advance, strictly increasing, exactly the brute-force times
    assert world == distinct
    assert clock.now() == (distinct[-1] if distinct else t0)
    assert clock.participants == 0


def test_ties_wake_in_the_order_they_went_to_sleep():
    async def go():
        clock = SharedSimClock(0.0)
        order = []

        async def one(name):
            await clock.sleep_until(1.0)
            order.append((name, clock.now()))
            clock.leave()

        for _ in range(3):
            clock.join()
        await asyncio.gather(one("a"), one("b"), one("c"))
        return order

    assert _run(go()) == [("a", 1.0), ("b", 1.0), ("c", 1.0)]


def test_time_waits_for_an_awake_participant_and_leave_lets_the_others_go_on():
    async def go():
        world = []
        clock = SharedSimClock(0.0, world=world.append)
        clock.join()
        clock.join()
        released = asyncio.Event()
        woke = []

        async def sleeper():
            await clock.sleep_until(2.0)
            woke.append(clock.now())
            clock.leave()

        async def busy():  # awake (never sleeps on the clock) until released, then leaves
            await released.wait()
            clock.leave()

        ts = asyncio.ensure_future(sleeper())
        tb = asyncio.ensure_future(busy())
        for _ in range(20):
            await asyncio.sleep(0)
        stuck = (list(woke), list(world), clock.now(), ts.done())
        released.set()
        await asyncio.gather(ts, tb)
        return stuck, woke, world

    stuck, woke, world = _run(go())
    assert stuck == ([], [], 0.0, False)  # one participant awake: time stood still
    assert woke == [2.0] and world == [2.0]


def test_a_task_that_leaves_early_does_not_stop_the_longer_ones():
    plans, log, awake, world, _ = _run(_fleet([0.25, 0.5], [2, 6]))
    assert [t for t, n, _ in log if n == "v1"] == [0.5, 1.0, 1.5, 2.0, 2.5, 3.0]
    assert world == [0.25, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0]


def test_a_sleep_until_the_past_or_now_returns_at_once_without_moving_time():
    async def go():
        world = []
        clock = SharedSimClock(5.0, world=world.append)
        clock.join()
        clock.join()  # a second participant that stays awake: a blocking sleep would hang here
        await clock.sleep_until(1.0)
        await clock.sleep_until(5.0)
        w = Wake()
        await clock.sleep_until(4.0, w)
        return clock.now(), world

    now, world = _run(asyncio.wait_for(go(), timeout=5.0))
    assert now == 5.0 and world == []


def test_a_wake_already_set_returns_at_once_and_is_cleared():
    async def go():
        clock = SharedSimClock(1.0)
        clock.join()
        clock.join()  # the other never sleeps: only an immediate return can finish
        w = Wake()
        w.set()
        await clock.sleep_until(9.0, w)
        return clock.now(), w.is_set()

    assert _run(asyncio.wait_for(go(), timeout=5.0)) == (1.0, False)


def _increments(t_end):
    """The sleeper's own step chain 0, s, 2s, ... as the clock computes it (each from the last)."""
    x, out = 0.0, []
    while x < t_end:
        x = x + STEP
        out.append(x)
    return out


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 200), st.sampled_from(["event", "wake"]))
def test_property_wake_set_by_another_task_ends_the_sleep_at_the_next_step(k, kind):
    t_set = (k + 0.5) * STEP  # between two increments: no tie with the sleeper's own deadline

    async def go():
        world = []
        clock = SharedSimClock(0.0, world=world.append, step_s=STEP)
        flag = asyncio.Event() if kind == "event" else Wake()
        clock.join()
        clock.join()
        out = {}

        async def sleeper():
            await clock.sleep_until(10.0, flag)
            out["woke"] = clock.now()
            out["flag_after"] = flag.is_set()
            clock.leave()

        async def setter():
            await clock.sleep_until(t_set)
            out["set_at"] = clock.now()
            flag.set()
            await clock.sleep_until(t_set + 0.25)
            clock.leave()

        await asyncio.gather(sleeper(), setter())
        return out, world

    out, world = _run(asyncio.wait_for(go(), timeout=10.0))
    chain = _increments(t_set)
    assert out["set_at"] == t_set
    assert out["woke"] == chain[-1] and chain[-1] > t_set and (len(chain) < 2 or chain[-2] < t_set)
    assert out["flag_after"] is False  # cleared on the way out
    expected_world = sorted(set(chain) | {t_set, t_set + 0.25})
    assert world == expected_world


def test_a_wake_sleep_without_a_wake_ends_exactly_at_its_deadline():
    async def go():
        world = []
        clock = SharedSimClock(0.0, world=world.append, step_s=STEP)
        clock.join()
        w = Wake()
        await clock.sleep_until(10.3 * STEP, w)
        return clock.now(), world

    now, world = _run(go())
    assert now == 10.3 * STEP
    assert world == _increments(10.0 * STEP) + [10.3 * STEP]


def test_a_cancelled_sleeper_that_leaves_is_not_counted_asleep():
    async def go():
        clock = SharedSimClock(0.0)
        for _ in range(3):
            clock.join()
        moved = []

        async def doomed():
            try:
                await clock.sleep_until(5.0)
            finally:
                clock.leave()  # as nrd.fleet.runner does

        async def steady():
            await clock.sleep_until(1.0)
            clock.leave()

        released = asyncio.Event()

        async def busy():
            await released.wait()
            moved.append(clock.now())  # must still be 0: busy never slept
            clock.leave()

        td = asyncio.ensure_future(doomed())
        await asyncio.sleep(0)
        td.cancel()
        await asyncio.gather(td, return_exceptions=True)
        tasks = [asyncio.ensure_future(steady()), asyncio.ensure_future(busy())]
        for _ in range(10):
            await asyncio.sleep(0)
        released.set()
        await asyncio.gather(*tasks)
        return moved

    assert _run(asyncio.wait_for(go(), timeout=5.0)) == [0.0]
