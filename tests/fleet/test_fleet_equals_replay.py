"""The offline chain of ``bev fleet`` equals ``bev replay`` (the nodes through rclpy) on the same
drive and settings: a shared TUM trip imported with ``bev import-tum`` (cut to 4 min: calibration
windows, ranges waiting for the calibration delay), read as the bag and as the trip file, and a
``bev run`` bag (simulated pack, model-current fallback unused, calibration estimate).

Tolerance: exact (==) for every SOC estimate, its variance, every range estimate, every model
calibration and the model's energy totals.  Both paths compute in float64 from the same inputs:
the bag's BatteryState fields are float32 and both read those float32 values (the trip-file path
rounds voltage, current and temperature to float32 as the message would); everything the EKF and
the model compute from them and publish (SocEstimate, RangeEstimate, ModelCalibration,
EnergyTotals) is float64, so no rounding is in between.
"""

import shutil
import subprocess

import pytest

from bev_energy_model.bag.reader import BagReader

N_ROWS = 2400  # 4 min of the trip at 10 Hz


def _bev(*args):
    proc = subprocess.run(['bev', *map(str, args)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


def _msgs(bag, topic):
    rd = BagReader(bag)
    try:
        return [m.msg for m in rd.messages(topics=[topic], deserialize=True)]
    finally:
        rd.close()


def _offline(path, overrides=None):
    from bev_energy_model.bag.tum_import import replay_parameters
    from bev_energy_model.commands.fleet import STAGES, Resolver
    from bev_energy_model.commands.replay import recorded_parameters
    from bev_energy_model.core.chain import ChainSettings, run_chain
    from bev_energy_model.fleet.inputs import load_drive
    from bev_energy_model.pipeline.overrides import recorded_defaults

    rec = replay_parameters() if str(path).endswith('.csv') else recorded_parameters(str(path))
    merged, _ = recorded_defaults(rec, STAGES, overrides or {})
    settings, soc0_given = Resolver().settings(merged)
    drive, info = load_drive(str(path))
    if not soc0_given and info['soc_ref'] is not None:
        mv = dict(settings.model_values, soc0=round(info['soc_ref'], 6))
        settings = ChainSettings(mv, *[getattr(settings, k) for k in (
            'ekf_values', 'ekf_vehicle', 'ekf_config', 'range_config')])  # fmt: skip
    return run_chain(drive, settings, keep_ranges=True)


def _assert_equal(res, out_bag):
    est = _msgs(out_bag, '/soc_estimate')
    assert len(est) == len(res.est_soc) > 100
    assert [m.soc for m in est] == res.est_soc.tolist()
    assert [m.soc_variance for m in est] == res.est_var.tolist()
    rng = _msgs(out_bag, '/range_estimate')
    assert len(rng) == len(res.range_series) > 10
    for m, (_tag, r) in zip(rng, res.range_series):
        assert m.range_m == r.range_m and m.range_lower_m == r.range_lower_m
        assert m.consumption_wh_per_km == r.consumption_wh_per_km
        assert m.consumption_source == r.consumption_source
    cal = _msgs(out_bag, '/model_calibration')
    assert len(cal) == len(res.window_series) > 3
    for m, w in zip(cal, res.window_series):
        assert m.consumption_wh_per_km == w.consumption_wh_per_km
        f = w.calibration.msg_fields()
        for k in ('rolling_factor', 'aero_factor', 'mass_factor', 'aux_offset_w'):
            assert getattr(m, k) == f[k]
    tot = _msgs(out_bag, '/energy_totals')[-1]
    assert tot.battery_energy_wh == res.last_row.battery_energy_wh
    assert tot.distance_m == res.last_row.distance_m


@pytest.fixture(scope='module')
def imported(shared_data, tmp_path_factory):
    d = tmp_path_factory.mktemp('trip')
    src = shared_data / 'tum_i3'
    shutil.copy(src / 'Overview.csv', d / 'Overview.csv')
    lines = (src / 'TripA03.csv').read_bytes().split(b'\n')
    (d / 'TripA03.csv').write_bytes(b'\n'.join(lines[: N_ROWS + 1]) + b'\n')
    bag = d / 'bag'
    _bev('import-tum', d / 'TripA03.csv', '--out', bag)
    out = d / 'replayed'
    _bev('replay', bag, '--out', out)
    return d / 'TripA03.csv', bag, out


def test_imported_trip_offline_equals_replay(imported):
    csv, bag, out = imported
    _assert_equal(_offline(bag), out)


def test_trip_file_offline_equals_replay_of_its_import(imported):
    csv, bag, out = imported
    _assert_equal(_offline(csv), out)


def test_bev_run_bag_offline_equals_replay(tmp_path):
    bag = tmp_path / 'run'
    _bev('run', '--cycle', 'udds', '--out', bag, '-p', 'cycle_player:rate_hz:=2.0',
         '-p', 'soc_ekf:range_every_n:=5', '-p', 'pack_sim:seed:=4')  # fmt: skip
    out = tmp_path / 'replayed'
    _bev('replay', bag, '--out', out)
    res = _offline(bag)
    _assert_equal(res, out)
    assert res.model_current_steps == 0
