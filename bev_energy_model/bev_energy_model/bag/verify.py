"""verify: does a bag topic hold what its consumer expects?  Checked before a replay starts.

:func:`verify_topic` checks one topic of a :class:`~.reader.BagReader` against the type a
consumer needs (the energy model's ``bev_msgs/msg/DriveSample``, the EKF's
``sensor_msgs/msg/BatteryState``):

1. the recorded type is that type (``std_msgs/msg/String`` under ``/drive_sample`` is refused
   here, before a node subscribes with another type and rcl fails);
2. the recorded definition is ours: the RIHS01 type hash when the bag has one, else the
   ``ros2msg`` schema text compared field by field (comments, spacing and ``Header`` vs
   ``std_msgs/Header`` spellings do not count; a renamed, reordered or retyped field does);
3. a sample of its messages (the first ones, and some from the middle and the end) decodes as
   that type and re-encodes to the same length and encapsulation (a CDR decoder accepts byte
   strings with other bytes behind the message; alignment padding is not compared: rcl leaves
   whatever was in memory there).

Every problem is one :class:`~.reader.BagError` line.  :func:`definition_fields` is the
normalised form used for the text comparison.
"""

from __future__ import annotations

import re
from typing import Dict, List, Optional, Tuple

from bev_energy_model.bag import schema
from bev_energy_model.bag.reader import BagError, _one_line

#: messages decoded per part of the bag (beginning, middle, end)
SAMPLE_PER_PART = 20
_SEP = re.compile(r'^=+\s*$', re.M)


def _qualify(t: str, pkg: str) -> str:
    base = t.split('[', 1)[0].split('<', 1)[0]
    suffix = t[len(base) :]
    if base in schema.PRIMITIVE_TYPES:
        return t
    if base == 'Header':
        return 'std_msgs/msg/Header' + suffix
    if '/' not in base:
        base = f'{pkg}/{base}'
    try:
        return schema.canonical(base) + suffix
    except schema.SchemaError:
        return t


def definition_fields(text: str, type_name: str) -> Dict[str, Tuple[str, ...]]:
    """{type: (normalised field or constant lines)} of a ``ros2msg`` definition (the type's own
    text, then ``MSG: pkg/Name`` sections), comments and spacing removed, type names qualified."""
    out: Dict[str, Tuple[str, ...]] = {}
    for k, part in enumerate(_SEP.split(text)):
        lines = part.splitlines()
        name = type_name
        if k:
            head = next((ln for ln in lines if ln.strip()), '')
            if not head.startswith('MSG:'):
                continue
            name = head[4:].strip()
            lines = lines[lines.index(head) + 1 :]
        try:
            name = schema.canonical(name)
        except schema.SchemaError:
            pass
        pkg = name.split('/')[0]
        fields = []
        for ln in lines:
            ln = ln.split('#', 1)[0].strip()
            if not ln:
                continue
            tokens = ln.split(None, 1)
            if len(tokens) < 2:
                fields.append(ln)
                continue
            rest = re.sub(r'\s*=\s*', '=', tokens[1].strip())
            rest = re.sub(r'\s+', ' ', rest)
            fields.append(f'{_qualify(tokens[0], pkg)} {rest}')
        out[name] = tuple(fields)
    return out


def definition_matches(info, type_name: str) -> Optional[str]:
    """None when the recorded definition of ``info`` (a TopicInfo) is the installed one of
    ``type_name``, else why not.  The type hash decides when both have one."""
    ours = schema.type_hash(type_name)
    if info.type_hash and ours:
        if info.type_hash == ours:
            return None
        return f'its type hash {info.type_hash[:20]}... is not the installed {ours[:20]}...'
    if info.schema_text and info.schema_encoding in ('ros2msg', ''):
        try:
            mine = definition_fields(schema.full_text(type_name), type_name)
        except schema.SchemaError as exc:
            return str(exc)
        theirs = definition_fields(info.schema_text, type_name)
        if theirs.get(schema.canonical(type_name)) != mine.get(schema.canonical(type_name)):
            return 'its message definition in the bag differs from the installed one'
        for dep, fields in mine.items():
            if dep in theirs and theirs[dep] != fields:
                return f'its definition of {dep} in the bag differs from the installed one'
        return None
    return None  # nothing to compare with: the decoded sample decides


def _sample(reader, topic: str) -> List:
    """Up to SAMPLE_PER_PART messages of ``topic`` from the start, the middle and the end."""
    info = reader.topics[topic]
    out, seen = [], set()
    starts = [None]
    if reader.start_ns is not None and reader.end_ns is not None and info.count > SAMPLE_PER_PART:
        span = reader.end_ns - reader.start_ns
        starts += [reader.start_ns + span // 2, reader.start_ns + (span * 9) // 10]
    for s in starts:
        n = 0
        for m in reader.messages(topics=[topic], start_ns=s):
            key = (m.log_time_ns, m.sequence, len(m.data))
            if key not in seen:
                seen.add(key)
                out.append(m)
            n += 1
            if n >= SAMPLE_PER_PART:
                break
    return out


def verify_topic(reader, topic: str, type_name: str, what: str) -> int:
    """Check ``topic`` of ``reader`` (see the module doc) for ``what`` (who consumes it, for
    the message) -> messages decoded; BagError with one line otherwise."""
    from rclpy.serialization import deserialize_message, serialize_message

    info = reader.topics[topic]
    want = schema.canonical(type_name)
    where = f'{reader.path}: {topic}'
    if info.type != want:
        raise BagError(
            f'{where} has type {info.type or "(no schema)"}; {what} needs {want}: not a bag '
            'this replay can play'
        )
    why = definition_matches(info, want)
    if why is not None:
        raise BagError(
            f'{where} is declared {want} but {why} (recorded with another version of the '
            'message?): refused'
        )
    cls = schema.message_class(want)
    try:
        sample = _sample(reader, topic)
    except BagError as exc:
        raise BagError(
            f'{exc}; `bev bag repair {reader.path}` copies the intact chunks into a new bag'
        ) from None
    n = 0
    for m in sample:
        try:
            msg = deserialize_message(m.data, cls)
            again = serialize_message(msg)
        except Exception as exc:  # noqa: BLE001 - any decoding failure is the same answer
            raise BagError(
                f'{where}: the message at log time {m.log_time_ns} ns does not decode as {want} '
                f'({_one_line(exc)}): the bag holds other bytes under that type'
            ) from None
        # the length and the encapsulation; not the alignment padding (rcl leaves whatever was
        # in memory there)
        extra = len(m.data) - len(again)
        if not (0 <= extra <= 3 and m.data[:2] == again[:2]):
            raise BagError(
                f'{where}: the message at log time {m.log_time_ns} ns is {len(m.data)} bytes '
                f'that do not re-encode as {want} ({len(again)} bytes): the bag holds other '
                'bytes under that type'
            )
        n += 1
    return n
