"""core.input_order: the EKF's measurements and model-current fallback put in stamp order, so
that a measurement that merely arrives later than the model sample of the same stamp (another
process, one hop more) is never taken for time going backwards (issue 12, item 1)."""

from hypothesis import given, settings
from hypothesis import strategies as st

from bev_energy_model.core import input_order as io


def _order(timeout=2.0):
    return io.FallbackOrder(timeout)


def _kinds(steps):
    return [(s.kind[0], round(s.t, 6)) for s in steps]


def test_measurements_alone_are_one_step_each():
    o = _order()
    out = []
    for k in range(50):
        v, steps = o.measurement(0.1 * k, k, now=0.001 * k)
        assert v == io.OK
        out += steps
    assert [s.item for s in out] == list(range(50))
    assert o.restarts == 0 and o.fallback_steps == 0


def test_model_samples_far_ahead_of_the_measurements_are_not_used():
    """The separate-process layout: the model's sample arrives up to 6.4 s of stamp time (the
    player's window) before the measurement of the same stamp, everything within milliseconds
    of arrival time.  Before, the model current stepped the filter ahead and every late
    measurement restarted the time base."""
    o = _order()
    steps, now = [], 0.0
    n, lead = 1000, 64
    for k in range(n + lead):
        now += 0.0005
        if k < n:
            steps += o.fallback(0.1 * k, ('model', k), now)
        if k >= lead:
            j = k - lead
            v, s = o.measurement(0.1 * j, ('meas', j), now)
            assert v == io.OK
            steps += s
    assert [s.item for s in steps] == [('meas', j) for j in range(n)]
    assert o.restarts == 0 and o.late == 0 and o.fallback_steps == 0


def test_a_gap_in_the_measurements_is_filled_in_stamp_order():
    """Measurements at 0..10 s and 30..40 s, model samples every 0.5 s all along: the model
    samples more than the timeout after the last measurement (12.5 .. 29.5 s) fill the gap,
    in order, before the measurement that ends it, exactly as when everything came in order."""
    o = _order()
    steps = []
    now = 0.0
    for k in range(81):  # model first: it is ahead
        now += 0.001
        steps += o.fallback(0.5 * k, ('model', 0.5 * k), now)
    for t in [float(x) for x in range(11)] + [float(x) for x in range(30, 41)]:
        now += 0.001
        v, s = o.measurement(t, ('meas', t), now)
        assert v == io.OK
        steps += s
    fb = [s.t for s in steps if s.kind == io.FALLBACK]
    assert fb == [0.5 * k for k in range(25, 60)]  # 12.5 .. 29.5
    assert [s.t for s in steps] == sorted(s.t for s in steps)
    assert o.restarts == 0


def test_measurements_that_stop_hand_over_to_the_model_after_the_timeout_of_arrival_time():
    o = _order()
    for k in range(11):
        o.measurement(float(k), k, now=0.01 * k)  # last measurement: stamp 10 s, at 0.1 s
    steps = []
    for k in range(11, 40):  # the model goes on, one sample per 0.1 s of arrival time
        steps += o.fallback(float(k), ('model', k), now=0.1 + 0.1 * (k - 10))
    # used from when the measurements were 2 s (arrival) late, only stamps > 10 + 2 s
    assert steps and steps[0].t == 13.0 and all(s.kind == io.FALLBACK for s in steps)
    assert [s.t for s in steps] == [float(k) for k in range(13, 40)]
    # the measurements come back, late: the filter has passed 11..38 on the model current (at
    # 39 s it stands: the measurement of that stamp updates it, dt = 0)
    verdicts = [o.measurement(float(k), k, now=5.0 + 0.01 * k)[0] for k in range(11, 45)]
    assert verdicts == [io.LATE] * 28 + [io.OK] * 6
    assert o.restarts == 0 and o.late == 28


def test_poll_alone_hands_over_when_both_streams_stop():
    """The player waits for acknowledgements: when the measurements stop, the model samples
    stop too; the timer's poll must use what is buffered."""
    o = _order()
    o.measurement(0.0, 'm0', now=0.0)
    for k in range(1, 64):
        assert o.fallback(0.1 * k, k, now=0.001 * k) == []
    assert o.poll(now=1.0) == []  # not yet: 2 s of arrival time
    steps = o.poll(now=2.5)
    assert [s.item for s in steps] == list(range(21, 64))  # stamps > 0 + 2 s
    assert o.poll(now=3.0) == []


def test_no_measurement_ever_counts_from_the_first_model_sample():
    o = _order()
    steps = []
    for k in range(100):
        steps += o.fallback(0.1 * k, k, now=0.05 * k)
    # nothing for 2 s of arrival time (until sample 41), then every stamp > 0 + 2 s, in order
    assert [s.item for s in steps] == list(range(21, 100))
    assert o.fallback_steps == 79


def test_restarts_duplicates_and_small_steps_back():
    o = _order()
    assert o.measurement(100.0, 'a', 0.0)[0] == io.OK
    assert o.measurement(100.0, 'dup', 0.0) == (io.DUPLICATE, [])
    assert o.measurement(101.0, 'b', 0.0)[0] == io.OK
    assert o.measurement(100.5, 'back', 0.0) == (io.NOT_INCREASING, [])
    v, steps = o.measurement(3.0, 'loop', 0.0)  # a bag looped
    assert v == io.RESTART and steps[0].restart and steps[0].item == 'loop'
    assert o.measurement(4.0, 'c', 0.0)[0] == io.OK
    assert o.restarts == 1


def test_the_model_restarts_the_time_base_only_when_it_drives_the_filter():
    o = _order()
    o.measurement(100.0, 'm', now=0.0)
    assert o.fallback(101.0, 'a', now=0.1) == []
    assert o.fallback(5.0, 'b', now=0.2) == []  # measurements flowing: wait for theirs
    assert o.restarts == 0
    o2 = _order()
    o2.measurement(100.0, 'm', now=0.0)
    s = o2.fallback(103.0, 'a', now=3.0)  # measurements stopped: the model drives
    assert [x.item for x in s] == ['a']
    s = o2.fallback(5.0, 'b', now=3.1)
    assert [(x.item, x.restart) for x in s] == [('b', True)] and o2.restarts == 1


def test_the_buffer_is_bounded():
    o = io.FallbackOrder(2.0, max_pending=100)
    o.measurement(0.0, 'm', now=0.0)
    steps = []
    for k in range(1, 1001):  # a measurement stream 100 s behind, never seen
        steps += o.fallback(0.1 * k, k, now=0.0)
    assert len(o.pending) == 100
    assert [s.item for s in steps] == list(range(21, 901))  # the overflow, where eligible


@settings(max_examples=200, deadline=None)
@given(
    n=st.integers(5, 200),
    lag=st.lists(st.floats(0.0, 8.0), min_size=200, max_size=200),
    arrival_gap=st.floats(1e-5, 0.01),
)
def test_any_interleaving_of_the_two_streams_gives_the_measurements_in_order(n, lag, arrival_gap):
    """Whatever the skew between the streams (here up to 8 s of stamp time, more than the
    timeout) and however they interleave on arrival, while measurements keep arriving the
    filter steps on exactly the measurements, in order: no restarts, nothing late."""
    events = [(0.1 * k, 0, k) for k in range(n)]  # model sample k arrives at its stamp
    events += [(0.1 * k + lag[k], 1, k) for k in range(n)]  # measurement k, lag[k] later
    # each stream stays in order by itself (one publisher, reliable)
    meas = sorted((e for e in events if e[1] == 1), key=lambda e: e[2])
    t_arr = 0.0
    for i in range(1, len(meas)):
        if meas[i][0] < meas[i - 1][0]:
            meas[i] = (meas[i - 1][0], 1, meas[i][2])
    merged = sorted([e for e in events if e[1] == 0] + meas, key=lambda e: (e[0], e[1]))
    o = _order()
    steps = []
    for _, kind, k in merged:
        t_arr += arrival_gap
        if kind == 0:
            steps += o.fallback(0.1 * k, ('model', k), t_arr)
        else:
            v, s = o.measurement(0.1 * k, ('meas', k), t_arr)
            assert v == io.OK
            steps += s
    assert [s.item for s in steps] == [('meas', k) for k in range(n)]
    assert o.restarts == 0 and o.late == 0
