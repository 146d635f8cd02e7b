#!/usr/bin/env python3
"""Speed of the arrival estimate along a planned route (core/route.py, core/arrival.py).

    PYTHONPATH=bev_energy_model python bench/bench_route.py [--repeat N] [--km KM]

Target (issue 14): an arrival update under 5 ms for a 200 km plan, so it can run at 1 Hz beside
the 10 Hz chain.  Machines differ and CI boxes are shared, so the figure is also given as a
ratio to baselines measured in the same process: StreamingModel.step (one 10 Hz sample of the
chain it runs beside) and ``predict_energy`` over the rest of the same profile (what an update
would cost without the cached per-sample sums).  Also: taking a new plan (profile + one chain
run + the caches) and re-running the chain when the calibration moved beyond the
linearisation limits.
"""

import argparse
from dataclasses import replace
from pathlib import Path
import statistics
import sys
import time

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'bev_energy_model'))

from bev_energy_model.core import StreamingModel, load_vehicle  # noqa: E402
from bev_energy_model.core.arrival import ArrivalEstimator  # noqa: E402
from bev_energy_model.core.calibration import LoadCalibrator  # noqa: E402
from bev_energy_model.core.forecast import ForecastConfig, predict_energy  # noqa: E402
from bev_energy_model.core.route import RoutePlan, RouteSegment  # noqa: E402


def long_plan(km: float) -> RoutePlan:
    """Town (8 m/s, a stop every other segment), country road (22 m/s), motorway (33 m/s) in
    10-km blocks, 500 m segments, +-20 m hills."""
    segs, h = [], 300.0
    for i in range(int(round(km * 2))):
        block = (i // 20) % 3
        v = (8.0, 22.0, 33.0)[block]
        dh = 20.0 * np.sin(2 * np.pi * (i + 1) / 9.0) - 20.0 * np.sin(2 * np.pi * i / 9.0)
        segs.append(RouteSegment(500.0, v, h, h + dh, stops=int(block == 0 and i % 2)))
        h += dh
    return RoutePlan(tuple(segs), plan_id=f'{km:.0f} km')


def calib(veh, rolling, aero, aux, mass):
    c = LoadCalibrator(veh)
    c.x[:4] = [rolling, aero, aux, mass]
    c.dist_total, c.time_total = 20000.0, 1500.0
    return c.calibration()


def timed(fn, n):
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), statistics.median(ts)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--repeat', type=int, default=3)
    ap.add_argument('--km', type=float, default=200.0)
    a = ap.parse_args()
    base = load_vehicle('bmw_i3_2014')
    # the i3's pack does not drive 200 km: the 'arrives' updates run on the same car with a
    # 3x pack (the estimate's usual path), the 'short' ones on the i3 (the margin then walks the
    # plan to where the SOC meets the minimum)
    veh = replace(base, capacity_ah=3.0 * base.capacity_ah)
    plan = long_plan(a.km)
    est = ArrivalEstimator(veh)
    cal0 = calib(veh, 1.0, 1.0, 0.0, 1.0)
    set_min, set_med = timed(lambda: est.set_plan(plan, 0.95, cal0, 0.0, 20.0), a.repeat)
    prof = est.profile
    print(
        f'arrival estimate along a {plan.length_m / 1000:.0f} km plan ({len(plan)} segments, '
        f'{plan.stops} stops, {plan.time_s / 3600:.1f} h): profile {len(prof)} samples'
    )
    print(
        f'  take the plan (profile + chain run + caches)  {1000 * set_min:8.1f} ms (median '
        f'{1000 * set_med:.1f})'
    )
    # ---- the update: progress, SOC and calibration change from call to call
    rng = np.random.default_rng(1)
    n = 2000
    prog = np.sort(rng.uniform(0.0, plan.length_m, n))
    cals = [
        calib(veh, 1.0 + 0.1 * x, 1.0 - 0.1 * x, 300.0 * x, 1.0 + 0.05 * x)
        for x in rng.uniform(-1.0, 1.0, 16)
    ]
    socs = np.linspace(0.95, 0.5, n)

    def updates(e):
        def run():
            for i in range(n):
                e.estimate(prog[i], socs[i], 1e-4, cals[i % 16], 800.0, 5.0)

        return run

    u_min, u_med = timed(updates(est), a.repeat)
    runs = est.chain_runs - a.repeat
    arrives = est.estimate(0.0, 0.95, 1e-4, cals[0]).margin_m > 0
    short_est = ArrivalEstimator(base)
    short_est.set_plan(plan, 0.95, cal0, 0.0, 20.0)
    s_min, s_med = timed(updates(short_est), a.repeat)
    margin = short_est.estimate(0.0, 0.95, 1e-4, cals[0]).margin_m
    # ---- baselines
    m = StreamingModel(veh, soc0=0.8)
    k = [0]

    def model_steps():
        for _ in range(n):
            k[0] += 1
            m.step(k[0] * 0.1, 15.0, 0.0, 430.0)

    b_min, _ = timed(model_steps, a.repeat)
    half = len(prof) // 2
    hv = ForecastConfig().hvac
    sl = slice(half, None)
    ahead = hv.ahead_w(800.0, 5.0, prof.time_s[sl] - prof.time_s[half])

    def uncached():
        predict_energy(
            veh, cals[0], prof.time_s[sl], prof.speed_mps[sl], prof.grade_rad[sl], ahead, 0.6
        )

    p_min, _ = timed(uncached, a.repeat)
    # ---- a calibration far from the linearisation point: the chain runs again
    far = calib(veh, 1.5, 1.0, 0.0, 1.0)

    def relin():
        est.set_plan(plan, 0.95, cal0, 0.0, 20.0)
        est.estimate(1000.0, 0.9, 1e-4, far)

    r_min, _ = timed(relin, a.repeat)
    one, short = u_min / n, s_min / n
    step = b_min / n
    print(
        f'  one update, arriving ({"yes" if arrives else "NO"})              {1e3 * one:8.3f} ms '
        f'(median {1e3 * u_med / n:.3f}; {n} updates along the plan, the calibration moving '
        f'inside the linearisation limits: {runs} extra chain runs)   target < 5 ms: '
        f'{"met" if one < 5e-3 else "MISSED"}'
    )
    print(
        f'  one update, arriving short (margin {margin / 1000:+.0f} km)   {1e3 * short:8.3f} ms '
        f'(median {1e3 * s_med / n:.3f})   target < 5 ms: {"met" if short < 5e-3 else "MISSED"}'
    )
    print(
        f'  baseline StreamingModel.step                  {1e3 * step:8.4f} ms: an update = '
        f'{one / step:.0f} (arriving) / {short / step:.0f} (short) model steps; at 1 Hz '
        f'{100 * max(one, short):.2f} % of one core'
    )
    print(
        f'  baseline predict_energy over the rest (no cache) {1e3 * p_min:6.1f} ms: the cached '
        f'update is {p_min / one:.0f} x faster'
    )
    print(f'  calibration beyond the limits: chain re-run   {1e3 * (r_min - set_min):8.1f} ms')


if __name__ == '__main__':
    main()
