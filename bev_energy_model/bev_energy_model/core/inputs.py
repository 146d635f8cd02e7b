"""The model's input rules, defined once: physical limits of a drive sample, the smallest time
step, the largest gap still integrated as one step, and the largest run the tools accept.

Every consumer of drive samples checks them with the functions here, so what one accepts the
others accept too:

* the cycle loader (``core/cycles.py``: :func:`check_arrays` with :data:`DEFAULT_LIMITS`, line
  numbers in the error) and ``resample`` / ``repeat`` (:func:`check_size` before allocating);
* ``simulate`` (:func:`check_arrays`) and ``StreamingModel.step`` (:func:`check_sample`), which
  raise :class:`InputError`;
* the model node (its ``max_speed_mps`` / ``max_grade_rad`` / ``max_accel_mps2`` parameters
  default to :data:`DEFAULT_LIMITS`; a rejected sample is counted by :attr:`InputError.reason`);
* ``bev simulate`` and ``bev run`` (before the first sample: the cycle against the model's
  effective limits and :data:`MAX_SAMPLES`).

Limits (:class:`InputLimits`, SI units):

=====================  ==========  =============================================================
``max_speed_mps``      70 m/s      252 km/h: above any road vehicle this models (the i3: 150 km/h)
``max_grade_rad``      0.35 rad    36.5 % (the steepest public streets are about 35 %)
``max_accel_mps2``     15 m/s^2    1.5 g, more than tyres transmit on a road; a larger |dv/dt|
                                   between two samples is a glitch or a wrong unit
``max_aux_power_w``    100 kW      a measured auxiliary load (HVAC + 12 V) above it is in the
                                   wrong unit (the i3's heater draws ~6 kW; TripB02's logged HVAC
                                   power glitches to 39 kW for 148 s and stays accepted)
``min_dt_s``           1e-6 s      a step shorter than 1 us (a 1 MHz rate) is a duplicate stamp,
                                   not a measurement (and dv/dt over it is meaningless)
=====================  ==========  =============================================================

:data:`MAX_GAP_S` (60 s) is the default of the nodes' ``max_gap_s``: a forward step longer
than this is not integrated as one step (the log stopped; nobody knows what the vehicle did);
the node restarts its time base instead (see the nodes).  :data:`MAX_SAMPLES` (5,000,000: 139 h
at 10 Hz) bounds one run: ``simulate`` needs 0.5 kB per sample and up to 0.8 kB when the SOC
window binds (4 GB at the limit), ``timeseries.csv`` about 0.3-0.4 kB per sample on disk.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = [
    'InputLimits',
    'DEFAULT_LIMITS',
    'InputError',
    'REASONS',
    'MAX_GAP_S',
    'MAX_SAMPLES',
    'MAX_RATE_HZ',
    'MAX_REPEAT',
    'parse_number',
    'parse_integer',
    'check_sample',
    'check_arrays',
    'accepted_mask',
    'check_size',
    'estimate_samples',
]


@dataclass(frozen=True)
class InputLimits:
    """The physical limits of one drive sample (see the module docstring)."""

    max_speed_mps: float = 70.0
    max_grade_rad: float = 0.35
    max_accel_mps2: float = 15.0
    max_aux_power_w: float = 100000.0
    min_dt_s: float = 1e-6


DEFAULT_LIMITS = InputLimits()

#: default of the nodes' ``max_gap_s`` [s]: a longer forward step restarts the time base
MAX_GAP_S = 60.0

#: the largest number of samples one run may have (simulate, bev run, the cycle player)
MAX_SAMPLES = 5_000_000

#: the highest rate a cycle is resampled to [Hz] (the cycle player's ``rate_hz``, the commands'
#: ``--rate-hz``) and the most repetitions of a cycle (``repeat``, ``--repeat``)
MAX_RATE_HZ = 1000.0
MAX_REPEAT = 100_000

# a number written by a person or a program: ASCII decimal digits, optional sign, point and
# exponent; inf / nan (which the rules then refuse as not finite).  Not '1_0' (Python's float()
# reads 10), not non-ASCII digits (float() reads Arabic-Indic ones), not hex.
_NUMBER = re.compile(
    r'[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[+-]?(?:inf|infinity|nan)',
    re.ASCII | re.IGNORECASE,
)
_INTEGER = re.compile(r'[+-]?[0-9]+', re.ASCII)


def parse_number(text: str) -> Optional[float]:
    """The float a text cell / option writes, or None when it is not a number in the plain
    form above (surrounding blanks are not allowed: strip first)."""
    return float(text) if _NUMBER.fullmatch(text) else None


def parse_integer(text: str) -> Optional[int]:
    """The int of a plain ASCII decimal integer text, or None."""
    return int(text) if _INTEGER.fullmatch(text) else None


#: the reasons of :class:`InputError`, also the model node's rejection counters
REASONS = (
    'non_finite',
    'negative_speed',
    'speed_too_high',
    'grade_too_large',
    'negative_aux_power',
    'aux_power_too_high',
    'accel_too_large',
    'stamp_not_increasing',
    'dt_too_small',
)


class InputError(ValueError):
    """An input sample breaks a rule: ``reason`` (one of :data:`REASONS`), ``detail`` (what and
    by how much), ``index`` (the sample, for arrays; None for one sample)."""

    def __init__(self, reason: str, detail: str, index: Optional[int] = None):
        super().__init__(detail if index is None else f'sample {index}: {detail}')
        self.reason = reason
        self.detail = detail
        self.index = index


def _g(x: float) -> str:
    return f'{x:.6g}'


def check_sample(
    limits: InputLimits,
    t: float,
    v: float,
    g: float,
    aux: Optional[float],
    t_prev: Optional[float] = None,
    v_prev: Optional[float] = None,
) -> Optional[Tuple[str, str]]:
    """``(reason, detail)`` of the first rule sample (t, v, g, aux) breaks after the previous
    sample (t_prev, v_prev; None for the first), or None.  Plain floats, no allocation: the
    streaming path calls it once per step."""
    if not (
        math.isfinite(t)
        and math.isfinite(v)
        and math.isfinite(g)
        and (aux is None or math.isfinite(aux))
    ):
        for name, x in (('time_s', t), ('speed_mps', v), ('grade_rad', g), ('aux_power_w', aux)):
            if x is not None and not math.isfinite(x):
                return 'non_finite', f'{name} is not finite ({x!r})'
    if v < 0.0:
        return 'negative_speed', f'speed {_g(v)} m/s is negative'
    if v > limits.max_speed_mps:
        return (
            'speed_too_high',
            f'speed {_g(v)} m/s is above {_g(limits.max_speed_mps)} m/s '
            f'({limits.max_speed_mps * 3.6:.0f} km/h)',
        )
    if abs(g) > limits.max_grade_rad:
        return (
            'grade_too_large',
            f'grade {_g(g)} rad is beyond +-{_g(limits.max_grade_rad)} rad '
            f'({math.tan(limits.max_grade_rad) * 100:.1f} %)',
        )
    if aux is not None:
        if aux < 0.0:
            return 'negative_aux_power', f'aux power {_g(aux)} W is negative'
        if aux > limits.max_aux_power_w:
            return (
                'aux_power_too_high',
                f'aux power {_g(aux)} W is above {_g(limits.max_aux_power_w)} W',
            )
    if t_prev is not None:
        dt = t - t_prev
        if not dt > 0.0:
            return (
                'stamp_not_increasing',
                f'time must increase strictly: {t!r} s after {t_prev!r} s',
            )
        if dt < limits.min_dt_s:
            return (
                'dt_too_small',
                f'time step {dt:.3g} s is below {_g(limits.min_dt_s)} s (a duplicate stamp)',
            )
        if v_prev is not None and abs(v - v_prev) > limits.max_accel_mps2 * dt:
            return (
                'accel_too_large',
                f'acceleration {(v - v_prev) / dt:.4g} m/s^2 over {dt:.4g} s is beyond '
                f'+-{_g(limits.max_accel_mps2)} m/s^2',
            )
    return None


def _first(mask: np.ndarray) -> Optional[int]:
    if not mask.any():
        return None
    return int(np.argmax(mask))


def check_arrays(
    limits: InputLimits, t: Sequence[float], v: Sequence[float], g=None, aux=None
) -> None:
    """Raise :class:`InputError` for the first sample (lowest index; per sample the rules in
    :func:`check_sample`'s order) of the arrays that breaks a rule.  Vectorized: a million
    samples in a few milliseconds.  ``g`` / ``aux``: arrays of the same length, or None."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    n = t.shape[0]
    ga = None if g is None else np.broadcast_to(np.asarray(g, dtype=float), (n,))
    aa = None if aux is None else np.broadcast_to(np.asarray(aux, dtype=float), (n,))
    with np.errstate(invalid='ignore', over='ignore'):
        bad = ~np.isfinite(t) | ~np.isfinite(v)
        if ga is not None:
            bad |= ~np.isfinite(ga)
        if aa is not None:
            bad |= ~np.isfinite(aa)
        bad |= v < 0.0
        bad |= v > limits.max_speed_mps
        if ga is not None:
            bad |= np.abs(ga) > limits.max_grade_rad
        if aa is not None:
            bad |= (aa < 0.0) | (aa > limits.max_aux_power_w)
        if n > 1:
            dt = t[1:] - t[:-1]
            step_bad = ~(dt >= limits.min_dt_s) | (
                np.abs(v[1:] - v[:-1]) > limits.max_accel_mps2 * dt
            )
            bad[1:] |= step_bad
    k = _first(bad)
    if k is None:
        return
    # the exact rule and message come from the scalar check (one definition of each rule)
    why = check_sample(
        limits,
        float(t[k]),
        float(v[k]),
        0.0 if ga is None else float(ga[k]),
        None if aa is None else float(aa[k]),
        float(t[k - 1]) if k > 0 else None,
        float(v[k - 1]) if k > 0 else None,
    )
    if why is None:  # cannot happen: both express the same rules
        why = ('non_finite', 'invalid sample')
    raise InputError(why[0], why[1], k)


def accepted_mask(
    limits: InputLimits, t: Sequence[float], v: Sequence[float], g=None, aux=None
) -> np.ndarray:
    """The samples the model accepts, in order (bool per sample): each is checked
    (:func:`check_sample`) against the last *accepted* one, as ``ModelStage.sample`` and
    ``StreamingModel.step`` do, so that an offline run over ``t[mask]`` sees what the model node
    modelled.  (The node's own time-base handling - a reset when the time jumps back, a restart
    after a gap - is not part of the rules: a stamp that does not increase is rejected here.)
    One vectorized pass when every sample passes; else a scalar pass from the first rejected
    sample on (~1.5 us per sample)."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    n = t.shape[0]
    ok = np.ones(n, dtype=bool)
    try:
        check_arrays(limits, t, v, g, aux)
        return ok
    except InputError as exc:
        k0 = int(exc.index)
    ga = np.zeros(n) if g is None else np.broadcast_to(np.asarray(g, dtype=float), (n,))
    aa = None if aux is None else np.broadcast_to(np.asarray(aux, dtype=float), (n,))
    tl, vl, gl = t.tolist(), v.tolist(), ga.tolist()
    al = None if aa is None else aa.tolist()
    last = k0 - 1  # every sample before k0 passed, each against its predecessor
    for k in range(k0, n):
        why = check_sample(
            limits,
            tl[k],
            vl[k],
            gl[k],
            None if al is None else al[k],
            tl[last] if last >= 0 else None,
            vl[last] if last >= 0 else None,
        )
        if why is None:
            last = k
        else:
            ok[k] = False
    return ok


def estimate_samples(duration_s: float, rate_hz: Optional[float], rows: int, repeat: int = 1):
    """Samples of a cycle of ``rows`` rows lasting ``duration_s`` after resampling to
    ``rate_hz`` (None or 0: the rows as they are) and ``repeat`` copies; a float (may be inf),
    computed before anything is allocated."""
    if rate_hz:
        x = duration_s * rate_hz
        per = math.floor(x + 1e-9) + 2.0 if math.isfinite(x) else math.inf
    else:
        per = float(rows)
    return per * max(1, int(repeat))


def check_size(n: float, what: str) -> None:
    """Raise :class:`InputError` (reason ``too_many_samples``) when ``n`` samples exceed
    :data:`MAX_SAMPLES`; ``what`` says how the number came about."""
    if not n <= MAX_SAMPLES:
        shown = f'{n:.3g}' if math.isfinite(n) else 'infinitely many'
        raise InputError(
            'too_many_samples',
            f'{what} would be {shown} samples, more than the limit of {MAX_SAMPLES:,} '
            f'(about {MAX_SAMPLES // 36000} h at 10 Hz; simulate needs up to ~0.8 kB per '
            'sample)',
        )
