"""The per-stage tick breakdown (nrd.daemon.stages): the sums it must honour, and a lockstep flight's summary."""

from __future__ import annotations

import math

from nrd.daemon.stages import COMPUTE_STAGES, STAGES, TickStages


def test_the_tick_is_the_sum_of_the_stages_inside_it_and_receive_is_outside():
    st = TickStages()
    # receive 1 ms, state 2 ms (between ticks), then 10..70 us inside the tick
    st.add([1e-3, 2e-3, 10e-6, 20e-6, 30e-6, 40e-6, 50e-6, 60e-6, 70e-6])
    s = st.summary()
    assert set(s) == set(STAGES) | {"tick"}
    assert math.isclose(s["tick"]["median"], 280.0, rel_tol=1e-9)  # 10 + 20 + ... + 70 us
    assert math.isclose(s["receive"]["median"], 1000.0) and math.isclose(s["state"]["median"], 2000.0)
    assert s["tick"]["n"] == 1


def test_no_tick_no_summary_and_quantiles_per_stage():
    st = TickStages()
    assert st.summary() is None
    for k in range(1, 101):  # the controller stage takes k us in tick k
        st.add([0.0, 0.0, 0.0, 0.0, 0.0, k * 1e-6, 0.0, 0.0, 0.0])
    s = st.summary()
    assert math.isclose(s["controller"]["median"], 50.5)  # numpy's linear interpolation of 1..100
    assert math.isclose(s["controller"]["max"], 100.0)
    assert s["link"]["median"] == 0.0


def test_a_lockstep_flight_reports_its_stages_and_they_add_up_to_compute(tmp_path):
    from nrd.app.config import load_app_config
    from nrd.app.runner import run_sim
    from nrd.trajectories import make_trajectory

    cfg = load_app_config(None)
    s = run_sim(cfg, make_trajectory("hover"), "nr", duration_s=1.0, seed=3, run_root=tmp_path)
    stages = s["tick_stages_us"]
    assert stages is not None and stages["tick"]["n"] > 50  # the streaming ticks of a 1 s hover mission
    for name in STAGES:
        assert stages[name]["median"] is not None and stages[name]["median"] >= 0.0, name
    # every streaming tick sent a setpoint through the controller and the session
    assert stages["controller"]["median"] > 0.0 and stages["send"]["median"] > 0.0
    assert stages["receive"]["median"] > 0.0  # the mock's stream arrives between ticks
    assert stages["viewer"]["max"] == 0.0  # no live view
    # medians do not add, but no stage inside compute can exceed the whole tick's maximum
    assert all(stages[n]["max"] <= stages["tick"]["max"] + 1e-6 for n in COMPUTE_STAGES)
