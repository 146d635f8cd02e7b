#!/usr/bin/env python3
"""Speed of the online load calibration (core/calibration.py) and of ``bev forecast``.

    PYTHONPATH=bev_energy_model python bench/bench_calibration.py [--repeat N]

Targets (issue 13): the estimator adds < 20 us per 10 Hz sample; ``bev forecast`` of a 1-hour
drive with three checkpoints < 5 s.  Also: what the nodes' calibration costs
(core.calibration.OnlineCalibration per sample: matching, estimator, the calibrated chain), and
the node pipeline with the model's calibration on against off (``--pipeline``, interleaved runs
in one process).  Machines differ and CI boxes are shared, so each figure is
also given as a ratio to a baseline measured in the same process: StreamingModel.step (the model
the estimator rides on) for the estimator, run_ekf over the same hour for the forecast.
"""

import argparse
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

from bev_energy_model.core import (  # noqa: E402
    StreamingModel,
    load_cycle,
    load_vehicle,
    repeat,
    resample,
    simulate,
)
from bev_energy_model.core.calibration import (  # noqa: E402
    LoadCalibrator,
    OnlineCalibration,
    run_calibration,
)
from bev_energy_model.core.ekf import run_ekf  # noqa: E402
from bev_energy_model.core.forecast import (  # noqa: E402
    TUM_EKF_CONFIG,
    TUM_TEST_MASS_KG,
    TripData,
    forecast_trip,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack  # noqa: E402

TUM = REPO.parent / 'shared' / 'data' / 'tum_i3'


def hour_drive(veh):
    """One hour at 10 Hz: UDDS x2 + HWFET + US06 + UDDS, through the aged truth pack."""
    c = resample(repeat(load_cycle('udds'), 1), 10.0)
    parts = [resample(load_cycle(n), 10.0) for n in ('udds', 'udds', 'hwfet', 'us06', 'udds')]
    ts, vs, t0 = [], [], 0.0
    for c in parts:
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 0.1
    t = np.concatenate(ts)[:36000]
    v = np.concatenate(vs)[:36000]
    r = simulate(veh, t, v, soc0=0.85)
    pk = run_pack(
        veh,
        PackTruthParams(soc0=0.85, voltage_noise_std_v=0.5, current_bias_a=0.5, seed=1),
        t,
        r.battery_power_w,
    )
    n = t.size
    return TripData(
        name='hour',
        time_s=t,
        speed_mps=v,
        grade_rad=np.zeros(n),
        aux_power_w=np.full(n, veh.aux_power_w),
        hvac_power_w=np.zeros(n),
        pack_voltage_v=pk['measured_voltage_v'],
        pack_current_a=pk['measured_current_a'],
        battery_temperature_c=np.full(n, 25.0),
        ambient_temperature_c=np.full(n, 20.0),
        bms_soc=pk['soc'],
    )


def best(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def pipeline(repeat: int) -> None:
    """bev run's chain (player -> model -> pack sim -> EKF) over UDDS x3 at 10 Hz, the model's
    calibration estimate (bev run's default) against off, and a replay of that bag with the
    calibration applied (the outputs + the open loop) against off; interleaved, best of N."""
    import shutil

    import rclpy

    from bev_energy_model.pipeline.builders import build_pipeline, build_replay

    def run(build):
        rclpy.init()
        try:
            pipe = build()
            assert pipe.run_until_done(timeout_s=900)
            s = pipe.summary()
            pipe.shutdown()
        finally:
            rclpy.shutdown()
        return s

    d = Path(tempfile.mkdtemp(prefix='bench_cal_'))
    base = {'cycle_player': {'cycle': 'udds', 'repeat': 3, 'rate_hz': 10.0}}
    res = {}
    try:
        for _ in range(repeat):
            for mode in ('off', 'estimate'):
                over = dict(base, energy_model={'calibration': mode})
                s = run(
                    lambda o=over: build_pipeline(o, record=str(d / 'run'), record_overwrite=True)
                )
                res.setdefault(('run', mode), []).append(s['wall_time_s'])
            for mode in ('off', 'apply'):
                over = {'energy_model': {'calibration': mode, 'measurement_is_step_mean': True}}
                s = run(
                    lambda o=over: build_replay(str(d / 'run'), str(d / 'rep'), o, overwrite=True)
                )
                res.setdefault(('replay', mode), []).append(s['wall_time_s'])
    finally:
        shutil.rmtree(d, ignore_errors=True)
    print('node pipeline, UDDS x3 at 10 Hz (41,000 samples), recorded, best wall time:')
    for kind, a, b in (('bev run', 'off', 'estimate'), ('bev replay', 'off', 'apply')):
        k = 'run' if kind == 'bev run' else 'replay'
        ta, tb = min(res[(k, a)]), min(res[(k, b)])
        print(f'  {kind:<10} calibration {a:<8} {ta:6.2f} s; {b:<8} {tb:6.2f} s: x{tb / ta:.3f}')


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--pipeline', action='store_true', help='also the node pipeline (rclpy)')
    a = ap.parse_args()
    if a.pipeline:
        pipeline(a.repeat)
    veh = load_vehicle('tum_i3_battery_identified')
    tr = hour_drive(veh)
    n = len(tr)
    t, v = tr.time_s.tolist(), tr.speed_mps.tolist()
    p = tr.battery_power_w.tolist()
    # ---- estimator per sample: streaming model rows, then the estimator on them
    rows = []

    def model_only():
        rows.clear()
        m = StreamingModel(veh, soc0=0.85)
        for k in range(n):
            rows.append(m.step(t[k], v[k], 0.0, 430.0))

    def estimator_only():
        c = LoadCalibrator(veh)
        step = c.step
        for k in range(n):
            step(rows[k], p[k])

    def online(apply):
        oc = OnlineCalibration(veh, soc0=0.85)
        add_row, add_meas, cal_step = oc.add_row, oc.add_measurement, oc.calibrated_step
        for k in range(n):
            add_row(t[k], rows[k])
            add_meas(t[k], p[k])
            if apply:
                cal_step(t[k], v[k], 0.0, 430.0, rows[k].distance_m)

    m_min, _ = best(model_only, a.repeat)
    c_min, c_med = best(estimator_only, a.repeat)
    o_min, _ = best(lambda: online(False), a.repeat)
    oa_min, _ = best(lambda: online(True), a.repeat)
    ref = simulate(veh, tr.time_s, tr.speed_mps, aux_power_w=tr.aux_power_w, soc0=0.85)
    v_min, _ = best(lambda: run_calibration(veh, ref, tr.battery_power_w), a.repeat)
    us = 1e6 / n
    print(f'online load calibration, 1 hour at 10 Hz ({n} samples), preset {veh.name}:')
    print(f'  baseline StreamingModel.step        {m_min * us:7.2f} us/sample')
    print(
        f'  LoadCalibrator.step (streaming)     {c_min * us:7.2f} us/sample (median '
        f'{c_med * us:.2f}), {c_min / m_min:.2f} x the model step   target < 20 us: '
        f'{"met" if c_min * us < 20 else "MISSED"}'
    )
    print(
        f'  run_calibration (vectorized)        {v_min * us:7.2f} us/sample, '
        f'{v_min / m_min:.2f} x the model step'
    )
    print(
        f'  OnlineCalibration (the nodes): matching + estimator {o_min * us:7.2f} us/sample '
        f'({o_min / m_min:.2f} x the model step); + the calibrated chain (calibration apply) '
        f'{oa_min * us:7.2f} us/sample ({oa_min / m_min:.2f} x)   target < 20 us: '
        f'{"met" if oa_min * us < 20 else "MISSED"}'
    )
    # ---- the forecast of that hour with three checkpoints (core), and its baseline
    e_min, _ = best(
        lambda: run_ekf(
            veh,
            TUM_EKF_CONFIG,
            tr.time_s,
            tr.pack_current_a,
            tr.pack_voltage_v,
            0.85,
            temperature_c=tr.battery_temperature_c,
        ),
        a.repeat,
    )
    f_min, f_med = best(lambda: forecast_trip(veh, tr, (0.2, 0.4, 0.6)), a.repeat)
    print('forecast of that hour, checkpoints 0.2, 0.4, 0.6 (core.forecast.forecast_trip):')
    print(f'  baseline run_ekf over the hour      {e_min:7.2f} s')
    print(
        f'  forecast_trip                       {f_min:7.2f} s (median {f_med:.2f}), '
        f'{f_min / e_min:.2f} x run_ekf'
    )
    # ---- the command on the longest real trip, CSV and bag, as a user runs it
    csvs = sorted(TUM.glob('Trip*.csv'), key=lambda q: q.read_bytes().count(b'\n'))
    if not csvs:
        print(f'  (no TUM trips at {TUM}: the command timing is skipped)')
        return
    big = csvs[-1]  # the longest drive (10 Hz rows)
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / 'bag'
        subprocess.run(
            ['bev', 'import-tum', str(big), '--out', str(bag)], check=True, capture_output=True
        )
        for label, target in (('CSV', big), ('bag', bag)):
            ts = []
            for _ in range(a.repeat):
                t0 = time.perf_counter()
                subprocess.run(
                    ['bev', 'forecast', str(target), '--at', '0.2,0.4,0.6', '--json'],
                    check=True,
                    capture_output=True,
                )
                ts.append(time.perf_counter() - t0)
            dur = float(
                np.loadtxt(big, delimiter=';', skiprows=1, usecols=0, encoding='latin-1')[-1]
            )
            print(
                f'  bev forecast {big.stem} ({dur / 60:.0f} min) from the {label}: '
                f'{min(ts):5.2f} s (whole process)   target < 5 s for 1 hour: '
                f'{"met" if min(ts) * 3600 / dur < 5 else "MISSED"} '
                f'({min(ts) * 3600 / dur:.2f} s per hour)'
            )
    print(f'  (mass {TUM_TEST_MASS_KG:.0f} kg for the TUM trips)')


if __name__ == '__main__':
    main()
