"""``bev route``: from-trip writes the plan of a logged drive (CSV or bag), show summarises it
and estimates the arrival from a SOC, profile writes a cycle the other commands read; bad input
is one error line and exit code 2."""

import argparse
import json

import _helpers  # noqa: F401
import pytest

from bev_energy_model.core.route import read_plan_csv


@pytest.fixture
def trip_csv(shared_data, tmp_path):
    src = shared_data / 'tum_i3' / 'TripB05.csv'
    if not src.is_file():
        pytest.skip('TUM trip B05 not available')
    lines = src.read_bytes().split(b'\n')
    p = tmp_path / 'TripB05.csv'
    p.write_bytes(b'\n'.join(lines[:5001]) + b'\n')  # 500 s, ~7 km
    return p


def _cmd(argv):
    from bev_energy_model.commands import route as cmd

    parser = argparse.ArgumentParser(prog='bev')
    cmd.register(parser.add_subparsers())
    try:
        args = parser.parse_args(['route', *argv])
    except SystemExit as exc:  # a bad option value: argparse's error (commands/argtypes.py)
        return exc.code
    return args.func(args)


def test_from_trip_show_and_profile(trip_csv, tmp_path, capsys):
    from bev_energy_model.core.forecast import TripData
    from bev_energy_model.core.tum import load_tum_trip

    out = tmp_path / 'r' / 'route.csv'
    assert _cmd(['from-trip', str(trip_csv), '--segment-m', '500', '--out', str(out)]) == 0
    assert 'segments' in capsys.readouterr().out
    plan = read_plan_csv(out)
    trip = load_tum_trip(trip_csv)
    td = TripData.from_tum(trip)
    assert plan.length_m == pytest.approx(td.distance_m[-1], rel=1e-6)
    assert plan.time_s == pytest.approx(td.time_s[-1], rel=1e-4)
    assert plan.segments[0].start_elevation_m == pytest.approx(trip.elevation_m[0])
    assert plan.plan_id.startswith('TripB05')
    # the rest after 40 %
    rest = tmp_path / 'rest.csv'
    assert _cmd(['from-trip', str(trip_csv), '--out', str(rest), '--from-fraction', '0.4']) == 0
    assert read_plan_csv(rest).length_m == pytest.approx(0.6 * plan.length_m, rel=0.01)
    capsys.readouterr()
    assert _cmd(['show', str(out), '--soc', '0.6', '--json']) == 0
    info = json.loads(capsys.readouterr().out)
    a = info['arrival']
    assert info['segments'] == len(plan) and a['status'] == 'ok'
    assert a['soc_at_arrival_lower'] < a['soc_at_arrival'] < a['soc_now'] == 0.6
    assert 0.99 < a['probability_arrival'] <= 1.0 and a['margin_m'] > 50000.0
    assert _cmd(['show', str(out), '--soc', '0.6']) == 0
    assert 'SOC on arrival' in capsys.readouterr().out
    cyc = tmp_path / 'cycle.csv'
    assert _cmd(['profile', str(out), '--out', str(cyc)]) == 0
    capsys.readouterr()
    from bev_energy_model.core import load_cycle

    c = load_cycle(cyc)
    assert c.distance_m == pytest.approx(plan.length_m, rel=0.01)


def test_from_trip_of_a_bag_equals_the_csv(trip_csv, tmp_path, capsys):
    pytest.importorskip('rclpy')
    from bev_energy_model.bag.tum_import import import_tum

    bag = tmp_path / 'bag'
    import_tum(trip_csv, bag)
    a, b = tmp_path / 'a.csv', tmp_path / 'b.csv'
    assert _cmd(['from-trip', str(trip_csv), '--out', str(a)]) == 0
    assert _cmd(['from-trip', str(bag), '--out', str(b)]) == 0
    pa, pb = read_plan_csv(a), read_plan_csv(b)
    assert len(pa) == len(pb)
    for x, y in zip(pa.segments, pb.segments):
        assert y.length_m == pytest.approx(x.length_m, abs=0.01)
        assert y.speed_mps == pytest.approx(x.speed_mps, rel=1e-3)
        assert y.stops == x.stops
        assert y.elevation_change_m == pytest.approx(x.elevation_change_m, abs=0.01)


@pytest.mark.parametrize(
    'argv,frag',
    [
        (['from-trip', 'nope.csv', '--out', 'x.csv'], 'no such file'),
        (['from-trip', '{trip}', '--out', 'x.csv', '--segment-m', '1'], '--segment-m'),
        (['from-trip', '{trip}', '--out', 'x.csv', '--from-fraction', '1.5'], '--from-fraction'),
        (['show', '{bad}'], ':2: length_m'),
        (['show', '{bad}', '--soc', '0.5'], ':2: length_m'),
        (['show', '{good}', '--soc', '1.5'], '--soc'),
        (['show', '{good}', '--soc', '0.5', '--vehicle', 'nope'], 'nope'),
        (['profile', '{bad}', '--out', 'c.csv'], 'length_m'),
    ],
)
def test_errors_are_one_line(trip_csv, tmp_path, capsys, argv, frag):
    bad = tmp_path / 'bad.csv'
    bad.write_text('length_m,speed_mps\n-5,10\n')
    good = tmp_path / 'good.csv'
    good.write_text('length_m,speed_mps,stops\n500,10,1\n800,20,0\n')
    argv = [x.format(trip=trip_csv, bad=bad, good=good) for x in argv]
    assert _cmd(argv) == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if 'error:' in ln]  # (argparse adds its usage)
    assert len(errors) == 1 and frag in errors[0] and 'Traceback' not in err, err
