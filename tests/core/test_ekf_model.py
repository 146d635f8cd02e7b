"""The real-pack parts of the SOC EKF (core/ekf): smoothed tables with their exact derivative,
Schmidt consider states, the evidence bound, the sample-rate-invariant correlated noise, the
temperature laws and the widening outside the identified range, both back-ends."""

import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.ekf import (
    SOC_ESTIMATE_FIELDS,
    EkfConfig,
    SocEkf,
    arrhenius,
    config_for_vehicle,
    run_ekf,
)
from bev_energy_model.core.ekf.tables import SmoothedTables
from bev_energy_model.core.pack import PackTruthParams, run_pack

VEH = load_vehicle('bmw_i3_2014')
REAL = load_vehicle('tum_i3_battery_identified')
RCFG = config_for_vehicle(REAL)


@pytest.fixture(scope='module')
def drive():
    c = resample(load_cycle('us06'), 10.0)
    sim = simulate(VEH, c.time_s, c.speed_mps, soc0=0.85)
    tp = PackTruthParams(voltage_noise_std_v=0.5, current_bias_a=0.5, soc0=0.85, seed=3)
    pk = run_pack(VEH, tp, sim.time_s, sim.battery_power_w)
    return sim.time_s, pk


def test_smoothed_table_is_the_box_average_and_its_slope_the_secant():
    x, y = VEH.ocv_soc, VEH.ocv_v
    h = 0.02
    t = SmoothedTables([(x, y)], h)
    for s in np.linspace(-0.05, 1.05, 57):
        u = np.linspace(s - h, s + h, 4001)
        box = np.trapezoid(np.interp(u, x, y), u) / (2 * h)
        assert t(0, s) == pytest.approx(box, abs=1e-6)
        i, w = t.index(s)
        sec = (np.interp(s + h, x, y) - np.interp(s - h, x, y)) / (2 * h)
        assert t.slope(0, i, w) == pytest.approx(sec, abs=1e-9)
        e = 1e-7
        fd = (t(0, s + e) - t(0, s - e)) / (2 * e)
        assert fd == pytest.approx(sec, abs=1e-4)


def test_calibrated_state_layout_and_consider_states_are_never_estimated(drive):
    t, pk = drive
    from dataclasses import replace

    ekf = SocEkf(REAL, replace(RCFG, model_error_consider=True, rc2_consider=True), soc0=0.8)
    assert ekf.state_names == ('soc', 'v1', 's', 'v2', 'b')
    ib = ekf.state_names.index('b')
    dt = np.diff(t, prepend=t[0])
    for k in range(3000):
        ekf.step(dt[k], pk['measured_current_a'][k], pk['measured_voltage_v'][k], None, 10.0)
        assert ekf.kf.x[ib, 0] == 0.0  # consider: prediction phi*0 and a zero gain row
    P = ekf.kf.P
    assert np.array_equal(P, P.T) and np.linalg.eigvalsh(P).min() > 0
    assert P[0, ib] != 0.0  # ... but its correlation with the SOC is carried
    est = SocEkf(REAL, RCFG, soc0=0.8)  # the calibration estimates b
    for k in range(3000):
        est.step(dt[k], pk['measured_current_a'][k], pk['measured_voltage_v'][k], None, 10.0)
    assert est.kf.x[ib, 0] != 0.0


def test_fast_backend_equals_filterpy_with_every_state(drive):
    t, pk = drive
    cfg = config_for_vehicle(
        REAL,
        estimate_capacity=True,
        hysteresis_v=0.3,
        model_error_consider=True,
        rc2_consider=True,
    )
    a = SocEkf(REAL, cfg, soc0=0.7)
    from dataclasses import replace

    b = SocEkf(REAL, replace(cfg, backend='filterpy'), soc0=0.7)
    assert a.state_names == ('soc', 'v1', 's', 'c', 'v2', 'h', 'b')
    dt = np.diff(t, prepend=t[0])
    for k in range(1500):
        z = pk['measured_voltage_v'][k] if k % 5 else None
        args = (dt[k], pk['measured_current_a'][k], z, True, 8.0)
        oa, ob = a.step(*args), b.step(*args)
        np.testing.assert_allclose(a.kf.x, b.kf.x, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(a.kf.P, b.kf.P, rtol=1e-10, atol=1e-18)
        assert oa.measurement_accepted == ob.measurement_accepted
        b.kf.x = a.kf.x.copy()
        b.kf.P = a.kf.P.copy()


def test_evidence_bound_limits_how_fast_an_unexplained_swing_moves_the_soc():
    """A 0.5 V step the coulomb count does not explain: with the bound the SOC moves at most
    max_soc_rate_sigma_per_s sigma per second; without it, within a few samples."""
    cfg = EkfConfig(
        voltage_noise_std_v=0.2, voltage_model_std_v=0.0, max_soc_rate_sigma_per_s=0.05
    )
    free = EkfConfig(voltage_noise_std_v=0.2, voltage_model_std_v=0.0)
    outs = {}
    for name, c in (('bounded', cfg), ('free', free)):
        ekf = SocEkf(VEH, c, soc0=0.6)
        ekf.kf.P[0, 0] = 0.02**2
        z0 = ekf.step(0.1, 0.0, ekf.ocv(0.6)).soc
        sd = math.sqrt(ekf.kf.P[0, 0])
        socs = [ekf.step(0.1, 0.0, ekf.ocv(0.6) + 0.5).soc for _ in range(100)]
        outs[name] = (z0, sd, socs)
    z0, sd, socs = outs['bounded']
    steps = np.abs(np.diff([z0] + socs))
    assert steps.max() <= 0.05 * sd * 0.1 * 1.01  # (the bound uses each prior sigma)
    assert abs(socs[-1] - z0) < 0.5 * sd  # 10 s of a consistent swing: less than half a sigma
    z0f, _, socsf = outs['free']
    assert abs(socsf[4] - z0f) > 2 * abs(socs[4] - z0)


def test_correlated_noise_gives_the_same_information_at_1_and_10_hz(drive):
    """sigma_c^2 * 2 tau / dt: the SOC variance after a minute does not depend on the rate."""
    t, pk = drive
    cfg = EkfConfig(voltage_corr_std_v=0.5, voltage_corr_time_s=30.0, voltage_noise_std_v=0.01)
    out = []
    for step in (1, 10):
        idx = np.arange(0, 1200, step)
        r = run_ekf(
            VEH, cfg, t[idx], pk['measured_current_a'][idx], pk['measured_voltage_v'][idx], 0.8
        )
        out.append(r['soc_variance'][-1])
    assert out[0] == pytest.approx(out[1], rel=0.15)


def test_temperature_laws_and_widening_outside_the_identified_range():
    ekf = SocEkf(REAL, RCFG, soc0=0.7)
    tr = RCFG.r_temperature_ref_c
    ekf.step(0.1, 50.0, 370.0, temperature_c=5.0)
    assert ekf._tf == pytest.approx(arrhenius(5.0, RCFG.r_activation_k, tr))
    assert ekf._trc == pytest.approx(arrhenius(5.0, RCFG.rc_activation_k, tr))
    assert ekf._trc2 == pytest.approx(arrhenius(5.0, RCFG.rc2_activation_k, tr))
    sb5 = ekf._sb
    assert sb5 == pytest.approx(
        RCFG.model_error_std_v * arrhenius(5.0, RCFG.model_error_activation_k, tr)
    )
    lo = RCFG.identified_temperature_min_c
    ekf.step(0.1, 50.0, 370.0, temperature_c=lo - 5.0)
    widen = 1 + 5.0 * RCFG.model_error_widen_per_k
    assert ekf._sb == pytest.approx(
        RCFG.model_error_std_v * arrhenius(lo - 5.0, RCFG.model_error_activation_k, tr) * widen
    )
    assert ekf._sb_rest() == pytest.approx(RCFG.rest_model_error_std_v * widen)
    # colder -> more resistance -> more sag for the same state
    a = SocEkf(REAL, RCFG, soc0=0.7)
    b = SocEkf(REAL, RCFG, soc0=0.7)
    ha = a._measurement(a.kf.x[:, 0].tolist(), 100.0)[0]
    b._set_temperature(0.0)
    hb = b._measurement(b.kf.x[:, 0].tolist(), 100.0)[0]
    assert hb < ha


def test_no_nan_with_the_real_calibration():
    ekf = SocEkf(REAL, RCFG, soc0=None)
    bad = [math.nan, math.inf, -math.inf]
    for b in bad:
        for args in ((b, 10.0, 370.0), (0.1, b, 370.0), (0.1, 10.0, b), (-1.0, 10.0, 370.0)):
            o = ekf.step(*args, temperature_c=b)
            assert all(math.isfinite(float(getattr(o, f))) for f in SOC_ESTIMATE_FIELDS), args
    o = ekf.step(0.1, 10.0, 370.0, temperature_c=5.0)
    assert o.measurement_accepted and all(
        math.isfinite(float(getattr(o, f))) for f in SOC_ESTIMATE_FIELDS
    )


def test_config_for_vehicle_layers_defaults_calibration_and_overrides():
    from bev_energy_model.core.ekf import BATTERY_CALIBRATIONS

    assert config_for_vehicle(VEH) == EkfConfig()  # the simulated pack: the defaults
    cal = BATTERY_CALIBRATIONS['tum_i3_battery_identified']
    c = config_for_vehicle(REAL, model_error_std_v=None, voltage_noise_std_v=0.1)
    assert c.model_error_std_v == cal['model_error_std_v'] and c.voltage_noise_std_v == 0.1
    assert config_for_vehicle('tum_i3_battery_identified') == RCFG
    with pytest.raises(TypeError):
        config_for_vehicle(REAL, no_such_setting=1.0)
