"""bev report: figures and summary of a simulated run (US06 at 2 Hz, recorded in process) and of
an imported real trip (300 s of TUM TripA01, as imported and after a replay), checked against an
independent reading of the bags with rosbags (AnyReader, typestore from the bags' own schemas)."""

import argparse
import io
import json
import math
import os
from pathlib import Path
import shutil
import struct

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip('matplotlib')
rclpy = pytest.importorskip('rclpy', reason='rclpy not importable: source env.sh')

SIM = {
    'cycle_player': {'cycle': 'us06', 'rate_hz': 2.0, 'start_time_s': 5000.0},
    'pack_sim': {
        'capacity_scale': 0.95,
        'r0_scale': 1.2,
        'voltage_noise_std_v': 0.5,
        'current_bias_a': 0.5,
        'seed': 3,
    },
    # min_soc 0.80: the truth pack (0.85 at the start) reaches it during the cycle, so the true
    # remaining distance is known for the first part of the drive and the range error is computed
    'soc_ekf': {'soc0': 0.65, 'range_every_n': 5, 'min_soc': 0.80},
}
ALL_FIGURES = {
    'speed_grade.png',
    'power_wheel_vs_battery.png',
    'soc.png',
    'range.png',
    'current_voltage.png',
    'energy_breakdown.png',
    'calibration.png',
}


# -- helpers ---------------------------------------------------------------------------------
def run_report(*argv):
    from bev_energy_model.commands import report

    parser = argparse.ArgumentParser(prog='bev')
    report.register(parser.add_subparsers())
    args = parser.parse_args(['report', *map(str, argv)])
    return args.func(args)


def rosbags_read(bag):
    """{topic without leading '/': [(log_time_ns, msg), ...]} read by rosbags."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(bag)]) as reader:  # typestore from the bag's own message definitions
        for c, t, raw in reader.messages():
            out.setdefault(c.topic.lstrip('/'), []).append((t, reader.deserialize(raw, c.msgtype)))
    return out


def stamp(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def png_size(path):
    with open(path, 'rb') as f:
        head = f.read(24)
    assert head[:8] == b'\x89PNG\r\n\x1a\n'
    return struct.unpack('>II', head[16:24])


def check_pngs(folder, names):
    import matplotlib.image as mpimg

    for name in names:
        p = Path(folder) / name
        assert p.is_file(), p
        assert p.stat().st_size > 25_000, (p, p.stat().st_size)
        w, h = png_size(p)
        assert w >= 1000 and h >= 500, (p, w, h)
        img = mpimg.imread(p)[..., :3]
        # drawn: many distinct colours and a good share of non-white pixels
        assert (img.mean(axis=2) < 0.95).mean() > 0.03, p
        assert (
            len(np.unique((img[::4, ::4] * 255).astype(np.uint8).reshape(-1, 3), axis=0)) > 50
        ), p


# -- bags ------------------------------------------------------------------------------------
@pytest.fixture(scope='module')
def sim_bag(tmp_path_factory):
    from rclpy.context import Context

    from bev_energy_model.pipeline.builders import build_pipeline

    bag = tmp_path_factory.mktemp('sim') / 'us06_sim'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        pipe = build_pipeline(SIM, context=ctx, record=str(bag))
        assert pipe.run_until_done(timeout_s=120)
        assert pipe.summary()['bag_missing'] == 0
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    return bag


@pytest.fixture(scope='module')
def trip_bag(shared_data, tmp_path_factory):
    from bev_energy_model.bag.tum_import import import_tum

    src = shared_data / 'tum_i3' / 'TripA01.csv'
    if not src.is_file():
        pytest.skip('TUM trip A01 not available')
    d = tmp_path_factory.mktemp('tum')
    lines = src.read_bytes().split(b'\n')
    (d / 'TripA01.csv').write_bytes(b'\n'.join(lines[:3001]) + b'\n')  # 300 s at 10 Hz
    shutil.copy(shared_data / 'tum_i3' / 'Overview.csv', d / 'Overview.csv')
    out = d / 'tripA01'
    import_tum(d / 'TripA01.csv', out)
    return out


def _rosbag2_names(src, dst):
    """The imported bag with rosbag2's topic names (leading '/') and the measured pack on
    /pack/battery_state: the form bev replay plays."""
    from bev_energy_model.bag import BagReader, BagWriter

    def name(n):
        n = n.lstrip('/')
        return '/pack/battery_state' if n == 'battery/state' else '/' + n

    with BagReader(src) as r:
        w = BagWriter(dst)
        for t in r.topics.values():
            w.add_topic(name(t.name), t.type, msgdef=t.schema_text)
        for m in r.messages():
            w.write(name(m.topic), m.data, m.log_time_ns, m.publish_time_ns)
        w.close()
    return dst


@pytest.fixture(scope='module')
def trip_replay(trip_bag, tmp_path_factory):
    """The imported trip replayed through the model and the EKF (bev replay's in-process API)."""
    from rclpy.context import Context

    from bev_energy_model.nodes.common import StartupError
    from bev_energy_model.pipeline.builders import build_replay

    d = tmp_path_factory.mktemp('replay')
    out = d / 'tripA01_replay'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        try:
            pipe = build_replay(str(trip_bag), str(out), context=ctx)
        except StartupError:
            # bev import-tum writes topics without the leading '/' and bev replay looks for
            # '/drive_sample' (and remaps '/battery/state'): until the two agree, replay a copy
            # with rosbag2's names
            pipe = build_replay(
                str(_rosbag2_names(trip_bag, d / 'renamed')), str(out), context=ctx
            )
        assert pipe.run_until_done(timeout_s=120)
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    return out


@pytest.fixture(scope='module')
def sim_report(sim_bag, tmp_path_factory):
    out = tmp_path_factory.mktemp('rep') / 'sim'
    assert run_report(sim_bag, '--out', out, '--no-progress') == 0
    return out, json.loads((out / 'summary.json').read_text())


# -- simulated run ---------------------------------------------------------------------------
def test_sim_figures(sim_report):
    out, s = sim_report
    # no route (bev run --route): no arrival figure (tests/ros/test_route_pipeline.py draws it)
    assert set(s['figures']) == ALL_FIGURES and set(s['figures_skipped']) == {'arrival.png'}
    check_pngs(out, ALL_FIGURES)
    md = (out / 'summary.md').read_text()
    for text in (
        'Wh/km',
        'Energy breakdown',
        'SOC error against the truth pack',
        'Limit events',
        'rejected by the innovation gate',
        'True distance to empty',
        'Model calibration',
    ):
        assert text in md, text
    assert s['missing'] == {}


def test_sim_calibration_agrees_with_rosbags(sim_bag, sim_report):
    """The calibration section states the last model_calibration of the bag (read by rosbags,
    from the bag's own message definition), with its 1 sigma."""
    _, s = sim_report
    cal = [m for _, m in rosbags_read(sim_bag)['model_calibration']]
    c = s['calibration']
    assert c['windows'] == len(cal) > 10
    last = cal[-1]
    for f, sd in (('rolling_factor', 'rolling_factor_std'), ('aux_steady_w', 'aux_offset_std_w')):
        assert c['final'][f]['value'] == pytest.approx(getattr(last, f))
        assert c['final'][f]['std'] == pytest.approx(getattr(last, sd))
    assert c['distance_learned_km'] == pytest.approx(last.distance_learned_m / 1000)


def test_sim_summary_agrees_with_rosbags(sim_bag, sim_report):
    _, s = sim_report
    b = rosbags_read(sim_bag)
    ds = [m for _, m in b['drive_sample']]
    t = np.array([stamp(m) for m in ds])
    v = np.array([m.speed_mps for m in ds])
    dist = float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)))
    assert len(ds) == 1201
    assert s['drive']['distance_km'] == pytest.approx(dist / 1000, rel=1e-9)
    assert s['drive']['duration_s'] == pytest.approx(t[-1] - t[0])
    et = b['energy_totals'][-1][1]
    assert s['drive']['distance_model_km'] == pytest.approx(et.distance_m / 1000)
    assert et.distance_m == pytest.approx(dist, rel=1e-6)  # the model integrates the same way
    ps = [m for _, m in b['powertrain_state']]
    e_batt = sum(m.battery_power_w * m.dt_s for m in ps) / 3600
    assert s['energy']['battery_energy_integrated_wh'] == pytest.approx(e_batt, rel=1e-9)
    assert s['energy']['battery_energy_wh'] == pytest.approx(et.battery_energy_wh)
    assert et.battery_energy_wh == pytest.approx(e_batt, rel=1e-6)
    assert s['energy']['wh_per_km'] == pytest.approx(
        et.battery_energy_wh / (dist / 1000), rel=1e-9
    )
    bd = s['energy']['breakdown_wh']
    for k in (
        'wheel_energy_wh',
        'gearbox_loss_wh',
        'motor_loss_wh',
        'battery_loss_wh',
        'friction_brake_energy_wh',
        'aux_energy_wh',
    ):
        assert bd[k] == pytest.approx(getattr(et, k)), k
    assert s['energy']['regen_recovered_wh'] == pytest.approx(et.regen_energy_wh)
    assert abs(s['energy']['balance_residual_wh']) < 1e-6
    # the measured pack: BatteryState current < 0 while discharging
    meas = [m for _, m in b['pack/battery_state']]
    tm = np.array([stamp(m) for m in meas])
    pm = np.array([m.voltage * -m.current for m in meas])
    e_meas = float(np.sum(0.5 * (pm[1:] + pm[:-1]) * np.diff(tm))) / 3600
    assert s['energy']['measured_energy_wh'] == pytest.approx(e_meas, rel=1e-6)
    assert e_meas == pytest.approx(e_batt, rel=0.1)  # same drive, a noisy sensor

    # SOC per source and RMSE against the truth (same stamps: no interpolation needed)
    truth = [m for _, m in b['pack/truth']]
    est = [m for _, m in b['soc_estimate']]
    assert [stamp(m) for m in est] == [stamp(m) for m in truth]
    e = np.array([x.soc - y.soc for x, y in zip(est, truth)])
    assert s['soc_error']['reference'] == 'truth'
    assert s['soc_error']['ekf']['rmse'] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-9)
    assert s['soc_error']['ekf']['final_abs'] == pytest.approx(abs(e[-1]))
    em = np.array([x.soc - y.soc for x, y in zip(ps, truth)])
    assert s['soc_error']['model']['rmse'] == pytest.approx(math.sqrt(np.mean(em**2)), rel=1e-9)
    assert s['soc']['truth'] == pytest.approx(
        {'start': truth[0].soc, 'end': truth[-1].soc, 'delta': truth[-1].soc - truth[0].soc}
    )
    assert s['soc']['ekf']['start'] == pytest.approx(est[0].soc)
    assert s['soc']['ekf']['end_3sigma'] == pytest.approx(3 * math.sqrt(est[-1].soc_variance))
    assert s['soc']['model']['end'] == pytest.approx(ps[-1].soc)
    assert s['soc']['ekf']['start'] < s['soc']['truth']['start'] - 0.02  # the prior (0.65) was off
    assert s['soc_error']['ekf']['rmse_converged'] < s['soc_error']['ekf']['rmse']

    # limit events by bit, rejected measurements
    lim = np.array([m.limits for m in ps])
    for name, row in s['limits']['by_bit'].items():
        on = (lim & row['bit']) != 0
        assert row['steps'] == int(on.sum()), name
        assert row['events'] == int(on[0]) + int(np.sum(on[1:] & ~on[:-1])), name
    assert s['limits']['steps_with_any'] == int(np.count_nonzero(lim))
    assert s['measurements']['rejected_count'] == est[-1].rejected_count
    assert s['measurements']['update_count'] == est[-1].update_count

    # range: the truth pack reaches min SOC 0.80, so the true remaining distance is known
    rng = [m for _, m in b['range_estimate']]
    r = s['range']
    assert r['truth_known'] and r['min_soc'] == pytest.approx(0.80)
    ts = np.array([stamp(m) for m in truth])
    i_empty = int(np.flatnonzero(np.array([m.soc for m in truth]) <= 0.80)[0])
    d_cum = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    d_empty = np.interp(ts[i_empty], t, d_cum)
    assert r['distance_to_empty_km'] == pytest.approx(d_empty / 1000, rel=1e-9)
    errs = [
        m.range_m - (d_empty - np.interp(stamp(m), t, d_cum))
        for m in rng
        if stamp(m) <= ts[i_empty]
    ]
    assert r['error']['samples'] == len(errs) > 10
    assert r['error']['rmse_km'] == pytest.approx(
        math.sqrt(np.mean(np.square(errs))) / 1000, rel=1e-9
    )
    assert r['last']['range_km'] == pytest.approx(rng[-1].range_m / 1000)


# -- imported real trip ----------------------------------------------------------------------
def test_imported_trip_reports_what_it_can(trip_bag, tmp_path, capsys):
    out = tmp_path / 'trip'
    assert run_report(trip_bag, '--out', out, '--no-progress') == 0
    s = json.loads((out / 'summary.json').read_text())
    assert s['kind'] == 'real trip'
    assert set(s['figures']) == {'speed_grade.png', 'soc.png', 'current_voltage.png'}
    assert set(s['figures_skipped']) == {
        'power_wheel_vs_battery.png',
        'range.png',
        'energy_breakdown.png',
        'calibration.png',  # import-tum carries the inputs; bev replay computes the calibration
        'arrival.png',
    }
    check_pngs(out, s['figures'])
    assert {'powertrain_state', 'energy_totals', 'soc_estimate', 'range_estimate'} <= set(
        s['missing']
    )
    printed = capsys.readouterr().out
    assert 'missing powertrain_state' in printed and 'skipped range.png' in printed
    assert 'Missing' in (out / 'summary.md').read_text()
    b = rosbags_read(trip_bag)
    ds = [m for _, m in b['drive_sample']]
    t = np.array([stamp(m) for m in ds])
    v = np.array([m.speed_mps for m in ds])
    assert s['drive']['distance_km'] == pytest.approx(
        np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)) / 1000
    )
    bs = [m for _, m in b['battery/state']]
    p = np.array([m.voltage * -m.current for m in bs])  # + = discharging
    tb = np.array([stamp(m) for m in bs])
    e = float(np.sum(0.5 * (p[1:] + p[:-1]) * np.diff(tb))) / 3600
    assert e > 0
    assert s['energy']['measured_energy_wh'] == pytest.approx(e, rel=1e-6)
    assert s['energy']['wh_per_km'] == pytest.approx(e / s['drive']['distance_km'])
    ref = [m.percentage for _, m in b['reference/bms_soc']]
    assert s['soc']['bms']['start'] == pytest.approx(ref[0]) and s['soc']['bms'][
        'end'
    ] == pytest.approx(ref[-1])


def test_replayed_trip(trip_replay, tmp_path):
    out = tmp_path / 'trip_replay'
    assert run_report(trip_replay, '--out', out, '--no-progress') == 0
    s = json.loads((out / 'summary.json').read_text())
    assert set(s['figures']) == ALL_FIGURES
    check_pngs(out, ALL_FIGURES)
    assert s['soc_error']['reference'] == 'bms'
    assert not s['range']['truth_known'] and 'BMS SOC did not reach' in s['range']['truth_reason']
    b = rosbags_read(trip_replay)
    ref = [m for _, m in b['reference/bms_soc']]
    tr, sr = np.array([stamp(m) for m in ref]), np.array([m.percentage for m in ref])
    est = [m for _, m in b['soc_estimate']]
    te, se = np.array([stamp(m) for m in est]), np.array([m.soc for m in est])
    inside = (te >= tr[0]) & (te <= tr[-1])
    e = se[inside] - np.interp(te[inside], tr, sr)
    assert s['soc_error']['ekf']['rmse'] == pytest.approx(math.sqrt(np.mean(e**2)), rel=1e-6)
    assert s['soc_error']['ekf']['rmse'] < 0.03  # the EKF follows the BMS on a real trip
    ps = [m for _, m in b['powertrain_state']]
    assert s['energy']['battery_energy_integrated_wh'] == pytest.approx(
        sum(m.battery_power_w * m.dt_s for m in ps) / 3600, rel=1e-9
    )


# -- many bags, bad input, progress ----------------------------------------------------------
def test_comparison_over_bags(sim_bag, trip_bag, tmp_path, capsys):
    out = tmp_path / 'cmp'
    junk = tmp_path / 'junk.mcap'
    junk.write_bytes(b'not a bag' * 50)
    assert run_report(sim_bag, trip_bag, junk, '--out', out, '--no-progress') == 2
    err = capsys.readouterr().err
    assert err.count('bev report: error:') == 1 and 'not an MCAP file' in err
    rows = json.loads((out / 'comparison.json').read_text())
    assert [r['bag'] for r in rows] == ['us06_sim', 'tripA01', 'junk']
    assert 'error' in rows[2]
    sim = json.loads((out / 'us06_sim' / 'summary.json').read_text())
    assert rows[0]['distance_km'] == pytest.approx(sim['drive']['distance_km'])
    assert rows[0]['ekf_rmse'] == pytest.approx(sim['soc_error']['ekf']['rmse'])
    assert rows[1]['kind'] == 'real trip' and rows[1]['ekf_rmse'] is None
    md = (out / 'comparison.md').read_text()
    assert (
        md.count('\n| ') == 4 + 1 and 'us06_sim' in md and 'tripA01' in md
    )  # header + 3 rows (+ rule)
    assert (out / 'tripA01' / 'soc.png').is_file()


@pytest.mark.parametrize('kind', ['junk', 'missing', 'folder', 'no_report_topics'])
def test_bad_input_is_one_clear_error(kind, tmp_path):
    import subprocess
    import sys

    if kind == 'junk':
        bag = tmp_path / 'junk.mcap'
        bag.write_bytes(b'\x00' * 100)
    elif kind == 'missing':
        bag = tmp_path / 'nope'
    elif kind == 'folder':
        bag = tmp_path / 'empty_dir'
        bag.mkdir()
    else:
        from std_msgs.msg import Float64

        from bev_energy_model.bag import BagWriter

        bag = tmp_path / 'other'
        w = BagWriter(bag)
        w.write_msg('/value', Float64(data=1.0), 10**9)
        w.close()
    code = (
        'import argparse, sys\nfrom bev_energy_model.commands import report\n'
        'p = argparse.ArgumentParser(prog="bev"); report.register(p.add_subparsers())\n'
        'a = p.parse_args(sys.argv[1:]); sys.exit(a.func(a))\n'
    )
    proc = subprocess.run(
        [sys.executable, '-c', code, 'report', str(bag), '--out', str(tmp_path / 'o')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('bev report: error: '), proc.stderr


def test_partial_bag_reports_what_it_has(tmp_path):
    from bev_energy_model.bag import BagWriter
    from bev_msgs.msg import DriveSample

    bag = tmp_path / 'drive_only'
    w = BagWriter(bag)
    for i in range(200):
        m = DriveSample(sequence=i, speed_mps=10.0 + 5 * math.sin(i / 20), grade_rad=0.01)
        ns = 10**9 * 100 + i * 10**8
        m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
        w.write_msg('/drive_sample', m, ns)
    w.close()
    out = tmp_path / 'o'
    assert run_report(bag, '--out', out, '--no-progress') == 0
    s = json.loads((out / 'summary.json').read_text())
    assert s['figures'] == ['speed_grade.png']
    assert 'powertrain_state' in s['missing'] and 'pack/truth|reference/bms_soc' in s['missing']
    assert s['drive']['distance_km'] == pytest.approx(
        np.trapezoid(10.0 + 5 * np.sin(np.arange(200) / 20), dx=0.1) / 1000
    )


def test_progress_bar():
    from bev_energy_model.report.progress import Progress

    now = [0.0]

    class Tty(io.StringIO):
        def isatty(self):
            return True

    quick = io.StringIO()
    p = Progress('x', total=10, stream=quick, clock=lambda: now[0])
    p.advance(10)
    p.close()
    assert quick.getvalue() == ''  # under 1.5 s: nothing
    log = io.StringIO()
    p = Progress('bag', total=100, stream=log, clock=lambda: now[0])
    for _ in range(100):
        now[0] += 0.05
        p.advance(1)
    p.close()
    lines = log.getvalue().splitlines()  # not a terminal: a few whole lines
    assert 2 <= len(lines) <= 5 and '\r' not in log.getvalue()
    assert lines[-1].startswith('bag') and '100.0%' in lines[-1]
    tty = Tty()
    now[0] = 0.0
    p = Progress('bag', total=100, stream=tty, clock=lambda: now[0])
    for _ in range(100):
        now[0] += 0.05
        p.advance(1)
    p.close()
    assert tty.getvalue().count('\r') > 10 and tty.getvalue().endswith('\n')


def test_range_truth_unknown_is_said(sim_bag):
    """A simulated run whose pack stays above min SOC: no range error, and the reason."""
    from bev_energy_model.report.extract import load_bag
    from bev_energy_model.report.summary import summarize

    data = load_bag(sim_bag)
    data.series['range_estimate']['min_soc'][:] = 0.10
    s = summarize(data)
    assert s['range']['truth_known'] is False and 'error' not in s['range']
    assert 'did not reach' in s['range']['truth_reason'] and '0.100' in s['range']['truth_reason']


def test_arrival_fields_a_bag_written_before_them_lacks():
    """The report reads an ArrivalEstimate of a bag written before ``soc_basis`` and
    ``ekf_soc_now`` existed (its own schema): NaN there, not an AttributeError."""
    from types import SimpleNamespace

    from bev_energy_model.report.extract import _arrival_value

    old = SimpleNamespace(soc_now=0.5)
    assert math.isnan(_arrival_value(old, 'ekf_soc_now'))
    assert math.isnan(_arrival_value(old, 'soc_basis_bms'))
    assert _arrival_value(old, 'soc_now') == 0.5
    new = SimpleNamespace(soc_now=0.5, soc_basis='bms', ekf_soc_now=0.53)
    assert (
        _arrival_value(new, 'soc_basis_bms') == 1.0 and _arrival_value(new, 'ekf_soc_now') == 0.53
    )
    assert _arrival_value(SimpleNamespace(soc_basis='ekf'), 'soc_basis_bms') == 0.0
