"""``bev run``: the pipeline over a drive cycle, recorded to a rosbag2 MCAP bag (``--out``),
with a summary printed and written beside the bag (``<bag>/summary.json``)."""

from __future__ import annotations

import json
import math
from pathlib import Path
import sys
import time
from typing import Optional

from bev_energy_model.commands import argtypes
from bev_energy_model.pipeline import registry

# Named test conditions for the pack simulator and the EKF (node parameters)
SCENARIOS = {
    'aged': {
        'pack_sim': {
            'capacity_scale': 0.95,
            'r0_scale': 1.2,
            'voltage_noise_std_v': 0.5,
            'current_bias_a': 0.5,
            'seed': 1,
        },
        'soc_ekf_offset': -0.20,
    },
    'ideal': {'pack_sim': {}, 'soc_ekf_offset': 0.0},
}


def register(sub):
    p = sub.add_parser(
        'run',
        help='run the node pipeline over a drive cycle',
        description='Run cycle player -> energy model -> pack simulator in one '
        'process over a cycle and print a summary.',
    )
    p.add_argument('--cycle', default='udds', help='shipped cycle (udds, hwfet, us06) or CSV path')
    p.add_argument('--vehicle', default='bmw_i3_2014', help='vehicle preset name or YAML path')
    p.add_argument(
        '--repeat',
        type=argtypes.repeat_count,
        default=1,
        help='play the cycle N times back to back',
    )
    p.add_argument(
        '--rate-hz',
        type=argtypes.player_rate_hz,
        default=10.0,
        help="sample rate of the player [Hz] (0: the file's own samples)",
    )
    pace = p.add_mutually_exclusive_group()
    pace.add_argument(
        '--speed-factor', type=argtypes.speed_factor, help='pace at X times real time'
    )
    pace.add_argument(
        '--max-speed', action='store_true', help='as fast as the consumers keep up (the default)'
    )
    p.add_argument(
        '--scenario',
        choices=tuple(SCENARIOS),
        default='aged',
        help='how the simulated pack differs from the model and how far off the EKF '
        'starts (default aged: capacity -5 %%, R0 +20 %%, 0.5 V noise, 0.5 A '
        'current bias, EKF 20 SOC points low); -p overrides single values',
    )
    p.add_argument('--out', required=True, help='bag folder to record (metadata.yaml + .mcap)')
    p.add_argument('--overwrite', action='store_true', help='replace an existing bag folder')
    p.add_argument('--no-record', action='store_true', help='run without recording')
    p.add_argument(
        '-p',
        dest='params',
        action='append',
        default=[],
        metavar='NODE:PARAM:=VALUE',
        help=f'override a node parameter (nodes: {", ".join(registry.RUN_NODES)}); repeatable',
    )
    p.add_argument(
        '--state-file',
        default=None,
        metavar='PATH',
        help="the EKF's persistent state: loaded if present (it replaces the scenario's EKF "
        'start), saved at the end of a complete run; the cycle is then stamped after the saved '
        'state when that lies ahead of the clock (runs faster than real time end in the future)',
    )
    p.add_argument(
        '--route',
        default=None,
        metavar='ROUTE.csv',
        help='a route plan (bev route from-trip / the plan CSV): the arrival node publishes it '
        'latched on route_plan and its arrival estimates at 1 Hz of drive time; both recorded',
    )
    p.add_argument(
        '--timeout-s',
        type=argtypes.positive_seconds,
        default=3600.0,
        help='give up after this long [s] (a stall ends the run much earlier: see README)',
    )
    p.set_defaults(func=main)


def route_error(route) -> Optional[str]:
    """Why ``route`` cannot be used (one line), or None: read once before any work (the node
    reads it again)."""
    from bev_energy_model.core.route import PlanError, read_plan_csv

    try:
        read_plan_csv(route)
    except (PlanError, OSError, ValueError) as exc:
        text = str(exc)
        return f'--route: {text}' if str(route) in text else f'--route {route}: {text}'
    return None


def state_file_overrides(overrides, path) -> None:
    """The EKF's state-file parameters of ``bev run`` / ``bev replay --state-file`` (each run a
    new drive, saved at its end only; -p overrides single values)."""
    ekf = overrides.setdefault('soc_ekf', {})
    ekf.setdefault('state_file', str(path))
    ekf.setdefault('state_resume', 'new_drive')
    ekf.setdefault('state_save_period_s', 0.0)


def saved_stamp_s(path) -> Optional[float]:
    """The stamp a state file was saved at (None when there is none or it is unreadable: the
    EKF then says why and cold-starts)."""
    try:
        v = json.loads(Path(path).read_text())['payload']['stamp_s']
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def main(args) -> int:
    from bev_energy_model.bag.paths import OutputError, check_run_output, file_inputs
    from bev_energy_model.errors import StartupError
    from bev_energy_model.pipeline.builders import build_pipeline, pipeline_nodes
    from bev_energy_model.pipeline.overrides import (
        declared_defaults,
        parse_overrides,
        resolve_overrides,
    )
    from bev_energy_model.pipeline.runner import execute

    try:  # before any work: a bag folder of ours (or a new one), never an input, writable
        check_run_output(
            args.out,
            args.overwrite,
            not args.no_record,
            file_inputs(args.cycle, args.vehicle, *([args.route] if args.route else [])),
        )
    except OutputError as exc:
        print(f'bev run: error: {exc}', file=sys.stderr)
        return 2
    if args.route is not None:
        why = route_error(args.route)
        if why:
            print(f'bev run: error: {why}', file=sys.stderr)
            return 2
    nodes = pipeline_nodes(record=not args.no_record, route=args.route is not None)
    try:
        # the user's -p first (a name without a node reaches every node that has it), then the
        # command's defaults for what the user left open; resolved once, the builder takes them
        given = parse_overrides(args.params)
        overrides = resolve_overrides(given, nodes)
    except StartupError as exc:
        print(f'bev run: error: {exc}', file=sys.stderr)
        return 2
    player = overrides.setdefault('cycle_player', {})
    player.setdefault('cycle', args.cycle)
    player.setdefault('repeat', args.repeat)
    player.setdefault('rate_hz', args.rate_hz)
    if args.speed_factor is not None:
        player.setdefault('max_speed', False)
        player.setdefault('speed_factor', args.speed_factor)
    for node in nodes:
        if 'vehicle' in declared_defaults(node):
            overrides.setdefault(node, {}).setdefault('vehicle', args.vehicle)
    scen = SCENARIOS[args.scenario]
    for k, v in scen['pack_sim'].items():
        overrides['pack_sim'].setdefault(k, v)
    # the scenario's EKF start offset holds unless the user set the EKF's start itself
    # (`-p soc0:=X` without a node moves the truth pack and the model; the EKF starts off from it)
    if scen['soc_ekf_offset'] and 'soc0' not in given.get('soc_ekf', {}):
        try:
            from bev_energy_model.core.vehicle import PresetError, load_vehicle

            soc_truth = overrides['pack_sim'].get('soc0', -1.0)
            if soc_truth is None or soc_truth < 0:
                soc_truth = load_vehicle(overrides['pack_sim']['vehicle']).soc_initial
            overrides['soc_ekf']['soc0'] = round(
                min(1.0, max(0.0, soc_truth + scen['soc_ekf_offset'])), 6
            )
        except PresetError as exc:
            print(f'bev run: error: {exc}', file=sys.stderr)
            return 2
    if args.state_file is not None:
        if Path(args.state_file).is_dir():
            print(
                f'bev run: error: --state-file {args.state_file} is a directory (a file path is '
                'expected)',
                file=sys.stderr,
            )
            return 2
        state_file_overrides(overrides, args.state_file)
        # a run stamps its cycle from the clock; one that continues a saved state that lies
        # ahead of the clock (the previous run went faster than real time) starts right after it
        saved = saved_stamp_s(args.state_file)
        if saved is not None and saved >= time.time() and 'start_time_s' not in player:
            player['start_time_s'] = math.ceil(saved) + 1.0
    out = Path(args.out)
    code, ok, s = execute(
        lambda: build_pipeline(
            overrides,
            record=None if args.no_record else str(out),
            record_overwrite=args.overwrite,
            route=args.route,
        ),
        timeout_s=args.timeout_s,
    )
    if code and not s:
        return code
    out.mkdir(parents=True, exist_ok=True)
    (out / 'summary.json').write_text(json.dumps(s, indent=2) + '\n')
    print(format_summary(s))
    print(f'summary: {out / "summary.json"}')
    return report_end('bev run', s, ok, code)


def report_end(prog: str, s, ok, code: int = 0) -> int:
    """The error lines and the exit code after a run's summary: the error that ended it early
    (a stall, cross-talk, a timeout, an interruption), messages missing from the bag."""
    if s.get('bag_missing'):
        print(f'{prog}: error: {s["bag_missing"]} messages missing from the bag', file=sys.stderr)
        ok = False
    if s.get('error'):
        print(f'{prog}: error: {s["error"]}', file=sys.stderr)
        ok = False
    if code:
        return code
    return 0 if ok else 1


def format_summary(s) -> str:
    """The printed summary of a run or replay (``Pipeline.summary``): counts by what happened to
    each sample, resets and time-base restarts said in words, never a number without its
    meaning."""

    def f(key, fmt, unit=''):
        v = s.get(key)
        return '-' if v is None else (fmt.format(v) + unit)

    dist = f('distance_km', '{:.2f}', ' km')
    if s.get('model_resets'):
        dist += (
            f" since the model's last reset ({s.get('last_reset')}; {s['model_resets']} "
            f'reset(s), {f("distance_all_segments_km", "{:.2f}", " km")} over the run in '
            f'{len(s.get("segments", []))} segments)'
        )
    per_km = f('wh_per_km', '{:.1f}', ' Wh/km') if s.get('wh_per_km') is not None else None
    if per_km is None:
        per_km = '- (no distance)'
    why = s.get('samples_rejected_by_reason') or {}
    why = f' ({", ".join(f"{k}: {v}" for k, v in why.items())})' if why else ''
    lines = [
        f'cycle {s.get("cycle")}: {dist} in {f("sim_time_s", "{:.0f}", " s")} of driving',
        f'consumption      {per_km}  ({f("battery_energy_wh", "{:.0f}", " Wh")} at the battery)',
        f'SOC model        {f("soc_model_start", "{:.4f}")} -> {f("soc_model_end", "{:.4f}")}',
        f'SOC truth pack   {f("soc_truth_start", "{:.4f}")} -> {f("soc_truth_end", "{:.4f}")}',
        f'samples          {s.get("samples_published")} published = '
        f'{s.get("powertrain_states")} modelled + {s.get("rejected_by_model")} rejected{why} + '
        f'{s.get("samples_failed", 0)} failed + {s.get("lost_samples")} '
        + ('not received (the run stopped early)' if s.get('error') else 'lost in transport')
        + f'; {s.get("pack_samples")} through the pack',
        f'real-time factor {f("real_time_factor", "{:.0f}", "x")} '
        f'({f("wall_time_s", "{:.2f}", " s")} wall)',
    ]
    if s.get('foreign_samples'):
        lines.append(
            f'foreign samples  {s["foreign_samples"]} drive samples not published by this run'
        )
    if s.get('time_base_restarts'):
        tb = ', '.join(f'{k} {v}' for k, v in s['time_base_restarts'].items())
        last = s.get('last_time_base_restart')
        lines.append(
            f'time base        restarted ({tb})'
            + (f'; model: {last}, the gap not integrated' if last else '')
        )
    if s.get('stage_resets'):
        lines.append(
            'resets           '
            + ', '.join(f'{k} {v} (~/reset)' for k, v in s['stage_resets'].items())
        )
    if 'soc_ekf_end' in s:
        prior = (s.get('parameters') or {}).get('soc_ekf', {}).get('soc0')
        prior = f'prior {prior:.4f}, ' if isinstance(prior, (int, float)) and prior >= 0 else ''
        lines.insert(
            4,
            f'SOC EKF          {f("soc_ekf_start", "{:.4f}")} -> {f("soc_ekf_end", "{:.4f}")} '
            f'({prior}3 sigma {f("soc_ekf_end_3sigma", "{:.4f}")}, '
            f'{s.get("ekf_rejected_measurements")} measurements rejected)',
        )
    if 'range_km' in s:
        lines.insert(
            5,
            f'remaining range  {f("range_km", "{:.0f}", " km")} '
            f'[{f("range_lower_km", "{:.0f}")}, {f("range_upper_km", "{:.0f}")}] km '
            f'at {f("range_consumption_wh_per_km", "{:.0f}", " Wh/km")}',
        )
    if 'ekf_state_file' in s:
        saved = s.get('ekf_state_saved_stamp_s')
        lines.append(
            f'EKF state file   {s["ekf_state_file"]}: {s.get("ekf_state_status")}; '
            + (f'saved at stamp {saved:.3f}' if saved is not None else 'not saved')
        )
    if s.get('ekf_events'):
        lines.append(
            'EKF events       '
            + ', '.join(f'{k.replace("_", " ")} {v}' for k, v in s['ekf_events'].items())
        )
    arr = s.get('arrival')
    if arr:
        lines.append(
            f'arrival          {arr["status"]} ({arr["plan_id"] or "plan"}): '
            f'{arr["distance_to_go_m"] / 1000:.2f} km to go, SOC on arrival '
            f'{arr["soc_at_arrival"]:.4f} [{arr["soc_at_arrival_lower"]:.4f}, '
            f'{arr["soc_at_arrival_upper"]:.4f}], P(>= {arr["min_soc"]:.2f}) '
            f'{arr["probability_arrival"]:.3f}, {arr["estimates"]} estimates'
        )
    if 'bag' in s:
        lines.append(
            f'bag              {s["bag"]}: {s["bag_messages"]} messages, '
            f'{s["bag_missing"]} missing, {s["bag_sequence_gaps"]} sequence gaps '
            f'not explained by rejected samples'
        )
    return '\n'.join(lines)
