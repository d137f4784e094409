"""The compiled path (nrd.control.kernels, numba) against the plain-Python reference path it replaces (issue #27).

Two independent implementations of the same equations: the reference (nrd.control.nonlinear_predictor.rk4_outputs,
solve4, nrd.control.nr_plus's _solve on lists and numpy) and the array kernels.  They must agree to rounding over
randomised states, inputs, profiles and option sets; both are also checked against physics elsewhere
(tests/unit/test_nr_variants.py, test_nonlinear_predictor.py run on whichever path this machine has).
"""

from __future__ import annotations

import dataclasses
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from nrd.control.compiled import Backend, backend, cache_dir, kernels
from nrd.control.nonlinear_predictor import rk4_outputs, solve4
from nrd.control.nr_flow import NRConfig, wrap_yaw
from nrd.control.nr_plus import Measurement, NRPlusController, nr_plus_config
from nrd.control.reference_inputs import ReferenceInputs
from nrd.trajectories import make_trajectory

needs_kernels = pytest.mark.skipif(kernels() is None, reason=f"compiled path not available: {backend().reason}")

#: agreement of the two paths: relative to the value, or absolute near zero
RTOL, ATOL = 1e-9, 1e-10


def _close(a, b, rtol=RTOL, atol=ATOL) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return bool(np.all(np.abs(a - b) <= atol + rtol * np.abs(b)))


@needs_kernels
@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 7), st.booleans())
def test_predict_solve_matches_rk4_outputs_and_solve4(seed, n, per_channel):
    rng = np.random.default_rng(seed)
    m = 2 * n + 1
    steps = np.sort(rng.integers(1, n + 1, 4)) if per_channel else np.full(4, n)
    steps[rng.integers(0, 4)] = n
    steps = steps.astype(np.int64)
    x = rng.normal(0.0, [1, 1, 1, 1, 1, 1, 0.3, 0.3, 2.0])
    u = np.array([rng.uniform(5.0, 30.0), *rng.normal(0.0, 1.0, 3)])
    base, gain = rng.normal(0.0, 0.5, (m, 4)), rng.uniform(0.0, 1.0, (m, 4))
    acc, target = rng.normal(0.0, 1.0, (m, 3)), rng.normal(0.0, 1.0, 4) * [1, 1, 1, 4]
    h, mass = rng.uniform(0.02, 0.2), rng.uniform(0.5, 3.0)
    rho, J = rk4_outputs(x.tolist(), u.tolist(), base.tolist(), gain.tolist(), h, tuple(int(v) for v in steps),
                         mass, 9.81, acc.tolist())
    e = [target[i] - rho[i] for i in range(3)] + [wrap_yaw(target[3] - rho[3])]
    out = kernels().predict_solve(x, u, base, gain, h, steps, 1.0 / mass, 9.81, acc, target, np.zeros(13))
    assert out[12] == 0.0
    assert _close(out[0:4], rho) and _close(out[4:8], e)
    assert _close(out[8:12], solve4(J, e), rtol=1e-7, atol=1e-9)  # a solve: the condition number counts


@needs_kernels
def test_a_singular_jacobian_is_refused_on_both_paths():
    z = np.zeros((5, 4))
    out = kernels().predict_solve(np.zeros(9), np.zeros(4), z, np.ones((5, 4)), 0.1,
                                  np.array([2, 2, 2, 2], dtype=np.int64), 1.0, 9.81, np.zeros((5, 3)), np.zeros(4),
                                  np.zeros(13))
    assert out[12] == 1.0
    rho, J = rk4_outputs([0.0] * 9, [0.0] * 4, z.tolist(), np.ones((5, 4)).tolist(), 0.1, (2, 2, 2, 2), 1.0)
    with pytest.raises(np.linalg.LinAlgError):
        solve4(J, [0.1] * 4)


#: option sets of nr-plus that change what a rung computes (each on the recommended set, x500v2's numbers)
VARIANTS = {
    "recommended": {},
    "clip": {"profile_limit": "clip"},
    "no lag": {"lag_compensation": False},
    "no profile": {"input_profile": False},
    "no drag, no observer": {"drag_n_per_mps": (0.0, 0.0, 0.0), "disturbance_observer_radps": 0.0},
    "per-channel horizons": {"horizons_s": (0.4, 0.4, 0.6, 0.2), "rk4_step_s": 0.2},
    "no latency compensation": {"latency_compensation": False},
    "one horizon, no ladder": {"large_error_horizon_s": 0.0, "mid_error_horizon_s": 0.0},
}


def _fly_pair(overrides: dict, seed: int, ticks: int = 400, kick: bool = True):
    """The same controller on both paths, fed the same perturbed states along the tall lemniscate (the ladder
    engages on the kicks): the commands of both, tick by tick."""
    cfg = nr_plus_config(NRConfig(), **overrides)
    traj = make_trajectory("lemniscate_vertical_tall", period_s=6.28)
    outs = []
    for compiled in (None, False):
        ctl = NRPlusController(cfg, compiled=compiled)
        assert (ctl._fused is not None) == (compiled is None)
        ref = ReferenceInputs(traj, cfg.mass_kg, cfg.predictor, drag_n_per_mps=cfg.drag_n_per_mps)
        ctl.reset(None, 0.0)
        rng = np.random.default_rng(seed)
        us, blends = [], []
        for k in range(ticks):
            t = 0.01 * (k + 1)
            s = traj.sample(t)
            x = [*s.pos_ned_m, *s.vel_ned_mps, 0.0, 0.0, float(s.yaw_rad)]
            noise = rng.normal(0.0, [0.01] * 3 + [0.03] * 3 + [0.02] * 3)
            if kick and k % 100 == 50:
                noise[:3] += rng.normal(0.0, 0.3, 3)  # a shove: the ladder's rungs take over
            x = (np.asarray(x) + noise).tolist()
            step = ctl.step(Measurement(x, t - 0.02, t + 0.008), ref, 0.01)
            us.append(step.u)
            blends.append(ctl.blend)
        outs.append((np.asarray(us), np.asarray(blends)))
    return outs


@needs_kernels
@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_nr_plus_on_the_compiled_path_commands_what_the_reference_path_commands(name):
    (u_c, b_c), (u_p, b_p) = _fly_pair(VARIANTS[name], seed=7)
    if name != "one horizon, no ladder":
        assert b_p.max() > 0.0  # the kicks engaged the ladder: every rung compared
    # 400 closed-loop ticks (the integrator u carries each tick's rounding on): measured 4e-15 to 1.5e-14 N and
    # rad/s on every variant; a wrong term shows up at 1e-3 and more
    assert np.max(np.abs(u_c - u_p)) < 1e-10, np.max(np.abs(u_c - u_p))
    assert np.max(np.abs(b_c - b_p)) < 1e-10


def test_the_reference_path_is_chosen_where_it_is_asked_for():
    ctl = NRPlusController(nr_plus_config(NRConfig()), compiled=False)
    assert ctl._fused is None and not ctl.predictor.compiled


def test_compiled_true_where_it_cannot_run_is_one_clear_error(monkeypatch):
    import nrd.control.compiled as compiled

    monkeypatch.setitem(compiled._state, "backend", Backend("python", "numba is not installed (test)", 0.0))
    monkeypatch.setitem(compiled._state, "kernel", None)
    with pytest.raises(ValueError, match="compiled predictor is not available here: numba is not installed"):
        NRPlusController(nr_plus_config(NRConfig()), compiled=True)
    ctl = NRPlusController(nr_plus_config(NRConfig()))  # the default quietly flies the reference path
    assert ctl._fused is None


def _backend_in_subprocess(env_extra: dict, pre: str = "") -> str:
    env = {**os.environ, **env_extra}
    code = (f"{pre}\nfrom nrd.control.compiled import backend\nb = backend()\nprint(b.name + '|' + b.reason)")
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120,
                          check=True).stdout.strip()


def test_nrd_compiled_0_selects_the_reference_path_and_says_so():
    out = _backend_in_subprocess({"NRD_COMPILED": "0"})
    assert out.startswith("python|NRD_COMPILED=0 asks for the plain-Python path"), out


def test_without_numba_the_reference_path_runs_and_names_the_cause():
    out = _backend_in_subprocess({}, pre="import sys; sys.modules['numba'] = None")
    assert out.startswith("python|numba is not installed"), out
    assert "pip install numba" in out


def test_the_cache_directory_falls_back_to_a_writable_one(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root writes anywhere: nothing to show
            pytest.skip("running as root: a read-only directory is writable")
        d = cache_dir({"NUMBA_CACHE_DIR": str(ro / "x"), "HOME": str(tmp_path / "home")})
        assert d == tmp_path / "home" / ".cache" / "nrd" / "numba"
    finally:
        ro.chmod(0o700)


def test_the_cache_directory_is_numba_cache_dir_when_writable(tmp_path):
    assert cache_dir({"NUMBA_CACHE_DIR": str(tmp_path / "c")}) == tmp_path / "c"
    assert cache_dir({"XDG_CACHE_HOME": str(tmp_path / "x")}) == tmp_path / "x" / "nrd" / "numba"


def test_the_backend_is_decided_once_and_reported():
    b = backend()
    assert b.name in ("numba", "python") and b.reason
    assert backend() is b
    d = b.as_dict()
    assert set(d) == {"name", "reason", "load_s"} and d["load_s"] >= 0.0
    assert math.isfinite(d["load_s"])
    assert dataclasses.is_dataclass(b)


def _sim_ticks(tmp_path, name: str, env_extra: dict):
    """A lockstep `nrd sim` of nr-plus (8 s of the tall lemniscate on sitl_mock, whole mission) in a subprocess
    with ``env_extra``: (the ticks' numeric columns, the summary)."""
    import csv
    import json

    root = tmp_path / name
    env = {**os.environ, **env_extra}
    r = subprocess.run([sys.executable, "-m", "nrd.cli", "sim", "--traj", "lemniscate_vertical_tall", "--controller",
                        "nr-plus", "--duration", "8", "--log-root", str(root), "--json"], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    summary = json.loads(r.stdout)
    (run,) = [p for p in root.iterdir() if p.is_dir()]
    with open(run / "ticks.csv", newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    cols = ("px", "py", "pz", "u_thrust_n", "u_p", "u_q", "u_r")
    data = np.array([[float(row[c]) for c in cols] for row in rows if row["phase"] in ("takeoff", "settle", "track",
                                                                                         "return")])
    return data, summary


@needs_kernels
@pytest.mark.slow
def test_a_lockstep_nr_plus_flight_is_the_same_on_both_paths(tmp_path):
    """The whole mission (take-off, settle, track, return, land) in lockstep on sitl_mock, once compiled and once
    with NRD_COMPILED=0: the same ticks, the same commands and trajectory to 1e-6 (measured: 4e-18 apart; a wrong
    term moves them by millimetres), the same RMSE."""
    fast, s_fast = _sim_ticks(tmp_path, "compiled", {})
    slow, s_slow = _sim_ticks(tmp_path, "python", {"NRD_COMPILED": "0"})
    assert s_fast["controller_backend"]["path"] == "numba"
    assert s_slow["controller_backend"]["path"] == "python" and "NRD_COMPILED=0" in s_slow["controller_backend"]["reason"]
    assert s_fast["outcome"] == s_slow["outcome"] == "completed"
    assert fast.shape == slow.shape and fast.shape[0] > 500
    assert np.max(np.abs(fast - slow)) < 1e-6, np.max(np.abs(fast - slow))
    assert s_fast["rmse_m"] is not None and s_fast["rmse_m"] == pytest.approx(s_slow["rmse_m"], abs=1e-6)


@needs_kernels
def test_no_tick_compiles_a_new_version_of_a_kernel():
    """Every call passes the types the warm-up compiled (nrd.control.compiled.warm_up): a config of integers
    (mass 2, g 10, a YAML user's), a ladder, the paper's nonlinear predictor -- one signature per kernel, so no
    tick waits seconds for numba."""
    from nrd.control.nr_flow import NRController

    cfg = nr_plus_config(NRConfig(mass_kg=2, gravity_mps2=10))
    ctl = NRPlusController(cfg)
    ref = ReferenceInputs(make_trajectory("circle_horizontal", period_s=3.14), cfg.mass_kg, cfg.predictor,
                          drag_n_per_mps=cfg.drag_n_per_mps, gravity_mps2=cfg.gravity_mps2)
    ctl.reset(None, 0.0)
    paper = NRController(NRConfig(predictor="nonlinear", mass_kg=2, gravity_mps2=10))
    for k in range(30):
        t = 0.01 * (k + 1)
        x = [0.8 + 0.3 * (k == 10), 0.0, -1.25, 0.0, 1.6, 0.0, 0.0, 0.0, 0.0]  # a kick: the ladder too
        ctl.step(Measurement(x, t - 0.01, t + 0.005, (0.1 * (k % 3), -0.05, 0)), ref, 0.01)  # integer rates too
        paper.update(paper.u, x, [0.8, 0.0, -1.25, 0.0], 0.01)
    k = kernels()
    names = ("predict_solve", "rung_solve", "propagate", "rate_lag_step", "observer_step", "thrust_gain_step")
    assert {n: len(getattr(k, n).signatures) for n in names} == {n: 1 for n in names}
