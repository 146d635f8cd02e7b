"""The offline chain (core.chain: what ``bev fleet`` runs) applies the nodes' time-base rules:
a stamp jumping 10^6 s forward (beyond ``max_gap_s``) is a time-base restart in the model stage
(the gap adds no distance or energy, the state is kept, the duration leaves it out) and in the
EKF stage (no prediction over the gap, the distance integral restarts); no ROS."""

import numpy as np
import pytest

from bev_energy_model.core.chain import EkfStage, ModelStage, run_chain
from bev_energy_model.core.chain.offline import DriveInput

JUMP_S = 1e6
V_MPS = 15.0
I_A = 50.0


def _settings():
    from bev_energy_model.commands.fleet import Resolver

    settings, _ = Resolver().settings({'energy_model': {'soc0': 0.8}, 'soc_ekf': {'soc0': 0.8}})
    return settings


def _drive(jump_s: float) -> DriveInput:
    """300 samples at 10 Hz, then (after ``jump_s`` more) 300 more; constant speed, pack V and I
    at the same stamps."""
    a = np.arange(300) * 0.1
    t = np.concatenate([a, a[-1] + 0.1 + jump_s + a])
    n = len(t)
    return DriveInput(
        drive_t=t,
        speed_mps=np.full(n, V_MPS),
        grade_rad=np.zeros(n),
        aux_w=np.full(n, np.nan),
        meas_t=t.copy(),
        voltage_v=np.full(n, 350.0),
        current_a=np.full(n, I_A),
        temperature_c=np.full(n, np.nan),
    )


@pytest.fixture(scope='module')
def settings():
    return _settings()


def test_model_stage_forward_gap(settings):
    drive = _drive(JUMP_S)
    stage = ModelStage(settings.model_values)
    outs = [stage.sample(t, v, 0.0, None) for t, v in zip(drive.drive_t.tolist(), drive.speed_mps)]
    assert all(o is not None for o in outs)
    assert stage.time_base_restarts == 1 and 'stamp gap' in stage.last_time_base_restart
    assert stage.resets == 0 and stage.segments == []
    # integrated: 299 steps of 0.1 s on each side; the gap step is a start row (dt 0)
    assert outs[300].out.dt_s == 0.0
    assert outs[-1].out.distance_m == pytest.approx(V_MPS * 0.1 * 598, rel=1e-9)
    assert outs[-1].duration_s == pytest.approx(0.1 * 598, abs=1e-6)  # the time integrated
    seg = stage.segment_totals()
    assert seg['samples'] == 600 and seg['distance_m'] == outs[-1].out.distance_m
    # the energy: twice the first half's, give or take the SOC's few tenths of a point
    e_half = outs[299].out.battery_energy_wh
    assert outs[-1].out.battery_energy_wh == pytest.approx(2 * e_half, rel=0.02)


def test_ekf_stage_forward_gap(settings):
    drive = _drive(JUMP_S)
    socs = []
    ekf = EkfStage(
        settings.ekf_vehicle,
        settings.ekf_config,
        settings.range_config,
        settings.ekf_values,
        soc0=0.8,
        on_estimate=lambda t, tag, out, i, v: socs.append(out.soc),
    )
    for t in drive.drive_t.tolist():
        ekf.drive(t, V_MPS)
        ekf.measurement(t, I_A, 350.0, float('nan'), t)
    assert ekf.distance_restarts == 1 and ekf.time_resets == 1
    assert ekf.distance_m == pytest.approx(V_MPS * 0.1 * 598, rel=1e-9)
    # 50 A over the ~60 s integrated, not over 10^6 s (which would empty the pack)
    drop = I_A * 59.8 / 3600.0 / settings.ekf_vehicle.capacity_ah
    assert socs[0] - socs[-1] < 5 * drop + 0.01
    assert ekf.energy_wh == pytest.approx(350.0 * I_A * 59.8 / 3600.0, rel=1e-9)


def test_run_chain_skips_the_gap(settings):
    """The offline chain gives the drive with the gap the numbers of the drive without it."""
    gap = run_chain(_drive(JUMP_S), settings)
    ref = run_chain(_drive(0.0), settings)
    assert gap.accepted == ref.accepted == 600 and not gap.rejected
    # the reference integrates one more step (0.1 s across the join)
    assert gap.last_row.distance_m == pytest.approx(ref.last_row.distance_m - V_MPS * 0.1)
    assert gap.measured_energy_wh == pytest.approx(ref.measured_energy_wh * 59.8 / 59.9, rel=1e-9)
    assert abs(gap.est_soc[-1] - ref.est_soc[-1]) < 1e-3
