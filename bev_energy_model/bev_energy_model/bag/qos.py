"""QoS profiles in the rosbag2 (Jazzy, metadata version 9) YAML form.

metadata.yaml (version 9) carries ``offered_qos_profiles`` as a YAML *sequence* of mappings with
the policies spelled as strings (``keep_last``, ``reliable``, ``volatile``, ``automatic``) and the
durations as ``{sec, nsec}``; the MCAP channel metadata ``offered_qos_profiles`` holds the same
sequence dumped to a YAML *string*.  (Up to version 8 the policies were integers and the metadata
field was a string too.)  ``RMW_DURATION_INFINITE`` is ``{sec: 9223372036, nsec: 854775807}``.

The data chain's QoS is defined here once, in this form (:func:`data_profile`): the nodes build
their rclpy profile from it (``nodes.common.data_qos``) and :class:`~.writer.BagWriter` stores it
for a topic added without offers, so the bag layer needs no rclpy.
"""

from __future__ import annotations

from typing import Any, Dict, Iterable, List

import yaml

INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all'}
_RELIABILITY = {0: 'system_default', 1: 'reliable', 2: 'best_effort', 4: 'best_available'}
_DURABILITY = {0: 'system_default', 1: 'transient_local', 2: 'volatile', 4: 'best_available'}
_LIVELINESS = {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'best_available'}

#: keep-last depth of the data topics unless a node's ``qos_depth`` says otherwise
DATA_DEPTH = 1000


def data_profile(depth: int = DATA_DEPTH) -> Dict[str, Any]:
    """The data chain's QoS (drive samples -> powertrain -> pack -> EKF) as a v9 mapping: reliable,
    keep-last ``depth``, volatile, the other policies at the rmw defaults (what a publisher with
    ``nodes.common.data_qos(depth)`` offers).  A new mapping on every call (a shared one would be
    written as YAML anchors)."""
    return {
        'history': 'keep_last',
        'depth': int(depth),
        'reliability': 'reliable',
        'durability': 'volatile',
        'deadline': dict(INFINITE),
        'lifespan': dict(INFINITE),
        'liveliness': 'system_default',
        'liveliness_lease_duration': dict(INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


def _duration(d) -> Dict[str, int]:
    if d is None:
        return dict(INFINITE)
    ns = d.nanoseconds if hasattr(d, 'nanoseconds') else int(d)
    if ns == 0 or ns >= 9223372036854775807:
        # rclpy reports "unspecified" as 0; rosbag2 writes the infinite marker for it
        return dict(INFINITE)
    sec, nsec = divmod(ns, 1_000_000_000)
    return {'sec': int(sec), 'nsec': int(nsec)}


def _policy(table, value) -> str:
    v = int(getattr(value, 'value', value))
    return table.get(v, 'unknown')


def profile_to_dict(qos) -> Dict[str, Any]:
    """rclpy QoSProfile -> the rosbag2 v9 mapping."""
    return {
        'history': _policy(_HISTORY, qos.history),
        'depth': int(qos.depth),
        'reliability': _policy(_RELIABILITY, qos.reliability),
        'durability': _policy(_DURABILITY, qos.durability),
        'deadline': _duration(qos.deadline),
        'lifespan': _duration(qos.lifespan),
        'liveliness': _policy(_LIVELINESS, qos.liveliness),
        'liveliness_lease_duration': _duration(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def rclpy_profile(profile: Dict[str, Any]):
    """A v9 mapping -> rclpy QoSProfile (the inverse of :func:`profile_to_dict`; an infinite
    duration is rclpy's "unspecified", as ``profile_to_dict`` reads it)."""
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile

    def code(table, key):
        want = profile.get(key, 'system_default')
        return next((k for k, v in table.items() if v == want), 0)  # unknown: system default

    def duration(key):
        d = profile.get(key) or INFINITE
        return None if d == INFINITE else Duration(seconds=d['sec'], nanoseconds=d['nsec'])

    q = QoSProfile(
        history=code(_HISTORY, 'history'),
        depth=int(profile.get('depth', 0)),
        reliability=code(_RELIABILITY, 'reliability'),
        durability=code(_DURABILITY, 'durability'),
        liveliness=code(_LIVELINESS, 'liveliness'),
        avoid_ros_namespace_conventions=bool(profile.get('avoid_ros_namespace_conventions')),
    )
    for key in ('deadline', 'lifespan', 'liveliness_lease_duration'):
        d = duration(key)
        if d is not None:
            setattr(q, key, d)
    return q


def dump_string(profiles: Iterable[Dict[str, Any]]) -> str:
    """The MCAP channel metadata form (a YAML string; '' for no profile)."""
    profiles = list(profiles)
    if not profiles:
        return ''
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False).rstrip('\n')


def parse(value) -> List[Dict[str, Any]]:
    """Either form (sequence or YAML string, v8 integers or v9 strings) -> list of v9 mappings."""
    if value is None or value == '':
        return []
    if isinstance(value, str):
        from bev_energy_model.core import safe_yaml

        try:  # bounded in alias expansion (it comes from a bag's metadata.yaml)
            value, _ = safe_yaml.parse(value, yaml12=False)
        except (yaml.YAMLError, safe_yaml.YamlError):
            return []
    if not isinstance(value, list):
        return []
    out = []
    for p in value:
        if not isinstance(p, dict):
            continue
        q = dict(p)
        for key, table in (
            ('history', _HISTORY),
            ('reliability', _RELIABILITY),
            ('durability', _DURABILITY),
            ('liveliness', _LIVELINESS),
        ):
            if isinstance(q.get(key), int):
                q[key] = table.get(q[key], 'unknown')
        out.append(q)
    return out


def to_rclpy(profiles: List[Dict[str, Any]], depth: int):
    """An offer for playback adapted from the recorded offers, as rosbag2 does: reliable /
    transient-local only when every recorded publisher offered it; keep-last ``depth``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.VOLATILE
    if profiles:
        if all(p.get('reliability') == 'best_effort' for p in profiles):
            rel = ReliabilityPolicy.BEST_EFFORT
        elif any(p.get('reliability') == 'best_effort' for p in profiles):
            rel = ReliabilityPolicy.BEST_EFFORT
        if all(p.get('durability') == 'transient_local' for p in profiles):
            dur = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur
    )
