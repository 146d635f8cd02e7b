"""The arrival estimator (core/arrival.py): at the start of a plan it is predict_energy over the
plan's profile; along the plan its cached sums give what a fresh chain run gives; a moved
calibration is followed linearly; the probability, bounds and margin behave as documented; bad
and impossible plans get an answer, never a NaN; and bev forecast --route plan keeps the
contract without reading a future measurement."""

import argparse
from dataclasses import replace
import json
import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_vehicle, simulate
from bev_energy_model.core.arrival import (
    ArrivalEstimator,
    calibration_from_fields,
    prior_calibration,
)
from bev_energy_model.core.calibration import LoadCalibrator
from bev_energy_model.core.forecast import ForecastConfig, predict_energy
from bev_energy_model.core.route import (
    PlanError,
    ProfileConfig,
    RoutePlan,
    RouteSegment,
    speed_profile,
)

VEH = load_vehicle('bmw_i3_2014')


def _plan(km=20.0, aux=None, min_soc=None, hilly=True):
    segs = []
    h = 200.0
    rng = np.random.default_rng(3)
    for i in range(int(km * 2)):
        v = (8.0, 13.0, 25.0, 30.0)[(i // 6) % 4]
        dh = 8.0 * math.sin(i / 3.0) if hilly else 0.0
        segs.append(
            RouteSegment(500.0, v, h, h + dh, stops=int(rng.integers(0, 2)) if v < 10 else 0)
        )
        h += dh
    return RoutePlan(tuple(segs), aux_power_w=aux, min_arrival_soc=min_soc, plan_id='test')


def _cal(rolling=1.15, aero=0.9, aux=250.0, mass=1.05, d0=4000.0, t0=400.0, transients=True):
    c = LoadCalibrator(VEH)
    c.x[:4] = [rolling, aero, aux, mass]
    if not transients:  # no cold-start excess, no wake-up draw
        for n in ('rolling_cold', 'aux_start_w'):
            c.x[c.names.index(n)] = 0.0
    c.dist_total, c.time_total = d0, t0
    return c.calibration()


def test_at_the_start_it_is_predict_energy_over_the_profile():
    plan = _plan()
    cal = _cal()
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.8, cal, 0.0, 20.0)
    r = est.estimate(0.0, 0.8, 1e-4, cal, hvac_now_w=1500.0, ambient_c=5.0)
    pr = est.profile
    hv = ForecastConfig().hvac
    ahead = hv.ahead_w(1500.0, 5.0, pr.time_s - pr.time_s[0])
    ref = predict_energy(VEH, cal, pr.time_s, pr.speed_mps, pr.grade_rad, ahead, 0.8, 1e-4, 20.0)
    assert r.status == 'ok' and r.calibrated
    assert r.energy_to_go_wh == pytest.approx(ref.energy_wh, rel=2e-3)
    assert r.soc_at_arrival == pytest.approx(ref.end_soc, abs=2e-4)
    assert r.distance_to_go_m == pytest.approx(plan.length_m)
    # the bounds hold predict_energy's terms plus the plan-to-profile price
    assert r.energy_std_wh > ref.energy_std_wh
    drive_wh = r.energy_to_go_wh - r.aux_ahead_mean_w * r.time_to_go_s / 3600.0
    rel = ProfileConfig().plan_rel_std_at(plan.length_m)
    assert r.std_parts_wh['plan'] == pytest.approx(rel * drive_wh, rel=0.02)
    assert r.energy_to_go_lower_wh < r.energy_to_go_wh < r.energy_to_go_upper_wh


def test_along_the_plan_the_cache_is_a_fresh_chain_run():
    plan = _plan(aux=800.0)
    cal = _cal(transients=False)
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.8, cal)
    pr = est.profile
    prev = math.inf
    for frac in (0.0, 0.25, 0.5, 0.77, 0.99):
        k = int(np.searchsorted(pr.distance_m, frac * plan.length_m))
        k = max(k, 1) if frac > 0 else 0
        r = est.estimate(float(pr.distance_m[k]), 0.8, 0.0, cal)
        assert r.energy_to_go_wh < prev
        prev = r.energy_to_go_wh
        # the chain over the rest of the profile, run afresh from sample k
        res = simulate(
            cal.vehicle(VEH),
            pr.time_s[k:],
            pr.speed_mps[k:],
            grade_rad=pr.grade_rad[k:],
            aux_power_w=800.0 + 250.0,
            soc0=0.8,
        )
        e = float(np.dot(res.battery_power_w, res.dt_s)) / 3600.0
        assert r.energy_to_go_wh == pytest.approx(e, rel=1e-6, abs=1e-6), frac
        assert r.time_to_go_s == pytest.approx(pr.time_s[-1] - pr.time_s[k])
    end = est.estimate(plan.length_m, 0.5, 0.0, cal)
    assert end.status == 'arrived' and end.energy_to_go_wh == 0.0 and end.soc_at_arrival == 0.5
    # the cumulative energy along the plan ends at the energy to go (with transients too)
    full = _cal()
    r = est.estimate(1234.0, 0.8, 0.0, full, hvac_now_w=900.0)
    j, phi, p, t_p, coef = est.last_coef
    along = est.energy_along(j, phi, p, t_p, coef)
    assert along[-1] / 3600.0 == pytest.approx(r.energy_to_go_wh, rel=1e-9)


def test_a_moved_calibration_is_followed_linearly():
    plan = _plan()
    c0 = _cal(1.0, 1.0, 0.0, 1.0)
    c1 = _cal(1.12, 0.9, 300.0, 1.06)
    a = ArrivalEstimator(VEH)
    a.set_plan(plan, 0.8, c0)
    ra = a.estimate(3000.0, 0.8, 0.0, c1)
    assert a.chain_runs == 1  # within the relinearisation limits
    b = ArrivalEstimator(VEH)
    b.set_plan(plan, 0.8, c1)
    rb = b.estimate(3000.0, 0.8, 0.0, c1)
    assert ra.energy_to_go_wh == pytest.approx(rb.energy_to_go_wh, rel=3e-3)
    assert ra.soc_at_arrival == pytest.approx(rb.soc_at_arrival, abs=5e-4)
    # beyond the limits the chain runs again
    a.estimate(3000.0, 0.8, 0.0, _cal(1.5, 1.0, 0.0, 1.0))
    assert a.chain_runs == 2


def test_probability_bounds_and_margin():
    plan = _plan(km=40.0, aux=600.0)
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.8)
    rs = [est.estimate(0.0, s, 2.5e-5) for s in np.linspace(0.1, 1.0, 19)]
    probs = [r.probability_arrival for r in rs]
    assert all(b >= a for a, b in zip(probs, probs[1:])) and probs[0] < 0.01 < 0.99 < probs[-1]
    for r in rs:
        assert r.soc_at_arrival_lower < r.soc_at_arrival < r.soc_at_arrival_upper
        if r.soc_at_arrival > r.min_soc:
            assert r.margin_m > 0
        else:
            assert -plan.length_m <= r.margin_m <= 0
    # at the SOC that just arrives at min_soc: p = 1/2, margin ~ 0
    drop = rs[-1].soc_now - rs[-1].soc_at_arrival
    edge = est.estimate(0.0, est.min_soc + drop, 2.5e-5)
    assert edge.probability_arrival == pytest.approx(0.5, abs=0.02)
    assert abs(edge.margin_m) < 0.02 * plan.length_m
    # with half the energy needed, the SOC meets the minimum about half-way
    half = est.estimate(0.0, est.min_soc + 0.5 * drop, 2.5e-5)
    assert half.margin_m == pytest.approx(-0.5 * plan.length_m, rel=0.15)
    # a plan's own minimum overrides the estimator's
    est.set_plan(replace(plan, min_arrival_soc=0.3), 0.8)
    assert est.estimate(0.0, 0.8, 0.0).min_soc == 0.3
    # the preset prior is wider than a learned calibration
    est.set_plan(plan, 0.8)
    wide = est.estimate(0.0, 0.8, 0.0, None)
    learned = calibration_from_fields(
        {
            'rolling_factor_std': 0.02,
            'aero_factor_std': 0.02,
            'aux_offset_std_w': 30.0,
            'mass_factor_std': 0.01,
            'height_error_std_m': 1.0,
            'distance_learned_m': 30000.0,
        }
    )
    narrow = est.estimate(0.0, 0.8, 0.0, learned)
    assert wide.std_parts_wh['calibration'] > 2 * narrow.std_parts_wh['calibration']


def test_bad_and_impossible_plans_never_give_nan():
    est = ArrivalEstimator(VEH)
    with pytest.raises(PlanError, match='segment 0: length_m'):
        est.set_plan(RoutePlan((RouteSegment(math.nan, 10.0),)))
    assert est.plan is None
    with pytest.raises(PlanError, match='no plan'):
        est.estimate(0.0, 0.5)
    huge = RoutePlan((RouteSegment(1.0e6, 25.0),) * 5)  # 5000 km
    est.set_plan(huge, 0.9)
    assert est.unreachable and est.profile is None  # not simulated
    r = est.estimate(10.0, 0.9, 1e-4)
    assert r.status == 'unreachable' and r.probability_arrival == 0.0
    assert -huge.length_m < r.margin_m < -0.8 * huge.length_m and 'not simulated' in r.message
    for k, v in r.msg_fields().items():
        assert math.isfinite(float(v)), k
    est.set_plan(_plan(), 0.8)
    for args in [(math.nan, 0.5), (-50.0, math.nan), (1e9, 0.5, math.inf), (100.0, 2.0, -1.0)]:
        out = est.estimate(*args)
        assert all(math.isfinite(float(v)) for v in out.msg_fields().values()), args


def test_calibration_from_message_fields():
    snap = _cal(1.2, 0.8, 150.0, 1.1)
    back = calibration_from_fields(snap.msg_fields())
    for k in ('rolling', 'aero', 'mass'):
        assert back.values[k] == pytest.approx(snap.values[k])
        assert back.std[k] == pytest.approx(snap.std[k])
    assert back.values['aux_w'] == pytest.approx(snap.aux_offset_w())
    cov = back.cov()
    assert np.allclose(cov, np.diag(np.diag(cov)))  # the message carries no covariance
    # garbage in a field falls back, never NaN
    bad = calibration_from_fields({'rolling_factor': math.nan, 'aux_offset_w': 'x'})
    assert bad.values['rolling'] == 1.0 and bad.values['aux_w'] == 0.0
    prior = prior_calibration(VEH, None, 1000.0, 100.0)
    assert prior.values['rolling'] == 1.0 and prior.distance_since_start_m == 1000.0


def test_profile_is_cheap_to_query_for_a_long_plan():
    plan = RoutePlan(
        tuple(RouteSegment(500.0, 25.0 if i % 10 else 12.0, stops=0) for i in range(400))
    )  # 200 km
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.95)
    assert len(est.profile) < 30000
    r = est.estimate(100000.0, 0.6, 1e-4, _cal())
    assert r.distance_to_go_m == pytest.approx(100000.0)


# ---- bev forecast --route plan -------------------------------------------------------------
def _sim_trip():
    from test_forecast import sim_trip

    return sim_trip(hvac=800.0)


def test_forecast_plan_mode_contract_and_no_future_measurement():
    from test_forecast import KEYS, _future_garbage

    from bev_energy_model.core.forecast import checkpoint_indices, forecast_trip

    veh = load_vehicle('tum_i3_battery_identified')
    tr = _sim_trip()
    out = forecast_trip(veh, tr, [0.3, 0.6], route='plan').as_dict()
    json.dumps(out, allow_nan=False)
    assert out['route'] == 'plan'
    act = forecast_trip(veh, tr, [0.3, 0.6]).as_dict()
    for c, a in zip(out['checkpoints'], act['checkpoints']):
        assert KEYS <= set(c) and set(c) == set(a)
        assert c['predicted_energy_lower_wh'] < c['predicted_energy_wh']
        assert c['predicted_energy_wh'] < c['predicted_energy_upper_wh']
        # the plan of an EPA cycle costs within the plan-to-profile spread of its trace
        assert c['predicted_energy_wh'] == pytest.approx(a['predicted_energy_wh'], rel=0.15)
    k = checkpoint_indices(tr.distance_m, [0.6])[0]
    b = forecast_trip(veh, _future_garbage(tr, k), [0.6], route='plan').as_dict()
    assert b['checkpoints'][0] == out['checkpoints'][1]
    with pytest.raises(ValueError, match='route'):
        forecast_trip(veh, tr, [0.5], route='planned')


def _cmd(argv):
    from bev_energy_model.commands import forecast as cmd

    parser = argparse.ArgumentParser(prog='bev')
    cmd.register(parser.add_subparsers())
    args = parser.parse_args(['forecast', *argv])
    return args.func(args)


def test_speed_profile_of_the_plan_is_what_the_estimator_drives():
    plan = _plan(km=5.0)
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.8, None, 3.0)
    pr = speed_profile(plan, 3.0)
    assert np.array_equal(est.profile.speed_mps, pr.speed_mps)


def test_a_route_beyond_the_charge_left_is_driven_to_its_end():
    """The chain's SOC window is opened for the prediction: 200 km on an i3 needs more than
    the pack holds; the energy is the route's and the SOC on arrival goes below empty."""
    plan = RoutePlan(tuple(RouteSegment(500.0, 22.0) for _ in range(400)))
    est = ArrivalEstimator(VEH)
    est.set_plan(plan, 0.9)
    r = est.estimate(0.0, 0.9, 1e-4, None, aux_given_w=430.0)
    per_km = r.energy_to_go_wh / 200.0
    assert 90.0 < per_km < 200.0  # the whole route, not what the window let through
    usable = (0.9 - VEH.soc_min) * VEH.capacity_ah * 350.0
    assert r.energy_to_go_wh > 1.2 * usable
    assert r.soc_at_arrival < 0.0 and r.probability_arrival < 0.1  # (the wide preset prior)
    # the margin: minus the distance short, where the SOC along the route meets the minimum
    reach = (0.9 - VEH.soc_min) / (0.9 - r.soc_at_arrival) * 200000.0
    assert r.margin_m == pytest.approx(-(200000.0 - reach), rel=0.05)
