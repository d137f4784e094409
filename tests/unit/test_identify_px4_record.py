"""nrd identify's analysis on a record flown on real PX4 firmware (PX4 SITL, SIH quadx, PX4 main 2026-08, started with
SIH_MASS 1.15, MC_ROLLRATE_K 0.6, MC_PITCHRATE_K 0.6; configs/sih.yaml says 1.0 kg; tests/data/px4_identify): the
numbers against the simulator's own parameters, and the fall-back rules (an axis the record does not excite, a fit at
the search grid's edge: that number keeps the base config's value with a warning, every other is written)."""

from __future__ import annotations

import csv
import functools
import gzip
from pathlib import Path

import numpy as np
import pytest
import yaml

from nrd.app.config import CONFIGS_DIR, AppConfig, load_app_config
from nrd.core.config import from_mapping
from nrd.identify import analyze as an
from nrd.identify.excite import RECORD_COLUMNS
from nrd.identify.writer import identified_sections, render_config

pytestmark = pytest.mark.slow  # two analyses of a 36 s record: ~7 s each on a free core

RECORD = Path(__file__).resolve().parents[1] / "data" / "px4_identify" / "sih_mass1.15_ratek0.6.csv.gz"
SIH = CONFIGS_DIR / "sih.yaml"
#: the PX4 the record was flown on (PX4_PARAM_*; SIH_KDV stayed at its 1.0 N/(m/s))
TRUE_MASS_KG, TRUE_DRAG_N_PER_MPS = 1.15, 1.0
#: the lag grid nrd identify had before (4-300 ms): PX4's yaw loop (~305 ms) sits at its edge
OLD_TAU_GRID_S = np.arange(0.004, 0.3005, 0.002)


def _rows(p_constant: bool = False) -> list:
    rows = []
    i_p = RECORD_COLUMNS.index("p_cmd")
    with gzip.open(RECORD, "rt", newline="") as fh:
        reader = csv.reader(fh)
        assert tuple(next(reader)) == RECORD_COLUMNS
        for r in reader:
            row = [v if c == "excitation" else float(v) for c, v in zip(RECORD_COLUMNS, r)]
            if p_constant:
                row[i_p] = 0.0  # as if the roll axis had not been pulsed: its command never changes
            rows.append(tuple(row))
    return rows


@pytest.fixture(scope="module")
def cfg():
    return load_app_config(SIH)


def test_the_numbers_against_the_simulators_parameters(cfg):
    res = an.analyze(_rows(), cfg.identify, cfg.thrust_model(), 1.0, thrust_known=True)
    assert res.problems == [] and res.warnings == [] and res.fallbacks == {}
    # the thrust curve (SIH_T_MAX 4 x 5 N, linear) is the config's: the effective mass is SIH_MASS
    assert res.mass_kg.value == pytest.approx(TRUE_MASS_KG, rel=0.005)
    for axis in ("x", "y"):  # SIH_KDV / SIH_MASS, within 3 %
        assert res.drag_per_s[axis].value == pytest.approx(TRUE_DRAG_N_PER_MPS / TRUE_MASS_KG, rel=0.03)
    for c in ("p", "q"):  # MC_ROLLRATE_K 0.6: the ~54 ms lag of K 1 (nrd identify on nominal PX4) x 1 / 0.6
        assert 0.080 <= res.tau_s[c].value <= 0.100 and 0.020 <= res.dead_s[c].value <= 0.040
    # yaw: inside the wider grid now, its interval clear of the edges
    tau_r = res.tau_s["r"]
    assert 0.25 <= tau_r.value <= 0.40 and tau_r.lo > 0.25 and tau_r.hi < 0.40


def test_an_unexcited_axis_and_a_fit_at_the_grid_edge_fall_back_and_the_rest_is_written(cfg, monkeypatch):
    # the old, narrow lag grid: yaw's first-order lag reaches its edge
    monkeypatch.setattr(an, "fit_lag_pair", functools.partial(an.fit_lag_pair, tau_grid_s=OLD_TAU_GRID_S))
    res = an.analyze(_rows(p_constant=True), cfg.identify, cfg.thrust_model(), 1.0, thrust_known=True)
    assert res.problems == []
    assert set(res.fallbacks) == {"p", "r"}
    assert "not excited" in res.fallbacks["p"] and "edge of the search grid" in res.fallbacks["r"]
    assert any(w.startswith("p lag: not excited") and "base config's p dead time and lag is kept" in w
               for w in res.warnings), res.warnings
    assert any(w.startswith("r lag: ") and "tau_s reaches the edge" in w for w in res.warnings), res.warnings
    assert set(res.dead_s) == set(res.tau_s) == {"thrust", "q"}  # the axes it did fit are kept
    assert res.mass_kg.value == pytest.approx(TRUE_MASS_KG, rel=0.005) and set(res.drag_per_s) == {"x", "y"}
    # the config: p and r the base config's, the rest identified, each comment saying which and why
    base = yaml.safe_load(SIH.read_text())
    data, notes = identified_sections(base, res, cfg, mass_kg=1.0, thrust_known=True)
    text = render_config(data, notes, "test")
    new = from_mapping(AppConfig, yaml.safe_load(text), source="identified")
    dead, tau = new.nr_plus.actuator_dead_s, new.nr_plus.actuator_tau_s
    assert (dead[1], tau[1]) == (cfg.nr_plus.actuator_dead_s[1], cfg.nr_plus.actuator_tau_s[1])
    assert (dead[3], tau[3]) == (cfg.nr_plus.actuator_dead_s[3], cfg.nr_plus.actuator_tau_s[3])
    assert dead[2] == pytest.approx(res.dead_s["q"].value, abs=1e-4) and tau[2] == pytest.approx(res.tau_s["q"].value,
                                                                                                abs=1e-4)
    assert new.vehicle.mass_kg == pytest.approx(TRUE_MASS_KG, rel=0.005)
    assert "p base (not identified: not excited" in text and "r base (not identified: 95 % CI of tau_s" in text


def test_a_record_too_short_is_a_problem_and_nothing_else(cfg):
    res = an.analyze(_rows()[:150], cfg.identify, cfg.thrust_model(), 1.0)
    assert res.problems and "only 150 records" in res.problems[0]
