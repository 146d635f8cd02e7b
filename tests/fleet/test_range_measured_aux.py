"""The EKF stage (core.chain: the EKF node's and bev fleet's) gives its range the drive's mean
measured aux power (DriveSample.aux_power_w) up to each range update's stamp: before the first
calibration the range's model side is the preset's reference with that aux power in place of
the preset's (core/range_estimator.py RangeConfig.measured_aux).  The mean is taken at the
update's stamp, so it does not depend on whether the drive samples or the measurements arrived
first (but for an update before the first drive sample of all)."""

import numpy as np
import pytest

from bev_energy_model.core.chain import EkfStage
from bev_energy_model.core.range_energy import reference_consumption, reference_pace_s_per_km


@pytest.fixture(scope='module')
def settings():
    from bev_energy_model.commands.fleet import Resolver

    s, _ = Resolver().settings({'energy_model': {'soc0': 0.8}, 'soc_ekf': {'soc0': 0.8}})
    return s


def _ranges(settings, aux, drive_first):
    ranges = []
    ekf = EkfStage(
        settings.ekf_vehicle,
        settings.ekf_config,
        settings.range_config,
        settings.ekf_values,
        soc0=0.8,
        on_range=lambda tag, r: ranges.append(r),
    )
    t = np.arange(300) * 0.1
    if drive_first:
        for k, tk in enumerate(t.tolist()):
            ekf.drive(tk, 10.0, None if aux is None else float(aux[k]))
        for tk in t.tolist():
            ekf.measurement(tk, 30.0, 350.0, float('nan'), tk)
    else:
        for k, tk in enumerate(t.tolist()):
            ekf.measurement(tk, 30.0, 350.0, float('nan'), tk)
            ekf.drive(tk, 10.0, None if aux is None else float(aux[k]))
    ekf.flush_ranges_final()
    return ranges


def test_the_range_takes_the_measured_aux_power_before_a_calibration(settings):
    veh = settings.ekf_vehicle
    c_ref, _ = reference_consumption(veh, settings.range_config.reference_cycle)
    pace = reference_pace_s_per_km(settings.range_config.reference_cycle)
    aux = np.where(np.arange(300) < 150, 1000.0, 3000.0)  # the heater comes on half way
    a = _ranges(settings, aux, drive_first=True)
    b = _ranges(settings, aux, drive_first=False)
    assert len(a) == len(b) > 2
    # (an update before the first drive sample at all has no aux power yet: the preset's, as it
    # has distance 0 - here the first one when the measurement comes first)
    assert a[0].model_consumption_wh_per_km > b[0].model_consumption_wh_per_km
    assert [r.consumption_wh_per_km for r in a[1:]] == [r.consumption_wh_per_km for r in b[1:]]
    # each update's model side: c_ref plus the aux above the preset's over the cycle's s/km,
    # with the time-weighted mean of the drive samples up to one of their stamps
    t = np.arange(300) * 0.1
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (aux[1:] + aux[:-1]) * np.diff(t))])
    means = cum[1:] / t[1:]
    implied = [
        veh.aux_power_w + (r.model_consumption_wh_per_km - c_ref) * 3600.0 / pace for r in a[1:]
    ]
    for m in implied:
        assert np.min(np.abs(means - m)) < 1e-6 * m, m
    assert implied[0] == pytest.approx(1000.0) and implied[-1] > 1900.0  # heater on: it rises
    # without a measured aux power: the preset's
    none = _ranges(settings, None, drive_first=True)
    assert none[-1].model_consumption_wh_per_km == pytest.approx(c_ref)
