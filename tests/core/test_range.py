"""Range estimator (core/range_estimator.py)."""

import math

import _helpers  # noqa: F401
import numpy as np
import pytest
from scipy.integrate import quad

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.range_estimator import (
    RANGE_ESTIMATE_FIELDS,
    SOURCE_BLENDED,
    SOURCE_REFERENCE_CYCLE,
    SOURCE_WINDOW,
    RangeConfig,
    RangeEstimator,
    RangeOutput,
    reference_consumption,
    usable_energy_wh,
)

VEH = load_vehicle('bmw_i3_2014')


def test_msg_fields_match_rangeestimate(repo_root):
    txt = (repo_root / 'bev_msgs' / 'msg' / 'RangeEstimate.msg').read_text()
    names = [
        ln.split('#')[0].split()[1]
        for ln in txt.splitlines()
        if ln.split('#')[0].strip()
        and '=' not in ln.split('#')[0]
        and not ln.startswith('std_msgs/Header')
    ]
    assert tuple(names) == RANGE_ESTIMATE_FIELDS
    assert all(n in RangeOutput.__dataclass_fields__ for n in names)


@pytest.mark.parametrize(
    'soc,smin', [(0.9, 0.05), (0.5, 0.1), (0.33, 0.0), (1.0, 0.0), (0.07, 0.1)]
)
def test_energy_integral_matches_numerical(soc, smin):
    ocv = lambda s: float(np.interp(s, VEH.ocv_soc, VEH.ocv_v))  # noqa: E731
    direct = max(0.0, quad(ocv, smin, soc, points=VEH.ocv_soc, limit=200)[0]) * VEH.capacity_ah
    assert usable_energy_wh(VEH, soc, smin) == pytest.approx(direct, rel=1e-9, abs=1e-9)
    est = RangeEstimator(VEH, RangeConfig(min_soc=smin))
    assert est.energy_wh(soc) == pytest.approx(direct, rel=1e-9, abs=1e-9)
    # not a constant voltage: differs from Q * OCV(soc) * dSOC
    if soc - smin > 0.3:
        assert abs(direct - VEH.capacity_ah * ocv(soc) * (soc - smin)) > 0.01 * direct


def _drive(cycles, n_updates_per_s=1):
    ts, vs, t0 = [], [], 0.0
    for name in cycles:
        c = resample(load_cycle(name), 1.0)
        ts.append(c.time_s - c.time_s[0] + t0)
        vs.append(c.speed_mps)
        t0 = ts[-1][-1] + 1.0
    t = np.concatenate(ts)
    sim = simulate(VEH, t, np.concatenate(vs), soc0=0.8)
    e = np.cumsum(sim.battery_power_w * sim.dt_s) / 3600.0
    return sim, e


def test_bounds_ordering_and_sources():
    sim, e = _drive(['udds'] * 3)
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.05, window_m=15000.0, blend='distance'))
    srcs = set()
    for k in range(0, len(sim), 5):
        o = est.update(sim.time_s[k], sim.distance_m[k], e[k], sim.soc[k], 0.01**2)
        assert 0 <= o.range_lower_m <= o.range_m <= o.range_upper_m
        assert o.remaining_energy_lower_wh <= o.remaining_energy_wh <= o.remaining_energy_upper_wh
        assert (
            o.consumption_lower_wh_per_km
            <= o.consumption_wh_per_km
            <= o.consumption_upper_wh_per_km
        )
        srcs.add(o.consumption_source)
        if o.window_distance_m < 1000.0:
            assert o.consumption_source == SOURCE_REFERENCE_CYCLE
    assert srcs == {SOURCE_REFERENCE_CYCLE, SOURCE_BLENDED, SOURCE_WINDOW}
    # more SOC uncertainty -> wider energy band
    a = est.update(sim.time_s[-1] + 1, sim.distance_m[-1], e[-1], 0.5, 0.01**2)
    b = est.update(sim.time_s[-1] + 2, sim.distance_m[-1], e[-1], 0.5, 0.03**2)
    assert b.range_upper_m - b.range_lower_m > a.range_upper_m - a.range_lower_m


def test_window_vs_blended():
    """Before any history: the reference-cycle consumption; with a full window: the window's
    own consumption (US06 ~ much higher than the UDDS reference); in between a blend."""
    sim, e = _drive(['us06'] * 3)
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.05, window_m=15000.0, blend='distance'))
    c_ref, _ = reference_consumption(VEH, 'udds')
    o0 = est.update(0.0, 0.0, 0.0, 0.8, 1e-4)
    assert o0.consumption_wh_per_km == pytest.approx(c_ref)
    outs = [
        est.update(sim.time_s[k], sim.distance_m[k], e[k], sim.soc[k], 1e-4)
        for k in range(len(sim))
    ]
    last = outs[-1]
    assert last.consumption_source == SOURCE_WINDOW
    # the long-horizon average: distance-forgotten energy over distance of the drive
    wgt = np.exp(-(sim.distance_m[-1] - sim.distance_m[1:]) / RangeConfig().forgetting_m)
    true_hist = np.sum(wgt * np.diff(e)) / (np.sum(wgt * np.diff(sim.distance_m)) / 1000.0)
    assert last.consumption_wh_per_km == pytest.approx(true_hist, rel=0.03)
    assert last.consumption_wh_per_km > 1.2 * c_ref
    mid = [o for o in outs if o.consumption_source == SOURCE_BLENDED]
    assert mid
    for o in mid:
        w = o.window_weight
        assert 0 < w < 1
        assert o.consumption_wh_per_km == pytest.approx(
            w * o.history_consumption_wh_per_km + (1 - w) * c_ref
        )


def test_inverse_variance_blend_with_a_model_consumption():
    """The default blend: history and the model's consumption (a calibrated model's, passed
    per update) weighted by their inverse variances: no history - the model alone; the history's
    weight grows with its distance; bounds ordered; without a model the preset's reference."""
    sim, e = _drive(['us06'] * 3)
    cfg = RangeConfig(min_soc=0.05)
    est = RangeEstimator(VEH, cfg)
    model = (140.0, 5.0, 'hwfet')
    o0 = est.update(0.0, 0.0, 0.0, 0.8, 1e-4, model=model)
    assert o0.consumption_wh_per_km == pytest.approx(140.0) and o0.window_weight == 0.0
    assert o0.consumption_source == SOURCE_REFERENCE_CYCLE and o0.reference_cycle == 'hwfet'
    assert o0.model_consumption_std_wh_per_km == pytest.approx(math.hypot(5.0, 0.29 * 140.0))
    ws = []
    for k in range(0, len(sim), 10):
        o = est.update(sim.time_s[k], sim.distance_m[k], e[k], sim.soc[k], 1e-4, model=model)
        assert 0 <= o.range_lower_m <= o.range_m <= o.range_upper_m
        if o.history_distance_m >= cfg.min_window_m:
            assert o.consumption_source == SOURCE_BLENDED
            w = o.window_weight
            assert o.consumption_wh_per_km == pytest.approx(
                w * o.history_consumption_wh_per_km + (1 - w) * 140.0
            )
            ws.append((o.history_distance_m, w))
    d, w = np.array(ws).T
    assert w[-1] > w[0] > 0.0 and w[-1] < 1.0
    assert np.corrcoef(d, w)[0, 1] > 0.9
    # no model given: the preset's reference cycle with ref_rel_std
    c_ref, _ = reference_consumption(VEH, 'udds')
    o = RangeEstimator(VEH, cfg).update(0.0, 0.0, 0.0, 0.8, 1e-4)
    assert o.consumption_wh_per_km == pytest.approx(c_ref) and o.reference_cycle == 'udds'
    # an unusable model consumption is ignored
    o = RangeEstimator(VEH, cfg).update(0.0, 0.0, 0.0, 0.8, 1e-4, model=(math.nan, 1.0, 'x'))
    assert o.consumption_wh_per_km == pytest.approx(c_ref)


def test_window_only_mode_is_the_old_estimator():
    """forgetting_m=0: consumption = the (tapered) window blended with the reference."""
    sim, e = _drive(['us06'] * 2)
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.05, forgetting_m=0.0))
    c_ref, _ = reference_consumption(VEH, 'udds')
    for k in range(0, len(sim), 2):
        o = est.update(sim.time_s[k], sim.distance_m[k], e[k], sim.soc[k], 1e-4)
        assert o.consumption_wh_per_km == pytest.approx(
            max(
                20.0,
                o.window_weight * o.window_consumption_wh_per_km + (1 - o.window_weight) * c_ref,
            )
        )


def test_history_average_is_phase_independent_on_a_repeated_cycle():
    """Repeated UDDS: the long-horizon average varies far less with the phase in the cycle than
    the 15 km window (the window's swing was the main range error)."""
    sim, e = _drive(['udds'] * 7)
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.05))
    hist, win = [], []
    for k in range(0, len(sim), 5):
        o = est.update(sim.time_s[k], sim.distance_m[k], e[k], sim.soc[k], 1e-4)
        if sim.distance_m[k] > 40000.0:
            hist.append(o.history_consumption_wh_per_km)
            win.append(o.window_consumption_wh_per_km)
    assert hist and o.change_count == 0
    assert np.ptp(hist) < 0.4 * np.ptp(win)
    true = (e[-1] - e[0]) / (sim.distance_m[-1] / 1000.0)
    assert np.mean(hist) == pytest.approx(true, rel=0.03)


def test_change_of_driving_restarts_history():
    """UDDS then US06: the change is detected and the consumption follows US06 within a window."""
    sim, e = _drive(['udds'] * 4 + ['us06'] * 4)
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.0))
    sw = 4 * load_cycle('udds').distance_m
    for k in range(0, len(sim), 2):
        o = est.update(sim.time_s[k], sim.distance_m[k], e[k], max(sim.soc[k], 0.3), 1e-4)
    assert o.change_count >= 1
    k0 = np.searchsorted(sim.distance_m, sw + 2000.0)
    us06 = (e[-1] - e[k0]) / ((sim.distance_m[-1] - sim.distance_m[k0]) / 1000.0)
    assert o.consumption_wh_per_km == pytest.approx(us06, rel=0.05)


def test_loss_model_lowers_low_soc_energy():
    """The battery losses (R * M / OCV per Ah, R rising at low SOC) make the remaining terminal
    energy smaller than the OCV integral, relatively more so at low SOC; M = sum P^2 / sum P."""
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.0, empirical_capacity=False))
    # constant 20 kW for 100 s: M = 20 kW
    for k in range(101):
        est.update(float(k), 10.0 * k, 20000.0 * k / 3600.0, 0.8, 1e-4)
    assert est.loss_moment_w() == pytest.approx(20000.0, rel=1e-9)
    ideal = RangeEstimator(VEH, RangeConfig(min_soc=0.0, battery_loss_model=False))
    for s in (0.9, 0.2):
        r = est.energy_wh(s) / ideal.energy_wh(s)
        assert 0.9 < r < 1.0
    hi = 1 - (est.energy_wh(0.9) - est.energy_wh(0.8)) / (
        ideal.energy_wh(0.9) - ideal.energy_wh(0.8)
    )
    lo = 1 - (est.energy_wh(0.2) - est.energy_wh(0.1)) / (
        ideal.energy_wh(0.2) - ideal.energy_wh(0.1)
    )
    assert lo > 1.1 * hi > 0


def test_empirical_capacity_follows_the_energy_basis():
    """Energy measured 5 % high (e.g. a current-sensor bias) over a SOC drop: the capacity used
    moves from the given one towards 1.05 x, so energy and consumption stay in one basis."""
    cfg = RangeConfig(min_soc=0.0, battery_loss_model=False)
    est = RangeEstimator(VEH, cfg)
    g = est._g
    q = VEH.capacity_ah
    for k in range(400):
        soc = 0.9 - 0.5 * k / 399
        e = 1.05 * q * (g(0.9) - g(soc))
        o = est.update(float(k), 100.0 * k, e, soc, 0.001**2, capacity_ah=q)
    assert o.capacity_used_ah == pytest.approx(1.05 * q, rel=0.01)


def test_a_charging_stop_is_not_driving():
    """Three UDDS with a 15-minute 11 kW charge (AC wallbox) at a standstill after the second:
    the history consumption, the window, the loss moment and the capacity basis are those of the
    drive without the stop (the charge is counted in charged_wh), while the range grows with the
    SOC the charge put in.  Without the rule the charge is driving energy: the history turns
    negative."""
    sim, e = _drive(['udds'] * 3)
    k0 = int(
        np.flatnonzero(
            (sim.distance_m > 2 * load_cycle('udds').distance_m) & (sim.speed_mps == 0.0)
        )[0]
    )
    n, p_chg, q = 900, -11000.0, VEH.capacity_ah
    dsoc = -p_chg / 3600.0 / (q * 355.0)  # per second, at a mean OCV of ~355 V

    def run(cfg, charge):
        est = RangeEstimator(VEH, cfg)
        t_off, e_off, soc_off = 0.0, 0.0, 0.0
        for k in range(len(sim)):
            if charge and k == k0:
                for j in range(1, n + 1):
                    o = est.update(
                        sim.time_s[k] + j,
                        sim.distance_m[k],
                        e[k] + p_chg * j / 3600.0,
                        sim.soc[k] + dsoc * j,
                        1e-6,
                    )
                t_off, e_off, soc_off = float(n), p_chg * n / 3600.0, dsoc * n
            o = est.update(
                sim.time_s[k] + t_off, sim.distance_m[k], e[k] + e_off, sim.soc[k] + soc_off, 1e-6
            )
        return est, o

    cfg = RangeConfig(min_soc=0.05)
    _, plain = run(cfg, False)
    est, o = run(cfg, True)
    assert o.charged_wh == pytest.approx(-p_chg * n / 3600.0, rel=1e-3)  # (+ the stop's aux)
    assert est.charging_s == pytest.approx(n + 1.0)  # the first increment began a step before
    for f in (
        'history_consumption_wh_per_km',
        'window_consumption_wh_per_km',
        'consumption_wh_per_km',
        'loss_moment_w',
    ):
        assert getattr(o, f) == pytest.approx(getattr(plain, f), rel=0.01), f
    # the capacity basis from the SOC drop after the charge only (taken anew at its end)
    assert o.capacity_used_ah == pytest.approx(q, rel=0.02)
    assert o.remaining_energy_wh > plain.remaining_energy_wh + 0.9 * o.charged_wh
    assert o.range_m > plain.range_m
    _, off = run(RangeConfig(min_soc=0.05, charging_power_w=0.0), True)
    assert off.charged_wh == 0.0 and off.history_consumption_wh_per_km < 0.0


def test_bad_inputs_keep_last_output():
    est = RangeEstimator(VEH, RangeConfig(min_soc=0.05))
    o = est.update(0.0, 0.0, 0.0, 0.8, 1e-4)
    for bad in (math.nan, math.inf):
        o2 = est.update(1.0, bad, 0.0, 0.8, 1e-4)
        assert o2 is o
        o3 = est.update(1.0, 10.0, 0.0, bad, 1e-4)
        assert o3 is o
    assert all(
        math.isfinite(float(getattr(o, f)))
        for f in RANGE_ESTIMATE_FIELDS
        if f != 'reference_cycle'
    )


@pytest.mark.parametrize('forgetting_m', [80000.0, 0.0])
def test_variance_density_memo_gives_what_computing_it_each_update_gives(forgetting_m):
    """The batch-means variance is kept while the bins are unchanged (_var_density_of): every
    output equals that of an estimator that computes it at each update, through a detected
    change of driving (the history restarted) and an odometer that goes back (reset)."""
    sim, e = _drive(['udds'] * 4 + ['us06'] * 4)
    cfg = RangeConfig(min_soc=0.0, forgetting_m=forgetting_m)
    memo, plain = RangeEstimator(VEH, cfg), RangeEstimator(VEH, cfg)
    plain._var_density_of = lambda use, bins, count=-1: plain._var_density(bins())
    n = len(sim)
    changes = 0
    for k in list(range(0, n, 2)) + list(range(0, n // 3, 3)):  # then the odometer goes back
        args = (sim.time_s[k], sim.distance_m[k], e[k], max(sim.soc[k], 0.3), 1e-4)
        assert memo.update(*args) == plain.update(*args)
        changes = max(changes, memo.change_count)
    assert changes >= 1 or forgetting_m == 0


def test_before_a_calibration_the_measured_aux_power_replaces_the_presets():
    """No calibrated model yet (the first ~30 s of a drive): the preset's reference consumption
    with the drive's measured aux power in place of the preset's, over the reference cycle's
    time per km - a heated car's range no longer starts 60 % too long and then drops when the
    first calibration arrives (validate_online.py --part start).  Exactly what the aux load
    adds to the terminal energy of the simulated cycle; ignored once a model is given, or with
    measured_aux off."""
    from bev_energy_model.core.range_energy import reference_pace_s_per_km

    cfg = RangeConfig(min_soc=0.05)
    c_ref, _ = reference_consumption(VEH, 'udds')
    s_per_km = reference_pace_s_per_km('udds')
    assert s_per_km == pytest.approx(114.2, abs=0.1)  # UDDS: 1,369 s over 11.99 km
    o = RangeEstimator(VEH, cfg).update(0.0, 0.0, 0.0, 0.8, 1e-4, aux_power_w=3000.0)
    want = c_ref + (3000.0 - VEH.aux_power_w) * s_per_km / 3600.0
    assert o.consumption_wh_per_km == pytest.approx(want)
    assert o.model_consumption_std_wh_per_km == pytest.approx(0.15 * want)
    # the same by simulation: the cycle with the preset's aux power set to 3 kW
    from dataclasses import replace

    c_sim, _ = reference_consumption(replace(VEH, aux_power_w=3000.0), 'udds')
    assert want == pytest.approx(c_sim, rel=0.01)  # (the aux current's own I^2 R losses aside)
    off = RangeEstimator(VEH, RangeConfig(min_soc=0.05, measured_aux=False))
    assert off.update(0.0, 0.0, 0.0, 0.8, 1e-4, aux_power_w=3000.0).consumption_wh_per_km == (
        pytest.approx(c_ref)
    )
    model = (140.0, 5.0, 'udds')
    est = RangeEstimator(VEH, cfg)
    assert est.update(
        0.0, 0.0, 0.0, 0.8, 1e-4, model=model, aux_power_w=3000.0
    ).consumption_wh_per_km == (pytest.approx(140.0))
    for bad in (math.nan, -5.0, None):
        o = RangeEstimator(VEH, cfg).update(0.0, 0.0, 0.0, 0.8, 1e-4, aux_power_w=bad)
        assert o.consumption_wh_per_km == pytest.approx(c_ref)
