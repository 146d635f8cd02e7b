"""The energy model stage (model_node's logic without ROS): one call per drive sample and per
measured pack sample.

:meth:`ModelStage.sample` applies the input rules (a rejected sample is reported through
``reject(reason, detail)`` and gives None), restarts the model on a time jump back of more than
``time_jump_reset_s``, steps the streaming model and, with the calibration on, feeds the online
load calibration and (``apply``) steps the calibrated chain.  :meth:`ModelStage.measurement`
adds a measured pack sample (terminal V and I, I + = discharging) to the calibration.  Both
return the calibration windows they closed (``core.calibration.WindowResult``).  ``values`` are
the node's parameter values (a mapping with model_node's parameter names; the node passes its
live ``ParamSet.values``); the rules and parameters are documented in nodes/model_node.py.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Any, Callable, List, Mapping, Optional, Sequence

from ..calibration import CalibrationConfig, OnlineCalibration, WindowResult
from ..model import StreamingModel
from ..model.fields import INT_FIELDS, SIM_FIELDS
from ..vehicle import load_vehicle

#: values of the ``calibration`` parameter (see nodes/model_node.py)
CALIBRATION_MODES = ('apply', 'estimate', 'off')

#: the float outputs of a step that must be finite to be published
_FLOATS = tuple(SIM_FIELDS.index(f) for f in SIM_FIELDS if f not in INT_FIELDS)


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


class ModelStage:
    """See the module doc.  ``reject(reason, detail)``: a sample rejected by a rule; ``note(level,
    text)``: a reset ('warn' for a time jump, else 'info')."""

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
        self.model = StreamingModel(self.vehicle, soc0=self._soc0())
        self.mode = values['calibration']
        self.cal: Optional[OnlineCalibration] = self._calibration()
        self._last_t: Optional[float] = None
        self._last_v: Optional[float] = None
        self._t_start = 0.0
        self.accepted = 0
        self.resets = 0
        self.last_reset = ''
        self._last_meas_t: Optional[float] = None

    def _calibration(self) -> Optional[OnlineCalibration]:
        if self.mode == 'off':
            return None
        p = self.values
        return OnlineCalibration(
            self.vehicle,
            CalibrationConfig(step_mean_measurement=p['measurement_is_step_mean']),
            delay_s=p['calibration_delay_s'],
            max_gap_s=p['measurement_max_gap_s'],
            wait_s=p['measurement_wait_s'],
            reference_cycle=p['reference_cycle'],
            soc0=self._soc0(),
        )

    # -- parameters / reset ---------------------------------------------------------------------
    def _soc0(self) -> Optional[float]:
        s = self.values['soc0']
        return None if s < 0 else s

    def load(self, vehicle: str):
        """The preset with the ``mass_kg`` parameter applied."""
        veh = load_vehicle(vehicle)
        m = self.values['mass_kg']
        return veh if m < 0 else replace(veh, mass_kg=float(m))

    def set_vehicle(self, name: str) -> None:
        """A new vehicle (the ``vehicle`` parameter changed): model, calibration and reset."""
        self.vehicle = self.load(name)
        self.model = StreamingModel(self.vehicle, soc0=self._soc0())
        self.cal = self._calibration()
        self.restart('vehicle changed to ' + self.vehicle.name)

    def restart(self, why: str):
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

    def sample(
        self, t: float, v: float, g: float, aux: Optional[float], tag: Any = None
    ) -> Optional[SampleOutput]:
        """One drive sample (``aux`` None: no measured aux power); None when rejected."""
        p = self.values
        if not (math.isfinite(v) and math.isfinite(g) and (aux is None or math.isfinite(aux))):
            return self.reject('non_finite', f'speed={v!r} grade={g!r} aux={aux!r}')
        if v < 0.0:
            return self.reject('negative_speed', f'speed {v:.3f} m/s')
        if v > p['max_speed_mps']:
            return self.reject('speed_too_high', f'speed {v:.1f} m/s > {p["max_speed_mps"]}')
        if abs(g) > p['max_grade_rad']:
            return self.reject('grade_too_large', f'grade {g:.3f} rad')
        if aux is not None and aux < 0.0:
            return self.reject('negative_aux_power', f'aux power {aux:.1f} W')
        if self._last_t is not None:
            dt = t - self._last_t
            if dt <= 0.0:
                if -dt > p['time_jump_reset_s'] > 0.0:
                    self.restart(f'time jumped back by {-dt:.3f} s')
                else:
                    return self.reject(
                        'stamp_not_increasing', f'stamp {t:.9f} after {self._last_t:.9f}'
                    )
            elif abs(v - self._last_v) / dt > p['max_accel_mps2']:
                return self.reject(
                    'accel_too_large', f'{(v - self._last_v) / dt:.1f} m/s^2 over {dt:.3f} s'
                )
        if self._last_t is None:
            self._t_start = t
        r = self.model.step(t, v, g, aux)
        out = r  # what the outputs carry: the open loop, or the calibrated chain
        windows = ()
        if self.cal is not None:
            windows = self.cal.add_row(t, r, tag)
            if self.mode == 'apply':
                out = self.cal.calibrated_step(t, v, g, aux, r.distance_m)
        if not all(math.isfinite(out[k]) for k in _FLOATS):
            # must not happen; never publish NaN
            return self.reject('non_finite_output', 'the model produced a non-finite value')
        self._last_t, self._last_v = t, v
        self.accepted += 1
        return SampleOutput(r, out, windows, t - self._t_start)
