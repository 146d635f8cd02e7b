"""arrival_node: takes the latched route plan, tracks progress by the distance driven, publishes
one estimate per second of input time stamped with the inputs, uses model_calibration when it
is published (the preset prior otherwise, said in /diagnostics), and answers bad, behind and
impossible plans (and bad inputs) without dying or publishing NaN."""

import math

import numpy as np
import pytest

from bev_energy_model.nodes.common import data_qos, latched_qos, s_to_stamp, stamp_to_s


def _drive(n=900, dt=0.1):
    """A drive at 10 Hz: accelerate to 15 m/s, cruise (90 s, ~1.2 km)."""
    t = np.arange(n) * dt
    v = np.minimum(t * 1.0, 15.0)
    return t + 100.0, v


def _plan_msg(length_m=3000.0, seg=500.0, speed=12.0, stamp=0.0, **kw):
    from bev_energy_model.core.route import RoutePlan, RouteSegment
    from bev_energy_model.nodes.arrival_node import plan_to_msg

    k = int(round(length_m / seg))
    plan = RoutePlan(tuple(RouteSegment(seg, speed, 0.0, 0.0) for _ in range(k)), plan_id='home')
    msg = plan_to_msg(plan, stamp)
    for key, val in kw.items():
        setattr(msg, key, val)
    return msg


class _Rig:
    def __init__(self, rig, **params):
        from bev_energy_model.nodes.arrival_node import ArrivalNode
        from bev_msgs.msg import (
            ArrivalEstimate,
            DriveSample,
            ModelCalibration,
            RoutePlan,
            SocEstimate,
        )

        self.rig = rig
        self.out = []
        self.plan_pub = rig.probe.create_publisher(RoutePlan, 'route_plan', latched_qos())
        self.node = None
        self.params = params
        self.cls = ArrivalNode
        rig.probe.create_subscription(
            ArrivalEstimate, 'arrival_estimate', self.out.append, data_qos()
        )
        self.drive = rig.probe.create_publisher(DriveSample, 'drive_sample', data_qos())
        self.soc = rig.probe.create_publisher(SocEstimate, 'soc_estimate', data_qos())
        self.cal = rig.probe.create_publisher(ModelCalibration, 'model_calibration', data_qos())
        self.DriveSample, self.SocEstimate = DriveSample, SocEstimate

    def start(self):
        self.node = self.rig.add(self.cls, 'arrival', **self.params)
        assert self.rig.spin(
            lambda: (
                self.drive.get_subscription_count() >= 1
                and self.soc.get_subscription_count() >= 1
                and self.rig.probe.count_publishers('arrival_estimate') >= 1
            )
        )
        return self.node

    def feed(self, t, v, soc=0.7, soc_var=1e-5, batch=100):
        n0 = self.node.received
        for i, (ti, vi) in enumerate(zip(t, v)):
            d = self.DriveSample(sequence=i, speed_mps=float(vi))
            d.header.stamp = s_to_stamp(float(ti))
            self.drive.publish(d)
            s = self.SocEstimate(soc=soc, soc_variance=soc_var)
            s.header.stamp = s_to_stamp(float(ti))
            self.soc.publish(s)
            if (i + 1) % batch == 0:
                assert self.rig.spin(lambda k=i: self.node.received >= n0 + 2 * (k + 1))
        assert self.rig.spin(lambda: self.node.received >= n0 + 2 * len(t))


def test_latched_plan_progress_and_one_hz_in_input_time(rig):
    r = _Rig(rig)
    r.plan_pub.publish(_plan_msg(3000.0))  # before the node exists: latched
    node = r.start()
    assert rig.spin(lambda: node.plans_received == 1)
    t, v = _drive()
    r.feed(t, v)
    assert rig.spin(lambda: len(r.out) >= 90)
    est = [m for m in r.out if m.status == m.STATUS_OK]
    stamps = np.array([stamp_to_s(m.header.stamp) for m in est])
    assert np.all(np.diff(stamps) >= 1.0 - 1e-9) and np.all(np.diff(stamps) < 1.2)
    assert set(np.round(stamps, 6)) <= set(np.round(t, 6))  # stamped with the inputs' time
    d = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    last = est[-1]
    assert last.progress_m == pytest.approx(np.interp(stamps[-1], t, d), abs=1e-6)
    assert last.distance_to_go_m == pytest.approx(3000.0 - last.progress_m)
    togo = [m.energy_to_go_wh for m in est]
    # (not step by step: the profile's dips regenerate)
    assert togo[-1] < 0.6 * togo[0] and np.corrcoef([m.progress_m for m in est], togo)[0, 1] < -0.9
    assert last.plan_id == 'home' and not last.calibrated and last.soc_now == 0.7
    assert last.soc_at_arrival < 0.7 and 0.99 < last.probability_arrival <= 1.0
    assert last.energy_to_go_lower_wh < last.energy_to_go_wh < last.energy_to_go_upper_wh
    for m in r.out:
        bad = [f for f, ty in m.get_fields_and_field_types().items() if ty == 'double']
        assert all(math.isfinite(getattr(m, f)) for f in bad)
    assert rig.spin(lambda: 'arrival' in rig.diag)
    _, _, vals = rig.last_diag('arrival')
    assert vals['calibration_source'].startswith('preset prior')
    # driving past the end: arrived
    t2 = t[-1] + 0.1 + np.arange(1900) * 0.1
    r.feed(t2, np.full(t2.size, 15.0))
    assert rig.spin(lambda: r.out[-1].status == r.out[-1].STATUS_ARRIVED)
    assert r.out[-1].distance_to_go_m == 0.0


def test_model_calibration_is_used_when_published(rig):
    from bev_energy_model.core.arrival import ArrivalEstimator  # noqa: F401
    from bev_msgs.msg import ModelCalibration

    r = _Rig(rig)
    node = r.start()
    r.plan_pub.publish(_plan_msg(5000.0))
    assert rig.spin(lambda: node.plans_received == 1)
    t, v = _drive(300)
    r.feed(t, v)
    assert rig.spin(lambda: len(r.out) >= 20)
    before = r.out[-1]
    cal = ModelCalibration(rolling_factor=1.4, rolling_factor_std=0.03, aero_factor=1.0)
    cal.aero_factor_std, cal.mass_factor, cal.mass_factor_std = 0.03, 1.0, 0.02
    cal.aux_offset_w, cal.aux_offset_std_w = 400.0, 50.0
    cal.header.stamp = s_to_stamp(float(t[-1]))
    r.cal.publish(cal)
    assert rig.spin(lambda: node._calibration is not None)
    t2 = t[-1] + 0.1 + np.arange(30) * 0.1
    r.feed(t2, np.full(t2.size, 15.0))
    assert rig.spin(lambda: r.out[-1].calibrated)
    after = r.out[-1]
    assert after.energy_to_go_wh > before.energy_to_go_wh  # more road load and +400 W
    assert after.std_calibration_wh < before.std_calibration_wh  # learned, not the prior


def test_bad_behind_and_impossible_plans_are_answered(rig):
    from bev_msgs.msg import ArrivalEstimate, RoutePlan

    r = _Rig(rig)
    node = r.start()
    t, v = _drive(300)
    r.feed(t, v)
    assert rig.spin(lambda: len(r.out) >= 1)
    assert r.out[-1].status == ArrivalEstimate.STATUS_NO_PLAN

    def send(msg, status):
        n = len(r.out)
        r.plan_pub.publish(msg)
        assert rig.spin(lambda: len(r.out) > n and r.out[-1].status == status), [
            (m.status, m.message) for m in r.out[n:]
        ]
        return r.out[-1]

    bad = _plan_msg(1000.0)
    bad.segments[1].length_m = math.nan
    m = send(bad, ArrivalEstimate.STATUS_PLAN_REJECTED)
    assert 'segment 1: length_m' in m.message and m.energy_to_go_wh == 0.0
    assert rig.spin(lambda: rig.last_diag('arrival')[0] == 1)  # WARN
    assert 'rejected' in rig.last_diag('arrival')[1]
    neg = _plan_msg(1000.0)
    neg.segments[0].length_m = -20.0
    send(neg, ArrivalEstimate.STATUS_PLAN_REJECTED)
    send(_plan_msg(1000.0, aux_mode=7), ArrivalEstimate.STATUS_PLAN_REJECTED)
    # a plan of the whole drive that is shorter than what was already driven
    assert node.distance_m > 300.0
    behind = _plan_msg(200.0, seg=200.0, origin=RoutePlan.ORIGIN_DISTANCE, start_distance_m=0.0)
    m = send(behind, ArrivalEstimate.STATUS_PLAN_BEHIND)
    assert 'behind' in m.message
    # far beyond any charge: answered, not simulated
    huge = _plan_msg(4.0e6, seg=1.0e6, speed=30.0)
    m = send(huge, ArrivalEstimate.STATUS_UNREACHABLE)
    assert m.probability_arrival == 0.0 and m.margin_m < -3.0e6
    # a good plan replaces it
    m = send(_plan_msg(2000.0), ArrivalEstimate.STATUS_OK)
    assert m.plan_length_m == 2000.0
    assert node.plans_received == 6 and node.plans_rejected == 4
    assert node.counters.get('callback_exception', 0) == 0


def test_bad_inputs_are_counted_and_survived(rig):
    from bev_msgs.msg import SocEstimate

    r = _Rig(rig)
    node = r.start()
    r.plan_pub.publish(_plan_msg(2000.0))
    assert rig.spin(lambda: node.plans_received == 1)
    t, v = _drive(50)
    v = v.copy()
    v[10] = math.nan
    v[20] = -3.0
    r.feed(t, v)
    s = SocEstimate(soc=math.nan)
    s.header.stamp = s_to_stamp(float(t[-1]) + 0.05)
    r.soc.publish(s)
    assert rig.spin(lambda: node.counters.get('soc_estimate_invalid', 0) == 1)
    assert node.counters['drive_sample_invalid'] == 2
    # an earlier stamp (a looped bag) restarts the distance
    r.feed(t[:20] - 50.0, np.full(20, 10.0))
    assert node.time_resets == 1 and node.distance_m < 25.0
    assert node.counters.get('callback_exception', 0) == 0
    assert all(math.isfinite(m.energy_to_go_wh) for m in r.out)


def test_a_forward_stamp_jump_adds_no_progress(rig):
    """A drive_sample stamp 10^6 s ahead (a paused log, a clock jump): beyond max_gap_s it
    restarts the distance integral - counted, warned - instead of adding 15,000 km of progress
    (at 15 m/s over the gap); the distance driven so far is kept."""
    r = _Rig(rig)
    r.plan_pub.publish(_plan_msg(30000.0))
    node = r.start()
    assert rig.spin(lambda: node.plans_received == 1)
    t, v = _drive(300)
    r.feed(t, v)
    before = node.distance_m
    t2 = t[-1] + 1e6 + np.arange(100) * 0.1
    r.feed(t2, np.full(t2.size, 15.0))
    assert node.gap_restarts == 1 and node.time_resets == 0
    # after the gap: 99 steps of 0.1 s at 15 m/s, nothing across it
    assert node.distance_m == pytest.approx(before + 99 * 0.1 * 15.0, abs=1e-6)
    assert rig.spin(lambda: r.out and stamp_to_s(r.out[-1].header.stamp) > t[-1] + 1e6)
    assert r.out[-1].progress_m < 30000.0 and r.out[-1].status == r.out[-1].STATUS_OK
    assert rig.spin(
        lambda: 'arrival' in rig.diag and rig.last_diag('arrival')[2].get('gap_restarts') == '1'
    )


def test_the_bms_soc_is_the_basis_where_a_reading_is_held(rig):
    """bms_soc_topic: the SOC on arrival starts from the BMS's reading, carried by the change of
    soc_estimate since it; a bad reading is counted and the one before kept; a stale one (older
    than bms_max_age_s) gives way to soc_estimate."""
    from sensor_msgs.msg import BatteryState

    r = _Rig(rig, bms_soc_topic='bms/soc', bms_max_age_s=15.0)
    bms = rig.probe.create_publisher(BatteryState, 'bms/soc', data_qos())
    node = r.start()
    assert rig.spin(lambda: bms.get_subscription_count() >= 1)
    r.plan_pub.publish(_plan_msg(3000.0))
    assert rig.spin(lambda: node.plans_received == 1)
    t, v = _drive(300)
    r.feed(t[:100], v[:100], soc=0.70)
    assert rig.spin(lambda: r.out and r.out[-1].status == r.out[-1].STATUS_OK)
    assert r.out[-1].soc_basis == 'ekf' and r.out[-1].soc_now == 0.70
    sd_ekf_wh = r.out[-1].std_soc_now_wh  # from the EKF's variance, 1e-5

    def reading(pct, stamp):
        m = BatteryState(percentage=pct)
        m.header.stamp = s_to_stamp(stamp)
        n = node.bms_received
        bms.publish(m)
        assert rig.spin(lambda: node.bms_received == n + 1)

    reading(0.66, float(t[99]))  # the BMS 4 points below the EKF
    n = len(r.out)
    r.feed(t[100:200], v[100:200], soc=0.69)  # the EKF 1 point lower since the reading
    assert rig.spin(lambda: len(r.out) >= n + 5)
    last = r.out[-1]
    assert last.soc_basis == 'bms' and last.soc_now == pytest.approx(0.65, abs=1e-6)
    assert last.ekf_soc_now == pytest.approx(0.69) and last.soc_at_arrival < 0.65
    # its 1 sigma is the BMS reading's, not the EKF's: the SOC part of the bounds
    from bev_energy_model.core.forecast import ForecastConfig

    want = ForecastConfig().bms_soc_std / math.sqrt(1e-5)
    assert last.std_soc_now_wh / sd_ekf_wh == pytest.approx(want, rel=0.05)
    for bad in (math.nan, 1.5, -0.1):
        reading(bad, float(t[199]))
    assert node.counters['bms_soc_invalid'] == 3 and node._bms[1] == pytest.approx(0.66)
    # 15 s after the reading: the EKF's again
    n = len(r.out)
    r.feed(t[200:], v[200:], soc=0.68)
    assert rig.spin(lambda: len(r.out) >= n + 5)
    assert r.out[-1].soc_basis == 'ekf' and r.out[-1].soc_now == pytest.approx(0.68)
    assert node.counters.get('callback_exception', 0) == 0
