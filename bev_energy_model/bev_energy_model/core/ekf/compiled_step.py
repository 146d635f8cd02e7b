"""The compiled step as a part of :class:`~.soc_ekf.SocEkf` (a mixin, as :mod:`.rest`): whether
the configuration can use :mod:`.kernel`, the arrays it works on, and the rules around the
compiled arithmetic (counts, divergence, covariance repair, re-initialisation, guard, output),
which are the float back-end's (soc_ekf.py's :meth:`~.soc_ekf.SocEkf.step`)."""

from __future__ import annotations

from typing import Optional

import numpy as np

from . import kernel as _kernel
from .output import EVENT_DIVERGENCE, EVENT_NONE


class CompiledStep:
    """The compiled step of :class:`~.soc_ekf.SocEkf` (see the module doc)."""

    def _setup_compiled(self) -> None:
        """``_jit``: the compiled step when ``backend='fast'``, numba is there and the
        configuration is one the kernel covers (no consider states, smoothed tables, no adaptive
        R); else None (the float back-end in Python)."""
        cfg = self.cfg
        n = self.n
        self._jit = None
        if (
            cfg.backend == 'fast'
            and cfg.smoothed_tables
            and not self._consider
            and cfg.adaptive_r_window == 0
        ):
            self._jit = _kernel.load_kernel()  # None without numba (or BEV_EKF_JIT=0)
        if self._jit is not None:
            self._ktab = _kernel.pack_tables(self._tab)
            self._kip = np.array(
                [n, self._ir, self._ic, self._i2, self._ih, self._ib], dtype=np.int64
            )
            self._kfp = np.zeros(_kernel.N_FP)
            self._kwork = (np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, n)))
            self._kout = np.zeros(_kernel.N_OUT)

    def _step_compiled(self, dt: float, I: float, z: Optional[float], measured: bool):
        """The rest of :meth:`step` with the compiled arithmetic (:mod:`.kernel`): the same
        operations as the float back-end, the rules around them (counts, divergence, repair,
        re-initialisation, guard) here as there."""
        x, P = self.kf.work()
        H, PHt, K, L = self._kwork
        o = self._kout
        has_z = z is not None
        self._jit(
            x, P, self._ktab, self._kip, self._kfp, dt, I, z if has_z else 0.0, has_z,
            measured, H, PHt, K, L, o,
        )  # fmt: skip
        (y, S, nis, acc, weight, chol_failed, nonfinite, r0t, soc, p_soc, v1, p_v1, s_r0, p_s_r0,
         c, p_c, v2, h, p_b) = o.tolist()  # fmt: skip
        accepted = acc != 0.0
        reinit = False
        event = EVENT_NONE
        if has_z:
            self._since_voltage_s = 0.0
            if accepted:
                self.update_count += 1
            else:
                self.rejected_count += 1
            reinit = self._divergence(nis)
        else:
            self._since_voltage_s += dt
        if reinit or chol_failed != 0.0 or nonfinite != 0.0:
            xl, Pl = x.tolist(), P.tolist()
            if chol_failed != 0.0:
                Pl, _ = self._repair(Pl, False)
            if reinit:
                xl, Pl = self._reinit(xl, Pl, z, I)
                event = EVENT_DIVERGENCE
            xl, Pl = self._guard(xl, Pl)
            self.kf.set_lists(xl, Pl)
            return self._output(xl, y if has_z else 0.0, S, nis, accepted, event, Pl, weight)
        return self._output_from(
            soc, p_soc, v1, p_v1, r0t,
            s_r0 if self._ir >= 0 else None, p_s_r0,
            c if self._ic >= 0 else None, p_c,
            v2, h, p_b,
            y if has_z else 0.0, S, nis, accepted, event, weight,
        )  # fmt: skip
