"""Physics that cannot break: property-based tests of the core over random vehicles (scaled
variants of the presets), random cycles and states."""

import dataclasses
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np

from bev_energy_model.core.ekf import EkfConfig, SocEkf
from bev_energy_model.core.model import StreamingModel, simulate, summarize
from bev_energy_model.core.vehicle import list_presets, load_vehicle

PROPS = settings(max_examples=100, deadline=None, derandomize=True, database=None)
PRESETS = {n: load_vehicle(n) for n in list_presets()}


@st.composite
def vehicles(draw):
    base = PRESETS[draw(st.sampled_from(sorted(PRESETS)))]
    f = lambda lo, hi: draw(st.floats(lo, hi))  # noqa: E731
    return dataclasses.replace(
        base,
        name=base.name + '_scaled',
        mass_kg=base.mass_kg * f(0.6, 2.0),
        capacity_ah=base.capacity_ah * f(0.2, 2.0),
        motor_max_power_w=base.motor_max_power_w * f(0.3, 2.0),
        motor_max_torque_nm=base.motor_max_torque_nm * f(0.5, 1.5),
        regen_max_power_w=base.regen_max_power_w * f(0.1, 2.0),
        aux_power_w=base.aux_power_w * f(0.0, 5.0),
        max_discharge_current_a=base.max_discharge_current_a * f(0.2, 1.5),
        max_charge_current_a=base.max_charge_current_a * f(0.1, 1.5),
        r_dchg_ohm=tuple(r * f(0.5, 3.0) for r in base.r_dchg_ohm[:1]) * len(base.r_dchg_ohm),
        drag_coefficient=base.drag_coefficient * f(0.7, 1.5),
    )


@st.composite
def cycles(draw):
    n = draw(st.integers(20, 200))
    dt = np.array(draw(st.lists(st.floats(0.05, 3.0), min_size=n - 1, max_size=n - 1)))
    t = np.concatenate(([0.0], np.cumsum(dt)))
    acc = np.array(draw(st.lists(st.floats(-6.0, 6.0), min_size=n - 1, max_size=n - 1)))
    v = np.zeros(n)
    vmax = draw(st.floats(5.0, 60.0))
    for k in range(1, n):
        v[k] = min(vmax, max(0.0, v[k - 1] + acc[k - 1] * dt[k - 1]))
    grade = draw(st.floats(-0.15, 0.15))
    g = np.full(n, grade) if draw(st.booleans()) else None
    return t, v, g


@PROPS
@given(veh=vehicles(), cyc=cycles(), soc0=st.floats(0.0, 1.0))
def test_energy_balance_soc_and_current_limits(veh, cyc, soc0):
    t, v, g = cyc
    r = simulate(veh, t, v, g, soc0=soc0)
    s = summarize(r)
    assert s['energy_balance_residual_rel'] < 1e-6
    assert np.all(np.isfinite(r.battery_current_a)) and np.all(np.isfinite(r.soc))
    assert np.all((r.soc >= 0.0) & (r.soc <= 1.0))
    tol = 1e-6 * max(veh.max_discharge_current_a, veh.max_charge_current_a)
    assert np.all(r.battery_current_a <= veh.max_discharge_current_a + tol)
    assert np.all(r.battery_current_a >= -veh.max_charge_current_a - tol)
    # the streaming path keeps the same invariants step by step
    m = StreamingModel(veh, soc0=soc0)
    for k in range(len(t)):
        x = m.step(float(t[k]), float(v[k]), 0.0 if g is None else float(g[k]))
        assert 0.0 <= x.soc <= 1.0
        assert (
            -veh.max_charge_current_a - tol
            <= x.battery_current_a
            <= veh.max_discharge_current_a + tol
        )


@PROPS
@given(veh=vehicles(), cyc=cycles())
def test_regen_never_charges_a_full_pack(veh, cyc):
    t, v, _ = cyc
    # a braking-heavy cycle: drive fast, then brake hard, starting from a full pack (the
    # speeds reversed with their time steps, so the accelerations stay what cycles() drew)
    v = np.maximum(v, 0.0)
    if v[-1] > v[0]:
        v = v[::-1].copy()
        t = np.concatenate(([0.0], np.cumsum(np.diff(t)[::-1])))
    r = simulate(veh, t, v, None, soc0=1.0)
    assert np.all(r.soc <= 1.0)
    full = np.concatenate(([True], r.soc[:-1] >= 1.0))
    assert np.all(r.battery_current_a[full] >= -1e-9), r.battery_current_a[full].min()
    m = StreamingModel(veh, soc0=1.0)
    soc_prev = 1.0
    for k in range(len(t)):
        x = m.step(float(t[k]), float(r.speed_mps[k]))
        if soc_prev >= 1.0:
            assert x.battery_current_a >= -1e-9
        soc_prev = x.soc


def _spd(P):
    P = np.asarray(P)
    assert np.all(np.isfinite(P))
    assert np.array_equal(P, P.T) or np.allclose(
        P, P.T, rtol=0, atol=1e-15 * max(1.0, np.abs(P).max())
    )
    np.linalg.cholesky(0.5 * (P + P.T))  # raises unless positive definite
    assert np.linalg.eigvalsh(0.5 * (P + P.T)).min() > 0


@PROPS
@given(
    veh=vehicles(),
    r0=st.booleans(),
    cap=st.booleans(),
    soc0=st.floats(0.0, 1.0),
    steps=st.lists(
        st.tuples(
            st.floats(0.0, 600.0),
            st.floats(-400.0, 400.0),
            st.one_of(st.none(), st.just(math.nan), st.floats(150.0, 450.0)),
            st.booleans(),
        ),
        min_size=1,
        max_size=80,
    ),
    backend=st.sampled_from(['fast', 'filterpy']),
)
def test_ekf_covariance_stays_symmetric_positive_definite(veh, r0, cap, soc0, steps, backend):
    kf = SocEkf(veh, EkfConfig(estimate_r0=r0, estimate_capacity=cap, backend=backend), soc0=soc0)
    _spd(kf.kf.P)
    for dt, i, volt, measured in steps:
        out = kf.step(dt, i, volt, current_measured=measured)
        _spd(kf.kf.P)
        assert 0.0 <= out.soc <= 1.0 and math.isfinite(out.soc_variance) and out.soc_variance > 0
