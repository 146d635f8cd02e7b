"""The SOC EKF at rest: at-rest readings of the voltage (cold start, after a resumed state),
the RC polarisation prior of a pack found in use, and persistence across a rest
(:meth:`RestReadings.export_state`, :meth:`RestReadings.resume`, :meth:`RestReadings.relax`).

A mixin of :class:`.soc_ekf.SocEkf` (it works on the filter's state, configuration and
tables); the model and the reasoning behind each reading are in :mod:`.soc_ekf`'s docstring.
"""

from __future__ import annotations

import math
from typing import Dict, Optional, Tuple

import numpy as np

from .output import (
    EVENT_COLD_START,
    EVENT_REST_COLD_START,
    EVENT_REST_READING,
    EkfOutput,
    ResumeReport,
    _finite,
)


class RestReadings:
    """At-rest readings and persistence of :class:`~.soc_ekf.SocEkf` (see the module doc)."""

    def _sb_rest(self) -> float:
        """sigma of the model error b of a pack at rest [V]."""
        r = self.cfg.rest_model_error_std_v
        return r * self._widen if r > 0.0 else self._sb

    def _rc_prior(self, I: float) -> Tuple[float, float]:
        """Variance added to v1 and v2 for an unknown polarisation at wake-up / after a rest."""
        cfg = self.cfg
        a = abs(I)
        if cfg.cold_start_load_whole_current:
            fr = cfg.cold_start_load_fraction * a if a > cfg.cold_start_rest_current_a else 0.0
        else:
            fr = cfg.cold_start_load_fraction * max(0.0, a - cfg.cold_start_rest_current_a)
        v1 = (cfg.cold_start_relax_std_v * self._trc) ** 2 + (fr * self._r1 * self._trc) ** 2
        v2 = (cfg.cold_start_relax_std_v * self._trc2) ** 2 + (
            fr * cfg.rc2_r_ohm * self._trc2
        ) ** 2
        return v1, v2

    def _cold_state(self, I: float, keep=None):
        """Prior of a cold start: SOC diffuse, RC relaxed (+ load term), h from the config,
        b ~ N(0, sigma_b^2), R0 / capacity states kept from ``keep`` (x, P) when given."""
        cfg = self.cfg
        n = self.n
        x = [0.0] * n
        p = [0.0] * n
        x[0] = 0.5 * (cfg.soc_min + cfg.soc_max)
        p[0] = 1.0  # diffuse: (100 points)^2
        v1, v2 = self._rc_prior(I)
        p[1] = v1
        if self._i2 >= 0:
            p[self._i2] = v2
        if self._ih >= 0:
            x[self._ih] = cfg.cold_start_hysteresis
            p[self._ih] = cfg.p0_hysteresis_std**2
        if self._ib >= 0:
            p[self._ib] = max(self._sb_rest(), 1e-6) ** 2
        for i, sd in ((self._ir, cfg.p0_r0_scale_std), (self._ic, cfg.p0_capacity_scale_std)):
            if i >= 0:
                x[i] = 1.0
                p[i] = sd * sd
        P = [[p[i] if i == j else 0.0 for j in range(n)] for i in range(n)]
        if keep is not None:
            kx, kP = keep
            for i in (self._ir, self._ic):
                if i >= 0:
                    x[i] = kx[i]
                    P[i][i] = kP[i][i]
        return x, P

    def _read_at_rest(self, x, P, z: float, I: float, unknown_history: bool = True):
        """One at-rest reading: SOC that explains z (model inverted, other states as in x) when
        the prior is diffuse, then the update with the reading's noise (consider rows zeroed,
        no gate, no evidence bound; ``unknown_history``: see :meth:`_r_rest`).  Returns x, P,
        y, S."""
        if P[0][0] >= 0.25:  # diffuse prior: put the mean where the model explains z
            x = list(x)
            x[0] = self._soc_explaining(z, I, x)
        h, H, r0t = self._measurement(x, I)
        Rv = self._r_rest(unknown_history)
        PHt, S = self._gain(P, H, Rv)
        y = z - h
        x, P, _ = self._apply(x, P, PHt, S, Rv, y, H)
        return x, P, y, S

    def _r_rest(self, unknown_history: bool = True) -> float:
        """Variance of one at-rest reading [V^2]: the sensor, the reading's own noise and, when
        the history before the rest is unknown (a cold start; a resumed state the reading
        contradicts: charged or used while off) and the filter has no h state, the hysteresis
        (``rest_hysteresis_v`` at the temperature: which side of it the pack is on; with an h
        state its prior is in P)."""
        cfg = self.cfg
        Rv = cfg.voltage_noise_std_v**2 + cfg.cold_start_voltage_std_v**2
        if unknown_history and self._ih < 0 and cfg.rest_hysteresis_v > 0.0:
            Rv += self._h_rest**2
        return Rv

    def _rest_unknown(self) -> Tuple[float, float]:
        """Share of the v1, v2 polarisation a resumed state cannot know: what the rest let
        change, 1 - exp(-rest / tau) (0 for an immediate restart, 1 after a long rest)."""
        r = self._resume_rest_s
        g1 = 1.0 - math.exp(-r / self._tau) if self._tau > 0 else 1.0
        return g1, 1.0 - math.exp(-r / self.cfg.rc2_tau_s)

    def _in_use_after_rest(self, I: float) -> None:
        """The first voltage after a resume comes under load: the pack was used while the filter
        was off (e.g. a log that starts mid-drive).  No at-rest reading; the RC states get the
        prior of an unknown polarisation at this current (the share the rest could change) and the
        SOC the variance of unlogged use over the rest (``unlogged_use_soc_std_per_h``); then the
        normal update."""
        cfg = self.cfg
        self._rest_pending = False
        P = self.kf.P
        a = 0.5 * abs(I)
        g1, g2 = self._rest_unknown()
        P[1, 1] += g1 * (
            (cfg.cold_start_relax_std_v * self._trc) ** 2 + (a * self._r1 * self._trc) ** 2
        )
        if self._i2 >= 0:
            j = self._i2
            P[j, j] += g2 * (
                (cfg.cold_start_relax_std_v * self._trc2) ** 2
                + (a * cfg.rc2_r_ohm * self._trc2) ** 2
            )
        used = cfg.unlogged_use_soc_std_per_h**2 * self._resume_rest_s / 3600.0
        P[0, 0] += min(used, cfg.p0_soc_std**2)

    def _at_rest_reading(self, dt: float, I: float, z: float, measured: bool) -> EkfOutput:
        kf = self.kf
        x = kf.x[:, 0].tolist()
        P = kf.P.tolist()
        self._since_voltage_s = 0.0
        if self._cold_pending:
            self._cold_pending = False
            x, P = self._cold_state(I)
            event = EVENT_COLD_START
        else:
            self._rest_pending = False
            # predict over dt (the resume already applied the rest), add the RC prior of the
            # present current, then test the carried SOC against the reading
            d, f, u, Q = self._process(dt, I, measured)
            x, P = self._predict_lists(x, P, d, f, u, Q)
            v1, v2 = self._rc_prior(I)
            g1, g2 = self._rest_unknown()
            P[1][1] += g1 * v1
            if self._i2 >= 0:
                P[self._i2][self._i2] += g2 * v2
            # the history is known here (the state file's drive, no charge assumed): the test
            # does not add the unknown hysteresis
            h, H, _ = self._measurement(x, I)
            _, S = self._gain(P, H, self._r_rest(False))
            nis = (z - h) ** 2 / S
            if nis > self.cfg.rest_consistency_nis:
                x, P = self._cold_state(I, keep=(x, P))
                event = EVENT_REST_COLD_START
            else:
                event = EVENT_REST_READING
        x, P, y, S = self._read_at_rest(x, P, z, I, event != EVENT_REST_READING)
        x = self._clamp(x)
        P, _ = self._repair(P)
        x, P = self._guard(x, P)
        self.kf.x = np.array(x).reshape(self.n, 1)
        self.kf.P = np.array(P)
        self.update_count += 1
        return self._output(x, y, S, y * y / S, True, event, P, 1.0)

    # ---- persistence ------------------------------------------------------------------------
    def export_state(self, stamp_s: float) -> Dict[str, object]:
        """Everything needed to continue (see :mod:`.state_file`): a JSON-able dict."""
        from .state_file import vehicle_fingerprint  # local: state_file imports this module

        return {
            'stamp_s': float(stamp_s),
            'vehicle': self.vehicle.name,
            'vehicle_fingerprint': vehicle_fingerprint(self.vehicle),
            'config_fingerprint': self.cfg.fingerprint(),
            'state_names': list(self.state_names),
            'x': [float(v) for v in self.kf.x[:, 0]],
            'P': [[float(v) for v in row] for row in self.kf.P],
            'temperature_c': self._temp_c,
            'update_count': int(self.update_count),
            'rejected_count': int(self.rejected_count),
            'reinit_count': int(self.reinit_count),
            'cold_pending': bool(self._cold_pending),
        }

    def resume(
        self,
        state: Dict[str, object],
        first_stamp_s: float,
        temperature_c: Optional[float] = None,
    ) -> ResumeReport:
        """Continue from a saved state (checked by :func:`.state_file.check_state`) at the first
        sample's stamp: applies the rest (see the module doc; ``temperature_c``: the battery
        temperature at that sample, else the saved one) and makes the next voltage an at-rest
        reading.  A state saved later than ``first_stamp_s`` by more than
        ``future_tolerance_s`` is refused (the filter stays as it is: cold start); a smaller
        negative rest counts as 0 and is reported."""
        from .state_file import check_state

        cfg = self.cfg
        problem = check_state(state, self)
        if problem:
            return ResumeReport(False, problem)
        if not _finite(first_stamp_s):
            return ResumeReport(False, f'first stamp {first_stamp_s!r} is not finite')
        raw = float(first_stamp_s) - float(state['stamp_s'])
        if raw < -cfg.future_tolerance_s:
            return ResumeReport(
                False,
                f'state file is future-dated: saved at stamp {state["stamp_s"]:.3f}, '
                f'{-raw:.0f} s after the first sample (tolerance {cfg.future_tolerance_s:.0f} s)',
                raw_rest_s=raw,
            )
        neg = raw < 0.0
        rest = 0.0 if neg else raw
        x = [float(v) for v in state['x']]
        P = [[float(v) for v in row] for row in state['P']]
        t_rest = temperature_c if _finite(temperature_c) else state.get('temperature_c')
        if t_rest is not None:
            self._set_temperature(t_rest)
        x, P = self.relax(x, P, rest)
        self.kf.x = np.array(x).reshape(self.n, 1)
        self.kf.P = np.array(P)
        self.update_count = int(state.get('update_count', 0))
        self.rejected_count = int(state.get('rejected_count', 0))
        self.reinit_count = int(state.get('reinit_count', 0))
        self._cold_pending = bool(state.get('cold_pending', False))
        self._rest_pending = not self._cold_pending and rest >= cfg.rest_reading_min_s
        self._resume_rest_s = rest
        self._nis_buf.clear()
        self._nis_sum = 0.0
        self._out_count = 0
        msg = f'resumed from the state saved at stamp {state["stamp_s"]:.3f}: rest {rest:.0f} s'
        if neg:
            msg += f' (the raw rest was {raw:.0f} s: overlapping logs, counted as 0)'
        return ResumeReport(True, msg, rest_s=rest, raw_rest_s=raw, negative_rest=neg)

    def relax(self, x, P, rest_s: float):
        """x, P after ``rest_s`` seconds at zero current (lists; see the module doc): v1, v2
        decay with their time constants, h towards 0 over ``hysteresis_rest_tau_s`` (its sigma
        back towards the prior's), b decorrelates (its variance back towards the at-rest level),
        the SOC variance grows by ``rest_soc_std_per_day^2`` per day, R0 / capacity by their
        random walks (capped at their initial variances)."""
        cfg = self.cfg
        n = self.n
        r = max(0.0, float(rest_s))
        d = [1.0] * n
        d[1] = math.exp(-r / self._tau) if self._tau > 0 else 0.0
        if self._i2 >= 0:
            d[self._i2] = math.exp(-r / cfg.rc2_tau_s)
        if self._ih >= 0:
            d[self._ih] = math.exp(-r / cfg.hysteresis_rest_tau_s)
        if self._ib >= 0:
            d[self._ib] = math.exp(-r / cfg.model_error_tau_s)
        x = [di * xi for di, xi in zip(d, x)]
        P = [[di * dj * pij for dj, pij in zip(d, Pi)] for di, Pi in zip(d, P)]
        P[0][0] += cfg.rest_soc_std_per_day**2 * r / 86400.0
        # the RC random walk over the rest: (1 - d^2) x its stationary variance q tau / 2
        P[1][1] += (1.0 - d[1] ** 2) * cfg.q_vrc_per_s * self._tau / 2.0
        if self._i2 >= 0:
            j = self._i2
            P[j][j] += (1.0 - d[j] ** 2) * cfg.q_vrc_per_s * cfg.rc2_tau_s / 2.0
        if self._ih >= 0:
            j = self._ih
            P[j][j] += (1.0 - d[j] ** 2) * cfg.p0_hysteresis_std**2
        if self._ib >= 0:
            j = self._ib
            P[j][j] += (1.0 - d[j] ** 2) * self._sb_rest() ** 2
        p0 = self._p0()
        if self._ir >= 0:
            j = self._ir
            P[j][j] = max(P[j][j], min(p0[j], P[j][j] + cfg.q_r0_scale_per_s * r))
        if self._ic >= 0:
            j = self._ic
            P[j][j] = max(P[j][j], min(p0[j], P[j][j] + cfg.q_capacity_scale_per_s * r))
        P, _ = self._repair(P)
        return self._clamp(x), P

    # ------------------------------------------------------------------------------------
