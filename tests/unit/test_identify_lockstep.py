"""nrd identify in lockstep against sitl_mock: the numbers against the airframe files' truth (the nominal x500 v2
and the perturbed validation airframe the identifier is not told about), the written config, the fall-backs, and
nr-plus flown with the result (issue #16's closed-loop table, docs/identify.md: nrd bench identified)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from nrd.app.config import CONFIGS_DIR, load_app_config
from nrd.bench.identify import identify_vehicle
from nrd.identify.run import run_identify

#: one xdist group: the module's identification fixture (two lockstep flights) runs once, not once per worker
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("identify")]

PERTURBED = str(CONFIGS_DIR / "vehicles" / "validation" / "x500v2_perturbed.yaml")


def _truth(vehicle: str) -> dict:
    from sitl_mock.vehicle import load_vehicle

    m = load_vehicle(vehicle)
    lags = identify_vehicle(vehicle)  # the airframe's own PX4 inner loop at 500 Hz, true states
    return {"mass": float(m.mass_kg), "drag": float(m.drag_linear_n_per_mps[0]), "dead": lags["actuator_dead_s"],
            "tau": lags["actuator_tau_s"]}


@pytest.fixture(scope="module")
def identified(tmp_path_factory):
    out = {}
    cfg = load_app_config()
    for key, vehicle in (("nominal", "x500v2_paper"), ("perturbed", PERTURBED)):
        d = tmp_path_factory.mktemp(key)
        rep = run_identify(cfg, lockstep=True, vehicle=vehicle, scenario="nominal", out=d / "vehicle.yaml",
                           run_root=d / "runs")
        out[key] = (rep, _truth(vehicle), d / "vehicle.yaml")
    return out


@pytest.mark.parametrize("key", ["nominal", "perturbed"])
def test_identified_numbers_are_within_the_stated_tolerances_of_the_airframe(identified, key):
    rep, truth, path = identified[key]
    assert rep["ok"], rep["problems"]
    # thrust: s F_base(u_h) = m g with the config's 1.69 kg: s = 1.69 / the true mass, within 0.5 %
    assert rep["thrust_scale"]["value"] == pytest.approx(1.69 / truth["mass"], rel=0.005)
    # drag: d = D / m within 3 %
    for axis in ("x", "y"):
        assert rep["drag_per_s"][axis]["value"] == pytest.approx(truth["drag"] / truth["mass"], rel=0.03)
    dead, tau = rep["dead_s"], rep["tau_s"]
    for i, c in ((1, "p"), (2, "q")):  # the roll/pitch loop: the dead time plus at most one 100 Hz pose, the lag +-8 ms
        assert truth["dead"][i] - 0.003 <= dead[c]["value"] <= truth["dead"][i] + 0.010
        assert abs(tau[c]["value"] - truth["tau"][i]) <= 0.008
    assert abs(dead["r"]["value"] - truth["dead"][3]) <= 0.015  # yaw: slower, a second-order response
    assert tau["r"]["value"] == pytest.approx(truth["tau"][3], rel=0.5)
    assert dead["thrust"]["value"] <= truth["dead"][0] + 0.010  # thrust, from the vertical acceleration
    assert truth["tau"][0] <= tau["thrust"]["value"] + 0.002 <= truth["tau"][0] + 0.022


def test_the_written_config_loads_and_says_where_each_number_came_from(identified):
    rep, truth, path = identified["perturbed"]
    text = path.read_text()
    assert text.startswith("# Identified by nrd identify on ")
    cfg = load_app_config(path)
    assert cfg.nr_plus.actuator_dead_s[1] == pytest.approx(rep["dead_s"]["p"]["value"], abs=1e-4)
    assert "# identified: the base curve scaled by s = " in text and "# identified: [thrust, p, q, r]" in text
    # the scaled curve: the vehicle's hover throttle gives m g with the given mass
    u_h = rep["hover_throttle"]["value"]
    assert cfg.thrust_model().force_from_throttle(u_h) == pytest.approx(1.69 * 9.80665, rel=1e-3)


def test_a_poor_fit_falls_back_to_the_base_value_and_the_other_numbers_are_kept(tmp_path, identified):
    from nrd.identify import analyze as an
    from nrd.identify.excite import RECORD_COLUMNS

    rep, _, _ = identified["nominal"]
    rows = []
    import csv

    with open(rep["record"], newline="") as fh:
        for r in csv.DictReader(fh):
            rows.append(tuple(r[c] if c == "excitation" else float(r[c]) for c in RECORD_COLUMNS))
    rng = np.random.default_rng(3)
    i = RECORD_COLUMNS.index("p")
    noisy = [r[:i] + (float(rng.normal(0.0, 0.5)),) + r[i + 1:] for r in rows]  # the roll rate is pure noise
    cfg = load_app_config()
    res = an.analyze(noisy, cfg.identify, cfg.thrust_model(), 1.69)
    assert res.problems == [] and "p" in res.fallbacks and "p" not in res.dead_s
    assert any(w.startswith("p lag:") and "base config's p dead time and lag is kept" in w for w in res.warnings)
    assert {"thrust", "q", "r"} <= set(res.dead_s) and res.thrust_scale is not None


def test_a_flight_that_does_not_complete_writes_nothing(tmp_path):
    out = tmp_path / "vehicle.yaml"
    rep = run_identify(load_app_config(), lockstep=True, scenario="arm_rejected", out=out, run_root=tmp_path)
    assert not rep["ok"] and "did not complete" in rep["problems"][0] and not out.exists()


def test_nr_plus_with_the_identified_config_recovers_its_accuracy_on_the_perturbed_airframe(tmp_path):
    """Realistic conditions (noise, 15 ms link, wind): the shipped numbers, held fixed, degrade; identified ones nearly
    match the true ones (docs/identify.md has the whole table).  The shipped config as it flies, learning the
    vehicle in flight (thrust gain, rate-loop lag, drag error: docs/stability.md sections 8-10), comes close to
    the identified one without being told (measured 0.0067 against 0.0054 m, fixed 0.017 m)."""
    from nrd.app.runner import run_sim
    from nrd.bench.identified import _true_config
    from nrd.trajectories import make_trajectory

    cfg = load_app_config()
    rep = run_identify(cfg, lockstep=True, vehicle=PERTURBED, scenario="realistic", seed=1,
                       out=tmp_path / "v.yaml", run_root=tmp_path)
    assert rep["ok"], rep["problems"]
    rmse = {}
    fixed = dataclasses.replace(cfg, nr_plus=dataclasses.replace(cfg.nr_plus, thrust_gain_radps=0.0,
                                                                  rate_lag_adapt_s=0.0, drag_adapt_radps=0.0))
    for label, c in (("fixed", fixed), ("shipped", cfg), ("identified", load_app_config(tmp_path / "v.yaml")),
                     ("true", _true_config(cfg, PERTURBED))):
        s = run_sim(c, make_trajectory("lemniscate"), "nr-plus", vehicle=PERTURBED, scenario="realistic", seed=1,
                    duration_s=12.0, run_root=tmp_path)
        assert s["outcome"] == "completed", (label, s.get("abort_reason"))
        rmse[label] = s["truth_rmse_m"]
    print(f"nr-plus on the perturbed airframe, RMSE vs truth: {rmse}")
    assert rmse["identified"] < 0.6 * rmse["fixed"]
    assert rmse["identified"] < 1.3 * rmse["true"]
    assert rmse["shipped"] < 1.5 * rmse["identified"]
