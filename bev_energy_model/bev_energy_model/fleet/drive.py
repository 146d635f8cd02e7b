"""One drive of ``bev fleet``: decoded, run through the offline chain, scored: one result row.

:func:`run_task` never raises for a bad input: the row's ``status`` is then the one-line error
(the other drives continue).  Columns (:data:`COLUMNS`, in this order; units in the names):

  name, path, setting            the drive and the setting (``bev fleet sweep``: e.g.
                                 ``energy_model:c_rr=0.01``; ``default`` otherwise)
  status                         ``ok`` or the one-line error
  distance_km, duration_s        the model's distance; last - first drive sample stamp
  mean_speed_kmh                 distance / duration
  battery_energy_wh              the model's terminal energy (energy_totals: the calibrated
                                 chain with calibration apply)
  open_loop_energy_wh            the preset's (uncalibrated) model
  measured_energy_wh             integral of the measured V*I (the EKF's; NaN: no measurements)
  energy_error_pct               (battery - measured) / measured * 100
  model_wh_per_km, measured_wh_per_km
  soc_rmse_pt                    RMSE of the EKF SOC against the reference (the BMS of a TUM
                                 trip, the simulated pack's truth of a bev run bag) [points]
  soc_ref_start, soc_ref_end     the reference SOC at the start / end
  soc_final, soc_final_3sigma    the EKF's last estimate
  range_km, range_lower_km, range_upper_km, range_wh_per_km   the last range estimate
  rolling_factor, aero_factor, mass_factor, aux_offset_w, calibrated_wh_per_km,
  calibration_windows            the last model_calibration (NaN: none)
  battery_temp_c, ambient_temp_c mean measured battery / ambient temperature (NaN: none)
  samples, measurements, rejected, ekf_steps, model_current_steps
  decode_s, chain_s, wall_s      time to decode the input, to run the chain, both [s]
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Dict, Optional

import numpy as np

from ..core.chain.offline import ChainSettings, DriveInput, run_chain
from .inputs import load_drive

COLUMNS = (
    'name', 'path', 'setting', 'status',
    'distance_km', 'duration_s', 'mean_speed_kmh',
    'battery_energy_wh', 'open_loop_energy_wh', 'measured_energy_wh', 'energy_error_pct',
    'model_wh_per_km', 'measured_wh_per_km',
    'soc_rmse_pt', 'soc_ref_start', 'soc_ref_end', 'soc_final', 'soc_final_3sigma',
    'range_km', 'range_lower_km', 'range_upper_km', 'range_wh_per_km',
    'rolling_factor', 'aero_factor', 'mass_factor', 'aux_offset_w', 'calibrated_wh_per_km',
    'calibration_windows',
    'battery_temp_c', 'ambient_temp_c',
    'samples', 'measurements', 'rejected', 'ekf_steps', 'model_current_steps',
    'decode_s', 'chain_s', 'wall_s',
)  # fmt: skip
#: text columns (the others are numbers)
TEXT_COLUMNS = ('name', 'path', 'setting', 'status')
INT_COLUMNS = (
    'calibration_windows', 'samples', 'measurements', 'rejected', 'ekf_steps',
    'model_current_steps',
)  # fmt: skip


@dataclass
class Task:
    """One drive under one setting: the model's and the EKF's settings resolved by the driver
    (``soc0_given``: the model's soc0 was set - else a real trip starts at its first BMS SoC, as
    bev replay does)."""

    name: str
    path: str
    setting: str
    settings: ChainSettings
    soc0_given: bool
    extra: Optional[Dict[str, Any]] = None  # columns of a sweep (the swept values)

    @property
    def key(self) -> tuple:
        return (self.name, self.setting)


def empty_row(task: Task, status: str) -> Dict[str, Any]:
    row: Dict[str, Any] = {c: math.nan for c in COLUMNS}
    row.update(name=task.name, path=task.path, setting=task.setting, status=status)
    for c in INT_COLUMNS:
        row[c] = 0
    row.update(task.extra or {})
    return row


def run_task(task: Task) -> Dict[str, Any]:
    """The result row of one task (see the module doc)."""
    t0 = time.perf_counter()
    try:
        drive, info = load_drive(task.path)
    except (ValueError, OSError) as exc:
        row = empty_row(task, _one_line(exc))
        row['wall_s'] = time.perf_counter() - t0
        return row
    t1 = time.perf_counter()
    settings = task.settings
    if not task.soc0_given and info.get('soc_ref') is not None:
        mv = dict(settings.model_values)
        mv['soc0'] = round(info['soc_ref'], 6)  # as bev replay starts a real trip
        settings = ChainSettings(
            mv, settings.ekf_values, settings.ekf_vehicle, settings.ekf_config,
            settings.range_config,
        )  # fmt: skip
    try:
        res = run_chain(drive, settings)
    except Exception as exc:  # noqa: BLE001 - a drive the chain cannot take is an error row
        row = empty_row(task, f'error in the chain: {type(exc).__name__}: {_one_line(exc)}')
        row['wall_s'] = time.perf_counter() - t0
        return row
    t2 = time.perf_counter()
    row = score(task, drive, res)
    row['decode_s'] = t1 - t0
    row['chain_s'] = t2 - t1
    row['wall_s'] = t2 - t0
    return row


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def score(task: Task, drive: DriveInput, res) -> Dict[str, Any]:
    """The row of a drive that ran (see the module doc)."""
    row = empty_row(task, 'ok')
    if res.accepted == 0:
        row['status'] = 'no drive sample accepted by the model'
    last = res.last_row
    if last is not None:
        dist_km = last.distance_m / 1000.0
        dur = res.last_t - res.first_t
        row.update(
            distance_km=dist_km,
            duration_s=dur,
            mean_speed_kmh=dist_km / (dur / 3600.0) if dur > 0 else math.nan,
            battery_energy_wh=last.battery_energy_wh,
            open_loop_energy_wh=res.last_open_loop.battery_energy_wh,
            model_wh_per_km=last.battery_energy_wh / dist_km if dist_km >= 0.1 else math.nan,
        )
    meas = res.measured_energy_wh
    row['measured_energy_wh'] = meas
    if math.isfinite(meas) and last is not None:
        if abs(meas) > 1e-9:
            row['energy_error_pct'] = (last.battery_energy_wh - meas) / meas * 100.0
        if row['distance_km'] >= 0.1:
            row['measured_wh_per_km'] = meas / row['distance_km']
    if len(res.est_t) and len(drive.ref_t):
        lo, hi = drive.ref_t[0], drive.ref_t[-1]
        m = (res.est_t >= lo) & (res.est_t <= hi)
        if m.any():
            ref = np.interp(res.est_t[m], drive.ref_t, drive.ref_soc)
            row['soc_rmse_pt'] = float(np.sqrt(np.mean((res.est_soc[m] - ref) ** 2)) * 100.0)
        row['soc_ref_start'] = float(drive.ref_soc[0])
        row['soc_ref_end'] = float(drive.ref_soc[-1])
    est = res.last_estimate
    if est is not None:
        row['soc_final'] = est.soc
        row['soc_final_3sigma'] = 3.0 * math.sqrt(max(est.soc_variance, 0.0))
    r = res.last_range
    if r is not None:
        row.update(
            range_km=r.range_m / 1000.0,
            range_lower_km=r.range_lower_m / 1000.0,
            range_upper_km=r.range_upper_m / 1000.0,
            range_wh_per_km=r.consumption_wh_per_km,
        )
    w = res.last_window
    if w is not None:
        c = w.calibration.msg_fields()
        row.update(
            rolling_factor=c['rolling_factor'],
            aero_factor=c['aero_factor'],
            mass_factor=c['mass_factor'],
            aux_offset_w=c['aux_offset_w'],
            calibrated_wh_per_km=w.consumption_wh_per_km,
        )
    row['calibration_windows'] = res.windows
    temp = drive.temperature_c[np.isfinite(drive.temperature_c)]
    if len(temp):
        row['battery_temp_c'] = float(temp.mean())
    amb = (
        drive.ambient_c[np.isfinite(drive.ambient_c)] if len(drive.ambient_c) else drive.ambient_c
    )
    if len(amb):
        row['ambient_temp_c'] = float(amb.mean())
    row.update(
        samples=res.samples,
        measurements=res.measurements,
        rejected=sum(res.rejected.values()),
        ekf_steps=res.ekf_steps,
        model_current_steps=res.model_current_steps,
    )
    return row
