"""The offline chain: the model stage and the EKF stage fed with one drive, in the order a replay
feeds the nodes, without ROS (``bev fleet``; a test proves it equals ``bev replay``).

:class:`DriveInput` holds a drive as arrays: drive samples (stamp, speed, grade, aux power or
NaN = none), measured pack samples (stamp, terminal V, I + = discharging, battery temperature
or NaN) and a reference SOC (the BMS's or a simulated pack's truth) for scoring, plus the feed
order (``order``: 0 = the next drive sample, 1 = the next measurement; default: stamp order, a
drive sample first at equal stamps - the order ``bev import-tum`` writes a trip and a replay
plays it).

:func:`run_chain` wires what the replay's topics wire: a drive sample goes to the model stage
(its powertrain current on to the EKF as the model-current fallback, its closed calibration
windows as model_calibration) and to the EKF (distance); a measurement goes to the model stage
(calibration) and to the EKF.  The arrival time of every input is the same (``now`` 0): a replay
at full speed plays a measurement gap in far less than ``measurement_timeout_s``, so the model
current fills a gap when the measurement after it arrives, as it does here.  At the end the
ranges still waiting for a calibration are released with what has arrived (the pipeline's end).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from .ekf_stage import EkfStage
from .model_stage import ModelStage


@dataclass
class DriveInput:
    """One drive as arrays (see the module doc); ``order`` None = stamp order, drive samples
    first at equal stamps."""

    drive_t: np.ndarray
    speed_mps: np.ndarray
    grade_rad: np.ndarray
    aux_w: np.ndarray  # NaN: no measured aux power (the preset's)
    meas_t: np.ndarray
    voltage_v: np.ndarray
    current_a: np.ndarray  # + = discharging
    temperature_c: np.ndarray  # NaN: none
    ref_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    ref_soc: np.ndarray = field(default_factory=lambda: np.zeros(0))
    order: Optional[np.ndarray] = None
    ambient_c: np.ndarray = field(default_factory=lambda: np.zeros(0))  # per drive sample, NaN

    def feed_order(self) -> np.ndarray:
        if self.order is not None:
            return self.order
        t = np.concatenate([self.drive_t, self.meas_t])
        kind = np.concatenate(
            [np.zeros(len(self.drive_t), np.int8), np.ones(len(self.meas_t), np.int8)]
        )
        return kind[np.lexsort((kind, t))]

    @property
    def with_ekf(self) -> bool:
        """A replay runs the EKF only when the drive has measurements."""
        return len(self.meas_t) > 0


@dataclass
class ChainSettings:
    """What the two stages run with: model_node's and ekf_node's parameter values (every
    parameter, as the nodes hold them), the EKF's vehicle, EkfConfig and RangeConfig (as
    ekf_node builds them: nodes/ekf_params.filter_config / range_config)."""

    model_values: Mapping[str, Any]
    ekf_values: Mapping[str, Any]
    ekf_vehicle: Any
    ekf_config: Any
    range_config: Any


@dataclass
class ChainResult:
    """What the nodes would have published: the last energy totals' row (``last_row``: the
    outputs' chain, calibrated with ``calibration`` apply; ``last_open_loop``), the SOC
    estimates (stamp, SOC, variance; all of them), the last range and calibration window, the
    measured energy, counts."""

    samples: int = 0
    accepted: int = 0
    rejected: Dict[str, int] = field(default_factory=dict)
    first_t: float = math.nan
    last_t: float = math.nan
    last_row: Any = None
    last_open_loop: Any = None
    est_t: Optional[np.ndarray] = None
    est_soc: Optional[np.ndarray] = None
    est_var: Optional[np.ndarray] = None
    last_estimate: Any = None
    ranges: int = 0
    last_range: Any = None
    windows: int = 0
    last_window: Any = None
    measured_energy_wh: float = math.nan
    measurements: int = 0
    ekf_steps: int = 0
    model_current_steps: int = 0
    events: Dict[str, int] = field(default_factory=dict)
    range_series: Optional[List[tuple]] = None  # (stamp, RangeOutput) with keep_ranges
    window_series: Optional[List[Any]] = None  # WindowResult with keep_ranges


def run_chain(
    drive: DriveInput, settings: ChainSettings, keep_ranges: bool = False
) -> ChainResult:
    """One drive through the model stage and (with measurements) the EKF stage."""
    res = ChainResult()
    rej: Dict[str, int] = {}

    def count(reason: str, _detail: str = '') -> None:
        rej[reason] = rej.get(reason, 0) + 1

    model = ModelStage(settings.model_values, reject=count)
    with_ekf = drive.with_ekf
    est_t: List[float] = []
    est_soc: List[float] = []
    est_var: List[float] = []
    ranges: List[tuple] = []
    windows_kept: List[Any] = []
    last = {'range': None, 'window': None, 'ranges': 0}

    def on_estimate(t, tag, out, current_a, voltage_v):
        est_t.append(t)
        est_soc.append(out.soc)
        est_var.append(out.soc_variance)

    def on_range(tag, r):
        last['range'] = r
        last['ranges'] += 1
        if keep_ranges:
            ranges.append((tag, r))

    ekf = None
    if with_ekf:
        ekf = EkfStage(
            settings.ekf_vehicle,
            settings.ekf_config,
            settings.range_config,
            settings.ekf_values,
            soc0=None if settings.ekf_values['soc0'] < 0 else settings.ekf_values['soc0'],
            reject=count,
            count=count,
            on_estimate=on_estimate,
            on_range=on_range,
            calibration_expected=lambda: model.mode != 'off',
        )

    def windows(ws):
        for w in ws:
            last['window'] = w
            res.windows += 1
            if keep_ranges:
                windows_kept.append(w)
            if ekf is not None:
                ekf.calibration(
                    w.time_s,
                    w.consumption_wh_per_km,
                    w.consumption_std_wh_per_km,
                    w.reference_cycle,
                )

    dt_, sp, gr, ax = (
        a.tolist() for a in (drive.drive_t, drive.speed_mps, drive.grade_rad, drive.aux_w)
    )
    mt, mv, mi, mtemp = (
        a.tolist() for a in (drive.meas_t, drive.voltage_v, drive.current_a, drive.temperature_c)
    )
    i = j = 0
    cal_on = model.cal is not None
    # the loop's counters and bound methods as locals (the same calls, in the same order)
    samples = accepted = 0
    first_t = last_t = math.nan
    last_out = None
    sample = model.sample
    measurement = model.measurement
    if ekf is not None:
        ekf_model_current, ekf_drive, ekf_measurement = (
            ekf.model_current,
            ekf.drive,
            ekf.measurement,
        )
    for kind in drive.feed_order().tolist():
        if kind == 0:
            t = dt_[i]
            a = ax[i]
            out = sample(t, sp[i], gr[i], None if a != a else a, t)
            samples += 1
            i += 1
            if out is not None:
                if accepted == 0:
                    first_t = t
                accepted += 1
                last_t = t
                last_out = out
                if ekf is not None:
                    ekf_model_current(t, out.out.battery_current_a, t)
                if out.windows:
                    windows(out.windows)
            if ekf is not None:
                ekf_drive(t, sp[i - 1], None if a != a else a)
        else:
            t = mt[j]
            if cal_on:
                ws = measurement(t, mv[j], mi[j])
                if ws:
                    windows(ws)
            if ekf is not None:
                ekf_measurement(t, mi[j], mv[j], mtemp[j], t)
            j += 1
    res.samples = samples
    res.accepted = accepted
    res.first_t = first_t
    res.last_t = last_t
    if last_out is not None:
        res.last_row = last_out.out
        res.last_open_loop = last_out.open_loop
    res.measurements = j
    if ekf is not None:
        ekf.flush_ranges_final()
        res.measured_energy_wh = ekf.energy_wh
        res.ekf_steps = ekf.steps
        res.model_current_steps = ekf.order.fallback_steps
        res.last_estimate = ekf.last
        res.events = {k: v for k, v in ekf.events.items() if v}
    res.rejected = rej
    res.est_t = np.asarray(est_t, float)
    res.est_soc = np.asarray(est_soc, float)
    res.est_var = np.asarray(est_var, float)
    res.last_range = last['range']
    res.ranges = last['ranges']
    res.last_window = last['window']
    if keep_ranges:
        res.range_series = ranges
        res.window_series = windows_kept
    return res
