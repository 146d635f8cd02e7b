"""The model's output contract, written once: the field table, the limit bits and the modes.

:data:`FIELDS` lists every output of a step with its unit, its kind and what it means:

* ``KIND_FLOAT`` / ``KIND_INT``: a per-step value, one row per sample (the columns of
  :class:`SimResult`, of ``bev simulate``'s ``timeseries.csv`` and the first fields of
  :class:`StepResult`, in this order);
* ``KIND_CUMULATIVE``: a running total since the start, only in :class:`StepResult` (the
  streaming path): the time integral of the per-step field ``source`` (``part`` ``'net'``: the
  signed value, ``'pos'`` / ``'neg'``: only where it is > 0 / < 0, counted positive), in Wh.

Everything else is derived from the table at import time: :data:`SIM_FIELDS`, :data:`FIELD_DOC`,
:data:`INT_FIELDS`, :data:`CUMULATIVE_FIELDS`, :data:`FIELD_INDEX` (the position of a field in a
step's value tuple: the streaming step reads its results by name through it),
:class:`StepResult`, :class:`SimResult` and :meth:`SimResult.to_csv`.

:data:`LIMITS` names the bits of the ``limits`` bitmask.  The wire contract is the ``LIMIT_*``
constants of ``bev_msgs/msg/PowertrainState.msg`` (``LIMIT_`` + the upper-case name, the same
bit, the meaning as its comment); tests/core/test_fields.py asserts that the two agree bit for
bit and name for name, and that the message's fields, this table and the CSV agree.  The modes
(:data:`MODES`) are the message's ``MODE_*`` constants in the same way.
"""

from __future__ import annotations

from dataclasses import field as _dc_field
from dataclasses import make_dataclass
from typing import Dict, NamedTuple, Optional, Tuple

import numpy as np

__all__ = [
    'Field',
    'FIELDS',
    'SIM_FIELDS',
    'FIELD_DOC',
    'FIELD_INDEX',
    'INT_FIELDS',
    'CUMULATIVE_FIELDS',
    'StepResult',
    'SimResult',
    'LimitBit',
    'LIMITS',
    'LIMIT_BITS',
    'LIMIT_MOTOR_TORQUE',
    'LIMIT_MOTOR_POWER',
    'LIMIT_MOTOR_SPEED',
    'LIMIT_BATTERY_CURRENT',
    'LIMIT_BATTERY_POWER',
    'LIMIT_REGEN',
    'LIMIT_SOC',
    'limit_names',
    'MODES',
    'MODE_STANDSTILL',
    'MODE_TRACTION',
    'MODE_BRAKING',
]


# -- limit bits and modes ----------------------------------------------------------------------
class LimitBit(NamedTuple):
    """One bit of the ``limits`` bitmask (PowertrainState.LIMIT_<NAME>)."""

    name: str
    bit: int
    meaning: str


LIMITS: Tuple[LimitBit, ...] = (
    LimitBit('motor_torque', 1, 'torque envelope (constant-torque region) clipped the demand'),
    LimitBit('motor_power', 2, 'constant-power region clipped the demand'),
    LimitBit('motor_speed', 4, "above the machine's maximum speed"),
    LimitBit('battery_current', 8, 'discharge or charge current limit'),
    LimitBit('battery_power', 16, 'maximum deliverable power or a voltage limit of the pack'),
    LimitBit(
        'regen',
        32,
        'regenerative torque or power limit: the rest went to friction brakes',
    ),
    LimitBit('soc', 64, 'SOC clamped at 0 or 1 / full pack refused regeneration'),
)
#: name -> bit
LIMIT_BITS: Dict[str, int] = {lb.name: lb.bit for lb in LIMITS}
LIMIT_MOTOR_TORQUE = LIMIT_BITS['motor_torque']
LIMIT_MOTOR_POWER = LIMIT_BITS['motor_power']
LIMIT_MOTOR_SPEED = LIMIT_BITS['motor_speed']
LIMIT_BATTERY_CURRENT = LIMIT_BITS['battery_current']
LIMIT_BATTERY_POWER = LIMIT_BITS['battery_power']
LIMIT_REGEN = LIMIT_BITS['regen']
LIMIT_SOC = LIMIT_BITS['soc']


def limit_names(bits: int) -> Tuple[str, ...]:
    """Names of the limit bits set in ``bits``, in bit order."""
    return tuple(lb.name for lb in LIMITS if bits & lb.bit)


#: name -> value of the ``mode`` field (PowertrainState.MODE_<NAME>)
MODES: Dict[str, int] = {'standstill': 0, 'traction': 1, 'braking': 2}
MODE_STANDSTILL = MODES['standstill']
MODE_TRACTION = MODES['traction']
MODE_BRAKING = MODES['braking']


# -- the field table ---------------------------------------------------------------------------
KIND_FLOAT = 'float'
KIND_INT = 'int'
KIND_CUMULATIVE = 'cumulative'


class Field(NamedTuple):
    """One output of a model step (see the module docstring for ``kind``/``source``/``part``)."""

    name: str  # carries the unit (SI)
    unit: str
    kind: str
    doc: str
    source: Optional[str] = None  # KIND_CUMULATIVE: the per-step field integrated
    part: str = 'net'  # KIND_CUMULATIVE: 'net', 'pos' or 'neg'


def _f(name, unit, doc):
    return Field(name, unit, KIND_FLOAT, doc)


def _cum(name, source, doc, part='net'):
    return Field(name, 'Wh', KIND_CUMULATIVE, doc, source, part)


FIELDS: Tuple[Field, ...] = (
    _f('time_s', 's', 'sample time'),
    _f('dt_s', 's', 'step length (0 on row 0)'),
    _f('speed_mps', 'm/s', 'vehicle speed at the sample'),
    _f('accel_mps2', 'm/s^2', '(v_k - v_{k-1})/dt'),
    _f('distance_m', 'm', 'cumulative distance'),
    _f('grade_rad', 'rad', 'road grade of the step (+ uphill)'),
    _f('rolling_force_n', 'N', 'rolling resistance (or EPA A term)'),
    _f('aero_force_n', 'N', 'aero drag (or EPA B*v + C*v^2)'),
    _f('grade_force_n', 'N', 'M*g*sin(grade)'),
    _f('inertia_force_n', 'N', 'M*a'),
    _f('wheel_force_n', 'N', 'demanded tractive force (sum of the above)'),
    _f('wheel_torque_nm', 'N m', 'demanded wheel torque incl. 4*J_w*dw/dt'),
    _f('wheel_speed_radps', 'rad/s', 'step-average wheel speed'),
    _f('wheel_power_demand_w', 'W', 'wheel power the trace needs'),
    _f(
        'wheel_power_w',
        'W',
        'wheel power actually applied to the motion (demand - shortfall)',
    ),
    _f('gearbox_loss_w', 'W', 'gearbox loss'),
    _f('motor_speed_radps', 'rad/s', 'step-average motor speed'),
    _f('motor_torque_nm', 'N m', 'delivered motor torque (+ motoring)'),
    _f(
        'motor_efficiency',
        '1',
        "motor+inverter efficiency: motor_loss_model 'efficiency': the map/curve value used; "
        "'loss_map': P_mech/P_el motoring, P_el/P_mech generating, 0 when no power flows that "
        'way (standstill, T = 0, regen below the loss)',
    ),
    _f('motor_mech_power_w', 'W', 'T*w'),
    _f('motor_power_w', 'W', 'motor electrical power (+ drawn from the DC bus)'),
    _f('motor_loss_w', 'W', 'motor+inverter loss'),
    _f('rotor_ke_power_w', 'W', 'rate of rotor kinetic energy'),
    _f('friction_brake_power_w', 'W', 'dissipated by friction brakes (>= 0)'),
    _f('shortfall_power_w', 'W', 'traction demand not delivered (>= 0)'),
    _f('aux_power_w', 'W', 'auxiliary power delivered'),
    _f('battery_power_w', 'W', 'terminal power (+ discharge)'),
    _f('battery_current_a', 'A', 'current (+ discharge)'),
    _f('battery_voltage_v', 'V', 'terminal voltage during the step'),
    _f('ocv_v', 'V', 'OCV used in the step (SOC of the previous sample)'),
    _f('rc_voltage_v', 'V', 'RC branch voltage at the end of the step'),
    _f('battery_internal_power_w', 'W', 'OCV*I'),
    _f('battery_loss_w', 'W', 'I^2*R0 + V_rc*I'),
    _f('soc', '1', 'state of charge at the sample (0..1)'),
    Field('mode', '1', KIND_INT, ', '.join(f'{v} {k}' for k, v in MODES.items())),
    Field(
        'limits',
        '1',
        KIND_INT,
        'bitmask: ' + ', '.join(f'{lb.bit} {lb.name}' for lb in LIMITS),
    ),
    _f('balance_residual_w', 'W', 'OCV*I minus the sum of all uses (rounding only)'),
    # running totals since the start (StepResult only)
    _cum('battery_energy_wh', 'battery_power_w', 'terminal energy (+ discharged)'),
    _cum('battery_internal_energy_wh', 'battery_internal_power_w', 'OCV*I energy'),
    _cum('regen_wh', 'battery_power_w', 'energy into the battery', part='neg'),
    _cum('wheel_traction_wh', 'wheel_power_w', 'traction energy at the wheels', part='pos'),
    _cum('wheel_braking_wh', 'wheel_power_w', 'braking energy at the wheels', part='neg'),
    _cum('gearbox_loss_wh', 'gearbox_loss_w', 'gearbox losses'),
    _cum('motor_loss_wh', 'motor_loss_w', 'motor+inverter losses'),
    _cum('battery_loss_wh', 'battery_loss_w', 'battery losses'),
    _cum('friction_brake_wh', 'friction_brake_power_w', 'friction brake energy'),
    _cum('rotor_ke_wh', 'rotor_ke_power_w', 'rotor kinetic energy change'),
    _cum('aux_wh', 'aux_power_w', 'auxiliary energy'),
    _cum('shortfall_wh', 'shortfall_power_w', 'traction energy not delivered'),
)

#: per-step fields, one column each, in table order
SIM_FIELDS: Tuple[str, ...] = tuple(f.name for f in FIELDS if f.kind != KIND_CUMULATIVE)
#: the running totals of StepResult, in table order (after SIM_FIELDS)
CUMULATIVE_FIELDS: Tuple[str, ...] = tuple(f.name for f in FIELDS if f.kind == KIND_CUMULATIVE)
#: integer-valued per-step fields (``mode``, ``limits``)
INT_FIELDS: Tuple[str, ...] = tuple(f.name for f in FIELDS if f.kind == KIND_INT)
#: what each per-step field means
FIELD_DOC: Dict[str, str] = {f.name: f.doc for f in FIELDS if f.kind != KIND_CUMULATIVE}
#: position of every field in a StepResult (per-step fields: also in a step's value tuple)
FIELD_INDEX: Dict[str, int] = {f.name: i for i, f in enumerate(FIELDS)}

_TYPES = {KIND_FLOAT: float, KIND_INT: int, KIND_CUMULATIVE: float}

StepResult = NamedTuple('StepResult', [(f.name, _TYPES[f.kind]) for f in FIELDS])
StepResult.__doc__ = (
    'One row of :class:`SimResult` (the per-step fields, in SIM_FIELDS order) plus the running '
    'totals since the start (CUMULATIVE_FIELDS, Wh); see ``FIELDS`` for units and meanings.'
)
StepResult.__module__ = __name__


def _len(self) -> int:
    return int(self.time_s.shape[0])


def _as_dict(self) -> Dict[str, np.ndarray]:
    """Per-step field name -> array (SIM_FIELDS order)."""
    return {f: getattr(self, f) for f in SIM_FIELDS}


def _row(self, k: int) -> Dict[str, float]:
    """Row ``k`` as Python numbers."""
    return {f: getattr(self, f)[k].item() for f in SIM_FIELDS}


def _to_csv(self, path, chunk: int = 20000) -> None:
    """Write the per-step fields as CSV: a header of the SIM_FIELDS names (they carry the units),
    one row per sample; integer fields as integers, the rest with 10 significant digits.  Written
    ``chunk`` rows at a time (a copy of all the columns side by side would take 0.3 kB per
    sample on top of the result)."""
    cols = [getattr(self, f) for f in SIM_FIELDS]
    fmt = ['%d' if f in INT_FIELDS else '%.10g' for f in SIM_FIELDS]
    n = len(self)
    with open(path, 'w', encoding='ascii', newline='\n') as fh:
        fh.write(','.join(SIM_FIELDS) + '\n')
        for start in range(0, n, chunk):
            block = np.column_stack([c[start : start + chunk].astype(float) for c in cols])
            np.savetxt(fh, block, delimiter=',', fmt=fmt)


SimResult = make_dataclass(
    'SimResult',
    [(f, np.ndarray) for f in SIM_FIELDS]
    + [
        ('vehicle_name', str, _dc_field(default='')),
        # 'fixed-point (N iterations)' or 'scalar loop'
        ('solver', str, _dc_field(default='')),
    ],
    eq=False,
    namespace={'__len__': _len, 'as_dict': _as_dict, 'row': _row, 'to_csv': _to_csv},
)
SimResult.__doc__ = (
    'Whole-cycle result: one numpy array per per-step field (SIM_FIELDS; int64 for '
    'INT_FIELDS, float64 else), one row per sample; ``vehicle_name``, ``solver``.'
)
SimResult.__module__ = __name__
