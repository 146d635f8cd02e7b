import json
import subprocess
import sys

import _helpers
import pytest

from bev_energy_model.commands import simulate as simcmd


def test_core_import_does_not_load_ros():
    code = (
        'import sys\n'
        'import bev_energy_model.core as c\n'
        'import bev_energy_model.commands.simulate\n'
        'import bev_energy_model.bag\n'
        'import bev_energy_model.pipeline.overrides\n'
        'import bev_energy_model.pipeline.registry\n'
        "bad = [m for m in sys.modules if m == 'rclpy' or m.startswith('rclpy.') "
        "or m.split('.')[0].endswith('_msgs')]\n"
        "print(','.join(bad))\n"
        'sys.exit(1 if bad else 0)\n'
    )
    env_path = str(_helpers.PKG_ROOT)
    r = subprocess.run(
        [sys.executable, '-c', code],
        capture_output=True,
        text=True,
        env={'PYTHONPATH': env_path, 'PATH': '/usr/bin:/bin'},
    )
    assert r.returncode == 0, (r.stdout, r.stderr)


def _run(argv):
    import argparse

    parser = argparse.ArgumentParser(prog='bev')
    sub = parser.add_subparsers(dest='command')
    simcmd.register(sub)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # an option argparse refused (commands/argtypes.py)
        return exc.code
    return args.func(args)


def test_simulate_command_writes_outputs(tmp_path, capsys):
    out = tmp_path / 'out'
    rc = _run(
        [
            'simulate',
            '--vehicle',
            'bmw_i3_2014_epa',
            '--cycle',
            'udds',
            '--rate-hz',
            '2',
            '--repeat',
            '2',
            '--soc0',
            '0.8',
            '--out',
            str(out),
        ]
    )
    assert rc == 0
    summ = json.loads((out / 'summary.json').read_text())
    for k in (
        'distance_km',
        'battery_energy_wh',
        'wh_per_km',
        'regen_wh',
        'losses_wh',
        'soc_start',
        'soc_end',
        'limit_events',
    ):
        assert k in summ
    assert summ['soc_start'] == 0.8 and summ['distance_km'] == pytest.approx(2 * 11.99, abs=0.02)
    lines = (out / 'timeseries.csv').read_text().splitlines()
    header = lines[0].split(',')
    assert header[0] == 'time_s' and 'battery_power_w' in header and 'soc' in header
    assert len(lines) == 1 + 2 * 2739
    assert 'Wh/km' in capsys.readouterr().out


@pytest.mark.parametrize(
    'argv,frag',
    [
        (['--vehicle', 'no_such_car', '--cycle', 'udds'], 'unknown vehicle preset'),
        (['--vehicle', 'bmw_i3_2014', '--cycle', 'nedc'], 'unknown drive cycle'),
        (['--vehicle', 'bmw_i3_2014', '--cycle', 'udds', '--soc0', '85'], '--soc0'),
    ],
)
def test_simulate_command_bad_inputs(tmp_path, capsys, argv, frag):
    rc = _run(['simulate', *argv, '--out', str(tmp_path / 'o')])
    assert rc == 2
    err = capsys.readouterr().err
    errors = [ln for ln in err.splitlines() if 'error:' in ln]  # (argparse adds its usage)
    assert len(errors) == 1 and frag in errors[0] and 'Traceback' not in err, err


def test_simulate_command_bad_csv(tmp_path, capsys):
    p = tmp_path / 'bad.csv'
    p.write_text('time_s,speed_mps\n0,0\n1,2\n1,3\n')
    rc = _run(
        ['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', str(p), '--out', str(tmp_path / 'o')]
    )
    assert rc == 2
    err = capsys.readouterr().err
    assert str(p) in err and 'line 4' in err
