"""Every numeric option of every bev command goes through one argparse type helper
(commands/argtypes.py): non-finite, out-of-range, '1_0' and non-ASCII digits are refused by
argparse, naming the option, exit 2, before anything runs (issue 18 item 14: `--timeout-s -5`
was accepted)."""

import argparse

import _helpers  # noqa: F401  (puts the package on sys.path)
import pytest

from bev_energy_model.cli import build_parser, main


def _options():
    """(command words, option, action) of every option of every (sub-)command."""
    out = []

    def walk(parser, words):
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for name, sub in a.choices.items():
                    walk(sub, words + [name])
            elif a.option_strings:
                out.append((words, a.option_strings[-1], a))

    walk(build_parser(), [])
    return out


NUMERIC = [(w, o, a) for w, o, a in _options() if a.type is not None]


def test_no_numeric_option_uses_plain_float_or_int():
    assert NUMERIC, 'no typed option found'
    bad = [(' '.join(w), o) for w, o, a in NUMERIC if a.type in (float, int)]
    assert not bad, f'use commands/argtypes.py for: {bad}'
    assert all(a.type.__name__ in ('number', 'integer') for _, _, a in NUMERIC)
    # the options the issue names are among them
    names = {(' '.join(w), o) for w, o, _ in NUMERIC}
    for want in [
        ('run', '--timeout-s'),
        ('replay', '--timeout-s'),
        ('run', '--rate-hz'),
        ('run', '--repeat'),
        ('simulate', '--rate-hz'),
        ('simulate', '--repeat'),
        ('simulate', '--soc0'),
        ('replay', '--rate'),
        ('import-tum', '--base-load-w'),
    ]:
        assert want in names, want


# the words each command needs besides the option (never reached: argparse refuses first)
_REQUIRED = {
    'run': ['--out', 'x'],
    'replay': ['bag', '--out', 'x'],
    'simulate': ['--vehicle', 'v', '--cycle', 'c', '--out', 'x'],
    'import-tum': ['trip.csv', '--out', 'x'],
    'forecast': ['trip.csv'],
    'route from-trip': ['trip.csv', '--out', 'x'],
    'route show': ['x.csv'],
    'route profile': ['x.csv', '--out', 'x'],
    'fleet run': ['trip.csv', '--out', 'x'],
    'fleet sweep': ['trip.csv', '--out', 'x', '--param', 'energy_model:c_rr:=0.01'],
}

BAD = [
    '-5',
    '0',
    'nan',
    'NaN',
    'inf',
    '-inf',
    '1e999',
    '1_0',
    '\u0661',
    '\uff15',
    '0x10',
    'abc',
    '',
    '1e',
    ' ',
]


@pytest.mark.parametrize('words,opt', [(w, o) for w, o, _ in NUMERIC], ids=lambda x: str(x))
def test_bad_values_are_refused_naming_the_option(words, opt, capsys):
    parser = build_parser()
    for value in BAD:
        argv = words + _REQUIRED.get(' '.join(words), []) + [f'{opt}={value}']
        try:
            parser.parse_args(argv)  # (parsing only: nothing runs)
            code = 0
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err
        if code == 0:  # only '0' may be valid (a soc0, a base load, run's rate: the file's own)
            assert value == '0', (words, opt, value)
            continue
        assert code == 2 and f'argument {opt}:' in err and 'Traceback' not in err, (
            words,
            opt,
            value,
            err,
        )
    if words == ['run'] and opt == '--rate-hz':
        assert parser.parse_args(argv[:-1] + ['--rate-hz=0']).rate_hz == 0.0


def test_timeout_minus_5_is_refused(capsys):
    """The case of the issue."""
    with pytest.raises(SystemExit) as ei:
        main(['run', '--out', 'x', '--timeout-s', '-5'])
    assert ei.value.code == 2
    assert 'argument --timeout-s: must be > 0 s, got -5' in capsys.readouterr().err


@pytest.mark.parametrize(
    'opt,value,want',
    [
        ('--timeout-s', '1e3', 1000.0),
        ('--timeout-s', '+2.5', 2.5),
        ('--rate-hz', '0', 0.0),
        ('--repeat', '3', 3),
    ],
)
def test_good_values_are_parsed(opt, value, want):
    args = build_parser().parse_args(['run', '--out', 'x', opt, value])
    assert getattr(args, opt.lstrip('-').replace('-', '_')) == want


def test_p_values_are_numbers_only_in_the_plain_form():
    """`-p x:=1_0`: YAML 1.1 (and Python's float()) read 10; ros2 param's YAML 1.2 reads the
    string - which the node then refuses for a number parameter (one error line)."""
    from bev_energy_model.pipeline.overrides import parse_overrides, parse_value, resolve_overrides

    assert parse_value('1_0') == '1_0' and parse_value('1:20') == '1:20'
    assert parse_value('8') == 8 and parse_value('1.5') == 1.5 and parse_value('true') is True
    o = resolve_overrides(
        parse_overrides(['energy_model:max_accel_mps2:=1_0', 'energy_model:max_speed_mps:=1e2']),
        ['energy_model'],
    )
    assert o['energy_model'] == {'max_accel_mps2': '1_0', 'max_speed_mps': 100.0}
    from bev_energy_model.nodes.model_node import PARAMS

    (p,) = [p for p in PARAMS if p.name == 'max_accel_mps2']
    assert 'must be of type float, got str' in p.check('1_0')
