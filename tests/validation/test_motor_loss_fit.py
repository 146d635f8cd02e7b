"""The bmw_i3_2014 motor loss map is what validate_tum.identify_motor_loss() produces.

* the fit on the declared FIT subset reproduces the coefficients written in the preset's
  ``motor_loss_map`` comment (the formula line ``P_loss = c0 + c1*T^2 + ...``);
* the preset's ``motor_loss_map`` grid is that formula evaluated on its own grid.

Tolerances: the fit is deterministic (fixed data, medians, an exact NNLS), so the only
legitimate difference between the fit and the preset is the rounding of the coefficients to
3 significant digits in the comment: <= 0.5 units of the 3rd digit, i.e. <= 0.5 % relative.
A coefficient at its bound (0) is compared in absolute terms: it may differ by what moves the
loss by < 1 W at the corner of the map (w = 1200 rad/s, |T| = 250 N m).  The grid is the
formula rounded to whole watts: <= 0.5 W.
"""

from __future__ import annotations

from pathlib import Path
import re
import sys

import numpy as np
import pytest
from validate_scripts import load

REPO_ROOT = Path(__file__).resolve().parents[2]
TUM_DIR = (REPO_ROOT / '..' / 'shared' / 'data' / 'tum_i3').resolve()
PRESET_YAML = REPO_ROOT / 'bev_energy_model' / 'bev_energy_model' / 'presets' / 'bmw_i3_2014.yaml'
_NUM = r'([0-9.eE+-]+)'
_FORMULA = re.compile(
    r'#\s*P_loss = '
    + _NUM
    + r' \+ '
    + _NUM
    + r'\*T\^2 \+ '
    + _NUM
    + r'\*w \+ '
    + _NUM
    + r'\*\|T\|\*w \+ '
    + _NUM
    + r'\*max\(w - 600, 0\)\^2'
)


def _vt():
    if 'validate_tum' in sys.modules:
        return sys.modules['validate_tum']
    return load('validate_tum')


def preset_coeffs():
    hits = _FORMULA.findall(PRESET_YAML.read_text(encoding='utf-8'))
    assert len(hits) == 1, "expected exactly one 'P_loss = ...' formula line in bmw_i3_2014.yaml"
    return np.array([float(x) for x in hits[0]])


def test_preset_grid_is_the_formula():
    vt = _vt()
    c = preset_coeffs()
    veh = vt.load_vehicle('bmw_i3_2014')
    assert veh.motor_loss_model == 'loss_map'
    w = np.asarray(veh.motor_loss_map_speed_radps)
    t = np.asarray(veh.motor_loss_map_torque_nm)
    z = np.asarray(veh.motor_loss_map_w)
    f = vt.motor_loss_w(c, w[:, None], t[None, :])
    assert np.max(np.abs(z - f)) <= 0.5 + 1e-9, np.max(np.abs(z - f))


@pytest.mark.skipif(
    not (TUM_DIR / 'Overview.csv').is_file(),
    reason=f'TUM i3 reference data not found at {TUM_DIR}',
)
def test_fit_reproduces_preset_coefficients():
    vt = _vt()
    trips = [vt.load_tum_trip(TUM_DIR / f'{n}.csv') for n in vt.FIT_TRIPS]
    r = vt.identify_motor_loss(trips)
    assert sorted(r['trips']) == sorted(vt.FIT_TRIPS)
    assert r['n_bins'] >= 100
    fit = np.asarray(r['coeffs'])
    pre = preset_coeffs()
    corner = vt.motor_loss_basis(1200.0, 250.0)  # basis values at the map's corner
    atol = 1.0 / corner  # 1 W there, per coefficient
    for k, name in enumerate(vt.MOTOR_LOSS_TERMS):
        tol = 5e-3 * abs(pre[k]) if pre[k] != 0.0 else atol[k]
        assert abs(fit[k] - pre[k]) <= tol, (name, fit[k], pre[k], tol)
    # and the identification is of the FIT subset only: other trips passed in are ignored
    extra = vt.load_tum_trip(TUM_DIR / 'TripA02.csv')
    r2 = vt.identify_motor_loss(trips + [extra])
    assert np.array_equal(r2['coeffs'], r['coeffs'])
