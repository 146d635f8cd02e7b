"""``bev route``: route plans (the CSV form of ``bev_msgs/RoutePlan``) and arrival estimates.

    bev route from-trip TRIP --segment-m 500 --out ROUTE.csv
    bev route show ROUTE.csv [--soc 0.8 [--vehicle PRESET] [--mass-kg KG] [--aux-w W]] [--json]
    bev route profile ROUTE.csv --out CYCLE.csv [--initial-speed-mps V]

``from-trip``: the plan a navigation system would give for a logged drive (a TUM trip CSV, or a
bag from ``bev import-tum``): per segment of ``--segment-m`` its length, the elevation at both
ends, the mean speed and the stops counted in it - not its speed trace (``core.route``).
``show``: the plan's summary; with ``--soc`` also the arrival estimate from that SOC on (the
preset prior: no calibration, the aux of the plan or the preset's).  ``profile``: the synthetic
speed profile the estimator drives along the plan, as a cycle CSV ``time_s,speed_mps,grade_rad``
(``bev simulate --cycle CYCLE.csv``, ``bev run --cycle CYCLE.csv``).  Bad input: one error line,
exit code 2.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
import sys

from bev_energy_model.commands import argtypes

HELP = 'route plans (CSV) from logged trips, their speed profile and the arrival estimate'


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser('route', help=HELP, description=HELP)
    sub = p.add_subparsers(dest='route_command', metavar='ROUTE_COMMAND')
    f = sub.add_parser(
        'from-trip',
        help='the plan of a logged drive: per segment length, elevations, mean speed, stops',
    )
    f.add_argument('trip', metavar='TRIP', help='TUM trip CSV, or a bag from bev import-tum')
    f.add_argument(
        '--segment-m', type=argtypes.segment_m, default=500.0, help='segment length [m] (500)'
    )
    f.add_argument('--out', required=True, metavar='ROUTE.csv', help='plan CSV to write')
    f.add_argument(
        '--from-fraction',
        type=argtypes.start_fraction,
        default=0.0,
        metavar='F',
        help='plan only the part of the drive after this fraction of its distance (0)',
    )
    f.set_defaults(func=_from_trip)
    s = sub.add_parser('show', help="a plan's summary, and with --soc the arrival estimate")
    s.add_argument('route', metavar='ROUTE.csv')
    s.add_argument(
        '--soc', type=argtypes.fraction, default=None, help='SOC now (0..1): estimate arrival'
    )
    s.add_argument('--vehicle', default='bmw_i3_2014', help='vehicle preset (bmw_i3_2014)')
    s.add_argument(
        '--mass-kg', type=argtypes.mass_kg, default=None, help="vehicle mass [kg] (preset's)"
    )
    s.add_argument(
        '--aux-w',
        type=argtypes.aux_power_w,
        default=None,
        help="aux draw ahead [W] when the plan says 'as now' (default: the preset's aux)",
    )
    s.add_argument('--json', action='store_true', help='print one JSON object')
    s.set_defaults(func=_show)
    r = sub.add_parser('profile', help='the synthetic speed profile of a plan as a cycle CSV')
    r.add_argument('route', metavar='ROUTE.csv')
    r.add_argument('--out', required=True, metavar='CYCLE.csv')
    r.add_argument(
        '--initial-speed-mps', type=argtypes.speed_mps, default=0.0, help='entry speed (0)'
    )
    r.set_defaults(func=_profile)
    p.set_defaults(func=lambda a: _no_sub(p))
    return p


def _no_sub(p) -> int:
    p.print_help()
    return 2


def _err(msg: str) -> int:
    print(f'bev route: error: {msg}', file=sys.stderr)
    return 2


def _from_trip(args) -> int:
    from bev_energy_model.commands.forecast import load_trip
    from bev_energy_model.core.forecast import checkpoint_indices
    from bev_energy_model.core.route import PlanError, plan_from_trace, write_plan_csv

    try:
        trip = load_trip(args.trip)
    except (ValueError, UnicodeDecodeError) as exc:
        return _err(str(exc).splitlines()[0] if str(exc) else type(exc).__name__)
    except OSError as exc:
        return _err(f'{exc.filename or args.trip}: {exc.strerror or exc}')
    k = 0
    if args.from_fraction > 0:
        k = checkpoint_indices(trip.distance_m, [args.from_fraction])[0]
    h0 = _start_elevation(args.trip, k)
    try:
        plan = plan_from_trace(
            trip.time_s[k:],
            trip.speed_mps[k:],
            trip.grade_rad[k:],
            args.segment_m,
            start_elevation_m=h0,
            plan_id=f'{trip.name} from {trip.distance_m[k]:.0f} m',
        )
        out = write_plan_csv(plan, args.out)
    except PlanError as exc:
        return _err(str(exc))
    except OSError as exc:
        return _err(f'{args.out}: {exc.strerror or exc}')
    print(
        f'{out}: {len(plan)} segments, {plan.length_m / 1000:.2f} km, '
        f'{plan.time_s / 60:.1f} min, {plan.stops} stops, elevation change '
        f'{plan.elevation_change_m:+.0f} m'
    )
    return 0


def _start_elevation(path, k: int) -> float:
    """The logged elevation at sample k of a TUM CSV (its GPS datum), else 0 (a bag: relative
    heights; the plan's energy uses only the differences)."""
    p = Path(path)
    if not (p.is_file() and p.suffix.lower() == '.csv'):
        return 0.0
    import numpy as np

    from bev_energy_model.core.tum import load_tum_trip

    try:
        h = np.asarray(load_tum_trip(p).elevation_m, dtype=float)
    except (ValueError, OSError):
        return 0.0
    ok = np.flatnonzero(np.isfinite(h))
    if not ok.size:
        return 0.0
    j = ok[np.searchsorted(ok, k) if np.searchsorted(ok, k) < ok.size else -1]
    return float(h[j])


def _read(path):
    from bev_energy_model.core.route import read_plan_csv

    return read_plan_csv(path)


def _show(args) -> int:
    from bev_energy_model.core.route import PlanError

    try:
        plan = _read(args.route)
    except PlanError as exc:
        return _err(str(exc))
    info = {
        'plan_id': plan.plan_id,
        'segments': len(plan),
        'length_m': plan.length_m,
        'time_s': plan.time_s,
        'mean_speed_mps': plan.length_m / plan.time_s,
        'stops': plan.stops,
        'elevation_change_m': plan.elevation_change_m,
        'aux': 'as now' if plan.aux_power_w is None else plan.aux_power_w,
    }
    if args.soc is not None:
        try:
            info['arrival'] = _estimate(args, plan)
        except PlanError as exc:
            return _err(str(exc))
        except ValueError as exc:
            return _err(str(exc).splitlines()[0])
    if args.json:
        print(json.dumps(info, indent=1, allow_nan=False))
        return 0
    print(
        f'{args.route}: {info["segments"]} segments, {plan.length_m / 1000:.2f} km, '
        f'{plan.time_s / 60:.1f} min (mean {3.6 * info["mean_speed_mps"]:.0f} km/h), '
        f'{plan.stops} stops, elevation change {plan.elevation_change_m:+.0f} m, aux '
        f'{"as now" if plan.aux_power_w is None else f"{plan.aux_power_w:.0f} W"}'
    )
    a = info.get('arrival')
    if a:
        print(
            f'from SOC {100 * args.soc:.1f} %: energy {a["energy_to_go_wh"]:.0f} Wh '
            f'[{a["energy_to_go_lower_wh"]:.0f}, {a["energy_to_go_upper_wh"]:.0f}], SOC on '
            f'arrival {100 * a["soc_at_arrival"]:.1f} % [{100 * a["soc_at_arrival_lower"]:.1f}, '
            f'{100 * a["soc_at_arrival_upper"]:.1f}] ({100 * a["confidence"]:.0f} %), '
            f'P(SOC >= {100 * a["min_soc"]:.0f} %) = {a["probability_arrival"]:.2f}, margin '
            f'{a["margin_m"] / 1000:+.1f} km ({a["status"]}; {a["calibration"]})'
        )
        if a['message']:
            print(f'  {a["message"]}')
    return 0


def _estimate(args, plan):
    from dataclasses import replace

    from bev_energy_model.core import PresetError, load_vehicle
    from bev_energy_model.core.arrival import ArrivalEstimator

    try:
        veh = load_vehicle(args.vehicle)
    except PresetError as exc:
        raise ValueError(str(exc)) from None
    if args.mass_kg is not None:
        veh = replace(veh, mass_kg=float(args.mass_kg))
    aux = veh.aux_power_w if args.aux_w is None else float(args.aux_w)
    if not (math.isfinite(aux) and aux >= 0):
        raise ValueError(f'--aux-w must be >= 0, got {args.aux_w}')
    est = ArrivalEstimator(veh)
    est.set_plan(plan, args.soc)
    r = est.estimate(0.0, args.soc, 0.0, None, aux_given_w=aux)
    out = {k: v for k, v in r.msg_fields().items()}
    out.update(status=r.status, message=r.message, calibration='preset prior')
    return out


def _profile(args) -> int:
    import numpy as np

    from bev_energy_model.core.route import PlanError, speed_profile

    try:
        plan = _read(args.route)
        pr = speed_profile(plan, args.initial_speed_mps)
    except PlanError as exc:
        return _err(str(exc))
    # a cycle CSV (the cycle player's / bev simulate's format); samples at distinct times
    keep = np.concatenate([[True], np.diff(pr.time_s) > 1e-9])
    rows = ['time_s,speed_mps,grade_rad']
    for t, v, g in zip(pr.time_s[keep], pr.speed_mps[keep], pr.grade_rad[keep]):
        rows.append(f'{t:.3f},{v:.4f},{g:.6f}')
    try:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text('\n'.join(rows) + '\n')
    except OSError as exc:
        return _err(f'{args.out}: {exc.strerror or exc}')
    print(
        f'{args.out}: {int(keep.sum())} samples, {pr.time_s[-1] / 60:.1f} min, '
        f'{pr.distance_m[-1] / 1000:.2f} km'
    )
    return 0
