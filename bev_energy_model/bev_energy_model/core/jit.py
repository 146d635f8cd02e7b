"""The compiled steps (numba): the EKF's (:mod:`.ekf.kernel`) and the model's with the chain gain
(:mod:`.model.kernel`).  Each gives the Python reference's numbers to the last bit and is used
where numba can be imported (``BEV_EKF_JIT=0`` / ``BEV_MODEL_JIT=0`` switch one off).

``make setup`` runs :func:`main` once after the build, so that the compiled code is in numba's
cache beside the installed modules and no node, test or fleet worker pays the compilation
(~5 s); a process then loads it in a fraction of a second."""

from __future__ import annotations

from typing import Dict

__all__ = ['status', 'main']


def status() -> Dict[str, str]:
    """{'ekf': ..., 'model': ...}: 'compiled', or why the Python step runs (compiles now when it
    has not been loaded in this process)."""
    from .ekf import kernel as ek
    from .ekf.kernel import warm
    from .model import kernel as mk

    warm()
    out = {'ekf': 'compiled' if ek.load_kernel() is not None else ek.NOT_USED_BECAUSE}
    out['model'] = 'compiled' if mk.load_kernel() is not None else mk.NOT_USED_BECAUSE
    return out


def main() -> None:
    for part, how in status().items():
        print(f'{part} step: {how}')
