"""Import a TUM BMW i3 trip (``TripXnn.csv``) as a rosbag2 MCAP bag.

Topics (all stamped in absolute time: the trip start -- ``start_time`` when given, else the trip's
``Date`` in Overview.csv beside the CSV, read as Europe/Berlin local time -- plus the trip's
``Time [s]``; log time = publish time = that stamp, so ``bag_player`` at rate 1 replays the trip in
real time):

  drive_sample          bev_msgs/DriveSample      speed, conditioned grade (core.tum),
                                                  aux power = measured HVAC + LV base load
                                                  (has_aux_power), ambient temperature
  battery/state         sensor_msgs/BatteryState  measured pack voltage and current
                                                  (current < 0 while discharging, as
                                                  BatteryState defines it), battery
                                                  temperature; percentage NaN (see below)
  battery/temperature   sensor_msgs/Temperature   battery temperature [degC]
  vehicle/ambient_temperature  sensor_msgs/Temperature  ambient temperature [degC]
  vehicle/hvac_power    std_msgs/Float64          measured HVAC electrical power [W] (no LV load)
  reference/bms_soc     sensor_msgs/BatteryState  the BMS SoC as ``percentage`` (0..1), for
                                                  evaluation only: voltage/current NaN

**Never an invented measurement.**  A cell that is empty in the file is not published: no
``drive_sample`` without a speed, no ``battery/state`` without both voltage and current, no
temperature, HVAC or SoC message without its value; ``drive_sample.has_aux_power`` /
``has_ambient_temperature`` are false where those are missing (the grade, derived from the
elevation, is interpolated over empty elevation cells, and is 0 when the elevation column is
empty -- that is flagged).  Each is counted (``ImportResult.missing``, ``withheld``) and
reported.  A trip whose speed, voltage or current column is empty is refused (core.tum).

**The current's sign is checked against the drive** (core.tum.current_sign_check: while the car
accelerates the pack must discharge): a trip whose current reads as charging then is refused
(``current_sign='discharging'`` imports a file that was saved with + = discharging); too little
acceleration to tell, or an unclear result, is flagged.

The trip's current column is + = charging; core.tum flips it to + = discharging, and this module
flips it back for BatteryState.  Encodings: ISO-8859-1 as shipped, UTF-8 with or without BOM,
UTF-16; header cells are matched by name and unit, tolerant of stray brackets and spaces
(``ImportResult.columns`` says which cell gave what).

Beside the bag, ``BAG/summary.json`` says what a replay of it should run (``bev replay`` applies
its ``parameters`` as it does a recorded run's; ``-p`` overrides single values,
``--ignore-recorded-parameters`` drops them): the TUM test car, i.e. the EKF with the preset
``tum_i3_battery_identified`` (battery tables identified on this car) and that preset's EKF
calibration (core/ekf/battery_calibration.py), and the energy model with the same preset at the
test mass as driven (core.forecast.TUM_TEST_MASS_KG, 1370 kg: what ``bev forecast`` uses) -
:func:`replay_parameters`.  (A file beside the bag rather than MCAP metadata: it is the carrier
``bev run`` bags already have and ``bev replay`` already reads, and a user can read and edit it.)

What the bag carries is what the car logged (the inputs), nothing a model computed: no
``powertrain_state``, no ``model_calibration``.  The calibration is relative to a preset the
user chooses at replay time (``bev replay BAG -p vehicle:=...``), so ``bev replay`` computes and
records it (model_node learns it from the measured pack, remapped there from ``battery/state``);
an import that wrote one would freeze one preset's estimate into the data.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import datetime as _dt
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple, Union

FALLBACK_EPOCH_S = 1546300800.0  # 2019-01-01T00:00:00Z, when nothing gives the trip's start
#: the preset of the TUM test car (battery tables identified on it; the EKF's calibration)
TUM_PRESET = 'tum_i3_battery_identified'


def replay_parameters() -> Dict[str, Dict[str, object]]:
    """{node: {parameter: value}} a replay of an imported trip runs (see the module doc)."""
    from bev_energy_model.core.forecast import TUM_TEST_MASS_KG

    return {
        'energy_model': {'vehicle': TUM_PRESET, 'mass_kg': float(TUM_TEST_MASS_KG)},
        'soc_ekf': {'vehicle': TUM_PRESET},
    }


def write_replay_summary(out_bag: Union[str, Path], trip: str, start_time_s: float, src: str):
    """``BAG/summary.json`` of an imported trip (see the module doc)."""
    import json

    doc = {
        'source': 'bev import-tum',
        'trip': trip,
        'start_time_s': start_time_s,
        'time_base': src,
        'parameters': replay_parameters(),
    }
    (Path(out_bag) / 'summary.json').write_text(json.dumps(doc, indent=2) + '\n')


@dataclass
class ImportResult:
    """Result of a trip import: the bag written, the trip, drive samples and messages per topic,
    the start time (epoch s) and where it came from, drive samples skipped (no speed); the
    columns read (key -> header cell), empty cells per column, samples withheld per topic for a
    missing value, what was flagged, the current-sign check, the file's encoding."""

    out_path: Path
    trip: str
    samples: int
    counts: Dict[str, int] = field(default_factory=dict)
    start_time_s: float = 0.0
    epoch_source: str = ''
    skipped: int = 0
    columns: Dict[str, str] = field(default_factory=dict)
    missing: Dict[str, int] = field(default_factory=dict)
    withheld: Dict[str, int] = field(default_factory=dict)
    flags: List[str] = field(default_factory=list)
    sign: Any = None
    encoding: str = ''


def parse_start_time(text: str) -> Tuple[float, str]:
    """``--start-time``: ISO 8601 (``2019-06-25T13:21:14``, with ``Z`` / ``+02:00`` or without:
    then Europe/Berlin, the data set's local time), Overview.csv's ``2019-06-25_13-21-14``, or
    epoch seconds -> (epoch s, what it was read as).  ValueError otherwise."""
    t = str(text).strip()
    try:
        x = float(t)
    except ValueError:
        pass
    else:
        if not (math.isfinite(x) and 0 <= x < 4e9):
            raise ValueError(f'--start-time {text}: epoch seconds must lie in 1970..2096')
        return x, f'--start-time {t} (epoch seconds)'
    from bev_energy_model.core.tum import berlin_epoch, overview_date

    local = overview_date(t)
    if local is not None and '_' in t:
        epoch, zone = berlin_epoch(local)
        return epoch, f'--start-time {t} ({zone})'
    try:
        when = _dt.datetime.fromisoformat(t.replace('Z', '+00:00'))
    except ValueError:
        raise ValueError(
            f'--start-time {text}: not a time (use e.g. 2019-06-25T13:21:14, '
            '2019-06-25T11:21:14Z or epoch seconds)'
        ) from None
    if when.tzinfo is None:
        epoch, zone = berlin_epoch(when)
        return epoch, f"--start-time {t} ({zone}, the data set's local time)"
    return when.timestamp(), f'--start-time {t}'


def trip_epoch_s(trip_csv: Union[str, Path]) -> tuple:
    """(epoch seconds of the trip start, source text) from Overview.csv next to the trip."""
    from bev_energy_model.core.tum import berlin_epoch, load_overview, overview_date

    p = Path(trip_csv)
    ov = p.parent / 'Overview.csv'
    if ov.is_file():
        try:
            rows = load_overview(ov)
        except (OSError, ValueError):
            rows = {}
        row = rows.get(p.stem)
        local = overview_date(row.get('Date', '')) if row else None
        if local is not None:
            epoch, zone = berlin_epoch(local)
            return epoch, f'Overview.csv Date {row["Date"].strip()} ({zone})'
    return FALLBACK_EPOCH_S, (
        f'no start time known (no --start-time, no {p.stem} row with a Date in an Overview.csv '
        'beside the trip): 2019-01-01T00:00:00Z, NOT the real time'
    )


def trip_streams(trip_csv: Union[str, Path], current_sign: str = 'charging') -> Dict[str, Any]:
    """What :func:`import_tum` writes of a trip, as arrays per row (bev fleet reads a trip file
    through this, not through a bag): ``stamp_ns``; ``drive_ok`` (a drive sample is written) with
    ``speed_mps``, ``grade_rad``, ``has_aux`` + ``aux_w``, ``ambient_c`` (NaN: none); ``pack_ok``
    (a battery/state is written) with ``voltage_v``, ``current_a`` (+ = discharging),
    ``battery_temp_c`` (NaN: none); ``soc_ok`` with ``bms_soc``.  The same rules as the import
    (a test checks that the two agree): the trip start from Overview.csv, the LV base load, the
    current-sign check (ValueError as import_tum's)."""
    import numpy as np

    from bev_energy_model.core.tum import (
        LV_BASE_LOAD_W,
        current_sign_check,
        hvac_valid,
        load_tum_trip,
        total_aux_power_w,
    )

    trip = load_tum_trip(trip_csv, current_sign=current_sign)
    sign = current_sign_check(trip)
    if sign.verdict == 'flipped':
        raise ValueError(
            f'{trip_csv}: the current sign contradicts the drive: while the car accelerates '
            f'({sign.accel_s:.0f} s) the pack would be charging ({sign.energy_wh:.0f} Wh, '
            f'discharge share {sign.ratio:+.2f})'
        )
    epoch, _src = trip_epoch_s(trip_csv)
    valid = trip.valid
    n = len(trip)
    none = np.zeros(n, bool)
    aux = total_aux_power_w(trip, LV_BASE_LOAD_W)
    aux_ok = hvac_valid(trip) & np.isfinite(aux)
    t = np.asarray(trip.time_s, float)
    bt_ok = valid.get('batt_temp', none)
    amb_ok = valid.get('amb_temp', none)
    soc_ok = valid.get('soc', none) & np.isfinite(trip.bms_soc)
    grade = np.asarray(trip.grade_rad, float)
    return {
        'stamp_ns': np.round((epoch + t) * 1e9).astype(np.int64),
        'drive_ok': np.asarray(valid['speed_kmh'], bool),
        'speed_mps': np.maximum(np.asarray(trip.speed_mps, float), 0.0),
        'grade_rad': np.where(np.isfinite(grade), grade, 0.0),
        'has_aux': aux_ok,
        'aux_w': np.where(aux_ok, np.maximum(aux, 0.0), 0.0),
        'ambient_c': np.where(amb_ok, trip.ambient_temperature_c, np.nan),
        'pack_ok': np.asarray(valid['voltage'] & valid['current'], bool),
        'voltage_v': np.asarray(trip.pack_voltage_v, float),
        'current_a': np.asarray(trip.pack_current_a, float),
        'battery_temp_c': np.where(bt_ok, trip.battery_temperature_c, np.nan),
        'soc_ok': soc_ok,
        'bms_soc': np.asarray(trip.bms_soc, float),
    }


def import_tum(
    trip_csv: Union[str, Path],
    out_bag: Union[str, Path],
    *,
    base_load_w: Optional[float] = None,
    overwrite: bool = False,
    frame_id: str = 'base_link',
    start_time: Optional[str] = None,
    current_sign: str = 'charging',
) -> ImportResult:
    """Convert one trip file into a bag folder ``out_bag`` (see the module doc).  ValueError for
    a bad trip file (an empty speed / voltage / current column, a current sign that contradicts
    the drive, a bad ``start_time``); bag.paths.OutputError for an output that must not be
    written."""
    from builtin_interfaces.msg import Time
    import numpy as np
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import BatteryState, Temperature
    from std_msgs.msg import Float64

    from bev_energy_model.bag.writer import LOG_TIME_KEY, BagWriter
    from bev_energy_model.core.tum import (
        LV_BASE_LOAD_W,
        current_sign_check,
        hvac_valid,
        load_tum_trip,
        total_aux_power_w,
    )
    from bev_msgs.msg import DriveSample

    epoch, src = parse_start_time(start_time) if start_time is not None else (None, '')
    trip = load_tum_trip(trip_csv, current_sign=current_sign)
    sign = current_sign_check(trip)
    flags: List[str] = []
    if sign.verdict == 'flipped':
        raise ValueError(
            f'{trip_csv}: the current sign contradicts the drive: while the car accelerates '
            f'({sign.accel_s:.0f} s) the pack would be charging ({sign.energy_wh:.0f} Wh, '
            f'discharge share {sign.ratio:+.2f}); the data set records + = charging -- if this '
            'file records + = discharging, import it with --current-sign discharging'
        )
    if sign.verdict != 'ok':
        flags.append(
            f'current sign {sign.verdict}: {sign.accel_s:.0f} s of acceleration, discharge share '
            f'{sign.ratio:+.2f} (expected about +1)'
        )
    if epoch is None:
        epoch, src = trip_epoch_s(trip_csv)
    valid = trip.valid
    n = len(trip)
    missing = {k: int(n - v.sum()) for k, v in valid.items() if not v.all()}
    if 'elevation' in missing:
        flags.append(
            'grade 0 throughout: the elevation column is empty'
            if missing['elevation'] == n
            else f'grade interpolated over {missing["elevation"]} empty elevation cells'
        )
    base = LV_BASE_LOAD_W if base_load_w is None else float(base_load_w)
    aux = total_aux_power_w(trip, base)
    aux_ok = hvac_valid(trip)
    all_true = np.ones(n, bool)
    speed_ok = valid['speed_kmh']
    pack_ok = valid['voltage'] & valid['current']
    bt_ok = valid.get('batt_temp', ~all_true)
    amb_ok = valid.get('amb_temp', ~all_true)
    soc_ok = valid.get('soc', ~all_true)
    nan = float('nan')
    topics = {
        '/drive_sample': 'bev_msgs/msg/DriveSample',
        '/battery/state': 'sensor_msgs/msg/BatteryState',
        '/battery/temperature': 'sensor_msgs/msg/Temperature',
        '/vehicle/ambient_temperature': 'sensor_msgs/msg/Temperature',
        '/vehicle/hvac_power': 'std_msgs/msg/Float64',
        '/reference/bms_soc': 'sensor_msgs/msg/BatteryState',
    }
    withheld = {
        '/drive_sample': int(n - speed_ok.sum()),
        '/battery/state': int(n - pack_ok.sum()),
        '/vehicle/hvac_power': int(n - aux_ok.sum()),
    }
    if 'batt_temp' in valid:
        withheld['/battery/temperature'] = int(n - bt_ok.sum())
    if 'amb_temp' in valid:
        withheld['/vehicle/ambient_temperature'] = int(n - amb_ok.sum())
    if 'soc' in valid:
        withheld['/reference/bms_soc'] = int(n - soc_ok.sum())
    withheld = {k: v for k, v in withheld.items() if v}
    if withheld.get('/vehicle/hvac_power'):
        flags.append(
            f'has_aux_power false on {withheld["/vehicle/hvac_power"]} drive samples (HVAC '
            "cells empty: the model uses the preset's aux power there)"
        )
    t = np.asarray(trip.time_s, float)
    writer = BagWriter(
        out_bag,
        overwrite=overwrite,
        custom_data={
            'source': f'TUM BMW i3 {trip.name}',
            'epoch': src,
            'lv_base_load_w': f'{base:g}',
            LOG_TIME_KEY: 'header_stamp',  # the trip's own time
            'encoding': trip.encoding,
            'columns': '; '.join(f'{k}={v}' for k, v in trip.columns.items()),
            'missing_cells': ', '.join(f'{k} {v}' for k, v in missing.items()) or 'none',
            'current_sign': (
                f'file + = {trip.current_sign}; check {sign.verdict} '
                f'(discharge share {sign.ratio:+.3f} over {sign.accel_s:.0f} s of acceleration)'
            ),
            'flags': ' | '.join(flags) or 'none',
        },
    )
    seq = 0
    try:
        for name, typ in topics.items():
            writer.add_topic(name, typ)
        ds, bs, tb, ta, hv, ref = (
            DriveSample(),
            BatteryState(),
            Temperature(),
            Temperature(),
            Float64(),
            BatteryState(),
        )
        for m in (ds, bs, tb, ta, ref):
            m.header.frame_id = frame_id
        bs.percentage = nan
        bs.charge = bs.capacity = bs.design_capacity = nan
        bs.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
        bs.present = True
        ref.voltage = ref.current = ref.charge = ref.capacity = ref.design_capacity = nan
        ref.temperature = nan
        ref.present = True
        for i in range(n):
            ns = int(round((epoch + t[i]) * 1e9))
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            bt = float(trip.battery_temperature_c[i]) if bt_ok[i] else nan
            amb = float(trip.ambient_temperature_c[i]) if amb_ok[i] else nan
            if speed_ok[i]:
                ds.header.stamp = stamp
                ds.sequence = seq
                seq += 1
                ds.speed_mps = max(float(trip.speed_mps[i]), 0.0)
                g = float(trip.grade_rad[i])
                ds.grade_rad = g if math.isfinite(g) else 0.0
                a = float(aux[i])
                ds.has_aux_power = bool(aux_ok[i]) and math.isfinite(a)
                ds.aux_power_w = max(a, 0.0) if ds.has_aux_power else 0.0
                ds.has_ambient_temperature = math.isfinite(amb)
                ds.ambient_temperature_c = amb if ds.has_ambient_temperature else 0.0
                writer.write('/drive_sample', serialize_message(ds), ns)
            if pack_ok[i]:
                cur = float(trip.pack_current_a[i])  # + = discharging
                bs.header.stamp = stamp
                bs.voltage = float(trip.pack_voltage_v[i])
                bs.current = -cur  # BatteryState: negative while discharging
                bs.temperature = bt
                bs.power_supply_status = (
                    BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
                    if cur > 0
                    else BatteryState.POWER_SUPPLY_STATUS_CHARGING
                    if cur < 0
                    else BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
                )
                writer.write('/battery/state', serialize_message(bs), ns)
            if math.isfinite(bt):
                tb.header.stamp = stamp
                tb.temperature = bt
                writer.write('/battery/temperature', serialize_message(tb), ns)
            if math.isfinite(amb):
                ta.header.stamp = stamp
                ta.temperature = amb
                writer.write('/vehicle/ambient_temperature', serialize_message(ta), ns)
            h = float(trip.aux_power_w[i])
            if aux_ok[i] and math.isfinite(h):
                hv.data = h
                writer.write('/vehicle/hvac_power', serialize_message(hv), ns)
            soc = float(trip.bms_soc[i])
            if soc_ok[i] and math.isfinite(soc):
                ref.header.stamp = stamp
                ref.percentage = soc
                writer.write('/reference/bms_soc', serialize_message(ref), ns)
    finally:
        writer.close()
    write_replay_summary(out_bag, trip.name, epoch + float(t[0]), src)
    return ImportResult(
        Path(out_bag),
        trip.name,
        seq,
        writer.counts(),
        epoch + float(t[0]),
        src,
        n - seq,
        dict(trip.columns),
        missing,
        withheld,
        flags,
        sign,
        trip.encoding,
    )
