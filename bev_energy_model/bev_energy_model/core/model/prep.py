"""Parameters pre-digested for the step equations (:class:`_Prep`), shared by both paths.

:class:`_Prep` turns a :class:`~bev_energy_model.core.vehicle.VehicleParams` into plain floats
and lookup tables (motor efficiency map or curve, loss map, the battery's OCV and resistance
tables on one union SOC grid) once; :func:`_prep` caches it per vehicle for :func:`simulate`.
"""

from __future__ import annotations

import copy
from dataclasses import fields
from functools import lru_cache

import numpy as np

from ..tables import Map2D, Table1D, union_tables
from ..vehicle import VehicleParams

#: a step whose mean speed is at most this is standstill [m/s] (1 um/s: below it, a sub-normal
#: speed would make motor torques = power / speed overflow; no road load is that small)
MIN_MOVING_SPEED_MPS = 1e-6


class _Prep:
    """Parameters pre-digested into plain floats and lookup tables."""

    def __init__(self, p: VehicleParams):
        self.p = p
        self.M = p.mass_kg
        self.g = p.gravity_mps2
        self.R = p.wheel_radius_m
        self.Mg = p.mass_kg * p.gravity_mps2
        self.frMg = p.rolling_resistance * self.Mg
        self.kaero = 0.5 * p.air_density_kgpm3 * p.drag_coefficient * p.frontal_area_m2
        self.road = p.uses_road_load
        self.A = p.road_load_a_n or 0.0
        self.B = p.road_load_b_npmps or 0.0
        self.C = p.road_load_c_npmps2 or 0.0
        self.J4 = 4.0 * p.wheel_inertia_kgm2
        self.U = p.gear_ratio
        self.egb = p.gearbox_efficiency
        self.Jem = p.motor_inertia_kgm2
        self.Tmax = p.motor_max_torque_nm
        self.Pmax = p.motor_max_power_w
        self.wmax = p.motor_max_speed_radps
        self.Treg = p.regen_max_torque_nm
        self.Preg = p.regen_max_power_w
        self.use_map = p.motor_efficiency_model == 'map'
        if self.use_map:
            self.emap = Map2D(
                p.motor_map_speed_radps, p.motor_map_torque_nm, p.motor_map_efficiency
            )
            self.ecurve = None
        else:
            self.emap = None
            self.ecurve = Table1D(p.motor_curve_power_fraction, p.motor_curve_efficiency)
        # motor loss semantics (see VehicleParams.motor_loss_model)
        self.use_loss = p.motor_loss_model == 'loss_map'
        self.lmap = (
            Map2D(p.motor_loss_map_speed_radps, p.motor_loss_map_torque_nm, p.motor_loss_map_w)
            if self.use_loss
            else None
        )
        # regen power limit vs battery temperature (optional)
        self.rlim = (
            Table1D(p.regen_limit_temperature_c, p.regen_limit_power_w)
            if p.regen_limit_temperature_c
            else None
        )
        self.aux = p.aux_power_w
        self.QAs = 3600.0 * p.capacity_ah
        self.soc_min = p.soc_min
        self.soc_max = p.soc_max
        self.soc0 = p.soc_initial
        self.grid, (self.ocv, self.rd, self.rc) = union_tables(
            [(p.ocv_soc, p.ocv_v), (p.r_dchg_soc, p.r_dchg_ohm), (p.r_chg_soc, p.r_chg_ohm)]
        )
        self.R1 = p.rc_r1_ohm
        self.tau = p.rc_tau_s
        self.Idmax = p.max_discharge_current_a
        self.Icmax = p.max_charge_current_a
        self.Vmin = p.min_voltage_v
        self.Vmax = p.max_voltage_v
        self._floats()

    #: the scalars of the step (a preset may give an integer: a step's outputs are floats, and
    #: the compiled step takes floats; the value is the same)
    _SCALARS = (
        'M', 'g', 'R', 'Mg', 'frMg', 'kaero', 'A', 'B', 'C', 'J4', 'U', 'egb', 'Jem', 'Tmax',
        'Pmax', 'wmax', 'Treg', 'Preg', 'aux', 'QAs', 'soc_min', 'soc_max', 'soc0', 'R1', 'tau',
        'Idmax', 'Icmax', 'Vmin', 'Vmax',
    )  # fmt: skip

    def _floats(self) -> None:
        for k in self._SCALARS:
            setattr(self, k, float(getattr(self, k)))

    #: the parameters a calibrated road load changes (core.calibration.calibrated_vehicle)
    ROAD_LOAD_FIELDS = frozenset(
        (
            'name',
            'mass_kg',
            'rolling_resistance',
            'drag_coefficient',
            'road_load_a_n',
            'road_load_b_npmps',
            'road_load_c_npmps2',
        )
    )

    def with_road_load(self, p: VehicleParams) -> _Prep:
        """The prepared parameters of ``p`` (a vehicle that differs from this one at most in its
        road load and mass), without rebuilding the tables (0.06 ms instead of 0.4 ms); any other
        difference builds them anew."""
        old = self.p
        for f in fields(p):
            if f.name not in self.ROAD_LOAD_FIELDS:
                a, b = getattr(p, f.name), getattr(old, f.name)
                if a is not b and a != b:
                    return _Prep(p)
        q = copy.copy(self)
        q.p = p
        q.M = p.mass_kg
        q.Mg = p.mass_kg * p.gravity_mps2
        q.frMg = p.rolling_resistance * q.Mg
        q.kaero = 0.5 * p.air_density_kgpm3 * p.drag_coefficient * p.frontal_area_m2
        q.A = p.road_load_a_n or 0.0
        q.B = p.road_load_b_npmps or 0.0
        q.C = p.road_load_c_npmps2 or 0.0
        q._floats()
        return q

    def eta(self, w: float, T: float) -> float:
        if self.use_map:
            return self.emap(w, abs(T))
        return self.ecurve(abs(T * w) / self.Pmax)

    def eta_v(self, w: np.ndarray, T: np.ndarray) -> np.ndarray:
        if self.use_map:
            return self.emap.eval_v(w, np.abs(T))
        return self.ecurve.eval_v(np.abs(T * w) / self.Pmax)


@lru_cache(maxsize=32)
def _prep(p: VehicleParams) -> _Prep:
    return _Prep(p)
