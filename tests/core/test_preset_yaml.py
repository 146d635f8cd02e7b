"""Preset YAML from outside (core/safe_yaml.py, core/vehicle.py; issue 18 items 13 and 14): an
alias bomb is refused before it is built (the loader took 65 s and 6 GB, then a MemoryError whose
message printed the expanded value), a duplicate key is refused with both lines (PyYAML keeps the
last), YAML 1.2 numbers are numbers (``mass_kg: 1e3`` failed as "got str"), ``1_0`` and non-ASCII
digits are not, a directory or FIFO is named as such and never blocks."""

import os
import threading
import time
import tracemalloc

import _helpers  # noqa: F401  (puts the package on sys.path)
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from bev_energy_model.core import PresetError, load_vehicle, safe_yaml

PROPS = settings(max_examples=100, deadline=None, derandomize=True, database=None)


def _preset(tmp_path, body, name='car.yaml'):
    p = tmp_path / name
    p.write_text('extends: bmw_i3_2014\n' + body, encoding='utf-8')
    return p


def _bomb(levels=9, width=10):
    lines = ['a0: &a0 [' + ', '.join(['"lol"'] * width) + ']']
    for i in range(1, levels):
        lines.append(f'a{i}: &a{i} [' + ', '.join([f'*a{i - 1}'] * width) + ']')
    return '\n'.join(lines) + '\n'


@pytest.mark.parametrize('where', ['top', 'mass_kg', 'table'])
def test_alias_bomb_is_refused_fast_small_and_quietly(tmp_path, where):
    body = {
        'top': _bomb(),
        'mass_kg': _bomb() + f'mass_kg: *a{8}\n',
        'table': 'ocv_table:\n  soc: [0, 1]\n  voltage_v: &v ['
        + ', '.join(['300'] * 10)
        + ']\n'
        + ''.join(
            f'x{i}: &v{i} [' + ', '.join([f'*v{i - 1}' if i else '*v'] * 10) + ']\n'
            for i in range(7)
        ),
    }[where]
    p = _preset(tmp_path, body)
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(PresetError) as ei:
            load_vehicle(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    msg = str(ei.value)
    assert time.monotonic() - t0 < 5.0 and peak < 50e6, (time.monotonic() - t0, peak)
    assert msg.startswith(f'{p}: line ') and 'expands to more than' in msg, msg
    assert len(msg) < 400 and 'lol' not in msg and '\n' not in msg


def test_recursive_alias_and_deep_nesting(tmp_path):
    p = _preset(tmp_path, 'mass_kg: &m [1, *m]\n')
    with pytest.raises(PresetError, match='recursive alias|not valid YAML'):
        load_vehicle(p)
    q = _preset(tmp_path, 'mass_kg: ' + '[' * 5000 + ']' * 5000 + '\n', 'deep.yaml')
    with pytest.raises(PresetError) as ei:
        load_vehicle(q)
    assert '\n' not in str(ei.value) and str(q) in str(ei.value)


def test_a_big_but_harmless_value_is_not_printed(tmp_path):
    p = _preset(tmp_path, 'mass_kg: [' + ', '.join(['1'] * 5000) + ']\n')
    with pytest.raises(PresetError) as ei:
        load_vehicle(p)
    msg = str(ei.value)
    assert "key 'mass_kg' must be a number" in msg and len(msg) < 300, msg
    q = _preset(tmp_path, 'mass_kg: "' + 'x' * 100000 + '"\n', 'long.yaml')
    with pytest.raises(PresetError) as ei:
        load_vehicle(q)
    assert len(str(ei.value)) < 400


def test_file_size_is_bounded_before_reading(tmp_path):
    from bev_energy_model.core.vehicle import MAX_PRESET_BYTES

    p = tmp_path / 'huge.yaml'
    with open(p, 'wb') as fh:
        fh.truncate(MAX_PRESET_BYTES + 1)
    with pytest.raises(PresetError, match='more than the 1,048,576 bytes'):
        load_vehicle(p)


@pytest.mark.parametrize(
    'body,line,other',
    [
        ('mass_kg: 1500\ngear_ratio: 9.7\nmass_kg: 1600\n', 4, 2),
        ('ocv_table:\n  soc: [0, 1]\n  soc: [0, 0.5]\n  voltage_v: [300, 400]\n', 4, 3),
        ('mass_kg: 1500\n"mass_kg": 1600\n', 3, 2),
    ],
)
def test_duplicate_key_is_refused_with_both_lines(tmp_path, body, line, other):
    p = _preset(tmp_path, body)
    with pytest.raises(PresetError) as ei:
        load_vehicle(p)
    msg = str(ei.value)
    assert (
        msg.startswith(f'{p}: line {line}: duplicate key')
        and f'line {other} and line {line}' in msg
    ), msg


@pytest.mark.parametrize(
    'text,value',
    [
        ('1e3', 1000.0),
        ('1E3', 1000.0),
        ('1.5e3', 1500.0),
        ('+1.5e+3', 1500.0),
        ('15e2', 1500.0),
        ('1500', 1500.0),
        ('1500.', 1500.0),
        ('01500', 1500.0),  # YAML 1.2: decimal (YAML 1.1 / PyYAML: octal 832)
    ],
)
def test_yaml_12_numbers_are_numbers(tmp_path, text, value):
    """Issue 18 item 14: 'mass_kg: 1e3' failed as "got str" (YAML 1.1 needs a point)."""
    assert load_vehicle(_preset(tmp_path, f'mass_kg: {text}\n')).mass_kg == value


@pytest.mark.parametrize(
    'text',
    [
        '1_500',
        '1:20',
        '\u0661\u0665\u0660\u0660',
        '\uff11\uff15\uff10\uff10',
        'yes',
        'on',
        '0b101',
        '1500kg',
    ],
)
def test_not_numbers_in_yaml_12(tmp_path, text):
    """'1_500' (YAML 1.1: 1500), '1:20' (sexagesimal 80), non-ASCII digits, yes/on (YAML 1.1
    booleans): not numbers; the error says what a number looks like."""
    p = _preset(tmp_path, f'mass_kg: {text}\n')
    with pytest.raises(PresetError) as ei:
        load_vehicle(p)
    msg = str(ei.value)
    assert msg.startswith(f'{p}: line 2: ') and "'mass_kg' must be a number" in msg, msg


@PROPS
@given(
    x=st.floats(200.0, 60000.0),
    style=st.sampled_from(['{!r}', '{:.6e}', '{:.4E}', '{:.3f}', '{:.0f}', '+{!r}']),
)
def test_any_plain_notation_reads_the_same_number(tmp_path_factory, x, style):
    text = style.format(x)
    p = _preset(tmp_path_factory.mktemp('p'), f'mass_kg: {text}\n')
    assert load_vehicle(p).mass_kg == float(text)


def test_directory_and_fifo_preset_paths(tmp_path):
    d = tmp_path / 'car.yaml'
    d.mkdir()
    with pytest.raises(PresetError, match='is a directory, not a vehicle preset file'):
        load_vehicle(d)
    f = tmp_path / 'pipe.yaml'
    os.mkfifo(f)
    out = {}

    def load():
        try:
            load_vehicle(f)
        except PresetError as exc:
            out['err'] = str(exc)

    th = threading.Thread(target=load, daemon=True)
    th.start()
    th.join(10.0)
    assert not th.is_alive(), 'load_vehicle blocked on a FIFO'
    assert 'is a FIFO (named pipe), not a vehicle preset file' in out['err']
    # through extends, too
    q = tmp_path / 'child.yaml'
    q.write_text(f'extends: {f}\n')
    with pytest.raises(PresetError, match='FIFO'):
        load_vehicle(q)


def test_parse_keeps_yaml_11_for_other_files():
    data, lines = safe_yaml.parse('a: 1_0\nb: yes\n', yaml12=False)
    assert data == {'a': 10, 'b': True} and lines == {'a': 1, 'b': 2}
    data, _ = safe_yaml.parse('a: 1_0\nb: yes\nc: 1e3\nd: .inf\ne: ~\nf: true\n')
    assert data == {'a': '1_0', 'b': 'yes', 'c': 1000.0, 'd': float('inf'), 'e': None, 'f': True}
