"""ekf_node and its calibration and state file (issue 15): the vehicle's EKF calibration when no
parameter sets the filter's numbers, bad state files refused cleanly (a warning and a cold
start, never a crash), a state resumed at the first measurement, the steps a state already
holds dropped after a restart, and a node killed with SIGKILL mid-replay continued from its state
file within 0.5 points of the uninterrupted run."""

import json
import math
import os
from pathlib import Path
import signal
import subprocess

import numpy as np
import pytest

from bev_energy_model.core.ekf import (
    BATTERY_CALIBRATIONS,
    STATUS_REINITIALISED,
    EkfConfig,
    SocEkf,
    config_for_vehicle,
    save_state,
)
from bev_energy_model.core.vehicle import load_vehicle
from bev_energy_model.nodes.common import s_to_stamp

TUM = 'tum_i3_battery_identified'
REPO = Path(__file__).resolve().parents[2]
TRIP = (REPO.parent / 'shared' / 'data' / 'tum_i3' / 'TripA13.csv').resolve()


def _meas(t, voltage, current_discharge, temperature=math.nan):
    from sensor_msgs.msg import BatteryState

    m = BatteryState(
        voltage=float(voltage), current=-float(current_discharge), temperature=float(temperature)
    )
    m.header.stamp = s_to_stamp(t)
    return m


def _drive(veh, n=400, t0=1000.0, soc0=0.8, seed=0):
    """A synthetic drive of the vehicle's model battery: (t, V, I, T) arrays, 10 Hz."""
    rng = np.random.default_rng(seed)
    t = t0 + 0.1 * np.arange(n)
    i = 30.0 + 25.0 * np.sin(0.05 * np.arange(n)) + rng.normal(0, 2, n)
    i[:20] = 2.0  # at rest at wake-up
    ekf = SocEkf(veh, EkfConfig(), soc0=soc0)
    soc = soc0 - np.cumsum(i) * 0.1 / 3600.0 / veh.capacity_ah
    v = np.array([ekf.ocv(s) for s in soc]) - 0.07 * i + rng.normal(0, 0.05, n)
    return t, v, i, np.full(n, 20.0)


def _ekf_rig(rig, **params):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.nodes.ekf_node import EkfNode

    node = rig.add(EkfNode, 'soc_ekf', **params)
    if 'soc_estimate' not in rig.got:
        rig.listen('soc_estimate', 'ekf/battery_state')
    rig.published_before = len(rig.got['soc_estimate'])  # estimates of earlier nodes
    pub = rig._pubs.get('pack/battery_state') or rig.publisher('pack/battery_state', BatteryState)
    assert rig.connected(pub, 'soc_estimate')
    return node, pub


def _retire(rig, node):
    """Take ``node`` off the executor and destroy it: a node left running would answer the
    next node's measurements too (its estimates among the next one's, its saves in the same
    state file)."""
    rig.ex.remove_node(node)
    rig.nodes.remove(node)
    node.destroy_node()


def _play(rig, node, pub, t, v, i, temp, start=0):
    want = node.received + len(t) - start
    for k in range(start, len(t)):
        pub.publish(_meas(t[k], v[k], i[k], temp[k]))
        if (k - start) % 200 == 199:  # keep within the reliable queue depth
            assert rig.spin(lambda k=k: node.received >= want - (len(t) - 1 - k), 30.0)
    assert rig.spin(lambda: node.received >= want, 30.0)
    # and the probe has every estimate the node published
    assert rig.spin(lambda: len(rig.got['soc_estimate']) >= rig.published_before + node.published)


# --- the calibration --------------------------------------------------------------------------


def test_node_runs_the_vehicles_calibration_unless_a_parameter_sets_a_value(rig):
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_energy_model.nodes.ekf_params import NODE_CHOICES, nis_thresholds

    tum = rig.add(EkfNode, 'ekf_tum', vehicle=TUM)
    assert tum.config == config_for_vehicle(TUM)  # what validate_ekf --part real runs
    assert tum.config.fingerprint() == config_for_vehicle(TUM).fingerprint()
    assert nis_thresholds(tum.config, tum.params.values) == (0.005, 0.05)
    sim = rig.add(EkfNode, 'ekf_sim', vehicle='bmw_i3_2014')
    assert sim.config == EkfConfig()  # the simulated pack: the defaults, as before
    assert nis_thresholds(sim.config, sim.params.values) == (3.0, 10.0)
    given = rig.add(
        EkfNode,
        'ekf_given',
        vehicle=TUM,
        voltage_noise_std_v=0.2,
        r_temperature_ref_c=20.0,
        diag_warn_nis=1.0,
    )
    assert given.config.voltage_noise_std_v == 0.2 and given.config.r_temperature_ref_c == 20.0
    assert given.config.model_error_std_v == tum.config.model_error_std_v  # the rest stays
    assert nis_thresholds(given.config, given.params.values) == (1.0, 0.05)
    # the booleans are the node's: no calibration may set them
    for cal in BATTERY_CALIBRATIONS.values():
        assert not set(cal) & set(NODE_CHOICES)


def test_filter_number_out_of_range_or_sentinel_misuse_is_a_startup_error(ros_context):
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.common import StartupError
    from bev_energy_model.nodes.ekf_node import EkfNode

    for name, value in (('voltage_noise_std_v', -0.5), ('gate_probability', 0.2)):
        with pytest.raises(StartupError, match=name):
            EkfNode('bad', context=ros_context, parameter_overrides=[Parameter(name, value=value)])


# --- bad state files --------------------------------------------------------------------------


def _valid_state(vehicle, stamp_s):
    veh = load_vehicle(vehicle)
    ekf = SocEkf(veh, config_for_vehicle(veh), soc0=0.7)
    ekf.step(0.0, 5.0, ekf.ocv(0.7), temperature_c=20.0)
    return ekf.export_state(stamp_s)


def _write(kind, path):
    if kind == 'missing':
        return 'missing: '
    if kind == 'truncated':
        save_state(path, _valid_state('bmw_i3_2014', 900.0))
        raw = path.read_bytes()
        path.write_bytes(raw[: len(raw) // 2])
        return 'truncated'
    if kind == 'random':
        path.write_bytes(np.random.default_rng(5).bytes(700))
        return 'corrupt'
    if kind == 'other_vehicle':
        save_state(path, _valid_state('bmw_i3_2014_epa', 900.0))
        return 'another vehicle'
    if kind == 'checksum':
        save_state(path, _valid_state('bmw_i3_2014', 900.0))
        doc = json.loads(path.read_text())
        doc['payload']['x'][0] = 0.1
        path.write_text(json.dumps(doc))
        return 'checksum'
    if kind == 'future':
        save_state(path, _valid_state('bmw_i3_2014', 1000.0 + 7200.0))
        return 'future-dated'
    raise AssertionError(kind)


@pytest.mark.parametrize(
    'kind', ['missing', 'truncated', 'random', 'other_vehicle', 'checksum', 'future']
)
def test_bad_state_file_is_a_warning_and_a_cold_start(rig, tmp_path, kind):
    from bev_energy_model.nodes.diagnostics import WARN

    path = tmp_path / 'state.json'
    why = _write(kind, path)
    before = path.read_bytes() if path.exists() else None
    node, pub = _ekf_rig(rig, state_file=str(path))
    t, v, i, temp = _drive(node.vehicle, n=60)
    _play(rig, node, pub, t, v, i, temp)
    est = rig.got['soc_estimate']
    assert len(est) == len(t)
    assert est[0].status == STATUS_REINITIALISED and node.events['cold_start'] == 1
    assert why in node.state_status, node.state_status
    assert node.state_status.startswith(('missing', 'refused')), node.state_status
    assert rig.spin(
        lambda: (
            'soc_ekf' in rig.diag
            and any(WARN <= st.level[0] and why in st.message for st in rig.diag['soc_ekf'])
        )
    )
    assert rig.spin(lambda: rig.last_diag('soc_ekf')[2]['events.cold_start'] == '1')
    assert why in rig.last_diag('soc_ekf')[2]['state_status']
    # the node saves its own state; the refused file is kept beside it, byte for byte
    node.end_of_input()
    assert json.loads(path.read_text())['payload']['stamp_s'] == pytest.approx(t[-1])
    kept = tmp_path / 'state.json.refused'
    assert (kept.read_bytes() if kept.exists() else None) == before
    rig.assert_no_nan()


def test_state_file_that_is_a_directory_is_a_startup_error(ros_context, tmp_path):
    from rclpy.parameter import Parameter

    from bev_energy_model.nodes.common import StartupError
    from bev_energy_model.nodes.ekf_node import EkfNode

    with pytest.raises(StartupError, match='directory'):
        EkfNode(
            'ekf',
            context=ros_context,
            parameter_overrides=[Parameter('state_file', value=str(tmp_path))],
        )


# --- resume -----------------------------------------------------------------------------------


def test_restart_drops_what_the_state_holds_and_continues_the_run(rig, tmp_path):
    """state_resume continue: a second node fed the same stream from its start (a replay
    restarted) drops every measurement up to the saved stamp and goes on as if never stopped."""
    path = tmp_path / 'state.json'
    veh = load_vehicle(TUM)
    t, v, i, temp = _drive(veh, n=600)
    ref = SocEkf(veh, config_for_vehicle(veh), soc0=None)
    full = [ref.step(0.1 if k else 0.0, i[k], v[k], True, temp[k]).soc for k in range(len(t))]
    a, pub = _ekf_rig(rig, vehicle=TUM, state_file=str(path), state_save_period_s=10.0)
    _play(rig, a, pub, t[:350], v[:350], i[:350], temp[:350])
    saved = json.loads(path.read_text())['payload']['stamp_s']
    # saved at the first step and every 10 s of stamp time after it: the last at t[300]
    assert a.state_saves == 4 and saved == pytest.approx(t[300])
    _retire(rig, a)  # gone without a final save: as after SIGKILL
    n_before = len(rig.got['soc_estimate'])
    b, pub = _ekf_rig(rig, vehicle=TUM, state_file=str(path), state_save_period_s=10.0)
    assert b.state_status.startswith('loaded')
    _play(rig, b, pub, t, v, i, temp)  # the whole stream again
    k0 = int(np.searchsorted(t, saved, side='right'))
    assert b.skipped_before_state == k0
    est = rig.got['soc_estimate'][n_before:]
    assert len(est) == len(t) - k0 and est[0].header.stamp == s_to_stamp(t[k0])
    assert b.state_status.startswith('resumed') and b.events['rest_reading'] == 0
    diff = max(abs(e.soc - full[k0 + j]) for j, e in enumerate(est))
    assert diff < 1e-3, diff  # 0.1 point; the bound is 0.5


def test_new_drive_after_a_rest_and_a_drive_overlapping_in_time(rig, tmp_path):
    """state_resume new_drive (bev run / replay): after 2 h the first voltage is an at-rest
    reading; a log that starts before the saved stamp counts as no rest and says so."""
    path = tmp_path / 'state.json'
    veh = load_vehicle(TUM)
    t, v, i, temp = _drive(veh, n=200)
    a, pub = _ekf_rig(rig, vehicle=TUM, state_file=str(path), state_resume='new_drive')
    _play(rig, a, pub, t, v, i, temp)
    a.end_of_input()
    _retire(rig, a)
    end_soc = rig.got['soc_estimate'][-1].soc
    b, pub = _ekf_rig(rig, vehicle=TUM, state_file=str(path), state_resume='new_drive')
    t2 = t + 7200.0 + t[-1] - t[0]
    _play(rig, b, pub, t2[:30], v[:30], i[:30], temp[:30])
    assert b.resume_report.applied and b.resume_report.rest_s == pytest.approx(7200.0, abs=1)
    assert b.events['rest_reading'] + b.events['rest_cold_start'] == 1
    first = rig.got['soc_estimate'][len(t)]
    assert first.status == STATUS_REINITIALISED and abs(first.soc - end_soc) < 0.05
    b.end_of_input()
    _retire(rig, b)
    c, pub = _ekf_rig(rig, vehicle=TUM, state_file=str(path), state_resume='new_drive')
    _play(rig, c, pub, t2[:30] - 600.0, v[:30], i[:30], temp[:30])  # 10 min before the save
    assert c.resume_report.applied and c.resume_report.negative_rest
    assert c.skipped_before_state == 0 and 'overlapping' in c.state_status


# --- kill -9 of the node as a process ---------------------------------------------------------


def _exe():
    from ament_index_python.packages import get_package_prefix

    return Path(get_package_prefix('bev_energy_model')) / 'lib' / 'bev_energy_model' / 'ekf_node'


@pytest.mark.skipif(not TRIP.is_file(), reason=f'{TRIP} not found (../shared/data/tum_i3)')
def test_sigkill_mid_replay_then_restart_with_the_state_file(ros_context, tmp_path):
    """The EKF node as its own process over a real trip (TripA13, first 3000 samples), killed
    with SIGKILL mid-way; restarted with the state file while the trip is played again from its
    start: it drops what the state holds and ends within 0.5 points of an uninterrupted run."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import BatteryState
    from waiting import spin_until

    from bev_energy_model.core.tum import load_tum_trip
    from bev_energy_model.nodes.common import data_qos
    from bev_msgs.msg import SocEstimate

    tr = load_tum_trip(TRIP)
    n = 3000
    t = 1.5e9 + tr.time_s[:n]
    v, i, temp = tr.pack_voltage_v[:n], tr.pack_current_a[:n], tr.battery_temperature_c[:n]
    veh = load_vehicle(TUM)
    ref = SocEkf(veh, config_for_vehicle(veh), soc0=None)
    dt = np.r_[0.0, np.diff(t)]
    full = np.array([ref.step(dt[k], i[k], v[k], True, temp[k]).soc for k in range(n)])
    state = tmp_path / 'state.json'

    def cmd(name):
        return [
            str(_exe()),
            '--ros-args',
            '-r',
            f'__node:={name}',
            '-p',
            f'vehicle:={TUM}',
            '-p',
            f'state_file:={state}',
            '-p',
            'state_save_period_s:=5.0',
        ]

    probe = rclpy.create_node('kill_probe', context=ros_context)
    ex = SingleThreadedExecutor(context=ros_context)
    ex.add_node(probe)
    got = []
    probe.create_subscription(SocEstimate, 'soc_estimate', got.append, data_qos())
    pub = probe.create_publisher(BatteryState, 'pack/battery_state', data_qos())

    def start(name):
        """Start the node; wait until the graph shows its own endpoints (a SIGKILLed node's stay
        in the graph until their DDS lease runs out, so counts alone would lie)."""
        log = open(tmp_path / f'{name}.log', 'w')  # noqa: SIM115 - closed with the test dir
        p = subprocess.Popen(cmd(name), stdout=log, stderr=subprocess.STDOUT)
        log.close()

        def up():
            subs = probe.get_subscriptions_info_by_topic('/pack/battery_state')
            pubs = probe.get_publishers_info_by_topic('/soc_estimate')
            return any(x.node_name == name for x in subs) and any(
                x.node_name == name for x in pubs
            )

        assert spin_until(ex, up, 30.0), 'ekf_node did not come up'
        return p

    def play(first, upto, have):
        """Publish samples first..upto-1 in batches of 100, each once the node has answered
        the previous batch (``have()``: estimates so far; the reliable queue holds 1000)."""
        for k in range(first, upto):
            pub.publish(_meas(t[k], v[k], i[k], temp[k]))
            if k % 100 == 99:
                assert spin_until(ex, lambda k=k: have() >= k + 1 - first, 30.0), (k, have())

    base = f'ekf_kill_{os.getpid()}'
    proc = start(base + '_a')
    try:
        play(0, 1800, lambda: len(got))
        assert spin_until(ex, lambda: len(got) >= 1800, 30.0), len(got)
        assert state.is_file()
        os.kill(proc.pid, signal.SIGKILL)  # no shutdown, no final save
        proc.wait(timeout=10)
        saved = json.loads(state.read_text())['payload']['stamp_s']
        assert t[1749] <= saved <= t[1799]  # the last periodic save (every 5 s of stamp time)
        before = len(got)
        k0 = int(np.searchsorted(t, saved, side='right'))
        proc = start(base + '_b')
        # the trip again from its start: at once up to 100 samples past the saved stamp (the
        # queue keeps the last 1000: what it may overwrite is dropped by the node anyway), then
        # paced by the estimates of what comes after the saved stamp
        for k in range(k0 + 100):
            pub.publish(_meas(t[k], v[k], i[k], temp[k]))
        assert spin_until(ex, lambda: len(got) - before >= 100, 30.0)
        play(k0 + 100, n, lambda: len(got) - before - 100)
        assert spin_until(ex, lambda: len(got) - before >= n - k0, 60.0), (len(got), before)
        after = got[before:]
        assert len(after) == n - k0  # everything up to the saved stamp was dropped
        stamps = np.array([e.header.stamp.sec + 1e-9 * e.header.stamp.nanosec for e in after])
        assert np.allclose(stamps, t[k0:], atol=1e-6)
        diff = np.abs(np.array([e.soc for e in after]) - full[k0:])
        print(f'max |difference| after the restart: {diff.max() * 100:.5f} points')
        assert diff.max() < 0.005, diff.max()  # within 0.5 points
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
        ex.remove_node(probe)
        probe.destroy_node()
        ex.shutdown()
    # SIGINT: the node saved its state at shutdown, at the last stamp
    assert json.loads(state.read_text())['payload']['stamp_s'] == pytest.approx(t[-1])
