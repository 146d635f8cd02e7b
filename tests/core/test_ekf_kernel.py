"""The compiled EKF step (core/ekf/kernel.py) gives the float back-end's numbers to the last bit:
every output field of every step and the final state, over drives that pass through each branch
(every optional state, missing voltages, model-current steps, temperature changes, invalid
inputs, cold start, rest readings after a resume, divergence re-initialisation, a covariance
repair), and hands its state to anyone who reads or sets ``kf.x`` / ``kf.P``."""

from dataclasses import fields, replace
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.ekf import EkfConfig, SocEkf, config_for_vehicle, kernel
from bev_energy_model.core.ekf.output import EkfOutput
from bev_energy_model.core.pack import PackTruthParams, run_pack

VEH = load_vehicle('bmw_i3_2014')
REAL = load_vehicle('tum_i3_battery_identified')
NAMES = [f.name for f in fields(EkfOutput)]

pytestmark = pytest.mark.skipif(
    kernel.load_kernel() is None, reason=f'compiled step not in use: {kernel.NOT_USED_BECAUSE}'
)


@pytest.fixture(scope='module')
def drive():
    c = resample(load_cycle('us06'), 10.0)
    sim = simulate(VEH, c.time_s, c.speed_mps, soc0=0.85)
    tp = PackTruthParams(voltage_noise_std_v=0.5, current_bias_a=0.5, soc0=0.85, seed=5)
    pk = run_pack(VEH, tp, sim.time_s, sim.battery_power_w)
    dt = np.diff(sim.time_s, prepend=sim.time_s[0])
    return dt.tolist(), pk['measured_current_a'].tolist(), pk['measured_voltage_v'].tolist()


def _pair(veh, cfg, soc0):
    a = SocEkf(veh, cfg, soc0=soc0)
    b = SocEkf(veh, replace(cfg, backend='lists'), soc0=soc0)
    assert a._jit is not None and b._jit is None
    return a, b


def _same(oa, ob, k):
    for n in NAMES:
        va, vb = getattr(oa, n), getattr(ob, n)
        same = va == vb or (isinstance(va, float) and math.isnan(va) and math.isnan(vb))
        assert same and type(va) is type(vb), f'step {k}: {n} {va!r} != {vb!r}'


def _state_same(a, b):
    assert np.array_equal(a.kf.x, b.kf.x) and np.array_equal(a.kf.P, b.kf.P)


CONFIGS = {
    'simulated pack (soc, v1, s)': (VEH, EkfConfig()),
    'no R0 state': (VEH, EkfConfig(estimate_r0=False)),
    'capacity': (VEH, EkfConfig(estimate_capacity=True)),
    'TUM calibration (soc, v1, s, v2, b)': (REAL, config_for_vehicle(REAL)),
    'every state': (
        REAL,
        config_for_vehicle(REAL, estimate_capacity=True, hysteresis_v=0.3),
    ),
    'no evidence bound, rate only when converged': (
        REAL,
        config_for_vehicle(REAL, max_soc_rate_sigma_per_s=0.0, max_soc_rate_always=False),
    ),
}


@pytest.mark.parametrize('name', list(CONFIGS))
@pytest.mark.parametrize('soc0', [0.7, None])
def test_compiled_step_equals_the_float_back_end(drive, name, soc0):
    veh, cfg = CONFIGS[name]
    dts, cur, volt = drive
    a, b = _pair(veh, cfg, soc0)
    temps = [None, 25.0, 8.0, 40.0, float('nan')]
    for k in range(len(dts)):
        z = volt[k] if k % 7 else None  # predictions without a voltage
        if k % 53 == 0:
            z = float('nan')  # a non-finite voltage: counted, predict only
        i = cur[k]
        if k == 400:
            i = float('inf')  # an invalid step: repeated estimate, counted
        measured = k % 11 != 0  # model-current steps inflate Q and R
        temp = temps[(k // 300) % len(temps)]
        _same(a.step(dts[k], i, z, measured, temp), b.step(dts[k], i, z, measured, temp), k)
    _state_same(a, b)
    assert a.update_count == b.update_count > 0


def test_rest_reading_after_resume_and_reading_the_state_between_steps(drive):
    dts, cur, volt = drive
    a, b = _pair(REAL, config_for_vehicle(REAL), 0.8)
    for k in range(600):
        _same(a.step(dts[k], cur[k], volt[k]), b.step(dts[k], cur[k], volt[k]), k)
    sa, sb = a.export_state(1000.0), b.export_state(1000.0)
    sa_, sb_ = dict(sa), dict(sb)
    for s in (sa_, sb_):  # the configuration's fingerprint names the back-end
        s.pop('config_fingerprint')
    assert sa_ == sb_
    for f, s in ((a, sa), (b, sb)):
        f.resume(s, 1000.0 + 3600.0)  # an hour's rest: the next voltage is an at-rest reading
    for k in range(600, 1200):
        _same(a.step(dts[k], cur[k], volt[k]), b.step(dts[k], cur[k], volt[k]), k)
        if k % 97 == 0:  # somebody reads and changes the state between steps
            for f in (a, b):
                f.kf.P[1, 1] += 1e-4
                f.kf.x = f.kf.x.copy()
    _state_same(a, b)


def test_divergence_reinitialisation_and_covariance_repair():
    cfg = EkfConfig(divergence_window=20, divergence_patience=5, voltage_noise_std_v=0.01)
    a, b = _pair(VEH, cfg, 0.9)
    ocv = a.ocv(0.3)
    events = 0
    for k in range(300):  # a voltage far from the state: the NIS mean diverges
        oa, ob = a.step(0.1, 2.0, ocv), b.step(0.1, 2.0, ocv)
        _same(oa, ob, k)
        events += oa.event != 0
    assert a.reinit_count == b.reinit_count > 0 and events > 0
    for f in (a, b):  # a covariance that fails the Cholesky test: repaired the same way
        P = f.kf.P
        P[1, 2] = P[2, 1] = 10.0 * math.sqrt(P[1, 1] * P[2, 2])
    _same(a.step(0.1, 5.0, None), b.step(0.1, 5.0, None), 300)
    assert a._kout[kernel.O_CHOL_FAILED] == 1.0  # the kernel's test failed; Python repaired
    for k in range(301, 320):
        _same(a.step(0.1, 5.0, ocv - 0.2), b.step(0.1, 5.0, ocv - 0.2), k)
    _state_same(a, b)
    assert np.linalg.eigvalsh(a.kf.P).min() > 0


def test_configurations_the_kernel_does_not_cover_run_the_float_back_end():
    for cfg in (
        config_for_vehicle(REAL, model_error_consider=True),
        EkfConfig(adaptive_r_window=50),
        EkfConfig(smoothed_tables=False),
        EkfConfig(backend='filterpy'),
    ):
        assert SocEkf(VEH if cfg.model_error_std_v == 0 else REAL, cfg, soc0=0.5)._jit is None


def test_model_current_steps_of_a_converged_filter(drive):
    """Unmeasured steps with a small covariance, where R's model-current term decides S
    (libm's pow(v, 2) is off by one ulp for ~0.1 % of values: both paths square by v * v)."""
    dts, cur, volt = drive
    a, b = _pair(VEH, EkfConfig(), 0.6)
    for f in (a, b):
        f.kf.P = np.diag([1e-6, 1e-4, 1e-4])
    for k in range(len(dts)):
        measured = k % 3 == 0
        _same(
            a.step(dts[k], cur[k], volt[k], measured), b.step(dts[k], cur[k], volt[k], measured), k
        )
    _state_same(a, b)


def test_signed_zeros_of_the_covariance_are_kept_as_python_keeps_them():
    """dt = 0 makes Q's off-diagonal -0.0; a P entry of -0.0 then stays -0.0 (as d d p + q)."""
    a, b = _pair(VEH, EkfConfig(), 0.6)
    for f in (a, b):
        P = f.kf.P
        P[0, 1] = P[1, 0] = -0.0
        f.step(0.0, 10.0, None)
    assert a.kf.P.tobytes() == b.kf.P.tobytes()
    assert a.export_state(1.0)['P'] == b.export_state(1.0)['P']


def test_a_negative_eigenvalue_floor_is_refused():
    with pytest.raises(ValueError, match='p_eig_floor'):
        EkfConfig(p_eig_floor=-1e-9)
