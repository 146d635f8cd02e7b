"""runner: the chain's nodes on one executor, run until every sample has gone through.

:class:`Monitor` counts what each stage published and keeps what the summary needs;
:class:`Pipeline` runs the executor until the source has published its last sample and every stage
has processed it (:meth:`Pipeline.run_until_done`), then reports (:meth:`Pipeline.summary`); the
summary counts messages per stage, so a lost sample shows.  :func:`execute` wraps one run in
rclpy init / shutdown with the commands' exit codes.  The builders (``builders.py``) create the
nodes; the end condition reads only the nodes' public progress (``received`` / ``published`` /
``rejected`` / ``published_by_topic``, the recorder's ``stats()``).

Counts (the summary's ``samples_*``; each counted once, by the node that did it, so the sum holds
by construction)::

    published  (by the source)  =  modelled + rejected + failed + lost
    received   (by the model)   =  modelled + rejected + failed

``published``: drive samples the source published (its own counter, not its latched status);
``modelled``: samples the model answered with a powertrain_state; ``rejected``: refused by its
input rules, by reason (``samples_rejected_by_reason``); ``failed``: a callback raised (a bug,
logged); ``lost``: published but never received (in transport) - never negative: more received
than published means another process publishes on our topics (see cross-talk below).  A reset of
the model (``~/reset``, a vehicle change, a jump back in time) ends a segment: the summary's
distance and energy are those since the last reset, ``model_resets`` and ``segments`` say so
(with each finished segment's distance and energy, and the run's total); time-base restarts
(a forward stamp gap beyond ``max_gap_s``, a jump back) are counted per node.

Stalls and cross-talk are watched by :class:`~.watch.ChainWatch` (``watch.py``), a base of
:class:`Pipeline`; the loop in :meth:`Pipeline.run_until_done` asks it every iteration.
"""

from __future__ import annotations

from dataclasses import dataclass, field
import math
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

import rclpy
from rclpy.node import Node

from bev_energy_model.nodes.common import (
    ChainNode,
    Counters,
    StartupError,
    data_qos,
    latched_qos,
    stamp_to_s,
)
from bev_energy_model.pipeline.watch import (
    FOREIGN_TOLERANCE_S,
    GRAPH_CHECK_S,
    STALL_S,
    ChainWatch,
)
from bev_msgs.msg import (
    CycleStatus,
    EnergyTotals,
    PackTruth,
    PowertrainState,
    RangeEstimate,
    SocEstimate,
)

# How often the in-process recorder's queues are drained [s] (their depth, 10000, covers far
# more than a poll period at the maximum rate; log times are the DDS reception times anyway)
RECORDER_POLL_S = 0.005


class Monitor(ChainNode):
    """Counts what each stage published and keeps what the summary needs (first and last
    powertrain state, pack truth and SOC estimate, the last totals and range, the source's
    latched status on ``status_topic``)."""

    def __init__(
        self, qos_depth: int = 10000, status_topic: str = 'cycle_player/status', **kwargs
    ):
        super().__init__('pipeline_monitor', **kwargs)
        self.counters = Counters()  # callback exceptions (the guard of ChainNode.subscribe)
        qos = data_qos(qos_depth)
        self.states = 0
        self.truths = 0
        self.first_state: Optional[PowertrainState] = None
        self.last_state: Optional[PowertrainState] = None
        self.first_truth: Optional[PackTruth] = None
        self.last_truth: Optional[PackTruth] = None
        self.last_totals: Optional[EnergyTotals] = None
        self.estimates = 0
        self.totals_count = 0
        self.ranges = 0
        self.first_estimate: Optional[SocEstimate] = None
        self.last_estimate: Optional[SocEstimate] = None
        self.last_range: Optional[RangeEstimate] = None
        self.status: Optional[CycleStatus] = None
        self.subscribe(PowertrainState, 'powertrain_state', self._on_state, qos)
        self.subscribe(PackTruth, 'pack/truth', self._on_truth, qos)
        self.subscribe(EnergyTotals, 'energy_totals', self._on_totals, qos)
        self.subscribe(CycleStatus, status_topic, self._on_status, latched_qos(), latched=True)
        self.subscribe(SocEstimate, 'soc_estimate', self._on_estimate, qos)
        self.subscribe(RangeEstimate, 'range_estimate', self._on_range, qos)

    def _on_estimate(self, msg):
        self.estimates += 1
        if self.first_estimate is None:
            self.first_estimate = msg
        self.last_estimate = msg

    def _on_range(self, msg):
        self.ranges += 1
        self.last_range = msg

    def _on_state(self, msg):
        self.states += 1
        if self.first_state is None:
            self.first_state = msg
        self.last_state = msg

    def _on_truth(self, msg):
        self.truths += 1
        if self.first_truth is None:
            self.first_truth = msg
        self.last_truth = msg

    def _on_totals(self, msg):
        self.totals_count += 1
        self.last_totals = msg

    def _on_status(self, msg):
        self.status = msg


@dataclass
class Pipeline(ChainWatch):
    """The chain's nodes on one executor and the monitor that counts what each stage made.
    ``nodes`` by their registry names; the recorder (if any) is polled, not on the executor."""

    nodes: Dict[str, Node]
    monitor: Monitor
    executor: Any
    with_pack: bool = True
    with_ekf: bool = True
    wall_s: float = 0.0
    replay: bool = False

    #: why the run ended early (a stall, cross-talk), or None
    error: Optional[str] = None
    #: how long foreign publishers that sent nothing were on our topics (until they left, or
    #: the run ended while discovery still showed them) [s]
    foreign_seen: List[float] = field(default_factory=list)
    #: a signal asked the run to stop (set by :func:`execute`'s handler)
    stop_signal: Optional[int] = None

    # -- the stages' own counts -------------------------------------------------------------
    @property
    def source(self) -> Node:
        return self.nodes['bag_player' if self.replay else 'cycle_player']

    def published(self) -> int:
        """Drive samples the source published (its own count)."""
        src = self.source
        if self.replay:
            return src.published_by_topic.get('/drive_sample', 0)
        return src.published

    def measurements(self) -> int:
        """Measurements the EKF was given: the pack simulator's, or the bag player's."""
        if self.replay:
            return self.source.published_by_topic.get('/pack/battery_state', 0)
        pack = self.nodes.get('pack_sim')
        return pack.steps if pack is not None else 0

    def done(self) -> bool:
        """The source finished and every stage has answered every sample it was given."""
        if not self.source.finished:
            return False
        model = self.nodes['energy_model']
        m = self.monitor
        if model.received < self.published() or m.states < model.accepted:
            return False
        pack = self.nodes.get('pack_sim')
        if self.with_pack and pack is not None and not self.replay:
            if pack.received < model.accepted or m.truths < pack.steps:
                return False
        # the EKF has handled (estimated from, or rejected) every measurement, and the monitor has
        # seen every estimate it published
        ekf = self.nodes.get('soc_ekf')
        if not self.with_ekf:
            return True
        if ekf.received < self.measurements() or m.estimates < ekf.published:
            return False
        return self._ranges_done(ekf) and self._arrival_done(ekf, self.published())

    def _arrival_done(self, ekf, drives: int) -> bool:
        """The arrival node (with --route) has every drive sample and SOC estimate; the
        estimates still waiting for a later drive sample are then made (nothing more comes)."""
        arr = self.nodes.get('arrival')
        if arr is None:
            return True
        if arr.drive_received < drives or arr.soc_received < ekf.published:
            return False
        arr.flush_final()
        return True

    def _ranges_done(self, ekf) -> bool:
        """The EKF's range estimates waiting for a model calibration are out: once it has every
        calibration the model published, the last ones are released with those (nothing more is
        coming), and the monitor has seen every range estimate."""
        if ekf.range_pending:
            model = self.nodes['energy_model']
            if ekf.calibrations_received < getattr(model, 'calibrations', 0):
                return False
            ekf.flush_ranges_final()
        return self.monitor.ranges >= ekf.ranges_published

    def rejected(self) -> int:
        """Drive samples the model rejected (by its input rules)."""
        return self.nodes['energy_model'].rejected

    def run_until_done(self, timeout_s: float = 3600.0, stall_s: float = STALL_S) -> bool:
        """Spin until done (True), the timeout, a stall or cross-talk (False; ``error`` says
        which, see the module docstring)."""
        t0 = time.monotonic()
        drained: Optional[float] = None
        rec = self.nodes.get('recorder')
        last_drain = 0.0
        progress = self._progress()
        moved = t0
        last_graph = t0
        foreign_since: Optional[float] = None
        try:
            while self.executor.context.ok():
                if self.stop_signal is not None:
                    name = {2: 'SIGINT, Ctrl-C', 15: 'SIGTERM'}.get(self.stop_signal, 'a signal')
                    self.error = f'interrupted ({name}) before the end'
                    break
                now = time.monotonic()
                if rec is not None and now - last_drain >= RECORDER_POLL_S:
                    rec.drain()
                    last_drain = now
                if now - t0 > timeout_s:
                    self.error = f'timeout: not finished after {timeout_s:g} s'
                    break
                if self.done():
                    # give the recorder up to 5 s to have everything; what it lacks then is
                    # reported as missing from the bag, not waited for forever
                    drained = drained or now
                    if self._recorded_all() or now - drained > 5.0:
                        break
                else:
                    p = self._progress()
                    if p != progress:
                        progress, moved = p, now
                    elif now - moved > stall_s:
                        what = self._outstanding()
                        if what is not None:
                            self.error = self._stall_error(now - moved, what)
                            break
                    # data not ours: at once (a few counter comparisons, every iteration)
                    err = self._foreign_samples()
                    if err is None and now - last_graph >= GRAPH_CHECK_S:
                        last_graph = now
                        found = self.foreign_publishers()
                        if found and foreign_since is None:
                            foreign_since = now
                        elif not found and foreign_since is not None:
                            self._log_foreign_left(now - foreign_since)
                            foreign_since = None
                        if found and now - foreign_since > FOREIGN_TOLERANCE_S:
                            err = self.foreign_error(found)
                    if err:
                        self.error = err
                        break
                try:
                    self.executor.spin_once(timeout_sec=0.05)
                except KeyboardInterrupt:  # Ctrl-C: stop here, the summary says what ran
                    self.error = 'interrupted (Ctrl-C) before the end'
                    break
                except Exception:  # noqa: BLE001 - only when Ctrl-C shut the context down
                    # rclpy's SIGINT handler shuts the context down under the executor, which
                    # then fails taking a message (RuntimeError) or says so (ExternalShutdown)
                    if self.executor.context.ok():
                        raise
                    break
        finally:
            self.wall_s = time.monotonic() - t0
        if foreign_since is not None and 'another process publishes' not in (self.error or ''):
            # the run ended (a signal, the end) before discovery showed it gone: still said
            self._log_foreign_left(time.monotonic() - foreign_since, at_end=True)
        if rec is not None:
            rec.drain()
            rec.close()
        if self.error is not None:
            return False
        done = self.done()
        if not done:
            self.error = 'interrupted: the ROS context was shut down (Ctrl-C?) before the end'
            return False
        # the end of the input: e.g. the EKF saves its state file
        for n in self.nodes.values():
            end = getattr(n, 'end_of_input', None)
            if end is not None:
                end()
        return True

    def expected_in_bag(self) -> Dict[str, int]:
        """Messages of each per-sample topic the chain published, as the monitor counted them
        (or, for topics it does not subscribe to, as they follow one-to-one from those)."""
        m = self.monitor
        if self.replay:
            want = dict(self.nodes['bag_player'].published_by_topic)
        else:
            want = {'/drive_sample': self.published()}
        want.update(
            {
                '/powertrain_state': m.states,
                '/model/battery_state': m.states,
                '/energy_totals': m.totals_count,
            }
        )
        model = self.nodes['energy_model']
        if getattr(model, 'mode', 'off') != 'off':
            want['/model_calibration'] = model.calibrations
        if getattr(model, 'mode', 'off') == 'apply':
            want['/model/open_loop/battery_state'] = m.states
        if self.with_pack and not self.replay:
            want.update({'/pack/truth': m.truths, '/pack/battery_state': m.truths})
        if self.with_ekf:
            want.update(
                {
                    '/soc_estimate': m.estimates,
                    '/ekf/battery_state': m.estimates,
                    '/range_estimate': m.ranges,
                }
            )
        arr = self.nodes.get('arrival')
        if arr is not None:  # its latched plan (from route_file) and its estimates
            want['/route_plan'] = 1
            want['/arrival_estimate'] = arr.published
        rec = self.nodes.get('recorder')
        if rec is not None:  # only what the recorder was told to record (`topics`, regex)
            want = {t: n for t, n in want.items() if rec.wants(t)}
        return want

    def _recorded_all(self) -> bool:
        """The recorder has every message the chain published on its per-sample topics."""
        rec = self.nodes.get('recorder')
        if rec is None:
            return True
        got = rec.stats()['topics']
        return all(got.get(t, 0) >= n for t, n in self.expected_in_bag().items())

    def counts(self) -> Dict[str, Any]:
        """The sample counts (see the module docstring): published = modelled + rejected +
        failed + lost, each counted by the stage that did it."""
        model = self.nodes['energy_model']
        published = self.published()
        lost = published - model.received
        out = {
            'samples_published': published,
            'samples_received': model.received,
            'powertrain_states': model.accepted,
            'rejected_by_model': model.rejected,
            'samples_rejected_by_reason': {
                k: v for k, v in sorted(model.counters.items()) if k != 'callback_exception'
            },
            'samples_failed': model.failed,
            'lost_samples': max(0, lost),
        }
        if lost < 0:  # cannot happen with our publishers only
            out['foreign_samples'] = -lost
        return out

    def summary(self) -> Dict[str, Any]:
        m = self.monitor
        src = self.source
        model = self.nodes['energy_model']
        pack = self.nodes.get('pack_sim')
        out: Dict[str, Any] = {
            'cycle': str(src.reader.path) if self.replay else src.cycle.name,
            'replay': self.replay,
            **self.counts(),
            'pack_samples': pack.steps if pack is not None else m.truths,
            'wall_time_s': self.wall_s,
        }
        if self.error:
            out['error'] = self.error
        if self.foreign_seen:
            out['foreign_publishers_seen_s'] = self.foreign_seen
        dropped = self.foreign_messages()
        if dropped:  # by node and topic: messages of another process, dropped unused
            out['foreign_messages_dropped'] = dropped
        # resets and time-base restarts: the totals below are those since the last reset
        segs = [dict(x) for x in model.segments]
        cur = model.segment_totals()
        out['model_resets'] = model.resets
        if model.resets:
            out['last_reset'] = model.last_reset
            out['segments'] = segs + ([dict(cur, ended_by='end of run')] if cur else [])
            out['distance_all_segments_km'] = (
                sum(x['distance_m'] for x in out['segments']) / 1000.0
            )
            out['battery_energy_all_segments_wh'] = sum(
                x['battery_energy_wh'] for x in out['segments']
            )
        restarts = {
            name: getattr(n, attr)
            for name, attr in (
                ('energy_model', 'time_base_restarts'),
                ('pack_sim', 'restarts'),
                ('soc_ekf', 'time_resets'),
            )
            if (n := self.nodes.get(name)) is not None and getattr(n, attr, 0)
        }
        if restarts:
            out['time_base_restarts'] = restarts
            if model.last_time_base_restart:
                out['last_time_base_restart'] = model.last_time_base_restart
        resets = {
            name: n.resets
            for name in ('pack_sim', 'soc_ekf')
            if (n := self.nodes.get(name)) is not None and getattr(n, 'resets', 0)
        }
        if resets:
            out['stage_resets'] = resets
        if self.replay:  # what was played of what the input holds (a corrupt chunk stops it)
            out['input'] = self.nodes['bag_player'].playback()
        rec = self.nodes.get('recorder')
        if rec is not None:
            st = rec.stats()
            out['bag'] = st['path']
            out['bag_messages'] = st['messages']
            got = st['topics']
            out['bag_missing'] = sum(
                max(0, n - got.get(t, 0)) for t, n in self.expected_in_bag().items()
            )
            # sequence gaps the recorder saw, less those our own stages explain: a rejected
            # drive sample has no powertrain_state / pack truth (its sequence is skipped there)
            drops = st.get('drops', {})
            explained = 0
            for t in ('/powertrain_state', '/pack/truth'):
                explained += min(drops.get(t, 0), model.rejected + drops.get('/drive_sample', 0))
            if self.replay:  # gaps in the input bag's own drive samples are the input's
                explained += drops.get('/drive_sample', 0)
            out['bag_sequence_gaps'] = max(0, st['lost'] - explained)
            out['bag_sequence_gaps_explained'] = min(explained, st['lost'])
        if m.first_state is not None:
            # the time the model integrated (stamp gaps that restarted its time base left out)
            sim_s = sum(x['duration_s'] for x in model.segments) + (
                cur['duration_s'] if cur else 0.0
            )
            out['sim_time_s'] = sim_s
            out['stamp_span_s'] = stamp_to_s(m.last_state.header.stamp) - stamp_to_s(
                m.first_state.header.stamp
            )
            out['real_time_factor'] = sim_s / self.wall_s if self.wall_s > 0 else math.inf
            out['soc_model_start'] = m.first_state.soc
            out['soc_model_end'] = m.last_state.soc
        if cur is not None:  # the model's own totals since its last reset (or the start)
            out['distance_km'] = cur['distance_m'] / 1000.0
            out['battery_energy_wh'] = cur['battery_energy_wh']
            # as EnergyTotals: no consumption before 100 m (None: printed '- (no distance)')
            out['wh_per_km'] = (
                cur['battery_energy_wh'] / (cur['distance_m'] / 1000.0)
                if cur['distance_m'] >= 100.0
                else None
            )
        if m.first_truth is not None:
            out['soc_truth_start'] = m.first_truth.soc
            out['soc_truth_end'] = m.last_truth.soc
        if m.first_estimate is not None:
            out['soc_estimates'] = m.estimates
            out['soc_ekf_start'] = m.first_estimate.soc
            out['soc_ekf_end'] = m.last_estimate.soc
            out['soc_ekf_end_3sigma'] = 3.0 * math.sqrt(max(m.last_estimate.soc_variance, 0.0))
            out['ekf_rejected_measurements'] = m.last_estimate.rejected_count
        if m.last_range is not None:
            out['range_km'] = m.last_range.range_m / 1000.0
            out['range_lower_km'] = m.last_range.range_lower_m / 1000.0
            out['range_upper_km'] = m.last_range.range_upper_m / 1000.0
            out['range_consumption_wh_per_km'] = m.last_range.consumption_wh_per_km
        for n in self.nodes.values():  # what a node reports of itself (the EKF's state file)
            items = getattr(n, 'summary_items', None)
            if items is not None:
                out.update(items())
        # every node's effective parameters (defaults included), so that a replay can reproduce
        # this run even after a default changes
        out['parameters'] = {
            name: dict(n.params.values) for name, n in self.nodes.items() if hasattr(n, 'params')
        }
        return out

    def shutdown(self):
        for name, n in list(self.nodes.items()) + [('monitor', self.monitor)]:
            if name != 'recorder':
                self.executor.remove_node(n)
            n.destroy_node()
        self.executor.shutdown()


def execute(
    build: Callable[[], Pipeline], timeout_s: float = 3600.0, args: Optional[List[str]] = None
) -> Tuple[int, Optional[bool], Dict[str, Any]]:
    """Initialise rclpy, build a pipeline with ``build()``, run it to the end, shut down.
    Returns (exit code, finished, summary): 2 with a one-line error on stderr when it cannot be
    built (StartupError); 130 on Ctrl-C (SIGINT), 143 on SIGTERM, with the summary of what ran
    until then (a second signal stops at once: no summary); else 0 with ``finished`` telling
    whether it ran to the end (the summary's ``error`` says why not: a stall, cross-talk, the
    timeout).

    Signals: rclpy's own handlers are not installed (they shut the context down under the
    executor and raise KeyboardInterrupt wherever Python is, even inside a message conversion,
    which then surfaces as a RuntimeError); ours only ask the run to stop, and the loop ends at
    its next iteration (the recorder closes its bag as at the end of a run)."""
    import signal

    from rclpy.signals import SignalHandlerOptions

    rclpy.init(
        args=args if args is not None else [], signal_handler_options=SignalHandlerOptions.NO
    )
    pipe = None
    previous = {}
    try:
        try:
            pipe = build()
        except StartupError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2, None, {}

        def on_signal(signum, frame):
            pipe.stop_signal = signum
            # a second signal stops at once (the default handlers)
            signal.signal(signal.SIGINT, signal.default_int_handler)
            signal.signal(signal.SIGTERM, signal.SIG_DFL)

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
        ok = pipe.run_until_done(timeout_s=timeout_s)
        if pipe.stop_signal is not None:
            code = 128 + int(pipe.stop_signal)
        else:
            code = 0 if pipe.executor.context.ok() else 130
        return code, ok, pipe.summary()
    except KeyboardInterrupt:
        return 130, None, {}
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if pipe is not None:
            pipe.shutdown()
        if rclpy.ok():
            # none of rclpy's handlers are installed; uninstalling them would set SIGINT and
            # SIGTERM to SIG_DFL for a moment (nodes/process.end_process)
            rclpy.shutdown(uninstall_handlers=False)
