"""The compiled model step (core/model/kernel.py) gives core.model.streaming._scalar_step's
numbers to the last bit: every field of every StepResult (types included), over drives through
every branch (standstill, traction, braking, motor torque / power / speed limits, regen limits,
battery current / power / SOC limits, grade, measured aux power, the regen limit against battery
temperature), with a calibrated road load set mid-drive, a reset and a clock restart, on every
motor model (loss map, efficiency map, efficiency curve) and on the EPA road-load preset."""

from dataclasses import replace

import _helpers  # noqa: F401
import numpy as np
import pytest

from bev_energy_model.core import load_cycle, load_vehicle, resample
from bev_energy_model.core.inputs import InputError, InputLimits
from bev_energy_model.core.model import StepResult, StreamingModel
from bev_energy_model.core.model import kernel as mk

pytestmark = pytest.mark.skipif(
    mk.load_kernel() is None, reason=f'compiled step not in use: {mk.NOT_USED_BECAUSE}'
)

NAMES = list(StepResult._fields)
BASE = load_vehicle('bmw_i3_2014')
VEHICLES = {
    'loss map': BASE,
    'efficiency map': replace(BASE, motor_loss_model='efficiency'),
    'efficiency curve': replace(
        BASE, motor_loss_model='efficiency', motor_efficiency_model='power_fraction'
    ),
    'EPA road load': load_vehicle('bmw_i3_2014_epa'),
    'weak pack, regen limit vs temperature': replace(
        BASE,
        max_discharge_current_a=120.0,
        max_charge_current_a=40.0,
        motor_max_power_w=60000.0,
        regen_limit_temperature_c=(-10.0, 10.0, 30.0),
        regen_limit_power_w=(5000.0, 20000.0, 50000.0),
    ),
}


def _pair(veh, soc0):
    lim = InputLimits(max_accel_mps2=20.0)
    a = StreamingModel(veh, soc0=soc0, limits=lim)
    b = StreamingModel(veh, soc0=soc0, limits=lim)
    b._k = None  # the reference: _scalar_step in Python
    b.reset(soc0)
    assert a._k is not None
    return a, b


def _same(ra, rb, k):
    for n, va, vb in zip(NAMES, ra, rb):
        assert va == vb and type(va) is type(vb), f'sample {k}: {n} {va!r} != {vb!r}'


@pytest.fixture(scope='module')
def drive():
    parts = [resample(load_cycle(c), 10.0) for c in ('us06', 'udds', 'hwfet')]
    v = np.concatenate([p.speed_mps for p in parts])
    v[2000:2300] *= 1.6  # harder accelerations and higher speeds: the motor limits
    n = len(v)
    t = np.arange(n) * 0.1
    grade = 0.06 * np.sin(np.arange(n) / 900.0)
    aux = np.where(np.arange(n) % 700 < 350, np.nan, 1500.0 + 800.0 * np.sin(np.arange(n)))
    temp = 25.0 - 35.0 * (np.arange(n) / n)  # down to -10 degC: the regen limit
    return t.tolist(), v.tolist(), grade.tolist(), aux.tolist(), temp.tolist()


@pytest.mark.parametrize('name', list(VEHICLES))
@pytest.mark.parametrize('soc0', [0.5, 0.995, 0.03])
def test_compiled_model_step_equals_scalar_step(drive, name, soc0):
    t, v, g, aux, temp = drive
    veh = VEHICLES[name]
    a, b = _pair(veh, soc0)
    heavier = replace(veh, mass_kg=veh.mass_kg * 1.2, name=veh.name + '+calibrated')
    limits_seen = 0
    for k in range(len(t)):
        if k == 3000:  # a calibrated road load: same tables, new constants
            a.set_vehicle(heavier)
            b.set_vehicle(heavier)
        if k == 6000:
            a.restart_clock()
            b.restart_clock()
        if k == 9000:
            a.reset(0.6)
            b.reset(0.6)
        x = None if aux[k] != aux[k] else aux[k]
        tb = temp[k] if veh.regen_limit_temperature_c else None
        try:
            ra = a.step(t[k], v[k], g[k], x, tb)
        except InputError as exc:
            with pytest.raises(InputError, match=exc.reason.split('_')[0]):
                b.step(t[k], v[k], g[k], x, tb)
            continue
        rb = b.step(t[k], v[k], g[k], x, tb)
        _same(ra, rb, k)
        limits_seen |= ra.limits
    assert (a.soc, a.rc_voltage_v, a.distance_m) == (b.soc, b.rc_voltage_v, b.distance_m)
    assert limits_seen != 0  # some limit bound on every vehicle


@pytest.mark.parametrize('name', list(VEHICLES))
def test_compiled_chain_gain_equals_python(name):
    from bev_energy_model.core.calibration import ChainGain

    veh = VEHICLES[name]
    a, b = ChainGain(veh), ChainGain(veh)
    b._k = None
    assert a._k is not None
    rng = np.random.default_rng(7)
    for _ in range(4000):
        w = float(rng.uniform(-50.0, 1400.0))
        T = float(rng.uniform(-300.0, 300.0))
        pwd = float(rng.uniform(-5e4, 5e4))
        mode = int(rng.integers(0, 3))
        lim = int(rng.choice([0, 0, 0, 1, 8, 64]))
        ga, gb = a(w, T, pwd, mode, lim), b(w, T, pwd, mode, lim)
        assert ga == gb and type(ga) is type(gb)


def test_integer_vehicle_parameters_give_floats_on_both_paths(drive):
    """A preset may give integers (aux 500 W, a regen power): the prepared step takes floats, so
    both paths give the same floats (and the compiled step needs no other specialisation)."""
    t, v, g, aux, _ = drive
    veh = replace(BASE, aux_power_w=500, regen_max_power_w=40000, mass_kg=1300)
    a, b = _pair(veh, 0.8)
    for k in range(1500):
        ra, rb = a.step(t[k], v[k], g[k]), b.step(t[k], v[k], g[k])
        _same(ra, rb, k)
    assert type(ra.aux_power_w) is float
    assert len(mk.load_kernel().signatures) == 1


def test_the_constants_compiled_in_are_those_of_fields_and_prep():
    assert mk.constants_fingerprint() == mk.CONSTANTS_FINGERPRINT
