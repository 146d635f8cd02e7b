"""argtypes: the argparse types of the bev commands' numeric options, defined once.

Every numeric option of every command is declared with :func:`number` (or one of the named
ones below), so that they all refuse the same things the same way: a value that is not a plain
ASCII decimal number (``1_0``, non-ASCII digits, ``0x10`` - Python's own ``float()`` would read
the first two), not finite (``nan``, ``inf``, ``1e999``) or outside the option's range is an
argparse error naming the option ("argument --timeout-s: must be > 0, got -5") with exit code 2,
before the command runs.  The ranges come from where the fact lives (core.inputs, the nodes'
parameters), so the command line accepts exactly what the nodes do.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable, Union

Bound = Union[None, float, Callable[[], float]]


def _inputs():
    # imported when a value is converted, not when the parsers are built: `bev --help` stays
    # fast (importing the core loads numpy)
    from bev_energy_model.core import inputs

    return inputs


__all__ = [
    'number',
    'positive_seconds',
    'rate_hz',
    'player_rate_hz',
    'repeat_count',
    'fraction',
    'aux_power_w',
    'speed_factor',
    'mass_kg',
    'segment_m',
    'start_fraction',
    'speed_mps',
    'worker_count',
]


def _fmt(x: float) -> str:
    return f'{x:g}'


def number(
    lo: Bound = None,
    hi: Bound = None,
    lo_open: bool = False,
    integer: bool = False,
    what: str = '',
    hi_open: bool = False,
) -> Callable[[str], float]:
    """An argparse ``type``: a finite number (an int with ``integer``) in [lo, hi] (lo excluded
    with ``lo_open``, hi with ``hi_open``; a bound may be a function, read when a value is
    converted); ``what`` is added to the error (e.g. the unit)."""

    def convert(text: str):
        inputs = _inputs()
        s = text.strip()
        x = inputs.parse_integer(s) if integer else inputs.parse_number(s)
        lo_, hi_ = (b() if callable(b) else b for b in (lo, hi))
        if x is None:
            kind = 'a whole number' if integer else 'a number'
            raise argparse.ArgumentTypeError(
                f'must be {kind} (ASCII digits{"" if integer else ", optional point and exponent"}'
                f'), got {text[:40]!r}'
            )
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError(f'must be finite, got {text[:40]!r}')
        if lo_ is not None and (x <= lo_ if lo_open else x < lo_):
            raise argparse.ArgumentTypeError(
                f'must be {">" if lo_open else ">="} {_fmt(lo_)}{what}, got {text[:40]}'
            )
        if hi_ is not None and (x >= hi_ if hi_open else x > hi_):
            raise argparse.ArgumentTypeError(
                f'must be {"<" if hi_open else "<="} {_fmt(hi_)}{what}, got {text[:40]}'
            )
        return x

    convert.__name__ = 'integer' if integer else 'number'  # argparse names the type in errors
    return convert


#: a duration [s] > 0 (``--timeout-s``); at most 10^7 s (116 days)
positive_seconds = number(lo=0.0, lo_open=True, hi=1e7, what=' s')
#: a sample rate [Hz] > 0, at most core.inputs.MAX_RATE_HZ
rate_hz = number(lo=0.0, lo_open=True, hi=lambda: _inputs().MAX_RATE_HZ, what=' Hz')
#: the cycle player's rate [Hz]: 0 (the file's own samples) .. core.inputs.MAX_RATE_HZ
player_rate_hz = number(
    lo=0.0, hi=lambda: _inputs().MAX_RATE_HZ, what=" Hz (0: the file's own samples)"
)
#: how often a cycle is played: 1 .. core.inputs.MAX_REPEAT
repeat_count = number(lo=1, hi=lambda: _inputs().MAX_REPEAT, integer=True)
#: a fraction in [0, 1] (``--soc0``)
fraction = number(lo=0.0, hi=1.0)
#: a power [W] in [0, core.inputs.DEFAULT_LIMITS.max_aux_power_w] (an auxiliary load)
aux_power_w = number(lo=0.0, hi=lambda: _inputs().DEFAULT_LIMITS.max_aux_power_w, what=' W')
#: a playback speed relative to real time, as the players' rate / speed_factor parameters
speed_factor = number(lo=1e-3, hi=1e6, what='x')
#: a vehicle mass [kg], the range of model_node's ``mass_kg`` parameter
mass_kg = number(lo=200.0, hi=60000.0, what=' kg')
#: a route plan's segment length [m] (``--segment-m``): 10 m .. 1000 km
segment_m = number(lo=10.0, hi=1e6, what=' m')
#: where in a drive to start, as a fraction of its distance: [0, 1)
start_fraction = number(lo=0.0, hi=1.0, hi_open=True)
#: a vehicle speed [m/s] in [0, core.inputs.DEFAULT_LIMITS.max_speed_mps]
speed_mps = number(lo=0.0, hi=lambda: _inputs().DEFAULT_LIMITS.max_speed_mps, what=' m/s')
#: a number of worker processes: 1 .. 1024
worker_count = number(lo=1, hi=1024, integer=True)
