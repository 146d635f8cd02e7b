"""The backward chain's sensitivity to the road load (:class:`ChainGain`) and the calibrated
parameter set (:func:`calibrated_vehicle`); see the package doc."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..model import (
    LIMIT_BATTERY_CURRENT,
    LIMIT_BATTERY_POWER,
    LIMIT_MOTOR_POWER,
    LIMIT_MOTOR_SPEED,
    LIMIT_MOTOR_TORQUE,
    LIMIT_REGEN,
)
from ..model import kernel as _mk
from ..tables import Map2D, Table1D
from ..vehicle import VehicleParams

#: model limits that pin the battery terminal power (it no longer follows the aux draw)
BATTERY_LIMIT_BITS = LIMIT_BATTERY_CURRENT | LIMIT_BATTERY_POWER

#: model limits that make the battery power insensitive to the road load (the friction brakes or
#: a limit take the difference)
CLAMP_BITS = (
    LIMIT_MOTOR_TORQUE
    | LIMIT_MOTOR_POWER
    | LIMIT_MOTOR_SPEED
    | LIMIT_BATTERY_CURRENT
    | LIMIT_BATTERY_POWER
    | LIMIT_REGEN
)


class ChainGain:
    """``dP_battery / dP_wheel`` of the backward chain at a model row's operating point.

    Gearbox: ``1/eta_gb`` in traction, ``eta_gb`` when braking (the model's convention); motor +
    inverter: ``dP_el/dP_mech = dP_el/dT / w`` by a central secant of ``+-h_nm`` on the preset's
    loss map (``P_el = T w + P_loss(w, |T|)``) or efficiency map / curve.  0 at standstill and
    where the model clamps (see the module doc)."""

    def __init__(self, vehicle: VehicleParams, h_nm: float = 0.5):
        self.h = float(h_nm)
        self.egb = vehicle.gearbox_efficiency
        self.use_loss = vehicle.motor_loss_model == 'loss_map'
        self.pmax = vehicle.motor_max_power_w
        self.lmap = self.emap = self.ecurve = None
        if self.use_loss:
            self.lmap = Map2D(
                vehicle.motor_loss_map_speed_radps,
                vehicle.motor_loss_map_torque_nm,
                vehicle.motor_loss_map_w,
            )
        elif vehicle.motor_efficiency_model == 'map':
            self.emap = Map2D(
                vehicle.motor_map_speed_radps,
                vehicle.motor_map_torque_nm,
                vehicle.motor_map_efficiency,
            )
        else:
            self.ecurve = Table1D(
                vehicle.motor_curve_power_fraction, vehicle.motor_curve_efficiency
            )
        self._k = _mk.load_gain()  # the compiled gain (the same numbers), where it can
        self._kargs = _mk.pack_gain(self) if self._k is not None else None

    def _pe(self, w: float, T: float) -> float:
        pm = T * w
        if self.lmap is not None:
            return pm + self.lmap(w, abs(T))
        eta = self.emap(w, abs(T)) if self.emap is not None else self.ecurve(abs(pm) / self.pmax)
        return pm / eta if pm >= 0.0 else pm * eta

    def _pe_v(self, w: np.ndarray, T: np.ndarray) -> np.ndarray:
        pm = T * w
        if self.lmap is not None:
            return pm + self.lmap.eval_v(w, np.abs(T))
        if self.emap is not None:
            eta = self.emap.eval_v(w, np.abs(T))
        else:
            eta = self.ecurve.eval_v(np.abs(pm) / self.pmax)
        return np.where(pm >= 0.0, pm / eta, pm * eta)

    def __call__(self, w: float, T: float, pwd: float, mode: int, limits: int) -> float:
        """Gain of one row (motor speed, motor torque, wheel power demand, mode, limits)."""
        if mode == 0 or (limits & CLAMP_BITS) or not w > 0.0:
            return 0.0
        if self._k is not None:
            return self._k(*self._kargs, float(w), float(T), float(pwd))
        h = self.h
        dm = (self._pe(w, T + h) - self._pe(w, T - h)) / (2.0 * h * w)
        return dm / self.egb if pwd >= 0.0 else dm * self.egb

    def v(self, w, T, pwd, mode, limits) -> np.ndarray:
        """Vectorized :meth:`__call__` (same arithmetic)."""
        w = np.asarray(w, dtype=float)
        T = np.asarray(T, dtype=float)
        h = self.h
        ws = np.where(w > 0.0, w, 1.0)
        dm = (self._pe_v(ws, T + h) - self._pe_v(ws, T - h)) / (2.0 * h * ws)
        g = np.where(np.asarray(pwd) >= 0.0, dm / self.egb, dm * self.egb)
        bad = (np.asarray(mode) == 0) | ((np.asarray(limits) & CLAMP_BITS) != 0) | ~(w > 0.0)
        return np.where(bad, 0.0, g)


def calibrated_vehicle(
    vehicle: VehicleParams, rolling: float = 1.0, aero: float = 1.0, mass: float = 1.0
) -> VehicleParams:
    """The preset with its road load corrected (``dataclasses.replace``): the rolling force times
    ``rolling`` (``c_rr`` scaled so that ``c_rr M g`` is, with the mass corrected too), C_d times
    ``aero`` (frontal area kept), the mass times ``mass``; EPA road load: A times ``rolling``,
    B and C times ``aero``.  The name gets a ``+calibrated`` suffix."""
    name = vehicle.name if vehicle.name.endswith('+calibrated') else vehicle.name + '+calibrated'
    if vehicle.uses_road_load:
        return replace(
            vehicle,
            name=name,
            road_load_a_n=vehicle.road_load_a_n * rolling,
            road_load_b_npmps=vehicle.road_load_b_npmps * aero,
            road_load_c_npmps2=vehicle.road_load_c_npmps2 * aero,
            mass_kg=vehicle.mass_kg * mass,
        )
    return replace(
        vehicle,
        name=name,
        rolling_resistance=vehicle.rolling_resistance * rolling / mass,
        drag_coefficient=vehicle.drag_coefficient * aero,
        mass_kg=vehicle.mass_kg * mass,
    )
