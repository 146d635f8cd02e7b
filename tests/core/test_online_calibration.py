"""core.calibration.OnlineCalibration: the calibration on two live streams (model rows and the
measured pack), matched by stamp whatever their order; the calibrated chain that follows it."""

from dataclasses import replace
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import StreamingModel, load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.calibration import OnlineCalibration, run_calibration

VEH = load_vehicle('bmw_i3_2014')
TRUTH = replace(
    VEH,
    rolling_resistance=VEH.rolling_resistance * 1.3,
    drag_coefficient=VEH.drag_coefficient * 0.85,
)


def _drive():
    c = resample(load_cycle('udds'), 10.0)
    t, v = c.time_s + 1000.0, c.speed_mps
    meas = simulate(TRUTH, t, v, aux_power_w=np.full(t.size, VEH.aux_power_w + 400.0), soc0=0.9)
    p = np.asarray(meas.battery_power_w) + np.random.default_rng(1).normal(0.0, 50.0, t.size)
    return t, v, p


def _rows(t, v):
    m = StreamingModel(VEH, soc0=0.9)
    return [m.step(t[k], v[k]) for k in range(t.size)]


def _feed(order, t, rows, p):
    """Feed rows and measurements in an order ('row' / 'meas', index) list; the windows."""
    oc = OnlineCalibration(VEH)
    wins = []
    for kind, k in order:
        if kind == 'row':
            wins += oc.add_row(t[k], rows[k], k)
        else:
            wins += oc.add_measurement(t[k], p[k])
    return oc, wins


def test_the_same_pairs_whatever_the_order():
    t, v, p = _drive()
    rows = _rows(t, v)
    n = t.size
    orders = {
        'row first': [(w, k) for k in range(n) for w in ('row', 'meas')],
        'measurement first': [(w, k) for k in range(n) for w in ('meas', 'row')],
        # rows 50 samples ahead, then measurements 30 ahead of the rows
        'rows ahead': [('row', k) for k in range(50)]
        + [
            x
            for k in range(n)
            for x in ([('meas', k)] + ([('row', k + 50)] if k + 50 < n else []))
        ],
        'measurements ahead': [('meas', k) for k in range(30)]
        + [
            x
            for k in range(n)
            for x in ([('row', k)] + ([('meas', k + 30)] if k + 30 < n else []))
        ],
    }
    results = {}
    for name, order in orders.items():
        assert sorted(order) == sorted([(w, k) for k in range(n) for w in ('row', 'meas')])
        oc, wins = _feed(order, t, rows, p)
        assert oc.pending == 0 and oc.matched == n and oc.out_of_order == 0
        # the reference consumption too: it carries the drive's pace and aux draw up to the
        # window (counted as rows are matched; before, as they arrived: rows ahead changed it)
        results[name] = [
            (
                w.time_s,
                w.tag,
                tuple(w.calibration.values.values()),
                w.consumption_wh_per_km,
                w.consumption_std_wh_per_km,
            )
            for w in wins
        ]
    first = results.pop('row first')
    assert len(first) > 100
    for name, res in results.items():
        assert res == first, name  # exactly: the same pairs in the same order
    # and the same numbers as the whole-array path
    ref = simulate(VEH, t, v, soc0=0.9)
    run = run_calibration(VEH, ref, p)
    assert [w[1] for w in first] == list(run.window_end_index)
    got = np.array([w[2] for w in first])
    assert np.allclose(got, run.values, rtol=1e-9, atol=1e-9)


def test_asynchronous_measurements_are_interpolated_at_the_stamps():
    """A bus that samples the pack 50 ms after the drive samples: the power at each stamp is
    interpolated; a gap longer than max_gap_s leaves the samples in it without a measurement."""
    t, v, p = _drive()
    rows = _rows(t, v)
    tm = t + 0.05
    pm = np.interp(tm, t, p)
    oc = OnlineCalibration(VEH, max_gap_s=0.5)
    gap = (tm > 1300.0) & (tm < 1310.0)
    for k in range(t.size):
        oc.add_row(t[k], rows[k])
        if not gap[k]:
            oc.add_measurement(tm[k], pm[k])
    # the samples in the 10 s gap (and the first, before any measurement) have none
    assert 95 <= oc.unmatched <= 105
    f = oc.estimator.calibration()
    ref = simulate(VEH, t, v, soc0=0.9)
    sync = run_calibration(VEH, ref, p).final
    assert f.aux_offset_w() == pytest.approx(sync.aux_offset_w(), abs=60.0)
    assert f.values['aux_w'] == pytest.approx(sync.values['aux_w'], abs=60.0)


def test_no_measurements_bounded_queue_and_no_estimate():
    t, v, _ = _drive()
    rows = _rows(t, v)
    oc = OnlineCalibration(VEH, wait_s=30.0)
    for k in range(t.size):
        assert oc.add_row(t[k], rows[k]) == []
        assert oc.pending <= 302  # 30 s of 10 Hz samples
    assert oc.windows == 0 and oc.effective(t[-1]) is None
    assert oc.unmatched == t.size - oc.pending
    # the calibrated chain is the open loop then, exactly
    m = StreamingModel(VEH, soc0=0.9)
    oc2 = OnlineCalibration(VEH, soc0=0.9)
    for k in range(0, t.size, 7):
        a, b = m.step(t[k], v[k]), oc2.calibrated_step(t[k], v[k])
        assert a == b


def test_out_of_order_and_late_measurements_are_counted():
    t, v, p = _drive()
    rows = _rows(t, v)
    oc = OnlineCalibration(VEH, wait_s=1.0)
    for k in range(100):
        oc.add_row(t[k], rows[k])
    oc.add_measurement(t[5], p[5])  # the rows up to t[89] went on without it
    oc.add_measurement(t[4], p[4])  # earlier than the last: dropped
    assert oc.late == 1 and oc.out_of_order == 1
    oc.add_measurement(t[95], math.inf)  # present but unusable: no value for its rows
    assert oc.pending < 100


def test_the_calibrated_chain_follows_the_measured_pack():
    """After the delay the calibrated chain uses the estimate: its power is close to the
    measured one, the open loop's is not; SOC and totals continue across the updates."""
    c = resample(load_cycle('udds'), 10.0)
    t = np.concatenate([c.time_s, c.time_s + c.time_s[-1] + 0.1]) + 1000.0
    v = np.concatenate([c.speed_mps, c.speed_mps])
    truth = simulate(TRUTH, t, v, aux_power_w=np.full(t.size, VEH.aux_power_w + 400.0), soc0=0.9)
    p = np.asarray(truth.battery_power_w)
    oc = OnlineCalibration(VEH, delay_s=20.0, soc0=0.9)
    m = StreamingModel(VEH, soc0=0.9)
    ol, cal, snaps = [], [], []
    for k in range(t.size):
        r = m.step(t[k], v[k])
        snaps += oc.add_row(t[k], r)
        snaps += oc.add_measurement(t[k], p[k])
        rc = oc.calibrated_step(t[k], v[k], 0.0, None, r.distance_m)
        ol.append(r.battery_power_w)
        cal.append(rc.battery_power_w)
        if oc.current is not None:  # the latest snapshot at least 20 s old
            used = [w for w in snaps if w.calibration is oc.current][0]
            assert t[k] - used.time_s >= 20.0
            assert all(w.time_s > t[k] - 20.0 for w in snaps if w.time_s > used.time_s)
    ol, cal = np.array(ol), np.array(cal)
    second = t >= t[c.time_s.size]
    dt = truth.dt_s[second]
    e_meas = float(np.dot(p[second], dt))
    e_ol = float(np.dot(ol[second], dt))
    e_cal = float(np.dot(cal[second], dt))
    assert abs(e_cal - e_meas) < 0.25 * abs(e_ol - e_meas)
    assert abs(e_cal - e_meas) / e_meas < 0.03
    assert rc.soc < r.soc  # more energy drawn: lower SOC, one coulomb count
    assert rc.battery_energy_wh == pytest.approx(float(np.dot(cal, truth.dt_s)) / 3600.0, rel=1e-9)
    # a snapshot is not applied before its delay
    w0 = snaps[0]
    oc2 = OnlineCalibration(VEH, delay_s=20.0)
    oc2._queue.append((w0.time_s, w0.calibration))
    assert oc2.effective(w0.time_s + 19.9) is None
    assert oc2.effective(w0.time_s + 20.0) is w0.calibration
    # reset: back to the preset and an empty queue
    oc.reset(0.9)
    assert oc.current is None and oc.pending == 0 and oc.estimator.updates == 0
    assert oc.model.vehicle is VEH and oc.model.soc == 0.9


def test_the_pace_has_the_reference_cycles_as_its_prior():
    """The drive's pace for the aux per km ahead: the reference cycle's at the start, the drive's
    own as its distance outweighs ``pace_prior_m``, continuous in between - a 10-minute jam at
    the start (TripA08) no longer switches the model's Wh/km at its first km."""
    c = resample(load_cycle('udds'), 10.0)
    jam = np.arange(0.0, 600.0, 0.1)
    t = np.concatenate([jam, c.time_s + 600.1])
    v = np.concatenate([np.full(jam.size, 0.5), c.speed_mps])  # crawling at 0.5 m/s: 300 m
    p = np.full(t.size, 3000.0)  # (the measured power does not enter the pace)
    oc = OnlineCalibration(VEH)
    s_ref = oc.reference.s_per_km
    assert oc.pace_s_per_km == pytest.approx(s_ref)
    rows = _rows(t, v)
    wins = []
    for k in range(t.size):
        wins += oc.add_row(t[k], rows[k])
        wins += oc.add_measurement(t[k], p[k])
    d_km = oc._pace_d / 1000.0
    assert oc.pace_s_per_km == pytest.approx((oc._pace_t + 10.0 * s_ref) / (d_km + 10.0))
    cons = np.array([w.consumption_wh_per_km for w in wins])
    assert np.max(np.abs(np.diff(cons))) < 10.0  # no step (was ~3x at the first km)
    own = OnlineCalibration(VEH, pace_prior_m=0.0)
    assert own.pace_s_per_km is None  # not moved yet: the cycle's
    with pytest.raises(ValueError):
        OnlineCalibration(VEH, pace_prior_m=-1.0)
