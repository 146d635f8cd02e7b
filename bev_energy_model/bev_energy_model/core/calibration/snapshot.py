"""A snapshot of the calibration (:class:`Calibration`): what consumers and the message need."""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Dict, Tuple

import numpy as np

from ..vehicle import VehicleParams
from .chain import calibrated_vehicle


@dataclass(frozen=True)
class Calibration:
    """A snapshot of the calibration: what a consumer needs to run the calibrated chain and what
    a ``bev_msgs/ModelCalibration`` message carries.

    ``values``/``std``: every state (names in :data:`CALIBRATION_NAMES` order, those the
    configuration has); ``excitation``: ``1 - var/prior var`` per road-load and aux state (0 =
    nothing learned beyond the prior, 1 = fully determined by the data; the height states are
    not listed); ``covariance``: the full state covariance (row-major, ``names`` order);
    ``distance_m``/``time_s``: distance and time learned over (valid windows since the start);
    ``distance_since_start_m``/``time_since_start_s``: the clocks of the start-up transients;
    ``charging_samples``: measured samples left out as external charging (a standstill with the
    battery charging, ``CalibrationConfig.charging_power_w``)."""

    names: Tuple[str, ...]
    values: Dict[str, float]
    std: Dict[str, float]
    excitation: Dict[str, float]
    covariance: Tuple[Tuple[float, ...], ...]
    distance_m: float
    time_s: float
    distance_since_start_m: float
    time_since_start_s: float
    cold_length_m: float
    start_time_s: float
    updates: int
    rejected: int
    changes: int
    invalid: int
    noise_scale: float
    charging_samples: int = 0  # measured samples left out as external charging

    @property
    def rolling(self) -> float:
        return self.values.get('rolling', 1.0)

    @property
    def aero(self) -> float:
        return self.values.get('aero', 1.0)

    @property
    def mass(self) -> float:
        return self.values.get('mass', 1.0)

    def vehicle(self, base: VehicleParams) -> VehicleParams:
        """The calibrated parameter set (warm road load; see :func:`calibrated_vehicle`)."""
        return calibrated_vehicle(base, self.rolling, self.aero, self.mass)

    def aux_offset_w(self, dt_ahead_s: float = 0.0) -> float:
        """Unlogged aux draw [W] ``dt_ahead_s`` after the snapshot (aux_w + the decaying
        start-up draw); add it to the logged aux power when running the calibrated chain."""
        a = self.values.get('aux_w', 0.0)
        if 'aux_start_w' in self.values and self.start_time_s > 0:
            t = self.time_since_start_s + max(float(dt_ahead_s), 0.0)
            a += self.values['aux_start_w'] * math.exp(-t / self.start_time_s)
        return a

    def rolling_cold_factor(self, d_ahead_m: float = 0.0) -> float:
        """The cold-start excess of the rolling factor ``d_ahead_m`` after the snapshot."""
        if 'rolling_cold' not in self.values or self.cold_length_m <= 0:
            return 0.0
        d = self.distance_since_start_m + max(float(d_ahead_m), 0.0)
        return self.values['rolling_cold'] * math.exp(-d / self.cold_length_m)

    def cov(self) -> np.ndarray:
        return np.array(self.covariance, dtype=float)

    def msg_fields(
        self,
        consumption_wh_per_km: float = 0.0,
        consumption_std_wh_per_km: float = 0.0,
        reference_cycle: str = '',
    ) -> Dict[str, object]:
        """Exactly the fields of ``bev_msgs/ModelCalibration`` (header aside), Python types, for
        a node to copy (states the configuration lacks: reference value, std 0, excitation 0).
        The consumption on a reference drive is the caller's (:class:`.ReferenceConsumption`:
        it depends on the aux draw ahead, which the snapshot does not know)."""
        v, s, e = self.values, self.std, self.excitation
        out = {}
        for key, name in (('rolling', 'rolling'), ('aero', 'aero'), ('mass', 'mass')):
            out[f'{key}_factor'] = float(v.get(name, 1.0))
            out[f'{key}_factor_std'] = float(s.get(name, 0.0))
            out[f'{key}_excitation'] = float(e.get(name, 0.0))
        out['aux_offset_w'] = float(self.aux_offset_w())
        out['aux_steady_w'] = float(v.get('aux_w', 0.0))
        out['aux_offset_std_w'] = float(s.get('aux_w', 0.0))
        out['aux_excitation'] = float(e.get('aux_w', 0.0))
        out['rolling_cold_excess'] = float(self.rolling_cold_factor())
        out['height_error_m'] = float(v.get('height_m', 0.0))
        out['height_error_std_m'] = float(s.get('height_m', 0.0))
        out['distance_learned_m'] = float(self.distance_m)
        out['time_learned_s'] = float(self.time_s)
        out['updates'] = int(self.updates)
        out['rejected_windows'] = int(self.rejected)
        out['changes_detected'] = int(self.changes)
        out['invalid_samples'] = int(self.invalid)
        out['noise_scale'] = float(self.noise_scale)
        out['consumption_wh_per_km'] = float(consumption_wh_per_km)
        out['consumption_std_wh_per_km'] = float(consumption_std_wh_per_km)
        out['reference_cycle'] = str(reference_cycle)
        return out

    def as_dict(self) -> Dict[str, object]:
        """JSON-ready summary (what ``bev forecast --json`` prints)."""
        return {
            'values': dict(self.values),
            'std': dict(self.std),
            'excitation': dict(self.excitation),
            'aux_offset_w': self.aux_offset_w(),
            'distance_learned_m': self.distance_m,
            'time_learned_s': self.time_s,
            'updates': self.updates,
            'rejected_windows': self.rejected,
            'changes_detected': self.changes,
            'invalid_samples': self.invalid,
            'charging_samples': self.charging_samples,
            'noise_scale': self.noise_scale,
        }
