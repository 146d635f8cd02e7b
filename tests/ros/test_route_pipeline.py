"""bev run / bev replay --route ROUTE.csv: the arrival node in the chain publishes the plan
latched and its estimates at 1 Hz of drive time, both recorded; read back with rosbags (the bags'
own schemas); with model_node's real model_calibration (bev replay of a real trip: calibration
apply) the estimates use it; bev report's arrival section and figure state the bag's last
estimate."""

import argparse
import dataclasses
import json
import math
import os
from pathlib import Path
import shutil

os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from bev_energy_model.core.arrival_types import ARRIVAL_SUMMARY_FIELDS  # noqa: E402

rclpy = pytest.importorskip('rclpy', reason='rclpy not importable: source env.sh')

SIM = {
    'cycle_player': {'cycle': 'us06', 'rate_hz': 2.0, 'start_time_s': 5000.0},
    'pack_sim': {'voltage_noise_std_v': 0.5, 'seed': 3},
}
FIELDS = ARRIVAL_SUMMARY_FIELDS


def rosbags_read(bag):
    """{topic without leading '/': [msg, ...]} read by rosbags (independent reader)."""
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(bag)]) as reader:
        for c, _, raw in reader.messages():
            out.setdefault(c.topic.lstrip('/'), []).append(reader.deserialize(raw, c.msgtype))
    return out


def stamp(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def run_cmd(name, *argv):
    import importlib

    mod = importlib.import_module(f'bev_energy_model.commands.{name}')
    parser = argparse.ArgumentParser(prog='bev')
    mod.register(parser.add_subparsers())
    args = parser.parse_args([name, *map(str, argv)])
    return args.func(args)


def _check_estimates(b, plan, summary):
    """What every recorded arrival bag must hold."""
    plans = b['route_plan']
    assert len(plans) == 1  # latched, published once
    assert [s.length_m for s in plans[0].segments] == pytest.approx(
        [s.length_m for s in plan.segments]
    )
    assert plans[0].plan_id == plan.plan_id
    est = b['arrival_estimate']
    assert summary['arrival']['estimates'] == len(est)
    ok = [m for m in est if m.status in (m.STATUS_OK, m.STATUS_ARRIVED)]
    assert len(ok) >= len(est) - 2  # at most the waiting for the first SOC estimate
    t = np.array([stamp(m) for m in ok])
    assert np.all(np.diff(t) >= 1.0 - 1e-9) and np.all(np.diff(t) < 1.6)  # 1 Hz of drive time
    for m in est:
        assert all(math.isfinite(getattr(m, f)) for f in FIELDS)
    # progress = the distance the bag's drive samples give at the estimate's stamp
    ds = b['drive_sample']
    td = np.array([stamp(m) for m in ds])
    v = np.array([m.speed_mps for m in ds])
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(td))])
    mid = ok[len(ok) // 2]
    assert mid.progress_m == pytest.approx(np.interp(stamp(mid), td, d), rel=1e-6, abs=1e-6)
    length = sum(seg.length_m for seg in plans[0].segments)  # the plan as the node got it
    assert length == pytest.approx(plan.length_m, abs=0.01)  # (the CSV keeps mm)
    assert mid.distance_to_go_m == pytest.approx(length - mid.progress_m, abs=1e-6)
    last = est[-1]
    for f in FIELDS:
        assert summary['arrival'][f] == pytest.approx(getattr(last, f)), f
    return ok


def _report_agrees(bag, out, last):
    from bev_energy_model.commands import report

    parser = argparse.ArgumentParser(prog='bev')
    report.register(parser.add_subparsers())
    args = parser.parse_args(['report', str(bag), '--out', str(out), '--no-progress'])
    assert args.func(args) == 0
    s = json.loads((out / 'summary.json').read_text())
    assert 'arrival.png' in s['figures']
    assert (out / 'arrival.png').stat().st_size > 25_000
    a = s['arrival']
    for f in FIELDS:
        assert a['last'][f] == pytest.approx(getattr(last, f)), f
    assert 'Arrival along the route plan' in (out / 'summary.md').read_text()
    return a


# -- bev run --route ---------------------------------------------------------------------------
@pytest.fixture(scope='module')
def run_bag(tmp_path_factory):
    from rclpy.context import Context

    from bev_energy_model.core.cycles import load_cycle
    from bev_energy_model.core.route import plan_from_trace, write_plan_csv
    from bev_energy_model.pipeline.builders import build_pipeline

    d = tmp_path_factory.mktemp('route_run')
    cyc = load_cycle('us06')
    plan = plan_from_trace(
        cyc.time_s, cyc.speed_mps, np.zeros(len(cyc.time_s)), 1000.0, plan_id='us06'
    )
    route = write_plan_csv(plan, d / 'us06.csv')
    bag = d / 'run'
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        pipe = build_pipeline(SIM, context=ctx, record=str(bag), route=str(route))
        assert pipe.run_until_done(timeout_s=180)
        s = pipe.summary()
        pipe.shutdown()
    finally:
        rclpy.shutdown(context=ctx)
    assert s['bag_missing'] == 0
    return bag, plan, s


def test_run_route_records_plan_and_estimates(run_bag, tmp_path):
    bag, plan, s = run_bag
    b = rosbags_read(bag)
    ok = _check_estimates(b, plan, s)
    assert len(ok) > 550  # ~600 s of US06
    # bev run's model estimates the calibration (published): the estimates use it
    assert b['model_calibration'] and ok[-1].calibrated
    # the arrival estimate at the end against the truth pack at the end (the plan is the cycle)
    truth = b['pack/truth'][-1].soc
    last = ok[-1]
    assert last.distance_to_go_m < 50.0
    assert abs(last.soc_at_arrival - truth) < 0.01
    a = _report_agrees(bag, tmp_path / 'rep', b['arrival_estimate'][-1])
    assert a['reference']['kind'] == 'truth'
    assert a['reference']['soc_end'] == pytest.approx(truth)
    assert a['soc_basis'] == 'ekf' and a['bms_basis_fraction'] == 0.0  # a simulated pack


def test_run_route_cli_errors(tmp_path, capsys):
    bad = tmp_path / 'bad.csv'
    bad.write_text('length_m,grade_rad,speed_mps,stops\n-5,0,10,0\n')
    assert run_cmd('run', '--cycle', 'udds', '--out', tmp_path / 'o', '--route', bad) == 2
    err = capsys.readouterr().err
    assert err.startswith('bev run: error: --route: ') and 'bad.csv:2: length_m -5.0' in err
    assert not (tmp_path / 'o').exists()
    missing = tmp_path / 'nope.csv'
    assert run_cmd('run', '--cycle', 'udds', '--out', tmp_path / 'o', '--route', missing) == 2
    assert 'nope.csv' in capsys.readouterr().err


# -- bev replay --route of a real trip: model_node's calibration -----------------------------
@pytest.fixture(scope='module')
def trip_replay(shared_data, tmp_path_factory):
    from bev_energy_model.bag.tum_import import import_tum
    from bev_energy_model.core.route import read_plan_csv

    src = shared_data / 'tum_i3' / 'TripA01.csv'
    if not src.is_file():
        pytest.skip('TUM trip A01 not available')
    d = tmp_path_factory.mktemp('route_tum')
    lines = src.read_bytes().split(b'\n')
    (d / 'TripA01.csv').write_bytes(b'\n'.join(lines[:4001]) + b'\n')  # 400 s at 10 Hz
    shutil.copy(shared_data / 'tum_i3' / 'Overview.csv', d / 'Overview.csv')
    import_tum(d / 'TripA01.csv', d / 'bag')
    route = d / 'route.csv'
    assert run_cmd('route', 'from-trip', d / 'TripA01.csv', '--out', route) == 0
    # a given aux draw (not "as now"), so that the check below needs no HVAC belief
    text = route.read_text().replace('# aux_power_w: as_now', '# aux_power_w: 600')
    route.write_text(text)
    assert read_plan_csv(route).aux_power_w == 600.0
    out = d / 'replay'
    assert run_cmd('replay', d / 'bag', '--out', out, '--route', route) == 0
    return out, read_plan_csv(route)


def test_replay_route_uses_model_node_calibration(trip_replay, tmp_path):
    from bev_energy_model.core.arrival import (
        ArrivalConfig,
        ArrivalEstimator,
        calibration_from_fields,
    )
    from bev_energy_model.core.vehicle import load_vehicle

    out, plan = trip_replay
    s = json.loads((out / 'summary.json').read_text())
    b = rosbags_read(out)
    ok = _check_estimates(b, plan, s)
    cals = b['model_calibration']  # model_node's (calibration apply on a real trip)
    assert len(cals) > 5
    t_cal = stamp(cals[0])
    # the prior until model_node's first calibration, then the calibration
    assert not any(m.calibrated for m in ok if stamp(m) < t_cal)
    assert all(m.calibrated for m in ok if stamp(m) > t_cal + 1.0)
    assert ok[-1].std_calibration_wh < ok[0].std_calibration_wh
    # the arrival node runs on the energy model's vehicle and mass
    par = s['parameters']
    assert par['arrival']['vehicle'] == par['energy_model']['vehicle']
    assert par['arrival']['mass_kg'] == par['energy_model']['mass_kg'] == 1370.0
    # the last estimate = the core estimator with the bag's last calibration before it and the
    # SOC estimate at its stamp (the node's chain was run with the prior and updated linearly)
    last = ok[-1]
    tl = stamp(last)
    cal_msg = [c for c in cals if stamp(c) <= tl][-1]
    fields = {
        f.name: getattr(cal_msg, f.name) for f in dataclasses.fields(cal_msg) if f.name != 'header'
    }
    cal = calibration_from_fields(fields)
    se = [m for m in b['soc_estimate'] if abs(stamp(m) - tl) < 1e-9][-1]
    # the SOC on the BMS's basis (the bag's reference/bms_soc: bev replay sets bms_soc_topic),
    # the EKF's beside it: the BMS reading at the stamp, within the EKF's change over a sample
    assert par['arrival']['bms_soc_topic'] == '/reference/bms_soc'
    assert last.soc_basis == 'bms' and last.ekf_soc_now == pytest.approx(se.soc)
    ref = [m for m in b['reference/bms_soc'] if stamp(m) <= tl + 1e-9][-1]
    assert last.soc_now == pytest.approx(ref.percentage, abs=2e-4)
    assert abs(se.soc - ref.percentage) > 0.002  # (the two differ here: the basis is the BMS's)
    from bev_energy_model.core.forecast import ForecastConfig

    veh = dataclasses.replace(load_vehicle(par['arrival']['vehicle']), mass_kg=1370.0)
    est = ArrivalEstimator(veh, ArrivalConfig())
    est.set_plan(plan, se.soc, cal)
    soc_var = ForecastConfig().bms_soc_std ** 2
    r = est.estimate(last.progress_m, last.soc_now, soc_var, cal).msg_fields()
    assert last.energy_to_go_wh == pytest.approx(r['energy_to_go_wh'], rel=0.01)
    assert last.soc_at_arrival == pytest.approx(r['soc_at_arrival'], abs=0.002)
    # the report: its arrival section is the bag's last estimate, against the BMS at the end
    a = _report_agrees(out, tmp_path / 'rep', b['arrival_estimate'][-1])
    assert a['reference']['kind'] == 'bms'
    # ... which started from the BMS's SoC, the EKF's beside it (summary.json and summary.md)
    assert a['soc_basis'] == 'bms' and a['bms_basis_fraction'] > 0.95
    assert a['last_ekf_soc_now'] == pytest.approx(last.ekf_soc_now)
    assert "(the BMS's SoC; EKF " in (tmp_path / 'rep' / 'summary.md').read_text()
    bms = [m.percentage for m in b['reference/bms_soc'] if math.isfinite(m.percentage)]
    assert a['reference']['soc_end'] == pytest.approx(bms[-1] / (100.0 if bms[-1] > 1.5 else 1))
