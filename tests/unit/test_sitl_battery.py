"""Battery: momentum-theory power, voltage sag, charge bookkeeping."""

import math

import pytest

from sitl_mock.battery import BatteryParams, battery_step, initial_battery, open_circuit_voltage_per_cell


def test_ocv_curve_endpoints_and_monotone():
    assert open_circuit_voltage_per_cell(1.0) == pytest.approx(4.2)
    assert open_circuit_voltage_per_cell(0.0) == pytest.approx(3.3)
    vals = [open_circuit_voltage_per_cell(s / 100) for s in range(101)]
    assert all(b >= a for a, b in zip(vals, vals[1:]))


def test_hover_power_matches_momentum_theory_and_sags():
    p = BatteryParams(avionics_w=0.0)
    thrust = 1.69 * 9.80665 / 4
    s = battery_step(initial_battery(p), [thrust] * 4, 0.01, p)
    ideal = 4 * thrust ** 1.5 / math.sqrt(2 * 1.225 * math.pi * 0.127 ** 2)
    assert s.voltage_v * s.current_a == pytest.approx(ideal / (0.6 * 0.8), rel=1e-9)
    assert s.voltage_v == pytest.approx(16.8 - s.current_a * 0.02, rel=1e-9)
    idle = battery_step(initial_battery(p), [0.0] * 4, 0.01, p)
    assert idle.voltage_v == pytest.approx(16.8) and s.voltage_v < idle.voltage_v


def test_charge_is_integral_of_current():
    p = BatteryParams()
    s, charge_as = initial_battery(p), 0.0
    for _ in range(600):
        s = battery_step(s, [4.0] * 4, 1.0, p)
        charge_as += s.current_a * 1.0
    assert 0.0 < s.soc < 1.0
    assert s.soc == pytest.approx(1.0 - charge_as / (3600 * 5.0), abs=1e-12)
