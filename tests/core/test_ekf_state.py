"""Persistent EKF state (core/ekf/state_file.py, SocEkf.export_state/resume): atomic save, every
refusal reason, the rest physics, at-rest readings after a rest, interrupted == uninterrupted."""

import json
import math
import os

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_cycle, load_vehicle, resample, simulate
from bev_energy_model.core.ekf import (
    EVENT_COLD_START,
    EVENT_REST_COLD_START,
    EVENT_REST_READING,
    STATE_SCHEMA_VERSION,
    STATUS_REINITIALISED,
    EkfConfig,
    SocEkf,
    config_for_vehicle,
    load_state,
    run_ekf,
    save_state,
)
from bev_energy_model.core.pack import PackTruthParams, run_pack

VEH = load_vehicle('bmw_i3_2014')
REAL = load_vehicle('tum_i3_battery_identified')
RCFG = config_for_vehicle(REAL)


@pytest.fixture(scope='module')
def drive():
    c = resample(load_cycle('udds'), 10.0)
    sim = simulate(VEH, c.time_s, c.speed_mps, soc0=0.8)
    tp = PackTruthParams(voltage_noise_std_v=0.3, soc0=0.8, seed=5)
    pk = run_pack(VEH, tp, sim.time_s, sim.battery_power_w)
    return sim.time_s, pk


def _run(ekf, t, pk, a, b, temp=20.0):
    dt = np.diff(t, prepend=t[a])
    out = None
    for k in range(a, b):
        out = ekf.step(
            dt[k] if k > a else 0.0,
            pk['measured_current_a'][k],
            pk['measured_voltage_v'][k],
            temperature_c=temp,
        )
    return out


def _saved(tmp_path, ekf, stamp=1000.0):
    p = tmp_path / 'ekf_state.json'
    save_state(p, ekf.export_state(stamp))
    return p


def test_save_load_round_trip_and_atomic_write(tmp_path, drive):
    t, pk = drive
    ekf = SocEkf(REAL, RCFG, soc0=0.7)
    _run(ekf, t, pk, 0, 2000)
    p = _saved(tmp_path, ekf, 1234.5)
    doc = json.loads(p.read_text())
    assert doc['schema_version'] == STATE_SCHEMA_VERSION and len(doc['sha256']) == 64
    assert doc['payload']['state_names'] == list(ekf.state_names)
    ld = load_state(p, SocEkf(REAL, RCFG))
    assert ld.ok and ld.state['stamp_s'] == 1234.5 and not ld.notes
    assert ld.state['x'] == [float(v) for v in ekf.kf.x[:, 0]]
    assert np.array_equal(np.array(ld.state['P']), ekf.kf.P)
    assert [f for f in os.listdir(tmp_path) if f != p.name] == []  # no temp file left
    # a payload that cannot be written (NaN) raises and leaves the old file as it was
    before = p.read_bytes()
    bad = ekf.export_state(2000.0)
    bad['x'][0] = math.nan
    with pytest.raises(ValueError):
        save_state(p, bad)
    assert p.read_bytes() == before
    assert [f for f in os.listdir(tmp_path) if f != p.name] == []


def test_every_bad_file_is_refused_with_a_clear_reason(tmp_path, drive):
    t, pk = drive
    ekf = SocEkf(REAL, RCFG, soc0=0.7)
    _run(ekf, t, pk, 0, 500)
    p = _saved(tmp_path, ekf)
    good = p.read_text()
    fresh = SocEkf(REAL, RCFG)

    def reason(text=None, raw=None):
        q = tmp_path / 'x.json'
        if raw is not None:
            q.write_bytes(raw)
        else:
            q.write_text(text)
        r = load_state(q, fresh)
        assert not r.ok and not r
        return r.reason

    assert 'no state file' in load_state(tmp_path / 'missing.json', fresh).reason
    assert 'truncated' in reason(good[: len(good) // 2])
    assert 'empty' in reason('')
    rng = np.random.default_rng(1)
    assert 'corrupt' in reason(raw=rng.integers(0, 256, 300, dtype=np.uint8).tobytes())
    doc = json.loads(good)
    doc['payload']['x'][0] = 0.1  # edited value: checksum no longer matches
    assert 'checksum' in reason(json.dumps(doc))
    doc = json.loads(good)
    doc['schema_version'] = STATE_SCHEMA_VERSION + 1
    assert 'newer than this software' in reason(json.dumps(doc))
    doc = json.loads(good)
    doc['format'] = 'something else'
    assert 'not a' in reason(json.dumps(doc))
    # another vehicle / another battery model / another state layout
    other = load_state(p, SocEkf(VEH, EkfConfig()))
    assert not other.ok and 'another vehicle' in other.reason
    assert 'layout differs' in load_state(p, SocEkf(REAL, EkfConfig())).reason
    # a changed configuration with the same layout is accepted, with a note
    from dataclasses import replace

    ld = load_state(p, SocEkf(REAL, replace(RCFG, voltage_noise_std_v=0.07)))
    assert ld.ok and ld.notes


def test_resume_refuses_future_dated_and_reports_negative_rest(tmp_path, drive):
    t, pk = drive
    ekf = SocEkf(REAL, RCFG, soc0=0.7)
    _run(ekf, t, pk, 0, 500)
    st = ekf.export_state(10000.0)
    e2 = SocEkf(REAL, RCFG)
    rep = e2.resume(st, 10000.0 - 2 * RCFG.future_tolerance_s)
    assert not rep.applied and 'future-dated' in rep.reason
    assert e2._cold_pending  # nothing applied: the filter still cold-starts
    rep = e2.resume(st, 10000.0 - 600.0)  # 10 min overlap (two TUM trips overlap in time)
    assert rep.applied and rep.negative_rest and rep.rest_s == 0.0 and rep.raw_rest_s == -600.0
    assert 'counted as 0' in rep.reason


def test_rest_relaxes_rc_and_grows_uncertainty(drive):
    t, pk = drive
    ekf = SocEkf(REAL, RCFG, soc0=0.7)
    _run(ekf, t, pk, 0, 3000)
    st = ekf.export_state(0.0)
    ix = {k: i for i, k in enumerate(st['state_names'])}
    x0, P0 = np.array(st['x']), np.array(st['P'])
    rest = 1800.0
    e2 = SocEkf(REAL, RCFG)
    e2.resume(st, rest, 20.0)
    x1, P1 = e2.kf.x[:, 0], e2.kf.P
    assert x1[ix['v1']] == pytest.approx(x0[ix['v1']] * math.exp(-rest / REAL.rc_tau_s))
    assert x1[ix['v2']] == pytest.approx(x0[ix['v2']] * math.exp(-rest / RCFG.rc2_tau_s))
    assert x1[ix['soc']] == x0[ix['soc']]
    day = RCFG.rest_soc_std_per_day**2 * rest / 86400.0
    assert P1[0, 0] == pytest.approx(P0[0, 0] + day)
    # the model error decorrelates towards its at-rest level
    phi = math.exp(-rest / RCFG.model_error_tau_s)
    ib = ix['b']
    assert P1[ib, ib] == pytest.approx(
        phi**2 * P0[ib, ib] + (1 - phi**2) * RCFG.rest_model_error_std_v**2
    )
    assert abs(P1[0, ib]) < abs(P0[0, ib])
    assert np.linalg.eigvalsh(P1).min() > 0


def test_at_rest_reading_after_a_long_rest_and_after_charging(drive):
    """A state whose SOC is 3 points off is corrected towards the at-rest voltage by the first
    reading (partly: the prior counts); a state from before a charge (SOC 30 points below the
    pack) is replaced by the voltage's SOC (EVENT_REST_COLD_START)."""
    t, pk = drive
    truth = float(pk['soc'][0])
    z, i0 = float(pk['measured_voltage_v'][0]), float(pk['measured_current_a'][0])
    cfg = EkfConfig(model_error_std_v=0.3, rest_model_error_std_v=0.3)
    for off, event in ((0.03, EVENT_REST_READING), (-0.30, EVENT_REST_COLD_START)):
        ekf = SocEkf(VEH, cfg, soc0=truth + off)
        ekf.kf.P[0, 0] = 0.01**2
        st = ekf.export_state(0.0)
        e2 = SocEkf(VEH, cfg)
        assert e2.resume(st, 2 * 86400.0).applied
        o = e2.step(0.0, i0, z)
        assert o.event == event and o.status == STATUS_REINITIALISED
        if event == EVENT_REST_READING:
            assert abs(o.soc - truth) < abs(off) and abs(o.soc - truth) > 0.003
        else:
            assert abs(o.soc - truth) < 0.03


def test_interrupted_run_equals_uninterrupted(tmp_path, drive):
    """kill mid-run, restart from the last saved state: within 0.5 points (here ~0)."""
    t, pk = drive
    n = len(t)
    k = n // 2
    full = run_ekf(
        REAL, RCFG, t, pk['measured_current_a'], pk['measured_voltage_v'], None, None, 20.0
    )
    ekf = SocEkf(REAL, RCFG)
    _run(ekf, t, pk, 0, k)
    p = _saved(tmp_path, ekf, float(t[k - 1]))
    e2 = SocEkf(REAL, RCFG)
    ld = load_state(p, e2)
    assert ld.ok and e2.resume(ld.state, float(t[k]), 20.0).applied
    worst = 0.0
    dt = np.diff(t, prepend=t[0])
    dt[k] = 0.0  # a restarted node has no previous stamp: the rest covers the gap
    for j in range(k, n):
        o = e2.step(
            dt[j], pk['measured_current_a'][j], pk['measured_voltage_v'][j], temperature_c=20.0
        )
        worst = max(worst, abs(o.soc - full['soc'][j]))
    # an immediate restart goes on without an at-rest reading; the only difference: the 0.1 s
    # gap is a rest at zero current instead of a step with the sample's current
    assert worst < 1e-5


def test_cold_start_reads_the_first_voltage(drive):
    t, pk = drive
    ekf = SocEkf(VEH, EkfConfig(model_error_std_v=0.3), soc0=None)
    assert ekf._cold_pending
    o = ekf.step(0.0, float(pk['measured_current_a'][0]), float(pk['measured_voltage_v'][0]))
    assert o.event == EVENT_COLD_START and o.status == STATUS_REINITIALISED
    sd = math.sqrt(o.soc_variance)
    assert abs(o.soc - pk['soc'][0]) < 3 * sd and sd < 0.03
    # without a voltage the filter predicts from the preset's soc_initial and waits
    e2 = SocEkf(VEH, EkfConfig(), soc0=None)
    assert e2.step(0.1, 10.0, None).soc == pytest.approx(VEH.soc_initial, abs=1e-3)
    assert e2._cold_pending
    assert e2.step(0.1, 10.0, 370.0).event == EVENT_COLD_START


# --- at-rest readings with an unknown history, a start in use, the bound before convergence ----


def _cold_var(cfg, current_a, temperature_c):
    ekf = SocEkf(REAL, cfg, soc0=None)
    v = ekf.ocv(0.6) - 0.07 * current_a
    return ekf.step(0.0, current_a, v, temperature_c=temperature_c).soc_variance


def test_cold_start_carries_the_unknown_hysteresis_scaled_with_the_temperature():
    from dataclasses import replace

    no = replace(RCFG, rest_hysteresis_v=0.0)
    assert RCFG.rest_hysteresis_v > 0  # the TUM calibration has it
    for T in (25.0, 10.0, 4.0):
        assert _cold_var(RCFG, 2.0, T) > _cold_var(no, 2.0, T)
    # grows in the cold (R0's Arrhenius): the band at 4 degC is wider than at 25 degC by more
    # than the rest of the error model makes it
    extra = [_cold_var(RCFG, 2.0, T) - _cold_var(no, 2.0, T) for T in (25.0, 10.0, 4.0)]
    assert extra[0] < extra[1] < extra[2]
    # with an h state the hysteresis prior is in P: the extra term does not apply twice
    with_h = replace(RCFG, hysteresis_v=0.5)
    assert _cold_var(with_h, 2.0, 25.0) == pytest.approx(
        _cold_var(replace(with_h, rest_hysteresis_v=0.0), 2.0, 25.0)
    )


def test_a_first_sample_in_use_is_no_at_rest_reading():
    from dataclasses import replace

    old = replace(RCFG, cold_start_load_whole_current=False, cold_start_load_fraction=0.5)
    # at-rest-like currents: the same reading either way
    assert _cold_var(RCFG, 15.0, 25.0) == pytest.approx(_cold_var(old, 15.0, 25.0))
    # in use (40 A, above the 20 A rest current): the polarisation of the steady state at that
    # current is unknown, R |I| each for v1 and v2, not half the excess over 20 A
    assert _cold_var(RCFG, 40.0, 25.0) > 4.0 * _cold_var(old, 40.0, 25.0)


def test_the_evidence_bound_holds_before_convergence_too():
    """After a wide start (in use at 40 A) the SOC moves at most max_soc_rate_per_s against the
    coulomb count, although its sigma is above convergence_soc_std."""
    ekf = SocEkf(REAL, RCFG, soc0=None)
    ocv = ekf.ocv(0.6)
    o = ekf.step(0.0, 40.0, ocv - 5.0, temperature_c=25.0)  # polarised: reads far too low
    assert math.sqrt(o.soc_variance) > RCFG.convergence_soc_std
    soc, worst = o.soc, 0.0
    for _ in range(600):
        o = ekf.step(0.1, 5.0, ocv, temperature_c=25.0)
        coulomb = 5.0 * 0.1 / 3600.0 / REAL.capacity_ah
        worst = max(worst, abs(o.soc - (soc - coulomb)))
        soc = o.soc
    assert worst <= RCFG.max_soc_rate_per_s * 0.1 * (1 + 1e-9)
