"""``bev forecast``: the energy and end SOC of the rest of a logged drive, at checkpoints.

    bev forecast TRIP --at 0.2,0.4,0.6 [--route actual|plan] [--segment-m M]
                 [--no-calibration] [--soc-basis auto|bms|ekf] [--json]
                 [--vehicle PRESET] [--mass-kg KG]

TRIP is a TUM trip CSV (as ``bev import-tum`` reads it) or a bag written by ``bev import-tum``
(read with ``bev_energy_model.bag.reader``: ``drive_sample``, ``battery/state`` - or a run's
``pack/battery_state`` -, ``vehicle/hvac_power`` and the BMS's SoC ``reference/bms_soc``).
The end SOC starts from the BMS's reported SoC at the checkpoint where the drive has it
(``--soc-basis``, ``core.forecast``: the SoC the driver will see on arrival), else from the SOC
EKF's estimate.  At each checkpoint (a fraction of the
drive's distance) the online chain of the core runs over the drive up to the checkpoint and the
rest is predicted from the remaining logged speed and grade only (``--route actual``,
``core.forecast``), or from the plan of the remaining part (``--route plan``: ``bev route
from-trip`` of what is left, segments of ``--segment-m``: lengths, elevations, mean speeds,
stops - not the trace; ``core.arrival``).  ``--json`` prints one JSON object (the contract in
``core.forecast.TripForecast.as_dict``, the same for both routes); without it a table.  Bad
input: one error line, exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

from bev_energy_model.commands import argtypes

HELP = 'forecast the energy and end SOC of the rest of a logged drive at checkpoints'
DEFAULT_VEHICLE = 'tum_i3_battery_identified'


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        'forecast',
        help=HELP,
        description=HELP
        + '.  The online chain (model, load calibration, SOC EKF) runs up to each checkpoint; '
        'the rest is predicted from the remaining logged speed and grade only (no future '
        'current, voltage, SoC or HVAC power).',
    )
    p.add_argument('trip', metavar='TRIP', help='TUM trip CSV, or a bag from bev import-tum')
    p.add_argument(
        '--at',
        default='0.2,0.4,0.6',
        metavar='F,F,...',
        help='checkpoints as fractions of the drive distance, each in (0, 1) (default '
        '0.2,0.4,0.6)',
    )
    p.add_argument(
        '--route',
        choices=('actual', 'plan'),
        default='actual',
        help='actual: the remaining logged speed and grade (default); plan: the plan of the '
        'remaining part (bev route from-trip of what is left: per segment length, elevations, '
        'mean speed, stops)',
    )
    p.add_argument(
        '--segment-m',
        type=argtypes.segment_m,
        default=500.0,
        metavar='M',
        help='segment length of the plan with --route plan [m] (default 500)',
    )
    p.add_argument(
        '--no-calibration',
        action='store_true',
        help='open loop: the preset as it is, no online load calibration',
    )
    p.add_argument(
        '--soc-basis',
        choices=('auto', 'bms', 'ekf'),
        default='auto',
        help="the SOC the end SOC starts from: auto (default): the BMS's reported SoC where the "
        "drive has it up to the checkpoint (the CSV's SoC [%%] column, a bag's "
        "reference/bms_soc), else the SOC EKF's estimate; bms: the BMS's or an error; ekf: the "
        "EKF's always (the EKF's estimate is reported beside it either way)",
    )
    p.add_argument('--json', action='store_true', help='print one JSON object')
    p.add_argument(
        '--vehicle',
        default=DEFAULT_VEHICLE,
        help=f'vehicle preset name or YAML path (default {DEFAULT_VEHICLE}: bmw_i3_2014 with '
        'the battery tables identified on the TUM car; its capacity is the basis of the '
        "log's SoC)",
    )
    p.add_argument(
        '--mass-kg',
        type=argtypes.mass_kg,
        default=None,
        help='vehicle test mass [kg] (default: the TUM test car, 1370 kg, with the default '
        "vehicle; else the preset's)",
    )
    p.add_argument(
        '--base-load-w',
        type=argtypes.aux_power_w,
        default=None,
        metavar='W',
        help='LV base load added to the HVAC power of a CSV trip and assumed ahead '
        '(default 430 W)',
    )
    p.set_defaults(func=main)
    return p


def _err(msg: str) -> int:
    print(f'bev forecast: error: {msg}', file=sys.stderr)
    return 2


def parse_fractions(text: str):
    """'0.2,0.4' -> [0.2, 0.4]; ValueError with a one-line reason."""
    out = []
    for part in str(text).split(','):
        part = part.strip()
        if not part:
            continue
        try:
            f = float(part)
        except ValueError:
            raise ValueError(f'--at: {part!r} is not a number') from None
        if not (math.isfinite(f) and 0.0 < f < 1.0):
            raise ValueError(f'--at: {part} is not a fraction in (0, 1)')
        out.append(f)
    if not out:
        raise ValueError('--at: no checkpoint given')
    return out


def load_trip(path, base_load_w=None):
    """A TUM CSV or an imported bag as ``core.forecast.TripData`` (ValueError: one line)."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f'{p}: no such file or folder')
    if p.is_file() and p.suffix.lower() == '.csv':
        from bev_energy_model.core.forecast import TripData
        from bev_energy_model.core.tum import load_tum_trip

        return TripData.from_tum(load_tum_trip(p), base_load_w)
    return load_bag_trip(p, base_load_w)


def load_bag_trip(path, base_load_w=None):
    """TripData from a bag (see the module doc).  Samples are the ``drive_sample`` messages; the
    measured pack and the HVAC power are taken at the same stamp (NaN where there is none)."""
    import numpy as np

    from bev_energy_model.bag.reader import BagError, BagReader
    from bev_energy_model.core.forecast import TripData
    from bev_energy_model.core.tum import LV_BASE_LOAD_W

    base = LV_BASE_LOAD_W if base_load_w is None else float(base_load_w)
    name = Path(path).stem if Path(path).suffix == '.mcap' else Path(path).name
    try:
        with BagReader(path) as r:
            src = str(((r.metadata or {}).get('custom_data') or {}).get('source', ''))
            if src.startswith('TUM BMW i3 '):  # bev import-tum: the trip's name
                name = src[len('TUM BMW i3 ') :]
            names = {t.lstrip('/'): t for t in r.topics}
            if 'drive_sample' not in names:
                raise ValueError(f'{path}: no drive_sample topic (not a bev import-tum bag)')
            meas = next(
                (names[t] for t in ('battery/state', 'pack/battery_state') if t in names), None
            )
            if meas is None:
                raise ValueError(
                    f'{path}: no measured pack (battery/state or pack/battery_state): '
                    'the forecast needs V and I'
                )
            hv = names.get('vehicle/hvac_power')
            bms = names.get('reference/bms_soc')
            kinds = {names['drive_sample']: 'drive', meas: 'battery'}
            if hv:
                kinds[hv] = 'hvac'
            if bms:
                kinds[bms] = 'bms'
            wanted = list(kinds)
            fast = {
                'drive': _Cdr.drive_sample,
                'battery': _Cdr.battery_state,
                'hvac': _Cdr.float64,
                'bms': _Cdr.battery_percentage,
            }
            use_fast = _fast_ok(r, kinds)
            ds, bs, hs, ss = [], {}, {}, {}
            for m in r.messages(topics=wanted, deserialize=not use_fast, log_time_order=False):
                kind = kinds[m.topic]
                val = fast[kind](m.data) if use_fast else _slow(kind, m.msg)
                if kind == 'drive':
                    ds.append(val)
                elif kind == 'battery':
                    bs[val[0]] = val[1:]
                elif kind == 'bms':
                    ss[val[0]] = val[1]
                else:
                    hs[m.log_time_ns] = val
    except BagError as exc:
        raise ValueError(str(exc)) from None
    if len(ds) < 2:
        raise ValueError(f'{path}: fewer than 2 drive samples')
    ds.sort()
    ns = np.array([d[0] for d in ds], dtype=np.int64)
    keep = np.concatenate([[True], np.diff(ns) > 0])  # duplicate stamps: the first one
    ds = [d for d, k in zip(ds, keep) if k]
    ns = ns[keep]
    arr = np.array([d[1:] for d in ds], dtype=float)
    nan = (math.nan, math.nan, math.nan)
    pk = np.array([bs.get(int(k), nan) for k in ns], dtype=float)
    hvac = np.array([hs.get(int(k), math.nan) for k in ns], dtype=float)
    bms_soc = np.array([ss.get(int(k), math.nan) for k in ns], dtype=float)
    aux = arr[:, 2]
    if not np.isfinite(aux).any():
        aux = np.full(len(ns), base)
    aux = np.where(np.isfinite(aux), aux, base)
    if not np.isfinite(hvac).any():
        hvac = np.maximum(aux - base, 0.0)
    speed = arr[:, 0]
    if not np.all(np.isfinite(speed)) or np.any(speed < 0):
        raise ValueError(f'{path}: drive_sample speed must be finite and >= 0')
    return TripData(
        name=name,
        time_s=(ns - ns[0]) * 1e-9,
        speed_mps=speed,
        grade_rad=np.nan_to_num(arr[:, 1]),
        aux_power_w=aux,
        hvac_power_w=hvac,
        pack_voltage_v=pk[:, 0],
        pack_current_a=pk[:, 1],
        battery_temperature_c=pk[:, 2],
        ambient_temperature_c=arr[:, 3],
        bms_soc=bms_soc,
    )


class _Cdr:
    """The few fields ``load_bag_trip`` needs, read straight from XCDR1 bytes (struct): 10x
    cheaper than an rclpy message per sample, which made reading a 1-hour bag the larger part
    of ``bev forecast``.  Used only when the bag's own schema of the topic starts with exactly
    the fields assumed (:data:`_LAYOUTS`), else the messages go through rclpy; another
    encapsulation than XCDR1 is a ValueError (tests/core/test_forecast.py compares both paths).
    """

    @staticmethod
    def _after_header(data: bytes):
        import struct

        if len(data) < 16 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError('not XCDR1')
        e = '<' if data[1] == 1 else '>'
        sec, nsec, n = struct.unpack_from(e + 'iII', data, 4)
        return e, sec * 1_000_000_000 + nsec, 16 + n

    @staticmethod
    def _al(off: int, n: int) -> int:
        return 4 + (((off - 4) + n - 1) // n) * n

    @classmethod
    def drive_sample(cls, data: bytes):
        """(stamp ns, speed, grade, aux or NaN, ambient or NaN) of a bev_msgs/DriveSample."""
        import struct

        e, ns, off = cls._after_header(data)
        off = cls._al(off, 4) + 4  # uint32 sequence
        off = cls._al(off, 8)
        (speed,) = struct.unpack_from(e + 'd', data, off)
        has_acc = data[off + 8]  # noqa: F841 - bool has_accel (layout)
        off = cls._al(off + 9, 8) + 8  # float64 accel_mps2
        (grade,) = struct.unpack_from(e + 'd', data, off)
        has_amb = data[off + 8]
        off = cls._al(off + 9, 8)
        (amb,) = struct.unpack_from(e + 'd', data, off)
        has_aux = data[off + 8]
        off = cls._al(off + 9, 8)
        (aux,) = struct.unpack_from(e + 'd', data, off)
        return ns, speed, grade, aux if has_aux else math.nan, amb if has_amb else math.nan

    @classmethod
    def battery_state(cls, data: bytes):
        """(stamp ns, voltage, -current (+ = discharging), temperature) of a BatteryState."""
        import struct

        e, ns, off = cls._after_header(data)
        v, temp, i = struct.unpack_from(e + 'fff', data, cls._al(off, 4))
        return ns, v, -i, temp

    @classmethod
    def battery_percentage(cls, data: bytes):
        """(stamp ns, percentage [0..1]) of a BatteryState."""
        import struct

        e, ns, off = cls._after_header(data)
        (pct,) = struct.unpack_from(e + 'f', data, cls._al(off, 4) + 24)
        return ns, pct

    @staticmethod
    def float64(data: bytes) -> float:
        import struct

        if len(data) < 12 or data[0] != 0 or data[1] not in (0, 1):
            raise ValueError('not XCDR1')
        return struct.unpack_from('<d' if data[1] == 1 else '>d', data, 4)[0]


#: the leading fields (type, name) each struct reader of :class:`_Cdr` assumes
_LAYOUTS = {
    'drive': [
        ('std_msgs/Header', 'header'),
        ('uint32', 'sequence'),
        ('float64', 'speed_mps'),
        ('bool', 'has_accel'),
        ('float64', 'accel_mps2'),
        ('float64', 'grade_rad'),
        ('bool', 'has_ambient_temperature'),
        ('float64', 'ambient_temperature_c'),
        ('bool', 'has_aux_power'),
        ('float64', 'aux_power_w'),
    ],
    'battery': [
        ('std_msgs/Header', 'header'),
        ('float32', 'voltage'),
        ('float32', 'temperature'),
        ('float32', 'current'),
    ],
    'hvac': [('float64', 'data')],
    'bms': [
        ('std_msgs/Header', 'header'),
        ('float32', 'voltage'),
        ('float32', 'temperature'),
        ('float32', 'current'),
        ('float32', 'charge'),
        ('float32', 'capacity'),
        ('float32', 'design_capacity'),
        ('float32', 'percentage'),
    ],
}


def _schema_fields(text: str):
    """(type, name) of the top-level fields of a ros2msg schema (constants and comments out)."""
    out = []
    for line in text.split('=' * 80)[0].splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) < 2 or '=' in line:  # a constant
            continue
        t = parts[0]
        if t == 'Header':
            t = 'std_msgs/Header'
        out.append((t.replace('/msg/', '/'), parts[1]))
    return out


def _fast_ok(reader, kinds) -> bool:
    """Every topic's own schema (the .msg text stored in the bag) starts with exactly the fields
    the struct readers assume, so their byte layout is the one :class:`_Cdr` reads."""
    for topic, kind in kinds.items():
        info = reader.topics[topic]
        if info.schema_encoding != 'ros2msg':
            return False
        if _schema_fields(info.schema_text)[: len(_LAYOUTS[kind])] != _LAYOUTS[kind]:
            return False
    return True


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _slow(kind: str, msg):
    """The same tuples as :class:`_Cdr` from an rclpy message."""
    if kind == 'drive':
        return (
            _stamp(msg),
            msg.speed_mps,
            msg.grade_rad,
            msg.aux_power_w if msg.has_aux_power else math.nan,
            msg.ambient_temperature_c if msg.has_ambient_temperature else math.nan,
        )
    if kind == 'battery':  # BatteryState: current < 0 discharging; ours + = discharging
        return (_stamp(msg), msg.voltage, -msg.current, msg.temperature)
    if kind == 'bms':
        return (_stamp(msg), msg.percentage)
    return msg.data


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b or (a != a and b != b)


def main(args) -> int:
    try:
        fractions = parse_fractions(args.at)
    except ValueError as exc:
        return _err(str(exc))
    if args.mass_kg is not None and not (math.isfinite(args.mass_kg) and args.mass_kg > 0):
        return _err(f'--mass-kg must be > 0, got {args.mass_kg}')
    if args.base_load_w is not None and not (
        math.isfinite(args.base_load_w) and args.base_load_w >= 0
    ):
        return _err(f'--base-load-w must be a finite value >= 0, got {args.base_load_w}')
    from dataclasses import replace

    from bev_energy_model.core import PresetError, load_vehicle
    from bev_energy_model.core.forecast import TUM_TEST_MASS_KG, ForecastConfig, forecast_trip

    try:
        vehicle = load_vehicle(args.vehicle)
    except PresetError as exc:
        return _err(str(exc).splitlines()[0])
    mass = args.mass_kg
    if mass is None and args.vehicle == DEFAULT_VEHICLE:
        mass = TUM_TEST_MASS_KG
    if mass is not None:
        vehicle = replace(vehicle, mass_kg=float(mass))
    try:
        trip = load_trip(args.trip, args.base_load_w)
    except (ValueError, UnicodeDecodeError) as exc:
        return _err(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except OSError as exc:
        return _err(f'{exc.filename or args.trip}: {exc.strerror or exc}')
    cfg = ForecastConfig(soc_basis=args.soc_basis)
    if args.base_load_w is not None:
        cfg = replace(cfg, base_load_w=float(args.base_load_w))
    try:
        fc = forecast_trip(
            vehicle,
            trip,
            fractions,
            calibrate=not args.no_calibration,
            config=cfg,
            route=args.route,
            segment_m=args.segment_m,
        )
    except ValueError as exc:
        return _err(str(exc).splitlines()[0])
    if args.json:
        print(json.dumps(fc.as_dict(), indent=1, allow_nan=False))
        return 0
    _print_table(fc, trip)
    return 0


def _print_table(fc, trip) -> None:
    d = trip.distance_m
    print(
        f'{fc.trip}: {d[-1] / 1000:.2f} km, {trip.time_s[-1] / 60:.1f} min; vehicle {fc.vehicle}; '
        f'{"calibrated" if fc.calibrated else "open loop (no calibration)"}; route {fc.route}'
    )
    hdr = (
        f'{"at":>5} {"t [s]":>7} {"km":>6} {"km left":>7} {"energy ahead Wh [90 %]":>25} '
        f'{"end SOC % [90 %]":>20} {"SOC now %":>9} {"EKF %":>5} {"rolling":>7} {"aero":>5} '
        f'{"aux W":>6}'
    )
    print(hdr)
    print('-' * len(hdr))
    for c in fc.checkpoints:
        v = c.calibration['values']
        print(
            f'{c.fraction:5.2f} {c.time_s:7.0f} {c.distance_m / 1000:6.2f} '
            f'{c.remaining_distance_m / 1000:7.2f} '
            f'{c.predicted_energy_wh:7.0f} [{c.predicted_energy_lower_wh:6.0f}, '
            f'{c.predicted_energy_upper_wh:6.0f}]  '
            f'{100 * c.predicted_end_soc:5.1f} [{100 * c.predicted_end_soc_lower:5.1f}, '
            f'{100 * c.predicted_end_soc_upper:5.1f}] {100 * c.soc_at_checkpoint:5.1f} '
            f'{c.soc_basis:>3} {100 * c.ekf_soc_at_checkpoint:5.1f} '
            f'{v.get("rolling", 1.0):7.2f} {v.get("aero", 1.0):5.2f} '
            f'{c.calibration["aux_offset_w"]:6.0f}'
        )
    print(
        '  energy: battery terminal energy from the checkpoint to the end (+ = discharge); SOC on '
        "the basis of the vehicle's capacity; SOC now: the end SOC's start (bms: the BMS's "
        "reported SoC, ekf: the SOC EKF's), EKF: the EKF's estimate; rolling/aero: calibrated "
        'factors on the preset; aux W: unlogged aux draw'
    )
    if fc.rejected_samples:
        print(
            f'  {fc.rejected_samples} samples left out: the model rejects them by its input rules '
            '(e.g. a glitch of the speed signal; the model node would too)'
        )
