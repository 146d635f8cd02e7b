import dataclasses

import _helpers  # noqa: F401
from _helpers import compare
import numpy as np
import pytest

from bev_energy_model.core import (
    StepResult,
    StreamingModel,
    load_cycle,
    load_vehicle,
    resample,
    simulate,
    summarize,
)

BASE = load_vehicle('bmw_i3_2014')
EPA = load_vehicle('bmw_i3_2014_epa')


def run_stream(veh, c, grade=None, aux=None, soc0=None):
    m = StreamingModel(veh, soc0=soc0)
    out = []
    for k in range(len(c.time_s)):
        out.append(
            m.step(
                c.time_s[k],
                c.speed_mps[k],
                0.0 if grade is None else grade[k],
                None if aux is None else aux[k],
            )
        )
    return out, m


@pytest.mark.parametrize('veh', [BASE, EPA], ids=['base', 'epa'])
@pytest.mark.parametrize('name', ['udds', 'hwfet', 'us06'])
def test_streaming_equals_vectorized(veh, name):
    c = load_cycle(name)
    res = simulate(veh, c.time_s, c.speed_mps)
    assert res.solver.startswith('fixed-point')
    rows, m = run_stream(veh, c)
    compare(rows, res)
    # cumulative energies of the last step == summary
    s = summarize(res)
    last = rows[-1]
    assert last.battery_energy_wh == pytest.approx(s['battery_energy_wh'], rel=1e-9)
    assert last.battery_internal_energy_wh == pytest.approx(
        s['battery_internal_energy_wh'], rel=1e-9
    )
    assert last.regen_wh == pytest.approx(s['regen_wh'], rel=1e-9)
    assert last.motor_loss_wh == pytest.approx(s['losses_wh']['motor'], rel=1e-9)
    assert last.friction_brake_wh == pytest.approx(
        s['losses_wh']['friction_brakes'], rel=1e-9, abs=1e-12
    )
    assert last.distance_m == pytest.approx(s['distance_km'] * 1000, rel=1e-12)


def test_streaming_equals_vectorized_grade_aux_10hz():
    c = resample(load_cycle('udds'), 10)
    grade = 0.03 * np.sin(c.time_s / 45.0)
    aux = 400 + 200 * np.sin(c.time_s / 20.0)
    res = simulate(BASE, c.time_s, c.speed_mps, grade, aux)
    rows, _ = run_stream(BASE, c, grade, aux)
    compare(rows, res)


def test_scalar_fallback_equals_streaming():
    p = dataclasses.replace(BASE, capacity_ah=0.4, soc_initial=0.3)
    c = load_cycle('us06')
    res = simulate(p, c.time_s, c.speed_mps)
    assert 'scalar loop' in res.solver  # (after a vectorized prefix)
    rows, _ = run_stream(p, c)
    compare(rows, res)


def test_first_step_is_start_row_and_reset():
    m = StreamingModel(BASE, soc0=0.6)
    r0 = m.step(100.0, 5.0)
    assert isinstance(r0, StepResult)
    assert (
        r0.dt_s == 0.0 and r0.battery_power_w == 0.0 and r0.soc == 0.6 and r0.wheel_power_w == 0.0
    )
    r1 = m.step(101.0, 6.0)
    assert r1.dt_s == 1.0 and r1.battery_power_w > 0 and r1.soc < 0.6
    m.reset()
    assert m.soc == BASE.soc_initial
    r = m.step(0.0, 0.0)
    assert r.dt_s == 0.0 and r.battery_energy_wh == 0.0
    m.reset(soc0=0.4)
    assert m.step(5.0, 0.0).soc == 0.4


def test_time_must_increase():
    m = StreamingModel(BASE)
    m.step(0.0, 0.0)
    m.step(1.0, 1.0)
    with pytest.raises(ValueError):
        m.step(1.0, 1.0)  # duplicate
    with pytest.raises(ValueError):
        m.step(0.5, 1.0)  # backwards
    # state untouched by the rejected calls
    r = m.step(2.0, 1.0)
    assert r.dt_s == 1.0
    with pytest.raises(ValueError):
        m.step(3.0, -1.0)
    with pytest.raises(ValueError):
        m.step(float('nan'), 1.0)
    with pytest.raises(ValueError):
        StreamingModel(BASE, soc0=1.5)


def test_vectorized_input_validation():
    with pytest.raises(ValueError, match='increase strictly'):
        simulate(BASE, [0, 1, 1], [0, 1, 2])
    with pytest.raises(ValueError):
        simulate(BASE, [0, 1], [0, -1])
    with pytest.raises(ValueError):
        simulate(BASE, [0, 1], [0, 1], soc0=2)
    with pytest.raises(ValueError):
        simulate(BASE, [0, 1, 2], [0, 1, 2], grade_rad=[0, 1])


def test_set_vehicle_keeps_the_state():
    """set_vehicle (the calibrated road load of core.calibration) continues the drive: to the same
    vehicle it changes nothing (streaming == vectorized still); to another one the rows after the
    swap have its forces, while SOC, distance and the running totals carry on."""
    c = resample(load_cycle('udds'), 10)
    grade = 0.02 * np.sin(c.time_s / 60.0)
    res = simulate(BASE, c.time_s, c.speed_mps, grade)
    m = StreamingModel(BASE)
    rows = []
    for k in range(len(c.time_s)):
        if k % 97 == 5:
            m.set_vehicle(BASE)
        rows.append(m.step(c.time_s[k], c.speed_mps[k], grade[k]))
    compare(rows, res)

    v2 = dataclasses.replace(
        BASE, rolling_resistance=BASE.rolling_resistance * 1.3, drag_coefficient=0.25, mass_kg=1400
    )
    k_sw = 6000
    m = StreamingModel(BASE)
    rows = [m.step(c.time_s[k], c.speed_mps[k], grade[k]) for k in range(k_sw)]
    before = rows[-1]
    m.set_vehicle(v2)
    assert m.vehicle is v2 and m.soc == before.soc and m.rc_voltage_v == before.rc_voltage_v
    rows += [m.step(c.time_s[k], c.speed_mps[k], grade[k]) for k in range(k_sw, len(c.time_s))]
    r2 = simulate(v2, c.time_s, c.speed_mps, grade)
    after = slice(k_sw, None)
    for f in ('rolling_force_n', 'aero_force_n', 'inertia_force_n', 'wheel_power_demand_w'):
        a = np.array([getattr(r, f) for r in rows[after]])
        assert np.allclose(a, getattr(r2, f)[after], rtol=1e-9, atol=1e-9), f
    pb = np.array([r.battery_power_w for r in rows])
    assert np.allclose(pb[:k_sw], res.battery_power_w[:k_sw], atol=1e-6)
    # the battery state carried over differs from v2's own run only through SOC and V_RC
    assert np.allclose(pb[after], r2.battery_power_w[after], rtol=2e-3, atol=5.0)
    assert rows[k_sw].dt_s == pytest.approx(c.time_s[k_sw] - c.time_s[k_sw - 1])
    assert rows[k_sw].distance_m > before.distance_m
    dt = np.array([r.dt_s for r in rows])
    last = rows[-1]
    assert last.battery_energy_wh == pytest.approx(float(np.sum(pb * dt)) / 3600.0, rel=1e-9)
    soc = np.array([r.soc for r in rows])
    i = np.array([r.battery_current_a for r in rows])
    q = np.cumsum(i * dt) / (3600.0 * BASE.capacity_ah)
    assert np.allclose(soc, rows[0].soc - q, atol=1e-9)  # one coulomb count across the swap
    # a different capacity re-bases the count: SOC continuous
    m.set_vehicle(dataclasses.replace(v2, capacity_ah=40.0))
    s = m.soc
    assert m.soc0 == s
    r = m.step(c.time_s[-1] + 1.0, 0.0)  # one second at standstill: the aux draw only
    assert 0.0 < s - r.soc < 1e-4


def test_road_load_swap_reuses_the_tables():
    """_Prep.with_road_load (set_vehicle's fast path) gives the same prepared numbers as a full
    _Prep of the calibrated vehicle; any other difference builds the tables anew."""
    from bev_energy_model.core.calibration import calibrated_vehicle
    from bev_energy_model.core.model.prep import _Prep

    for veh in (BASE, EPA):
        P = _Prep(veh)
        new = calibrated_vehicle(veh, 1.3, 0.85, 1.1)
        fast, full = P.with_road_load(new), _Prep(new)
        assert fast.lmap is P.lmap and fast.grid is P.grid  # tables shared
        for k, val in vars(full).items():
            if isinstance(val, (int, float, bool)):
                assert getattr(fast, k) == val, k
        other = P.with_road_load(dataclasses.replace(veh, capacity_ah=40.0))
        assert other.QAs == 3600.0 * 40.0 and other.grid is not P.grid
