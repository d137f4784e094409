"""Every registered controller honours nrd.controllers.base.Controller; the registry is the one place names live.

:func:`check_contract` is the helper a new controller is held to (registered names are picked up
from :data:`nrd.controllers.registry.CONTROLLER_NAMES` automatically; the toy controller of
``tests/unit/toy_controller.py`` shows an outside module passing it and flying a mission with no
other change).  Independent of the adapters' code: the MAVLink codec packs and parses each
message, the guard judges each command, the reference is sampled here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.app.config import LoopConfig, load_app_config
from nrd.controllers import registry
from nrd.controllers.base import DIAGNOSTIC_COLUMNS, Controller, Setpoint
from nrd.controllers.registry import CONTROLLER_NAMES, ControllerEntry, controller_help, make_controller
from nrd.core.config import ConfigError
from nrd.core.frames import euler_from_quat, quat_from_euler
from nrd.flight.mission import MissionReference, MissionTimes
from nrd.link.codec import MavCodec
from nrd.link.timesync import TimeSync
from nrd.trajectories import make_trajectory

CFG = load_app_config(None)  # configs/sim.yaml
GUARD = CFG.make_guard()
TOY = ControllerEntry("tests.unit.toy_controller", "make", "toy: PX4 position setpoints 0.1 s ahead on the reference")

#: the `controller` switches beyond the paper, each with a value that switches it on, and the name
#: NRConfig.variants gives it (written out here, not read from the code)
VARIANT_SWITCHES = {
    "input_profile": (True, "input_profile"),
    "lag_compensation": (True, "lag_compensation"),
    "enhanced_feedforward": (True, "enhanced_feedforward"),
    "offset_ki_per_s": ((0.5, 0.5, 0.5, 0.0), "offset_rejection"),
    "latency_compensation": (True, "latency_compensation"),
    "horizons_s": ((0.8, 0.8, 0.4, 0.8), "channel_horizons"),
    "drag_n_per_mps": ((0.25, 0.25, 0.0), "drag"),
    "disturbance_observer_radps": (3.0, "disturbance_observer"),
}


# ------------------------------------------------------------------ a fake vehicle and the contract helper


@dataclass(frozen=True)
class FakePose:
    t_recv: float
    t_sample_s: float
    pos_ned_m: tuple
    vel_ned_mps: tuple
    quat_wxyz: tuple
    omega_frd_radps: tuple = (0.0, 0.0, 0.0)


class FakeVehicle:
    """What a controller may read of the vehicle-state cache: ``pose``, ``state_vector()`` and
    ``pose_time_s(pose, default_latency_s)`` (here: the pose's receive time, a zero-latency source)."""

    def __init__(self, pos, vel=(0.0, 0.0, 0.0), yaw=0.0, t=0.0):
        q = tuple(float(v) for v in quat_from_euler(0.0, 0.0, yaw))
        self.pose = FakePose(t, 1000.0 + t, tuple(pos), tuple(vel), q)

    def pose_time_s(self, pose=None, default_latency_s=0.0):
        return (pose or self.pose).t_recv

    def state_vector(self):
        p = self.pose
        return [*p.pos_ned_m, *p.vel_ned_mps, *euler_from_quat(p.quat_wxyz)]


def _numbers(fields: dict):
    for k, v in fields.items():
        for x in (v if isinstance(v, (list, tuple)) else [v]):
            yield k, x


def check_setpoint(sp, *, tracked: bool) -> None:
    """One setpoint: packable MAVLink, finite numbers, accepted by the guard, generic diagnostics."""
    assert isinstance(sp, Setpoint)
    bad = [(k, x) for k, x in _numbers(sp.fields) if not math.isfinite(float(x))]
    assert not bad, f"non-finite fields {bad}"
    frame = MavCodec(1, 191).pack(sp.name, target_system=1, target_component=1, **sp.fields)
    msgs = MavCodec(1, 1).feed(frame)
    assert [m.get_type() for m in msgs] == [sp.name]
    assert GUARD.validate_command(sp.fields) is None
    assert len(sp.u) == 4 and (all(math.isfinite(v) for v in sp.u) or all(math.isnan(v) for v in sp.u))
    if all(math.isfinite(v) for v in sp.u):  # a rate + thrust setpoint: the input is inside the controller's box
        assert GUARD.validate_command(sp.u) is None and math.isfinite(sp.throttle) and sp.saturation in (-1, 0, 1)
    assert set(sp.diagnostics) <= set(DIAGNOSTIC_COLUMNS)
    assert all(math.isfinite(float(v)) for v in sp.diagnostics.values())
    assert isinstance(sp.barrier_active, bool)
    if sp.r_future is not None:
        assert tracked and len(sp.r_future) == 4 and all(math.isfinite(float(v)) for v in sp.r_future)


def check_contract(ctrl, name: str, traj_name: str = "circle_horizontal", period_s=None) -> list[str]:
    """Drive ``ctrl`` as the daemon does (idle, track, reset, track, notes, describe); the notes drained."""
    assert isinstance(ctrl, Controller) and ctrl.name == name
    assert math.isfinite(ctrl.horizon_s) and ctrl.horizon_s >= 0.0
    ctrl.bind_timesync(TimeSync())  # no reply yet: no latency estimate
    traj = make_trajectory(traj_name, period_s=period_s)
    times = MissionTimes(takeoff_duration_s=1.0, settle_s=0.5, duration_s=3.0, return_duration_s=1.0)
    ground = (0.0, 0.0, 0.0)
    reference = MissionReference(traj, 0.0, ground, 0.0, times)
    drained = []
    check_setpoint(ctrl.idle(0.0, FakeVehicle(ground)), tracked=False)
    drained += ctrl.drain_notes()

    def fly(t0):
        out = []
        for k in range(40):
            t = t0 + 0.01 * k
            r = reference.sample(t)
            sp = ctrl.track(t, 0.01, FakeVehicle(r.pos_ned_m, r.vel_ned_mps, r.yaw_rad, t), reference)
            check_setpoint(sp, tracked=True)
            if sp.r_future is not None:  # r(t + T), T the declared horizon (no latency known yet)
                want = reference.sample(t + ctrl.horizon_s).output
                assert sp.r_future == pytest.approx(tuple(want), abs=1e-9)
            out.append(sp)
            drained.extend(ctrl.drain_notes())
        return out

    first = fly(reference.t_track)
    ctrl.reset()
    again = fly(reference.t_track)
    # reset: the next track starts afresh (the same inputs give the same commands)
    for a, b in zip(first, again):
        # flattened (key, number) pairs: pytest >= 9.2 refuses approx() of a dict holding lists (issue #26)
        assert a.name == b.name and [k for k, _ in _numbers(a.fields)] == [k for k, _ in _numbers(b.fields)]
        assert [float(x) for _, x in _numbers(a.fields)] == pytest.approx([float(x) for _, x in _numbers(b.fields)],
                                                                          abs=1e-9)
    assert ctrl.drain_notes() == []  # each note once
    desc = ctrl.describe()
    json.dumps(desc, allow_nan=False)
    assert isinstance(desc["controller_variants"], list) and isinstance(desc["controller_notes"], list)
    assert desc["controller_notes"] == drained
    assert math.isfinite(desc["controller_horizon_s"])
    return drained


# ------------------------------------------------------------------ every registered controller


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_registered_controller_honours_the_contract(name):
    check_contract(make_controller(name, CFG), name)
    assert controller_help(name) and "\n" not in controller_help(name)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_every_registered_controller_is_a_valid_loop_controller(name):
    assert LoopConfig(controller=name).controller == name


def test_the_registry_order_and_unknown_names():
    assert CONTROLLER_NAMES == ("nr", "nr-plus", "nr-variants", "px4", "px4-ff")
    for bad in ("NR", "nr_plus", ""):
        with pytest.raises(ConfigError) as err:
            make_controller(bad, CFG)
        assert all(n in str(err.value) for n in CONTROLLER_NAMES)
        with pytest.raises(ConfigError, match="choose one of nr, nr-plus, nr-variants, px4, px4-ff"):
            LoopConfig(controller=bad)


def test_reading_the_registry_imports_no_controller():
    import subprocess
    import sys

    code = ("import sys; from nrd.controllers.registry import CONTROLLER_NAMES, controller_help; "
            "[controller_help(n) for n in CONTROLLER_NAMES]; "
            "print(' '.join(sorted(sys.modules)))")
    loaded = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    heavy = [m for m in loaded if m == "numpy" or m.startswith(("nrd.control.", "nrd.controllers.nr", "nrd.controllers.px4"))]
    assert heavy == []


def test_a_rate_infeasible_reference_is_said_once_across_reset():
    # the fast tall lemniscate needs ~3.1 rad/s against the 0.8 rad/s box: nr-plus falls back to 0.8 s, once
    ctrl = make_controller("nr-plus", CFG)
    notes = check_contract(ctrl, "nr-plus", "lemniscate_vertical_tall", period_s=3.14)
    assert len(notes) == 1 and "horizon 0.8 s instead of 0.3 s" in notes[0]  # nr-plus's base horizon (docs/stability.md)
    assert ctrl.horizon_s == 0.8 and ctrl.describe()["controller_horizon_s"] == 0.8


def test_describe_carries_the_summary_fields():
    nr, plus, ff = (make_controller(n, CFG).describe() for n in ("nr", "nr-plus", "px4-ff"))
    assert nr["controller_variants"] == [] and nr["controller_horizon_s"] == 0.8
    assert nr["rate_limit_radps"] == [0.8, 0.8, 0.8] and nr["thrust_limits_n"] == [0.5, 27.0]
    assert {"input_profile", "lag_compensation", "latency_compensation"} <= set(plus["controller_variants"])
    assert plus["controller_horizon_s"] == CFG.nr_plus.horizon_s
    assert ff["controller_variants"] == [] and ff["controller_horizon_s"] == 0.0


# ------------------------------------------------------------------ nr is the paper's controller; nr-variants


@settings(max_examples=25, deadline=None)
@given(st.sets(st.sampled_from(sorted(VARIANT_SWITCHES)), min_size=1))
def test_nr_refuses_any_variant_and_nr_variants_flies_exactly_them(keys):
    ctl = dataclasses.replace(CFG.controller, **{k: VARIANT_SWITCHES[k][0] for k in keys})
    cfg = dataclasses.replace(CFG, controller=ctl)
    with pytest.raises(ConfigError) as err:
        make_controller("nr", cfg)
    msg = str(err.value)
    for k in VARIANT_SWITCHES:
        assert (f"controller.{k}" in msg) == (k in keys), (k, msg)
    assert "--controller nr-variants" in msg and "switch them off" in msg
    ctrl = make_controller("nr-variants", cfg)
    assert ctrl.name == "nr-variants"
    assert sorted(ctrl.describe()["controller_variants"]) == sorted(VARIANT_SWITCHES[k][1] for k in keys)


def test_nr_variants_with_nothing_switched_on_is_the_paper_controller():
    """Same commands as nr, tick for tick (the same code path)."""
    a, b = make_controller("nr", CFG), make_controller("nr-variants", CFG)
    traj = make_trajectory("circle_horizontal")
    for k in range(50):
        t = 0.01 * k
        v = FakeVehicle(traj.sample(t).pos_ned_m)
        assert a.track(t, 0.01, v, traj).fields == b.track(t, 0.01, v, traj).fields
    assert b.describe()["controller_variants"] == []


def test_every_bench_variants_run_builds_its_controller():
    """The one-variant runs fly nr-variants (nr would refuse them); parameter changes of the paper's stay nr."""
    from nrd.bench.variants import ABLATIONS, HORIZONS, VARIANTS, variant_config

    for label in list(VARIANTS) + list(ABLATIONS) + list(HORIZONS):
        name, cfg = variant_config(CFG, label)
        ctrl = make_controller(name, cfg)
        if name == "nr-variants":
            assert len(ctrl.describe()["controller_variants"]) == 1, label
        if name == "nr":
            assert cfg.controller.variants == (), label


def test_the_cli_turns_the_refusal_into_one_error_line_and_exit_2(tmp_path, capsys):
    from nrd.cli import main

    src = open("configs/sim.yaml", encoding="utf-8").read()
    line = "  latency_compensation: false    #"
    assert src.count(line) == 1
    cfg = tmp_path / "on.yaml"
    cfg.write_text(src.replace(line, "  latency_compensation: true     #"), encoding="utf-8")
    rc = main(["sim", "--config", str(cfg), "--controller", "nr", "--traj", "hover", "--duration", "2",
               "--log-root", str(tmp_path / "runs"), "--json"])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.startswith("nrd: error: ") and "controller.latency_compensation" in err and "nr-variants" in err
    assert len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------ a controller from outside nrd


def test_a_toy_controller_registered_with_one_line_passes_the_contract(monkeypatch):
    monkeypatch.setitem(registry.REGISTRY, "toy-lead", TOY)
    notes = check_contract(make_controller("toy-lead", CFG), "toy-lead")
    assert len(notes) == 2  # it says when it engages: once per track after a reset
    assert LoopConfig(controller="toy-lead").controller == "toy-lead"


def test_bench_plots_give_every_controller_a_fixed_colour():
    from nrd.bench.plots import COLORS, controller_color

    assert set(COLORS) == set(CONTROLLER_NAMES) and len(set(COLORS.values())) == len(COLORS)
    assert controller_color("toy-lead") == controller_color("toy-lead") not in COLORS.values()


# ------------------------------------------------------------------ a short lockstep mission per controller
# (the whole daemon: mission, guard, log and summary, through nrd.app.runner.run_sim)


def _mission(name, tmp_path):
    from nrd.app.runner import run_sim

    return run_sim(CFG, make_trajectory("hover"), name, duration_s=3.0, run_root=tmp_path)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_lockstep_mission_per_controller(name, tmp_path):
    s = _mission(name, tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s.get("abort_reason")
    assert s["controller"] == name and s["guard_events"] == []
    json.dumps(s)


def test_lockstep_mission_of_the_toy_controller(monkeypatch, tmp_path):
    monkeypatch.setitem(registry.REGISTRY, "toy-lead", TOY)
    s = _mission("toy-lead", tmp_path)
    assert s["outcome"] == "completed" and s["landed"] and s["disarmed"], s.get("abort_reason")
    assert s["controller"] == "toy-lead" and s["controller_horizon_s"] == 0.1
    events = [json.loads(x) for x in open(f"{s['log_dir']}/events.jsonl", encoding="utf-8")]
    said = [e for e in events if e.get("kind") == "controller"]
    assert len(said) == 1 and "aiming 0.1 s ahead" in said[0]["note"]
