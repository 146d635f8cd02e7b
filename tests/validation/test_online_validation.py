"""validate/validate_online.py (part of `make validate`) over the trip with a speed glitch: the
online chain takes TripB02 as the model node does - the 8 samples its input rules reject left
out - instead of stopping `make validate` with the streaming model's InputError."""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sys

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
TUM_DIR = (REPO_ROOT / '..' / 'shared' / 'data' / 'tum_i3').resolve()

pytestmark = pytest.mark.skipif(
    not (TUM_DIR / 'TripB02.csv').is_file(),
    reason=f'TUM i3 reference data (TripB02) not found at {TUM_DIR}',
)


def _load(name):
    spec = importlib.util.spec_from_file_location(name, REPO_ROOT / 'validate' / f'{name}.py')
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(name, mod)
    spec.loader.exec_module(mod)
    return mod


def test_online_chain_takes_tripb02_as_the_node_does(tmp_path, capsys):
    vo = _load('validate_online')
    (tmp_path / 'TripB02.csv').symlink_to(TUM_DIR / 'TripB02.csv')
    (tmp_path / 'Overview.csv').symlink_to(TUM_DIR / 'Overview.csv')
    trips = vo.model_trips(tmp_path)
    assert list(trips) == ['TripB02']
    assert 'TripB02: 8 sample(s) the model rejects left out' in capsys.readouterr().out
    tr = trips['TripB02']
    run = vo.run_trip(vo.vf.vehicle(), tr)  # the streaming model refused the raw trace
    for key in ('ol_i', 'cal_i', 'lin_i'):
        assert run[key].shape == tr.time_s.shape and np.all(np.isfinite(run[key])), key
    assert len(run['wins']) > 100
