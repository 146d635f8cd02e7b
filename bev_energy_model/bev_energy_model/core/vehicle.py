"""The YAML preset loader: :func:`load_vehicle` -> :class:`VehicleParams` (defined, with
:class:`PresetError`, in :mod:`.vehicle_params`; both re-exported here).

Preset files are YAML mappings whose keys carry their SI unit in the name (``mass_kg``,
``motor_max_power_w``, ...).  Tables are nested mappings (see ``presets/bmw_i3_2014.yaml``,
which documents every key).  A preset may start with ``extends: <preset name or path>``:
the parent's keys are loaded first (recursively) and the child's top-level keys replace
them (a nested table is replaced as a whole, not merged).  A relative path in ``extends``
is resolved against the extending file's folder.

Validation raises :class:`PresetError` naming the file and the key: missing keys, unknown
keys, wrong types, out-of-range values (the ranges are wide but catch wrong units, e.g. a
mass of 1.2 in ``mass_kg`` or a speed in rpm in ``motor_max_speed_radps``), tables that are
not monotonic in SOC, efficiencies outside (0, 1].

Reading (``core/safe_yaml.py``): a path that is a directory or a FIFO is refused as such (never
opened), a file above :data:`MAX_PRESET_BYTES` (1 MiB) before it is read; the YAML document may
expand to at most ``safe_yaml.MAX_NODES`` values (an alias bomb is refused before any object is
built), a key named twice in one mapping is refused with both lines, and plain scalars are YAML
1.2's (``mass_kg: 1e3`` is the number 1000; ``1_000``, ``1:20`` and non-ASCII digits are not
numbers).  Error messages show at most 60 characters of a value.

Parsed once per content: :func:`load_vehicle` keeps the VehicleParams it built (the last
``_CACHE_SIZE`` presets), keyed by the resolved path of the file and the name it was given by,
with a content hash (SHA-256) of every file it read (the file and its ``extends`` chain).  The
next call re-reads and hashes those files (~50 us for a shipped preset; parsing and validating
it takes ~40-65 ms) and returns the *same* immutable object when none changed; a changed,
removed or unreadable file is parsed and validated again.  Errors are not cached.  (One
``bev run`` asks for the same preset about seven times: nodes, parameter checks, the range
estimator.)
"""

from __future__ import annotations

from collections import OrderedDict
import difflib
import hashlib
import math
import os
from pathlib import Path
import stat
import threading
from typing import Any, Dict, List, Optional, Tuple, Union

import yaml

from . import safe_yaml
from .files import kind_of, read_input_bytes
from .vehicle_params import PresetError, VehicleParams

__all__ = ['VehicleParams', 'PresetError', 'load_vehicle', 'list_presets', 'PRESET_DIR']

PRESET_DIR = Path(__file__).resolve().parent.parent / 'presets'

#: a preset file larger than this is refused before it is read [bytes] (the shipped ones are
#: 3-15 kB); its YAML may expand to at most safe_yaml.MAX_NODES values (aliases)
MAX_PRESET_BYTES = 1 << 20


# ----------------------------------------------------------------------------------------
# schema: yaml key -> (kind, lo, hi, unit, required)
#   kind 'float': real number in [lo, hi]; 'open01': in (0, 1]
_F = 'float'
_SCALARS: Dict[str, Tuple[str, float, float, str, bool]] = {
    'mass_kg': (_F, 200.0, 60000.0, 'kg', True),
    'wheel_radius_m': (_F, 0.1, 1.5, 'm', True),
    'frontal_area_m2': (_F, 0.3, 15.0, 'm^2', True),
    'drag_coefficient': (_F, 0.05, 2.0, '-', True),
    'rolling_resistance': (_F, 0.0, 0.05, '-', True),
    'air_density_kgpm3': (_F, 0.5, 1.6, 'kg/m^3', True),
    'gravity_mps2': (_F, 9.7, 9.9, 'm/s^2', False),
    'wheel_inertia_kgm2': (_F, 0.0, 50.0, 'kg m^2 per wheel', True),
    'road_load_a_n': (_F, 0.0, 5000.0, 'N', False),
    'road_load_b_npmps': (_F, -100.0, 500.0, 'N/(m/s)', False),
    'road_load_c_npmps2': (_F, 0.0, 10.0, 'N/(m/s)^2', False),
    'gear_ratio': (_F, 1.0, 40.0, '-', True),
    'gearbox_efficiency': ('open01', 0.0, 1.0, '-', True),
    'motor_inertia_kgm2': (_F, 0.0, 5.0, 'kg m^2', True),
    'motor_max_torque_nm': (_F, 1.0, 20000.0, 'N m', True),
    'motor_max_power_w': (_F, 1000.0, 2.0e6, 'W', True),
    'motor_max_speed_radps': (_F, 50.0, 5000.0, 'rad/s', True),
    'regen_max_torque_nm': (_F, 0.0, 20000.0, 'N m', True),
    'regen_max_power_w': (_F, 0.0, 2.0e6, 'W', True),
    'aux_power_w': (_F, 0.0, 20000.0, 'W', True),
    'capacity_ah': (_F, 1e-4, 2000.0, 'A h', True),
    'soc_initial': (_F, 0.0, 1.0, 'fraction', True),
    'soc_min': (_F, 0.0, 1.0, 'fraction', True),
    'soc_max': (_F, 0.0, 1.0, 'fraction', True),
    'rc_r1_ohm': (_F, 0.0, 10.0, 'ohm', True),
    'rc_c1_f': (_F, 1e-3, 1e8, 'F', False),
    'rc_tau_s': (_F, 1e-3, 1e5, 's', False),
    'max_discharge_current_a': (_F, 0.01, 5000.0, 'A', True),
    'max_charge_current_a': (_F, 0.0, 5000.0, 'A', True),
    'min_voltage_v': (_F, 1.0, 1500.0, 'V', True),
    'max_voltage_v': (_F, 1.0, 1500.0, 'V', True),
}
_STRINGS = {'name', 'description', 'extends'}
# nested tables: key -> {subkey: (lo, hi, unit, kind)}; kind 'axis' strictly increasing,
# 'mono' non-decreasing, 'any', 'eff' in (0, 1]
_TABLES: Dict[str, Dict[str, Tuple[float, float, str, str]]] = {
    'ocv_table': {'soc': (0.0, 1.0, 'fraction', 'axis'), 'voltage_v': (1.0, 1500.0, 'V', 'mono')},
    'r_discharge_table': {
        'soc': (0.0, 1.0, 'fraction', 'axis'),
        'resistance_ohm': (1e-6, 10.0, 'ohm', 'any'),
    },
    'r_charge_table': {
        'soc': (0.0, 1.0, 'fraction', 'axis'),
        'resistance_ohm': (1e-6, 10.0, 'ohm', 'any'),
    },
    'motor_efficiency_map': {
        'speed_radps': (0.0, 10000.0, 'rad/s', 'axis'),
        'torque_nm': (0.0, 20000.0, 'N m', 'axis'),
        'efficiency': (0.0, 1.0, '-', 'eff2d'),
    },
    'motor_efficiency_curve': {
        'power_fraction': (0.0, 1.0, '-', 'axis'),
        'efficiency': (0.0, 1.0, '-', 'eff'),
    },
    # optional: used by motor_loss_model: loss_map (else derived from the efficiency map)
    'motor_loss_map': {
        'speed_radps': (0.0, 10000.0, 'rad/s', 'axis'),
        'torque_nm': (0.0, 20000.0, 'N m', 'axis'),
        'loss_w': (0.0, 1.0e6, 'W', 'loss2d'),
    },
    # optional: regen power limit vs battery temperature
    'regen_power_limit_vs_temperature': {
        'temperature_c': (-60.0, 100.0, 'degC', 'axis'),
        'power_w': (0.0, 2.0e6, 'W', 'any'),
    },
}
_CHOICES = {
    'motor_efficiency_model': ('map', 'power_fraction'),
    'motor_loss_model': ('efficiency', 'loss_map'),
}
_KNOWN = set(_SCALARS) | _STRINGS | set(_TABLES) | set(_CHOICES)


def list_presets() -> List[str]:
    """Names of the presets shipped in ``bev_energy_model/presets``."""
    return sorted(p.stem for p in PRESET_DIR.glob('*.yaml'))


def _resolve(name_or_path: Union[str, Path], base: Optional[Path] = None) -> Path:
    s = str(name_or_path)
    p = Path(s)
    if p.suffix.lower() not in ('.yaml', '.yml') and '/' not in s and '\\' not in s:
        cand = PRESET_DIR / f'{s}.yaml'
        if cand.is_file():
            return cand
        raise PresetError(
            f"unknown vehicle preset '{s}' (shipped presets: "
            f'{", ".join(list_presets())}; or give a path to a .yaml file)'
        )
    if not p.is_absolute() and base is not None:
        p = base / p
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise PresetError(f'{p}: vehicle preset file not found') from None
    except OSError as exc:
        raise PresetError(f'{p}: cannot read: {exc.strerror or exc}') from None
    if not stat.S_ISREG(st.st_mode):  # a directory, a FIFO (never opened: it would block) ...
        raise PresetError(f'{p}: is {kind_of(st.st_mode)}, not a vehicle preset file')
    return p


def _yaml_error(path: Path, exc: Exception) -> PresetError:
    """One line naming the file and the line of a YAML syntax error."""
    mark = getattr(exc, 'problem_mark', None) or getattr(exc, 'context_mark', None)
    what = ' '.join(
        str(x) for x in (getattr(exc, 'context', None), getattr(exc, 'problem', None)) if x
    )
    where = f'{path}: line {mark.line + 1}' if mark is not None else f'{path}'
    return PresetError(f'{where}: not valid YAML ({what or type(exc).__name__})')


class _Doc(dict):
    """A preset file's mapping, with the line of each top-level key (``lines``)."""

    lines: Dict[Any, int] = {}


def _read_text(path: Path) -> str:
    """The text of a preset file (a regular file of at most MAX_PRESET_BYTES, UTF-8)."""
    return read_input_bytes(path, 'vehicle preset file', MAX_PRESET_BYTES, PresetError).decode(
        'utf-8'
    )


def _digest(text: str) -> bytes:
    return hashlib.sha256(text.encode('utf-8', 'surrogatepass')).digest()


def _read_yaml(path: Path, files: Optional[List[Tuple[Path, bytes]]] = None) -> Dict[str, Any]:
    """The mapping of one preset file; appends (resolved path, content digest) to ``files``."""
    try:
        text = _read_text(path)
        if files is not None:
            files.append((path.resolve(), _digest(text)))
        # bounded (size, alias expansion), duplicate keys refused, YAML 1.2 numbers (1e3)
        data, lines = safe_yaml.parse(text)
    except safe_yaml.YamlError as exc:
        where = f'{path}: line {exc.line}' if exc.line else f'{path}'
        raise PresetError(f'{where}: {exc}') from None
    except yaml.YAMLError as exc:
        raise _yaml_error(path, exc) from None
    except UnicodeDecodeError as exc:
        raise PresetError(f'{path}: not a text (UTF-8) file (byte {exc.start})') from None
    except OSError as exc:
        raise PresetError(f'{path}: cannot read: {exc}') from None
    except (ValueError, TypeError, RecursionError) as exc:  # e.g. a timestamp out of range
        raise PresetError(f'{path}: not valid YAML ({type(exc).__name__}: {exc})') from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise PresetError(f'{path}: a preset must be a YAML mapping of key: value')
    doc = _Doc(data)
    doc.lines = lines
    return doc


def _load_raw(
    path: Path, chain: Tuple[Path, ...] = (), files: Optional[List[Tuple[Path, bytes]]] = None
) -> Tuple[Dict[str, Any], Dict[str, Path]]:
    """Merged raw mapping and, per key, the file that set it (for error messages); the files
    read go to ``files`` (see :func:`_read_yaml`)."""
    rp = path.resolve()
    if rp in chain:
        raise PresetError(
            f"{path}: 'extends' forms a cycle: " + ' -> '.join(str(c) for c in chain + (rp,))
        )
    data = _read_yaml(path, files)
    merged: Dict[str, Any] = {}
    origin: Dict[str, Path] = {}
    if 'extends' in data:
        parent = data['extends']
        if not isinstance(parent, str):
            raise PresetError(f"{path}: key 'extends' must be a preset name or a path (string)")
        try:
            ppath = _resolve(parent, base=path.parent)
        except PresetError as exc:
            raise PresetError(f"{path}: key 'extends': {exc}") from None
        merged, origin = _load_raw(ppath, chain + (rp,), files)
        merged.pop('name', None)
        merged.pop('description', None)
    for k, v in data.items():
        if k == 'extends':
            continue
        merged[k] = v
        line = getattr(data, 'lines', {}).get(k)
        origin[k] = f'{path}: line {line}' if line else path  # where the key was set
    return merged, origin


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _short(v: Any, n: int = 60) -> str:
    """repr of a value for an error message, cut to ``n`` characters (a table or a string of
    any size must not flood the message)."""
    if isinstance(v, (list, dict)):
        return f'a {type(v).__name__} of {len(v)} items'
    r = repr(v)
    return r if len(r) <= n else r[: n - 3] + '...'


def _check_number(
    where: str, key: str, v: Any, lo: float, hi: float, unit: str, kind: str
) -> float:
    if not _is_num(v):
        hint = ''
        if isinstance(v, str):
            hint = (
                ' (a number in YAML 1.2 form: ASCII digits, optional sign, point and exponent, '
                'e.g. 1500, 1.5e3; no 1_000 or non-ASCII digits)'
            )
        raise PresetError(
            f"{where}: key '{key}' must be a number ({unit}), got {type(v).__name__} "
            f'{_short(v)}{hint}'
        )
    x = float(v)
    if not math.isfinite(x):
        raise PresetError(f"{where}: key '{key}' must be finite, got {_short(v)}")
    if kind in ('open01', 'eff', 'eff2d'):
        if not 0.0 < x <= 1.0:
            raise PresetError(
                f"{where}: key '{key}' = {_short(v)} must be an efficiency in (0, 1]"
            )
    elif not lo <= x <= hi:
        raise PresetError(
            f"{where}: key '{key}' = {_short(v)} is out of range [{lo:g}, {hi:g}] {unit} "
            f'(check the unit: the key name gives it)'
        )
    return x


def _check_list(
    where: str, key: str, v: Any, lo: float, hi: float, unit: str, kind: str
) -> List[float]:
    if not isinstance(v, list) or not v:
        raise PresetError(f"{where}: key '{key}' must be a non-empty list of numbers ({unit})")
    out = [_check_number(where, f'{key}[{i}]', x, lo, hi, unit, kind) for i, x in enumerate(v)]
    if kind == 'axis':
        for i in range(1, len(out)):
            if not out[i] > out[i - 1]:
                raise PresetError(
                    f"{where}: key '{key}' must be strictly increasing "
                    f'(element {i}: {out[i]:g} after {out[i - 1]:g})'
                )
    elif kind == 'mono':
        for i in range(1, len(out)):
            if out[i] < out[i - 1]:
                raise PresetError(
                    f"{where}: key '{key}' must be monotonic (non-decreasing) in SOC "
                    f'(element {i}: {out[i]:g} after {out[i - 1]:g})'
                )
    return out


def _check_table(where: str, key: str, v: Any) -> Dict[str, Any]:
    spec = _TABLES[key]
    if not isinstance(v, dict):
        raise PresetError(f"{where}: key '{key}' must be a mapping with keys {', '.join(spec)}")
    for sk in v:
        if sk not in spec:
            hint = difflib.get_close_matches(str(sk)[:100], list(spec), n=1)
            raise PresetError(
                f'{where}: unknown key {_short(f"{key}.{sk}")}'
                + (f" (did you mean '{key}.{hint[0]}'?)" if hint else '')
            )
    out: Dict[str, Any] = {}
    for sk, (lo, hi, unit, kind) in spec.items():
        if sk not in v:
            raise PresetError(f"{where}: missing key '{key}.{sk}'")
        full = f'{key}.{sk}'
        if kind in ('eff2d', 'loss2d'):
            rows = v[sk]
            if (
                not isinstance(rows, list)
                or not rows
                or not all(isinstance(r, list) for r in rows)
            ):
                raise PresetError(
                    f"{where}: key '{full}' must be a list of rows (lists of numbers)"
                )
            out[sk] = [
                _check_list(
                    where, f'{full}[{i}]', r, lo, hi, unit, 'eff' if kind == 'eff2d' else 'any'
                )
                for i, r in enumerate(rows)
            ]
        else:
            out[sk] = _check_list(where, full, v[sk], lo, hi, unit, kind)
    lens = {sk: len(out[sk]) for sk in out if spec[sk][3] not in ('eff2d', 'loss2d')}
    if key in ('motor_efficiency_map', 'motor_loss_map'):
        zk = 'efficiency' if key == 'motor_efficiency_map' else 'loss_w'
        eff = out[zk]
        if len(eff) != lens['speed_radps'] or any(len(r) != lens['torque_nm'] for r in eff):
            raise PresetError(
                f"{where}: key '{key}.{zk}' must have one row per speed "
                f'({lens["speed_radps"]}) and one column per torque ({lens["torque_nm"]})'
            )
    elif len(set(lens.values())) != 1:
        raise PresetError(
            f"{where}: the lists of key '{key}' must have equal lengths, got "
            + ', '.join(f'{k}={n}' for k, n in lens.items())
        )
    return out


def _validate(
    raw: Dict[str, Any], origin: Dict[str, Path], top: Path, default_name: str
) -> VehicleParams:
    def where(k: str) -> str:
        return str(origin.get(k, '<preset>'))

    for k in raw:
        if k not in _KNOWN:
            hint = difflib.get_close_matches(str(k)[:100], sorted(_KNOWN), n=1, cutoff=0.5)
            raise PresetError(
                f'{where(k)}: unknown key {_short(k)}'
                + (f" (did you mean '{hint[0]}'?)" if hint else '')
                + ' - keys carry their SI unit in the name'
            )
    vals: Dict[str, Any] = {}
    for k, (kind, lo, hi, unit, req) in _SCALARS.items():
        if k not in raw or raw[k] is None:
            if req:
                raise PresetError(
                    f"{where(k) if k in origin else top}: missing key '{k}' ({unit})"
                )
            vals[k] = None
            continue
        vals[k] = _check_number(where(k), k, raw[k], lo, hi, unit, kind)
    for k in ('name', 'description'):
        if k in raw and not isinstance(raw[k], str):
            raise PresetError(f"{where(k)}: key '{k}' must be a string")
    model = raw.get('motor_efficiency_model', 'map')
    if model not in _CHOICES['motor_efficiency_model']:
        raise PresetError(
            f"{where('motor_efficiency_model')}: key 'motor_efficiency_model' must be "
            f'one of {", ".join(_CHOICES["motor_efficiency_model"])}, got {_short(model)}'
        )
    loss_model = raw.get('motor_loss_model', 'efficiency')
    if loss_model not in _CHOICES['motor_loss_model']:
        raise PresetError(
            f"{where('motor_loss_model')}: key 'motor_loss_model' must be one of "
            f'{", ".join(_CHOICES["motor_loss_model"])}, got {_short(loss_model)}'
        )
    tabs: Dict[str, Any] = {}
    needed = ['ocv_table', 'r_discharge_table', 'r_charge_table']
    needed.append('motor_efficiency_map' if model == 'map' else 'motor_efficiency_curve')
    for k in _TABLES:
        if k in raw:
            tabs[k] = _check_table(where(k), k, raw[k])
        elif k in needed:
            raise PresetError(
                f"{top}: missing key '{k}'"
                + (
                    f' (needed by motor_efficiency_model: {model})'
                    if k.startswith('motor')
                    else ''
                )
            )
    # cross-key checks
    rl = [vals['road_load_a_n'], vals['road_load_b_npmps'], vals['road_load_c_npmps2']]
    if any(v is not None for v in rl) and any(v is None for v in rl):
        missing = [
            n
            for n, v in zip(('road_load_a_n', 'road_load_b_npmps', 'road_load_c_npmps2'), rl)
            if v is None
        ]
        raise PresetError(f"{top}: road load needs all of A, B, C: missing key '{missing[0]}'")
    if vals['gravity_mps2'] is None:
        vals['gravity_mps2'] = 9.80665
    if (vals['rc_c1_f'] is None) == (vals['rc_tau_s'] is None):
        raise PresetError(f"{top}: give exactly one of keys 'rc_c1_f' or 'rc_tau_s'")
    tau = vals['rc_tau_s'] if vals['rc_tau_s'] is not None else vals['rc_r1_ohm'] * vals['rc_c1_f']
    if vals['rc_r1_ohm'] > 0 and not tau > 0:
        raise PresetError(f'{top}: RC time constant must be > 0')
    if not vals['soc_min'] < vals['soc_max']:
        raise PresetError(
            f"{where('soc_max')}: key 'soc_max' ({vals['soc_max']}) must be > "
            f'soc_min ({vals["soc_min"]})'
        )
    if not vals['soc_min'] <= vals['soc_initial'] <= vals['soc_max']:
        raise PresetError(
            f"{where('soc_initial')}: key 'soc_initial' ({vals['soc_initial']}) must lie "
            f'in [soc_min, soc_max]'
        )
    if not vals['min_voltage_v'] < vals['max_voltage_v']:
        raise PresetError(f"{where('max_voltage_v')}: key 'max_voltage_v' must be > min_voltage_v")
    ocv = tabs['ocv_table']
    mmap = tabs.get('motor_efficiency_map', {'speed_radps': [], 'torque_nm': [], 'efficiency': []})
    mcur = tabs.get('motor_efficiency_curve', {'power_fraction': [], 'efficiency': []})
    if loss_model == 'loss_map':
        if 'motor_loss_map' in tabs:
            lmap = tabs['motor_loss_map']
        elif model == 'map':  # convert the efficiency map (see tables.efficiency_to_loss_map)
            from .tables import efficiency_to_loss_map

            lmap = {
                'speed_radps': mmap['speed_radps'],
                'torque_nm': mmap['torque_nm'],
                'loss_w': efficiency_to_loss_map(
                    mmap['speed_radps'], mmap['torque_nm'], mmap['efficiency']
                ),
            }
        else:
            raise PresetError(
                f"{top}: motor_loss_model: loss_map needs key 'motor_loss_map' "
                f'(or motor_efficiency_model: map to convert from)'
            )
    else:
        lmap = {'speed_radps': [], 'torque_nm': [], 'loss_w': []}
    rtab = tabs.get('regen_power_limit_vs_temperature', {'temperature_c': [], 'power_w': []})
    return VehicleParams(
        name=raw.get('name', default_name),
        mass_kg=vals['mass_kg'],
        wheel_radius_m=vals['wheel_radius_m'],
        frontal_area_m2=vals['frontal_area_m2'],
        drag_coefficient=vals['drag_coefficient'],
        rolling_resistance=vals['rolling_resistance'],
        air_density_kgpm3=vals['air_density_kgpm3'],
        gravity_mps2=vals['gravity_mps2'],
        wheel_inertia_kgm2=vals['wheel_inertia_kgm2'],
        road_load_a_n=rl[0],
        road_load_b_npmps=rl[1],
        road_load_c_npmps2=rl[2],
        gear_ratio=vals['gear_ratio'],
        gearbox_efficiency=vals['gearbox_efficiency'],
        motor_inertia_kgm2=vals['motor_inertia_kgm2'],
        motor_max_torque_nm=vals['motor_max_torque_nm'],
        motor_max_power_w=vals['motor_max_power_w'],
        motor_max_speed_radps=vals['motor_max_speed_radps'],
        regen_max_torque_nm=vals['regen_max_torque_nm'],
        regen_max_power_w=vals['regen_max_power_w'],
        motor_efficiency_model=model,
        motor_map_speed_radps=mmap['speed_radps'],
        motor_map_torque_nm=mmap['torque_nm'],
        motor_map_efficiency=mmap['efficiency'],
        motor_curve_power_fraction=mcur['power_fraction'],
        motor_curve_efficiency=mcur['efficiency'],
        aux_power_w=vals['aux_power_w'],
        capacity_ah=vals['capacity_ah'],
        soc_initial=vals['soc_initial'],
        soc_min=vals['soc_min'],
        soc_max=vals['soc_max'],
        ocv_soc=ocv['soc'],
        ocv_v=ocv['voltage_v'],
        r_dchg_soc=tabs['r_discharge_table']['soc'],
        r_dchg_ohm=tabs['r_discharge_table']['resistance_ohm'],
        r_chg_soc=tabs['r_charge_table']['soc'],
        r_chg_ohm=tabs['r_charge_table']['resistance_ohm'],
        rc_r1_ohm=vals['rc_r1_ohm'],
        rc_tau_s=float(tau) if vals['rc_r1_ohm'] > 0 else 1.0,
        max_discharge_current_a=vals['max_discharge_current_a'],
        max_charge_current_a=vals['max_charge_current_a'],
        min_voltage_v=vals['min_voltage_v'],
        max_voltage_v=vals['max_voltage_v'],
        description=raw.get('description', ''),
        source=str(top),
        motor_loss_model=loss_model,
        motor_loss_map_speed_radps=lmap['speed_radps'],
        motor_loss_map_torque_nm=lmap['torque_nm'],
        motor_loss_map_w=lmap['loss_w'],
        regen_limit_temperature_c=rtab['temperature_c'],
        regen_limit_power_w=rtab['power_w'],
    )


_CACHE_SIZE = 64
# (resolved path, path as resolved from the name) -> (((file, digest), ...), VehicleParams)
_cache: OrderedDict = OrderedDict()
_cache_lock = threading.Lock()


def _unchanged(files: Tuple[Tuple[Path, bytes], ...]) -> bool:
    for f, digest in files:
        try:
            if _digest(_read_text(f)) != digest:
                return False
        except (OSError, UnicodeDecodeError, PresetError):
            return False
    return True


def load_vehicle(name_or_path: Union[str, Path]) -> VehicleParams:
    """Load a shipped preset by name (see :func:`list_presets`) or a YAML file by path; the
    same object again while the files are unchanged (see the module docstring)."""
    path = _resolve(name_or_path)
    key = (path.resolve(), str(path))
    with _cache_lock:
        hit = _cache.get(key)
    if hit is not None and _unchanged(hit[0]):
        with _cache_lock:
            if key in _cache:
                _cache.move_to_end(key)
        return hit[1]
    files: List[Tuple[Path, bytes]] = []
    raw, origin = _load_raw(path, files=files)
    params = _validate(raw, origin, path, default_name=path.stem)
    with _cache_lock:
        _cache[key] = (tuple(files), params)
        _cache.move_to_end(key)
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return params
