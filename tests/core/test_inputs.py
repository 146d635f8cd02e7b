"""The model's input rules are one set (core/inputs.py): the cycle loader, make_cycle,
``simulate``, ``StreamingModel.step`` and ``bev simulate`` accept and refuse the same samples
(issue 18, items 5 and 10: the loader took grade 0.9 rad, 80 m/s and negative aux power that the
model node rejects, and a window of them stalled ``bev run``; ``bev simulate`` turned a negative
aux power into -1.6 GWh of motor losses).  The node side of the same rules is in
tests/ros/test_stall.py."""

import math

import _helpers  # noqa: F401  (puts the package on sys.path)
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from bev_energy_model.core import (
    CycleError,
    StreamingModel,
    load_cycle,
    load_vehicle,
    make_cycle,
    simulate,
)
from bev_energy_model.core.inputs import (
    DEFAULT_LIMITS,
    MAX_GAP_S,
    REASONS,
    InputError,
    accepted_mask,
    check_arrays,
    check_sample,
)

BASE = load_vehicle('bmw_i3_2014')
PROPS = settings(max_examples=150, deadline=None, derandomize=True, database=None)
L = DEFAULT_LIMITS


def _csv(tmp_path, rows, header='time_s,speed_mps,grade_rad,aux_power_w', name='c.csv'):
    p = tmp_path / name
    p.write_text(header + '\n' + '\n'.join(','.join(repr(float(x)) for x in r) for r in rows))
    return p


@pytest.mark.parametrize(
    'row,reason',
    [
        ((1.0, 1.0, 0.9, 300.0), 'grade_too_large'),  # the 0.9 rad (loader allowed pi/2)
        ((1.0, 1.0, -0.36, 300.0), 'grade_too_large'),
        ((1.0, 80.0, 0.0, 300.0), 'speed_too_high'),  # the 80 m/s (loader allowed 100)
        ((1.0, 70.001, 0.0, 300.0), 'speed_too_high'),
        ((1.0, 1.0, 0.0, -1.0), 'negative_aux_power'),  # the negative aux
        ((1.0, 1.0, 0.0, -1e9), 'negative_aux_power'),
        ((1.0, 1.0, 0.0, 1e6), 'aux_power_too_high'),
        ((1.0, -0.1, 0.0, 300.0), 'negative_speed'),
        ((1.0, 16.0, 0.0, 300.0), 'accel_too_large'),  # 0 -> 16 m/s in 1 s
        ((1e-320, 0.0, 0.0, 300.0), 'dt_too_small'),  # the dt = 1e-320
        ((5e-7, 0.0, 0.0, 300.0), 'dt_too_small'),
        ((0.0, 0.0, 0.0, 300.0), 'stamp_not_increasing'),
    ],
)
def test_loader_simulate_and_streaming_refuse_the_same_sample(tmp_path, row, reason):
    """Row 2 of a cycle breaks one rule: the loader names its line, simulate and the streaming
    step refuse it with the same reason, and check_sample (what the model node applies) too."""
    first = (0.0, 0.0, 0.0, 300.0)
    p = _csv(tmp_path, [first, row])
    with pytest.raises(CycleError) as ei:
        load_cycle(p)
    assert str(ei.value).startswith(f'{p}: line 3: '), ei.value
    t, v, g, a = (np.array([first[i], row[i]]) for i in range(4))
    with pytest.raises(InputError) as ei:
        simulate(BASE, t, v, g, a)
    assert ei.value.reason == reason and ei.value.index == 1
    with pytest.raises(CycleError):
        make_cycle('x', t, v, g, a)
    m = StreamingModel(BASE)
    m.step(*first)
    with pytest.raises(InputError) as ei:
        m.step(*row)
    assert ei.value.reason == reason
    assert check_sample(L, row[0], row[1], row[2], row[3], first[0], first[1])[0] == reason
    assert reason in REASONS


def test_bev_simulate_refuses_negative_aux_power(tmp_path, capsys):
    """Issue 18 item 10: bev simulate printed motor losses of -1,629,105 Wh."""
    from bev_energy_model.cli import main

    p = _csv(tmp_path, [(0, 0, 0, -1e9), (1, 1, 0, -1e9), (2, 2, 0, -1e9)])
    out = str(tmp_path / 'out')  # (not the folder that holds the input: bag/paths refuses it)
    rc = main(['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', str(p), '--out', out])
    err = capsys.readouterr().err
    assert rc == 2 and f'{p}: line 2: aux power' in err and 'negative' in err, err
    assert not (tmp_path / 'summary.json').exists()


samples = st.tuples(
    st.floats(-0.5, 3.0),  # dt
    st.one_of(st.floats(-5.0, 90.0), st.sampled_from([math.nan, math.inf])),  # speed
    st.one_of(st.floats(-1.0, 1.0), st.just(math.nan)),  # grade
    st.one_of(st.floats(-1e3, 2e5), st.none()),  # aux (None: the preset's)
)


@PROPS
@given(first_v=st.floats(0.0, 40.0), nxt=samples)
def test_every_path_agrees_on_any_sample(first_v, nxt):
    """Any second sample: check_sample (the node), the streaming step, simulate and make_cycle
    accept or refuse it alike, for the same reason."""
    dt, v, g, aux = nxt
    why = check_sample(L, dt, v, g, aux, 0.0, first_v)
    m = StreamingModel(BASE)
    m.step(0.0, first_v)
    try:
        m.step(dt, v, g, aux)
        stream = None
    except InputError as exc:
        stream = exc.reason
    a = None if aux is None else [BASE.aux_power_w, aux]
    try:
        simulate(BASE, [0.0, dt], [first_v, v], [0.0, g], a)
        vec = None
    except InputError as exc:
        vec = exc.reason
    try:
        make_cycle('x', [0.0, dt], [first_v, v], [0.0, g], a)
        cyc = True
    except CycleError:
        cyc = False
    assert (why and why[0]) == stream == vec or (why is None and stream is None and vec is None)
    assert cyc == (why is None)


def _trace(steps):
    """(t, v, g) lists from (dt, dv, grade) steps after a first sample at 0 s, 10 m/s."""
    t, v, g = [0.0], [10.0], [0.0]
    for dt, dv, grade in steps:
        t.append(t[-1] + dt)
        v.append(max(-1.0, v[-1] + dv))
        g.append(grade)
    return t, v, g


def _steps(max_dv_mps):
    """(dt, dv, grade) steps for _trace: up to 60, speed changes within +-max_dv_mps."""
    return st.lists(
        st.tuples(st.floats(1e-3, 5.0), st.floats(-max_dv_mps, max_dv_mps), st.floats(-0.4, 0.4)),
        min_size=1,
        max_size=60,
    )


@PROPS
@given(steps=_steps(20.0))
def test_check_arrays_finds_the_first_sample_the_step_refuses(steps):
    """The vectorized check and the per-sample rule pick the same first bad sample."""
    t, v, g = _trace(steps)
    first = next(
        (
            k
            for k in range(len(t))
            if check_sample(
                L, t[k], v[k], g[k], None, t[k - 1] if k else None, v[k - 1] if k else None
            )
        ),
        None,
    )
    try:
        check_arrays(L, t, v, g)
        got = None
    except InputError as exc:
        got = exc.index
    assert got == first


@PROPS
@given(steps=_steps(30.0), aux=st.booleans())
def test_accepted_mask_is_what_the_streaming_model_takes(steps, aux):
    """accepted_mask marks exactly the samples StreamingModel.step (the model node's step)
    accepts when fed every sample in order, each checked against the last accepted one."""
    t, v, g = _trace(steps)
    a = [(-50.0 if k % 7 == 3 else 500.0) for k in range(len(t))] if aux else None
    m = StreamingModel(BASE, soc0=0.8)
    want = []
    for k in range(len(t)):
        try:
            m.step(t[k], v[k], g[k], None if a is None else a[k])
            want.append(True)
        except InputError:
            want.append(False)
    got = accepted_mask(L, t, v, g, a)
    assert got.tolist() == want


def test_accepted_mask_after_a_speed_glitch():
    """A speed signal that drops for one sample (TripB02: 9.8 -> 1.4 m/s within 0.1 s): the
    drop is rejected, and a later sample is judged against the last accepted one (15 m/s^2
    times the time since it), not against its rejected neighbour."""
    t = np.arange(5) * 0.1
    assert accepted_mask(L, t, [9.8, 9.8, 1.4, 9.8, 9.8]).tolist() == [1, 1, 0, 1, 1]
    t = np.arange(12) * 0.1
    v = [9.8, 9.8, 1.4, 2.0, 3.0, 5.0, 8.5, 9.6, 9.7, 9.7, 9.8, 9.8]
    # from 9.8 at 0.1 s: 1.4 (8.4 > 1.5), 2.0 (7.8 > 3.0), 3.0 (6.8 > 4.5) out, 5.0 in
    # (4.8 <= 6.0); from 5.0 at 0.5 s: 8.5 (3.5 > 1.5), 9.6 (4.6 > 3.0), 9.7 (4.7 > 4.5) out,
    # 9.7 at 0.9 s in (4.7 <= 6.0)
    want = [1, 1, 0, 0, 0, 1, 0, 0, 0, 1, 1, 1]
    assert accepted_mask(L, t, v).tolist() == [bool(x) for x in want]
    assert accepted_mask(L, t[:2], v[:2]).all()


def test_gap_limit_is_a_documented_constant():
    assert MAX_GAP_S == 60.0 and L.max_speed_mps == 70.0 and L.max_grade_rad == 0.35


# --- sizes: estimated before anything is allocated --------------------------------------------
@pytest.mark.parametrize(
    'argv,frag',
    [
        (['--repeat', '100000000'], 'argument --repeat: must be <= 100000'),
        (['--rate-hz', '1e300'], 'argument --rate-hz: must be <= 1000'),
        (['--rate-hz', '1000', '--repeat', '10000'], 'more than the limit of 5,000,000'),
    ],
)
def test_bev_simulate_refuses_huge_runs_up_front(tmp_path, capsys, argv, frag):
    from bev_energy_model.cli import main

    try:
        rc = main(
            ['simulate', '--vehicle', 'bmw_i3_2014', '--cycle', 'udds', '--out', str(tmp_path)]
            + argv
        )
    except SystemExit as exc:
        rc = exc.code
    err = capsys.readouterr().err
    assert rc == 2 and frag in err and 'Traceback' not in err, err


def test_rows_at_0_and_1e9_s_at_10_hz_are_refused_before_allocating(tmp_path):
    """Issue 18 item 13: 10^10 samples; refused by the estimate (tracemalloc: no big array)."""
    import tracemalloc

    from bev_energy_model.core import repeat, resample

    c = load_cycle(_csv(tmp_path, [(0, 0), (1e9, 0)], header='time_s,speed_mps'))
    tracemalloc.start()
    try:
        with pytest.raises(CycleError, match='1e\\+10 samples, more than the limit'):
            resample(c, 10.0)
        with pytest.raises(CycleError, match='more than the limit'):
            repeat(load_cycle('udds'), 10**8)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10e6, peak


# --- CSV cells, files ------------------------------------------------------------------------
@pytest.mark.parametrize(
    'cell',
    ['1_0', '\u0661', '\u0661\u0660', '\uff11', '0x10', '1,5', '1e', '--1', '1.2.3', ' ', 'one'],
)
def test_csv_cells_must_be_plain_ascii_numbers(tmp_path, cell):
    """Python's float() reads '1_0' as 10 and Arabic-Indic digits as numbers: the loader refuses
    them, naming the line and the cell."""
    p = tmp_path / 'c.csv'
    p.write_text(f'time_s,speed_mps\n0,0\n1,{cell}\n2,1\n', encoding='utf-8')
    with pytest.raises(CycleError) as ei:
        load_cycle(p)
    msg = str(ei.value)
    assert msg.startswith(f'{p}: line 3: ') and '\n' not in msg, msg


@PROPS
@given(
    x=st.floats(0.0, 60.0), style=st.sampled_from(['{!r}', '{:.3e}', '{:.6f}', '+{!r}', '{:E}'])
)
def test_plain_numbers_in_any_notation_read_exactly(tmp_path_factory, x, style):
    p = tmp_path_factory.mktemp('c') / 'c.csv'
    cell = style.format(x)
    p.write_text(f'time_s,speed_mps\n0,{cell}\n100,{cell}\n')
    c = load_cycle(p)
    assert c.speed_mps[0] == float(cell)


def test_csv_with_a_byte_order_mark(tmp_path):
    """Issue 18 item 14: Excel's 'CSV UTF-8' starts with a BOM: read as the header it is."""
    p = tmp_path / 'bom.csv'
    p.write_bytes(b'\xef\xbb\xbftime_s,speed_mps\r\n0,0\r\n1,1\r\n')
    c = load_cycle(p)
    assert list(c.speed_mps) == [0.0, 1.0]


def test_directory_and_fifo_say_what_they_are_and_never_block(tmp_path):
    import os
    import threading

    d = tmp_path / 'dir.csv'
    d.mkdir()
    with pytest.raises(CycleError, match='is a directory, not a drive cycle file'):
        load_cycle(d)
    f = tmp_path / 'pipe.csv'
    os.mkfifo(f)
    out = {}

    def load():
        try:
            load_cycle(f)
        except CycleError as exc:
            out['err'] = str(exc)

    th = threading.Thread(target=load, daemon=True)
    th.start()
    th.join(10.0)
    assert not th.is_alive(), 'load_cycle blocked on a FIFO'
    assert 'is a FIFO (named pipe), not a drive cycle file' in out['err']
    with pytest.raises(CycleError, match='drive cycle file not found'):
        load_cycle(tmp_path / 'missing.csv')


# --- outputs of a parked cycle, a tiny step ------------------------------------------------------
def test_parked_cycle_prints_no_distance_without_warnings(tmp_path, capsys):
    """Issue 18 item 14: 'nan Wh/km' and numpy warnings for a cycle without distance."""
    import json
    import warnings

    from bev_energy_model.cli import main

    p = _csv(tmp_path, [(0, 0), (600, 0)], header='time_s,speed_mps')
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        rc = main(
            [
                'simulate',
                '--vehicle',
                'bmw_i3_2014',
                '--cycle',
                str(p),
                '--rate-hz',
                '10',
                '--out',
                str(tmp_path / 'o'),
            ]
        )
    out = capsys.readouterr().out
    assert rc == 0 and '- (no distance)' in out and 'nan' not in out.lower(), out
    s = json.loads((tmp_path / 'o' / 'summary.json').read_text())
    assert s['wh_per_km'] is None and s['distance_km'] == 0.0
    text = (tmp_path / 'o' / 'timeseries.csv').read_text().lower()
    assert 'nan' not in text and 'inf' not in text


@PROPS
@given(dt=st.floats(1e-6, 1e-3), v0=st.floats(0.0, 40.0), dv=st.floats(-0.99, 0.99))
def test_small_steps_above_the_minimum_are_finite(dt, v0, dv):
    """The smallest step allowed (core.inputs min_dt_s, 1 us) gives finite numbers everywhere;
    below it a step is refused (dt_too_small), never NaN in the outputs."""
    v1 = v0 + dv * L.max_accel_mps2 * dt
    if v1 < 0:
        v1 = 0.0
    r = simulate(BASE, [0.0, dt, dt + 1.0], [v0, v1, v1])
    for f, x in r.as_dict().items():
        assert np.all(np.isfinite(x)), f
