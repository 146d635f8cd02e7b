"""The inputs of ``bev fleet``: which drives, and one drive decoded into plain arrays.

An INPUT is a TUM trip file (``*.csv``; ``Overview.csv`` is the data set's index, not a trip), a
bag (a folder with ``metadata.yaml`` or ``*.mcap`` files, or one ``.mcap`` file), a folder of
them (searched recursively; a bag folder is one drive) or a glob.  A path that does not exist is
still a drive: its row says so.

Decoding (:func:`load_drive`) gives what a replay would feed the nodes:

* a bag: ``drive_sample`` and the measured pack (``pack/battery_state`` or ``battery/state``,
  as bev replay picks it), fed in stamp order (a drive sample first at equal stamps: for an
  imported trip that is the bag's log order; a ``bev run`` bag's log order is the order its
  recorder received them, the drive samples up to a flow-control window ahead of the
  measurements, which a replay's executor does not reproduce either - the stages' results do
  not depend on the order within ``measurement_wait_s`` / ``calibration_delay_s``, a test
  compares with bev replay on both kinds), read from the CDR bytes (bag.cdr; the
  BatteryState values are float32, as the messages carry them); the reference SOC from
  ``reference/bms_soc`` (a TUM import) or ``pack/truth`` (a ``bev run`` bag);
* a trip file: what ``bev import-tum`` would write into the bag (bag.tum_import.trip_streams),
  in the order it writes it.
"""

from __future__ import annotations

import glob
import math
import os
from pathlib import Path
from typing import List, Tuple

import numpy as np

from ..core.chain.offline import DriveInput

#: the measurement topics bev replay uses, in its order of preference (pipeline.registry)
MEASUREMENT_TOPICS = ('/pack/battery_state', '/battery/state')


def _is_bag_dir(p: Path) -> bool:
    """A rosbag2 folder (metadata.yaml); a folder of bare .mcap files is a folder of drives."""
    return p.is_dir() and (p / 'metadata.yaml').is_file()


def expand_inputs(items: List[str]) -> List[Tuple[str, str]]:
    """[(name, path)] of the drives the INPUT items name (see the module doc), in the order
    given (a folder's drives sorted); a name is the trip's stem or the bag's folder name."""
    out: List[Tuple[str, str]] = []
    for item in items:
        paths = [item]
        if any(c in item for c in '*?[') and not Path(item).exists():
            paths = sorted(glob.glob(item, recursive=True)) or [item]
        for path in paths:
            p = Path(path)
            if p.is_dir() and not _is_bag_dir(p):
                for root, dirs, files in os.walk(p):
                    dirs.sort()
                    r = Path(root)
                    if _is_bag_dir(r) and r != p:
                        out.append((r.name, str(r)))
                        dirs.clear()
                        continue
                    for f in sorted(files):
                        q = r / f
                        if _is_trip_file(q) or q.suffix == '.mcap':
                            out.append((q.stem, str(q)))
            elif _is_bag_dir(p):
                out.append((p.name, str(p)))
            else:
                out.append((p.stem if p.suffix in ('.csv', '.mcap') else p.name, str(p)))
    return out


def _is_trip_file(p: Path) -> bool:
    return p.suffix.lower() == '.csv' and p.name.lower() != 'overview.csv'


def unique_names(drives: List[Tuple[str, str]]) -> List[Tuple[str, str]]:
    """The same drive named twice is one drive; two drives of the same name get their parent
    folder's name in front (``B/Trip1``), so every row has its own name."""
    seen = {}
    out = []
    for name, path in drives:
        key = os.path.realpath(path)
        if key in seen:
            continue
        seen[key] = name
        out.append((name, path))
    names = [n for n, _ in out]
    fixed = []
    for name, path in out:
        if names.count(name) > 1:
            name = f'{Path(path).resolve().parent.name}/{name}'
        fixed.append((name, path))
    return fixed


# --- one drive ------------------------------------------------------------------------------
def load_drive(path: str) -> Tuple[DriveInput, dict]:
    """A drive decoded (see the module doc) and what is known of it: {'kind': 'bag' | 'trip',
    'soc_ref': the first reference SOC (the model's soc0 in a replay of a real trip) or None,
    'summary_dir': the folder whose summary.json holds the recorded parameters}.  ValueError
    with a one-line message for an input that cannot be used."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f'{path}: no such file or folder')
    if p.is_file() and p.suffix.lower() == '.csv':
        return _load_trip(p)
    return _load_bag(p)


def _load_bag(p: Path) -> Tuple[DriveInput, dict]:
    from ..bag import cdr
    from ..bag.reader import BagError, BagReader

    try:
        reader = BagReader(p)
    except BagError as exc:
        raise ValueError(_with_repair(str(exc), p)) from None
    try:
        names = {'/' + n.lstrip('/'): n for n in reader.topics}
        if '/drive_sample' not in names:
            raise ValueError(
                f'{p}: no /drive_sample topic (has {", ".join(sorted(names)) or "none"})'
            )
        for full, typ in (('/drive_sample', 'bev_msgs/msg/DriveSample'),):
            if reader.topics[names[full]].type != typ:
                raise ValueError(f'{p}: {full} is {reader.topics[names[full]].type}, not {typ}')
        meas = next((t for t in MEASUREMENT_TOPICS if t in names), None)
        if meas is not None and reader.topics[names[meas]].type != 'sensor_msgs/msg/BatteryState':
            raise ValueError(f'{p}: {meas} is not sensor_msgs/msg/BatteryState')
        ref_topic, ref_kind = None, None
        if '/reference/bms_soc' in names:
            ref_topic, ref_kind = names['/reference/bms_soc'], 'bms'
        elif '/pack/truth' in names:
            ref_topic, ref_kind = names['/pack/truth'], 'truth'
        wanted = {names['/drive_sample']: 0}
        if meas is not None:
            wanted[names[meas]] = 1
        if ref_topic is not None:
            wanted[ref_topic] = 2
        d_t, d_v, d_g, d_a, d_amb = [], [], [], [], []
        m_t, m_v, m_i, m_temp = [], [], [], []
        r_t, r_s = [], []
        nan = math.nan
        ds, bs = cdr.drive_sample_fields, cdr.battery_state_fields
        try:
            for m in reader.messages(topics=list(wanted)):
                k = wanted[m.topic]
                if k == 0:
                    ns, v, g, has_aux, aux, has_amb, amb = ds(m.data)
                    d_t.append(ns)
                    d_v.append(v)
                    d_g.append(g)
                    d_a.append(aux if has_aux else nan)
                    d_amb.append(amb if has_amb else nan)
                elif k == 1:
                    ns, v, temp, cur, _pct = bs(m.data)
                    m_t.append(ns)
                    m_v.append(v)
                    m_i.append(-cur)  # BatteryState: negative while discharging
                    m_temp.append(temp)
                elif ref_kind == 'bms':
                    ns, _v, _temp, _cur, pct = bs(m.data)
                    if math.isfinite(pct):
                        r_t.append(ns)
                        r_s.append(pct)
                else:
                    ns, soc = cdr.pack_truth_soc(m.data)
                    r_t.append(ns)
                    r_s.append(soc)
        except BagError as exc:
            raise ValueError(_with_repair(str(exc), p)) from None
        except (IndexError, ValueError, OverflowError) as exc:  # struct.error is a ValueError
            raise ValueError(f'{p}: a message does not decode ({exc})') from None
    finally:
        reader.close()
    drive = DriveInput(
        drive_t=_stamps_s(d_t),
        speed_mps=np.asarray(d_v, float),
        grade_rad=np.asarray(d_g, float),
        aux_w=np.asarray(d_a, float),
        meas_t=_stamps_s(m_t),
        voltage_v=np.asarray(m_v, float),
        current_a=np.asarray(m_i, float),
        temperature_c=np.asarray(m_temp, float),
        ref_t=_stamps_s(r_t),
        ref_soc=np.asarray(r_s, float),
        ambient_c=np.asarray(d_amb, float),
    )
    if not len(drive.drive_t):
        raise ValueError(f'{p}: no drive samples')
    soc_ref = float(r_s[0]) if (ref_kind == 'bms' and r_s) else None
    summary_dir = p if p.is_dir() else p.parent
    return drive, {'kind': 'bag', 'soc_ref': soc_ref, 'summary_dir': str(summary_dir)}


def _with_repair(text: str, p: Path) -> str:
    """A bag error with the way out where there is one (a truncated or corrupt file)."""
    low = text.lower()
    if any(w in low for w in ('truncated', 'corrupt', 'repair', 'not an mcap', 'summary')):
        if 'bev bag repair' not in text:
            text += f' (try: bev bag repair {p})'
    return text


def _stamps_s(ns: List[int]) -> np.ndarray:
    """Stamps [ns] -> seconds as the nodes compute them (sec + nanosec * 1e-9)."""
    a = np.asarray(ns, np.int64)
    return (a // 1_000_000_000).astype(float) + (a % 1_000_000_000).astype(float) * 1e-9


def _load_trip(p: Path) -> Tuple[DriveInput, dict]:
    from ..bag.tum_import import trip_streams

    try:
        s = trip_streams(p)
    except OSError as exc:
        raise ValueError(f'{p}: {exc.strerror or exc}') from None
    drive_ok, pack_ok = s['drive_ok'], s['pack_ok']
    # import-tum writes, per row, the drive sample, then the measurement
    order = np.stack([np.where(drive_ok, 0, -1), np.where(pack_ok, 1, -1)], axis=1).ravel()
    order = order[order >= 0].astype(np.int8)
    t = _stamps_s(s['stamp_ns'].tolist())
    f32 = np.float32
    soc_ok = s['soc_ok']
    drive = DriveInput(
        drive_t=t[drive_ok],
        speed_mps=s['speed_mps'][drive_ok],
        grade_rad=s['grade_rad'][drive_ok],
        aux_w=np.where(s['has_aux'], s['aux_w'], np.nan)[drive_ok],
        meas_t=t[pack_ok],
        voltage_v=s['voltage_v'][pack_ok].astype(f32).astype(float),
        # BatteryState carries -I as float32; the nodes negate it back
        current_a=-((-s['current_a'][pack_ok]).astype(f32).astype(float)),
        temperature_c=s['battery_temp_c'][pack_ok].astype(f32).astype(float),
        ref_t=t[soc_ok],
        ref_soc=s['bms_soc'][soc_ok].astype(f32).astype(float),
        order=order,
        ambient_c=s['ambient_c'][drive_ok],
    )
    soc_ref = float(drive.ref_soc[0]) if len(drive.ref_soc) else None
    return drive, {'kind': 'trip', 'soc_ref': soc_ref, 'summary_dir': None}
