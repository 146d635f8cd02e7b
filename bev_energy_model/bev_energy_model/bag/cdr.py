"""CDR helpers: read the few fields the bag layer and the nodes need straight from serialized
(CDR) bytes, without deserializing the message.

A CDR message starts with a 4-byte encapsulation header (byte 1: bit 0 set = little endian);
offsets below are counted from the start of the buffer, alignment from the end of that header.
A ``std_msgs/Header`` first field is ``builtin_interfaces/Time stamp`` (int32 sec, uint32
nanosec: bytes 4..12) then ``string frame_id`` (uint32 length including the NUL, then the bytes).
"""

from __future__ import annotations

import struct
from typing import Optional


def header_stamp_ns(data: bytes) -> Optional[int]:
    """The header stamp [ns] of a CDR message that starts with std_msgs/Header (None when the
    buffer is too short to hold one)."""
    if len(data) < 12:
        return None
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    return sec * 1_000_000_000 + nsec


def sequence_after_header(data: bytes) -> Optional[int]:
    """The ``uint32`` right after a std_msgs/Header (the ``sequence`` of DriveSample,
    PowertrainState, PackTruth; see ``schema.sequence_after_header`` for which types have it),
    or None when the buffer is too short."""
    if len(data) < 20:
        return None
    endian = '<' if data[1] & 1 else '>'
    (n,) = struct.unpack_from(endian + 'I', data, 12)
    off = 16 + n  # payload offset of the byte after frame_id
    off = 4 + (((off - 4) + 3) & ~3)
    if off + 4 > len(data):
        return None
    return struct.unpack_from(endian + 'I', data, off)[0]


def _align(off: int, n: int) -> int:
    """``off`` rounded up to a multiple of ``n`` counted from the end of the 4-byte header."""
    return 4 + (((off - 4) + n - 1) & -n)


def _after_header(data: bytes, endian: str) -> int:
    (n,) = struct.unpack_from(endian + 'I', data, 12)
    return 16 + n


def drive_sample_fields(data: bytes) -> tuple:
    """(stamp [ns], speed_mps, grade_rad, has_aux_power, aux_power_w, has_ambient_temperature,
    ambient_temperature_c) of a CDR ``bev_msgs/DriveSample``, read without deserializing
    (ValueError / struct.error for a buffer that does not hold one)."""
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    off = _align(_after_header(data, endian), 4) + 4  # uint32 sequence
    off = _align(off, 8)
    speed, has_accel_b = struct.unpack_from(endian + 'd?', data, off)
    off = _align(off + 9, 8)
    _accel, grade, has_amb = struct.unpack_from(endian + 'dd?', data, off)
    off = _align(off + 17, 8)
    amb, has_aux = struct.unpack_from(endian + 'd?', data, off)
    off = _align(off + 9, 8)
    (aux,) = struct.unpack_from(endian + 'd', data, off)
    return sec * 1_000_000_000 + nsec, speed, grade, has_aux, aux, has_amb, amb


def battery_state_fields(data: bytes) -> tuple:
    """(stamp [ns], voltage, temperature, current, percentage) of a CDR
    ``sensor_msgs/BatteryState`` (float32 fields as Python floats), read without
    deserializing."""
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    off = _align(_after_header(data, endian), 4)
    v, temp, cur, _charge, _cap, _design, pct = struct.unpack_from(endian + '7f', data, off)
    return sec * 1_000_000_000 + nsec, v, temp, cur, pct


def pack_truth_soc(data: bytes) -> tuple:
    """(stamp [ns], soc) of a CDR ``bev_msgs/PackTruth`` (header, uint32 sequence, float64
    soc first), read without deserializing."""
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, 4)
    off = _align(_align(_after_header(data, endian), 4) + 4, 8)
    (soc,) = struct.unpack_from(endian + 'd', data, off)
    return sec * 1_000_000_000 + nsec, soc
