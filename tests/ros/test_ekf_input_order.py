"""The EKF node when its two inputs arrive skewed, as in separate processes (issue 12, item 1):
the model's powertrain_state up to 6.4 s of stamp time (the player's window) before the
measurement of the same stamp.  Before, the model current stepped the filter ahead and every
late measurement restarted the time base (about a thousand restarts per UDDS run)."""

import math

import numpy as np
import pytest

from bev_energy_model.nodes.common import s_to_stamp


def _battery(t, voltage, current_discharge):
    from sensor_msgs.msg import BatteryState

    m = BatteryState(voltage=float(voltage), current=-float(current_discharge))
    m.header.stamp = s_to_stamp(t)
    return m


def _state(i, t, current):
    from bev_msgs.msg import PowertrainState

    m = PowertrainState(sequence=i, battery_current_a=float(current), dt_s=0.1)
    m.header.stamp = s_to_stamp(t)
    return m


def _model_seen(node) -> float:
    """Stamp of the last model sample the EKF node has received (-1 before the first)."""
    t = node.order.t_fb_seen
    return -1.0 if t is None else t


def _current(k):
    return 60.0 + 40.0 * math.sin(0.05 * k)


@pytest.mark.parametrize('lead', [64, 200])
def test_model_samples_ahead_of_the_measurements_change_nothing(rig, lead):
    from sensor_msgs.msg import BatteryState

    from bev_energy_model.core.ekf import SocEkf
    from bev_energy_model.nodes.ekf_node import EkfNode
    from bev_msgs.msg import PowertrainState

    node = rig.add(EkfNode, 'soc_ekf', soc0=0.8)
    rig.listen('soc_estimate')
    meas = rig.publisher('pack/battery_state', BatteryState)
    model = rig.publisher('powertrain_state', PowertrainState)
    assert rig.connected(meas, 'soc_estimate') and rig.connected(model)
    n = 600
    ref = SocEkf(node.vehicle, node.config, soc0=0.8)
    want = []
    for k in range(n + lead):
        if k < n:  # the model's sample, `lead` samples (lead / 10 s) ahead
            model.publish(_state(k, 0.1 * k, _current(k) + 5.0))
        j = k - lead
        if j >= 0:
            v = node.ekf.ocv(0.8) - 0.1 * _current(j)  # plausible, the same for both filters
            meas.publish(_battery(0.1 * j, v, _current(j)))
            # BatteryState carries float32: the reference filter gets the same numbers
            i32, v32 = float(np.float32(_current(j))), float(np.float32(v))
            dt = 0.1 * j - 0.1 * (j - 1) if j else 0.0
            want.append(ref.step(dt, i32, v32).soc)
        if k % 50 == 0:  # let the node keep up: wait until it has what was published so far
            if j >= 0:
                assert rig.spin(lambda j=j: node.received >= j + 1, 30.0)
            else:
                assert rig.spin(lambda k=k: _model_seen(node) >= 0.1 * k - 1e-9)
    assert rig.spin(lambda: len(rig.got['soc_estimate']) >= n, 30.0)
    # every model sample has been seen too: none of them may have become a step
    assert rig.spin(lambda: _model_seen(node) >= 0.1 * (n - 1) - 1e-9)
    got = rig.got['soc_estimate']
    assert node.time_resets == 0
    assert 'measurement_late' not in node.counters and not node.counters
    assert len(got) == n and all(e.current_measured for e in got)
    assert [e.soc for e in got] == pytest.approx(want, abs=1e-12)
