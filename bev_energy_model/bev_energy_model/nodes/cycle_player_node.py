"""cycle_player_node: publishes a drive cycle (shipped name or CSV) as bev_msgs/DriveSample.

Pacing: real time, a speed factor, or as fast as the consumers keep up (``max_speed``), with
credit-based flow control: at most ``window`` samples are in flight, a sample counts as consumed
when one message arrives on ``flow_control_topic`` (by default the model's powertrain_state,
which the model publishes once per sample).  Nothing is dropped: the data QoS is reliable and the
window is smaller than every queue depth.

End: ``exit_at_end`` ends the node (``exit_reason``; run_node then exits the process with 0) once
the cycle has been played and its last sample acknowledged on ``flow_control_topic``, i.e. the
chain has processed everything (at once when nothing publishes that topic; at the latest
``exit_wait_s`` after the last acknowledgement, when the consumer dropped the last samples).
``ros2 launch ... pipeline.launch.py`` uses it to end the launch after the drive.

Topics
  drive_sample          bev_msgs/DriveSample   out  reliable, keep-last qos_depth
  cycle_player/status   bev_msgs/CycleStatus   out  reliable, transient-local, depth 1
  /clock                rosgraph_msgs/Clock    out  best effort, depth 1 (only with publish_clock)
  <flow_control_topic>  (see flow_control_type) in  reliable (only with max_speed)
  /diagnostics          diagnostic_msgs/DiagnosticArray out (nodes/diagnostics.py): rates
                        (acknowledgements in, samples out), progress (``state``,
                        ``samples_published`` / ``samples_total``, ``progress``,
                        ``repeat_index``, ``cycle_time_s``, ``in_flight``); WARN while max_speed
                        flow control has waited more than 5 s without an acknowledgement.
"""

from __future__ import annotations

import time
from typing import List, Optional

import numpy as np
from rclpy.clock import Clock as SteadyClock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState

from bev_energy_model.core.cycles import CycleError, load_cycle, prepare
from bev_energy_model.core.inputs import MAX_RATE_HZ, MAX_REPEAT
from bev_energy_model.nodes.common import (
    ChainNode,
    Counters,
    Param,
    ParamSet,
    StartupError,
    clock_qos,
    data_qos,
    guarded,
    latched_qos,
    qos_depth_param,
    s_to_stamp,
)
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS, WARN, NodeDiagnostics
from bev_energy_model.nodes.process import run_node
from bev_msgs.msg import CycleStatus, DriveSample, PackTruth, PowertrainState, SocEstimate

FLOW_TYPES = {
    'powertrain_state': PowertrainState,
    'pack_truth': PackTruth,
    'soc_estimate': SocEstimate,
    'battery_state': BatteryState,
    'drive_sample': DriveSample,
}


def _check_cycle(value: str) -> Optional[str]:
    try:
        load_cycle(value)
    except (CycleError, OSError, ValueError) as exc:
        return f'cycle: {exc}'
    return None


PARAMS = [
    Param(
        'cycle',
        'udds',
        'drive cycle: a shipped name (udds, hwfet, us06) or a CSV path '
        'time_s,speed_mps[,grade_rad]',
        validate=_check_cycle,
        read_only=True,
    ),
    Param(
        'rate_hz',
        10.0,
        "publication rate; the cycle is resampled linearly to it; 0 = the file's own samples",
        'Hz',
        lo=0.0,
        hi=MAX_RATE_HZ,
        read_only=True,
    ),
    Param(
        'repeat',
        1,
        'how many times the cycle is played back to back (time continues)',
        lo=1,
        hi=MAX_REPEAT,
        read_only=True,
    ),
    Param(
        'speed_factor',
        1.0,
        'playback speed relative to real time (real-time pacing)',
        'x',
        lo=1e-3,
        hi=1e6,
    ),
    Param(
        'max_speed',
        False,
        'publish as fast as the consumers keep up (flow control) instead of pacing by the clock',
    ),
    Param(
        'window',
        64,
        'max_speed: samples in flight before waiting for acknowledgements',
        lo=1,
        hi=10000,
    ),
    Param(
        'flow_control_topic',
        'powertrain_state',
        'max_speed: topic whose messages (one per sample) acknowledge consumption',
        read_only=True,
    ),
    Param(
        'flow_control_type',
        'powertrain_state',
        'message type of flow_control_topic',
        choices=tuple(FLOW_TYPES),
        read_only=True,
    ),
    Param(
        'publish_clock',
        False,
        'publish /clock with the sample time so the rest runs on sim time',
        read_only=True,
    ),
    Param(
        'start_time_s',
        0.0,
        'stamp of the first sample; 0 = the clock time at start',
        's',
        lo=0.0,
        hi=4e9,
        read_only=True,
    ),
    Param(
        'wait_for_subscribers',
        1,
        'start only once this many subscriptions match drive_sample',
        lo=0,
        hi=1000,
        read_only=True,
    ),
    qos_depth_param('queue depth of drive_sample'),
    Param('frame_id', 'base_link', 'header.frame_id of the samples', read_only=True),
] + DIAG_PARAMS
# appended after the shared ones, so that the other parameters keep their place in the YAML
PARAMS += [
    Param(
        'exit_at_end',
        False,
        'end the process once the cycle has been played and its last sample acknowledged on '
        'flow_control_topic (the chain is done)',
        read_only=True,
    ),
    Param(
        'exit_wait_s',
        5.0,
        'exit_at_end: wait at most this long after the last acknowledgement for the rest',
        's',
        lo=0.0,
        hi=3600.0,
        read_only=True,
    ),
]


_STATE_NAMES = {
    CycleStatus.STATE_WAITING: 'waiting',
    CycleStatus.STATE_RUNNING: 'running',
    CycleStatus.STATE_FINISHED: 'finished',
}


class CyclePlayerNode(ChainNode):
    """The cycle_player node: publishes a drive cycle as DriveSample messages."""

    def __init__(self, name: str = 'cycle_player', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        # pacing / flushing by wall time: a steady-clock timer also runs under use_sim_time
        # before the first /clock (and while sim time pauses or jumps)
        self._steady = SteadyClock(clock_type=ClockType.STEADY_TIME)
        self.params = ParamSet(self, PARAMS, on_change=self._param_changed)
        p = self.params
        try:
            cyc = prepare(p['cycle'], p['rate_hz'], p['repeat'])
        except (CycleError, OSError, ValueError) as exc:
            raise StartupError(f'cycle: {exc}') from None
        self.cycle = cyc
        self._t = np.asarray(cyc.time_s, dtype=float)
        self._v = np.asarray(cyc.speed_mps, dtype=float)
        self._g = (
            np.zeros_like(self._t)
            if cyc.grade_rad is None
            else np.asarray(cyc.grade_rad, dtype=float)
        )
        self._aux = None if cyc.aux_power_w is None else np.asarray(cyc.aux_power_w, dtype=float)
        self._n = len(self._t)
        self._per_rep = self._n // p['repeat']
        self._sample_period_s = float(np.median(np.diff(self._t))) if self._n > 1 else 0.1
        # distance of each sample (trapezoid), for the status
        self._dist = np.concatenate(
            ([0.0], np.cumsum(0.5 * (self._v[1:] + self._v[:-1]) * np.diff(self._t)))
        )

        self._pub = self.create_publisher(DriveSample, 'drive_sample', data_qos(p['qos_depth']))
        self._status_pub = self.create_publisher(CycleStatus, 'cycle_player/status', latched_qos())
        self._clock_pub = (
            self.create_publisher(Clock, '/clock', clock_qos()) if p['publish_clock'] else None
        )
        self._acked = 0
        # the acknowledgement subscription exists in every mode, so max_speed can be switched on
        self._ack_sub = self.subscribe(
            FLOW_TYPES[p['flow_control_type']],
            p['flow_control_topic'],
            self._on_ack,
            data_qos(p['qos_depth']),
            upstream=False,  # acknowledgements from the chain: feedback
        )
        self._i = 0
        self._t0_stamp: Optional[float] = None
        self._wall0: Optional[float] = None
        self._state = CycleStatus.STATE_WAITING
        self._last_stall_warn = 0.0
        self._last_ack_mono = time.monotonic()  # a stall = no acknowledgement for 5 s
        self.acks = 0
        self.exit_reason: Optional[str] = None  # run_node ends the process when this is set
        self._finished_mono: Optional[float] = None
        self._publish_status()
        self.diag = NodeDiagnostics(
            self, self.params, self.counters, lambda: (self.acks, self._i), self._diag_extra
        )
        self._timer = self.create_timer(
            self._timer_period(), guarded(self, self.counters, self._tick), clock=self._steady
        )
        self.get_logger().info(
            f'cycle {cyc.name!r}: {self._n} samples ({p["repeat"]} x {self._per_rep}), '
            f'{self._t[-1] - self._t[0]:.1f} s, '
            + (
                'as fast as consumers keep up'
                if p['max_speed']
                else f'{p["speed_factor"]:g}x real time'
            )
        )

    # -- public ---------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self._state == CycleStatus.STATE_FINISHED

    @property
    def published(self) -> int:
        return self._i

    @property
    def waiting(self) -> bool:
        """Not started yet (waiting for subscribers / the flow-control publisher)."""
        return self._state == CycleStatus.STATE_WAITING

    @property
    def waiting_for(self) -> str:
        """What the player waits for before it starts ('' when it does not wait)."""
        if self._state != CycleStatus.STATE_WAITING:
            return ''
        need = self.params['wait_for_subscribers']
        have = self._pub.get_subscription_count()
        if have < need:
            return f'{need} subscriptions of drive_sample (has {have})'
        topic = self.params['flow_control_topic']
        if self.params['max_speed'] and self.count_publishers(topic) < 1:
            return f'a publisher on {topic!r} (its flow control)'
        return 'its first timer tick'

    @property
    def in_flight(self) -> int:
        """max_speed: samples published and not acknowledged yet (0 when pacing by the clock)."""
        return max(0, self._i - self._acked) if self.params['max_speed'] else 0

    @property
    def flow_blocked(self) -> bool:
        """max_speed flow control holds the next sample back: ``window`` samples in flight."""
        return (
            self._state == CycleStatus.STATE_RUNNING
            and self.params['max_speed']
            and self.in_flight >= self.params['window']
        )

    @property
    def last_ack_age_s(self) -> float:
        """Wall time since the last acknowledgement (or since the start) [s]."""
        return time.monotonic() - self._last_ack_mono

    # -- internals ------------------------------------------------------------------------------
    def _timer_period(self) -> float:
        if self._state == CycleStatus.STATE_WAITING:
            return 0.01
        if self.params['max_speed']:
            return 0.0005
        return max(self._sample_period_s / self.params['speed_factor'], 0.0005)

    def _param_changed(self, name, value):
        if name in ('max_speed', 'speed_factor'):
            # re-anchor the pacing so that the change applies from now on
            if self._wall0 is not None and 0 < self._i < self._n:
                self._wall0 = (
                    time.monotonic()
                    - (self._t[self._i] - self._t[0]) / self.params['speed_factor']
                )
            self._timer.cancel()
            self._timer = self.create_timer(
                self._timer_period(), guarded(self, self.counters, self._tick), clock=self._steady
            )

    def _diag_extra(self, end_of_period: bool):
        problems = []
        in_flight = max(0, self._i - self._acked)
        if (
            self._state == CycleStatus.STATE_RUNNING
            and self.params['max_speed']
            and in_flight >= self.params['window']
            and time.monotonic() - self._last_ack_mono > 5.0
        ):
            problems.append(
                (
                    WARN,
                    f'flow control stalled: {in_flight} samples unacknowledged on '
                    f'{self.params["flow_control_topic"]!r} for more than 5 s',
                )
            )
        i = min(self._i, self._n - 1)
        return problems, {
            'state': _STATE_NAMES.get(self._state, str(self._state)),
            'cycle': self.cycle.name,
            'samples_published': self._i,
            'samples_total': self._n,
            'progress': self._i / self._n if self._n else 1.0,
            'repeat_index': min(self._i // self._per_rep, self.params['repeat'] - 1),
            'cycle_time_s': float(self._t[i] - self._t[0]) if self._i else 0.0,
            'in_flight': in_flight if self.params['max_speed'] else 0,
        }

    def _on_ack(self, msg):
        self.acks += 1
        self._last_ack_mono = time.monotonic()
        # A message that names the sample it answers (PowertrainState.sequence) acknowledges every
        # sample up to it, so a sample the consumer rejected does not hold a credit forever.
        # Without a sequence, the header stamp (our nodes copy it from the sample) places it.
        seq = getattr(msg, 'sequence', None)
        header = getattr(msg, 'header', None)
        if seq is not None:
            self._acked = max(self._acked + 1, seq + 1)
        elif header is not None and self._t0_stamp is not None:
            t = header.stamp.sec + header.stamp.nanosec * 1e-9 - self._t0_stamp
            placed = int(np.searchsorted(self._t, t + 1e-6, side='right'))
            self._acked = max(self._acked + 1, placed)
        else:
            self._acked += 1
        if self._finished_mono is not None:
            self._check_exit()

    def _check_exit(self) -> None:
        """exit_at_end: end once the chain has acknowledged the last sample (see the doc)."""
        if self.exit_reason is not None or not self.params['exit_at_end']:
            return
        topic = self.params['flow_control_topic']
        now = time.monotonic()
        waited = now - max(self._last_ack_mono, self._finished_mono)
        if self._acked >= self._n:
            why = f'all {self._n} samples acknowledged on {topic!r}'
        elif self.count_publishers(topic) == 0:
            why = f'nothing publishes {topic!r} to acknowledge them'
        elif waited >= self.params['exit_wait_s']:
            why = (
                f'{self._acked} of {self._n} samples acknowledged on {topic!r}, none for '
                f'{waited:.1f} s'
            )
        else:
            return
        self.exit_reason = 'end of cycle'
        self.get_logger().info(f'end of cycle and {why}: exiting (exit_at_end)')

    def _start(self) -> None:
        """Leave WAITING once the subscribers (and, for max_speed, the acknowledging
        publisher) are there."""
        need = self.params['wait_for_subscribers']
        if self._pub.get_subscription_count() < need:
            return
        # max_speed: the acknowledging publisher must be matched here, not only known in the
        # graph (an acknowledgement lost at the start would stall the flow control)
        if self.params['max_speed'] and self._ack_sub.get_publisher_count() < 1:
            now = time.monotonic()
            if now - self._last_stall_warn > 5.0:
                self._last_stall_warn = now
                self.get_logger().info(
                    f'max_speed: waiting for a publisher on '
                    f'{self.params["flow_control_topic"]!r} (flow control)'
                )
            return
        self._acked = 0
        self._state = CycleStatus.STATE_RUNNING
        self._timer.cancel()
        self._timer = self.create_timer(
            self._timer_period(), guarded(self, self.counters, self._tick), clock=self._steady
        )
        # The schedule is anchored at the pacing timer's first firing (in _tick), so that its
        # n-th firing coincides with sample n's due time instead of lagging it by a fixed phase.
        self._wall0 = None

    def _anchor(self):
        t0 = self.params['start_time_s']
        self._wall0 = time.monotonic()
        self._t0_stamp = (t0 if t0 > 0 else self.get_clock().now().nanoseconds * 1e-9) - self._t[0]
        self._publish_status()

    def _tick(self):
        if self._state == CycleStatus.STATE_FINISHED:
            self._check_exit()
            return
        if self._state == CycleStatus.STATE_WAITING:
            self._start()
            return
        if self._wall0 is None:
            self._anchor()
        if self.params['max_speed']:
            credit = self.params['window'] - (self._i - self._acked)
            if credit <= 0:
                now = time.monotonic()
                if now - self._last_stall_warn > 5.0 and now - self._last_ack_mono > 5.0:
                    self._last_stall_warn = now
                    self.get_logger().warn(
                        f'flow control: {self._i - self._acked} samples unacknowledged on '
                        f'{self.params["flow_control_topic"]!r}; waiting'
                    )
                return
            end = min(self._n, self._i + credit)
        else:
            elapsed = (time.monotonic() - self._wall0) * self.params['speed_factor']
            # samples due at this firing: the firings are anchored on sample 0, so round to the
            # nearest firing (half a period of allowance absorbs the timer's wake-up jitter)
            slack = 0.5 * self._timer_period() * self.params['speed_factor']
            end = int(np.searchsorted(self._t, self._t[0] + elapsed + slack, side='right'))
            end = min(end, self._n)
        while self._i < end:
            self._publish_sample(self._i)
            self._i += 1
            if self._i % self._per_rep == 0 and self._i < self._n:
                self._publish_status()
        if self._i >= self._n:
            self._state = CycleStatus.STATE_FINISHED
            self._finished_mono = time.monotonic()
            self._publish_status()
            self.get_logger().info(f'end of cycle: {self._n} samples published')
            self._timer.cancel()
            if self.params['exit_at_end']:  # wait for the last acknowledgements
                self._timer = self.create_timer(
                    0.05, guarded(self, self.counters, self._tick), clock=self._steady
                )
                self._check_exit()

    def _publish_sample(self, i: int):
        t = self._t0_stamp + self._t[i]
        msg = DriveSample()
        msg.header.stamp = s_to_stamp(t)
        msg.header.frame_id = self.params['frame_id']
        msg.sequence = i
        msg.speed_mps = float(self._v[i])
        msg.grade_rad = float(self._g[i])
        if self._aux is not None:
            msg.has_aux_power = True
            msg.aux_power_w = float(self._aux[i])
        if self._clock_pub is not None:
            self._clock_pub.publish(Clock(clock=msg.header.stamp))
        self._pub.publish(msg)

    def _publish_status(self):
        i = min(self._i, self._n - 1)
        msg = CycleStatus()
        if self._t0_stamp is not None:
            msg.header.stamp = s_to_stamp(self._t0_stamp + self._t[i])
        msg.state = self._state
        msg.cycle = self.cycle.name
        msg.repeats = self.params['repeat']
        msg.repeat_index = min(self._i // self._per_rep, self.params['repeat'] - 1)
        msg.samples_published = self._i
        msg.samples_total = self._n
        msg.cycle_time_s = float(self._t[i] - self._t[0]) if self._i else 0.0
        msg.distance_m = float(self._dist[i]) if self._i else 0.0
        self._status_pub.publish(msg)
        diag = getattr(self, 'diag', None)
        if diag is not None:
            diag.poke()


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model cycle_player_node [--ros-args ...]`` (``args``: sys.argv if
    None)."""
    return run_node(lambda a: CyclePlayerNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
