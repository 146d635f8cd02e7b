"""bev fleet: the offline chain per core, 1 -> 2 Dask workers, overhead per task, the driver's
memory against the fleet size, and the same drives through bev replay (rclpy) for comparison.

    python bench/bench_fleet.py [--synthetic 300] [--replay 3] [--skip-scaling]

1. per core: the longest shared trips concatenated into a 1-hour 10 Hz drive (a trip file as
   ``bev import-tum`` would read it: the stamps continued), decoded and run through core.chain
   in this process (best of 3 runs); real-time factor and cProfile's split of the time (model step,
   online calibration, calibrated chain, EKF, range, the rest).
2. scaling: the 26 shared trips (../shared/data/tum_i3) plus a synthetic fleet (bags built from
   the shipped cycles, 1 Hz, vehicles varied: the three presets at masses 1100..1800 kg, a
   simulated pack with sensor noise - core.pack) on a LocalCluster of 1 and of 2 workers; the
   same tasks in both; and the same tasks on a plain process pool of 1 and 2 (no Dask): the
   machine's own ceiling for two busy processes.
3. overhead per task: 200 drives of 10 samples on 2 workers (wall / n minus the task's own time).
4. driver memory: tracemalloc peak of the driver while it runs 50 and all synthetic drives, with
   the embedded LocalCluster (its scheduler inside the driver) and with ``dask scheduler`` /
   ``dask worker`` processes (the cluster case: the driver alone).
5. bev replay (rclpy, one process per drive) of ``--replay`` shared trips vs the same trips
   through the offline chain.
Real-data numbers only on the shared trips (the held-out trips are never read).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
from pathlib import Path
import pstats
import shutil
import subprocess
import tempfile
import time
import tracemalloc

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TUM = ROOT.parent / 'shared' / 'data' / 'tum_i3'


def _settings(params):
    from bev_energy_model.commands.fleet import Resolver

    return Resolver().settings(params)


def one_hour_drive():
    """A 1-hour 10 Hz drive: shared trips back to back (stamps continued), as DriveInput."""
    from bev_energy_model.core.chain.offline import DriveInput
    from bev_energy_model.fleet.inputs import load_drive

    trips = sorted(TUM.glob('Trip*.csv'), key=lambda p: -p.stat().st_size)
    parts, t_end, got = [], 0.0, 0.0
    for p in trips:
        d, _ = load_drive(str(p))
        parts.append((d, t_end - d.drive_t[0]))
        dur = d.drive_t[-1] - d.drive_t[0]
        t_end += dur + 0.1
        got += dur
        if got >= 3600.0:
            break
    cat = {}
    for f in ('drive_t', 'meas_t', 'ref_t'):
        cat[f] = np.concatenate([getattr(d, f) + off for d, off in parts])
    for f in ('speed_mps', 'grade_rad', 'aux_w', 'voltage_v', 'current_a', 'temperature_c',
              'ref_soc', 'ambient_c'):  # fmt: skip
        cat[f] = np.concatenate([getattr(d, f) for d, _ in parts])
    d = DriveInput(**cat)
    keep = d.drive_t <= d.drive_t[0] + 3600.0
    km = d.meas_t <= d.drive_t[0] + 3600.0
    kr = d.ref_t <= d.drive_t[0] + 3600.0
    return DriveInput(
        d.drive_t[keep], d.speed_mps[keep], d.grade_rad[keep], d.aux_w[keep], d.meas_t[km],
        d.voltage_v[km], d.current_a[km], d.temperature_c[km], d.ref_t[kr], d.ref_soc[kr],
        ambient_c=d.ambient_c[keep],
    )  # fmt: skip


def _jit_status() -> str:
    from bev_energy_model.core.jit import status

    return ', '.join(f'{k} {v}' for k, v in status().items())


def per_core():
    from bev_energy_model.bag.tum_import import replay_parameters
    from bev_energy_model.core.chain import run_chain
    from bev_energy_model.fleet.inputs import load_drive

    settings, _ = _settings(replay_parameters())
    drive = one_hour_drive()
    dur = drive.drive_t[-1] - drive.drive_t[0]
    # decoding: the per-trip cost measured on the longest trip, scaled to one hour
    # (each the best of 3 runs, as timeit reports: the machine's own noise - another VM on the
    # host - only ever adds time; the three runs are printed)
    big = max(TUM.glob('Trip*.csv'), key=lambda p: p.stat().st_size)
    decs = []
    for _ in range(3):
        t0 = time.perf_counter()
        d_big, _ = load_drive(str(big))
        decs.append((time.perf_counter() - t0) * 3600.0 / (d_big.drive_t[-1] - d_big.drive_t[0]))
    dec = min(decs)
    run_chain(drive, settings)  # warm (reference-cycle caches, the compiled steps loaded)
    chains = []
    for _ in range(3):
        t0 = time.perf_counter()
        run_chain(drive, settings)
        chains.append(time.perf_counter() - t0)
    chain = min(chains)
    print(f'1. per core: a {dur / 3600:.2f} h 10 Hz drive ({len(drive.drive_t)} samples, '
          f'{len(drive.meas_t)} measurements)')  # fmt: skip
    print(
        f'   decode (trip file, per hour) {dec:.3f} s, chain {chain:.3f} s, total '
        f'{dec + chain:.3f} s -> {dur / (dec + chain):.0f}x real time (target 2000x: < 1.8 s)'
    )
    runs = ', '.join(f'{x:.3f}' for x in decs), ', '.join(f'{x:.3f}' for x in chains)
    print(f'   (best of 3; decode runs {runs[0]} s, chain runs {runs[1]} s; compiled steps: '
          f'{_jit_status()})')  # fmt: skip
    prof = cProfile.Profile()
    prof.enable()
    run_chain(drive, settings)
    prof.disable()
    st = pstats.Stats(prof)
    groups = {
        'model step (core/model)': ('core/model/',),
        'online calibration (core/calibration)': ('core/calibration/',),
        'EKF (core/ekf, filterpy, numpy)': ('core/ekf/', 'filterpy', 'numpy'),
        'range (core/range_*)': ('core/range_',),
        'stages + feed (core/chain, input_order)': ('core/chain/', 'input_order'),
    }
    tot = {k: 0.0 for k in groups}
    other = 0.0
    for (fn, _line, _name), (_cc, _nc, tt, _ct, _callers) in st.stats.items():
        for k, pats in groups.items():
            if any(p in fn for p in pats):
                tot[k] += tt
                break
        else:
            other += tt
    all_t = sum(tot.values()) + other
    print(f'   where the chain time goes (cProfile self time, profiled run {all_t:.2f} s):')
    for k, v in sorted(tot.items(), key=lambda kv: -kv[1]):
        print(f'     {k:<42} {100 * v / all_t:5.1f} %')
    print(f'     {"other (builtins, math, bisect, ...)":<42} {100 * other / all_t:5.1f} %')
    return dec + chain, dur


def synthetic_fleet(folder: Path, n: int, seed: int = 7):
    """n bags from the shipped cycles (1 Hz), vehicles and masses varied, a simulated pack."""
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.bag.writer import BagWriter
    from bev_energy_model.core.cycles import load_cycle, resample
    from bev_energy_model.core.model import StreamingModel
    from bev_energy_model.core.pack import PackTruthParams, TruthPack
    from bev_energy_model.core.vehicle import load_vehicle
    from bev_msgs.msg import DriveSample, PackTruth

    rng = np.random.default_rng(seed)
    presets = ('bmw_i3_2014', 'bmw_i3_2014_epa', 'tum_i3_battery_identified')
    cycles = {c: resample(load_cycle(c), 1.0) for c in ('udds', 'hwfet', 'us06')}
    paths = []
    for k in range(n):
        veh_name = presets[k % 3]
        mass = float(rng.uniform(1100, 1800))
        cyc = cycles[('udds', 'hwfet', 'us06')[(k // 3) % 3]]
        from dataclasses import replace

        veh = replace(load_vehicle(veh_name), mass_kg=mass)
        model = StreamingModel(veh, soc0=float(rng.uniform(0.5, 0.95)))
        pack = TruthPack(veh, PackTruthParams(seed=k, r0_scale=float(rng.uniform(0.9, 1.3))))
        pack.reset(model.soc)
        out = folder / f'syn{k:04d}'
        w = BagWriter(out)
        for t, typ in (('/drive_sample', 'bev_msgs/msg/DriveSample'),
                       ('/pack/battery_state', 'sensor_msgs/msg/BatteryState'),
                       ('/pack/truth', 'bev_msgs/msg/PackTruth')):  # fmt: skip
            w.add_topic(t, typ)
        ds, bs, tr = DriveSample(), BatteryState(), PackTruth()
        t0 = 1.7e9 + k * 7200.0
        for i, (ts, v) in enumerate(zip(cyc.time_s.tolist(), cyc.speed_mps.tolist())):
            ns = int(round((t0 + ts) * 1e9))
            stamp = ds.header.stamp.__class__(sec=ns // 10**9, nanosec=ns % 10**9)
            ds.header.stamp = bs.header.stamp = tr.header.stamp = stamp
            ds.sequence = tr.sequence = i
            ds.speed_mps = v
            r = model.step(t0 + ts, v, 0.0, None)
            s = pack.step(t0 + ts, r.battery_power_w)
            bs.voltage, bs.current = s.measured_voltage_v, -s.measured_current_a
            bs.temperature = math.nan
            tr.soc = s.soc
            w.write('/drive_sample', serialize_message(ds), ns)
            w.write('/pack/battery_state', serialize_message(bs), ns)
            w.write('/pack/truth', serialize_message(tr), ns)
        w.close()
        (out / 'summary.json').write_text(json.dumps({'parameters': {
            'energy_model': {'vehicle': veh_name, 'mass_kg': mass,
                             'measurement_is_step_mean': True},
            'soc_ekf': {'vehicle': veh_name}}}))  # fmt: skip
        paths.append(out)
    return paths


def _tasks(paths):
    from bev_energy_model.bag.tum_import import replay_parameters
    from bev_energy_model.commands.fleet import STAGES
    from bev_energy_model.commands.replay import recorded_parameters
    from bev_energy_model.fleet.drive import Task
    from bev_energy_model.pipeline.overrides import recorded_defaults

    out = []
    for p in paths:
        rec = replay_parameters() if str(p).endswith('.csv') else recorded_parameters(str(p))
        merged, _ = recorded_defaults(rec, STAGES, {})
        s, given = _settings(merged)
        out.append(Task(Path(p).stem, str(p), 'default', s, given))
    return out


def run_on(workers: int, tasks, trace=False):
    from distributed import Client, LocalCluster

    from bev_energy_model.fleet.runner import limit_debug_logs, run_tasks

    limit_debug_logs()  # as bev fleet's connect()

    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, memory_limit=0)  # fmt: skip
    client = Client(cluster, set_as_default=False)
    rows = []
    try:
        client.submit(sum, [1]).result()  # the workers are up
        if trace:
            tracemalloc.start()
        t0 = time.perf_counter()
        run_tasks(
            client,
            tasks,
            len(tasks),
            lambda r: rows.append({'wall_s': r['wall_s'], 'status': r['status']}),
        )
        wall = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1] if trace else 0
        if trace:
            tracemalloc.stop()
    finally:
        client.close()
        cluster.close()
    bad = [r for r in rows if r['status'] != 'ok']
    assert not bad, bad[:3]
    return wall, sum(r['wall_s'] for r in rows), peak


def pool_on(workers: int, tasks):
    """The same tasks on a plain process pool (no Dask): what this machine gives two busy
    processes at best, the ceiling of the Dask figure (a reference only; bev fleet is Dask)."""
    from concurrent.futures import ProcessPoolExecutor
    import multiprocessing as mp

    from bev_energy_model.fleet.drive import run_task

    with ProcessPoolExecutor(workers, mp_context=mp.get_context('spawn')) as ex:
        list(ex.map(run_task, tasks[:workers]))  # the processes are up and warm
        t0 = time.perf_counter()
        rows = list(ex.map(run_task, tasks, chunksize=1))
        wall = time.perf_counter() - t0
    assert all(r['status'] == 'ok' for r in rows)
    return wall


def run_on_scheduler(tasks, workers: int = 2):
    """The tasks through a scheduler and workers in their own processes (``dask scheduler``,
    ``dask worker``: the cluster case, bev fleet --scheduler): the driver's tracemalloc peak
    is then the driver's alone (the embedded LocalCluster's scheduler lives in the driver)."""
    from distributed import Client

    from bev_energy_model.fleet.runner import limit_debug_logs, run_tasks

    limit_debug_logs()  # as bev fleet's connect()
    port = 8786 + (os.getpid() % 500)
    addr = f'tcp://127.0.0.1:{port}'
    procs = [subprocess.Popen(['dask', 'scheduler', '--port', str(port), '--no-dashboard'],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]  # fmt: skip
    try:
        client = Client(addr, timeout='60s', set_as_default=False)
        for _ in range(workers):
            cmd = ['dask', 'worker', addr, '--nthreads', '1', '--memory-limit', '0',
                   '--no-dashboard']  # fmt: skip
            procs.append(
                subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            )
        client.wait_for_workers(workers, timeout=120)
        tracemalloc.start()
        run_tasks(client, tasks, len(tasks), lambda r: None)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        client.close()
        return peak
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            p.wait(timeout=60)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--synthetic', type=int, default=300)
    ap.add_argument('--replay', type=int, default=3)
    ap.add_argument('--skip-scaling', action='store_true')
    a = ap.parse_args()
    print(f'bench_fleet: {os.cpu_count()} cores')
    per_core()
    tmp = Path(tempfile.mkdtemp(prefix='bench_fleet_'))
    try:
        trips = sorted(TUM.glob('Trip*.csv'))
        if not a.skip_scaling:
            t0 = time.perf_counter()
            syn = synthetic_fleet(tmp / 'syn', a.synthetic)
            print(f'2. scaling: {len(trips)} shared trips + {len(syn)} synthetic drives '
                  f'(built in {time.perf_counter() - t0:.0f} s)')  # fmt: skip
            tasks = _tasks(trips + syn)
            w1, own1, _ = run_on(1, tasks)
            w2, own2, _ = run_on(2, tasks)
            print(
                f'   1 worker {w1:.1f} s, 2 workers {w2:.1f} s: {w1 / w2:.2f}x (target 1.7x); '
                f'task time {own1:.1f} s / {own2:.1f} s (2 workers share 2 cores with the '
                'driver and the scheduler)'
            )
            c1 = pool_on(1, tasks)
            c2 = pool_on(2, tasks)
            print(
                f'   the ceiling: the same tasks on a plain process pool (no Dask) 1 process '
                f'{c1:.1f} s, 2 processes {c2:.1f} s: {c1 / c2:.2f}x - what two busy processes '
                'get on this machine'
            )
            tiny = []
            for k in range(200):  # 10-sample drives: the cost of a task itself
                (tmp / 'tiny').mkdir(exist_ok=True)
                src = trips[0].read_bytes().split(b'\n')
                p = tmp / 'tiny' / f'T{k}.csv'
                p.write_bytes(b'\n'.join(src[:11]) + b'\n')
                tiny.append(p)
            shutil.copy(TUM / 'Overview.csv', tmp / 'tiny' / 'Overview.csv')
            tt = _tasks(tiny)
            wt, ownt, _ = run_on(2, tt)
            print(
                f'3. overhead per task: {1e3 * (wt * 2 - ownt) / len(tt):.1f} ms '
                f'(2 workers, {len(tt)} tasks of 10 samples: wall {wt:.2f} s, own {ownt:.2f} s)'
            )
            for n in sorted({min(50, len(syn)), len(syn)}):
                _, _, peak = run_on(2, _tasks(syn[:n]), trace=True)
                print(f'4. driver memory, {n:4d} drives: tracemalloc peak {peak / 1e6:.2f} MB')
            for n in sorted({min(50, len(syn)), len(syn)}):
                peak = run_on_scheduler(_tasks(syn[:n]))
                print(f'   with the scheduler in its own process (the cluster case), {n:4d} '
                      f'drives: driver peak {peak / 1e6:.2f} MB')  # fmt: skip
        if a.replay:
            from bev_energy_model.core.chain import run_chain  # noqa: F401
            from bev_energy_model.fleet.drive import run_task

            pick = sorted(trips, key=lambda p: p.stat().st_size)[: a.replay]
            t_rep = t_off = 0.0
            for p in pick:
                bag = tmp / 'rep' / p.stem
                subprocess.run(['bev', 'import-tum', str(p), '--out', str(bag)], check=True,
                               capture_output=True)  # fmt: skip
                t0 = time.perf_counter()
                rep_out = str(tmp / 'rep' / f'{p.stem}_out')
                subprocess.run(['bev', 'replay', str(bag), '--out', rep_out], check=True,
                               capture_output=True)  # fmt: skip
                t_rep += time.perf_counter() - t0
                t0 = time.perf_counter()
                run_task(_tasks([bag])[0])
                t_off += time.perf_counter() - t0
            print(
                f'5. {len(pick)} shared trips: bev replay (rclpy, incl. start-up and the output '
                f'bag) {t_rep:.1f} s, offline chain {t_off:.1f} s: {t_rep / t_off:.1f}x'
            )
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == '__main__':
    main()
