"""Online load calibration (core/calibration.py): the regressors are the model's own sensitivity,
streaming == vectorized, recovery of a known truth, what standstill / constant speed can and
cannot tell, bad samples, bounds, changes, never NaN."""

from dataclasses import replace
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import StreamingModel, load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.calibration import (
    CalibrationConfig,
    ChainGain,
    LoadCalibrator,
    calibrated_vehicle,
    run_calibration,
)

VEH = load_vehicle('bmw_i3_2014')
EPA = load_vehicle('bmw_i3_2014_epa')


def _drive(names=('udds',), rate=10.0):
    ts, vs, t0 = [], [], 0.0
    for n in names:
        c = resample(load_cycle(n), rate)
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 1.0 / rate
    return np.concatenate(ts), np.concatenate(vs)


def _truth_power(truth, t, v, grade=None, aux=None, noise_w=0.0, seed=0):
    r = simulate(truth, t, v, grade_rad=grade, aux_power_w=aux, soc0=0.9)
    # the truth's step power as the sample (its trapezoid over a step smooths it a little)
    m = np.array(r.battery_power_w)
    if noise_w:
        m = m + np.random.default_rng(seed).normal(0.0, noise_w, m.size)
    return m


def test_chain_gain_is_the_models_own_sensitivity():
    """g * F_roll * v equals the finite difference of the model's battery power in c_rr."""
    t, v = _drive(('udds', 'us06'))
    d = 1e-4
    r0 = simulate(VEH, t, v)
    r1 = simulate(replace(VEH, rolling_resistance=VEH.rolling_resistance * (1 + d)), t, v)
    g = ChainGain(VEH).v(
        r0.motor_speed_radps, r0.motor_torque_nm, r0.wheel_power_demand_w, r0.mode, r0.limits
    )
    vm = r0.wheel_speed_radps * VEH.wheel_radius_m
    pred = g * r0.rolling_force_n * vm * d
    fd = r1.battery_power_w - r0.battery_power_w
    use = (g > 0) & (np.abs(fd) > 1e-3)
    assert use.sum() > 5000
    rel = np.abs(pred[use] - fd[use]) / np.abs(fd[use])
    assert np.median(rel) < 2e-3 and np.mean(rel < 0.02) > 0.97
    # where the model clamps (regen limit: friction brakes take the rest) the sensitivity is 0
    clamped = (r0.limits & 32) != 0
    assert clamped.any() and np.all(g[clamped] == 0.0)
    assert np.allclose(fd[clamped], 0.0, atol=1e-6)
    # scalar path == vectorized path
    k = np.flatnonzero(use)[::997]
    gs = ChainGain(VEH)
    for i in k:
        a = gs(
            r0.motor_speed_radps[i],
            r0.motor_torque_nm[i],
            r0.wheel_power_demand_w[i],
            int(r0.mode[i]),
            int(r0.limits[i]),
        )
        assert a == pytest.approx(g[i], rel=1e-12)


@pytest.mark.parametrize('base', [VEH, EPA], ids=['physics', 'epa'])
def test_calibrated_vehicle_scales_the_forces(base):
    t, v = _drive(('hwfet',))
    r0 = simulate(base, t, v)
    r1 = simulate(calibrated_vehicle(base, 1.3, 0.8, 1.1), t, v)
    m = r0.mode != 0
    assert np.allclose(r1.rolling_force_n[m], 1.3 * r0.rolling_force_n[m], rtol=1e-12)
    assert np.allclose(r1.aero_force_n[m], 0.8 * r0.aero_force_n[m], rtol=1e-12)
    assert np.allclose(r1.inertia_force_n[m], 1.1 * r0.inertia_force_n[m], rtol=1e-12)
    assert calibrated_vehicle(base).name.endswith('+calibrated')


def test_streaming_equals_vectorized():
    t, v = _drive(('udds', 'us06'))
    grade = 0.02 * np.sin(np.arange(t.size) / 900.0)
    truth = calibrated_vehicle(VEH, 1.25, 0.9)
    pm = _truth_power(truth, t, v, grade, VEH.aux_power_w + 300.0, noise_w=300.0)
    pm[1000] = np.nan
    pm[2000] = np.inf
    pm[3000] = 5e6  # absurd: a bad sample
    ref = simulate(VEH, t, v, grade_rad=grade, soc0=0.9)
    run = run_calibration(VEH, ref, pm, snapshot_at=[5000])
    m = StreamingModel(VEH, soc0=0.9)
    c = LoadCalibrator(VEH)
    snap = None
    for k in range(t.size):
        c.step(m.step(t[k], v[k], grade[k]), float(pm[k]))
        if k == 5000:
            snap = c.calibration()
    b = c.calibration()
    for a, bb in ((run.final, b), (run.snapshots[5000], snap)):
        assert a.names == bb.names and a.updates == bb.updates and a.invalid == bb.invalid
        for n in a.names:
            assert a.values[n] == pytest.approx(bb.values[n], rel=1e-9, abs=1e-9)
            assert a.std[n] == pytest.approx(bb.std[n], rel=1e-9, abs=1e-12)
    assert b.invalid == 2  # inf and 5e6; NaN is "no measurement"
    assert run.values.shape == (run.window_end_index.size, len(run.names))


def test_recovers_a_known_truth_and_its_std_is_consistent():
    """Noise-free grade, measurement noise: the estimates move from the prior to the truth and
    the truth stays inside 3 sigma."""
    t, v = _drive(('udds', 'hwfet', 'us06') * 2)
    truth = calibrated_vehicle(VEH, 1.3, 0.85)
    pm = _truth_power(truth, t, v, aux=VEH.aux_power_w + 500.0, noise_w=500.0, seed=3)
    cfg = CalibrationConfig(height_std_m=0.0, cold_length_m=0.0, start_time_s=0.0)
    run = run_calibration(VEH, simulate(VEH, t, v, soc0=0.9), pm, cfg)
    f = run.final
    truth_x = {'rolling': 1.3, 'aero': 0.85, 'aux_w': 500.0}
    for n, x in truth_x.items():
        assert abs(f.values[n] - x) <= 3 * f.std[n], (n, f.values[n], f.std[n])
    assert abs(f.values['rolling'] - 1.3) < 0.1 and abs(f.values['aero'] - 0.85) < 0.05
    assert abs(f.values['aux_w'] - 500.0) < 100.0
    assert f.std['rolling'] < 0.5 * 0.35 and f.excitation['aero'] > 0.5
    # consistency over the second half of the drive
    half = run.window_end_index > t.size // 2
    for n, x in truth_x.items():
        j = run.names.index(n)
        z = (run.values[half, j] - x) / run.std[half, j]
        assert np.mean(np.abs(z) <= 3.0) > 0.95, n


def test_standstill_moves_only_the_aux_and_never_the_road_load():
    """An hour at standstill: the road-load factors and their std do not change (their process
    noise is per km); the aux draw is learned."""
    t, v = _drive(('udds',))
    tt = np.concatenate([t, t[-1] + 0.1 + np.arange(36000) * 0.1])
    vv = np.concatenate([v, np.zeros(36000)])
    truth = calibrated_vehicle(VEH, 1.2, 1.0)
    pm = _truth_power(truth, tt, vv, aux=VEH.aux_power_w + 700.0, noise_w=200.0)
    ref = simulate(VEH, tt, vv, soc0=0.9)
    kend = t.size - 1
    run = run_calibration(VEH, ref, pm, snapshot_at=[kend])
    a, b = run.snapshots[kend], run.final
    for n in ('rolling', 'aero', 'mass') if 'mass' in a.values else ('rolling', 'aero'):
        # correlation with the aux moves them a little; no drift and no growing std
        assert abs(b.values[n] - a.values[n]) < 0.5 * a.std[n]
        assert b.std[n] <= a.std[n] * 1.0001
    assert abs(b.aux_offset_w() - 700.0) < 50.0
    assert b.time_s > a.time_s + 3500 and abs(b.distance_m - a.distance_m) < 50.0


def _with_charging_stop(t, v, pm, at_s=1000.0, minutes=20.0, power_w=-40e3):
    """The drive with a charging stop inserted at the first standstill after ``at_s``: the car
    parked for ``minutes`` with a charger putting ``-power_w`` into the battery."""
    k = int(np.flatnonzero((t >= at_s) & (v == 0.0))[0])
    n = int(minutes * 600)
    dt = t[1] - t[0]
    tt = np.concatenate([t[: k + 1], t[k] + dt * np.arange(1, n + 1), t[k + 1 :] + n * dt])
    vv = np.concatenate([v[: k + 1], np.zeros(n), v[k + 1 :]])
    pp = np.concatenate([pm[: k + 1], np.full(n, power_w), pm[k + 1 :]])
    return tt, vv, pp, k, n


def test_a_charging_stop_is_not_a_load():
    """A 40 kW charger for 20 minutes at a stop mid-drive: left out as no measurement (counted),
    so the unlogged draw and the road load after it are those of the same drive without the
    stop - with the rule off, the charger pins the aux at its lower bound.  Streaming ==
    vectorized, snapshots count the samples up to them."""
    t, v = _drive(('udds', 'udds'))
    truth = calibrated_vehicle(VEH, 1.2, 1.0)
    pm = _truth_power(truth, t, v, aux=VEH.aux_power_w + 400.0, noise_w=200.0, seed=2)
    tt, vv, pp, k, n = _with_charging_stop(t, v, pm)
    base = run_calibration(VEH, simulate(VEH, t, v, soc0=0.9), pm).final
    ref = simulate(VEH, tt, vv, soc0=0.9)
    run = run_calibration(VEH, ref, pp, snapshot_at=[k + n // 2])
    f = run.final
    assert f.charging_samples == n and f.invalid == 0
    assert run.snapshots[k + n // 2].charging_samples == n // 2
    assert abs(f.values['aux_w'] - base.values['aux_w']) < 30.0
    for name in ('rolling', 'aero', 'mass'):
        assert abs(f.values[name] - base.values[name]) < 0.01, name
    assert abs(f.aux_offset_w() - 400.0) < 100.0
    assert f.as_dict()['charging_samples'] == n
    # the same samples one at a time
    m = StreamingModel(VEH, soc0=0.9)
    c = LoadCalibrator(VEH)
    for i in range(tt.size):
        c.step(m.step(tt[i], vv[i]), float(pp[i]))
    s = c.calibration()
    assert s.charging_samples == n and s.updates == f.updates
    for name in f.names:
        assert s.values[name] == pytest.approx(f.values[name], rel=1e-9, abs=1e-9)
    # without the rule the charger is an unlogged draw of -40 kW: pinned at the bound
    off = run_calibration(VEH, ref, pp, CalibrationConfig(charging_power_w=0.0)).final
    assert off.charging_samples == 0
    assert off.values['aux_w'] < base.values['aux_w'] - 500.0
    # regen while moving is never a charger (the model's mode is not standstill)
    assert run_calibration(VEH, simulate(VEH, t, v, soc0=0.9), pm).final.charging_samples == 0


def test_constant_speed_cannot_separate_rolling_from_aero():
    """At one constant speed rolling, aero and the aux draw are all one constant power: the
    split stays near the priors' (strong negative correlation), their sum is right."""
    t = np.arange(0.0, 3600.0, 0.1)
    v = np.full(t.size, 25.0)
    v[:300] = np.linspace(0, 25.0, 300)
    truth = calibrated_vehicle(VEH, 1.4, 1.0)
    pm = _truth_power(truth, t, v, noise_w=300.0)
    cfg = CalibrationConfig(height_std_m=0.0, cold_length_m=0.0, start_time_s=0.0)
    ref = simulate(VEH, t, v, soc0=0.9)
    f = run_calibration(VEH, ref, pm, cfg).final
    names = list(f.names)
    P = f.cov()
    i, j = names.index('rolling'), names.index('aero')
    assert P[i, j] / math.sqrt(P[i, i] * P[j, j]) < -0.5
    # the excess power at 25 m/s is right; it is shared, not all put on rolling
    sl = slice(1000, None)
    g = ChainGain(VEH).v(
        ref.motor_speed_radps, ref.motor_torque_nm, ref.wheel_power_demand_w, ref.mode, ref.limits
    )[sl]
    gv = float(np.mean(g * ref.wheel_speed_radps[sl] * VEH.wheel_radius_m))
    fr = float(np.mean(ref.rolling_force_n[sl]))
    fa = float(np.mean(ref.aero_force_n[sl]))
    got = gv * ((f.values['rolling'] - 1) * fr + (f.values['aero'] - 1) * fa) + f.values['aux_w']
    assert got == pytest.approx(gv * 0.4 * fr, rel=0.05)
    assert f.values['aero'] > 1.02 and f.values['aux_w'] > 100.0 and f.values['rolling'] < 1.35


def test_bad_samples_bounded_influence_and_no_nan():
    t, v = _drive(('udds',))
    pm = _truth_power(VEH, t, v, noise_w=200.0)
    ref = simulate(VEH, t, v, soc0=0.9)
    clean = run_calibration(VEH, ref, pm).final
    bad = pm.copy()
    bad[5000:5010] = 150000.0  # a one-second 150 kW spike (plausible magnitude, wrong)
    bad[6000] = np.nan
    bad[7000] = -np.inf
    got = run_calibration(VEH, ref, bad).final
    assert got.invalid == 1 and got.rejected >= 1
    for n in ('rolling', 'aero', 'aux_w'):
        assert math.isfinite(got.values[n]) and math.isfinite(got.std[n])
        assert abs(got.values[n] - clean.values[n]) < 1.5 * clean.std[n], n


def test_absurd_measurements_stay_inside_the_physical_bounds():
    t, v = _drive(('udds', 'hwfet'))
    ref = simulate(VEH, t, v, soc0=0.9)
    cfg = CalibrationConfig()
    for scale in (4.0, -1.0):
        f = run_calibration(VEH, ref, scale * np.asarray(ref.battery_power_w), cfg).final
        assert cfg.rolling_min <= f.values['rolling'] <= cfg.rolling_max
        assert cfg.aero_min <= f.values['aero'] <= cfg.aero_max
        assert cfg.aux_min_w <= f.values['aux_w'] <= cfg.aux_max_w
        assert all(math.isfinite(x) for x in f.values.values())
        assert all(math.isfinite(x) for x in f.std.values())
        assert calibrated_vehicle(VEH, f.rolling, f.aero, f.mass).rolling_resistance > 0


def test_aux_step_is_followed():
    """A heater switched on (+2 kW) in city driving: the aux estimate follows within ~2 km (the
    first stop after the step pins it; before that a hill the GPS does not show explains the
    excess as well)."""
    t, v = _drive(('udds', 'udds'))
    aux = np.full(t.size, VEH.aux_power_w)
    k0 = int(np.searchsorted(t, 2200.0))
    aux[k0:] += 2000.0
    pm = _truth_power(VEH, t, v, aux=aux, noise_w=300.0, seed=5)
    ref = simulate(VEH, t, v, soc0=0.9)  # the model does not know the heater
    run = run_calibration(VEH, ref, pm)
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    j = run.names.index('aux_w')
    ks = run.window_end_index
    after = ks > k0
    ok = np.abs(run.values[:, j] - 2000.0) < 400.0
    first = ks[np.flatnonzero(after & ok)[0]]
    assert d[first] - d[k0] < 2100.0
    assert np.all(ok[after & (d[ks] > d[k0] + 2100.0)])
    assert run.final.changes >= 1


def test_a_hill_the_gps_does_not_show_is_a_hill():
    """A 30 m climb over 600 m that the model's grade does not show, placed at 10 points of a
    city drive: the burst of excess energy is a change, and the candidate that explains it best
    is a slope error of the height states (energy per distance; it fades over the height error's
    correlation length) - not more rolling resistance, a heavier car or an unlogged heater
    carried to the end of the drive, which is where it goes when the hill is not a candidate."""
    t, v = _drive(('udds', 'udds'))
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    ref = simulate(VEH, t, v, soc0=0.9)  # the model's grade: flat
    flat = run_calibration(VEH, ref, _truth_power(VEH, t, v, noise_w=300.0, seed=5))

    def carried(cfg, d0):
        grade = np.where((d >= d0) & (d < d0 + 600.0), math.atan(30.0 / 600.0), 0.0)
        pm = _truth_power(VEH, t, v, grade=grade, noise_w=300.0, seed=5)
        cal = LoadCalibrator(VEH, cfg)
        run = run_calibration(VEH, ref, pm, calibrator=lambda veh, c: cal)
        k = run.window_end_index
        after = (d[k] > d0 + 600.0) & (d[k] < d0 + 3600.0)
        dev = {
            n: float(np.max(np.abs(run.values[after, j] - flat.values[after, j])))
            for j, n in enumerate(run.names)
            if n in ('rolling', 'aux_w', 'mass')
        }
        return run.final.changes, cal.last_change, dev

    at = np.arange(3000.0, 22000.0, 2000.0)
    with_hill = [carried(CalibrationConfig(), d0) for d0 in at]
    without = [carried(CalibrationConfig(change_hill=False), d0) for d0 in at]
    assert all(ch >= 1 for ch, _, _ in with_hill + without)  # each climb is a change
    assert sum(last == 'hill' for _, last, _ in with_hill) >= 8
    assert not any(last == 'hill' for _, last, _ in without)

    def carried_off(runs):
        """per climb: the largest deviation carried, in units of rolling 0.35, aux 150 W,
        mass 0.05; the median over the climbs"""
        score = [max(v['rolling'] / 0.35, v['aux_w'] / 150.0, v['mass'] / 0.05) for *_, v in runs]
        return float(np.median(score))

    # measured: 0.6 with the candidate (9 of the 10 climbs a hill; rolling ~0.25 from the
    # ordinary updates), 5.1 without (rolling +1.6 ... +1.9, aux +1.9 ... +2.9 kW or mass +0.19,
    # by where the climb is)
    assert carried_off(with_hill) < 1.0
    assert carried_off(without) > 3.0


def test_config_is_validated():
    with pytest.raises(ValueError, match='window_s'):
        CalibrationConfig(window_s=0.0)
    with pytest.raises(ValueError, match='rolling_min'):
        CalibrationConfig(rolling_min=2.0, rolling_max=1.5)
    with pytest.raises(ValueError, match='finite'):
        CalibrationConfig(aux_q_w2_per_s=float('nan'))


def test_snapshot_api():
    t, v = _drive(('udds',))
    ref = simulate(VEH, t, v, soc0=0.9)
    f = run_calibration(VEH, ref, _truth_power(VEH, t, v, noise_w=100.0)).final
    d = f.as_dict()
    assert set(d) >= {'values', 'std', 'excitation', 'aux_offset_w', 'distance_learned_m'}
    assert 0.0 <= min(f.excitation.values()) and max(f.excitation.values()) <= 1.0
    total = float(np.sum(ref.wheel_speed_radps * VEH.wheel_radius_m * ref.dt_s))
    assert total - 50.0 < f.distance_m <= total + 1e-6  # all but the last (open) window
    assert f.distance_since_start_m == pytest.approx(total, rel=1e-12)
    # the transients decay ahead
    assert f.aux_offset_w(1e6) == pytest.approx(f.values['aux_w'])
    assert f.rolling_cold_factor(1e7) == pytest.approx(0.0, abs=1e-12)
    veh = f.vehicle(VEH)
    assert veh.rolling_resistance == pytest.approx(VEH.rolling_resistance * f.rolling / f.mass)


def test_msg_fields_match_the_message(repo_root):
    """core.calibration.Calibration.msg_fields() == bev_msgs/msg/ModelCalibration.msg (read as
    text: no ROS needed), names and kinds; every value finite."""
    text = (repo_root / 'bev_msgs' / 'msg' / 'ModelCalibration.msg').read_text()
    fields = {}
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if line and '=' not in line:
            typ, name = line.split()[:2]
            fields[name] = typ
    assert fields.pop('header') == 'std_msgs/Header'
    t, v = _drive(('udds',))
    ref = simulate(VEH, t, v, soc0=0.9)
    for cfg in (CalibrationConfig(), CalibrationConfig(estimate_mass=False, height_std_m=0.0)):
        got = run_calibration(VEH, ref, _truth_power(VEH, t, v, noise_w=100.0), cfg).final
        mf = got.msg_fields()
        assert set(mf) == set(fields)
        for name, typ in fields.items():
            if typ == 'string':
                assert isinstance(mf[name], str), name
                continue
            assert isinstance(mf[name], int if typ.startswith('uint') else float), name
            assert math.isfinite(mf[name])
    assert mf['mass_factor'] == 1.0 and mf['mass_factor_std'] == 0.0


def test_msg_fields_fill_the_ros_message():
    msg_mod = pytest.importorskip(
        'bev_msgs.msg', reason='bev_msgs not built: run through make test'
    )
    t, v = _drive(('udds',))
    ref = simulate(VEH, t, v, soc0=0.9)
    f = run_calibration(VEH, ref, _truth_power(VEH, t, v, noise_w=100.0)).final
    m = msg_mod.ModelCalibration()
    for k, val in f.msg_fields().items():
        setattr(m, k, val)  # rosidl checks the type and range of every field
    assert m.updates == f.updates and m.rolling_factor == f.rolling


def test_calibrated_power_is_the_calibrated_chain():
    """The estimator's per-sample calibrated power (its linearisation) against the backward
    chain run with the calibrated VehicleParams: the same energy, the same powers (SOC 0.7: away
    from the SOC window, where the regen a full pack refuses depends on the path)."""
    t, v = _drive(('udds', 'us06'))
    cfg = CalibrationConfig(cold_length_m=0.0, start_time_s=0.0, height_std_m=0.0)
    c = LoadCalibrator(VEH, cfg)
    c.x[:4] = [1.3, 0.85, 300.0, 1.1]  # a calibration, as if learned
    m = StreamingModel(VEH, soc0=0.7)
    lin = np.array([c.calibrated_power_w(m.step(t[k], v[k])) for k in range(t.size)])
    full = simulate(calibrated_vehicle(VEH, 1.3, 0.85, 1.1), t, v,
                    aux_power_w=VEH.aux_power_w + 300.0, soc0=0.7)  # fmt: skip
    dt = full.dt_s
    e_lin, e_full = float(np.dot(lin, dt)), float(np.dot(full.battery_power_w, dt))
    assert e_lin == pytest.approx(e_full, rel=0.003)  # measured: 0.09 %
    moving = full.mode != 0
    err = np.abs(lin - full.battery_power_w)[moving]
    assert np.median(err) < 0.02 * np.median(np.abs(full.battery_power_w[moving])) + 20.0


def test_reference_consumption_is_the_calibrated_chain_on_the_cycle():
    """ReferenceConsumption (linear in the corrections, one reference run) against simulate() of
    the calibrated vehicle on the same cycle with the aux draw ahead; its std is J P J^T."""
    from bev_energy_model.core.calibration import ReferenceConsumption, reference_consumption_model
    from bev_energy_model.core.calibration.snapshot import Calibration

    rc = reference_consumption_model(VEH, 'udds')
    assert reference_consumption_model(VEH, 'udds') is rc  # cached per vehicle and cycle
    t, v = _drive(('udds',))
    plain = simulate(VEH, t, v, aux_power_w=np.full(t.size, 400.0), soc0=0.8)
    c0, s0 = rc(None, 400.0)
    e_plain = float(np.dot(plain.battery_power_w, plain.dt_s)) / 3600.0
    assert c0 == pytest.approx(e_plain / (plain.distance_m[-1] / 1000.0), rel=1e-6)
    assert s0 == 0.0
    c = LoadCalibrator(VEH)
    c.x[:4] = [1.3, 0.85, 250.0, 1.1]
    c.x[c.names.index('rolling_cold')] = 2.0  # transients and height are not persistent
    c.x[c.names.index('height_m')] = 30.0
    cal = c.calibration()
    assert isinstance(cal, Calibration)
    full = simulate(
        calibrated_vehicle(VEH, 1.3, 0.85, 1.1), t, v, aux_power_w=np.full(t.size, 650.0), soc0=0.8
    )
    c_full = float(np.dot(full.battery_power_w, full.dt_s)) / 3600.0 / (full.distance_m[-1] / 1e3)
    c1, s1 = rc(cal, 400.0)
    assert c1 == pytest.approx(c_full, rel=0.005)  # measured 0.2 %
    assert c1 > c0
    # std: the prior covariance through the sensitivities, by hand
    names = ('rolling', 'aero', 'aux_w', 'mass')
    j = np.array([rc.j[n] for n in names])
    P = cal.cov()[:4, :4]
    assert s1 == pytest.approx(math.sqrt(j @ P @ j) / 3600.0 / rc.distance_km, rel=1e-9)
    assert isinstance(ReferenceConsumption(VEH, 'us06', rate_hz=1.0).distance_km, float)
    # the aux part at a drive's pace: at the cycle's own pace nothing changes; at half the time
    # per km the aux energy per km halves
    assert rc(cal, 400.0, rc.s_per_km)[0] == pytest.approx(c1, rel=1e-12)
    aux_per_km = (400.0 + 250.0) * rc.s_per_km / 3600.0
    assert rc(cal, 400.0, 0.5 * rc.s_per_km)[0] == pytest.approx(c1 - 0.5 * aux_per_km, rel=2e-3)
