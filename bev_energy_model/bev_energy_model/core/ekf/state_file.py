"""Persistent SOC-filter state: saved atomically, loaded with every check (no ROS).

What a file holds (:meth:`SocEkf.export_state`): the state vector ``x`` (SOC, v1, R0 and capacity
scales, v2, hysteresis, model error - whichever the configuration has, named in
``state_names``), its covariance ``P``, the stamp it belongs to (seconds, the stamps of the
filter's input: epoch time for a car or an imported TUM trip), the battery temperature, the
counters, the vehicle (preset name + a fingerprint of the battery tables the filter uses) and the
configuration's fingerprint.

File format (JSON, UTF-8)::

    {"format": "bev_energy_model/soc_ekf_state", "schema_version": 1,
     "saved_unix_s": <wall clock>, "payload": {...}, "sha256": <hex of the canonical payload>}

:func:`save_state` writes a temporary file in the same directory, flushes and fsyncs it, renames
it over the target (atomic on POSIX) and fsyncs the directory: a crash leaves the old file or the
new one, never a mix.  :func:`load_state` never raises for a bad file: it returns a
:class:`StateLoad` whose ``reason`` says why it was refused - missing, unreadable, truncated,
corrupt (not JSON / checksum mismatch / malformed content), a future schema, another vehicle, a
changed battery model or state layout - and the caller cold-starts.  A *future-dated* file (saved
at a stamp after the first sample's, beyond ``EkfConfig.future_tolerance_s``) is refused by
:meth:`SocEkf.resume`, which is where the first stamp is known; a smaller negative rest (two TUM
trips overlap in time) counts as zero and is reported.  A different configuration fingerprint
with the same state layout is accepted with a note (the noise settings changed, the state is
still the pack's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
import hashlib
import json
import math
import os
from pathlib import Path
import tempfile
import time
from typing import Dict, List, Optional, Union

from ..vehicle import VehicleParams

__all__ = [
    'STATE_FORMAT',
    'STATE_SCHEMA_VERSION',
    'StateLoad',
    'save_state',
    'load_state',
    'check_state',
    'vehicle_fingerprint',
]

STATE_FORMAT = 'bev_energy_model/soc_ekf_state'
STATE_SCHEMA_VERSION = 1

PathLike = Union[str, 'os.PathLike[str]']

_PAYLOAD_KEYS = {
    'stamp_s': (int, float),
    'vehicle': str,
    'vehicle_fingerprint': str,
    'config_fingerprint': str,
    'state_names': list,
    'x': list,
    'P': list,
    'update_count': int,
    'rejected_count': int,
    'reinit_count': int,
}


def vehicle_fingerprint(vehicle: VehicleParams) -> str:
    """sha256 of the battery data the filter uses (capacity, OCV and R0 tables, RC branch)."""
    data = {
        'capacity_ah': vehicle.capacity_ah,
        'ocv': [list(vehicle.ocv_soc), list(vehicle.ocv_v)],
        'r_dchg': [list(vehicle.r_dchg_soc), list(vehicle.r_dchg_ohm)],
        'r_chg': [list(vehicle.r_chg_soc), list(vehicle.r_chg_ohm)],
        'rc': [vehicle.rc_r1_ohm, vehicle.rc_tau_s],
    }
    txt = json.dumps(data, sort_keys=True, separators=(',', ':'))
    return hashlib.sha256(txt.encode()).hexdigest()


def _canonical(payload: Dict[str, object]) -> bytes:
    return json.dumps(payload, sort_keys=True, separators=(',', ':'), allow_nan=False).encode()


def save_state(path: PathLike, payload: Dict[str, object]) -> Path:
    """Write ``payload`` (from :meth:`SocEkf.export_state`) to ``path`` atomically (temp file +
    fsync + rename + directory fsync).  Raises OSError on I/O failure (the old file, if any, is
    then untouched) and ValueError for a non-finite number in the payload."""
    p = Path(path)
    body = _canonical(payload)  # ValueError on NaN/inf: never write a state we could not load
    doc = {
        'format': STATE_FORMAT,
        'schema_version': STATE_SCHEMA_VERSION,
        'saved_unix_s': time.time(),
        'payload': payload,
        'sha256': hashlib.sha256(body).hexdigest(),
    }
    text = json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + '\n'
    d = p.parent if str(p.parent) else Path('.')
    d.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{p.name}.', suffix='.tmp', dir=str(d))
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    try:  # make the rename itself durable
        dfd = os.open(str(d), os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:  # pragma: no cover - e.g. a file system without directory fsync
        pass
    return p


@dataclass
class StateLoad:
    """Result of :func:`load_state`: ``ok`` and the ``state`` payload, or the ``reason``."""

    ok: bool
    reason: str
    state: Optional[Dict[str, object]] = None
    notes: List[str] = field(default_factory=list)
    saved_unix_s: Optional[float] = None

    def __bool__(self) -> bool:
        return self.ok


def _is_num(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def check_state(state: Dict[str, object], ekf) -> str:
    """'' if ``state`` can continue ``ekf`` (a :class:`SocEkf`), else why not: malformed
    content, another vehicle, a changed battery model or state layout, values out of range, a
    covariance that is not symmetric positive definite."""
    if not isinstance(state, dict):
        return 'corrupt: the payload is not an object'
    for k, typ in _PAYLOAD_KEYS.items():
        if k not in state:
            return f"corrupt: key '{k}' missing"
        if not isinstance(state[k], typ) or isinstance(state[k], bool):
            return f"corrupt: key '{k}' has the wrong type"
    if not _is_num(state['stamp_s']):
        return 'corrupt: stamp_s is not a finite number'
    veh = ekf.vehicle
    if state['vehicle'] != veh.name:
        return (
            f"state file belongs to another vehicle ('{state['vehicle']}', this filter runs "
            f"'{veh.name}')"
        )
    if state['vehicle_fingerprint'] != vehicle_fingerprint(veh):
        return f"battery model of '{veh.name}' changed since the state was saved (tables differ)"
    names = list(ekf.state_names)
    if state['state_names'] != names:
        return (
            f'state layout differs: file {state["state_names"]}, filter {names} '
            '(configuration changed)'
        )
    n = len(names)
    x = state['x']
    P = state['P']
    if len(x) != n or not all(_is_num(v) for v in x):
        return f'corrupt: x must be {n} finite numbers'
    if len(P) != n or any(
        not isinstance(r, list) or len(r) != n or not all(_is_num(v) for v in r) for r in P
    ):
        return f'corrupt: P must be {n}x{n} finite numbers'
    for i in range(n):
        for j in range(i + 1, n):
            a, b = P[i][j], P[j][i]
            if abs(a - b) > 1e-9 * max(1.0, abs(a), abs(b)):
                return 'corrupt: P is not symmetric'
    import numpy as np

    try:
        np.linalg.cholesky(np.asarray(P, dtype=float))
    except np.linalg.LinAlgError:
        return 'corrupt: P is not positive definite'
    cfg = ekf.cfg
    ix = {k: i for i, k in enumerate(names)}
    checks = [('soc', cfg.soc_min, cfg.soc_max)]
    if 's' in ix:
        checks.append(('s', cfg.r0_scale_min, cfg.r0_scale_max))
    if 'c' in ix:
        checks.append(('c', cfg.capacity_scale_min, cfg.capacity_scale_max))
    if 'h' in ix:
        checks.append(('h', -1.0, 1.0))
    for k, lo, hi in checks:
        if not lo <= x[ix[k]] <= hi:
            return f'corrupt: {k} = {x[ix[k]]!r} outside [{lo}, {hi}]'
    for k in ('v1', 'v2', 'b'):
        if k in ix and abs(x[ix[k]]) > 1e3:
            return f'corrupt: {k} = {x[ix[k]]!r} V is absurd'
    t = state.get('temperature_c')
    if t is not None and not _is_num(t):
        return 'corrupt: temperature_c is not a finite number'
    return ''


def load_state(path: PathLike, ekf) -> StateLoad:
    """Read and check a state file for ``ekf`` (:class:`SocEkf`).  Never raises for a bad file;
    the ``reason`` of a refusal is meant for a warning (the caller then cold-starts)."""
    p = Path(path)
    if not p.exists():
        return StateLoad(False, f'{p}: no state file (first start)')
    try:
        raw = p.read_bytes()
    except OSError as exc:
        return StateLoad(False, f'{p}: cannot read the state file: {exc}')
    if not raw.strip():
        return StateLoad(False, f'{p}: state file is empty (truncated)')
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError:
        return StateLoad(False, f'{p}: state file is corrupt (not UTF-8 text)')
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        stripped = text.rstrip()
        truncated = exc.pos >= len(stripped) - 1 or not stripped.endswith('}')
        what = 'truncated (incomplete JSON)' if truncated else 'corrupt (not JSON)'
        return StateLoad(False, f'{p}: state file is {what}: {exc.msg} at byte {exc.pos}')
    if not isinstance(doc, dict) or doc.get('format') != STATE_FORMAT:
        return StateLoad(False, f'{p}: not a {STATE_FORMAT} file')
    ver = doc.get('schema_version')
    if not isinstance(ver, int) or isinstance(ver, bool):
        return StateLoad(False, f'{p}: state file is corrupt (no schema version)')
    if ver > STATE_SCHEMA_VERSION:
        return StateLoad(
            False,
            f'{p}: state file has schema version {ver}, newer than this software reads '
            f'({STATE_SCHEMA_VERSION})',
        )
    if ver < 1:
        return StateLoad(False, f'{p}: state file has an unknown schema version {ver}')
    payload = doc.get('payload')
    digest = doc.get('sha256')
    if not isinstance(payload, dict) or not isinstance(digest, str):
        return StateLoad(False, f'{p}: state file is corrupt (payload or checksum missing)')
    try:
        body = _canonical(payload)
    except ValueError:
        return StateLoad(False, f'{p}: state file is corrupt (non-finite number)')
    if hashlib.sha256(body).hexdigest() != digest:
        return StateLoad(False, f'{p}: state file is corrupt (checksum mismatch)')
    problem = check_state(payload, ekf)
    if problem:
        return StateLoad(False, f'{p}: {problem}')
    notes = []
    if payload['config_fingerprint'] != ekf.cfg.fingerprint():
        notes.append('EKF settings differ from those the state was saved with (same layout)')
    saved = doc.get('saved_unix_s')
    return StateLoad(
        True,
        f'{p}: state of {payload["vehicle"]} at stamp {payload["stamp_s"]:.3f}',
        payload,
        notes,
        float(saved) if _is_num(saved) else None,
    )
