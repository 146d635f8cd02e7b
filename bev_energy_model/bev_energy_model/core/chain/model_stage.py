"""The energy model stage (model_node's logic without ROS): one call per drive sample and per
measured pack sample.

:meth:`ModelStage.sample` applies the input rules of core/inputs.py with the node's limits
(a rejected sample is reported through ``reject(reason, detail)`` and gives None), resets the
model on a time jump back of more than ``time_jump_reset_s``, restarts the time base (state
kept, the gap not integrated) on a step forward of more than ``max_gap_s``, steps the streaming
model and, with the calibration on, feeds the online load calibration and (``apply``) steps the
calibrated chain.  The totals of each segment a reset or a vehicle change ended are kept in
``segments`` (:meth:`ModelStage.segment_totals`: the running one).  :meth:`ModelStage.measurement`
adds a measured pack sample (terminal V and I, I + = discharging) to the calibration.  Both
return the calibration windows they closed (``core.calibration.WindowResult``).  ``values`` are
the node's parameter values (a mapping with model_node's parameter names; the node passes its
live ``ParamSet.values``); the rules and parameters are documented in nodes/model_node.py.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
import operator
from typing import Any, Callable, List, Mapping, Optional, Sequence

from ..calibration import CalibrationConfig, OnlineCalibration, WindowResult
from ..inputs import InputError, InputLimits, check_sample
from ..model import StreamingModel
from ..model.fields import INT_FIELDS, SIM_FIELDS
from ..vehicle import load_vehicle

#: values of the ``calibration`` parameter (see nodes/model_node.py)
CALIBRATION_MODES = ('apply', 'estimate', 'off')

#: the float outputs of a step that must be finite to be published
_FLOATS = tuple(SIM_FIELDS.index(f) for f in SIM_FIELDS if f not in INT_FIELDS)
_float_fields = operator.itemgetter(*_FLOATS)


def _ignore(*_args) -> None:
    return None


@dataclass
class SampleOutput:
    """An accepted sample: the open loop's row ``open_loop``, what the outputs carry ``out``
    (the calibrated chain's row with ``calibration`` apply, else the open loop), the windows it
    closed, and the time since the first sample (energy_totals' duration)."""

    open_loop: Any
    out: Any
    windows: Sequence[WindowResult]
    duration_s: float


def vehicle_as_set(veh, values: Mapping[str, Any]):
    """``veh`` with the ``mass_kg``, ``c_rr`` and ``c_d`` of ``values`` in place of its mass,
    rolling resistance and drag coefficient (each -1 or absent = the preset's;
    nodes/vehicle_overrides.py declares them)."""
    given = {
        'mass_kg': values.get('mass_kg', -1.0),
        'rolling_resistance': values.get('c_rr', -1.0),
        'drag_coefficient': values.get('c_d', -1.0),
    }
    changes = {k: float(v) for k, v in given.items() if v is not None and v >= 0}
    return replace(veh, **changes) if changes else veh


class ModelStage:
    """See the module doc.  ``reject(reason, detail)``: a sample rejected by a rule; ``note(level,
    text)``: a reset ('warn' for a time jump, else 'info') or a time-base restart ('warn')."""

    def __init__(
        self,
        values: Mapping[str, Any],
        reject: Callable[[str, str], None] = _ignore,
        note: Callable[[str, str], None] = _ignore,
    ):
        self.values = values
        self.reject = reject
        self.note = note
        self.vehicle = self.load(values['vehicle'])
        self.model = StreamingModel(self.vehicle, soc0=self._soc0(), limits=self.limits())
        self.mode = values['calibration']
        self.cal: Optional[OnlineCalibration] = self._calibration()
        self._last_t: Optional[float] = None
        self._last_v: Optional[float] = None
        self._t_start = 0.0
        self.accepted = 0
        self.resets = 0
        self.last_reset = ''
        self.time_base_restarts = 0
        self.last_time_base_restart = ''
        self.segments: List[dict] = []  # totals of the segments a reset ended
        self._seg_accepted = 0  # accepted samples of the running segment
        self._last_r = None  # the last output row of the running segment
        self._last_meas_t: Optional[float] = None

    def _calibration(self) -> Optional[OnlineCalibration]:
        if self.mode == 'off':
            return None
        p = self.values
        cal = OnlineCalibration(
            self.vehicle,
            CalibrationConfig(step_mean_measurement=p['measurement_is_step_mean']),
            delay_s=p['calibration_delay_s'],
            max_gap_s=p['measurement_max_gap_s'],
            wait_s=p['measurement_wait_s'],
            reference_cycle=p['reference_cycle'],
            soc0=self._soc0(),
        )
        cal.model.limits = self.limits()  # the calibrated chain takes the samples we accept
        return cal

    # -- parameters / reset ---------------------------------------------------------------------
    def _soc0(self) -> Optional[float]:
        s = self.values['soc0']
        return None if s < 0 else s

    def limits(self) -> InputLimits:
        """The input limits of ``values`` (``max_speed_mps``, ``max_grade_rad``,
        ``max_accel_mps2``; the others core.inputs' defaults)."""
        p = self.values
        return InputLimits(
            max_speed_mps=p['max_speed_mps'],
            max_grade_rad=p['max_grade_rad'],
            max_accel_mps2=p['max_accel_mps2'],
        )

    def update_limits(self) -> None:
        """The limit parameters changed: the model and the calibrated chain take them."""
        self.model.limits = self.limits()
        if self.cal is not None:  # the calibrated chain takes the same samples
            self.cal.model.limits = self.model.limits

    def load(self, vehicle: str):
        """The preset with the ``mass_kg``, ``c_rr`` and ``c_d`` parameters applied."""
        return vehicle_as_set(load_vehicle(vehicle), self.values)

    def set_vehicle(self, name: str) -> None:
        """A new vehicle (the ``vehicle`` parameter changed): model, calibration and reset (the
        running segment's totals kept in ``segments``)."""
        vehicle = self.load(name)
        why = 'vehicle changed to ' + vehicle.name
        self._end_segment(why)  # with the old model's totals
        self.vehicle = vehicle
        self.model = StreamingModel(self.vehicle, soc0=self._soc0(), limits=self.limits())
        self.cal = self._calibration()
        self.restart(why)

    def segment_totals(self) -> Optional[dict]:
        """Totals of the running segment (since the start or the last reset; None before its
        first sample): samples, distance_m, battery_energy_wh, duration_s (the time integrated:
        gaps that restarted the time base left out), soc_start, soc_end."""
        r = self._last_r
        if r is None:
            return None
        return {
            'samples': self._seg_accepted,
            'distance_m': r.distance_m,
            'battery_energy_wh': r.battery_energy_wh,
            'duration_s': self._last_t - self._t_start,
            'soc_start': self.model.soc0,
            'soc_end': r.soc,
        }

    def _end_segment(self, why: str) -> None:
        """Keep the totals of the running segment (a reset is about to zero them)."""
        seg = self.segment_totals()
        if seg is not None:
            self.segments.append(dict(seg, ended_by=why))
        self._seg_accepted = 0
        self._last_r = None

    def restart(self, why: str):
        """Model (and calibration) back to soc0, totals to zero; the running segment ends."""
        self._end_segment(why)
        self.model.reset(self._soc0())
        if self.cal is not None:
            self.cal.reset(self._soc0())
        self._last_meas_t = None
        self._last_t = None
        self._last_v = None
        self.resets += 1
        self.last_reset = why
        if why.startswith('time'):
            self.note('warn', f'model reset ({why}); SOC {self.model.soc:.4f}')
        else:
            self.note('info', f'model reset ({why}); SOC {self.model.soc:.4f}')

    # -- data -----------------------------------------------------------------------------------
    def measurement(self, t: float, voltage_v: float, current_a: float) -> List[WindowResult]:
        """A measured pack sample (``current_a`` + = discharging): its power V*I joins the
        calibration's measurement stream (non-finite: a sample without a value)."""
        if not math.isfinite(t):
            return []
        last = self._last_meas_t
        if last is not None and last - t > self.values['time_jump_reset_s'] > 0.0:
            self.cal.clear_measurements()  # the stream restarted its time (looped bag)
        self._last_meas_t = t
        v, i = voltage_v, current_a
        p = v * i if (math.isfinite(v) and math.isfinite(i)) else None
        return self.cal.add_measurement(t, p)

    def _time_base_restart(self, gap_s: float) -> None:
        """A forward gap beyond max_gap_s: restart the time base, keep the state."""
        self.model.restart_clock()
        if self.cal is not None:  # the calibrated chain skips the gap too (its estimate kept)
            self.cal.model.restart_clock()
        self._t_start += gap_s  # the totals' duration leaves the gap out
        self._last_t = None
        self._last_v = None
        self.time_base_restarts += 1
        self.last_time_base_restart = (
            f'stamp gap of {gap_s:.6g} s > max_gap_s {self.values["max_gap_s"]:g} s'
        )
        self.note(
            'warn',
            f'{self.last_time_base_restart}: restarting the time base (the gap is not '
            f'integrated; SOC {self.model.soc:.4f} and totals kept; '
            f'{self.time_base_restarts} so far)',
        )

    def sample(
        self, t: float, v: float, g: float, aux: Optional[float], tag: Any = None
    ) -> Optional[SampleOutput]:
        """One drive sample (``aux`` None: no measured aux power); None when rejected."""
        p = self.values
        # the sample's own values first (core.inputs), so that a bad sample never moves the time
        why = check_sample(self.model.limits, t, v, g, aux)
        if why is not None:
            return self.reject(*why)
        last = self._last_t
        if last is not None:
            dt = t - last
            if dt <= 0.0 and -dt > p['time_jump_reset_s'] > 0.0:
                self.restart(f'time jumped back by {-dt:.3f} s')
            elif dt > p['max_gap_s']:
                self._time_base_restart(dt)
        if self._seg_accepted == 0:  # the first sample of a segment (start, reset)
            self._t_start = t
        try:
            r = self.model.step(t, v, g, aux)  # the step rules: stamp order, dt, acceleration
        except InputError as exc:
            return self.reject(exc.reason, exc.detail)
        out = r  # what the outputs carry: the open loop, or the calibrated chain
        windows = ()
        if self.cal is not None:
            windows = self.cal.add_row(t, r, tag)
            if self.mode == 'apply':
                out = self.cal.calibrated_step(t, v, g, aux, r.distance_m)
        # one sum of the float fields is finite exactly when every field is (a NaN or an
        # infinity carries through; an overflow of finite values would only send it to the
        # field-by-field check): one C-level pass instead of 36 generator steps
        if not math.isfinite(sum(_float_fields(out))) and not all(
            math.isfinite(out[k]) for k in _FLOATS
        ):
            # must not happen; never publish NaN
            return self.reject('non_finite_output', 'the model produced a non-finite value')
        self._last_t, self._last_v = t, v
        self._last_r = out  # the segment's totals are those energy_totals carries
        self.accepted += 1
        self._seg_accepted += 1
        return SampleOutput(r, out, windows, t - self._t_start)
