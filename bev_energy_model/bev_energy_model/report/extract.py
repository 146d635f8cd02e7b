"""Bag -> numpy arrays per topic, for the report.

:func:`load_bag` reads a bag once (only the topics the report uses) and gives a :class:`BagData`:
per topic a dict of 1-D arrays, one element per message, with ``t`` the message's header stamp in
seconds (log time for messages without a header).  Topic names are given without the leading
slash (``bev import-tum`` writes ``drive_sample``, rosbag2 and ``bev run`` write ``/drive_sample``;
both are read).  Signs are the project's: current and power + = discharging, so the measured
``BatteryState.current`` (negative while discharging) is negated into ``current_a``.

The conversions (:func:`rows_to_arrays`, :func:`stamp_s`) are pure functions of the messages.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from operator import attrgetter
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple
import warnings

import numpy as np

from bev_energy_model.core.arrival_types import ARRIVAL_SUMMARY_FIELDS


class ReportError(Exception):
    """Input the report cannot use; the text is one line, meant for the user."""


# topic (no leading slash) -> (message type, fields taken from each message)
#: fields of ArrivalEstimate a bag may lack (written before them): NaN there; soc_basis_bms is
#: soc_basis == 'bms' as 1/0 (the SOC the estimate started from: the BMS's or the EKF's)
ARRIVAL_OPTIONAL = ('ekf_soc_now', 'soc_basis_bms')
TOPICS: Dict[str, Tuple[str, Tuple[str, ...]]] = {
    'drive_sample': (
        'bev_msgs/msg/DriveSample',
        ('sequence', 'speed_mps', 'accel_mps2', 'grade_rad', 'has_aux_power', 'aux_power_w'),
    ),
    'powertrain_state': (
        'bev_msgs/msg/PowertrainState',
        (
            'sequence',
            'dt_s',
            'speed_mps',
            'wheel_power_w',
            'motor_power_w',
            'friction_brake_power_w',
            'aux_power_w',
            'battery_power_w',
            'battery_current_a',
            'battery_voltage_v',
            'battery_ocv_v',
            'soc',
            'shortfall_power_w',
            'mode',
            'limits',
        ),
    ),
    'energy_totals': (
        'bev_msgs/msg/EnergyTotals',
        (
            'duration_s',
            'distance_m',
            'battery_energy_wh',
            'battery_internal_energy_wh',
            'regen_energy_wh',
            'wheel_energy_wh',
            'rotor_kinetic_energy_wh',
            'gearbox_loss_wh',
            'motor_loss_wh',
            'battery_loss_wh',
            'friction_brake_energy_wh',
            'aux_energy_wh',
            'consumption_wh_per_km',
        ),
    ),
    'pack/truth': (
        'bev_msgs/msg/PackTruth',
        ('soc', 'current_a', 'voltage_v', 'power_w', 'capacity_ah', 'limited'),
    ),
    'pack/battery_state': ('sensor_msgs/msg/BatteryState', ('voltage', 'current', 'temperature')),
    'battery/state': ('sensor_msgs/msg/BatteryState', ('voltage', 'current', 'temperature')),
    'soc_estimate': (
        'bev_msgs/msg/SocEstimate',
        (
            'soc',
            'soc_variance',
            'capacity_ah',
            'r0_ohm',
            'current_measured',
            'nis',
            'measurement_accepted',
            'update_count',
            'rejected_count',
            'reinit_count',
            'status',
        ),
    ),
    'range_estimate': (
        'bev_msgs/msg/RangeEstimate',
        (
            'range_m',
            'range_lower_m',
            'range_upper_m',
            'confidence',
            'remaining_energy_wh',
            'min_soc',
            'consumption_wh_per_km',
            'consumption_lower_wh_per_km',
            'consumption_upper_wh_per_km',
            'consumption_source',
        ),
    ),
    'reference/bms_soc': ('sensor_msgs/msg/BatteryState', ('percentage',)),
    'vehicle/hvac_power': ('std_msgs/msg/Float64', ('data',)),
    'model_calibration': (
        'bev_msgs/msg/ModelCalibration',
        (
            'rolling_factor',
            'rolling_factor_std',
            'aero_factor',
            'aero_factor_std',
            'mass_factor',
            'mass_factor_std',
            'aux_offset_w',
            'aux_steady_w',
            'aux_offset_std_w',
            'rolling_cold_excess',
            'height_error_m',
            'height_error_std_m',
            'distance_learned_m',
            'updates',
            'rejected_windows',
            'changes_detected',
            'noise_scale',
            'consumption_wh_per_km',
            'consumption_std_wh_per_km',
        ),
    ),
    # the arrival node (bev run / bev replay --route): optional, not listed as missing
    'arrival_estimate': (
        'bev_msgs/msg/ArrivalEstimate',
        # what a summary states (core.arrival_types), and what the report's figure draws too
        (
            'status',
            'calibrated',
            *ARRIVAL_SUMMARY_FIELDS,
            'soc_at_arrival_std',
            'confidence',
            *ARRIVAL_OPTIONAL,
        ),
    ),
    # the preset's battery beside the calibrated chain (model_node, calibration apply)
    'model/open_loop/battery_state': (
        'sensor_msgs/msg/BatteryState',
        ('voltage', 'current', 'percentage'),
    ),
}
# where the measured pack can be (a run's simulated sensor first, then an imported trip's)
MEASURED_TOPICS = ('pack/battery_state', 'battery/state')
# what each topic gives the report (for "missing" notes)
PURPOSE = {
    'drive_sample': 'speed, grade and the distance driven',
    'powertrain_state': 'model powers, current, voltage and SOC, limit events',
    'energy_totals': 'energy breakdown',
    'pack/truth': 'true SOC of a simulated pack',
    'measured': 'measured battery current and voltage (pack/battery_state or battery/state)',
    'soc_estimate': 'EKF SOC and rejected measurements',
    'range_estimate': 'remaining-range estimate',
    'reference/bms_soc': 'BMS SOC reference of a real trip',
    'model_calibration': 'online load calibration (its corrections over the drive)',
}


def norm_topic(name: str) -> str:
    return name.lstrip('/')


def stamp_s(stamp) -> float:
    """builtin_interfaces/Time -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def rows_to_arrays(topic: str, rows: Sequence[Tuple]) -> Dict[str, np.ndarray]:
    """Rows ``(t_s, field values...)`` of one topic (fields as in :data:`TOPICS`) -> arrays.
    Measured BatteryState current is negated into ``current_a`` (+ = discharging)."""
    fields = TOPICS[topic][1]
    cols = ('t',) + fields
    if rows:
        mat = np.asarray(rows, dtype=float).reshape(len(rows), len(cols))
    else:
        mat = np.zeros((0, len(cols)))
    out = {c: mat[:, i].copy() for i, c in enumerate(cols)}
    if topic in MEASURED_TOPICS or topic == 'model/open_loop/battery_state':
        out['current_a'] = -out.pop('current')
        out['voltage_v'] = out.pop('voltage')
    if topic == 'model/open_loop/battery_state':
        out['soc'] = out.pop('percentage')
    if topic == 'reference/bms_soc':
        p = out.pop('percentage')
        finite = p[np.isfinite(p)]
        if finite.size and finite.max() > 1.5:  # a writer that used percent, not 0..1
            p = p / 100.0
        out['soc'] = p
    return out


def _arrival_value(m, f: str) -> float:
    """A field of an ArrivalEstimate; the optional ones (:data:`ARRIVAL_OPTIONAL`) are NaN in
    a bag written before they existed; ``soc_basis_bms`` is 1 where ``soc_basis`` is 'bms'."""
    if f == 'soc_basis_bms':
        b = getattr(m, 'soc_basis', None)
        return math.nan if b is None else float(b == 'bms')
    return float(getattr(m, f, math.nan)) if f in ARRIVAL_OPTIONAL else float(getattr(m, f))


def _row_getter(topic: str) -> Callable[[Any, int], Tuple]:
    fields = TOPICS[topic][1]
    if topic == 'arrival_estimate':
        return lambda m, log_ns: (
            (stamp_s(m.header.stamp),) + tuple(_arrival_value(m, f) for f in fields)
        )
    get = (
        attrgetter(*fields) if len(fields) > 1 else (lambda m, _g=attrgetter(fields[0]): (_g(m),))
    )
    if topic == 'vehicle/hvac_power':  # std_msgs/Float64 has no header: log time
        return lambda m, log_ns: (log_ns * 1e-9,) + tuple(get(m))
    return lambda m, log_ns: (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,) + tuple(get(m))


@dataclass
class BagData:
    """What :func:`load_bag` read: per topic (no leading slash) a dict of arrays."""

    path: Path
    name: str
    series: Dict[str, Dict[str, np.ndarray]] = field(default_factory=dict)
    bag_topics: Dict[str, str] = field(default_factory=dict)  # every topic of the bag -> type
    measured_topic: Optional[str] = None
    notes: List[str] = field(default_factory=list)
    t0: float = 0.0  # time origin [s] (first drive sample)

    def has(self, topic: str) -> bool:
        s = self.series.get(topic)
        return s is not None and len(s['t']) > 0

    def get(self, topic: str) -> Optional[Dict[str, np.ndarray]]:
        return self.series.get(topic) if self.has(topic) else None

    @property
    def measured(self) -> Optional[Dict[str, np.ndarray]]:
        return self.get(self.measured_topic) if self.measured_topic else None

    def rel(self, t: np.ndarray) -> np.ndarray:
        """Seconds since the start of the drive."""
        return np.asarray(t, float) - self.t0

    @property
    def reference(self) -> Tuple[Optional[str], Optional[Dict[str, np.ndarray]]]:
        """The SOC reference: ('truth', pack/truth) for a simulated pack, ('bms', ...) for a real
        trip's BMS, else (None, None)."""
        if self.has('pack/truth'):
            return 'truth', self.series['pack/truth']
        if self.has('reference/bms_soc'):
            return 'bms', self.series['reference/bms_soc']
        return None, None

    def missing(self) -> Dict[str, str]:
        """Topics the report could use but the bag lacks -> what they would have given."""
        out = {}
        for topic, what in PURPOSE.items():
            if topic == 'measured':
                if self.measured is None:
                    out['pack/battery_state|battery/state'] = what
            elif topic in ('pack/truth', 'reference/bms_soc'):
                continue  # one reference is enough; see below
            elif not self.has(topic):
                out[topic] = what
        if not self.has('pack/truth') and not self.has('reference/bms_soc'):
            out['pack/truth|reference/bms_soc'] = 'a SOC reference (RMSE of the estimates)'
        return out


def load_bag(path, progress=None) -> BagData:
    """Read the report's topics from a bag (folder or .mcap file).  ``progress``: an object with
    ``add_total(n)`` and ``advance(n)`` (see :mod:`.progress`), or None.  ReportError for a path
    that is not a readable bag or a bag with none of the report's topics."""
    from bev_energy_model.bag.reader import BagError, BagReader, UnknownTypeWarning

    p = Path(path)
    name = p.stem if p.is_file() else p.name
    try:
        reader = BagReader(p)
    except BagError as exc:
        raise ReportError(str(exc)) from None
    except (OSError, ValueError) as exc:
        raise ReportError(f'{p}: cannot read ({type(exc).__name__}: {exc})') from None
    data = BagData(path=p, name=name or str(p))
    with reader:
        data.bag_topics = {t.name: t.type for t in reader.topics.values()}
        wanted: Dict[str, str] = {}  # bag topic name -> report topic
        for t in reader.topics.values():
            key = norm_topic(t.name)
            if key not in TOPICS:
                continue
            if t.type != TOPICS[key][0]:
                data.notes.append(
                    f'topic {t.name} has type {t.type}, not {TOPICS[key][0]}: ignored'
                )
                continue
            if key in wanted.values():  # both /x and x: keep the first
                data.notes.append(f'topic {t.name} duplicates another spelling of it: ignored')
                continue
            wanted[t.name] = key
        if not wanted:
            have = ', '.join(sorted(data.bag_topics)) or 'no topics'
            raise ReportError(
                f'{p}: none of the topics a report needs '
                f'(drive_sample, powertrain_state, soc_estimate, ...); it has {have}'
            )
        total = sum(reader.topics[n].count for n in wanted)
        if progress is not None:
            progress.add_total(total)
        getters = {n: _row_getter(k) for n, k in wanted.items()}
        rows: Dict[str, List[Tuple]] = {n: [] for n in wanted}
        step, pending = 2000, 0
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter('always', UnknownTypeWarning)
            try:
                for m in reader.messages(topics=list(wanted), deserialize=True):
                    rows[m.topic].append(getters[m.topic](m.msg, m.log_time_ns))
                    pending += 1
                    if pending >= step and progress is not None:
                        progress.advance(pending)
                        pending = 0
            except BagError as exc:
                raise ReportError(str(exc)) from None
        if progress is not None and pending:
            progress.advance(pending)
        for w in caught:
            if issubclass(w.category, UnknownTypeWarning):
                data.notes.append(str(w.message).split(': ', 1)[-1])
    for bag_name, key in wanted.items():
        data.series[key] = rows_to_arrays(key, rows[bag_name])
    data.measured_topic = next((t for t in MEASURED_TOPICS if data.has(t)), None)
    firsts = [data.series[k]['t'][0] for k in ('drive_sample', 'powertrain_state') if data.has(k)]
    if not firsts:
        firsts = [s['t'][0] for s in data.series.values() if len(s['t'])]
    data.t0 = float(min(firsts)) if firsts else 0.0
    if not any(data.has(k) for k in data.series):
        raise ReportError(
            f"{p}: the report's topics ({', '.join(sorted(wanted))}) have no messages"
        )
    return data


def work_estimate(path) -> int:
    """Messages of the report's topics in a bag (from its summary: cheap), 0 when unreadable;
    for planning a progress bar over many bags."""
    from bev_energy_model.bag.reader import BagReader

    try:
        with BagReader(path) as r:
            return sum(
                t.count
                for t in r.topics.values()
                if norm_topic(t.name) in TOPICS and t.type == TOPICS[norm_topic(t.name)][0]
            )
    except Exception:  # noqa: BLE001 - the real read reports the problem
        return 0


# -- small numeric helpers used by the summary and the figures ---------------------------------
def integrate_trapz(t: np.ndarray, y: np.ndarray) -> float:
    """Trapezoidal integral of y over t (both 1-D); 0 for fewer than two samples."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.size < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def cumulative_trapz(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    out = np.zeros_like(t)
    if t.size >= 2:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def interp_at(t_src: np.ndarray, y_src: np.ndarray, t: np.ndarray) -> np.ndarray:
    """y_src(t) by linear interpolation; NaN outside [t_src[0], t_src[-1]] and where y_src is
    NaN."""
    t_src = np.asarray(t_src, float)
    y_src = np.asarray(y_src, float)
    t = np.asarray(t, float)
    ok = np.isfinite(y_src) & np.isfinite(t_src)
    if ok.sum() == 0:
        return np.full(t.shape, math.nan)
    ts, ys = t_src[ok], y_src[ok]
    out = np.interp(t, ts, ys)
    out[(t < ts[0]) | (t > ts[-1])] = math.nan
    return out


def first_finite(a: np.ndarray) -> Optional[float]:
    a = np.asarray(a, float)
    idx = np.flatnonzero(np.isfinite(a))
    return float(a[idx[0]]) if idx.size else None


def last_finite(a: np.ndarray) -> Optional[float]:
    a = np.asarray(a, float)
    idx = np.flatnonzero(np.isfinite(a))
    return float(a[idx[-1]]) if idx.size else None
