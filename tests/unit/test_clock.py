"""Injected clocks: SimClock advances the world (and stops early on a wake event); WallClock sleeps to deadlines."""

from __future__ import annotations

import asyncio
import time

from nrd.core.clock import SimClock, WallClock


def test_simclock_runs_the_world_to_the_deadline():
    seen = []
    c = SimClock(1.0, world=seen.append)
    asyncio.run(c.sleep_until(1.5))
    assert c.now() == 1.5 and seen == [1.5]
    asyncio.run(c.sleep_until(1.2))  # never goes back
    assert c.now() == 1.5 and seen == [1.5]


def test_simclock_wakes_at_the_first_step_after_the_event():
    async def go():
        ev = asyncio.Event()
        steps = []

        def world(t):
            steps.append(t)
            if t >= 0.0035:
                ev.set()  # "a pose arrived"

        c = SimClock(0.0, world=world, step_s=0.001)
        await c.sleep_until(0.010, wake=ev)
        return c.now(), steps, ev.is_set()

    t, steps, still_set = asyncio.run(go())
    assert abs(t - 0.004) < 1e-12 and len(steps) == 4 and not still_set


def test_wallclock_deadline_and_wake():
    async def go():
        c = WallClock()
        t0 = c.now()
        await c.sleep_until(t0 + 0.02)
        late = c.now() - (t0 + 0.02)
        ev = asyncio.Event()
        asyncio.get_running_loop().call_later(0.005, ev.set)
        t1 = c.now()
        await c.sleep_until(t1 + 1.0, wake=ev)
        woke_after = c.now() - t1
        t2 = c.now()
        await c.sleep_until(t2 + 0.01, wake=asyncio.Event())  # no event: returns at the deadline
        return late, woke_after, c.now() - t2

    late, woke_after, timeout_wait = asyncio.run(go())
    assert late >= 0.0  # never returns before the deadline
    assert woke_after < 0.5  # the event ended the wait long before the 1 s deadline
    assert timeout_wait >= 0.0095


def test_wake_ends_a_wallclock_sleep_in_one_hop_and_the_deadline_still_holds():
    from nrd.core.clock import Wake

    async def go():
        c = WallClock()
        loop = asyncio.get_running_loop()
        w = Wake()
        hops = []

        def count():  # one callback per loop pass until the sleeper returns
            hops.append(1)
            if not done:
                loop.call_soon(count)

        done = False

        def arrive():
            w.set()
            loop.call_soon(count)

        loop.call_later(0.005, arrive)
        t1 = c.now()
        await c.sleep_until(t1 + 1.0, wake=w)
        done = True
        woke_after = c.now() - t1
        cleared = not w.is_set()
        t2 = c.now()
        await c.sleep_until(t2 + 0.01, wake=Wake())  # never set: returns at the deadline
        w.set()  # set before the sleep: returns at once, cleared
        t3 = c.now()
        await c.sleep_until(t3 + 1.0, wake=w)
        return woke_after, cleared, c.now() - t2, c.now() - t3, len(hops), w.is_set()

    woke_after, cleared, timeout_wait, already, hops, still = asyncio.run(go())
    assert woke_after < 0.5 and cleared
    assert timeout_wait >= 0.0095
    assert already < 0.5 and not still
    assert hops <= 2  # the sleeper ran in the pass after set() (an Event under wait_for needs three)
