"""Route plans (core/route.py): the CSV form round-trips and names the line of what is wrong, the
plan of a trace keeps its length, time, height and stops, and the synthetic profile keeps every
segment's length and time, enters and ends as asked, cycles the kinetic energy its fluctuation
model says, and gives a 10-Hz trace's energy."""

import math

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_vehicle, simulate
from bev_energy_model.core.route import (
    MAX_SEGMENTS,
    PlanError,
    ProfileConfig,
    RoutePlan,
    RouteSegment,
    plan_from_trace,
    plan_to_csv_text,
    read_plan_csv,
    speed_profile,
    write_plan_csv,
)

VEH = load_vehicle('bmw_i3_2014')


def _trace(stops_at=(60.0, 200.0), dwell=20.0, v=12.0, grade=0.02, T=400.0, end_idle=15.0):
    """A drive at 10 Hz: launch, cruise at v with stops (decelerate / wait ``dwell`` /
    accelerate at 1 m/s^2 around each ``stops_at``), arrive at T, idle; constant grade."""
    t = np.arange(0.0, T + end_idle + 0.05, 0.1)
    sp = np.minimum(np.full(t.size, v), t * 1.0)  # launch
    for t0 in stops_at:
        sp = np.minimum(sp, np.clip(np.abs(t - t0 - dwell / 2) - dwell / 2, 0.0, None))
    sp = np.minimum(sp, np.clip(T - t, 0.0, None))  # arrival
    g = np.where(sp > 0.3, grade, 0.0)
    return t, sp, g


def test_segment_and_plan_problems_name_the_field():
    ok = RouteSegment(500.0, 10.0, 100.0, 105.0, stops=1)
    assert ok.problem() is None and ok.elevation_change_m == 5.0
    assert ok.grade == pytest.approx(math.asin(0.01))
    for seg, frag in [
        (RouteSegment(math.nan, 10.0), 'length_m'),
        (RouteSegment(-5.0, 10.0), 'length_m'),
        (RouteSegment(500.0, 0.0), 'speed_mps'),
        (RouteSegment(500.0, math.inf), 'speed_mps'),
        (RouteSegment(500.0, 100.0), 'above'),
        (RouteSegment(500.0, 10.0, stops=-1), 'stops'),
        (RouteSegment(500.0, 10.0, stops=400), 'stops'),
        (RouteSegment(500.0, 10.0, 100.0, math.nan), 'both or neither'),
        (RouteSegment(500.0, 10.0, 0.0, 400.0), 'steeper'),
        (RouteSegment(500.0, 10.0, grade_rad=math.nan), 'grade_rad'),
        (RouteSegment(500.0, 10.0, 1e5, 1e5), 'outside'),
    ]:
        why = seg.problem()
        assert why and frag in why, (seg, why)
    assert RoutePlan(()).problems() == ['the plan has no segments']
    bad = RoutePlan((ok, RouteSegment(-1.0, 5.0)), aux_power_w=-3.0)
    probs = bad.problems()
    assert any('segment 1: length_m' in p for p in probs) and any(
        'aux_power_w' in p for p in probs
    )
    with pytest.raises(PlanError, match='segment 1'):
        bad.check()
    many = RoutePlan(tuple([ok] * (MAX_SEGMENTS + 1)))
    assert 'at most' in many.problems()[0]


def test_csv_round_trip_and_errors(tmp_path):
    plan = RoutePlan(
        (RouteSegment(500.0, 10.0, 100.0, 102.5, stops=1), RouteSegment(320.5, 22.0, 102.5, 99.0)),
        stop_duration_s=12.0,
        aux_power_w=1500.0,
        min_arrival_soc=0.15,
        plan_id='to work',
    )
    p = write_plan_csv(plan, tmp_path / 'r.csv')
    back = read_plan_csv(p)
    assert back == plan
    text = plan_to_csv_text(plan)
    assert 'length_m,start_elevation_m,end_elevation_m,speed_mps,stops' in text
    # 'as now' and defaults, and the grade form
    g = RoutePlan((RouteSegment(400.0, 8.0, grade_rad=0.03, stops=2),))
    back = read_plan_csv(write_plan_csv(g, tmp_path / 'g.csv'))
    assert back.aux_power_w is None and back.stop_duration_s is None
    assert back.segments[0].grade_rad == pytest.approx(0.03) and back.segments[0].stops == 2
    assert back.start_distance_m is None and back.min_arrival_soc is None
    for body, frag in [
        ('length_m,speed_mps\n-5,10\n', ':2: length_m'),
        ('length_m,speed_mps\nnan,10\n', ':2: length_m'),
        ('length_m,speed_mps\n500,x\n', ":2: speed_mps 'x' is not a number"),
        ('length_m,speed_mps,stops\n500,10,1.5\n', ':2: stops'),
        ('length_m,speed_mps\n500\n', ':2: 1 cells'),
        ('speed_mps\n10\n', 'header must name length_m'),
        ('length_m,speed_mps,colour\n5,5,red\n', 'unknown column'),
        ('length_m,speed_mps,start_elevation_m\n5,5,1\n', 'both start_elevation_m'),
        ('# only comments\n', 'no header'),
        ('length_m,speed_mps\n', 'no segments'),
        ('# aux_power_w: lots\nlength_m,speed_mps\n500,10\n', ':1: aux_power_w'),
        ('# min_arrival_soc: 3\nlength_m,speed_mps\n500,10\n', 'min_arrival_soc'),
    ]:
        f = tmp_path / 'bad.csv'
        f.write_text(body)
        with pytest.raises(PlanError) as ei:
            read_plan_csv(f)
        assert frag in str(ei.value), (body, str(ei.value))
    with pytest.raises(PlanError, match='r.csv'):
        read_plan_csv(tmp_path / 'nope' / 'r.csv')
    (tmp_path / 'bin.csv').write_bytes(b'\xff\xfe\x00bad')
    with pytest.raises(PlanError, match='UTF-8'):
        read_plan_csv(tmp_path / 'bin.csv')


def test_plan_from_trace_keeps_length_time_height_and_stops():
    t, v, g = _trace()
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    plan = plan_from_trace(t, v, g, segment_m=500.0, start_elevation_m=300.0)
    assert plan.length_m == pytest.approx(d[-1], abs=1e-6)
    assert plan.time_s == pytest.approx(t[-1] - t[0], rel=1e-9)
    # two stops on the way; the standstill at the end is the arrival, not a stop
    assert plan.stops == 2
    dh = np.sum(0.5 * (np.sin(g[1:]) + np.sin(g[:-1])) * np.diff(d))
    assert plan.elevation_change_m == pytest.approx(dh, abs=1e-6)
    assert plan.segments[0].start_elevation_m == 300.0
    for a, b in zip(plan.segments, plan.segments[1:]):
        assert a.end_elevation_m == b.start_elevation_m
    assert all(s.length_m == pytest.approx(500.0) for s in plan.segments[:-1])
    # the mean speed is the segment's length over its time
    assert all(0 < s.speed_mps <= 12.0 + 1e-9 for s in plan.segments)
    # a short last piece joins the one before
    p2 = plan_from_trace(t, v, g, segment_m=d[-1] / 2.1)
    assert len(p2) == 2 and p2.length_m == pytest.approx(d[-1])
    for bad, frag in [
        ((t, -v, g), 'speed'),
        ((t[::-1], v, g), 'increasing'),
        ((t, v * 0.0, g), 'nothing to plan'),
        ((t[:1], v[:1], g[:1]), '>= 2'),
    ]:
        with pytest.raises(PlanError, match=frag):
            plan_from_trace(*bad)


def test_plan_of_a_real_trip(shared_data):
    from bev_energy_model.core.forecast import TripData
    from bev_energy_model.core.tum import implied_climb_descent_m, load_tum_trip

    src = shared_data / 'tum_i3' / 'TripA09.csv'
    if not src.is_file():
        pytest.skip('TUM trip A09 not available')
    trip = load_tum_trip(src)
    td = TripData.from_tum(trip)
    plan = plan_from_trace(td.time_s, td.speed_mps, td.grade_rad, 500.0)
    assert plan.length_m == pytest.approx(td.distance_m[-1], rel=1e-9)
    assert plan.time_s == pytest.approx(td.time_s[-1], rel=1e-9)
    assert plan.elevation_change_m == pytest.approx(implied_climb_descent_m(trip)[2], abs=0.5)
    assert 10 <= plan.stops <= 40  # an urban trip (A09: 24 standstills of >= 0 s)


def test_profile_keeps_every_segment_and_ends_as_asked():
    segs = (
        RouteSegment(500.0, 6.0, stops=2),
        RouteSegment(500.0, 14.0, 0.0, 10.0),
        RouteSegment(1200.0, 30.0, 10.0, -5.0),
        RouteSegment(600.0, 8.0, stops=1),
    )
    plan = RoutePlan(segs)
    pr = speed_profile(plan, initial_speed_mps=5.0)
    assert pr.speed_mps[0] == 5.0 and pr.speed_mps[-1] == 0.0
    assert np.all(pr.speed_mps >= 0) and np.all(np.diff(pr.time_s) > 0)
    L = np.array([s.length_m for s in segs])
    T = np.array([s.time_s for s in segs])
    Lr = np.bincount(pr.segment[1:], weights=np.diff(pr.distance_m), minlength=len(segs))
    assert np.allclose(Lr, L, atol=3.0)
    assert np.allclose(pr.segment_time_s, T, rtol=0.03, atol=3.0)
    assert pr.time_s[-1] == pytest.approx(plan.time_s, rel=0.01)
    # the stops: standstills inside the plan (the arrival at the end is the last one)
    stand = pr.speed_mps == 0.0
    starts = np.flatnonzero(stand[1:] & ~stand[:-1]) + 1
    assert starts.size == plan.stops + 1
    # the cruise speed is above the mean speed (the ramps, stops and dips take time)
    assert np.all(pr.cruise_mps >= np.array([s.speed_mps for s in segs]) - 1e-6)
    # grade per segment, none at standstill
    seg_of = pr.segment[1:]
    moving = (pr.speed_mps[1:] > 0) | (pr.speed_mps[:-1] > 0)
    want = np.array([s.grade for s in segs])[seg_of]
    assert np.allclose(pr.grade_rad[1:][moving], want[moving])
    assert np.all(pr.grade_rad[1:][~moving] == 0.0)
    # not ending at standstill: the last speed is the cruise speed
    open_end = speed_profile(plan, 0.0, end_at_standstill=False)
    assert open_end.speed_mps[-1] > 5.0


def test_profile_fluctuations_cycle_the_configured_kinetic_energy():
    cfg = ProfileConfig()
    segs = tuple(RouteSegment(500.0, v) for v in (8.0, 8.0, 16.0, 16.0, 24.0, 24.0))
    pr = speed_profile(RoutePlan(segs), 8.0, cfg, end_at_standstill=False)
    pke = np.maximum(np.diff(pr.speed_mps**2) / 2.0, 0.0)
    per_seg = np.bincount(pr.segment[1:], weights=pke, minlength=len(segs)) / 500.0
    want = np.interp([s.speed_mps for s in segs], cfg.fluct_speed_mps, cfg.fluct_pke_mps2)
    # within the ramps between segments (which count towards it)
    assert np.allclose(per_seg[1::2], want[1::2], rtol=0.05)
    none = ProfileConfig(fluct_pke_mps2=())
    flat = speed_profile(RoutePlan(segs), 8.0, none, end_at_standstill=False)
    assert np.sum(np.maximum(np.diff(flat.speed_mps**2), 0)) < 0.6 * np.sum(2 * pke)


def test_profile_energy_equals_a_10_hz_trace_of_it():
    segs = tuple(
        RouteSegment(500.0, v, stops=s) for v, s in ((7.0, 1), (12.0, 0), (20.0, 0), (9.0, 2))
    )
    pr = speed_profile(RoutePlan(segs))
    t10 = np.append(np.arange(0.0, pr.time_s[-1], 0.1), pr.time_s[-1])
    v10 = np.interp(t10, pr.time_s, pr.speed_mps)
    k = np.clip(np.searchsorted(pr.time_s, t10, side='left'), 0, len(pr) - 1)
    g10 = np.where(v10 > 0, pr.grade_rad[k], 0.0)
    a = simulate(VEH, pr.time_s, pr.speed_mps, grade_rad=pr.grade_rad, aux_power_w=400.0)
    b = simulate(VEH, t10, v10, grade_rad=g10, aux_power_w=400.0)
    ea, eb = np.dot(a.battery_power_w, a.dt_s), np.dot(b.battery_power_w, b.dt_s)
    assert ea == pytest.approx(eb, rel=0.01)
    assert len(pr) < 0.2 * t10.size  # the point of the coarse steps


def test_infeasible_segments_overrun_without_nan():
    # 30 stops in 300 m at a mean of 25 m/s cannot be driven at typical accelerations
    plan = RoutePlan((RouteSegment(300.0, 25.0, stops=30), RouteSegment(50.0, 60.0)))
    pr = speed_profile(plan, 40.0)
    assert np.all(np.isfinite(pr.speed_mps)) and np.all(np.diff(pr.time_s) > 0)
    assert pr.time_s[-1] > plan.time_s  # it takes longer than planned, it does not fail
    d = np.bincount(pr.segment[1:], weights=np.diff(pr.distance_m), minlength=2)
    assert d.sum() == pytest.approx(350.0, abs=5.0)
    with pytest.raises(PlanError):
        speed_profile(RoutePlan((RouteSegment(-1.0, 5.0),)))


def test_remaining_part_of_a_plan():
    plan = RoutePlan(
        (RouteSegment(500.0, 10.0, 0.0, 10.0, stops=2), RouteSegment(500.0, 20.0, 10.0, 0.0)),
        start_distance_m=100.0,
    )
    r = plan.remaining(250.0)
    assert r.length_m == pytest.approx(750.0) and r.start_distance_m is None
    assert r.segments[0].start_elevation_m == pytest.approx(5.0)
    assert r.segments[0].stops == 1
    assert plan.remaining(0.0) is plan and len(plan.remaining(2000.0)) == 0
