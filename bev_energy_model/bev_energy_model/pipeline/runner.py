"""runner: the chain's nodes on one executor, run until every sample has gone through.

:class:`Monitor` counts what each stage published and keeps what the summary needs;
:class:`Pipeline` runs the executor until the source has published its last sample and every stage
has processed it (:meth:`Pipeline.run_until_done`), then reports (:meth:`Pipeline.summary`); the
summary counts messages per stage, so a lost sample shows.  :func:`execute` wraps one run in
rclpy init / shutdown with the commands' exit codes.  The builders (``builders.py``) create the
nodes; the end condition reads only the nodes' public progress (``received`` / ``published`` /
``rejected`` / ``published_by_topic``, the recorder's ``stats()``).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Any, Callable, Dict, List, Optional, Tuple

import rclpy
from rclpy.node import Node

from bev_energy_model.nodes.common import StartupError, data_qos, latched_qos, stamp_to_s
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


class Monitor(Node):
    """Counts what each stage published and keeps what the summary needs (first and last
    powertrain state, pack truth and SOC estimate, the last totals and range, the source's
    latched status on ``status_topic``)."""

    def __init__(
        self, qos_depth: int = 10000, status_topic: str = 'cycle_player/status', **kwargs
    ):
        super().__init__('pipeline_monitor', **kwargs)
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
        self.create_subscription(PowertrainState, 'powertrain_state', self._on_state, qos)
        self.create_subscription(PackTruth, 'pack/truth', self._on_truth, qos)
        self.create_subscription(EnergyTotals, 'energy_totals', self._on_totals, qos)
        self.create_subscription(CycleStatus, status_topic, self._on_status, latched_qos())
        self.create_subscription(SocEstimate, 'soc_estimate', self._on_estimate, qos)
        self.create_subscription(RangeEstimate, 'range_estimate', self._on_range, qos)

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
class Pipeline:
    """The chain's nodes on one executor and the monitor that counts what each stage made.
    ``nodes`` by their registry names; the recorder (if any) is polled, not on the executor."""

    nodes: Dict[str, Node]
    monitor: Monitor
    executor: Any
    with_pack: bool = True
    with_ekf: bool = True
    wall_s: float = 0.0
    replay: bool = False

    def done(self) -> bool:
        """The source finished and every stage has answered every sample it was given."""
        st = self.monitor.status
        if st is None or st.state != CycleStatus.STATE_FINISHED:
            return False
        if self.replay:
            # samples_* of the bag player count measurements; the model answers drive samples
            drives = self.nodes['bag_player'].published_by_topic.get('/drive_sample', 0)
            if self.monitor.states < drives - self.rejected():
                return False
            measurements = st.samples_published
        else:
            drives = st.samples_published
            if self.monitor.states < st.samples_total - self.rejected():
                return False
            if self.with_pack and self.monitor.truths < self.monitor.states:
                return False
            measurements = self.monitor.truths
        # the EKF has handled (estimated from, or rejected) every measurement, and the monitor has
        # seen every estimate it published
        ekf = self.nodes.get('soc_ekf')
        if not self.with_ekf:
            return True
        if ekf.received < measurements or self.monitor.estimates < ekf.published:
            return False
        return self._ranges_done(ekf) and self._arrival_done(ekf, drives)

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

    def run_until_done(self, timeout_s: float = 3600.0) -> bool:
        t0 = time.monotonic()
        drained: Optional[float] = None
        rec = self.nodes.get('recorder')
        last_drain = 0.0
        try:
            while self.executor.context.ok():
                now = time.monotonic()
                if rec is not None and now - last_drain >= RECORDER_POLL_S:
                    rec.drain()
                    last_drain = now
                if now - t0 > timeout_s:
                    return False
                if self.done():
                    # give the recorder up to 5 s to have everything; what it lacks then is
                    # reported as missing from the bag, not waited for forever
                    drained = drained or now
                    if self._recorded_all() or now - drained > 5.0:
                        break
                self.executor.spin_once(timeout_sec=0.05)
        finally:
            self.wall_s = time.monotonic() - t0
        if rec is not None:
            rec.drain()
            rec.close()
        done = self.done()
        if done:  # the end of the input: e.g. the EKF saves its state file
            for n in self.nodes.values():
                end = getattr(n, 'end_of_input', None)
                if end is not None:
                    end()
        return done

    def expected_in_bag(self) -> Dict[str, int]:
        """Messages of each per-sample topic the chain published, as the monitor counted them
        (or, for topics it does not subscribe to, as they follow one-to-one from those)."""
        m = self.monitor
        if self.replay:
            want = dict(self.nodes['bag_player'].published_by_topic)
        else:
            want = {'/drive_sample': m.status.samples_published if m.status else 0}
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

    def summary(self) -> Dict[str, Any]:
        m = self.monitor
        st = m.status
        tot = m.last_totals
        out: Dict[str, Any] = {
            'cycle': st.cycle if st else None,
            'replay': self.replay,
            'samples_published': st.samples_published if st else 0,
            'powertrain_states': m.states,
            'pack_samples': m.truths,
            'rejected_by_model': self.rejected(),
            'lost_samples': (st.samples_published - m.states - self.rejected()) if st else None,
            'wall_time_s': self.wall_s,
        }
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
            out['bag_sequence_gaps'] = st['lost']
        if m.first_state is not None:
            sim_s = stamp_to_s(m.last_state.header.stamp) - stamp_to_s(m.first_state.header.stamp)
            out['sim_time_s'] = sim_s
            out['real_time_factor'] = sim_s / self.wall_s if self.wall_s > 0 else math.inf
            out['soc_model_start'] = m.first_state.soc
            out['soc_model_end'] = m.last_state.soc
        if tot is not None:
            out['distance_km'] = tot.distance_m / 1000.0
            out['battery_energy_wh'] = tot.battery_energy_wh
            out['wh_per_km'] = tot.consumption_wh_per_km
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
    built (StartupError), 130 on Ctrl-C, else 0 with ``finished`` telling whether it ran to the
    end within ``timeout_s``."""
    rclpy.init(args=args if args is not None else [])
    pipe = None
    try:
        try:
            pipe = build()
        except StartupError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 2, None, {}
        ok = pipe.run_until_done(timeout_s=timeout_s)
        return 0, ok, pipe.summary()
    except KeyboardInterrupt:
        return 130, None, {}
    finally:
        if pipe is not None:
            pipe.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
