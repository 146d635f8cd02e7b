"""watch: what the runner checks while the chain runs - a stall, and another pipeline on our
ROS_DOMAIN_ID (cross-talk).  :class:`ChainWatch` is a base of :class:`.runner.Pipeline` and reads
only what the pipeline holds (``nodes``, ``monitor``, ``replay``, ``source``, ``published()``,
``measurements()``, ``done()``); :meth:`.runner.Pipeline.run_until_done` calls it.

Stall: the chain has work outstanding - the source is blocked on flow control (``window``
samples in flight), has not started, or has finished while a stage has not answered everything
- and no counter of any stage has moved for :data:`STALL_S` (5 s).  At full speed a window of 64
samples goes through the whole chain in ~0.1 s (the demo: ~780 samples/s) and in real time each
sample is answered within ms (p99 3.6 ms), so 5 s without any progress is 50x the time a full
window takes, not a slow machine; it is also the players' own "flow control stalled" WARN
threshold.  A stall ends the run at once with an error that says which stage stopped and why
(e.g. every sample of the window rejected by the model's input rules), instead of waiting for
``timeout_s``.

Cross-talk: two pipelines on one ROS_DOMAIN_ID feed each other.  Before the source starts and
every :data:`GRAPH_CHECK_S` while it runs, every topic our nodes publish is checked for
publishers that are not ours (the graph's count above our own).  Each message is checked too:
:meth:`ChainWatch.wire_sources` restricts every subscription of our stages and of the monitor
to our own publisher on its topic (``nodes.common.SourceCheck``: the DDS writer's sample number
tells ours from another process's), so a message of another pipeline is dropped unused, however
late discovery showed its publisher; and the model / pack / EKF must not receive more than our
upstream stages published.  Any of these ends the run with one error naming the topic and how to
isolate (a ROS_DOMAIN_ID of its own).
"""

from __future__ import annotations

import os
import time
from typing import Dict, List, Optional, Tuple

from bev_energy_model.nodes.common import CountedPublisher, StartupError

#: no progress of any stage for this long while work is outstanding is a stall [s]
STALL_S = 5.0
#: how often the graph is checked for foreign publishers while the chain runs [s]
GRAPH_CHECK_S = 0.5
#: topics every node has (not part of the chain)
_INFRA_TOPICS = ('/rosout', '/parameter_events', '/diagnostics')
#: how long foreign publishers seen at the start may take to go away (a process that just
#: ended: its endpoints linger until discovery notices) before the run is refused [s]
FOREIGN_GRACE_S = 2.0
#: how long after our nodes' creation the start check watches for another process's
#: publishers: endpoint discovery on one host took up to 1.4 s here on a loaded 2-core
#: machine (~0.1 s when quiet); the nodes' creation and the stages' discovery take ~1 s of it
#: already [s]
FOREIGN_SETTLE_S = 2.0
#: a running pipeline tolerates a foreign publisher that sends it nothing this long: a second
#: pipeline that starts on the domain watches for ours (FOREIGN_SETTLE_S + FOREIGN_GRACE_S)
#: and refuses itself, without spinning; one that stays is an error [s]
FOREIGN_TOLERANCE_S = FOREIGN_SETTLE_S + FOREIGN_GRACE_S + 2.0

ISOLATE_HINT = (
    'two pipelines (bev run, bev replay, make demo, a launch file) on one ROS_DOMAIN_ID feed '
    'each other; give each its own: ROS_DOMAIN_ID=<0..101> bev run ... '
    '(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST does not separate processes on one host)'
)


def _reasons(counters) -> str:
    items = [f'{k}: {v}' for k, v in sorted(counters.items()) if k != 'callback_exception']
    return f' ({", ".join(items)})' if items else ''


class ChainWatch:
    """Stall and cross-talk checks of a running pipeline (see the module doc)."""

    def _progress(self) -> tuple:
        """Every counter of every stage: a stall is when none of them moves."""
        src = self.source
        out = [self.published(), getattr(src, 'published', 0), src.acks]
        for name in ('energy_model', 'pack_sim', 'soc_ekf'):
            n = self.nodes.get(name)
            if n is not None:
                out += [n.received, getattr(n, 'accepted', 0), getattr(n, 'steps', 0)]
                out += [getattr(n, 'published', 0), sum(n.counters.values())]
        m = self.monitor
        out += [m.states, m.truths, m.estimates, m.totals_count, m.ranges]
        return tuple(out)

    def _outstanding(self) -> Optional[str]:
        """What the chain owes while nothing moves: None when nothing is outstanding (the source
        paces by the clock, or all is done)."""
        src = self.source
        if src.waiting:
            return f'{src.get_name()} never started: it waits for {src.waiting_for}'
        if src.flow_blocked:
            return (
                f'flow control: {src.in_flight} samples in flight (window '
                f'{src.params["window"]}), the last acknowledgement '
                f'{src.last_ack_age_s:.1f} s ago'
            )
        if src.finished and not self.done():
            return 'the source finished but the stages have not answered every sample'
        return None

    def _stage_report(self) -> str:
        """Per stage: what it received, answered and rejected (by reason)."""
        parts = [f'{self.source.get_name()}: {self.published()} drive samples published']
        model = self.nodes['energy_model']
        why = _reasons(model.counters)
        parts.append(
            f'energy_model: {model.received} received, {model.accepted} modelled, '
            f'{model.rejected} rejected{why}'
            + (f', {model.failed} failed (callback exception)' if model.failed else '')
        )
        pack = self.nodes.get('pack_sim')
        if pack is not None:
            parts.append(
                f'pack_sim: {pack.received} received, {pack.steps} answered'
                + _reasons(pack.counters)
            )
        ekf = self.nodes.get('soc_ekf')
        if ekf is not None:
            parts.append(
                f'soc_ekf: {ekf.received} measurements received, {ekf.published} estimates'
                + _reasons(ekf.counters)
            )
        return '; '.join(parts)

    def _stall_error(self, idle_s: float, what: str) -> str:
        model = self.nodes['energy_model']
        hint = ''
        src = self.source
        if src.flow_blocked and model.rejected and model.accepted < model.received:
            hint = (
                ' - samples every stage refuses are never acknowledged: a run of rejected '
                'samples as long as the flow-control window stops the source (check the input '
                "against the model's limits: README, what bad input gets)"
            )
        return (
            f'stalled: no stage made progress for {idle_s:.1f} s; {what}. '
            f'{self._stage_report()}{hint}'
        )

    def foreign_publishers(self) -> List[Tuple[str, int, int]]:
        """(topic, publishers in the graph, ours) of every topic our nodes publish on that has
        publishers which are not ours (another process on this ROS_DOMAIN_ID)."""
        ours: Dict[str, int] = {}
        for n in list(self.nodes.values()) + [self.monitor]:
            for pub in n.publishers:
                t = pub.topic_name
                if t not in _INFRA_TOPICS:
                    ours[t] = ours.get(t, 0) + 1
        out = []
        for t, k in sorted(ours.items()):
            g = self.monitor.count_publishers(t)
            if g > k:
                out.append((t, g, k))
        return out

    def foreign_error(self, found) -> str:
        t, g, k = found[0]
        more = f' (and {", ".join(x[0] for x in found[1:])})' if len(found) > 1 else ''
        return (
            f'another process publishes on {t}{more}: {g} publishers, {k} of them ours '
            f'(ROS_DOMAIN_ID={os.environ.get("ROS_DOMAIN_ID", "0")}) - {ISOLATE_HINT}'
        )

    def check_foreign_at_start(
        self, since: float, settle_s: float = FOREIGN_SETTLE_S, grace_s: float = FOREIGN_GRACE_S
    ) -> None:
        """StartupError when publishers that are not ours sit on our topics.  Called before any
        of our nodes spins (nothing of ours has answered or fed the other pipeline); the graph
        is watched without spinning until ``settle_s`` after ``since`` (our nodes' creation:
        discovering another process's endpoints takes its time), and foreign publishers seen get
        ``grace_s`` to go away (those of a process that just ended linger a moment)."""
        found = self.foreign_publishers()
        while not found and time.monotonic() < since + settle_s:
            time.sleep(0.02)
            found = self.foreign_publishers()
        deadline = time.monotonic() + grace_s
        while found and time.monotonic() < deadline:
            time.sleep(0.05)
            found = self.foreign_publishers()
        if found:
            raise StartupError(self.foreign_error(found))

    def _log_foreign_left(self, seen_s: float, at_end: bool = False) -> None:
        """A foreign publisher that sent nothing was on our topics for ``seen_s`` and left
        (``at_end``: was still there, as far as discovery knew, when the run ended - its
        departure may not have been seen yet; said all the same)."""
        self.foreign_seen.append(seen_s)
        how = 'until the end of this run' if at_end else 'and left'
        self.monitor.get_logger().warn(
            f'a publisher of another process was on our topics for {seen_s:.1f} s {how} (a '
            'second pipeline that refused to start?); none of its messages reached this run'
        )

    def _chain_nodes(self) -> list:
        return list(self.nodes.values()) + [self.monitor]

    def wire_sources(self) -> None:
        """Let every subscription of our nodes take only our own publisher's messages on its
        topic (``nodes.common.SourceCheck``); topics no node of ours publishes on (a plan or
        command from outside) and topics with two of ours stay open."""
        ours: Dict[str, list] = {}
        for n in self._chain_nodes():
            for pub in n.publishers:
                if isinstance(pub, CountedPublisher):
                    ours.setdefault(pub.topic_name, []).append(pub)
        checks = []
        for n in self._chain_nodes():
            for chk in getattr(n, 'source_checks', ()):
                pubs = ours.get(chk.topic, [])
                chk.pub = pubs[0] if len(pubs) == 1 else None
                checks.append((n.get_name(), chk))
        self._checks = checks  # (node name, check): read every iteration of the run loop

    def foreign_messages(self) -> Dict[str, Dict[str, int]]:
        """Messages our nodes dropped as not ours, by node and topic (empty: none)."""
        out: Dict[str, Dict[str, int]] = {}
        for name, chk in getattr(self, '_checks', ()):
            if chk.foreign:
                out.setdefault(name, {})[chk.topic] = chk.foreign
        return out

    def _foreign_samples(self) -> Optional[str]:
        """A message a stage dropped as not ours, or a stage that received more than our
        upstream stage published: another process publishes on our topics."""
        for name, chk in getattr(self, '_checks', ()):
            if chk.foreign:
                return (
                    f'another process publishes on {chk.topic}: {name} received '
                    f'{chk.foreign} message(s) there that this pipeline did not publish '
                    f'(dropped, none used) - {ISOLATE_HINT}'
                )
        model = self.nodes['energy_model']
        checks = [('drive_sample', model.received, self.published(), 'energy_model')]
        pack = self.nodes.get('pack_sim')
        if pack is not None and not self.replay:
            checks.append(('powertrain_state', pack.received, model.accepted, 'pack_sim'))
        ekf = self.nodes.get('soc_ekf')
        if ekf is not None:
            checks.append(('pack/battery_state', ekf.received, self.measurements(), 'soc_ekf'))
        for topic, got, sent, who in checks:
            if got > sent:
                return (
                    f'{who} received {got} messages on /{topic} but this pipeline published '
                    f'{sent}: another process publishes there - {ISOLATE_HINT}'
                )
        return None
