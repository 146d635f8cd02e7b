#!/usr/bin/env python3
"""Speed of the SOC EKF (prints; no asserts).

    PYTHONPATH=bev_energy_model python bench/bench_ekf.py [--repeat N]

Targets: one predict+update (SocEkf.step, default config: state [soc, vrc, R0 scale]) < 100 us;
a 1-hour 10 Hz log (36,000 steps) re-estimated offline with run_ekf < 4 s.  Also printed as a
ratio against a baseline in the same process: the same filter on filterpy's generic numpy
predict/update (EkfConfig(backend='filterpy')); 'fast' is the compiled step where numba is there
('in Python': the same arithmetic uncompiled, backend='lists').  The real pack's calibration
(config_for_vehicle('tum_i3_battery_identified'): [soc, v1, R0, v2, b] with the Schmidt update,
correlated noise and the temperature terms, a battery temperature given every step) is timed
the same way.
"""

import argparse
from dataclasses import replace
from pathlib import Path
import statistics
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bev_energy_model'))

from bev_energy_model.core import load_cycle, load_vehicle, repeat, resample, simulate  # noqa: E402
from bev_energy_model.core.ekf import EkfConfig, SocEkf, config_for_vehicle, run_ekf  # noqa: E402
from bev_energy_model.core.pack import PackTruthParams, run_pack  # noqa: E402


def per_step_us(veh, cfg, I, V, n=20000, blocks=20, temperature_c=None):
    ekf = SocEkf(veh, cfg, soc0=0.8)
    step = ekf.step
    times = []
    k = 0
    per = n // blocks
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(per):
            step(0.1, I[k], V[k], True, temperature_c)
            k = (k + 1) % len(I)
        times.append((time.perf_counter() - t0) / per * 1e6)
    return statistics.median(times)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeat', type=int, default=3)
    a = ap.parse_args()
    veh = load_vehicle('bmw_i3_2014')
    c = resample(repeat(load_cycle('udds'), 3), 10.0)
    sim = simulate(veh, c.time_s, c.speed_mps, soc0=0.85)
    pk = run_pack(
        veh, PackTruthParams(voltage_noise_std_v=0.5, soc0=0.85), sim.time_s, sim.battery_power_w
    )
    n = 36000
    t = np.arange(n) * 0.1
    I = pk['measured_current_a'][:n]
    V = pk['measured_voltage_v'][:n]
    print('one predict+update (SocEkf.step), median over blocks of 1000 steps:')
    for label, kw in (
        ('[soc, vrc]', dict(estimate_r0=False)),
        ('[soc, vrc, R0] (default)', {}),
        ('[soc, vrc, R0, 1/Q]', dict(estimate_capacity=True)),
    ):
        fast = per_step_us(veh, EkfConfig(**kw), I, V)
        lists = per_step_us(veh, EkfConfig(backend='lists', **kw), I, V, n=5000, blocks=5)
        base = per_step_us(veh, EkfConfig(backend='filterpy', **kw), I, V, n=5000, blocks=5)
        print(
            f'  {label:26s} fast {fast:6.1f} us   (in Python {lists:5.1f} us)   filterpy '
            f'back-end {base:6.1f} us   ratio {fast / base:.2f}'
            f'   (target < 100 us: {"met" if fast < 100 else "MISSED"})'
        )
    real = load_vehicle('tum_i3_battery_identified')
    rcfg = config_for_vehicle(real)
    fast = per_step_us(real, rcfg, I, V, temperature_c=8.0)
    lists = per_step_us(
        real, replace(rcfg, backend='lists'), I, V, n=5000, blocks=5, temperature_c=8.0
    )
    base = per_step_us(
        real, replace(rcfg, backend='filterpy'), I, V, n=5000, blocks=5, temperature_c=8.0
    )
    print(
        f'  {"real-pack calibration":26s} fast {fast:6.1f} us   (in Python {lists:5.1f} us)   '
        f'filterpy back-end {base:6.1f} us '
        f'ratio {fast / base:.2f}   (state {list(SocEkf(real, rcfg).state_names)}; target '
        f'< 100 us: {"met" if fast < 100 else "MISSED"})'
    )
    ts_fast, ts_base = [], []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        run_ekf(veh, EkfConfig(), t, I, V, 0.65)
        ts_fast.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    run_ekf(veh, EkfConfig(backend='filterpy'), t, I, V, 0.65)
    ts_base.append(time.perf_counter() - t0)
    f, b = min(ts_fast), min(ts_base)
    print(
        f'1-hour 10 Hz log (36,000 steps) with run_ekf, default config: {f:.2f} s '
        f'(best of {a.repeat}); filterpy back-end {b:.2f} s; ratio {f / b:.2f}   '
        f'(target < 4 s: {"met" if f < 4 else "MISSED"})'
    )
    tr = []
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        run_ekf(real, rcfg, t, I, V, None, temperature_c=8.0)
        tr.append(time.perf_counter() - t0)
    print(
        f'1-hour 10 Hz log with run_ekf, real-pack calibration (cold start, temperature): '
        f'{min(tr):.2f} s (best of {a.repeat}; target < 4 s: {"met" if min(tr) < 4 else "MISSED"})'
    )


if __name__ == '__main__':
    main()
