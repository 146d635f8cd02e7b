"""bag_player_node: replays a rosbag2 MCAP bag (this project's recorder or tum import, rosbag2,
rosbags) by publishing the recorded CDR bytes as they are (no deserialization).

Pacing: as recorded (``rate`` x real time, on the log times), or as fast as the consumers keep
up (``max_speed``): at most ``window`` messages of ``flow_control_source`` (after remapping) are
in flight; one message on ``flow_control_topic`` acknowledges one of them -- a message with a
``sequence`` field (PowertrainState, PackTruth) acknowledges every in-flight sample up to that
sequence, so a sample the consumer rejected does not hold a credit forever.

Selection: ``topics`` / ``exclude_topics`` (comma-separated, recorded names), ``remap``
(``from:=to`` comma-separated), ``start_offset_s`` (skip the first seconds), ``loop``.  A topic
whose type is not installed here is skipped with a warning.  Publisher QoS: keep-last
``qos_depth`` with the reliability and durability the recorded publishers offered.

Topics
  <recorded topics>      out  as recorded
  /clock                 rosgraph_msgs/Clock   out  best effort, depth 1 (publish_clock): the log
                                                    time of each message before it is published
  bag_player/status      bev_msgs/CycleStatus  out  latched: WAITING / RUNNING / FINISHED;
                                                    samples_* count flow_control_source messages
  <flow_control_topic>   (flow_control_type)   in   max_speed only
  /diagnostics           diagnostic_msgs/DiagnosticArray out (nodes/diagnostics.py): rates
                         (acknowledgements in, messages out), ``state``, ``published``,
                         ``samples_published`` / ``samples_total`` (flow_control_source),
                         ``progress``, ``loops``, ``in_flight``; WARN while flow control has
                         waited more than 5 s or when a topic was skipped, ERROR when playback
                         stopped on a corrupt bag.
"""

from __future__ import annotations

import collections
import time
from typing import Dict, List, Optional

from rclpy.clock import Clock as SteadyClock
from rclpy.clock import ClockType
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import BatteryState

from bev_energy_model.bag import qos as qosmod
from bev_energy_model.bag import schema
from bev_energy_model.bag.cdr import sequence_after_header
from bev_energy_model.bag.reader import BagError, BagReader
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
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS, ERROR, WARN, NodeDiagnostics
from bev_energy_model.nodes.process import run_node
from bev_msgs.msg import CycleStatus, DriveSample, PackTruth, PowertrainState, SocEstimate

FLOW_TYPES = {
    'powertrain_state': PowertrainState,
    'pack_truth': PackTruth,
    'soc_estimate': SocEstimate,
    'battery_state': BatteryState,
    'drive_sample': DriveSample,
}


def _check_remap(value: str) -> Optional[str]:
    for item in [s.strip() for s in value.split(',') if s.strip()]:
        a, sep, b = item.partition(':=')
        if not sep or not a.strip() or not b.strip():
            return f'remap: {item!r} is not from:=to'
    return None


PARAMS = [
    Param(
        'bag',
        '',
        'bag folder or .mcap file to play',
        read_only=True,
        validate=lambda v: None if v else 'bag: a bag path is required (-p bag:=PATH)',
    ),
    Param('rate', 1.0, 'playback speed relative to the recorded time', 'x', lo=1e-3, hi=1e6),
    Param('max_speed', False, 'publish as fast as the consumers keep up (flow control)'),
    Param('window', 64, 'max_speed: flow_control_source messages in flight', lo=1, hi=100000),
    Param(
        'flow_control_source',
        'drive_sample',
        'max_speed: the (output) topic whose messages need acknowledging',
        read_only=True,
    ),
    Param(
        'flow_control_topic',
        'powertrain_state',
        'max_speed: topic whose messages acknowledge',
        read_only=True,
    ),
    Param(
        'flow_control_type',
        'powertrain_state',
        'message type of flow_control_topic',
        choices=tuple(FLOW_TYPES),
        read_only=True,
    ),
    Param('publish_clock', False, 'publish /clock with the recorded log time', read_only=True),
    Param('topics', '', "comma-separated recorded topics to play; '' = all", read_only=True),
    Param('exclude_topics', '', 'comma-separated recorded topics not to play', read_only=True),
    Param(
        'remap',
        '',
        'comma-separated from:=to topic remappings',
        validate=_check_remap,
        read_only=True,
    ),
    Param(
        'start_offset_s',
        0.0,
        'skip this much of the beginning of the bag',
        's',
        lo=0.0,
        hi=1e9,
        read_only=True,
    ),
    Param('loop', False, 'start again at the end', read_only=True),
    Param(
        'wait_for_subscribers',
        0,
        'start once flow_control_source (or, without it, any played '
        'topic) has this many subscriptions',
        lo=0,
        hi=1000,
        read_only=True,
    ),
    qos_depth_param('keep-last depth of the publishers'),
] + DIAG_PARAMS

_STATE_NAMES = {
    CycleStatus.STATE_WAITING: 'waiting',
    CycleStatus.STATE_RUNNING: 'running',
    CycleStatus.STATE_FINISHED: 'finished',
}

_BURST = 2000  # messages published per timer tick at most (keeps the executor responsive)


class BagPlayerNode(ChainNode):
    """The bag_player node: replays a bag's recorded messages, paced or flow-controlled.

    ``reader``: a BagReader of the ``bag`` parameter's bag that the caller already opened (the
    node then owns it and closes it), so that ``bev replay`` reads the input bag once; None =
    open ``bag``.  Progress: ``published`` messages, ``published_by_topic`` (by output name),
    ``finished``."""

    def __init__(self, name: str = 'bag_player', reader: Optional[BagReader] = None, **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        # pacing / flushing by wall time: a steady-clock timer also runs under use_sim_time
        # before the first /clock (and while sim time pauses or jumps)
        self._steady = SteadyClock(clock_type=ClockType.STEADY_TIME)
        self.params = ParamSet(self, PARAMS, on_change=self._param_changed)
        p = self.params
        try:
            self.reader = reader if reader is not None else BagReader(p['bag'])
        except BagError as exc:
            raise StartupError(str(exc)) from None
        remap = {}
        for item in [s.strip() for s in p['remap'].split(',') if s.strip()]:
            a, _, b = item.partition(':=')
            remap[a.strip()] = b.strip()
        only = {s.strip() for s in p['topics'].split(',') if s.strip()}
        excl = {s.strip() for s in p['exclude_topics'].split(',') if s.strip()}
        missing = sorted(t for t in only if t not in self.reader.topics)
        if missing:
            raise StartupError(
                f'topics: not in the bag: {", ".join(missing)} (bag has '
                f'{", ".join(sorted(self.reader.topics))})'
            )
        self._pubs: Dict[str, object] = {}
        self._out: Dict[str, str] = {}
        for info in self.reader.topics.values():
            if (only and info.name not in only) or info.name in excl:
                continue
            try:
                cls = schema.message_class(info.type)
            except schema.SchemaError as exc:
                self.counters.bump('skipped_topics')
                self.get_logger().warn(f'not playing {info.name}: {exc}')
                continue
            out = remap.get(info.name, info.name)
            q = qosmod.to_rclpy(info.qos_profiles, p['qos_depth'])
            self._pubs[info.name] = self.create_publisher(cls, out, q)
            self._out[info.name] = out
        if not self._pubs:
            raise StartupError(f'{p["bag"]}: nothing to play (no topic selected or installed)')
        self._src = next(
            (
                t
                for t, o in self._out.items()
                if o.lstrip('/') == p['flow_control_source'].lstrip('/')
            ),
            None,
        )
        self._src_seq = self._src is not None and schema.sequence_after_header(
            self.reader.topics[self._src].type
        )
        self._n_src = self.reader.topics[self._src].count if self._src else 0
        self._clock_pub = (
            self.create_publisher(Clock, '/clock', clock_qos()) if p['publish_clock'] else None
        )
        self._status_pub = self.create_publisher(CycleStatus, 'bag_player/status', latched_qos())
        self.subscribe(
            FLOW_TYPES[p['flow_control_type']],
            p['flow_control_topic'],
            self._on_ack,
            data_qos(p['qos_depth']),
            upstream=False,  # acknowledgements from the chain: feedback
        )
        # (sequence or None, publish time = header stamp [ns]) of each message in flight
        self._inflight: collections.deque = collections.deque()
        self._state = CycleStatus.STATE_WAITING
        self.published = 0
        self.published_src = 0
        self.published_by_topic: Dict[str, int] = collections.Counter()  # by output topic name
        self._played: Dict[str, int] = collections.Counter()  # by recorded topic name
        self._last_log_ns: Optional[int] = None
        self.loops = 0
        self._it = None
        self._next = None
        self._wall0 = None
        self._bag0 = None
        self._last_warn = 0.0
        self._last_ack_mono = time.monotonic()  # a stall = no acknowledgement for 5 s
        self._last_clock = None
        t0 = self.reader.start_ns or 0
        self._start_ns = t0 + int(round(p['start_offset_s'] * 1e9))
        self.acks = 0
        self.error: Optional[str] = None
        self._publish_status()
        self._timer = self.create_timer(
            0.01, guarded(self, self.counters, self._tick), clock=self._steady
        )
        self.diag = NodeDiagnostics(
            self,
            self.params,
            self.counters,
            lambda: (self.acks, self.published),
            self._diag_extra,
            not_rejections=('skipped_topics',),
        )
        self.get_logger().info(
            f'bag {self.reader.path}: {len(self._pubs)} topics, '
            f'{self.reader.message_count} messages, '
            f'{self.reader.duration_ns * 1e-9:.1f} s; '
            + ('as fast as consumers keep up' if p['max_speed'] else f'{p["rate"]:g}x')
        )

    # -- public ---------------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self._state == CycleStatus.STATE_FINISHED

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
        pubs = [self._pubs[self._src]] if self._src else list(self._pubs.values())
        have = max(pb.get_subscription_count() for pb in pubs)
        if need > 0 and have < need:
            return f'{need} subscriptions of its topics (has {have})'
        topic = self.params['flow_control_topic']
        if self.params['max_speed'] and self._src is not None and self.count_publishers(topic) < 1:
            return f'a publisher on {topic!r} (its flow control)'
        return 'its first timer tick'

    @property
    def in_flight(self) -> int:
        """max_speed: flow_control_source messages published and not acknowledged yet."""
        return len(self._inflight)

    @property
    def flow_blocked(self) -> bool:
        """max_speed flow control holds the next message back: ``window`` in flight."""
        return (
            self._state == CycleStatus.STATE_RUNNING
            and self.params['max_speed']
            and self._src is not None
            and len(self._inflight) >= self.params['window']
        )

    @property
    def last_ack_age_s(self) -> float:
        """Wall time since the last acknowledgement (or since the start) [s]."""
        return time.monotonic() - self._last_ack_mono

    def playback(self) -> Dict[str, object]:
        """What was played of what the bag holds, for the summary: per played (recorded) topic
        the messages published and those the bag says it has (its index; metadata.yaml's count
        when that is larger), the log-time span played of the bag's, and ``complete``: finished,
        no read error, no callback failure, every message of every played topic published
        (not checkable with ``start_offset_s`` > 0: ``checked`` False)."""
        p = self.params
        meta: Dict[str, int] = {}
        for t in (self.reader.metadata or {}).get('topics_with_message_count') or []:
            try:
                meta[str(t['topic_metadata']['name'])] = int(t['message_count'])
            except (KeyError, TypeError, ValueError):
                continue
        expected = {t: max(self.reader.topics[t].count, meta.get(t, 0)) for t in self._pubs}
        played = {t: int(self._played.get(t, 0)) for t in self._pubs}
        checked = p['start_offset_s'] == 0.0
        short = {t: (played[t], n) for t, n in expected.items() if checked and played[t] < n}
        failures = self.counters.get('callback_exception', 0)
        reasons = []
        if self.error:
            reasons.append(f'stopped: {self.error}')
        if failures:
            reasons.append(f'{failures} playback callback failure(s)')
        if not self.finished:
            reasons.append('playback did not finish')
        if short:
            got, total = sum(played.values()), sum(expected.values())
            reasons.append(f'{got} of the {total} messages of the played topics published')
        start, end = self.reader.start_ns, self.reader.end_ns
        return {
            'complete': not reasons,
            'checked': checked,
            'reason': '; '.join(reasons),
            'played': played,
            'expected': expected,
            'messages_played': sum(played.values()),
            'messages_expected': sum(expected.values()),
            'played_s': (self._last_log_ns - start) * 1e-9
            if self._last_log_ns is not None and start is not None
            else 0.0,
            'bag_s': (end - start) * 1e-9 if start is not None and end is not None else 0.0,
        }

    # -- internals ------------------------------------------------------------------------------
    def _param_changed(self, name, value):
        if name in ('rate', 'max_speed') and self._wall0 is not None and self._next is not None:
            self._anchor(self._next.log_time_ns)

    def _anchor(self, bag_ns: int):
        self._wall0 = time.monotonic()
        self._bag0 = bag_ns

    def _diag_extra(self, end_of_period: bool):
        p = self.params
        problems = []
        if self.error:
            problems.append((ERROR, f'playback stopped: {self.error}'))
        if (
            self._state == CycleStatus.STATE_RUNNING
            and p['max_speed']
            and self._src is not None
            and len(self._inflight) >= p['window']
            and time.monotonic() - self._last_ack_mono > 5.0
        ):
            problems.append(
                (
                    WARN,
                    f'flow control stalled: {len(self._inflight)} messages '
                    f'unacknowledged on {p["flow_control_topic"]!r} for more than 5 s',
                )
            )
        if self.counters.get('skipped_topics'):
            problems.append(
                (WARN, f'{self.counters["skipped_topics"]} topic(s) skipped (type not installed)')
            )
        total = self._n_src
        return problems, {
            'state': _STATE_NAMES.get(self._state, str(self._state)),
            'samples_published': self.published_src,
            'samples_total': total,
            'progress': min(1.0, self.published_src / total)
            if total
            else (1.0 if self._state == CycleStatus.STATE_FINISHED else 0.0),
            'loops': self.loops,
            'in_flight': len(self._inflight),
        }

    def _on_ack(self, msg):
        """One acknowledgement.  A message naming the sample it answers (a ``sequence`` field, or
        else its header stamp, which our nodes copy from their input) acknowledges every
        in-flight message up to it, so one the consumer rejected does not hold a credit."""
        self.acks += 1
        self._last_ack_mono = time.monotonic()
        seq = getattr(msg, 'sequence', None)
        header = getattr(msg, 'header', None)
        popped = 0
        if seq is not None and self._src_seq:
            while (
                self._inflight and self._inflight[0][0] is not None and self._inflight[0][0] <= seq
            ):
                self._inflight.popleft()
                popped += 1
        elif header is not None:
            stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
            while self._inflight and self._inflight[0][1] <= stamp:
                self._inflight.popleft()
                popped += 1
        if not popped and self._inflight:
            self._inflight.popleft()  # nothing to place it by: one credit

    def _ready(self) -> bool:
        need = self.params['wait_for_subscribers']
        if need > 0:
            pubs = [self._pubs[self._src]] if self._src else list(self._pubs.values())
            if max(pb.get_subscription_count() for pb in pubs) < need:
                return False
        if (
            self.params['max_speed']
            and self._src is not None
            and self.count_publishers(self.params['flow_control_topic']) < 1
        ):
            now = time.monotonic()
            if now - self._last_warn > 5.0:
                self._last_warn = now
                self.get_logger().info(
                    f'max_speed: waiting for a publisher on '
                    f'{self.params["flow_control_topic"]!r} (flow control)'
                )
            return False
        return True

    def _open(self):
        self._it = self.reader.messages(topics=list(self._pubs), start_ns=self._start_ns)
        self._next = next(self._it, None)

    def _tick(self):
        if self._state == CycleStatus.STATE_FINISHED:
            return
        if self._state == CycleStatus.STATE_WAITING:
            if not self._ready():
                return
            self._open()
            if self._next is None:
                self._finish()
                return
            self._anchor(self._next.log_time_ns)
            self._state = CycleStatus.STATE_RUNNING
            self._publish_status()
            self._timer.cancel()
            self._timer = self.create_timer(
                0.0005, guarded(self, self.counters, self._tick), clock=self._steady
            )
        p = self.params
        n = 0
        try:
            while self._next is not None and n < _BURST:
                m = self._next
                if p['max_speed']:
                    if m.topic == self._src and len(self._inflight) >= p['window']:
                        now = time.monotonic()
                        if now - self._last_warn > 5.0 and now - self._last_ack_mono > 5.0:
                            self._last_warn = now
                            self.get_logger().warn(
                                f'flow control: {len(self._inflight)} messages '
                                f'unacknowledged on {p["flow_control_topic"]!r}; waiting'
                            )
                        break
                else:
                    due = self._wall0 + (m.log_time_ns - self._bag0) * 1e-9 / p['rate']
                    if time.monotonic() < due:
                        break
                self._publish(m)
                n += 1
                self._next = next(self._it, None)
                if self._next is None and p['loop']:
                    self.loops += 1
                    self._open()
                    if self._next is not None:
                        self._anchor(self._next.log_time_ns)
        except BagError as exc:
            self.get_logger().error(
                f'{exc}; stopping (`bev bag repair` copies the intact chunks into a new bag)'
            )
            self.error = str(exc)
            self._next = None
        if self._next is None:
            self._finish()

    def _publish(self, m):
        if self._clock_pub is not None and m.log_time_ns != self._last_clock:
            self._last_clock = m.log_time_ns
            self._clock_pub.publish(Clock(clock=s_to_stamp(m.log_time_ns * 1e-9)))
        if m.topic == self._src:
            if self.params['max_speed']:
                self._inflight.append(
                    (sequence_after_header(m.data) if self._src_seq else None, m.publish_time_ns)
                )
            self.published_src += 1
        self._pubs[m.topic].publish(m.data)
        self.published += 1
        self._played[m.topic] += 1
        self._last_log_ns = m.log_time_ns
        self.published_by_topic['/' + self._out[m.topic].lstrip('/')] += 1

    def _finish(self):
        self._state = CycleStatus.STATE_FINISHED
        self._timer.cancel()
        self._publish_status()
        self.get_logger().info(
            f'end of bag: {self.published} messages published'
            + (f' ({self.loops} loops)' if self.loops else '')
        )

    def _publish_status(self):
        msg = CycleStatus()
        msg.state = self._state
        msg.cycle = str(self.reader.path)
        msg.repeats = 1
        msg.samples_published = self.published_src
        msg.samples_total = (
            self._n_src if not self.params['loop'] else max(self._n_src, self.published_src)
        )
        if self._next is not None:
            msg.header.stamp = s_to_stamp(self._next.log_time_ns * 1e-9)
        self._status_pub.publish(msg)
        diag = getattr(self, 'diag', None)
        if diag is not None:
            diag.poke()

    def destroy_node(self):
        try:
            self.reader.close()
        finally:
            super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model bag_player_node [--ros-args ...]`` (``args``: sys.argv if
    None)."""
    return run_node(lambda a: BagPlayerNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
