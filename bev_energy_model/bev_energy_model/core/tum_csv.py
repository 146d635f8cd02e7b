"""Reading a TUM BMW i3 trip file (see :mod:`.tum` for the data set and its conventions):
decoding (ISO-8859-1 as shipped, UTF-8 with or without BOM, UTF-16), header cells matched to
the data set's columns by name and unit (tolerant of stray brackets and spaces, units
converted), numbers parsed (a decimal comma where ``;`` separates the cells), every bad cell
reported as file:line.  :func:`.tum.load_tum_trip` builds the trip from what this returns."""

from __future__ import annotations

import io
from pathlib import Path
import re
from typing import Dict, List, Optional, Tuple

import numpy as np

from .inputs import parse_number

_ENCODING = 'iso-8859-1'  # as shipped; UTF-8 (with or without BOM) and UTF-16 are read too

# canonical key -> (the header of the data set, {unit: factor to that header's unit}).  A file's
# header cell is matched by its *name* (the text before the unit bracket, letters and digits only,
# case-insensitive: stray brackets, spaces or dots do not count) and its unit must be one of the
# listed spellings (a missing unit is taken as the data set's, and said so).
_COLUMNS: Dict[str, Tuple[str, Dict[str, float]]] = {
    'time': ('Time [s]', {'s': 1.0, 'ms': 1e-3}),
    'speed_kmh': ('Velocity [km/h]', {'km/h': 1.0, 'kmh': 1.0, 'kph': 1.0, 'm/s': 3.6}),
    'elevation': ('Elevation [m]', {'m': 1.0}),
    'torque': ('Motor Torque [Nm]', {'nm': 1.0}),
    'accel': ('Longitudinal Acceleration [m/s^2]', {'m/s^2': 1.0, 'm/s2': 1.0, 'm/s/s': 1.0}),
    'voltage': ('Battery Voltage [V]', {'v': 1.0, 'mv': 1e-3}),
    'current': ('Battery Current [A]', {'a': 1.0, 'ma': 1e-3}),
    'batt_temp': ('Battery Temperature [°C]', {'c': 1.0}),
    'soc': ('SoC [%]', {'%': 1.0}),
    'dsoc': ('displayed SoC [%]', {'%': 1.0}),
    'heat_can': ('Heating Power CAN [kW]', {'kw': 1.0, 'w': 1e-3}),
    'heat_lin': ('Heating Power LIN [W]', {'w': 1.0, 'kw': 1e3}),
    'heat_req': ('Requested Heating Power [W]', {'w': 1.0, 'kw': 1e3}),
    'aircon': ('AirCon Power [kW]', {'kw': 1.0, 'w': 1e-3}),
    'heater_v': ('Heater Voltage [V]', {'v': 1.0}),
    'heater_i': ('Heater Current [A]', {'a': 1.0}),
    'amb_temp': ('Ambient Temperature [°C]', {'c': 1.0}),
}
_REQUIRED = ('time', 'speed_kmh', 'elevation', 'voltage', 'current')
#: required columns that must hold at least one value (what a trip cannot do without)
_NEEDED = {'speed_kmh': 'speed', 'voltage': 'pack voltage', 'current': 'pack current'}


def _name_key(cell: str) -> str:
    """The name part of a header cell (before its unit bracket), letters and digits only,
    lower case: 'Velocity [km/h]]]', ' velocity[km/h]' and 'VELOCITY (km/h)' all give
    'velocity'; 'max. SoC [%)' gives 'maxsoc'."""
    cut = min((i for i in (cell.find('['), cell.find('(')) if i >= 0), default=len(cell))
    return ''.join(ch for ch in cell[:cut].lower() if ch.isascii() and ch.isalnum())


def _unit_key(cell: str) -> Optional[str]:
    """The unit of a header cell ('km/h', 'c' for any spelling of degC, '%'...), None when the
    cell has no bracket."""
    cut = min((i for i in (cell.find('['), cell.find('(')) if i >= 0), default=-1)
    if cut < 0:
        return None
    unit = ''.join(
        ch for ch in cell[cut:].lower() if ch.isascii() and ch not in '[]() \t'
    )  # '°' and its mojibake ('Â°') are not ASCII: '[°C]' -> 'c'
    return unit[3:] if unit.startswith('deg') else unit


def _decode(raw: bytes, path) -> Tuple[str, str]:
    """(text, encoding): a BOM decides (UTF-8, UTF-16); else UTF-8 when the bytes are valid
    UTF-8 (a trip re-saved by an editor), else ISO-8859-1 (the data set as shipped)."""
    try:
        if raw.startswith(b'\xef\xbb\xbf'):
            return raw[3:].decode('utf-8'), 'utf-8 with BOM'
        if raw.startswith((b'\xff\xfe', b'\xfe\xff')):
            return raw.decode('utf-16'), 'utf-16'
    except UnicodeDecodeError as exc:
        raise ValueError(
            f'{path}:1: not valid text in the encoding its BOM names ({exc})'
        ) from None
    try:
        return raw.decode('utf-8'), 'utf-8'
    except UnicodeDecodeError:
        return raw.decode(_ENCODING), _ENCODING


def _match_columns(path, header: List[str]) -> Tuple[Dict[str, int], Dict[str, float], Dict]:
    """(key -> column index, key -> unit factor, key -> description) for the known columns; the
    first of two cells with the same name wins (B files duplicate one)."""
    by_name: Dict[str, int] = {}
    for i, h in enumerate(header):
        by_name.setdefault(_name_key(h), i)
    index: Dict[str, int] = {}
    factor: Dict[str, float] = {}
    desc: Dict[str, str] = {}
    for key, (canon, units) in _COLUMNS.items():
        i = by_name.get(_name_key(canon))
        if i is None:
            continue
        unit = _unit_key(header[i])
        want = _unit_key(canon)
        note = ''
        if unit is None or unit == '':
            note = f' (no unit in the header: taken as {canon[canon.index("[") :]})'
            f = 1.0
        elif unit in units:
            f = units[unit]
            if f != 1.0:
                note = f' (unit {unit}: x{f:g} to {want})'
        else:
            raise ValueError(
                f'{path}:1: column {header[i]!r} (as {canon!r}) has unit {unit!r}, not one of '
                f'{", ".join(sorted(units))}'
            )
        index[key], factor[key] = i, f
        desc[key] = f'{header[i]!r} (column {i + 1}){note}'
    return index, factor, desc


_DECIMAL_COMMA = re.compile(r'^[+-]?[0-9]+,[0-9]+$', re.ASCII)


def _parse_float(cell: str) -> float:
    """A cell -> float; '' -> NaN (missing); a decimal comma ('391,4', a trip re-saved by a
    spreadsheet in a German locale: with ';' between cells a comma can only be that) is read
    as the decimal point."""
    cell = cell.strip()
    if cell == '':
        return float('nan')
    x = parse_number(cell)  # plain ASCII numbers only: not '1_0', not non-ASCII digits
    if x is not None:
        return x
    if _DECIMAL_COMMA.match(cell):
        return float(cell.replace(',', '.'))
    raise ValueError(cell)


def _read_table(path: Path):
    """Return (header list, {key: column index}, {column index: float array}, {key: unit
    factor}, {key: description}, encoding) for the needed columns."""
    try:
        raw = path.read_bytes()
    except OSError as exc:  # pragma: no cover - passes the OS message on
        raise ValueError(f'{path}: cannot read file: {exc}') from exc
    text, encoding = _decode(raw, path)
    lines = text.splitlines()
    if not lines or not lines[0].strip():
        raise ValueError(f'{path}:1: empty file or missing header line')
    header = [h.strip() for h in lines[0].split(';')]
    n_raw = len(header)
    while header and header[-1] == '':
        header.pop()  # trailing unnamed column (TripA11: ';' at the end, stray values)
    if len(header) < len(_REQUIRED):
        raise ValueError(f'{path}:1: header has {len(header)} field(s); not a TUM i3 trip file')

    index, factor, desc = _match_columns(path, header)
    missing = [_COLUMNS[k][0] for k in _REQUIRED if k not in index]
    if missing:
        raise ValueError(
            f'{path}:1: missing required column(s) {missing}; header = {header[:10]}...'
        )

    body = [ln for ln in lines[1:]]
    # drop trailing blank lines only
    while body and not body[-1].strip():
        body.pop()
    if not body:
        raise ValueError(f'{path}:2: no data rows')

    usecols = sorted(set(index.values()))
    ncol = len(header)
    data = None
    # fast path: C parser after turning empty cells into 'nan'
    try:
        fixed = []
        for ln in body:
            if ';;' in ln or ln.startswith(';') or ln.endswith(';'):
                ln = ';' + ln + ';'
                while ';;' in ln:
                    ln = ln.replace(';;', ';nan;')
                ln = ln[1:-1]
            fixed.append(ln)
        arr = np.loadtxt(
            io.StringIO('\n'.join(fixed)),
            delimiter=';',
            usecols=usecols,
            dtype=float,
            ndmin=2,
            comments=None,
        )
        if arr.shape[0] != len(body):
            raise ValueError('row count mismatch')
        # field-count check (loadtxt only needs usecols to exist)
        for ln in fixed:
            n = ln.count(';') + 1
            if n != ncol and n != n_raw:
                raise ValueError('field count')
        data = {c: arr[:, j] for j, c in enumerate(usecols)}
    except ValueError:
        data = None
    if data is None:
        data = _slow_parse(path, body, header, usecols, n_raw)
    return header, index, data, factor, desc, encoding


def _slow_parse(path: Path, body: List[str], header: List[str], usecols: List[int], n_raw: int):
    """Line-by-line parse that reports the first bad line precisely."""
    ncol = len(header)
    cols = {c: np.empty(len(body)) for c in usecols}
    for r, ln in enumerate(body):
        lineno = r + 2
        parts = ln.split(';')
        if len(parts) != ncol and len(parts) != n_raw:
            raise ValueError(
                f"{path}:{lineno}: expected {n_raw} ';'-separated fields, got {len(parts)}"
            )
        for c in usecols:
            try:
                cols[c][r] = _parse_float(parts[c])
            except ValueError:
                raise ValueError(
                    f'{path}:{lineno}: column {header[c]!r}: cannot parse {parts[c]!r} as a number'
                ) from None
    return cols
