"""Real-data validation of the energy/SOC model on the TUM BMW i3 trips.

Uses validate/validate_tum.py (same code as the printed report). Skipped with a
clear reason when ../shared/data/tum_i3 (relative to the repository root) is absent.

Targets (held-out trips = all but the FIT subset - odd-numbered A trips except
TripA13 - and the EXCLUDED trips, i.e. TripA13 whose unmeasured heater load makes its
energy uncomparable): median |energy error| <= 5 %, worst <= 10 %, median |end SOC
error| <= 1.5 points. The energy targets are NOT met yet (see the xfail reasons and
validate_tum.py's output); those asserts are kept as xfail so that they turn into
XPASS as soon as the preset/model reaches them, and regression guards pin the
current level so that it cannot silently get worse.
"""

from __future__ import annotations

from pathlib import Path
import time

import numpy as np
import pytest
from validate_scripts import load

REPO_ROOT = Path(__file__).resolve().parents[2]
TUM_DIR = (REPO_ROOT / '..' / 'shared' / 'data' / 'tum_i3').resolve()

pytestmark = pytest.mark.skipif(
    not (TUM_DIR / 'Overview.csv').is_file(),
    reason=f'TUM i3 reference data not found at {TUM_DIR} (expected ../shared/data/tum_i3 '
    'relative to the repository root)',
)


def _load_validate_module():
    return load('validate_tum')


@pytest.fixture(scope='module')
def results():
    t0 = time.perf_counter()
    vt = _load_validate_module()
    trips = vt.load_trips(TUM_DIR)
    as_written, fitted = vt.build_variants(trips)
    out = {
        'vt': vt,
        'trips': trips,
        'fitted_variant': fitted,
        'preset': vt.evaluate(as_written, trips),
        'fitted': vt.evaluate(fitted, trips),
    }
    out['elapsed_s'] = time.perf_counter() - t0
    return out


def _held_out(rows, vt):
    return vt.held_out(rows)


def test_runs_fast_enough(results):
    assert results['elapsed_s'] < 45.0


def test_subsets_declared_and_disjoint(results):
    vt = results['vt']
    names = {t.name for t in results['trips']}
    fit = set(vt.FIT_TRIPS) & names
    assert fit == ({f'TripA{n:02d}' for n in range(1, 17, 2)} - set(vt.EXCLUDED)) & names
    assert not fit & set(vt.EXCLUDED)
    held = {r.name for r in _held_out(results['fitted'], vt)}
    assert not held & (fit | set(vt.EXCLUDED))
    assert len(fit) >= 6 and len(held) >= 10
    for r in results['fitted']:
        assert r.fit == (r.name in vt.FIT_TRIPS)


def test_every_trip_simulates_sensibly(results):
    for r in results['preset'] + results['fitted']:
        assert np.isfinite(r.model_wh) and r.model_wh > 0, r.name
        assert 0.0 < r.soc_model_end < 1.0, r.name
        assert r.soc_model_end < r.soc_bms_start, r.name  # every trip is net discharge


def test_fitted_parameter_is_physical(results):
    fitted = results['fitted_variant']
    crr = fitted.vehicle.rolling_resistance
    assert 0.006 <= crr <= 0.018
    # the preset carries the value the declared fit reproduces
    preset = results['vt'].load_vehicle(results['vt'].PRESET).rolling_resistance
    assert abs(crr - preset) <= 0.0002, (crr, preset)
    # the fit is a function of the FIT trips only
    vt = results['vt']
    held = [t for t in results['trips'] if t.name not in vt.FIT_TRIPS]
    assert held and all(t.name not in vt.FIT_TRIPS for t in held)


def test_soc_target_on_held_out(results):
    vt = results['vt']
    for key in ('preset', 'fitted'):
        st = vt.stats(_held_out(results[key], vt))
        assert st['soc_median_pts'] <= vt.TARGETS['soc_median_pts'], (key, st)


def test_regression_guard_held_out_energy(results):
    """Current level (fitted variant = preset + per-trip air density + ISO 28580 c_rr(T_amb),
    identified motor loss map): held-out median ~7.9 %, worst ~19.2 % (TripB13); preset as
    written (rho 1.20): median ~8.0 %, worst ~18.6 % (TripB03)."""
    vt = results['vt']
    st = vt.stats(_held_out(results['fitted'], vt))
    assert st['energy_median_pct'] <= 8.0, st
    assert st['energy_worst_pct'] <= 21.0, st
    st0 = vt.stats(_held_out(results['preset'], vt))
    assert st0['energy_median_pct'] <= 10.0, st0
    assert st0['energy_worst_pct'] <= 24.0, st0


@pytest.mark.xfail(
    reason='energy targets not met yet: held-out median |err| ~7.9 % (target 5), '
    'worst ~19 % (target 10; B13 +19 % (2.8 km), B03 -14 %, A06 +12 % highway, '
    'A14 -12 %); see validate/validate_tum.py output',
    strict=False,
)
def test_energy_targets_on_held_out(results):
    vt = results['vt']
    st = vt.stats(_held_out(results['fitted'], vt))
    assert st['energy_median_pct'] <= vt.TARGETS['energy_median_pct'], st
    assert st['energy_worst_pct'] <= vt.TARGETS['energy_worst_pct'], st


@pytest.mark.xfail(
    reason='preset as written (rho 1.20, Munich air is 1.09-1.19; no c_rr '
    'temperature correction): held-out median |err| ~8.0 %, worst ~18.6 % '
    '(B03 -18.6 %, A06 +18.5 %)',
    strict=False,
)
def test_energy_targets_on_held_out_preset_as_written(results):
    vt = results['vt']
    st = vt.stats(_held_out(results['preset'], vt))
    assert st['energy_median_pct'] <= vt.TARGETS['energy_median_pct'], st
    assert st['energy_worst_pct'] <= vt.TARGETS['energy_worst_pct'], st


def test_energy_error_is_on_the_road_load_side(results):
    """Why the energy targets are missed, checked against a second measurement - the logged motor
    torque.  On every trip with a complete log (no heater request the log cannot account for, a
    consistent current log, i.e. not TripB02) the model's electrical overhead (battery energy -
    HVAC - base load - shaft energy) matches the measured one within 3 % of the trip's energy,
    and where the energy error exceeds 5 % the shaft side (traction + regen) carries >= 80 % of
    it; the model's traction energy is off by -15 % .. +11 % from trip to trip - the road load,
    grade or mass of the actual drive, which no global parameter can follow.  The exception is
    TripB13 (2.8 km, the worst held-out trip, +19 %): there the model recovers 64 Wh less regen
    and shows 65 Wh more overhead.  On the trips whose heater request the log cannot account for
    the overhead carries the error instead (an unlogged heater draw)."""
    vt = results['vt']
    rows = vt.energy_split(results['fitted_variant'], results['trips'])
    trac = []
    checked = 0
    for r in rows:
        assert np.isfinite(r['overhead_meas_wh']) and np.isfinite(r['overhead_model_wh']), r[
            'name'
        ]
        if (
            r['heater_request_share'] > 0.05
            or r['name'] in vt.SOC_EXCLUDED
            or r['name'] == 'TripB13'
        ):
            continue
        e = r['measured_wh']
        d_total = r['model_wh'] - e
        d_shaft = (
            r['mech_traction_model_wh']
            - r['mech_traction_meas_wh']
            + r['mech_regen_model_wh']
            - r['mech_regen_meas_wh']
        )
        d_over = r['overhead_model_wh'] - r['overhead_meas_wh']
        assert abs(d_over) <= 0.03 * e, r
        if abs(d_total) > 0.05 * e:
            assert d_shaft / d_total >= 0.8, r
            checked += 1
        trac.append(
            (r['mech_traction_model_wh'] - r['mech_traction_meas_wh']) / r['mech_traction_meas_wh']
        )
    trac = np.array(trac)
    assert len(trac) >= 14 and checked >= 6
    assert -0.17 <= trac.min() <= -0.13 and 0.09 <= trac.max() <= 0.13  # the quoted -15 .. +11 %
    # the unlogged heater: every trip with a heater request > 50 % of the time draws more than
    # the model beyond the shaft
    heated = [r for r in rows if r['heater_request_share'] > 0.5]
    assert heated
    for r in heated:
        assert r['overhead_meas_wh'] - r['overhead_model_wh'] > 150.0, r
