"""The streaming path: one model step in plain floats (:func:`_scalar_step`) and
:class:`StreamingModel`, which keeps the state between steps and the running totals.

:func:`_scalar_step` is the reference implementation of the equations of the package docstring
(wheels -> gearbox -> motor -> battery, then back to the wheels when a limit binds); the
vectorized path (``vectorized.py``) computes the same numbers for whole arrays and falls back to
looping over this function.  No numpy in the step: a few microseconds (~1 us compiled).

The step's values come back as a tuple in SIM_FIELDS order (StepResult's first fields).  The
running totals (CUMULATIVE_FIELDS) are added inside the step from its named local powers, at
the ``_C_*`` positions taken from the field table at import time - nothing is read back from
the tuple by position.

:class:`StreamingModel` runs the same step compiled (:mod:`.kernel`, numba; the same numbers to
the last bit) where it can; :func:`_scalar_step` stays the reference and the vectorized path's
loop.
"""

from __future__ import annotations

import math
from typing import Optional

import numpy as np

from ..inputs import DEFAULT_LIMITS, InputError, InputLimits, check_sample
from ..vehicle import VehicleParams
from . import kernel as _kernel
from .fields import (
    CUMULATIVE_FIELDS,
    LIMIT_BATTERY_CURRENT,
    LIMIT_BATTERY_POWER,
    LIMIT_MOTOR_POWER,
    LIMIT_MOTOR_SPEED,
    LIMIT_MOTOR_TORQUE,
    LIMIT_REGEN,
    LIMIT_SOC,
    MODE_BRAKING,
    MODE_STANDSTILL,
    MODE_TRACTION,
    StepResult,
)
from .prep import MIN_MOVING_SPEED_MPS, _Prep

__all__ = ['StreamingModel']

# positions of the running totals in StreamingModel._cum (CUMULATIVE_FIELDS order)
_CUM = {name: i for i, name in enumerate(CUMULATIVE_FIELDS)}
_C_BATTERY_ENERGY = _CUM['battery_energy_wh']
_C_BATTERY_INTERNAL = _CUM['battery_internal_energy_wh']
_C_REGEN = _CUM['regen_wh']
_C_WHEEL_TRACTION = _CUM['wheel_traction_wh']
_C_WHEEL_BRAKING = _CUM['wheel_braking_wh']
_C_GEARBOX_LOSS = _CUM['gearbox_loss_wh']
_C_MOTOR_LOSS = _CUM['motor_loss_wh']
_C_BATTERY_LOSS = _CUM['battery_loss_wh']
_C_FRICTION_BRAKE = _CUM['friction_brake_wh']
_C_ROTOR_KE = _CUM['rotor_ke_wh']
_C_AUX = _CUM['aux_wh']
_C_SHORTFALL = _CUM['shortfall_wh']
del _CUM

_MODE, _LIMITS, _ROW = _kernel.MODE_INDEX, _kernel.LIMITS_INDEX, _kernel.N_ROW
_new_tuple = tuple.__new__

#: regen clipped above the maximum motor speed (no torque available at all)
_REGEN_OVERSPEED = LIMIT_REGEN | LIMIT_MOTOR_SPEED


class StreamingModel:
    """Step-by-step model (plain floats, no numpy in the step).

    The first :meth:`step` after construction, :meth:`reset` or :meth:`restart_clock` is a
    start row (dt = 0).  ``step`` raises :class:`~bev_energy_model.core.inputs.InputError` (a
    ValueError; ``reason`` names the rule) for a sample that breaks an input rule of ``limits``
    (core.inputs: non-finite, negative or too high speed, too large grade, aux power out of
    range, time not increasing or by less than ``min_dt_s``, |dv/dt| above ``max_accel_mps2``);
    the state is then unchanged.
    """

    def __init__(
        self,
        vehicle: VehicleParams,
        soc0: Optional[float] = None,
        limits: InputLimits = DEFAULT_LIMITS,
    ):
        self.vehicle = vehicle
        self.limits = limits
        self._P = _Prep(vehicle)
        self._k = _kernel.load_kernel()  # the compiled step (None: _scalar_step in Python)
        self._kargs = _kernel.pack(self._P) if self._k is not None else None
        self._kout = np.zeros(_kernel.N_OUT)
        self.reset(soc0)

    def reset(self, soc0: Optional[float] = None) -> None:
        P = self._P
        s0 = P.soc0 if soc0 is None else float(soc0)
        if not 0.0 <= s0 <= 1.0 or not math.isfinite(s0):
            raise ValueError(f'soc0 must be in [0, 1], got {soc0!r}')
        self.soc0 = s0
        self._soc = s0
        self._vrc = 0.0
        self._q = 0.0
        self._t = None
        self._v = 0.0
        self._dist = 0.0
        n = len(CUMULATIVE_FIELDS)
        self._cum = np.zeros(n) if self._k is not None else [0.0] * n

    def restart_clock(self) -> None:
        """Restart the time base and keep the state (SOC, RC voltage, distance, totals): the next
        step is a start row (dt = 0).  For a gap in the input that must not be integrated as one
        step (nobody knows what the vehicle did in it)."""
        self._t = None

    def set_vehicle(self, vehicle: VehicleParams) -> None:
        """Continue with another parameter set, keeping the state: SOC, RC voltage, time, speed,
        distance and the running totals (a calibrated road load, ``core.calibration``).  The next
        step integrates from the last sample with the new parameters.  SOC stays continuous: with
        a different capacity the coulomb count is re-based at the present SOC."""
        P = self._P.with_road_load(vehicle)
        if P.QAs != self._P.QAs:
            self.soc0 = self._soc
            self._q = 0.0
        self.vehicle = vehicle
        self._P = P
        if self._k is not None:
            self._kargs = _kernel.pack(P)

    @property
    def soc(self) -> float:
        return self._soc

    @property
    def distance_m(self) -> float:
        """Distance driven since the start [m]."""
        return self._dist

    @property
    def rc_voltage_v(self) -> float:
        return self._vrc

    def step(
        self,
        time_s: float,
        speed_mps: float,
        grade_rad: float = 0.0,
        aux_power_w: Optional[float] = None,
        battery_temperature_c: Optional[float] = None,
    ) -> StepResult:
        """``battery_temperature_c`` (optional) applies the preset's regen power limit vs
        battery temperature (``regen_power_limit_vs_temperature``); None = no change."""
        t = float(time_s)
        v1 = float(speed_mps)
        th = float(grade_rad) if grade_rad is not None else 0.0
        aux_in = None if aux_power_w is None else float(aux_power_w)
        t_prev = self._t
        why = check_sample(
            self.limits, t, v1, th, aux_in, t_prev, None if t_prev is None else self._v
        )
        if why is not None:
            raise InputError(*why)
        P = self._P
        aux = P.aux if aux_in is None else aux_in
        dt = 0.0 if t_prev is None else t - t_prev
        preg = P.Preg
        if battery_temperature_c is not None and P.rlim is not None:
            tb = float(battery_temperature_c)
            if not math.isfinite(tb):
                raise ValueError(f'non-finite battery_temperature_c={battery_temperature_c!r}')
            x = P.rlim(tb)
            if x < preg:
                preg = x
        if self._k is not None:
            o = self._kout
            self._k(
                *self._kargs, self._v, v1, dt, th, aux, self._soc, self._vrc, self._q, t,
                self._dist, self.soc0, preg, self._cum, o,
            )  # fmt: skip
            r = o.tolist()  # the StepResult's fields, then the state
            r[_MODE] = int(r[_MODE])
            r[_LIMITS] = int(r[_LIMITS])
            self._t = t
            self._v = v1
            self._soc, self._vrc, self._q, self._dist = r[_ROW:]
            del r[_ROW:]
            return _new_tuple(StepResult, r)  # = StepResult(*r), without the 49 arguments
        row = _scalar_step(
            P,
            self._v,
            v1,
            dt,
            th,
            aux,
            self._soc,
            self._vrc,
            self._q,
            t,
            self._dist,
            self.soc0,
            preg,
            self._cum,
        )
        (vals, soc, vrc, q, dist) = row
        self._t = t
        self._v = v1
        self._soc = soc
        self._vrc = vrc
        self._q = q
        self._dist = dist
        return StepResult(*vals, *self._cum)


def _scalar_step(
    P: _Prep, v0, v1, dt, th, aux, soc_prev, vrc, q, t, dist, soc0, preg=None, cum=None
):
    """One step in plain floats.  Returns (the step's values in SIM_FIELDS order, soc, vrc, q,
    dist); with ``cum`` (a list in CUMULATIVE_FIELDS order) it also adds the step's energies to
    the running totals, from the named locals."""
    lim = 0
    if preg is None:
        preg = P.Preg
    vm = 0.5 * (v0 + v1)
    if dt > 0.0 and vm > MIN_MOVING_SPEED_MPS:
        moving = True
        v2 = (v0 * v0 + v0 * v1 + v1 * v1) / 3.0
        a = (v1 - v0) / dt
        if P.road:
            f_roll = P.A
            f_aero = P.B * vm + P.C * v2
        else:
            f_roll = P.frMg * math.cos(th)
            f_aero = P.kaero * v2
        f_grade = P.Mg * math.sin(th)
        f_in = P.M * a
        f_t = f_roll + f_aero + f_grade + f_in
        R = P.R
        ww = vm / R
        aw = a / R
        tw = f_t * R + P.J4 * aw
        pwd = tw * ww
        wm = P.U * ww
        awm = P.U * aw
        egb = P.egb
        pgb_d = pwd / egb if pwd >= 0.0 else pwd * egb
        tgb_d = pgb_d / wm
        Jaw = P.Jem * awm
        tdem = tgb_d + Jaw
        if wm > P.wmax:
            tup = 0.0
            tlo = 0.0
            over = True
            pbind = False
        else:
            over = False
            tup = P.Tmax
            pbind = False
            x = P.Pmax / wm
            if x < tup:
                tup = x
                pbind = True
            tlo = tup
            if P.Treg < tlo:
                tlo = P.Treg
            x = preg / wm
            if x < tlo:
                tlo = x
        if tdem > tup:
            T = tup
            clamped = True
            lim |= (
                LIMIT_MOTOR_SPEED if over else (LIMIT_MOTOR_POWER if pbind else LIMIT_MOTOR_TORQUE)
            )
        elif tdem < -tlo:
            T = -tlo
            clamped = True
            lim |= _REGEN_OVERSPEED if over else LIMIT_REGEN
        else:
            T = tdem
            clamped = False
        pm = T * wm
        if P.use_loss:
            pe = pm + P.lmap(wm, abs(T))
            if pm > 0.0:
                eta = pm / pe
            elif pm < 0.0 and pe < 0.0:
                eta = pe / pm
            else:
                eta = 0.0
        else:
            eta = P.eta(wm, T)
            pe = pm / eta if pm >= 0.0 else pm * eta
        mode = MODE_TRACTION if pwd >= 0.0 else MODE_BRAKING
    else:
        moving = False
        a = (v1 - v0) / dt if dt > 0.0 else 0.0
        f_roll = f_aero = f_grade = f_in = f_t = tw = ww = pwd = 0.0
        wm = awm = Jaw = T = pm = pe = tgb_d = pgb_d = 0.0
        eta = 0.0 if P.use_loss else P.eta(0.0, 0.0)
        clamped = False
        mode = MODE_STANDSTILL
    if dt <= 0.0:
        aux = 0.0
    pbd = pe + aux
    # ---- battery ----
    grid = P.grid
    i, w = grid.index(soc_prev)
    ocv = P.ocv.at(i, w)
    E = ocv - vrc
    blim = 0
    if dt <= 0.0:
        R0 = P.rd.at(i, w)
        I = 0.0
        pb = 0.0
        limited = 0
    else:
        R0 = P.rd.at(i, w) if pbd >= 0.0 else P.rc.at(i, w)
        den = E + math.sqrt(max(E * E - 4.0 * R0 * pbd, 0.0))
        Ir = 2.0 * pbd / den if den > 0.0 else 0.0
        pb = pbd
        I = Ir
        limited = 0
        if pbd >= 0.0:
            icap = P.Idmax
            code = LIMIT_BATTERY_CURRENT
            x = (E - P.Vmin) / R0
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = E / (2.0 * R0)
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = (soc_prev - P.soc_min) * P.QAs / dt
            if x < icap:
                icap = x
                code = LIMIT_SOC
            if icap < 0.0:
                icap = 0.0
            if Ir > icap:
                I = icap
                pb = icap * E - icap * icap * R0
                limited = 1
                blim = code
        else:
            icap = P.Icmax
            code = LIMIT_BATTERY_CURRENT
            x = (P.Vmax - E) / R0
            if x < icap:
                icap = x
                code = LIMIT_BATTERY_POWER
            x = (P.soc_max - soc_prev) * P.QAs / dt
            if x < icap:
                icap = x
                code = LIMIT_SOC
            if icap < 0.0:
                icap = 0.0
            if Ir < -icap:
                I = -icap
                pb = -(icap * E + icap * icap * R0)
                limited = 2
                blim = code | LIMIT_REGEN
    lim |= blim
    if limited == 1:
        if pe <= 0.0:
            aux_d = pb - pe
        else:
            pe_new = pb - aux
            if pe_new < 0.0:
                pe_new = 0.0
            aux_d = pb - pe_new
            pe = pe_new
            pm = pe * eta
            T = pm / wm
            clamped = True
    elif limited == 2:
        aux_d = aux
        pe = pb - aux
        pm = pe / eta if eta > 0.0 else pe
        T = pm / wm
        clamped = True
    else:
        aux_d = aux
    # ---- back to the wheels ----
    if moving:
        rotor = Jaw * wm
        if clamped:
            pgb = (T - Jaw) * wm
            pwdel = pgb * P.egb if pgb >= 0.0 else pgb / P.egb
        else:
            pgb = pgb_d
            pwdel = pwd
        gbl = pgb - pwdel
        diff = pwdel - pwd
        if diff > 0.0:
            fric = diff
            short = 0.0
            pwr = pwd
        else:
            fric = 0.0
            short = 0.0 - diff
            pwr = pwdel
    else:
        rotor = gbl = fric = short = pwr = 0.0
    mloss = pe - pm
    vt = E - I * R0
    pint = ocv * I
    bloss = I * I * R0 + vrc * I
    resid = pint - (pwr + fric + rotor + gbl + mloss + aux_d + bloss)
    # ---- state update ----
    if dt > 0.0:
        if cum is not None:  # the running totals of StreamingModel [Wh] (see FIELDS)
            k = dt / 3600.0
            cum[_C_BATTERY_ENERGY] += pb * k
            cum[_C_BATTERY_INTERNAL] += pint * k
            if pb < 0.0:
                cum[_C_REGEN] -= pb * k
            if pwr > 0.0:
                cum[_C_WHEEL_TRACTION] += pwr * k
            else:
                cum[_C_WHEEL_BRAKING] -= pwr * k
            cum[_C_GEARBOX_LOSS] += gbl * k
            cum[_C_MOTOR_LOSS] += mloss * k
            cum[_C_BATTERY_LOSS] += bloss * k
            cum[_C_FRICTION_BRAKE] += fric * k
            cum[_C_ROTOR_KE] += rotor * k
            cum[_C_AUX] += aux_d * k
            cum[_C_SHORTFALL] += short * k
        x = dt / P.tau
        vrc_new = vrc * math.exp(-x) - P.R1 * math.expm1(-x) * I
        q = q + I * dt
        soc = soc0 - q / P.QAs
        dist = dist + vm * dt
    else:
        vrc_new = vrc
        soc = soc_prev
    if soc < 0.0:
        if soc < -1e-12:
            lim |= LIMIT_SOC
        soc = 0.0
    elif soc > 1.0:
        if soc > 1.0 + 1e-12:
            lim |= LIMIT_SOC
        soc = 1.0
    vals = (
        t,
        dt,
        v1,
        a,
        dist,
        th,
        f_roll,
        f_aero,
        f_grade,
        f_in,
        f_t,
        tw,
        ww,
        pwd,
        pwr,
        gbl,
        wm,
        T,
        eta,
        pm,
        pe,
        mloss,
        rotor,
        fric,
        short,
        aux_d,
        pb,
        I,
        vt,
        ocv,
        vrc_new,
        pint,
        bloss,
        soc,
        mode,
        lim,
        resid,
    )
    return vals, soc, vrc_new, q, dist
