"""Battery: quadratic root, current/voltage/power limits, SOC window, full-pack regen."""

import dataclasses
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import (
    LIMIT_BATTERY_POWER,
    LIMIT_REGEN,
    StreamingModel,
    load_cycle,
    load_vehicle,
    simulate,
    summarize,
)
from bev_energy_model.core.model import SIM_FIELDS

BASE = load_vehicle('bmw_i3_2014')


def same(a, b, soc_tol=1e-9, p_tol=1e-6):
    assert np.max(np.abs(a.soc - b.soc)) <= soc_tol
    for f in SIM_FIELDS:
        if f.endswith('_w'):
            assert np.max(np.abs(getattr(a, f) - getattr(b, f))) <= p_tol, f
    assert np.array_equal(a.limits, b.limits) and np.array_equal(a.mode, b.mode)


def stream(veh, t, v, grade=None, aux=None, soc0=None):
    m = StreamingModel(veh, soc0=soc0)
    rows = [
        m.step(t[k], v[k], 0.0 if grade is None else grade[k], None if aux is None else aux[k])
        for k in range(len(t))
    ]
    return rows


def test_quadratic_root_recovers_power():
    """P = V*I with V = OCV - V_rc - I*R0: the reported terminal power is V*I and the
    internal power is OCV*I = P + I^2 R0 + V_rc I, for traction and regen rows."""
    c = load_cycle('us06')
    res = simulate(BASE, c.time_s, c.speed_mps)
    I = res.battery_current_a
    assert np.allclose(res.battery_voltage_v * I, res.battery_power_w, rtol=1e-12, atol=1e-6)
    assert (I > 0).any() and (I < 0).any()
    # the small (physical) root: terminal voltage well above half the open-circuit voltage
    assert np.all(res.battery_voltage_v > 0.5 * res.ocv_v)


def test_max_power_flags_and_no_nan():
    # a weak pack: 10x the resistance and a low voltage floor -> demand beyond E^2/(4 R0)
    p = dataclasses.replace(
        BASE,
        r_dchg_ohm=tuple(10 * r for r in BASE.r_dchg_ohm),
        min_voltage_v=1.0,
        max_discharge_current_a=5000.0,
    )
    t = np.arange(0, 21.0)
    v = np.minimum(t * 3.0, 40.0)  # 3 m/s^2 up to 40 m/s: > 100 kW
    res = simulate(p, t, v)
    for f in SIM_FIELDS:
        assert np.all(np.isfinite(getattr(res, f))), f
    hit = (res.limits & LIMIT_BATTERY_POWER) != 0
    assert hit.any()
    E = res.ocv_v[hit] - np.concatenate([[0.0], res.rc_voltage_v[:-1]])[hit]
    R0 = np.interp(np.concatenate([[res.soc[0]], res.soc[:-1]])[hit], p.r_dchg_soc, p.r_dchg_ohm)
    assert np.allclose(res.battery_power_w[hit], E * E / (4 * R0), rtol=1e-9)  # max deliverable
    assert np.allclose(res.battery_voltage_v[hit], E / 2, rtol=1e-9)
    s = summarize(res)
    assert s['shortfall_wh'] > 0 and s['energy_balance_residual_rel'] < 1e-6
    rows = stream(p, t, v)
    assert max(abs(r.battery_power_w - x) for r, x in zip(rows, res.battery_power_w)) < 1e-6


def test_current_and_voltage_limits_respected():
    p = dataclasses.replace(BASE, max_discharge_current_a=120.0, max_charge_current_a=25.0)
    c = load_cycle('us06')
    res = simulate(p, c.time_s, c.speed_mps)
    assert res.battery_current_a.max() <= 120.0 + 1e-9
    assert res.battery_current_a.min() >= -25.0 - 1e-9
    s = summarize(res)
    assert s['limit_events']['battery_current'] > 0 and s['limit_events']['regen'] > 0
    assert s['losses_wh']['friction_brakes'] > 0 and s['shortfall_wh'] > 0
    assert s['energy_balance_residual_rel'] < 1e-6
    chg = (res.limits & LIMIT_REGEN) != 0
    # the charge-side limit propagated back: the motor regen was cut, friction took the rest
    assert np.all(res.friction_brake_power_w[chg & (res.battery_current_a <= -25.0 + 1e-9)] > 0)
    # voltage window
    q = dataclasses.replace(BASE, max_voltage_v=392.0, min_voltage_v=375.0)
    res = simulate(q, c.time_s, c.speed_mps)
    assert res.battery_voltage_v[1:].max() <= 392.0 + 1e-9
    assert res.battery_voltage_v[1:].min() >= 375.0 - 1e-9
    assert summarize(res)['limit_events']['battery_power'] > 0
    assert summarize(res)['energy_balance_residual_rel'] < 1e-6


def test_tiny_battery_soc_bounded():
    p = dataclasses.replace(BASE, capacity_ah=0.5, soc_initial=0.5)
    c = load_cycle('udds')
    res = simulate(p, c.time_s, c.speed_mps)
    assert 'scalar loop' in res.solver  # (after a vectorized prefix)
    assert res.soc.min() >= p.soc_min - 1e-12 and res.soc.max() <= p.soc_max + 1e-12
    s = summarize(res)
    assert s['limit_events']['soc'] > 0 and s['shortfall_wh'] > 0
    assert s['energy_balance_residual_rel'] < 1e-6
    # empty pack: no discharge current beyond what the remaining charge allows
    empty = res.soc <= p.soc_min + 1e-12
    assert empty.sum() > 10
    rows = stream(p, c.time_s, c.speed_mps)
    assert max(abs(r.soc - x) for r, x in zip(rows, res.soc)) < 1e-9
    assert max(abs(r.battery_power_w - x) for r, x in zip(rows, res.battery_power_w)) < 1e-6


def test_regen_never_charges_a_full_pack():
    c = load_cycle('udds')
    res = simulate(BASE, c.time_s, c.speed_mps, soc0=BASE.soc_max)
    assert res.soc.max() <= BASE.soc_max + 1e-15
    prev = np.concatenate([[res.soc[0]], res.soc[:-1]])
    assert np.all(res.battery_current_a[prev >= BASE.soc_max] >= 0.0)
    assert summarize(res)['energy_balance_residual_rel'] < 1e-6
    # downhill with a full pack: all braking to friction, aux still served from the battery
    t = np.arange(0, 31.0)
    res = simulate(BASE, t, np.full(t.size, 15.0), grade_rad=-0.08, soc0=BASE.soc_max)
    assert np.all(res.battery_current_a[1:] >= 0) and res.soc.max() <= BASE.soc_max
    assert np.all(res.friction_brake_power_w[1:] > 0)
    s = summarize(res)
    assert s['limit_events']['soc'] == 30 and s['limit_events']['regen'] == 30
    assert s['regen_wh'] == 0.0 and s['energy_balance_residual_rel'] < 1e-6
    # friction takes the whole braking demand (the motor only feeds the aux load)
    assert s['losses_wh']['friction_brakes'] > 0.9 * s['wheel_braking_wh']


def test_steep_hill_limits_balance_and_streaming():
    c = load_cycle('us06')
    grade = np.full(len(c), math.atan(0.15))
    res = simulate(BASE, c.time_s, c.speed_mps, grade_rad=grade)
    s = summarize(res)
    assert s['shortfall_wh'] > 0 and s['energy_balance_residual_rel'] < 1e-6
    assert sum(s['limit_events'].values()) > 0
    rows = stream(BASE, c.time_s, c.speed_mps, grade)
    assert max(abs(r.soc - x) for r, x in zip(rows, res.soc)) < 1e-9
    assert max(abs(r.motor_power_w - x) for r, x in zip(rows, res.motor_power_w)) < 1e-6


def test_rc_branch_exact_exponential():
    """Constant current from rest: V_rc(t) = R1*I*(1 - exp(-t/tau)) at every sample, whatever
    dt."""
    p = dataclasses.replace(BASE, aux_power_w=10000.0, soc_min=0.0)
    t = np.concatenate([[0.0], np.cumsum(np.random.default_rng(1).uniform(0.05, 3.0, 80))])
    res = simulate(p, t, np.zeros(t.size))
    I = res.battery_current_a[1:]
    # current is nearly constant (power constant); check the recurrence exactly
    vrc = 0.0
    for k in range(1, t.size):
        a = math.exp(-res.dt_s[k] / p.rc_tau_s)
        vrc = vrc * a + p.rc_r1_ohm * (1 - a) * res.battery_current_a[k]
        assert res.rc_voltage_v[k] == pytest.approx(vrc, rel=1e-12)
    assert I.std() / I.mean() < 0.01
