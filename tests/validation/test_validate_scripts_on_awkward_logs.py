"""validate/validate_online.py and validate_route.py (part of `make validate`) over the trip with a
speed glitch: they take TripB02 as the model node does - the 8 samples its input rules reject
left out (validate_forecast.model_trips) - instead of stopping `make validate` with the streaming
model's InputError."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from validate_scripts import load

REPO_ROOT = Path(__file__).resolve().parents[2]
TUM_DIR = (REPO_ROOT / '..' / 'shared' / 'data' / 'tum_i3').resolve()

pytestmark = pytest.mark.skipif(
    not (TUM_DIR / 'TripB02.csv').is_file(),
    reason=f'TUM i3 reference data (TripB02) not found at {TUM_DIR}',
)


def test_online_chain_takes_tripb02_as_the_node_does(tmp_path, capsys):
    vo = load('validate_online')
    (tmp_path / 'TripB02.csv').symlink_to(TUM_DIR / 'TripB02.csv')
    (tmp_path / 'Overview.csv').symlink_to(TUM_DIR / 'Overview.csv')
    trips = vo.vf.model_trips(tmp_path)
    assert list(trips) == ['TripB02']
    assert 'TripB02: 8 sample(s) the model rejects left out' in capsys.readouterr().out
    tr = trips['TripB02']
    run = vo.run_trip(vo.vf.vehicle(), tr)  # the streaming model refused the raw trace
    for key in ('ol_i', 'cal_i', 'lin_i'):
        assert run[key].shape == tr.time_s.shape and np.all(np.isfinite(run[key])), key
    assert len(run['wins']) > 100


def test_sim_routes_join_logs_that_start_or_end_moving():
    """validate_route's simulated routes are fit-trip traces joined end to start; logs that
    start or end moving (TripA05 at 4.0 m/s, TripB13 ends at 20.2 m/s) are joined at their
    standstills, so the route is one the model takes (its part sim and the plan price stopped
    `make validate` on the seam's jump before)."""
    vr = load('validate_route')
    from bev_energy_model.core.inputs import DEFAULT_LIMITS, check_arrays
    from bev_energy_model.core.trip_data import TripData

    def trace(v_start, v_end):
        t = np.arange(0.0, 120.0, 0.1)
        v = np.interp(t, [0, 10, 30, 90, 110, 120], [v_start, 0, 15, 15, 0, v_end])
        z = np.zeros(t.size)
        return TripData('x', t, v, z, z, z, z, z, z, z, z)

    pool = [trace(4.0, 0.0), trace(0.0, 20.2), trace(0.0, 0.0)]
    rng = np.random.default_rng(3)
    for rate in (10.0, 5.0, 1.0):
        t, v, g = vr._sim_route(pool, rng, rate, (3.0, 5.0))
        check_arrays(DEFAULT_LIMITS, t, v, g, None)  # raises on a seam the model refuses
        assert t.size > 100 and np.all(np.diff(t) > 0)
