"""The SOC EKF on the real TUM i3 trips (validate/validate_ekf.py: same code as the printed
report), against the BMS SoC.  Skipped when ../shared/data/tum_i3 is absent.

Lean by default: a few trips (fit and held-out, summer and cold) cold-started, one chain through a
state file, the identification's key numbers; the whole set (``--part real`` / ``chains``) is the
``slow`` test, with the issue's targets on the fit trips and regression guards on the held-out
ones (where the issue's RMSE target is not met: see validate_ekf.py's output and README)."""

from __future__ import annotations

import os
from pathlib import Path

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


@pytest.fixture(scope='module')
def V():
    return load('validate_ekf')


@pytest.mark.parametrize('name', ['TripA03', 'TripA07', 'TripB18', 'TripA12', 'TripB03'])
def test_cold_start_trip_meets_the_targets(V, name):
    veh, cfg = V.real_setup()
    m = V.metrics(V.trip(name), V.run_trip(name, veh, cfg))
    assert m['rmse'] <= V.T_RMSE and m['maxe'] <= V.T_MAX, m
    assert m['cov'] >= V.T_COV, m  # the BMS inside the published 3 sigma band
    assert m['smooth'] <= V.T_SMOOTH, m
    # and the band is not uselessly wide (+- points; in the cold it carries the unknown
    # hysteresis of the at-rest reading, x2.4 at 4 degC: TripB18 +-5.6)
    assert m['band'] <= (6.0 if np.nanmean(V.trip(name).battery_temperature_c) < 10 else 4.0), m


def test_chain_through_a_state_file(V, tmp_path):
    veh, cfg = V.real_setup()
    rows = V.run_chain(['TripA13', 'TripA14'], veh, cfg, tmp_path / 'state.json')
    (_, _, first, _), (_, note, second, r) = rows
    assert note.startswith('rest') and second['rmse'] <= V.T_CHAIN_MAX
    assert second['rmse'] < first['rmse'] + 0.5
    assert (tmp_path / 'state.json').is_file()


def test_identification_reproduces_the_calibration(V):
    """The preset and BATTERY_CALIBRATIONS hold what --part identify computes from the fit trips
    (the linear least squares and the error model at the calibration's nonlinear parameters; their
    scan is the slow test below)."""
    res = V.identify(verbose=False, scan=False)
    veh, cfg = V.real_setup()
    th = res['th']
    assert th['R0d'] == pytest.approx(veh.r_dchg_ohm[0], abs=2e-4)
    assert th['R0c'] == pytest.approx(veh.r_chg_ohm[0], abs=2e-4)
    assert th['R1'] == pytest.approx(veh.rc_r1_ohm, abs=2e-4)
    assert th['R2'] == pytest.approx(cfg.rc2_r_ohm, abs=2e-4)
    assert th['kT'] == pytest.approx(cfg.ocv_temperature_coeff_v_per_k, abs=2e-4)
    for key, field, tol in (
        ('sig_b', 'model_error_std_v', 0.01),
        ('sig_c', 'voltage_corr_std_v', 0.01),
        ('sig_rest', 'rest_model_error_std_v', 0.01),
        ('tau_c', 'voltage_corr_time_s', 2.0),
        ('tau_b', 'model_error_tau_s', 30.0),
    ):
        assert res[key] == pytest.approx(getattr(cfg, field), abs=tol), key
    ocv = dict(zip(veh.ocv_soc, veh.ocv_v))
    for g, v in res['ocv']:
        assert ocv[round(g, 2)] == pytest.approx(v, abs=0.06)


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get('BEV_SLOW'), reason='slow (~45 s): set BEV_SLOW=1')
def test_scan_picks_the_calibrated_nonlinear_parameters(V):
    res = V.identify(verbose=False)
    _, cfg = V.real_setup()
    p = res['p']
    assert (p['Ea0'], p['Ea_rc'], p['Ea2'], p['tau2']) == (
        cfg.r_activation_k,
        cfg.rc_activation_k,
        cfg.rc2_activation_k,
        cfg.rc2_tau_s,
    )


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get('BEV_SLOW'), reason='slow (~30 s): set BEV_SLOW=1')
def test_all_trips_and_chains(V):
    """Fit trips: the issue's targets.  Held-out: regression guards at today's level (RMSE <= 2
    on 9/13 - the issue asks >= 85 %, not met: B06, B13, B21 start 2.4-4.6 points off the BMS and
    stay there, A02's log starts mid-drive)."""
    veh, cfg = V.real_setup()
    fit, held = [], []
    for name in V.trip_names():
        if name in V.SOC_EXCLUDED:
            continue
        m = V.metrics(V.trip(name), V.run_trip(name, veh, cfg))
        (fit if name in V.FIT else held).append(m)
    for rows, rmse_n in ((fit, 11), (held, 9)):
        rm = np.array([r['rmse'] for r in rows])
        assert np.sum(rm <= V.T_RMSE) >= rmse_n
        assert all(r['smooth'] <= V.T_SMOOTH for r in rows)
        assert np.mean([r['cov'] >= V.T_COV for r in rows]) >= V.T_COV_FRAC
    assert np.mean([r['maxe'] <= V.T_MAX for r in fit]) >= V.T_MAX_FRAC
    after = []
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        for c in V.CHAINS:
            rows = V.run_chain(c, veh, cfg, Path(d) / 's.json')
            after += [m['rmse'] for _, _, m, _ in rows[1:]]
    assert max(after) <= V.T_CHAIN_MAX and np.median(after) <= V.T_CHAIN_MED
