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
        y, S, nis, accepted, weight = o[0], o[1], o[2], o[3] != 0.0, o[4]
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
        if reinit or o[_kernel.O_CHOL_FAILED] != 0.0 or o[_kernel.O_NONFINITE] != 0.0:
            xl, Pl = x.tolist(), P.tolist()
            if o[_kernel.O_CHOL_FAILED] != 0.0:
                Pl, _ = self._repair(Pl, False)
            if reinit:
                xl, Pl = self._reinit(xl, Pl, z, I)
                event = EVENT_DIVERGENCE
            xl, Pl = self._guard(xl, Pl)
            self.kf.set_lists(xl, Pl)
            return self._output(xl, y if has_z else 0.0, S, nis, accepted, event, Pl, weight)
        ir, ic = self._ir, self._ic
        return self._output_from(
            float(x[0]),
            float(P[0, 0]),
            float(x[1]),
            float(P[1, 1]),
            float(o[_kernel.O_R0T]),
            float(x[ir]) if ir >= 0 else None,
            float(P[ir, ir]) if ir >= 0 else 0.0,
            float(x[ic]) if ic >= 0 else None,
            float(P[ic, ic]) if ic >= 0 else 0.0,
            float(x[self._i2]) if self._i2 >= 0 else 0.0,
            float(x[self._ih]) if self._ih >= 0 else 0.0,
            float(P[self._ib, self._ib]) if self._ib >= 0 else 0.0,
            float(y) if has_z else 0.0,
            float(S),
            float(nis),
            accepted,
            event,
            float(weight),
        )
