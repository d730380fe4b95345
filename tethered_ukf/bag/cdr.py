"""
Hand-written CDR of the fixed-layout messages a replay reads and writes, byte for byte.

``rosbags`` (de)serialises any message through generated code and message objects: about
25 µs a message here, for the 26 000 input and 45 000 output messages of a 50 s replay
most of its time outside the filter. The messages the replay handles have fixed layouts
(a header, a few strings, runs of float64), so they are read and written here with
``struct`` and one ``numpy`` buffer per run of doubles, in the encoding ``rosbag2`` and
``rosbags`` use: XCDR1 little endian, the 4-byte encapsulation header ``00 01 00 00``, each
primitive aligned to its size from the end of that header, strings as a uint32 length
with the terminating NUL, sequences as a uint32 count (an empty sequence of doubles is
not aligned). ``test/test_bag_cdr.py`` checks them against ``rosbags`` on the shipped bags
and on edge cases.

Decoding is a fast path only: :func:`decode_record` returns None for anything it does not
take as exactly the Jazzy layout (big-endian data, a short or over-long buffer, a string
without its NUL or not UTF-8, a count that does not fit), and the caller then decodes
with ``rosbags`` as before, so a damaged message is judged exactly as it was. It is used
only for connections whose message definitions are the Jazzy ones
(:func:`same_definitions`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from functools import lru_cache
import struct
from typing import Any, Union

import numpy as np

from .messages import IMU, jazzy_typestore, JOINT_STATE, MAGNETIC_FIELD, ODOMETRY, RANGE
from .records import (ImuRecord, JointStateRecord, MagneticFieldRecord, OdometryRecord,
                      RangeRecord, Record)

__all__ = ['decode_doubles', 'decode_record', 'DoublesBlock', 'EstimateLayout',
           'joint_state_cdr', 'odometry_cdr', 'pose_stamped_cdr',
           'pose_with_covariance_stamped_cdr', 'same_definitions', 'tf_cdr',
           'vector3_stamped_cdr']

_LE = b'\x00\x01'
_ENCAPSULATION = b'\x00\x01\x00\x00'
_NS = 1_000_000_000
_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_RANGE = struct.Struct('<5f')         # Range after its radiation type: five float32
_PADDING = (b'', b'\0', b'\0\0', b'\0\0\0', b'\0' * 4, b'\0' * 5, b'\0' * 6, b'\0' * 7)
_EMPTY = np.empty(0)


# -- decoding -----------------------------------------------------------------------------
def _string(raw: bytes, pos: int) -> tuple[str, int]:
    """Read the string whose length is at ``pos`` (aligned); return it and the end."""
    (size,) = _U32.unpack_from(raw, pos)
    end = pos + 4 + size
    # rosbags' checks: a terminating NUL inside the buffer, UTF-8
    if size < 1 or end > len(raw) or raw[end - 1] != 0:
        raise ValueError('bad string')
    return raw[pos + 4:end - 1].decode(), end


def _align(pos: int, n: int) -> int:
    # offsets count from the end of the 4-byte encapsulation header
    return pos + (-(pos - 4) % n)


def _header(raw: bytes) -> tuple[int, str, int]:
    """Return the header's stamp (ns), frame id and the end of the header."""
    sec, nanosec = _TIME.unpack_from(raw, 4)
    frame, pos = _string(raw, 12)
    return sec * _NS + nanosec, frame, pos


def _finish(raw: bytes, pos: int) -> None:
    # rosbags accepts up to 3 bytes of padding after the last field
    if len(raw) - pos > 3:
        raise ValueError('trailing bytes')


def _final_doubles(raw: bytes, pos: int, count: int) -> int:
    """Check that ``count`` doubles from ``pos`` end the message; return where they start."""
    start = _align(pos, 8)
    end = start + 8 * count
    if end > len(raw):
        raise ValueError('short buffer')
    _finish(raw, end)
    return start


# Each decoder reads a message's strings and counts (its layout) and returns where they
# end and a builder of the record from the bytes of any message of that layout: the values
# sit at the same offsets, only the stamp and the values differ. decode_record keeps the
# last layout of each type and size, and a message whose bytes from the stamp to there are
# those of the layout's message is built directly, without reading its strings again
# (4-9 µs of the 10-25 µs a message took).
_Builder = Callable[[bytes], Union[Record, None]]


def _imu(raw: bytes) -> tuple[int, _Builder]:
    _, frame, pos = _header(raw)
    start = _final_doubles(raw, pos, 37)

    def build(raw: bytes) -> ImuRecord:
        v = np.frombuffer(raw, dtype='<f8', count=37, offset=start)
        orientation = None if v[4] == -1.0 else v[[3, 0, 1, 2]]
        return ImuRecord(_stamp(raw), frame, v[13:16].copy(), v[25:28].copy(), orientation,
                         v[16:25].reshape(3, 3), v[28:37].reshape(3, 3))
    return start, build


def _stamp(raw: bytes) -> int:
    sec, nanosec = _TIME.unpack_from(raw, 4)
    return sec * _NS + nanosec


def _sequence(raw: bytes, pos: int) -> tuple[int, int, int]:
    """Return the count of a sequence of doubles at ``pos``, where they start and end."""
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(raw, pos)
    start = _align(pos + 4, 8) if count else pos + 4
    end = start + 8 * count
    if end > len(raw):
        raise ValueError('short buffer')
    return count, pos, start


def _joint_state(raw: bytes) -> tuple[int, _Builder]:
    _, frame, pos = _header(raw)
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(raw, pos)
    pos += 4
    if pos + 5 * count > len(raw):
        raise ValueError('bad sequence')
    names_list = []
    for _ in range(count):
        name, pos = _string(raw, _align(pos, 4))
        names_list.append(name)
    names = tuple(names_list)
    runs = []
    for _ in range(3):
        n, at, start = _sequence(raw, pos)
        if n not in (0, count):
            raise ValueError('inconsistent')      # rosbags' path words the error
        runs.append((n, at, start))
        pos = start + 8 * n
    _finish(raw, pos)
    (n_p, _, p_start), (n_v, v_at, v_start), (n_e, e_at, e_start) = runs

    def values(raw: bytes, n: int, start: int) -> np.ndarray:
        return np.frombuffer(raw, dtype='<f8', count=n, offset=start) if n else _EMPTY

    def build(raw: bytes) -> JointStateRecord | None:
        # the velocity and effort counts lie past the layout's bytes: checked here
        if _U32.unpack_from(raw, v_at)[0] != n_v or _U32.unpack_from(raw, e_at)[0] != n_e:
            return None
        return JointStateRecord(_stamp(raw), frame, names, values(raw, n_p, p_start),
                                values(raw, n_v, v_start), values(raw, n_e, e_start))
    # the layout's bytes end with the position count
    return runs[0][1] + 4, build


def _magnetic_field(raw: bytes) -> tuple[int, _Builder]:
    _, frame, pos = _header(raw)
    start = _final_doubles(raw, pos, 12)

    def build(raw: bytes) -> MagneticFieldRecord:
        v = np.frombuffer(raw, dtype='<f8', count=12, offset=start)
        return MagneticFieldRecord(_stamp(raw), frame, v[0:3].copy(), v[3:12].reshape(3, 3))
    return start, build


def _range(raw: bytes) -> tuple[int, _Builder]:
    _, frame, at = _header(raw)
    start = _align(at + 1, 4)
    _RANGE.unpack_from(raw, start)
    _finish(raw, start + 20)

    def build(raw: bytes) -> RangeRecord:
        fov, low, high, value, variance = _RANGE.unpack_from(raw, start)
        return RangeRecord(_stamp(raw), frame, value, low, high, fov, variance, raw[at])
    return at, build


def _odometry(raw: bytes) -> tuple[int, _Builder]:
    _, frame, pos = _header(raw)
    child, pos = _string(raw, _align(pos, 4))
    start = _final_doubles(raw, pos, 85)

    def build(raw: bytes) -> OdometryRecord:
        v = np.frombuffer(raw, dtype='<f8', count=85, offset=start)
        return OdometryRecord(_stamp(raw), frame, child, v[0:3].copy(), v[[6, 3, 4, 5]],
                              v[43:46].copy(), v[46:49].copy(), v[7:43].reshape(6, 6),
                              v[49:85].reshape(6, 6))
    return start, build


_DECODERS: dict[str, Callable[[bytes], tuple[int, _Builder]]] = {
    IMU: _imu, JOINT_STATE: _joint_state, MAGNETIC_FIELD: _magnetic_field, RANGE: _range,
    ODOMETRY: _odometry}
#: (type, message size) -> the bytes from the stamp to the end of the last such message's
#: layout, and its builder.
_LAYOUTS: dict[tuple[str, int], tuple[bytes, _Builder]] = {}
_MAX_LAYOUTS = 256


def decode_record(raw: bytes | memoryview, msgtype: str) -> Record | None:
    """
    Decode one stored message of a fixed-layout Jazzy type into its record, or None.

    None means: not decoded here (another type, another encoding, or bytes that are not
    exactly the layout); decode it with ``rosbags`` (:func:`~tethered_ukf.bag.
    record_from_cdr`), which gives the same record or says what is wrong with it.
    """
    decoder = _DECODERS.get(msgtype)
    if decoder is None or len(raw) < 16 or raw[:2] != _LE:
        return None
    if isinstance(raw, memoryview):
        raw = bytes(raw)
    key = (msgtype, len(raw))
    known = _LAYOUTS.get(key)
    if known is not None and raw.startswith(known[0], 12):
        record = known[1](raw)
        if record is not None:
            return record
    try:
        end, build = decoder(raw)
        record = build(raw)
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        return None
    if len(_LAYOUTS) >= _MAX_LAYOUTS:        # damaged or ever-changing messages
        _LAYOUTS.clear()
    _LAYOUTS[key] = (raw[12:end], build)
    return record


@dataclass
class DoublesBlock:
    """
    Messages of one type and one layout: their stamps and runs of doubles as arrays.

    ``record`` is the first message's record (its frame ids, names and counts are every
    message's); ``stamp_ns`` (N,) int64 the header stamps; ``values`` (N, K) the doubles
    of each message in the order they lie in it (an Odometry's 85: pose, its covariance,
    twist, its covariance; a JointState's positions, velocities, efforts).
    """

    record: Record
    stamp_ns: np.ndarray
    values: np.ndarray


def _double_runs(raw: bytes, msgtype: str) -> list[tuple[int, int]]:
    """Return ``(offset, count)`` of each run of doubles of a message in its layout."""
    if msgtype == ODOMETRY:
        return [(_odometry(raw)[0], 85)]
    _, frame, pos = _header(raw)
    pos = _align(pos, 4)
    (count,) = _U32.unpack_from(raw, pos)
    pos += 4
    for _ in range(count):
        pos = _string(raw, _align(pos, 4))[1]
    runs = []
    for _ in range(3):
        n, _, start = _sequence(raw, pos)
        runs.append((start, n))
        pos = start + 8 * n
    return runs


def decode_doubles(raws: Sequence[bytes], msgtype: str) -> DoublesBlock | None:
    """
    Decode messages of one layout at once (Odometry, JointState), or None.

    None means: not all of ``raws`` are the first message's layout, byte for byte but for
    the stamp and the doubles, or the first is not one :func:`decode_record` takes, or
    another type; decode them one by one then. When a block is returned, each message's
    record is the first's with its own stamp and values: every other byte, the encoding,
    strings, counts and padding, is the first message's, checked over the whole block.
    """
    if msgtype not in (ODOMETRY, JOINT_STATE) or not raws:
        return None
    size = len(raws[0])
    if any(len(r) != size for r in raws):
        return None
    first = bytes(raws[0])
    record = decode_record(first, msgtype)
    if record is None:
        return None
    runs = _double_runs(first, msgtype)
    buffer = np.frombuffer(b''.join(raws), dtype=np.uint8).reshape(len(raws), size)
    fixed = np.ones(size, dtype=bool)
    fixed[4:12] = False                         # the stamp
    for start, n in runs:
        fixed[start:start + 8 * n] = False
    if not np.array_equal(buffer[:, fixed], np.broadcast_to(buffer[0, fixed],
                                                            (len(raws), int(fixed.sum())))):
        return None
    sec = buffer[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64)
    nanosec = buffer[:, 8:12].copy().view('<u4')[:, 0].astype(np.int64)
    values = np.concatenate([buffer[:, start:start + 8 * n] for start, n in runs]
                            + [np.empty((len(raws), 0), dtype=np.uint8)], axis=1)
    return DoublesBlock(record, sec * _NS + nanosec,
                        np.ascontiguousarray(values).view('<f8').astype(float, copy=False))


def same_definitions(typestore: Any, msgtype: str) -> bool:
    """Whether ``typestore`` defines ``msgtype`` and every type in it as Jazzy does."""
    if msgtype not in _DECODERS:
        return False
    try:
        pending, seen = [msgtype], set()
        while pending:
            name = pending.pop()
            if name in seen:
                continue
            seen.add(name)
            mine = typestore.fielddefs[name]
            if mine[1] != jazzy_typestore().fielddefs[name][1]:  # the fields, in order
                return False
            pending.extend(_referenced(mine))
    except (AttributeError, KeyError, TypeError):
        return False
    return True


def _referenced(fielddef: Any) -> Iterable[str]:
    """Yield the message types a rosbags field definition refers to."""
    from rosbags.interfaces import Nodetype

    stack = [desc for _, desc in fielddef[1]]
    while stack:
        kind, value = stack.pop()
        if kind == Nodetype.NAME:
            yield value
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            stack.append(value[0])


# -- encoding -----------------------------------------------------------------------------
@lru_cache(maxsize=256)
def _string_bytes(text: str) -> bytes:
    """Return the CDR string (length, bytes, NUL) of a frame id or name, encoded once."""
    data = text.encode()
    return _U32.pack(len(data) + 1) + data + b'\0'


def _start(stamp_ns: int, frame_id: str) -> tuple[list[bytes], int]:
    """Start a stamped message with its header; return the parts and the data offset."""
    sec, nanosec = divmod(int(stamp_ns), _NS)
    frame = _string_bytes(frame_id)
    return [_ENCAPSULATION + _TIME.pack(sec, nanosec) + frame], 8 + len(frame)


def _append_string(parts: list[bytes], n: int, text: str) -> int:
    data = _string_bytes(text)
    parts.append(_PADDING[-n % 4] + data)
    return n + (-n % 4) + len(data)


def _append_doubles(parts: list[bytes], n: int, values: np.ndarray, size: int) -> int:
    """Append ``size`` float64 (aligned); a run of another length is refused."""
    if values.size != size:
        raise ValueError(f'expected {size} values, got {values.size}')
    parts.append(_PADDING[-n % 8])
    parts.append(values.astype('<f8', copy=False).tobytes())
    return n + (-n % 8) + 8 * size


def _rows(value: Any) -> np.ndarray:
    """Return a vector or matrix as one row-major run of float64."""
    return np.asarray(value, dtype=float).reshape(-1)


def _quaternion_xyzw(wxyz: Any) -> tuple[np.ndarray, np.ndarray]:
    q = _rows(wxyz)
    return q[1:], q[:1]


def _covariance(value: Any) -> np.ndarray:
    """Return a 6x6 covariance, given as 6x6, 36 values or its 6 diagonal entries."""
    a = _rows(value)
    return np.diag(a).reshape(-1) if a.size == 6 else a


def odometry_cdr(stamp_ns: int, frame_id: str, child_frame_id: str, position_m: Any,
                 orientation_wxyz: Any, linear_velocity_m_s: Any,
                 angular_velocity_rad_s: Any, pose_covariance: Any,
                 twist_covariance: Any) -> bytes:
    """Return the CDR of :func:`~tethered_ukf.bag.odometry_message` of the same values."""
    parts, n = _start(stamp_ns, frame_id)
    n = _append_string(parts, n, child_frame_id)
    _append_doubles(parts, n, np.concatenate((
        _rows(position_m), *_quaternion_xyzw(orientation_wxyz), _covariance(pose_covariance),
        _rows(linear_velocity_m_s), _rows(angular_velocity_rad_s),
        _covariance(twist_covariance))), 85)
    return b''.join(parts)


def pose_stamped_cdr(stamp_ns: int, frame_id: str, position_m: Any,
                     orientation_wxyz: Any) -> bytes:
    """Return the CDR of :func:`~tethered_ukf.bag.pose_stamped_message`."""
    parts, n = _start(stamp_ns, frame_id)
    _append_doubles(parts, n, np.concatenate((_rows(position_m),
                                              *_quaternion_xyzw(orientation_wxyz))), 7)
    return b''.join(parts)


def pose_with_covariance_stamped_cdr(stamp_ns: int, frame_id: str, position_m: Any,
                                     orientation_wxyz: Any, covariance: Any) -> bytes:
    """Return the CDR of :func:`~tethered_ukf.bag.pose_with_covariance_stamped_message`."""
    parts, n = _start(stamp_ns, frame_id)
    _append_doubles(parts, n, np.concatenate((_rows(position_m),
                                              *_quaternion_xyzw(orientation_wxyz),
                                              _covariance(covariance))), 43)
    return b''.join(parts)


def vector3_stamped_cdr(stamp_ns: int, frame_id: str, vector: Any) -> bytes:
    """Return the CDR of :func:`~tethered_ukf.bag.vector3_stamped_message`."""
    parts, n = _start(stamp_ns, frame_id)
    _append_doubles(parts, n, _rows(vector), 3)
    return b''.join(parts)


@lru_cache(maxsize=256)
def _joint_layout(frame_id: str, names: tuple[str, ...], sizes: tuple[int, int, int]
                  ) -> tuple[bytes, bytes, bytes]:
    """
    Return the bytes before each of a JointState's three arrays, from the end of the stamp.

    The frame id, the names and the counts, with their padding, as the parts of
    :func:`joint_state_cdr` once were: laid out once per frame, names and sizes (the
    replay writes three JointStates an estimate, 8 µs each joined part by part, 4 µs so).
    """
    parts, n = _start(0, frame_id)
    parts[0] = parts[0][12:]           # without the encapsulation header and the stamp
    pad = _PADDING[-n % 4]
    parts.append(pad + _U32.pack(len(names)))
    n += len(pad) + 4
    for name in names:
        n = _append_string(parts, n, name)
    before = []
    for size in sizes:
        pad = _PADDING[-n % 4]
        parts.append(pad + _U32.pack(size))
        n += len(pad) + 4
        if size:
            parts.append(_PADDING[-n % 8])
            n += (-n % 8) + 8 * size
        before.append(b''.join(parts))
        parts = []
    return before[0], before[1], before[2]


def joint_state_cdr(stamp_ns: int, frame_id: str, names: Sequence[str], position: Any,
                    velocity: Any = (), effort: Any = ()) -> bytes:
    """
    Return the CDR of :func:`~tethered_ukf.bag.joint_state_message` of the same values.

    Raises
    ------
    ValueError
        An array that has neither one value per name nor (velocity, effort) none.

    """
    arrays = []
    for what, values in (('position', position), ('velocity', velocity), ('effort', effort)):
        a = _rows(values)
        if a.size not in (0, len(names)) or (what == 'position' and a.size != len(names)):
            raise ValueError(f'joint state {what} has {a.size} values for {len(names)} names')
        arrays.append(a)
    sec, nanosec = divmod(int(stamp_ns), _NS)
    before = _joint_layout(frame_id, tuple(names), (arrays[0].size, arrays[1].size,
                                                    arrays[2].size))
    return b''.join((_ENCAPSULATION, _TIME.pack(sec, nanosec), before[0],
                     arrays[0].astype('<f8', copy=False).tobytes(), before[1],
                     arrays[1].astype('<f8', copy=False).tobytes(), before[2],
                     arrays[2].astype('<f8', copy=False).tobytes()))


def tf_cdr(transforms: Sequence[Any]) -> bytes:
    """Return the CDR of :func:`~tethered_ukf.bag.tf.tf_message` of the same transforms."""
    transforms = list(transforms)       # read twice below: an iterator must not run dry
    try:
        layout = _tf_layout(tuple((t.parent, t.child) for t in transforms))
    except TypeError:                   # a frame id that is no string: laid out below
        layout = None
    values: list[np.ndarray] = []
    for t in transforms:
        values += (_rows(t.translation_m), *_quaternion_xyzw(t.rotation_wxyz))
    if layout is None or any(values[i].size + values[i + 1].size + values[i + 2].size != 7
                             for i in range(0, len(values), 3)):
        return _tf_cdr_parts(transforms)
    doubles = np.concatenate(values).astype('<f8', copy=False).tobytes() if values else b''
    parts = [layout[0]]
    for i, t in enumerate(transforms):
        sec, nanosec = divmod(int(t.stamp_ns), _NS)
        before, after = layout[1][i]
        parts += (before, _TIME.pack(sec, nanosec), after, doubles[56 * i:56 * i + 56])
    return b''.join(parts)


@lru_cache(maxsize=256)
def _tf_layout(frames: tuple[tuple[str, str], ...]
               ) -> tuple[bytes, tuple[tuple[bytes, bytes], ...]]:
    """
    Return a TFMessage's bytes around its stamps and doubles, for its (parent, child) ids.

    The encapsulation header and count, then for each transform the padding before its
    stamp and the frame ids and padding between the stamp and its seven doubles: what
    :func:`_tf_cdr_parts` lays out, depending only on the ids (the replay writes two
    platform transforms 5000 times a 50 s bag).
    """
    n = 4
    around = []
    for parent, child in frames:
        before = _PADDING[-n % 4]
        n += len(before) + 8
        frame = _string_bytes(parent)
        n += len(frame)
        parts: list[bytes] = [frame]
        n = _append_string(parts, n, child)
        parts.append(_PADDING[-n % 8])
        n += (-n % 8) + 56
        around.append((before, b''.join(parts)))
    return _ENCAPSULATION + _U32.pack(len(frames)), tuple(around)


def _tf_cdr_parts(transforms: Sequence[Any]) -> bytes:
    """Return :func:`tf_cdr`, laid out part by part (and any size error raised)."""
    parts = [_ENCAPSULATION + _U32.pack(len(transforms))]
    n = 4
    for t in transforms:
        sec, nanosec = divmod(int(t.stamp_ns), _NS)
        frame = _string_bytes(t.parent)
        parts.append(_PADDING[-n % 4] + _TIME.pack(sec, nanosec) + frame)
        n += (-n % 4) + 8 + len(frame)
        n = _append_string(parts, n, t.child)
        n = _append_doubles(parts, n, np.concatenate((
            _rows(t.translation_m), *_quaternion_xyzw(t.rotation_wxyz))), 7)
    return b''.join(parts)


class _Zero:
    """A transform at stamp 0 of zeros: what :class:`EstimateLayout` lays out."""

    stamp_ns = 0

    def __init__(self, parent: str, child: str) -> None:
        self.parent, self.child = parent, child
        self.translation_m = np.zeros(3)
        self.rotation_wxyz = np.zeros(4)


class EstimateLayout:
    """
    The bytes of an estimate's five outputs and its ``/tf`` message, for fixed frame ids.

    What :func:`odometry_cdr`, :func:`pose_stamped_cdr`, :func:`joint_state_cdr` (three
    positions, no velocity, three efforts), :func:`pose_with_covariance_stamped_cdr`,
    :func:`vector3_stamped_cdr` and :func:`tf_cdr` (one transform) give, from one buffer
    of 91 doubles: every one of those messages is a header, strings that depend only on
    the frame ids and names, and runs of those doubles (the pose is the odometry's first
    7, its covariance pose the first 43, the transform the first 7 again). The bytes
    between the stamp and each run are taken from the encoders themselves, once; an
    estimate then costs one concatenation, one ``tobytes`` and six joins (the five
    encoders and :func:`tf_cdr` one by one took 80 µs an estimate on the 2-core test
    machine, this 31 µs).

    Parameters
    ----------
    anchor, base_link
        The odometry's and pose's frame id and child frame id (the transform's parent and
        child); the tether's and its sigmas' frame id is ``base_link``.
    tether_names
        The three joint names of the tether JointState.

    """

    #: Doubles of the buffer: position 3, quaternion xyzw 4, pose covariance 36 (the
    #: odometry's pose), twist 6 and its covariance 36, tether 3, tether sigmas 3.
    SIZES = (3, 3, 1, 36, 3, 3, 36, 3, 3)

    def __init__(self, anchor: str, base_link: str, tether_names: Sequence[str]) -> None:
        if len(tether_names) != 3:
            raise ValueError(f'expected three tether names, got {len(tether_names)}')
        zeros = np.zeros
        # the bytes of each message after its stamp and before its doubles
        self._odom = odometry_cdr(0, anchor, base_link, zeros(3), zeros(4), zeros(3),
                                  zeros(3), zeros(36), zeros(36))[12:-8 * 85]
        self._pose = pose_stamped_cdr(0, anchor, zeros(3), zeros(4))[12:-8 * 7]
        self._pose_cov = pose_with_covariance_stamped_cdr(0, anchor, zeros(3), zeros(4),
                                                          zeros(36))[12:-8 * 43]
        self._std = vector3_stamped_cdr(0, base_link, zeros(3))[12:-8 * 3]
        self._joint = _joint_layout(base_link, tuple(tether_names), (3, 0, 3))
        tf = tf_cdr([_Zero(anchor, base_link)])
        self._tf_head, self._tf = tf[:8], tf[16:-8 * 7]

    def encode(self, stamp_ns: int, position_m: Any, orientation_wxyz: Any,
               linear_velocity_m_s: Any, angular_velocity_rad_s: Any, pose_covariance: Any,
               twist_covariance: Any, tether: Any, tether_std: Any
               ) -> tuple[bytes, bytes, bytes, bytes, bytes, bytes] | None:
        """
        Return odometry, pose, tether, pose with covariance, tether sigmas and ``/tf``.

        None when a value has not its size (3 positions, 4 quaternion components, 6x6, 36
        or 6 diagonal covariance entries, 3 tether values and sigmas): the encoders one by
        one then say which.
        """
        parts = (_rows(position_m), *_quaternion_xyzw(orientation_wxyz),
                 _covariance(pose_covariance), _rows(linear_velocity_m_s),
                 _rows(angular_velocity_rad_s), _covariance(twist_covariance), _rows(tether),
                 _rows(tether_std))
        if tuple(p.size for p in parts) != self.SIZES:
            return None
        v = np.concatenate(parts).astype('<f8', copy=False).tobytes()
        sec, nanosec = divmod(int(stamp_ns), _NS)
        stamp = _TIME.pack(sec, nanosec)
        head = _ENCAPSULATION + stamp
        pose = v[:56]
        joint = self._joint
        return (b''.join((head, self._odom, v[:680])), b''.join((head, self._pose, pose)),
                b''.join((head, joint[0], v[680:704], joint[1], joint[2], v[704:])),
                b''.join((head, self._pose_cov, v[:344])),
                b''.join((head, self._std, v[704:])),
                b''.join((self._tf_head, stamp, self._tf, pose)))
