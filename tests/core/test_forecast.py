"""Energy forecast (core/forecast.py) and ``bev forecast``: no future measurement is used, open
loop is the preset chain, the calibrated forecast of a known different car beats open loop, the
JSON contract, CSV == bag, and the command's errors."""

import argparse
from dataclasses import replace
import json
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.calibration import CalibrationConfig, calibrated_vehicle
from bev_energy_model.core.ekf import EkfConfig
from bev_energy_model.core.forecast import (
    TUM_EKF_CONFIG,
    TUM_TEST_MASS_KG,
    ForecastConfig,
    TripData,
    bms_soc_at,
    checkpoint_indices,
    ema,
    forecast_trip,
    history_forecast_wh,
    measured_energy_after_wh,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack

VEH = load_vehicle('tum_i3_battery_identified')
KEYS = {
    'fraction',
    'time_s',
    'distance_m',
    'predicted_energy_wh',
    'predicted_energy_lower_wh',
    'predicted_energy_upper_wh',
    'predicted_end_soc',
    'predicted_end_soc_lower',
    'predicted_end_soc_upper',
    'calibration',
}


def sim_trip(truth=None, names=('udds', 'hwfet'), hvac=None, seed=1, rate=2.0) -> TripData:
    """A simulated drive as a TripData: the truth car's battery power through the aged truth pack
    (sensor noise, current bias), logged aux = the preset's base load + ``hvac``."""
    ts, vs, t0 = [], [], 0.0
    for n in names:
        c = resample(load_cycle(n), rate)
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 1.0 / rate
    t = np.concatenate(ts)
    v = np.concatenate(vs)
    h = np.zeros(t.size) if hvac is None else np.broadcast_to(hvac, t.shape).astype(float)
    aux = VEH.aux_power_w + h
    truth = truth or VEH
    r = simulate(truth, t, v, aux_power_w=aux + 300.0, soc0=0.85)
    pk = run_pack(
        VEH,
        PackTruthParams(soc0=0.85, seed=seed, voltage_noise_std_v=0.5, current_bias_a=0.5),
        t,
        r.battery_power_w,
    )
    return TripData(
        name='sim',
        time_s=t,
        speed_mps=v,
        grade_rad=np.zeros(t.size),
        aux_power_w=aux,
        hvac_power_w=h,
        pack_voltage_v=pk['measured_voltage_v'],
        pack_current_a=pk['measured_current_a'],
        battery_temperature_c=np.full(t.size, 25.0),
        ambient_temperature_c=np.full(t.size, 20.9),
        bms_soc=pk['soc'],
    )


def _future_garbage(tr: TripData, k: int, seed=0) -> TripData:
    """Every measurement after sample k replaced by other values (speed and grade kept)."""
    rng = np.random.default_rng(seed)
    n = len(tr) - k - 1

    def f(a, lo, hi):
        a = a.copy()
        a[k + 1 :] = rng.uniform(lo, hi, n)
        return a

    return replace(
        tr,
        pack_voltage_v=f(tr.pack_voltage_v, 300, 400),
        pack_current_a=f(tr.pack_current_a, -100, 300),
        hvac_power_w=f(tr.hvac_power_w, 0, 6000),
        aux_power_w=f(tr.aux_power_w, 0, 6000),
        battery_temperature_c=f(tr.battery_temperature_c, -10, 40),
        ambient_temperature_c=f(tr.ambient_temperature_c, -10, 40),
        bms_soc=f(tr.bms_soc, 0, 1),
    )


def test_no_future_measurement_is_used():
    tr = sim_trip(hvac=800.0)
    for f in (0.3, 0.6):
        k = checkpoint_indices(tr.distance_m, [f])[0]
        a = forecast_trip(VEH, tr, [f]).as_dict()
        b = forecast_trip(VEH, _future_garbage(tr, k), [f]).as_dict()
        assert a == b
    # ... and one pass with several checkpoints gives what each checkpoint alone gives
    both = forecast_trip(VEH, tr, [0.3, 0.6]).as_dict()['checkpoints']
    assert both[1] == forecast_trip(VEH, tr, [0.6]).as_dict()['checkpoints'][0]


def test_open_loop_is_the_preset_chain():
    tr = sim_trip()
    cfg = ForecastConfig()
    fc = forecast_trip(VEH, tr, [0.5], calibrate=False, config=cfg)
    c = fc.checkpoints[0]
    k = c.index
    s = tr.time_s[k:] - tr.time_s[k]
    aux = cfg.hvac.ahead_w(0.0, 20.9, s) + cfg.base_load_w
    r = simulate(
        VEH,
        tr.time_s[k:],
        tr.speed_mps[k:],
        grade_rad=tr.grade_rad[k:],
        aux_power_w=aux,
        soc0=c.soc_at_checkpoint,
        battery_temperature_c=25.0,
    )
    assert c.predicted_energy_wh == pytest.approx(float(np.dot(r.battery_power_w, r.dt_s)) / 3600)
    assert c.predicted_end_soc == pytest.approx(float(r.soc[-1]), abs=1e-12)
    assert c.calibration['values']['rolling'] == 1.0 and c.calibration['aux_offset_w'] == 0.0


def test_calibrated_forecast_of_a_different_car_beats_open_loop():
    truth = replace(calibrated_vehicle(VEH, 1.3, 0.85), mass_kg=VEH.mass_kg + 150)
    tr = sim_trip(truth, names=('udds', 'hwfet', 'us06', 'udds', 'hwfet'), rate=5.0)
    fr = [0.4, 0.6]
    # a simulated pack has no voltage-model error: the simulated pack's EKF settings
    # (EkfConfig(), see core/ekf/battery_calibration.py), not the real pack's TUM_EKF_CONFIG
    # (and the EKF's SOC as the end SOC's start: this drive's "BMS" is the truth pack's SOC)
    cfg = ForecastConfig(ekf=EkfConfig(), soc_basis='ekf')
    cal = forecast_trip(VEH, tr, fr, config=cfg)
    ol = forecast_trip(VEH, tr, fr, calibrate=False, config=cfg)
    for c, o in zip(cal.checkpoints, ol.checkpoints):
        m = measured_energy_after_wh(tr, c.index)
        ec, eo = abs(c.predicted_energy_wh - m) / m, abs(o.predicted_energy_wh - m) / m
        assert ec < 0.5 * eo and ec < 0.04, (ec, eo)
        assert c.predicted_energy_lower_wh <= m <= c.predicted_energy_upper_wh
        # end SOC: the truth pack's SOC at the end
        assert c.soc_basis == 'ekf' and c.soc_at_checkpoint == c.ekf_soc_at_checkpoint
        assert abs(c.predicted_end_soc - tr.bms_soc[-1]) < 0.01


def test_a_charging_stop_is_not_a_load():
    """A 10-minute 30 A (~11 kW) charge at a stop before the 60 % checkpoint: the forecast from
    there is that of the same drive without the stop (the same road ahead), the end SOC higher
    by what the charge put in; with the charging rule off, the calibration takes the charger for
    an unlogged draw of -11 kW and the forecast ahead falls apart."""
    tr = sim_trip(names=('udds', 'udds'))
    d = tr.distance_m
    k = int(np.flatnonzero((d >= 0.4 * d[-1]) & (tr.speed_mps == 0.0))[0])
    ch = tr.with_charging_stop(k, 600.0, 30.0, VEH.capacity_ah)
    a = forecast_trip(VEH, tr, [0.6]).checkpoints[0]
    b = forecast_trip(VEH, ch, [0.6]).checkpoints[0]
    n = ch.time_s.size - tr.time_s.size
    assert b.calibration['charging_samples'] == n and a.calibration['charging_samples'] == 0
    assert b.predicted_energy_wh == pytest.approx(a.predicted_energy_wh, rel=0.02)
    assert b.distance_m == pytest.approx(a.distance_m)
    gain = float(ch.bms_soc[-1] - tr.bms_soc[-1])
    assert gain == pytest.approx(30.0 * 600.0 / 3600.0 / VEH.capacity_ah, rel=0.01)
    assert b.predicted_end_soc - a.predicted_end_soc == pytest.approx(gain, abs=0.005)
    off = ForecastConfig(calibration=CalibrationConfig(charging_power_w=0.0))
    c = forecast_trip(VEH, ch, [0.6], config=off).checkpoints[0]
    assert abs(c.predicted_energy_wh / a.predicted_energy_wh - 1.0) > 0.1
    # the history baseline leaves the charge out as well
    kb, ka = b.index, a.index
    assert history_forecast_wh(ch, kb) == pytest.approx(history_forecast_wh(tr, ka), rel=0.03)
    # a charge going on while the BMS's readings stopped: the carried SoC ends at full
    full = tr.with_charging_stop(k, 3.0 * 3600.0, 30.0, VEH.capacity_ah)
    n = full.time_s.size - tr.time_s.size
    bms = full.bms_soc.copy()
    bms[k + 1 : k + n + 1] = np.nan
    full = replace(full, bms_soc=bms)
    assert bms_soc_at(full, k + n, VEH.capacity_ah, 1e9) == 1.0
    fc = forecast_trip(VEH, full, [0.6], config=ForecastConfig(bms_max_age_s=1e6)).checkpoints[0]
    assert fc.soc_basis == 'bms' and fc.soc_at_checkpoint == 1.0  # (unclipped: ~2, refused)
    with pytest.raises(ValueError, match='standstill'):
        tr.with_charging_stop(int(np.argmax(tr.speed_mps)), 600.0, 30.0, VEH.capacity_ah)


def test_soc_basis_bms_reading_and_fallback():
    """The end SOC starts from the BMS's reported SoC where the drive has one up to the
    checkpoint (carried by a coulomb count of the measured current when it is not fresh), else
    from the EKF's; the predicted SOC drop is the same either way."""
    rng = np.random.default_rng(3)
    tr = sim_trip()
    # a BMS whose reading differs from the truth by a fixed 3 points (another SoC definition)
    tr = replace(tr, bms_soc=tr.bms_soc - 0.03)
    k = checkpoint_indices(tr.distance_m, [0.5])[0]
    auto = forecast_trip(VEH, tr, [0.5]).checkpoints[0]
    ekf = forecast_trip(VEH, tr, [0.5], config=ForecastConfig(soc_basis='ekf')).checkpoints[0]
    assert auto.soc_basis == 'bms' and auto.soc_at_checkpoint == pytest.approx(tr.bms_soc[k])
    assert ekf.soc_basis == 'ekf' and ekf.soc_at_checkpoint == ekf.ekf_soc_at_checkpoint
    assert auto.ekf_soc_at_checkpoint == ekf.ekf_soc_at_checkpoint
    assert auto.predicted_energy_wh == pytest.approx(ekf.predicted_energy_wh, rel=2e-3)
    drop_a = auto.soc_at_checkpoint - auto.predicted_end_soc
    drop_e = ekf.soc_at_checkpoint - ekf.predicted_end_soc
    assert drop_a == pytest.approx(drop_e, rel=1e-2)  # (a lower OCV: a little more charge)
    # the bounds: the BMS reading's 1 sigma instead of the EKF's variance, both around the drop
    zq = 1.6448536269514722
    sd_a = (auto.predicted_end_soc_upper - auto.predicted_end_soc_lower) / (2 * zq)
    sd_e = (ekf.predicted_end_soc_upper - ekf.predicted_end_soc_lower) / (2 * zq)
    sd_drop2 = sd_e**2 - ekf.ekf_soc_std_at_checkpoint**2
    assert sd_a == pytest.approx(math.sqrt(sd_drop2 + ForecastConfig().bms_soc_std ** 2), rel=0.02)
    # a stale reading is carried to the checkpoint by the coulomb count of the measured current
    j = k - 400
    stale = tr.bms_soc.copy()
    stale[j + 1 :] = np.nan
    t, i = tr.time_s, tr.pack_current_a
    q = float(np.sum(0.5 * (i[j + 1 : k + 1] + i[j:k]) * np.diff(t[j : k + 1])))
    want = tr.bms_soc[j] - q / (3600.0 * VEH.capacity_ah)
    got = bms_soc_at(replace(tr, bms_soc=stale), k, VEH.capacity_ah, 600.0)
    assert got == pytest.approx(want, abs=1e-12)
    assert abs(got - tr.bms_soc[k]) < 0.001  # (the pack's current bias: 0.5 A over 400 samples)
    # ... unless it is older than bms_max_age_s; readings outside [0, 1] or NaN are none
    assert bms_soc_at(replace(tr, bms_soc=stale), k, VEH.capacity_ah, t[k] - t[j] - 1) is None
    junk = np.where(rng.random(t.size) < 0.5, np.nan, 1.5)
    assert bms_soc_at(replace(tr, bms_soc=junk), k, VEH.capacity_ah, 600.0) is None
    none = replace(tr, bms_soc=np.full(t.size, np.nan))
    fb = forecast_trip(VEH, none, [0.5]).checkpoints[0]
    assert fb.soc_basis == 'ekf' and fb.as_dict() == ekf.as_dict()
    with pytest.raises(ValueError, match='no BMS SoC'):
        forecast_trip(VEH, none, [0.5], config=ForecastConfig(soc_basis='bms'))
    with pytest.raises(ValueError, match='soc_basis'):
        ForecastConfig(soc_basis='dashboard')
    with pytest.raises(ValueError, match='bms_soc_std'):
        ForecastConfig(bms_soc_std=math.nan)


def test_contract_and_sanity():
    tr = sim_trip(hvac=np.linspace(5000.0, 1000.0, 1))  # a constant 5 kW HVAC draw
    out = forecast_trip(VEH, tr, [0.2, 0.4, 0.6]).as_dict()
    json.dumps(out, allow_nan=False)
    assert out['trip'] == 'sim' and len(out['checkpoints']) == 3
    last_t = -1.0
    for c in out['checkpoints']:
        assert KEYS <= set(c)
        assert c['predicted_energy_lower_wh'] < c['predicted_energy_wh']
        assert c['predicted_energy_wh'] < c['predicted_energy_upper_wh']
        assert 0.0 <= c['predicted_end_soc_lower'] < c['predicted_end_soc']
        assert c['predicted_end_soc'] < c['predicted_end_soc_upper'] <= 1.0
        assert c['time_s'] > last_t
        last_t = c['time_s']
    with pytest.raises(ValueError, match=r'\(0, 1\)'):
        checkpoint_indices(tr.distance_m, [1.0])


def test_a_speed_glitch_is_left_out_as_the_model_node_leaves_it():
    """A drop of the logged speed within one sample (TripB02's kind: beyond the model's 15 m/s^2)
    made the forecast fail on the whole trip (the vectorized model refuses it); now the samples
    the model's input rules reject are left out, counted, and the forecast is the one of the
    drive without them."""
    tr = sim_trip()
    v = tr.speed_mps.copy()
    k = int(np.argmax(v > 15.0)) + 40
    v[k] = 0.2 * v[k]  # the speed signal drops for one sample
    glitched = replace(tr, speed_mps=v)
    with pytest.raises(ValueError, match='acceleration'):
        simulate(VEH, glitched.time_s, glitched.speed_mps)
    clean, dropped = glitched.model_accepted()
    assert dropped >= 1 and len(clean) == len(tr) - dropped
    assert tr.model_accepted() == (tr, 0)
    a = forecast_trip(VEH, glitched, [0.4]).as_dict()
    b = forecast_trip(VEH, clean, [0.4]).as_dict()
    assert a['rejected_samples'] == dropped and b['rejected_samples'] == 0
    assert a['checkpoints'] == b['checkpoints']


def test_helpers():
    t = np.arange(0.0, 100.0, 0.1)
    x = np.where(t >= 50.0, 1.0, 0.0)
    e = ema(t, x, 10.0)
    k = int(np.searchsorted(t, 60.0))
    assert e[k] == pytest.approx(1.0 - math.exp(-10.0 / 10.0), abs=0.01)
    tr = sim_trip()
    k = len(tr) // 2
    d = tr.distance_m
    hist = history_forecast_wh(tr, k)
    p = tr.battery_power_w
    so_far = float(np.sum(0.5 * (p[1 : k + 1] + p[:k]) * np.diff(tr.time_s[: k + 1]))) / 3600
    assert hist == pytest.approx(so_far / d[k] * (d[-1] - d[k]))


def test_tum_constants_match_the_validation_scripts():
    from validate_scripts import load

    assert load('validate_ekf').REAL_CFG == TUM_EKF_CONFIG
    assert load('validate_tum').TEST_CAR['mass_kg'] == TUM_TEST_MASS_KG


# ---- bev forecast -------------------------------------------------------------------------
@pytest.fixture
def short_trip(shared_data, tmp_path):
    src = shared_data / 'tum_i3' / 'TripB05.csv'
    if not src.is_file():
        pytest.skip('TUM trip B05 not available')
    lines = src.read_bytes().split(b'\n')
    p = tmp_path / 'TripB05.csv'
    p.write_bytes(b'\n'.join(lines[:5001]) + b'\n')  # 500 s, ~7 km
    return p


def _cmd(argv):
    from bev_energy_model.commands import forecast as cmd

    parser = argparse.ArgumentParser(prog='bev')
    cmd.register(parser.add_subparsers())
    try:
        args = parser.parse_args(['forecast', *argv])
    except SystemExit as exc:  # an option argparse refused (commands/argtypes.py)
        return exc.code
    return args.func(args)


def test_command_csv_json_and_table(short_trip, capsys):
    assert _cmd([str(short_trip), '--at', '0.2,0.5', '--json']) == 0
    out = json.loads(capsys.readouterr().out)
    assert out['trip'] == 'TripB05' and [c['fraction'] for c in out['checkpoints']] == [0.2, 0.5]
    assert all(KEYS <= set(c) for c in out['checkpoints'])
    assert _cmd([str(short_trip)]) == 0
    text = capsys.readouterr().out
    assert 'energy ahead Wh' in text and text.count('\n') >= 6
    assert _cmd([str(short_trip), '--at', '0.5', '--no-calibration', '--json']) == 0
    ol = json.loads(capsys.readouterr().out)
    assert ol['calibrated'] is False and ol['checkpoints'][0]['calibration']['aux_offset_w'] == 0


def test_command_route_plan(short_trip, capsys):
    """--route plan: the same JSON contract as --route actual, from the plan of what is left."""
    assert _cmd([str(short_trip), '--at', '0.4', '--route', 'plan', '--json']) == 0
    p = json.loads(capsys.readouterr().out)
    assert _cmd([str(short_trip), '--at', '0.4', '--json']) == 0
    a = json.loads(capsys.readouterr().out)
    assert p['route'] == 'plan' and a['route'] == 'actual'
    assert set(p) == set(a) and set(p['checkpoints'][0]) == set(a['checkpoints'][0])
    cp, ca = p['checkpoints'][0], a['checkpoints'][0]
    assert cp['distance_m'] == ca['distance_m'] and cp['calibration'] == ca['calibration']
    assert cp['predicted_energy_wh'] == pytest.approx(ca['predicted_energy_wh'], rel=0.25)
    assert _cmd([str(short_trip), '--at', '0.4', '--route', 'plan']) == 0
    assert 'route plan' in capsys.readouterr().out


def test_command_bag_equals_csv(short_trip, tmp_path, capsys):
    pytest.importorskip('rclpy')
    from bev_energy_model.bag.tum_import import import_tum

    bag = tmp_path / 'bag'
    import_tum(short_trip, bag)
    assert _cmd([str(short_trip), '--json']) == 0
    a = json.loads(capsys.readouterr().out)
    assert _cmd([str(bag), '--json']) == 0
    b = json.loads(capsys.readouterr().out)
    assert b['trip'] == 'TripB05'
    for ca, cb in zip(a['checkpoints'], b['checkpoints']):
        for k in ('time_s', 'distance_m', 'predicted_energy_wh', 'predicted_end_soc'):
            assert cb[k] == pytest.approx(ca[k], rel=1e-6, abs=1e-6), k
        # the bag's reference/bms_soc is the CSV's SoC [%] column: the same SOC basis
        assert ca['soc_basis'] == cb['soc_basis'] == 'bms'
        assert cb['soc_at_checkpoint'] == pytest.approx(ca['soc_at_checkpoint'], abs=1e-6)


def test_command_soc_basis(short_trip, tmp_path, capsys):
    assert _cmd([str(short_trip), '--at', '0.5', '--soc-basis', 'ekf', '--json']) == 0
    e = json.loads(capsys.readouterr().out)['checkpoints'][0]
    assert _cmd([str(short_trip), '--at', '0.5', '--json']) == 0
    b = json.loads(capsys.readouterr().out)['checkpoints'][0]
    assert e['soc_basis'] == 'ekf' and b['soc_basis'] == 'bms'
    assert e['soc_at_checkpoint'] == e['ekf_soc_at_checkpoint'] == b['ekf_soc_at_checkpoint']
    # a log without its SoC column: auto falls back to the EKF, bms is a one-line error
    lines = short_trip.read_text(encoding='latin-1').split('\n')
    head = lines[0].split(';')
    j = next(i for i, c in enumerate(head) if c.startswith('SoC'))
    rows = [ln.split(';') for ln in lines[1:] if ln]
    for r in rows:
        r[j] = ''
    p = tmp_path / 'TripB05.csv'
    p.write_text('\n'.join([lines[0]] + [';'.join(r) for r in rows]) + '\n', encoding='latin-1')
    assert _cmd([str(p), '--at', '0.5', '--json']) == 0
    assert json.loads(capsys.readouterr().out)['checkpoints'][0]['soc_basis'] == 'ekf'
    assert _cmd([str(p), '--at', '0.5', '--soc-basis', 'bms']) == 2
    err = capsys.readouterr().err
    assert 'no BMS SoC' in err and err.count('error:') == 1 and 'Traceback' not in err


@pytest.mark.parametrize(
    'argv,frag',
    [
        (['--route', 'plan', '--segment-m', '1'], '--segment-m'),
        (['--at', '0.2,1.0'], 'not a fraction'),
        (['--at', 'x'], 'not a number'),
        (['--vehicle', 'no_such_car'], 'unknown vehicle preset'),
        (['--mass-kg', '-3'], '--mass-kg'),
    ],
)
def test_command_errors(short_trip, capsys, argv, frag):
    assert _cmd([str(short_trip), *argv]) == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if 'error:' in ln]  # (argparse adds its usage)
    assert len(errors) == 1 and frag in errors[0] and 'Traceback' not in err, err


def test_command_bad_files(tmp_path, capsys):
    assert _cmd([str(tmp_path / 'nope.csv')]) == 2
    assert 'no such file' in capsys.readouterr().err
    p = tmp_path / 'bad.csv'
    p.write_text('a;b\n1;2\n')
    assert _cmd([str(p)]) == 2
    assert 'error' in capsys.readouterr().err
    d = tmp_path / 'notabag'
    d.mkdir()
    assert _cmd([str(d)]) == 2
    assert 'bag' in capsys.readouterr().err


def test_predict_energy_of_a_reference_cycle():
    """The API a range estimator calls: a snapshot and a future trace (here UDDS)."""
    from bev_energy_model.core.calibration import LoadCalibrator
    from bev_energy_model.core.forecast import predict_energy

    c = resample(load_cycle('udds'), 2.0)
    cal = LoadCalibrator(VEH)
    cal.x[:4] = [1.2, 0.9, 200.0, 1.05]
    snap = cal.calibration()
    ol = predict_energy(VEH, snap, c.time_s, c.speed_mps, 0.0, 0.0, 0.8, calibrated=False)
    r = simulate(VEH, c.time_s, c.speed_mps, aux_power_w=ForecastConfig().base_load_w, soc0=0.8)
    assert ol.energy_wh == pytest.approx(float(np.dot(r.battery_power_w, r.dt_s)) / 3600)
    pr = predict_energy(VEH, snap, c.time_s, c.speed_mps, 0.0, 0.0, 0.8, soc_var=1e-4)
    # more road load, +200 W and the prior's cold-start / wake-up transients: more energy
    assert pr.energy_wh > ol.energy_wh + 200.0 * c.duration_s / 3600
    assert 0 < pr.energy_std_wh < 0.5 * pr.energy_wh and pr.end_soc_std > 0.01
    assert pr.remaining_distance_m == pytest.approx(c.distance_m, rel=1e-3)
