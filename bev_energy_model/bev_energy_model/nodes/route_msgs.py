"""bev_msgs/RoutePlan <-> core.route.RoutePlan (what the message cannot express is a
:class:`~bev_energy_model.core.route.PlanError`)."""

from __future__ import annotations

import math

from bev_energy_model.core.route import PlanError, RoutePlan, RouteSegment
from bev_energy_model.nodes.common import s_to_stamp
from bev_msgs.msg import RoutePlan as RoutePlanMsg
from bev_msgs.msg import RouteSegment as RouteSegmentMsg


def plan_from_msg(msg) -> RoutePlan:
    """bev_msgs/RoutePlan -> core RoutePlan (:class:`PlanError` for what it cannot express)."""
    segs = []
    for i, s in enumerate(msg.segments):
        e0, e1 = (s.start_elevation_m, s.end_elevation_m) if s.has_elevation else (math.nan,) * 2
        if s.has_elevation and not (math.isfinite(e0) and math.isfinite(e1)):
            raise PlanError(f'segment {i}: has_elevation with a non-finite elevation')
        segs.append(
            RouteSegment(
                length_m=float(s.length_m),
                speed_mps=float(s.speed_mps),
                start_elevation_m=float(e0),
                end_elevation_m=float(e1),
                grade_rad=float(s.grade_rad),
                stops=int(s.stops),
            )
        )
    if msg.aux_mode == RoutePlanMsg.AUX_AS_NOW:
        aux = None
    elif msg.aux_mode == RoutePlanMsg.AUX_GIVEN:
        aux = float(msg.aux_power_w)
        if not math.isfinite(aux):
            raise PlanError(f'aux_power_w {aux!r} is not finite (aux_mode AUX_GIVEN)')
    else:
        raise PlanError(f'aux_mode {msg.aux_mode} is not AUX_AS_NOW (0) or AUX_GIVEN (1)')
    if msg.origin == RoutePlanMsg.ORIGIN_AT_STAMP:
        start = None
    elif msg.origin == RoutePlanMsg.ORIGIN_DISTANCE:
        start = float(msg.start_distance_m)
    else:
        raise PlanError(f'origin {msg.origin} is not ORIGIN_AT_STAMP (0) or ORIGIN_DISTANCE (1)')
    sd = float(msg.stop_duration_s)
    m = float(msg.min_arrival_soc)
    plan = RoutePlan(
        tuple(segs),
        stop_duration_s=None if (math.isfinite(sd) and sd < 0) else sd,
        aux_power_w=aux,
        min_arrival_soc=None if (math.isfinite(m) and m < 0) else m,
        start_distance_m=start,
        plan_id=str(msg.plan_id),
    )
    return plan.check()


def plan_to_msg(plan: RoutePlan, stamp_s: float = 0.0):
    """core RoutePlan -> bev_msgs/RoutePlan (stamped ``stamp_s``; 0 = when received)."""
    msg = RoutePlanMsg()
    msg.header.stamp = s_to_stamp(stamp_s)
    msg.plan_id = plan.plan_id
    for s in plan.segments:
        m = RouteSegmentMsg(length_m=float(s.length_m), speed_mps=float(s.speed_mps))
        m.stops = int(s.stops)
        if s.has_elevation:
            m.has_elevation = True
            m.start_elevation_m = float(s.start_elevation_m)
            m.end_elevation_m = float(s.end_elevation_m)
        else:
            m.grade_rad = float(s.grade_rad)
        msg.segments.append(m)
    if plan.start_distance_m is None:
        msg.origin = RoutePlanMsg.ORIGIN_AT_STAMP
    else:
        msg.origin = RoutePlanMsg.ORIGIN_DISTANCE
        msg.start_distance_m = float(plan.start_distance_m)
    msg.stop_duration_s = -1.0 if plan.stop_duration_s is None else float(plan.stop_duration_s)
    if plan.aux_power_w is None:
        msg.aux_mode = RoutePlanMsg.AUX_AS_NOW
    else:
        msg.aux_mode = RoutePlanMsg.AUX_GIVEN
        msg.aux_power_w = float(plan.aux_power_w)
    msg.min_arrival_soc = -1.0 if plan.min_arrival_soc is None else float(plan.min_arrival_soc)
    return msg
