"""mass_kg / c_rr / c_d in place of the preset's (core.chain.model_stage.vehicle_as_set), as
model_node, arrival_node and bev fleet apply them."""

import _helpers  # noqa: F401
import numpy as np

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.chain.model_stage import vehicle_as_set

VEH = load_vehicle('bmw_i3_2014')


def test_minus_one_or_absent_keeps_the_preset():
    assert vehicle_as_set(VEH, {}) is VEH
    assert vehicle_as_set(VEH, {'mass_kg': -1.0, 'c_rr': -1.0, 'c_d': -1.0}) is VEH


def test_each_value_replaces_its_field_only():
    v = vehicle_as_set(VEH, {'mass_kg': 1500.0, 'c_rr': 0.008, 'c_d': 0.31})
    assert (v.mass_kg, v.rolling_resistance, v.drag_coefficient) == (1500.0, 0.008, 0.31)
    assert v.frontal_area_m2 == VEH.frontal_area_m2 and v.name == VEH.name


def test_rolling_resistance_energy_is_c_rr_m_g_distance_over_the_drivetrain():
    # at constant speed on the flat the wheel force's rolling part is c_rr m g: two values of
    # c_rr differ at the wheel by exactly (c_rr2 - c_rr1) m g d
    c = resample(load_cycle('hwfet'), 10.0)
    a = simulate(vehicle_as_set(VEH, {'c_rr': 0.008}), c.time_s, c.speed_mps)
    b = simulate(vehicle_as_set(VEH, {'c_rr': 0.012}), c.time_s, c.speed_mps)
    wa, wb = np.asarray(a.wheel_power_w), np.asarray(b.wheel_power_w)
    moving = np.asarray(c.speed_mps) > 0
    dt = np.r_[0.0, np.diff(c.time_s)]
    d = float(np.sum(np.asarray(c.speed_mps)[moving] * dt[moving]))
    extra_j = float(np.sum((wb - wa)[moving] * dt[moving]))
    np.testing.assert_allclose(extra_j, 0.004 * VEH.mass_kg * 9.81 * d, rtol=0.02)
