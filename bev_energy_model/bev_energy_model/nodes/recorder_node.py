"""recorder_node: records topics into a rosbag2 MCAP bag (bev_energy_model.bag.writer) through
serialized (raw) subscriptions, without rosbag2.

Topic selection: ``topics`` (comma-separated names; ``name:pkg/msg/Type`` subscribes at once,
without waiting for discovery), ``regex`` (full match), both empty = every topic; ``exclude_regex``
removes topics.  The graph is polled every ``discovery_period_s`` for new topics.  A topic whose
type is not installed here is skipped with a warning.

QoS: keep-last ``qos_depth``; reliable unless a publisher offers only best effort, and
transient-local when every publisher offers it (so latched status topics are recorded), as
rosbag2 adapts its request to the offers.  The offers are stored in the bag.

Losses: for types laid out as header + ``uint32 sequence`` (DriveSample, PowertrainState,
PackTruth) the sequence is read from the raw bytes and every gap is counted per topic
(``stats()['drops']``, logged).  A sequence that goes backwards counts as a restart.

Log time: ``log_time`` = ``receive`` (default, as rosbag2: the reception time on the node's
clock, i.e. the system clock, or /clock under ``use_sim_time``) or ``header`` (the message's own
header stamp, for a drive played faster than real time: the bag then spans the drive, not the
seconds it took to compute; a message without a header, or with a zero stamp, takes the latest
log time written).  The choice is stored in the bag (metadata ``custom_data``
``bev_energy.log_time``: ``receive_system_clock``, ``receive_sim_time`` or ``header_stamp``) and
``bev bag info`` prints it.

Safety: every finished chunk goes to the OS at once, the open chunk is closed every
``flush_interval_s`` (when anything is pending), and shutdown (SIGINT or SIGTERM, any number of
them, see nodes/process.ShutdownSignals; context shutdown; ``close()``; ``destroy_node()``) takes
what is still queued, finishes the file and writes metadata.yaml.  A SIGKILL loses at most the
messages of the last ``flush_interval_s`` / the unfinished chunk; ``bev bag repair`` recovers the
rest.  A failed write (disk full, quota, I/O error) stops the recording at once: the bag is
finished in place up to its last complete chunk (metadata.yaml included, see bag/writer.py), one
error says what was kept and lost, the node ends (``exit_reason``) and the process exits 1 with
the summary.

Diagnostics (/diagnostics, see nodes/diagnostics.py): ``rate_in_hz`` = messages recorded per
second, ``drops`` (sequence gaps, WARN in a period with new ones), ``sequence_restarts``,
``topics_recorded``, ``topics_missing`` (requested topics not subscribed yet: no publisher or
type seen), ``topics_skipped`` (WARN: type not installed here), ``bytes``, ``flushes``,
``closed``; ERROR when writing raised (callback_exceptions).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import re
import time
from typing import Dict, List, Optional

from rclpy.clock import Clock as SteadyClock
from rclpy.clock import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from bev_energy_model.bag import qos as qosmod
from bev_energy_model.bag import schema
from bev_energy_model.bag.cdr import header_stamp_ns, sequence_after_header
from bev_energy_model.bag.writer import LOG_TIME_KEY, BagWriteError, BagWriter
from bev_energy_model.nodes.common import (
    UPSTREAM_PARAM,
    Counters,
    Param,
    ParamSet,
    StartupError,
    guarded,
    qos_depth_param,
)
from bev_energy_model.nodes.diagnostics import DIAG_PARAMS, ERROR, WARN, NodeDiagnostics
from bev_energy_model.nodes.process import log_error, log_info, run_node


def _check_regex(value: str) -> Optional[str]:
    try:
        re.compile(value)
    except re.error as exc:
        return f'not a regular expression: {exc}'
    return None


PARAMS = [
    Param(
        'output',
        '',
        "bag folder to create; '' = bags/rosbag2_<date>-<time> under the working directory",
        read_only=True,
    ),
    Param('overwrite', False, 'replace an existing bag folder', read_only=True),
    Param(
        'topics',
        '',
        'comma-separated topics to record (name or name:pkg/msg/Type); '
        "'' with an empty regex = all topics",
        read_only=True,
    ),
    Param(
        'regex',
        '',
        'record topics whose full name matches (in addition to topics)',
        validate=_check_regex,
        read_only=True,
    ),
    Param(
        'exclude_regex',
        '^/(rosout|parameter_events)$',
        'never record topics whose full name matches',
        validate=_check_regex,
        read_only=True,
    ),
    Param('discovery_period_s', 0.5, 'graph polling period for new topics', 's', lo=0.01, hi=60.0),
    qos_depth_param('keep-last depth of the subscriptions', default=10000),
    Param('chunk_size_kib', 1024, 'MCAP chunk size', 'KiB', lo=1, hi=1 << 20, read_only=True),
    Param(
        'compression', 'zstd', 'chunk compression', choices=('zstd', 'lz4', 'none'), read_only=True
    ),
    Param(
        'flush_interval_s',
        1.0,
        'close the open chunk at least this often (what a SIGKILL can lose); 0 = only full chunks',
        's',
        lo=0.0,
        hi=3600.0,
    ),
    Param(
        'use_header_stamp',
        True,
        'publish_time = the header stamp when the type has one (else the receive time)',
        read_only=True,
    ),
] + DIAG_PARAMS
# appended after the shared ones, so that the other parameters keep their place in the YAML
PARAMS += [
    Param(
        'log_time',
        'receive',
        "log time of each message: 'receive' = the reception time (system clock, or /clock "
        "under use_sim_time), as rosbag2; 'header' = the header stamp (the drive's own time, "
        'for runs faster than real time); a message without one takes the latest log time',
        choices=('receive', 'header'),
        read_only=True,
    ),
    # the topics named in 'topics' are the upstream: at a stop, what the chain publishes while
    # it finishes is still recorded
    UPSTREAM_PARAM,
]


@dataclass
class _Rec:
    """One recorded topic: its subscription and drain function, the last sequence seen (when
    the type carries one) and the counts: drops, restarts, messages, bytes."""

    topic: str
    type: str
    seq_check: bool
    sub: object = None
    last_seq: Optional[int] = None
    drain: object = None
    drops: int = 0
    restarts: int = 0
    count: int = 0
    bytes: int = 0


def default_bag_name() -> str:
    return time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


class RecorderNode(Node):
    """The recorder; usable in-process: ``RecorderNode('recorder', parameter_overrides=[...])``,
    add it to an executor, ``close()`` at the end, ``stats()`` for counts and drops."""

    @property
    def upstream_subscriptions(self) -> list:
        """The subscriptions of the topics named in ``topics`` (process.run_node waits on them
        at a stop, ``stop_after_upstream_s``); not those found by ``regex``."""
        return [r.sub for t, r in self._recs.items() if t in self._explicit and r.sub]

    def __init__(self, name: str = 'recorder', **kwargs):
        super().__init__(name, **kwargs)
        self.counters = Counters()
        # pacing / flushing by wall time: a steady-clock timer also runs under use_sim_time
        # before the first /clock (and while sim time pauses or jumps)
        self._steady = SteadyClock(clock_type=ClockType.STEADY_TIME)
        self.params = ParamSet(self, PARAMS, on_change=self._param_changed)
        p = self.params
        out = p['output'] or str(Path('bags') / default_bag_name())
        sim = self.get_parameter('use_sim_time').value
        self.log_time_base = (
            'header_stamp'
            if p['log_time'] == 'header'
            else 'receive_sim_time'
            if sim
            else 'receive_system_clock'
        )
        try:
            self.writer = BagWriter(
                out,
                chunk_size=p['chunk_size_kib'] * 1024,
                compression=p['compression'],
                overwrite=p['overwrite'],
                custom_data={LOG_TIME_KEY: self.log_time_base},
            )
        except (FileExistsError, OSError, ValueError) as exc:
            raise StartupError(f'output: {exc}') from None
        self.path = self.writer.path
        self._explicit: Dict[str, Optional[str]] = {}
        for item in [s.strip() for s in p['topics'].split(',') if s.strip()]:
            topic, _, typ = item.partition(':')
            self._explicit[self._full(topic)] = typ or None
        self._regex = re.compile(p['regex']) if p['regex'] else None
        self._exclude = re.compile(p['exclude_regex']) if p['exclude_regex'] else None
        self._all = not self._explicit and self._regex is None
        self._recs: Dict[str, _Rec] = {}
        self._skipped: Dict[str, str] = {}
        self._closed = False
        self._last_log_ns: Optional[int] = None  # latest log time written ('header' mode)
        self.write_error: Optional[str] = None  # why writing stopped (disk full, ...)
        self.exit_reason: Optional[str] = None  # run_node ends the process when this is set
        self.exit_code = 0
        self._last_flush = time.monotonic()
        self._last_discovery = time.monotonic()
        self._t0 = time.monotonic()
        self._summary_logged = False
        self._context_down = False  # set inside the context's shutdown (its lock is held then)
        self.context.on_shutdown(self._on_context_shutdown)
        for topic, typ in self._explicit.items():
            if typ:
                self._subscribe(topic, schema.canonical(typ), [])
        self._discover()
        # one timer for discovery and flushing (every entity makes each executor wait dearer)
        self._timer = self.create_timer(
            self._period(), guarded(self, self.counters, self._tick), clock=self._steady
        )
        self._drops_seen = 0
        self.diag = NodeDiagnostics(
            self,
            self.params,
            self.counters,
            self._diag_counts,
            self._diag_extra,
            not_rejections=('skipped_topics',),
        )
        self.get_logger().info(
            f'recording to {self.path} ('
            + (
                'all topics'
                if self._all
                else f'topics {sorted(self._explicit)}'
                + (f', regex {p["regex"]!r}' if self._regex else '')
            )
            + ')'
        )

    # -- diagnostics ----------------------------------------------------------------------------
    def _diag_counts(self):
        n = sum(r.count for r in self._recs.values())
        return n, n

    def _diag_extra(self, end_of_period: bool):
        recs = list(self._recs.values())
        drops = sum(r.drops for r in recs)
        problems = []
        if drops > self._drops_seen:
            problems.append((WARN, f'{drops - self._drops_seen} message(s) lost (sequence gaps)'))
        if self._skipped:
            problems.append((WARN, f'not recording {", ".join(sorted(self._skipped))}'))
        if end_of_period:
            self._drops_seen = drops
        missing = sorted(
            t for t in self._explicit if t not in self._recs and t not in self._skipped
        )
        if self.write_error:
            problems.append((ERROR, f'recording stopped: {self.write_error}'))
        return problems, {
            'drops': drops,
            'sequence_restarts': sum(r.restarts for r in recs),
            'topics_recorded': len(recs),
            'topics_missing': len(missing),
            'topics_missing_names': ','.join(missing) or 'none',
            'topics_skipped': len(self._skipped),
            'bytes': sum(r.bytes for r in recs),
            'flushes': self.writer.flushes,
            'closed': self._closed,
        }

    # -- selection / discovery ------------------------------------------------------------------
    def _full(self, topic: str) -> str:
        if topic.startswith('/'):
            return topic
        ns = self.get_namespace().rstrip('/')
        return f'{ns}/{topic}'

    def wants(self, topic: str) -> bool:
        """True when ``topic`` is one this recorder records (all topics, the list, or the regex;
        minus exclude_regex)."""
        return self._wanted(self._full(topic))

    def _wanted(self, topic: str) -> bool:
        if self._exclude is not None and self._exclude.fullmatch(topic):
            return False
        if self._all:
            return True
        return topic in self._explicit or bool(self._regex and self._regex.fullmatch(topic))

    def _discover(self):
        if self._closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._recs or topic in self._skipped or not self._wanted(topic):
                continue
            if len(types) != 1:
                self._skip(topic, f'{len(types)} types on the topic ({", ".join(types)})')
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: wait for a publisher (for its QoS)
            self._subscribe(topic, types[0], infos)

    def _skip(self, topic: str, why: str):
        self._skipped[topic] = why
        self.counters.bump('skipped_topics')
        self.get_logger().warn(f'not recording {topic}: {why}')

    def _subscribe(self, topic: str, type_name: str, infos) -> None:
        try:
            cls = schema.message_class(type_name)
            schema.full_text(type_name)
        except schema.SchemaError as exc:
            self._skip(topic, str(exc))
            return
        offers = [qosmod.profile_to_dict(i.qos_profile) for i in infos]
        type_hash = ''
        for i in infos:
            th = getattr(i, 'topic_type_hash', None)
            if th is not None and str(th).startswith('RIHS01_'):
                type_hash = str(th)
                break
        rel = ReliabilityPolicy.RELIABLE
        if infos and all(
            i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos
        ):
            rel = ReliabilityPolicy.BEST_EFFORT
        elif any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            self.get_logger().warn(
                f'{topic}: some publishers are best effort; recording best effort'
            )
            rel = ReliabilityPolicy.BEST_EFFORT
        dur = DurabilityPolicy.VOLATILE
        if infos and all(
            i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos
        ):
            dur = DurabilityPolicy.TRANSIENT_LOCAL
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.params['qos_depth'],
            reliability=rel,
            durability=dur,
        )
        try:
            self.writer.add_topic(
                topic,
                type_name,
                qos_profiles=offers if offers else None,
                type_hash=type_hash or None,
            )
        except BagWriteError as exc:
            self._write_failed(exc)
            return
        rec = _Rec(topic, type_name, schema.sequence_after_header(type_name))
        use_stamp = self.params['use_header_stamp'] and schema.has_header(type_name)

        writer = self.writer
        clock = self.get_clock()
        sim = self.get_parameter('use_sim_time').value
        now_ns = (lambda: clock.now().nanoseconds) if sim else time.time_ns
        counters = self.counters
        by_header = self.params['log_time'] == 'header' and schema.has_header(type_name)
        by_last = self.params['log_time'] == 'header' and not by_header

        def record(data: bytes, now: int, _rec=rec, _use_stamp=use_stamp):
            if self._closed:
                return
            if _rec.seq_check:
                seq = sequence_after_header(data)
                if seq is not None:
                    last = _rec.last_seq
                    if last is not None and seq != last + 1:
                        if seq > last + 1:
                            _rec.drops += seq - last - 1
                            self.get_logger().warn(
                                f'{_rec.topic}: {seq - last - 1} message(s) lost '
                                f'(sequence {last} -> {seq}; {_rec.drops} so far)',
                                throttle_duration_sec=5.0,
                            )
                        else:
                            _rec.restarts += 1
                    _rec.last_seq = seq
            pub = None if _use_stamp else now
            if by_header:
                st = header_stamp_ns(data)
                if st is not None and st > 0:
                    now = st
                elif self._last_log_ns is not None:
                    now = self._last_log_ns
            elif by_last and self._last_log_ns is not None:
                now = self._last_log_ns
            try:
                writer.write(_rec.topic, data, now, pub)
            except BagWriteError as exc:
                self._write_failed(exc)
                return
            self._last_log_ns = now
            _rec.count += 1
            _rec.bytes += len(data)

        def drain(_rec=rec) -> int:
            """Take and record every message queued on this subscription."""
            handle = _rec.sub.handle
            n = 0
            with handle:
                while not self._closed:
                    nxt = handle.take_message(cls, True)
                    if nxt is None:
                        return n
                    record(nxt[0], now_ns() if sim else nxt[1]['received_timestamp'])
                    n += 1
            return n

        def on_msg(data: bytes, info, _rec=rec):
            # Hot path: no rclpy Time objects.  Log time = the DDS reception time (system clock;
            # the node's clock under sim time).  What else is already queued on this
            # subscription is taken too (one executor dispatch per burst).  An exception is
            # counted and logged.
            if self._closed:
                return
            try:
                record(data, now_ns() if sim else info['received_timestamp'])
                drain()
            except Exception as exc:  # noqa: BLE001
                counters.bump('callback_exception')
                self.get_logger().error(
                    f'recording {_rec.topic} failed ({type(exc).__name__}: {exc})',
                    throttle_duration_sec=5.0,
                )

        rec.sub = self.create_subscription(cls, topic, on_msg, qos, raw=True)
        rec.drain = drain
        self._recs[topic] = rec
        self.get_logger().info(f'recording {topic} [{type_name}]')

    def _period(self) -> float:
        p = self.params
        fi = p['flush_interval_s']
        disc = p['discovery_period_s'] if self._needs_discovery() else 3600.0
        return min(disc, fi) if fi > 0 else disc

    def _needs_discovery(self) -> bool:
        return (
            self._all or self._regex is not None or any(t is None for t in self._explicit.values())
        )

    def _param_changed(self, name, value):
        if name in ('discovery_period_s', 'flush_interval_s'):
            self._timer.cancel()
            self._timer = self.create_timer(
                self._period(), guarded(self, self.counters, self._tick), clock=self._steady
            )

    def _tick(self):
        if self._closed:
            return
        now = time.monotonic()
        p = self.params
        if (
            self._needs_discovery()
            and now - self._last_discovery >= p['discovery_period_s'] * 0.999
        ):
            self._last_discovery = now
            self._discover()
        if p['flush_interval_s'] > 0 and now - self._last_flush >= p['flush_interval_s'] * 0.999:
            self._last_flush = now
            try:
                self.writer.flush()
            except BagWriteError as exc:
                self._write_failed(exc)

    def _write_failed(self, exc: BagWriteError) -> None:
        """The first failed write: stop recording, finish the bag up to its last complete
        chunk, say so once (the summary follows at the end), end the node with exit code 1."""
        if self.write_error is not None:
            return
        cause = exc.__cause__ if isinstance(exc.__cause__, OSError) else exc
        self.write_error = f'writing {self.writer.file_path} failed: {cause.strerror or cause}'
        self.counters.bump('write_failed')
        self.exit_reason = 'writing the bag failed'
        self.exit_code = 1
        self._finish()
        w = self.writer
        self.get_logger().error(
            f'{self.write_error}; recording stopped at the first failed write. The bag keeps '
            f'{w.message_count} messages (up to its last complete chunk'
            + (', summary and metadata.yaml written' if w.finished_after_failure else '')
            + f'); {w.lost_on_failure} received messages could not be written'
            + (
                ''
                if w.finished_after_failure
                else '; no room even for the summary: the file is cut at its last complete '
                'chunk (bev bag repair reads it)'
            )
        )
        diag = getattr(self, 'diag', None)
        if diag is not None:
            diag.poke()

    # -- public ---------------------------------------------------------------------------------
    def drain(self) -> int:
        """Record every message queued on every subscription, then flush / discover when due:
        for a recorder that is not on an executor (the in-process pipeline polls it, which
        costs one DDS take per message instead of one executor dispatch).  Returns the number
        of messages recorded."""
        if self._closed:
            return 0
        n = 0
        try:
            for rec in list(self._recs.values()):
                n += rec.drain()
            self._tick()
        except BagWriteError as exc:
            self._write_failed(exc)
        except Exception as exc:  # noqa: BLE001
            self.counters.bump('callback_exception')
            self.get_logger().error(
                f'recording failed ({type(exc).__name__}: {exc})', throttle_duration_sec=5.0
            )
        return n

    @property
    def recorded_topics(self) -> List[str]:
        return sorted(self._recs)

    def subscribed(self, topic: str) -> bool:
        return self._full(topic) in self._recs

    def stats(self) -> Dict[str, object]:
        recs = self._recs.values()
        return {
            'path': str(self.path),
            'messages': sum(r.count for r in recs),
            'bytes': sum(r.bytes for r in recs),
            'topics': {r.topic: r.count for r in recs},
            'drops': {r.topic: r.drops for r in recs if r.seq_check},
            'lost': sum(r.drops for r in recs),
            'restarts': {r.topic: r.restarts for r in recs if r.restarts},
            'skipped': dict(self._skipped),
            'flushes': self.writer.flushes,
            'closed': self._closed,
            'write_error': self.write_error,
            'not_written': self.writer.lost_on_failure,
            'log_time': self.log_time_base,
        }

    def _finish(self) -> None:
        """Stop recording and finish the bag file (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self.writer.close()
        if self.write_error is None and self.writer.error is not None:
            # the last chunk or the summary did not fit (the writer finished what it could)
            err = self.writer.error
            self.write_error = f'writing {self.writer.file_path} failed: {err.strerror or err}'
            self.counters.bump('write_failed')
            self.exit_code = 1
        if self.write_error is not None:  # what the file really holds
            counts = self.writer.counts()
            for rec in self._recs.values():
                rec.count = counts.get(rec.topic, 0)

    def _on_context_shutdown(self) -> None:
        # called by Context.shutdown() with its lock held: context.ok() would deadlock here
        self._context_down = True
        if not self._summary_logged:
            self.close()

    def close(self) -> None:
        """Take what is still queued (while the context is valid), stop recording, finish
        the bag (summary, metadata.yaml) and log the summary; idempotent."""
        if self._summary_logged:
            return
        self._summary_logged = True
        alive = not self._context_down and self.context.ok()
        if not self._closed and alive:
            self.drain()
        try:
            self._finish()
        finally:
            s = self.stats()
            msg = (
                f'bag {self.path} closed: {s["messages"]} messages on {len(s["topics"])} topics'
                + (f', {s["lost"]} lost (sequence gaps)' if s['lost'] else '')
                + (
                    f'; INCOMPLETE: {s["write_error"]}, {s["not_written"]} received messages '
                    'not written'
                    if s['write_error']
                    else ''
                )
            )
            (log_error if s['write_error'] else log_info)(self, msg, alive)

    def destroy_node(self):
        self.close()
        return super().destroy_node()


def main(args: Optional[List[str]] = None) -> int:
    """``ros2 run bev_energy_model recorder_node [--ros-args ...]`` (``args``: sys.argv if
    None)."""
    return run_node(lambda a: RecorderNode(), args)


if __name__ == '__main__':
    raise SystemExit(main())
