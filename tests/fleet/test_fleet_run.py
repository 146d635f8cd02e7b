"""``bev fleet run`` / ``sweep`` as a user runs them: the table, error rows, resume and --force,
a sweep's columns, bad inputs and outputs, an unreachable scheduler, Ctrl-C; and a worker killed
mid-run (a local cluster of 2 workers, one SIGKILLed while it runs a drive): its drive is retried
and every row is there."""

import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import time

import pytest

N_ROWS = 1200  # 2 min of each trip at 10 Hz
N_CTRL_C = 24  # drives of the Ctrl-C test


def _bev(*args, code=0, timeout=300):
    proc = subprocess.run(['bev', *map(str, args)], capture_output=True, text=True,
                          timeout=timeout)  # fmt: skip
    assert proc.returncode == code, (proc.stdout[-1500:], proc.stderr[-1500:])
    return proc


@pytest.fixture(scope='module')
def trips(shared_data, tmp_path_factory):
    d = tmp_path_factory.mktemp('trips')
    src = shared_data / 'tum_i3'
    shutil.copy(src / 'Overview.csv', d / 'Overview.csv')
    for name in ('TripA05', 'TripA07', 'TripB30'):
        lines = (src / f'{name}.csv').read_bytes().split(b'\n')
        (d / f'{name}.csv').write_bytes(b'\n'.join(lines[: N_ROWS + 1]) + b'\n')
    return d


def _rows(out):
    import pyarrow.parquet as pq

    t = pq.read_table(Path(out) / 'results.parquet').to_pylist()
    return {(r['name'], r['setting']): r for r in t}


def test_run_table_errors_resume_force(trips, tmp_path):
    bad = tmp_path / 'bad'
    bad.mkdir()
    (bad / 'garbage.mcap').write_bytes(os.urandom(3000))
    (bad / 'wrong.csv').write_text('Time [s];Speed [km/h];Foo\n0;1;2\n')
    out = tmp_path / 'out'
    p = _bev('fleet', 'run', trips, bad, tmp_path / 'missing.csv', '--out', out,
             '--workers', '2', code=1)  # fmt: skip
    rows = _rows(out)
    assert {n for n, _ in rows} == {'TripA05', 'TripA07', 'TripB30', 'garbage', 'wrong', 'missing'}
    for n in ('TripA05', 'TripA07', 'TripB30'):
        r = rows[(n, 'default')]
        assert r['status'] == 'ok'
        assert 0.3 < r['distance_km'] < 5 and r['duration_s'] == pytest.approx(119.9, abs=0.2)
        assert abs(r['energy_error_pct']) < 30 and r['soc_rmse_pt'] < 5
        assert r['calibration_windows'] > 3 and r['range_km'] > 0 and r['wall_s'] > 0
    assert 'bev bag repair' in rows[('garbage', 'default')]['status']
    assert 'no such file' in rows[('missing', 'default')]['status']
    assert 'not a TUM i3 trip file' in rows[('wrong', 'default')]['status']
    for f in ('results.csv', 'summary.md', 'energy_error.png', 'consumption_vs_speed.png'):
        assert (out / f).stat().st_size > 0
    assert (out / 'results.csv').read_text().count('\n') == 7
    # resume: the drives done are skipped, the errors are tried again
    p = _bev('fleet', 'run', trips, bad, '--out', out, '--workers', '1', code=1)
    assert '3 drive(s) already done' in p.stdout and '2 drive(s) run' in p.stdout
    assert len(_rows(out)) == 6
    p = _bev('fleet', 'run', trips, '--out', out, '--workers', '1', '--force')
    assert '3 drive(s) run' in p.stdout and (out / 'results.jsonl.1').exists()
    assert len(_rows(out)) == 3  # a new journal: the old one kept beside it


def test_sweep_column_per_parameter(trips, tmp_path):
    """The issue's own example: the rolling resistance swept over three values."""
    out = tmp_path / 'sweep'
    _bev('fleet', 'sweep', trips / 'TripA05.csv', '--param',
         'energy_model:c_rr:=0.008,0.010,0.012', '--out', out, '--workers', '1')  # fmt: skip
    rows = _rows(out)
    assert len(rows) == 3
    by_c = {float(r['energy_model:c_rr']): r for r in rows.values()}
    assert sorted(by_c) == [0.008, 0.010, 0.012]
    e = []
    for c in sorted(by_c):
        assert by_c[c]['status'] == 'ok', by_c[c]['status']
        e.append(by_c[c]['open_loop_energy_wh'])
    assert e[0] < e[1] < e[2]  # more rolling resistance: more energy, open loop


def test_bad_outputs_and_arguments(trips, tmp_path):
    f = tmp_path / 'afile'
    f.write_text('x')
    p = _bev('fleet', 'run', trips, '--out', f, code=2)
    assert 'is an existing file' in p.stderr and f.read_text() == 'x'
    other = tmp_path / 'other'
    other.mkdir()
    (other / 'keep.txt').write_text('mine')
    p = _bev('fleet', 'run', trips, '--out', other, code=2)
    assert 'holds something else' in p.stderr
    p = _bev('fleet', 'run', trips, '--out', tmp_path / 'o', '-p', 'soc_ekf:nope:=1', code=2)
    assert 'nope' in p.stderr
    p = _bev('fleet', 'run', trips, '--out', trips, code=2)
    assert p.stderr.strip()


def test_unreachable_scheduler_one_clear_error(trips, tmp_path):
    t0 = time.monotonic()
    p = _bev('fleet', 'run', trips / 'TripA05.csv', '--out', tmp_path / 'o',
             '--scheduler', 'tcp://127.0.0.1:9', '--scheduler-timeout-s', '2', code=2)  # fmt: skip
    assert time.monotonic() - t0 < 30
    err = p.stderr.strip().splitlines()
    assert len(err) == 1 and 'cannot reach the Dask scheduler tcp://127.0.0.1:9' in err[0]


@pytest.mark.parametrize(
    'signals,code',
    [((signal.SIGINT,), 130), ((signal.SIGTERM,), 143), ((signal.SIGINT, signal.SIGTERM), 130)],
    ids=['ctrl-c', 'sigterm', 'ctrl-c-then-term'],
)
def test_ctrl_c_keeps_what_is_done(trips, tmp_path, signals, code):
    """Ctrl-C, a SIGTERM (a job scheduler's stop), or a signal and then another one while it
    stops: the drives done are kept, the tables are written, a re-run resumes."""
    ins = [trips / 'TripA05.csv'] * 1 + [trips / 'TripA07.csv', trips / 'TripB30.csv']
    many = tmp_path / 'many'
    many.mkdir()
    # 24 drives, one worker: Ctrl-C after the first row (each takes ~0.25 s on a quiet machine,
    # 4 are in flight: with 8 the run was over before the signal landed, on a clean CI clone)
    for k in range(N_CTRL_C):
        shutil.copy(ins[k % 3], many / f'T{k}.csv')
    shutil.copy(trips / 'Overview.csv', many / 'Overview.csv')
    out = tmp_path / 'out'
    proc = subprocess.Popen(['bev', 'fleet', 'run', many, '--out', out, '--workers', '1'],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
    journal = out / 'results.jsonl'
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if journal.exists() and journal.read_text().count('\n') >= 1:
            break
        time.sleep(0.05)
    for sig in signals:
        proc.send_signal(sig)
    so, se = proc.communicate(timeout=120)
    assert proc.returncode == code, (so, se)
    n = len(_rows(out))
    assert 1 <= n < N_CTRL_C and 'interrupted' in se
    assert signal.Signals(signals[0]).name in se
    if len(signals) > 1:
        assert 'again: already stopping' in se
    lines = [json.loads(x) for x in journal.read_text().splitlines()]
    assert all(r['status'] == 'ok' for r in lines)
    p = _bev('fleet', 'run', many, '--out', out, '--workers', '1')  # resume
    assert f'{n} drive(s) already done' in p.stdout and len(_rows(out)) == N_CTRL_C


def test_killed_worker_drive_is_retried(trips, tmp_path):
    """2 workers; one is SIGKILLed while it runs a drive: the scheduler gives that drive to the
    other worker (Dask's allowed-failures), every drive ends with a row, all ok."""
    from distributed import Client, LocalCluster

    from bev_energy_model.bag.tum_import import replay_parameters
    from bev_energy_model.commands.fleet import Resolver
    from bev_energy_model.fleet.drive import Task
    from bev_energy_model.fleet.runner import run_tasks

    settings, given = Resolver().settings(replay_parameters())
    paths = [trips / f'{n}.csv' for n in ('TripA05', 'TripA07', 'TripB30')] * 2
    tasks = [Task(f'd{k}', str(p), 'default', settings, given) for k, p in enumerate(paths)]
    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=None, memory_limit=0)  # fmt: skip
    client = Client(cluster, set_as_default=False)
    killed = []
    try:
        pids = client.run(os.getpid)

        def on_row(row):
            rows.append(row)
            if not killed:
                busy = [w for w, ks in client.processing().items() if ks]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(busy[0])

        rows = []
        stats = run_tasks(client, tasks, len(tasks), on_row)
    finally:
        client.close()
        cluster.close()
    assert killed
    assert stats['done'] == len(tasks) and not stats['interrupted']
    assert sorted(r['name'] for r in rows) == sorted(t.name for t in tasks)
    assert all(r['status'] == 'ok' for r in rows), [r['status'] for r in rows]


def test_the_driver_keeps_no_message_log_that_grows_with_the_fleet():
    """Dask keeps each connection's last distributed.admin.low-level-log-length messages
    (default 1000) and a submitted drive's message holds its pickled settings: the driver grew
    by ~10 kB a drive up to 1,000 drives (bench/bench_fleet.py part 4: 1.3 -> 4.6 MB from 50 to
    300 drives, the scheduler in its own process; 0.9 -> 1.0 MB with the limit).  connect()
    limits it for the client's and the embedded scheduler's connections."""
    from bev_energy_model.fleet.runner import DEBUG_LOG_LENGTH, connect

    client, cluster = connect(workers=1)
    try:
        assert client.scheduler_comm.recent_message_log.maxlen == DEBUG_LOG_LENGTH
        sched = cluster.scheduler
        assert sched.stream_comms  # the worker's and the client's
        assert all(
            ws_comm.recent_message_log.maxlen == DEBUG_LOG_LENGTH
            for ws_comm in sched.stream_comms.values()
        )
    finally:
        client.close()
        cluster.close()
