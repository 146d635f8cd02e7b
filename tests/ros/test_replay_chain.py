"""``bev import-tum`` + ``bev replay`` as a user runs them (issue 15): an imported trip replayed
without parameters runs the TUM test car (EKF preset and calibration, the energy model at the test
mass), and ``bev replay A B --out DIR --state-file S`` carries the filter from one drive to the
next with the rest from the bags' absolute stamps - over TripB05 -> TripB06, whose Overview.csv
dates are spelled ``2019_12_09_...`` (cut to their first 2.5 minutes to keep the test short).
The estimates in the output bags equal the core filter's on the same samples."""

import json
from pathlib import Path
import shutil
import subprocess

import numpy as np
import pytest

from bev_energy_model.bag.reader import BagReader

TUM = 'tum_i3_battery_identified'
N_ROWS = 1500  # samples kept of each trip (10 Hz)


def _bev(*args):
    proc = subprocess.run(['bev', *map(str, args)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.fixture(scope='module')
def short_trips(shared_data, tmp_path_factory):
    """TripB05 and TripB06 cut to their first N_ROWS samples, beside a copy of Overview.csv."""
    src = shared_data / 'tum_i3'
    d = tmp_path_factory.mktemp('trips')
    shutil.copy(src / 'Overview.csv', d / 'Overview.csv')
    for name in ('TripB05', 'TripB06'):
        lines = (src / f'{name}.csv').read_bytes().split(b'\n')
        (d / f'{name}.csv').write_bytes(b'\n'.join(lines[: N_ROWS + 1]) + b'\n')
    return d


def _stamps_and_measurements(bag):
    rd = BagReader(bag)
    try:
        ms = [m.msg for m in rd.messages(topics=['/battery/state'], deserialize=True)]
    finally:
        rd.close()
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in ms])
    return (
        t,
        np.array([-m.current for m in ms]),
        np.array([m.voltage for m in ms]),
        np.array([m.temperature for m in ms]),
    )


def _estimates(bag):
    rd = BagReader(bag)
    try:
        return [m.msg for m in rd.messages(topics=['/soc_estimate'], deserialize=True)]
    finally:
        rd.close()


def test_imported_trips_replayed_in_a_chain_through_the_state_file(short_trips, tmp_path):
    from zoneinfo import ZoneInfo

    from bev_energy_model.core.ekf import SocEkf, config_for_vehicle
    from bev_energy_model.core.forecast import TUM_TEST_MASS_KG
    from bev_energy_model.core.tum import load_overview, parse_overview_date
    from bev_energy_model.core.vehicle import load_vehicle

    bags = {}
    for name in ('TripB05', 'TripB06'):
        bags[name] = tmp_path / 'in' / name
        out = _bev('import-tum', short_trips / f'{name}.csv', '--out', bags[name])
        date = load_overview(short_trips)[name]['Date']
        assert date.startswith('2019_12_')  # the spelling the old parser missed
        assert f'Overview.csv Date {date} (Europe/Berlin)' in out
        summary = json.loads((bags[name] / 'summary.json').read_text())
        start = parse_overview_date(date).replace(tzinfo=ZoneInfo('Europe/Berlin')).timestamp()
        t, *_ = _stamps_and_measurements(bags[name])
        assert t[0] == pytest.approx(start, abs=1e-3)  # absolute time from Overview.csv
        assert summary['parameters'] == {
            'energy_model': {'vehicle': TUM, 'mass_kg': TUM_TEST_MASS_KG},
            'soc_ekf': {'vehicle': TUM},
        }
    state = tmp_path / 'state.json'
    out = tmp_path / 'out'
    log = _bev('replay', bags['TripB05'], bags['TripB06'], '--out', out, '--state-file', state)
    assert '[1/2]' in log and '[2/2]' in log
    s5 = json.loads((out / 'TripB05' / 'summary.json').read_text())
    s6 = json.loads((out / 'TripB06' / 'summary.json').read_text())
    for s in (s5, s6):  # the defaults the imported bags carry reached the nodes
        assert s['ekf_calibration'] == TUM
        assert s['parameters']['soc_ekf']['vehicle'] == TUM
        assert s['parameters']['energy_model']['mass_kg'] == TUM_TEST_MASS_KG
    assert s5['ekf_state_status'].startswith('missing') and s5['ekf_events'] == {'cold_start': 1}
    assert s6['ekf_state_status'].startswith('resumed')
    t5, i5, v5, T5 = _stamps_and_measurements(bags['TripB05'])
    t6, i6, v6, T6 = _stamps_and_measurements(bags['TripB06'])
    rest = t6[0] - t5[-1]
    starts = {
        n: parse_overview_date(load_overview(short_trips)[n]['Date'])
        for n in ('TripB05', 'TripB06')
    }
    # B05 at 07:58:11 plus its 150 s here, B06 at 18:16:14 the same day: 10 h 15 min 33 s
    gap = (starts['TripB06'] - starts['TripB05']).total_seconds() - (t5[-1] - t5[0])
    assert rest == pytest.approx(gap, abs=1e-3) and 10 * 3600 < rest < 10.5 * 3600
    assert s6['ekf_state_rest_s'] == pytest.approx(rest, abs=1e-3)
    assert json.loads(state.read_text())['payload']['stamp_s'] == pytest.approx(t6[-1])
    # the core filter on the same samples, carried over by export_state / resume
    veh = load_vehicle(TUM)
    cfg = config_for_vehicle(veh)
    ekf = SocEkf(veh, cfg, soc0=None)
    ref5 = [
        ekf.step(d, i, v, True, T).soc for d, i, v, T in zip(np.r_[0, np.diff(t5)], i5, v5, T5)
    ]
    saved = ekf.export_state(t5[-1])
    ekf = SocEkf(veh, cfg, soc0=None)
    assert ekf.resume(saved, t6[0], T6[0]).applied
    ref6 = [
        ekf.step(d, i, v, True, T).soc for d, i, v, T in zip(np.r_[0, np.diff(t6)], i6, v6, T6)
    ]
    for name, ref in (('TripB05', ref5), ('TripB06', ref6)):
        est = _estimates(out / name)
        assert len(est) == len(ref)
        assert max(abs(e.soc - r) for e, r in zip(est, ref)) < 1e-9, name
    # the second drive starts with the at-rest reading after the 10-h rest (reported)
    assert _estimates(out / 'TripB06')[0].status == 3  # STATUS_REINITIALISED
    assert sum(s6['ekf_events'].values()) == 1
    assert set(s6['ekf_events']) <= {'rest_reading', 'rest_cold_start'}


def test_replay_of_several_bags_refuses_colliding_outputs(tmp_path):
    a = tmp_path / 'x' / 'trip'
    b = tmp_path / 'y' / 'trip'
    for p in (a, b):
        p.mkdir(parents=True)
    proc = subprocess.run(
        ['bev', 'replay', str(a), str(b), '--out', str(tmp_path / 'o')],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and 'named trip' in proc.stderr, proc.stderr
    assert not (tmp_path / 'o').exists()
    bad = subprocess.run(
        ['bev', 'replay', str(a), '--out', str(tmp_path / 'o2'), '--state-file', str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and 'directory' in bad.stderr, bad.stderr


def test_output_bags_are_named_after_the_inputs(tmp_path):
    """bag_name: a folder's name, a .mcap file's stem."""
    from bev_energy_model.commands.replay import bag_name

    f = tmp_path / 'drive.mcap'
    f.write_bytes(b'')
    assert bag_name(f) == 'drive' and bag_name(tmp_path / 'b1') == 'b1'
    assert Path(bag_name(str(tmp_path) + '/')).name == tmp_path.name
