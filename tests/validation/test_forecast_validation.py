"""Real-data guard of the energy forecast (validate/validate_forecast.py, same code): two fit
trips, one summer and one winter, at the 40 % checkpoint.  The full per-trip tables (fit and
held-out) are `make validate`'s; this only keeps a regression from passing unnoticed."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from validate_scripts import load

REPO_ROOT = Path(__file__).resolve().parents[2]
TUM_DIR = (REPO_ROOT / '..' / 'shared' / 'data' / 'tum_i3').resolve()

pytestmark = pytest.mark.skipif(
    not (TUM_DIR / 'Overview.csv').is_file(),
    reason=f'TUM i3 reference data not found at {TUM_DIR}',
)


def _vf():
    return load('validate_forecast')


def test_forecast_on_two_fit_trips():
    vf = _vf()
    from bev_energy_model.core.forecast import TripData
    from bev_energy_model.core.tum import load_tum_trip

    trips = {
        n: TripData.from_tum(load_tum_trip(TUM_DIR / f'{n}.csv')) for n in ('TripA09', 'TripB05')
    }
    rows = vf.evaluate_real(trips, fractions=(0.4,))
    assert {r.trip for r in rows} == set(trips) and all(r.group == 'fit' for r in rows)
    for r in rows:
        # measured (validate_forecast.py --part real): A09 +0.2 %, B05 +2.9 %; open loop -2.7,
        # +3.8 %
        assert abs(r.err('cal')) < 6.0, (r.trip, r.err('cal'))
        assert r.inside, r.trip
        assert abs(r.err('cal')) < abs(r.err('hist'))
        # the end SOC from the BMS's SoC at the checkpoint (measured: A09 +0.38, B05 -0.22 pt)
        assert r.soc_basis == 'bms' and abs(r.soc_end_pred - r.soc_end_bms) < 0.01


def test_oracle_calibration_on_two_fit_trips():
    """The ORACLE of --part oracle (the calibration at the end of the drive, its clocks and
    height error taken at the checkpoint) predicts the energy ahead of the two fit trips within
    2.5 % at every checkpoint (measured: A09 -2.0/-1.5/-1.6 %, B05 -0.4/-0.7/-2.0 %) - the
    model's structure is not what limits the forecast there."""
    vf = _vf()
    from bev_energy_model.core.forecast import TripData
    from bev_energy_model.core.tum import load_tum_trip

    trips = {
        n: TripData.from_tum(load_tum_trip(TUM_DIR / f'{n}.csv')) for n in ('TripA09', 'TripB05')
    }
    rows = vf.oracle_rows(trips)
    assert sorted((r[0], r[2]) for r in rows) == sorted(
        (n, f) for n in trips for f in vf.FRACTIONS
    )
    for name, group, f, meas, open_wh, causal, oracle, _road, past in rows:
        assert group == 'fit' and meas > 0
        assert abs(oracle - meas) / meas < 0.025, (name, f, oracle, meas)
        assert open_wh != causal  # the calibration at the checkpoint is not the preset
        assert math.isfinite(past) and past != open_wh  # the batch fit of the part before
