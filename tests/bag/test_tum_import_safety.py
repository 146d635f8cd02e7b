"""bev import-tum never invents a measurement (issue 18 items 8, 9, 14; issue 15's importer part).

The reference is the trip file read independently (Python's csv module on the raw cells) and the
bag read by rosbags: every published value is the value of its cell, an empty cell publishes
nothing (counted, reported), an empty speed / voltage / current column is refused, the current's
sign is checked against the drive, the same trip re-saved as UTF-8 (with or without BOM) or
UTF-16 or with sloppy header cells imports the same messages, and --start-time stamps the bag
in absolute time."""

import csv
import io
import math
from pathlib import Path
import shutil

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
import pytest

pytest.importorskip('rosbags')

from bev_energy_model.bag.tum_import import import_tum  # noqa: E402
from bev_energy_model.cli import main as bev  # noqa: E402

ROWS = 600  # 60 s of TripA01: 12 s of acceleration, enough for the sign check
_OVERVIEW = []


@pytest.fixture(scope='module')
def trip_lines(shared_data):
    src = shared_data / 'tum_i3' / 'TripA01.csv'
    if not src.is_file():
        pytest.skip('TUM trip A01 not available')
    _OVERVIEW[:] = [shared_data / 'tum_i3' / 'Overview.csv']
    text = src.read_bytes().decode('iso-8859-1')
    return text.split('\r\n')[: ROWS + 1]


def _write(folder: Path, lines, name='TripA01.csv', encoding='iso-8859-1', overview=True):
    folder.mkdir(parents=True, exist_ok=True)
    p = folder / name
    data = ('\r\n'.join(lines) + '\r\n').encode(encoding)
    if encoding == 'utf-8-sig':
        assert data.startswith(b'\xef\xbb\xbf')
    p.write_bytes(data)
    if overview:
        shutil.copy(_OVERVIEW[0], folder)
    return p


def _cells(lines):
    """{header: [raw cell, ...]} of the file as csv reads it."""
    rows = list(csv.reader(io.StringIO('\n'.join(lines)), delimiter=';'))
    head = rows[0]
    return {h: [r[i] if i < len(r) else '' for r in rows[1:]] for i, h in enumerate(head)}


def _read(bag):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(bag)]) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, r.deserialize(raw, c.msgtype)))
    return out


def _import(path, out, **kw):
    return import_tum(path, out, **kw)


def _row_of(cells, res):
    """log time [ns] -> row index of the file (by its Time [s] column)."""
    import numpy as np

    times = np.array([float(x) for x in cells['Time [s]']])
    epoch = res.start_time_s - times[0]

    def row(t_ns):
        k = int(np.argmin(np.abs(times - (t_ns * 1e-9 - epoch))))
        assert abs(times[k] - (t_ns * 1e-9 - epoch)) < 1e-4
        return k

    return row


def _blank(lines, header, rows):
    head = lines[0].split(';')
    j = head.index(header)
    out = [lines[0]]
    for k, ln in enumerate(lines[1:]):
        c = ln.split(';')
        if k in rows:
            c[j] = ''
        out.append(';'.join(c))
    return out


# -- empty columns are refused ------------------------------------------------------------------
@pytest.mark.parametrize(
    'headers, words',
    [
        (['Battery Voltage [V]'], 'pack voltage'),
        (['Battery Current [A]'], 'pack current'),
        (['Velocity [km/h]'], 'speed'),
        (['Battery Voltage [V]', 'Battery Current [A]'], 'pack'),
    ],
)
def test_empty_column_is_refused(tmp_path, trip_lines, capsys, headers, words):
    lines = trip_lines
    for h in headers:
        lines = _blank(lines, h, range(ROWS))
    p = _write(tmp_path / 'd', lines)
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'b')])
    err = capsys.readouterr().err
    assert rc == 2 and err.count('\n') == 1 and words in err and 'no value' in err, err
    assert not (tmp_path / 'b').exists()


# -- empty cells: not published, counted, never forward-filled -----------------------------------
def test_empty_cells_publish_nothing_and_are_counted(tmp_path, trip_lines, capsys):
    blank_v = set(range(100, 160))
    blank_speed = {5, 6, 7, 300}
    blank_ac = set(range(400, 420))
    blank_temp = set(range(10, 20))
    lines = _blank(trip_lines, 'Battery Voltage [V]', blank_v)
    lines = _blank(lines, 'Velocity [km/h]', blank_speed)
    lines = _blank(lines, 'AirCon Power [kW]', blank_ac)
    lines = _blank(lines, 'Battery Temperature [°C]', blank_temp)
    p = _write(tmp_path / 'd', lines)
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'b')])
    out = capsys.readouterr().out
    assert rc == 0
    assert 'empty cells: ' in out and 'voltage 60' in out and 'speed_kmh 4' in out
    assert '(60 not published: value missing)' in out
    msgs = _read(tmp_path / 'b')
    cells = _cells(lines)
    row = _row_of(cells, _import(p, tmp_path / 'b', overwrite=True))
    bs = msgs['/battery/state']
    assert len(bs) == ROWS - len(blank_v)
    for t, m in bs:
        k = row(t)
        assert k not in blank_v
        assert m.voltage == pytest.approx(float(cells['Battery Voltage [V]'][k]), rel=1e-6)
        assert -m.current == pytest.approx(-float(cells['Battery Current [A]'][k]), rel=1e-6)
        if k in blank_temp:
            assert math.isnan(m.temperature)
    ds = msgs['/drive_sample']
    assert len(ds) == ROWS - len(blank_speed)
    assert [m.sequence for _, m in ds] == list(range(len(ds)))  # no false "lost" gap
    for t, m in ds:
        k = row(t)
        assert k not in blank_speed
        assert m.speed_mps == pytest.approx(float(cells['Velocity [km/h]'][k]) / 3.6)
        assert m.has_aux_power == (k not in blank_ac)
    assert len(msgs['/vehicle/hvac_power']) == ROWS - len(blank_ac)
    assert len(msgs['/battery/temperature']) == ROWS - len(blank_temp)


@given(
    blanks=st.dictionaries(
        st.sampled_from(['Battery Voltage [V]', 'Battery Current [A]', 'Velocity [km/h]']),
        st.sets(st.integers(0, 199), max_size=60),
        min_size=1,
    )
)
@settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_property_every_published_value_is_its_cell(tmp_path_factory, trip_lines, blanks):
    lines = trip_lines[:201]
    for h, rows in blanks.items():
        lines = _blank(lines, h, rows)
    d = tmp_path_factory.mktemp('prop')
    p = _write(d, lines, overview=False)
    cells = _cells(lines)
    try:
        res = _import(p, d / 'b')
    except ValueError as exc:
        assert 'no value' in str(exc) or 'current sign' in str(exc)
        return
    msgs = _read(d / 'b')
    row = _row_of(cells, res)
    for t, m in msgs.get('/battery/state', []):
        k = row(t)
        assert cells['Battery Voltage [V]'][k] != '' and cells['Battery Current [A]'][k] != ''
        assert m.voltage == pytest.approx(float(cells['Battery Voltage [V]'][k]), rel=1e-6)
    for t, m in msgs.get('/drive_sample', []):
        k = row(t)
        assert cells['Velocity [km/h]'][k] != ''
        assert m.speed_mps == pytest.approx(float(cells['Velocity [km/h]'][k]) / 3.6)
    v_ok = sum(
        1
        for k in range(200)
        if cells['Battery Voltage [V]'][k] != '' and cells['Battery Current [A]'][k] != ''
    )
    assert len(msgs.get('/battery/state', [])) == v_ok


# -- encodings and header variations: the same messages ---------------------------------------
def _payload(bag):
    return {t: [(lt, repr(m)) for lt, m in ms] for t, ms in _read(bag).items() if t != '/nothing'}


@pytest.mark.parametrize('encoding', ['utf-8', 'utf-8-sig', 'utf-16'])
def test_resaved_trip_imports_the_same_topics(tmp_path, trip_lines, encoding):
    ref = _write(tmp_path / 'iso', trip_lines)
    _import(ref, tmp_path / 'iso_bag')
    other = _write(tmp_path / encoding, trip_lines, encoding=encoding)
    res = _import(other, tmp_path / f'{encoding}_bag')
    assert res.encoding == {'utf-8-sig': 'utf-8 with BOM'}.get(encoding, encoding)
    a, b = _payload(tmp_path / 'iso_bag'), _payload(tmp_path / f'{encoding}_bag')
    assert set(a) == set(b) and '/battery/temperature' in b and '/vehicle/ambient_temperature' in b
    assert a == b


def test_sloppy_header_cells_map_to_the_same_columns(tmp_path, trip_lines, capsys):
    head = trip_lines[0].split(';')
    swaps = {
        'Velocity [km/h]': 'Velocity [km/h]]]',
        'Battery Voltage [V]': '  Battery  Voltage[V] ',
        'Battery Current [A]': 'battery current (A)',
        'Battery Temperature [°C]': 'Battery Temperature [Â°C]',  # UTF-8 read as Latin-1 once
        'SoC [%]': 'SoC [%)',
        'Ambient Temperature [°C]': 'Ambient Temperature',  # no unit: taken as the data set's
    }
    head = [swaps.get(h, h) for h in head]
    lines = [';'.join(head)] + trip_lines[1:]
    ref = _write(tmp_path / 'ref', trip_lines)
    _import(ref, tmp_path / 'ref_bag')
    p = _write(tmp_path / 'sloppy', lines)
    assert bev(['import-tum', str(p), '--out', str(tmp_path / 'sloppy_bag')]) == 0
    out = capsys.readouterr().out
    assert "speed_kmh    <- 'Velocity [km/h]]]' (column 2)" in out
    assert 'amb_temp' in out and 'no unit in the header' in out
    assert _payload(tmp_path / 'ref_bag') == _payload(tmp_path / 'sloppy_bag')


def test_speed_in_m_per_s_is_converted_and_an_unknown_unit_refused(tmp_path, trip_lines, capsys):
    head = trip_lines[0].split(';')
    j = head.index('Velocity [km/h]')
    head[j] = 'Velocity [m/s]'
    rows = []
    for ln in trip_lines[1:]:
        c = ln.split(';')
        c[j] = repr(float(c[j]) / 3.6)
        rows.append(';'.join(c))
    p = _write(tmp_path / 'ms', [';'.join(head)] + rows)
    res = _import(p, tmp_path / 'ms_bag')
    ref = _import(_write(tmp_path / 'ref', trip_lines), tmp_path / 'ref_bag')
    a = [m.speed_mps for _, m in _read(tmp_path / 'ms_bag')['/drive_sample']]
    b = [m.speed_mps for _, m in _read(tmp_path / 'ref_bag')['/drive_sample']]
    assert a == pytest.approx(b, rel=1e-12) and res.samples == ref.samples
    head[j] = 'Velocity [mph]'
    p = _write(tmp_path / 'mph', [';'.join(head)] + rows)
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'mph_bag')])
    err = capsys.readouterr().err
    assert rc == 2 and "unit 'mph'" in err


# -- the current sign --------------------------------------------------------------------------
def _flip_current(lines):
    head = lines[0].split(';')
    j = head.index('Battery Current [A]')
    out = [lines[0]]
    for ln in lines[1:]:
        c = ln.split(';')
        c[j] = repr(-float(c[j])) if c[j] else ''
        out.append(';'.join(c))
    return out


def test_flipped_current_is_refused_and_importable_when_said(tmp_path, trip_lines, capsys):
    p = _write(tmp_path / 'f', _flip_current(trip_lines))
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'b')])
    err = capsys.readouterr().err
    assert rc == 2 and 'current sign contradicts the drive' in err and '--current-sign' in err
    assert not (tmp_path / 'b').exists()
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'b'), '--current-sign', 'discharging'])
    assert rc == 0
    _import(_write(tmp_path / 'ref', trip_lines), tmp_path / 'ref_bag')
    a = [m.current for _, m in _read(tmp_path / 'b')['/battery/state']]
    b = [m.current for _, m in _read(tmp_path / 'ref_bag')['/battery/state']]
    assert a == b and sum(x < 0 for x in a) > len(a) / 2  # discharging while driving


def test_too_little_driving_to_check_the_sign_is_flagged(tmp_path, trip_lines, capsys):
    p = _write(tmp_path / 's', trip_lines[:31])  # 3 s
    assert bev(['import-tum', str(p), '--out', str(tmp_path / 'b')]) == 0
    assert 'flagged: current sign unchecked' in capsys.readouterr().out


# -- absolute time ---------------------------------------------------------------------------
@pytest.mark.parametrize(
    'arg, epoch, words',
    [
        (None, 1561461674, 'Overview.csv Date 2019-06-25_13-21-14 (Europe/Berlin)'),
        ('2019-06-25T13:21:14', 1561461674, 'Europe/Berlin'),
        ('2019-06-25_13-21-14', 1561461674, 'Europe/Berlin'),
        ('2019-06-25T13:21:14Z', 1561468874, '--start-time 2019-06-25T13:21:14Z'),
        ('2019-12-07T17:49:35+01:00', 1575737375, '+01:00'),
        ('1561461674.5', 1561461674.5, 'epoch seconds'),
    ],
)
def test_start_time(tmp_path, trip_lines, capsys, arg, epoch, words):
    p = _write(tmp_path / 'd', trip_lines[:101])
    argv = ['import-tum', str(p), '--out', str(tmp_path / 'b')]
    assert bev(argv + (['--start-time', arg] if arg else [])) == 0
    out = capsys.readouterr().out
    assert words in out
    first = _read(tmp_path / 'b')['/drive_sample'][0][0]
    assert first == round((epoch + float(trip_lines[1].split(';')[0])) * 1e9)


def test_start_time_errors_and_the_unknown_start(tmp_path, trip_lines, capsys):
    p = _write(tmp_path / 'd', trip_lines[:101], overview=False)
    rc = bev(['import-tum', str(p), '--out', str(tmp_path / 'b'), '--start-time', 'yesterday'])
    assert rc == 2 and 'not a time' in capsys.readouterr().err
    assert bev(['import-tum', str(p), '--out', str(tmp_path / 'b')]) == 0
    assert 'NOT the real time' in capsys.readouterr().out


def test_overview_dates_written_with_underscores(tmp_path, trip_lines, capsys):
    """Four trips of the data set have Overview dates like 2019_12_08_09-38-26 (TripB03): they
    were stamped 2019-01-01 ('no Overview.csv date') before."""
    p = _write(tmp_path / 'd', trip_lines[:101], name='TripB03.csv')
    assert bev(['import-tum', str(p), '--out', str(tmp_path / 'b')]) == 0
    assert 'Overview.csv Date 2019_12_08_09-38-26 (Europe/Berlin)' in capsys.readouterr().out
    first = _read(tmp_path / 'b')['/drive_sample'][0][0]
    assert first == 1575794306 * 10**9  # 09:38:26 CET = 08:38:26 UTC


def test_empty_heater_power_column_falls_back_to_heater_v_times_i(tmp_path, shared_data):
    src = shared_data / 'tum_i3' / 'TripB02.csv'
    if not src.is_file():
        pytest.skip('TUM trip B02 not available')
    lines = src.read_bytes().decode('iso-8859-1').split('\r\n')[:301]
    blanked = _blank(lines, 'Heating Power LIN [W]', range(300))
    p = _write(tmp_path / 'd', blanked, name='TripB02.csv')
    res = _import(p, tmp_path / 'b')
    assert res.withheld.get('/vehicle/hvac_power', 0) == 0
    cells = _cells(lines)
    row = _row_of(cells, res)
    for t, m in _read(tmp_path / 'b')['/vehicle/hvac_power']:
        k = row(t)
        v, i = float(cells['Heater Voltage [V]'][k]), float(cells['Heater Current [A]'][k])
        ac = float(cells['AirCon Power [kW]'][k]) * 1000.0
        assert m.data == pytest.approx(max(ac, 0.0) + max(v * i, 0.0))
    # all three heater columns empty: the heater is unknown, nothing is published as measured
    for h in ('Heater Voltage [V]', 'Heater Current [A]'):
        blanked = _blank(blanked, h, range(300))
    res = _import(_write(tmp_path / 'e', blanked, name='TripB02.csv'), tmp_path / 'b2')
    msgs = _read(tmp_path / 'b2')
    assert '/vehicle/hvac_power' not in msgs
    assert not any(m.has_aux_power for _, m in msgs['/drive_sample'])
    assert any('has_aux_power false on 300' in f for f in res.flags)


def test_decimal_commas_of_a_spreadsheet_resave(tmp_path, trip_lines):
    """A trip re-saved by a spreadsheet in a German locale (UTF-8, decimal commas, ';' kept)
    imports the same messages."""
    lines = [trip_lines[0]] + [ln.replace('.', ',') for ln in trip_lines[1:]]
    assert '391,4' in lines[1]
    _import(_write(tmp_path / 'ref', trip_lines), tmp_path / 'ref_bag')
    res = _import(_write(tmp_path / 'de', lines, encoding='utf-8'), tmp_path / 'de_bag')
    assert res.encoding == 'utf-8'
    assert _payload(tmp_path / 'ref_bag') == _payload(tmp_path / 'de_bag')


def test_berlin_time_without_a_tz_database_matches_zoneinfo(monkeypatch):
    import datetime as dt
    import sys

    from bev_energy_model.core.tum import berlin_epoch

    times = [dt.datetime(2019, 1, 1) + dt.timedelta(hours=7 * k + 0.5) for k in range(2600)]
    times = [t for t in times if not (t.month in (3, 10) and 24 < t.day and 1 <= t.hour <= 3)]
    ref = [berlin_epoch(t)[0] for t in times]
    monkeypatch.setitem(sys.modules, 'zoneinfo', None)  # import zoneinfo -> ImportError
    got = [berlin_epoch(t) for t in times]
    assert [g[0] for g in got] == ref and {g[1] for g in got} == {'UTC+1 (CET)', 'UTC+2 (CEST)'}


@pytest.mark.parametrize('cell', ['1_0', '\u0661\u0660', '0x1A', '1,5,0'])
def test_a_cell_that_is_not_a_plain_number_is_refused_by_line(tmp_path, trip_lines, cell):
    """'1_0' (Python's float() reads 10), Arabic-Indic digits (float() reads them too), hex:
    not numbers a logger writes - refused with file:line and the column, never read as one."""
    from bev_energy_model.core.tum import load_tum_trip

    lines = list(trip_lines)
    parts = lines[5].split(';')
    parts[1] = cell  # the speed cell of the 5th data row
    lines[5] = ';'.join(parts)
    p = _write(tmp_path, lines, encoding='utf-8')
    with pytest.raises(ValueError, match=r'TripA01\.csv:6: column .*cannot parse'):
        load_tum_trip(p)
