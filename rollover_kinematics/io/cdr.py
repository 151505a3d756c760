"""Vectorised CDR encoding and decoding of fixed-layout ROS 2 messages.

ROS 2 serialises messages as XCDR1 (plain CDR): a 4-byte encapsulation header
(``00 01 00 00`` for little endian), then the fields, each aligned to its own size
relative to the byte after the header. A string is a uint32 length (including the
terminating NUL), the bytes and the NUL.

Every message type handled here is a ``std_msgs/Header`` (stamp and frame_id), an
optional second string (Odometry's child_frame_id) and then only float64 fields.
When the strings are the same for all messages of a topic, every message has the same
size and the float64 fields sit at the same offset, so a whole topic is one numpy
structured array: encoding and decoding cost a few memory copies instead of a Python
call per message. Messages whose strings differ, or which are big endian, are decoded
through the rosbags typestore instead (slow, but correct for any input).

Each type is described once, as a `MessageType` (all in `TYPES`): its name, its string
fields, the float64 block's fields in wire order with their paths in a deserialised
message (for the typestore fallback) and the NamedTuple of decoded arrays;
``encode_<type>`` and ``decode_<type>`` are made from it.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from functools import lru_cache
from inspect import Parameter, Signature
from itertools import pairwise
from operator import attrgetter
from typing import TYPE_CHECKING, Any, Generic, NamedTuple, TypeVar

import numpy as np

from rollover_kinematics.errors import CdrError

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    from rosbags.typesys.store import Typestore

__all__ = [
    'ACCEL_STAMPED',
    'ACCEL_STAMPED_TYPE',
    'ENCAPSULATION_LE',
    'IMU',
    'IMU_TYPE',
    'ODOMETRY',
    'ODOMETRY_TYPE',
    'QUATERNION_STAMPED',
    'QUATERNION_STAMPED_TYPE',
    'TYPES',
    'VECTOR3_STAMPED',
    'VECTOR3_STAMPED_TYPE',
    'AccelStampedArrays',
    'CdrBlock',
    'CdrError',
    'ImuArrays',
    'MessageLayout',
    'MessageType',
    'OdometryArrays',
    'Part',
    'QuaternionStampedArrays',
    'Vector3StampedArrays',
    'decode_accel_stamped',
    'decode_imu',
    'decode_odometry',
    'decode_quaternion_stamped',
    'decode_vector3_stamped',
    'encode_accel_stamped',
    'encode_imu',
    'encode_odometry',
    'encode_quaternion_stamped',
    'encode_vector3_stamped',
    'header_stamp_ns',
    'header_stamps',
    'jazzy_typestore',
    'split_stamps',
]

ENCAPSULATION_LE = b'\x00\x01\x00\x00'
"""CDR_LE encapsulation header, as rclcpp and rosbags write it."""

IMU = 'sensor_msgs/msg/Imu'
ODOMETRY = 'nav_msgs/msg/Odometry'
ACCEL_STAMPED = 'geometry_msgs/msg/AccelStamped'
VECTOR3_STAMPED = 'geometry_msgs/msg/Vector3Stamped'
QUATERNION_STAMPED = 'geometry_msgs/msg/QuaternionStamped'

_NS_PER_S = 1_000_000_000
_INT32_MIN = -(2**31)
_INT32_MAX = 2**31 - 1


@lru_cache(maxsize=1)
def jazzy_typestore() -> Typestore:
    """Return the rosbags typestore for ROS 2 Jazzy (loaded once, about 0.1 s)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class CdrBlock:
    """Serialised messages of one topic, all of the same size, in one buffer.

    Attributes:
        rows: uint8 array of shape (count, size), row i is message i's CDR bytes
            (encapsulation header included), C-contiguous.

    """

    rows: np.ndarray

    def __post_init__(self) -> None:
        """Check shape and dtype."""
        rows = self.rows
        if rows.dtype != np.uint8 or rows.ndim != 2 or not rows.flags.c_contiguous:
            msg = (
                'CdrBlock.rows must be a C-contiguous uint8 array of shape (count, size), '
                f'got dtype {rows.dtype}, shape {rows.shape}.'
            )
            raise CdrError(msg)

    @property
    def count(self) -> int:
        """Number of messages."""
        return int(self.rows.shape[0])

    @property
    def size(self) -> int:
        """Bytes per message."""
        return int(self.rows.shape[1])

    def message(self, index: int) -> bytes:
        """Return message ``index`` as bytes."""
        return self.rows[index].tobytes()

    def tolist(self) -> list[bytes]:
        """Return all messages as a list of bytes objects."""
        data = self.rows.tobytes()
        size = self.size
        return [data[i : i + size] for i in range(0, len(data), size)]

    @classmethod
    def from_messages(cls, messages: Sequence[bytes | memoryview]) -> CdrBlock:
        """Pack equal-sized serialised messages into a block.

        Raises:
            CdrError: The messages differ in size.

        """
        if not messages:
            msg = 'Cannot build a CdrBlock from zero messages without a size.'
            raise CdrError(msg)
        sizes = {len(x) for x in messages}
        if len(sizes) != 1:
            msg = f'Messages of a CdrBlock must have one size, got sizes {sorted(sizes)}.'
            raise CdrError(msg)
        data = np.frombuffer(b''.join(messages), dtype=np.uint8)
        return cls(data.reshape(len(messages), sizes.pop()))


class MessageLayout(NamedTuple):
    """Byte layout of a header + strings + float64 block message.

    All offsets count from the start of the serialised message (encapsulation header
    included), so the CDR alignment base is offset 4.

    Attributes:
        prefix: Bytes from the start to the float64 block, stamp bytes zeroed.
        nfloats: Number of float64 values in the block.
        dtype: Structured dtype of one message: ``sec`` (<i4, offset 4), ``nanosec``
            (<u4, offset 8), ``f`` (<f8 x nfloats, offset len(prefix)).
        fixed: Indices of the prefix bytes that every message must repeat exactly
            (encapsulation header, string lengths and contents; not stamp, not padding).

    """

    prefix: bytes
    nfloats: int
    dtype: np.dtype
    fixed: np.ndarray

    @property
    def size(self) -> int:
        """Bytes per message."""
        return len(self.prefix) + 8 * self.nfloats


def _cdr_string(text: str, pos: int) -> tuple[bytes, int]:
    """Serialise ``text`` as a CDR string starting at payload offset ``pos``.

    Returns the bytes (alignment padding before the length included) and the padding length.
    """
    data = text.encode()
    if b'\x00' in data:
        msg = f'String {text!r} contains a NUL byte, which CDR strings cannot carry.'
        raise CdrError(msg)
    pad = -pos % 4
    return b'\x00' * pad + (len(data) + 1).to_bytes(4, 'little') + data + b'\x00', pad


@lru_cache(maxsize=64)
def message_layout(strings: tuple[str, ...], nfloats: int) -> MessageLayout:
    """Return the layout of a message: Header stamp, ``strings`` in order, float64 block.

    Args:
        strings: frame_id, then any further strings (Odometry: child_frame_id).
        nfloats: Number of float64 values after the strings.

    """
    prefix = ENCAPSULATION_LE + b'\x00' * 8  # then builtin_interfaces/Time: int32, uint32
    fixed = list(range(4))
    for text in strings:
        data, pad = _cdr_string(text, len(prefix) - 4)
        fixed.extend(range(len(prefix) + pad, len(prefix) + len(data)))
        prefix += data
    prefix += b'\x00' * (-(len(prefix) - 4) % 8)
    dtype = np.dtype(
        {
            'names': ['sec', 'nanosec', 'f'],
            'formats': ['<i4', '<u4', ('<f8', (nfloats,))],
            'offsets': [4, 8, len(prefix)],
            'itemsize': len(prefix) + 8 * nfloats,
        }
    )
    return MessageLayout(prefix, nfloats, dtype, np.array(fixed, dtype=np.intp))


def split_stamps(stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split int64 nanosecond stamps into builtin_interfaces/Time (sec, nanosec).

    nanosec is always in [0, 1e9), so negative stamps get sec = floor(t / 1 s).

    Raises:
        CdrError: A stamp does not fit an int32 second count.

    """
    stamps = np.asarray(stamps_ns)
    if stamps.dtype.kind not in 'iu':
        msg = f'Stamps must be integer nanoseconds, got dtype {stamps.dtype}.'
        raise CdrError(msg)
    stamps = stamps.astype(np.int64, copy=False)
    sec, nanosec = np.divmod(stamps, _NS_PER_S)
    if sec.size and (sec.min() < _INT32_MIN or sec.max() > _INT32_MAX):
        msg = 'Stamps out of range: builtin_interfaces/Time.sec is an int32.'
        raise CdrError(msg)
    return sec.astype(np.int32), nanosec.astype(np.uint32)


def header_stamp_ns(message: bytes | memoryview) -> int | None:
    """The header stamp (ns) of one CDR message that starts with a std_msgs/Header, of
    either byte order (the encapsulation's second byte: 1 little endian, 0 big); None for
    one too short to hold it."""
    if len(message) < 12:
        return None
    sec, nanosec = struct.unpack_from('<iI' if message[1] == 1 else '>iI', message, 4)
    return sec * _NS_PER_S + nanosec


def header_stamps(messages: Sequence[bytes | memoryview] | CdrBlock) -> np.ndarray:
    """Header stamps (int64 ns) of little-endian CDR messages that start with a Header."""
    rows, count = _as_rows(messages)
    if count == 0:
        return np.empty(0, np.int64)
    if rows is not None:
        sec = rows[:, 4:8].copy().view('<i4')[:, 0].astype(np.int64)
        nsec = rows[:, 8:12].copy().view('<u4')[:, 0].astype(np.int64)
        return sec * _NS_PER_S + nsec
    out = np.empty(count, np.int64)
    listed = messages.tolist() if isinstance(messages, CdrBlock) else messages
    for i, m in enumerate(listed):
        out[i] = int.from_bytes(m[4:8], 'little', signed=True) * _NS_PER_S \
            + int.from_bytes(m[8:12], 'little')
    return out


def _as_rows(messages: Sequence[bytes | memoryview] | CdrBlock) -> tuple[np.ndarray | None, int]:
    """Return (rows, count): rows (N, size) uint8 when all messages have one size."""
    if isinstance(messages, CdrBlock):
        return messages.rows, messages.count
    count = len(messages)
    if count == 0:
        return None, 0
    size = len(messages[0])
    if len(set(map(len, messages))) != 1:      # (a C loop: 10 kHz of messages live)
        return None, count
    rows = np.frombuffer(b''.join(messages), dtype=np.uint8).reshape(count, size)
    return rows, count


def _read_strings(first: bytes, nstrings: int) -> tuple[str, ...] | None:
    """Read the header strings of one little-endian message, None if malformed."""
    if len(first) < 16 or first[:4] != ENCAPSULATION_LE:
        return None
    pos = 8  # payload offset
    strings = []
    for _ in range(nstrings):
        pos += -pos % 4
        start = 4 + pos
        if start + 4 > len(first):
            return None
        length = int.from_bytes(first[start : start + 4], 'little')
        end = start + 4 + length
        if length == 0 or end > len(first) or first[end - 1] != 0:
            return None
        try:
            strings.append(first[start + 4 : end - 1].decode())
        except UnicodeDecodeError:
            return None
        pos = end - 4
    return tuple(strings)


def _fast_decode(
    rows: np.ndarray | None,
    nstrings: int,
    nfloats: int,
) -> tuple[tuple[str, ...], np.ndarray, np.ndarray] | None:
    """Decode equal-sized messages sharing their strings: (strings, stamps_ns, floats).

    Returns None when the messages do not fit one layout (then use the typestore).
    """
    if rows is None or rows.shape[0] == 0:
        return None
    strings = _read_strings(rows[0].tobytes(), nstrings)
    if strings is None:
        return None
    layout = message_layout(strings, nfloats)
    if rows.shape[1] != layout.size:
        return None
    # Encapsulation header and strings must be equal in every message; stamp and
    # alignment padding may differ.
    expected = np.frombuffer(layout.prefix, dtype=np.uint8)[layout.fixed]
    if not (rows[:, layout.fixed] == expected).all():
        return None
    view = rows.view(layout.dtype)[:, 0]
    stamps = view['sec'].astype(np.int64) * _NS_PER_S + view['nanosec'].astype(np.int64)
    return strings, stamps, np.array(view['f'], dtype=np.float64)


# --------------------------------------------------------------------------- the table


class Part(NamedTuple):
    """A field of a message type: its name in the decoded arrays and as a keyword of
    ``encode_<type>``, its float64 count (0: a string) and its attribute path in a
    deserialised (rosbags) message (default: the name). A width-3 field is read there as
    x, y, z, a width-4 one as x, y, z, w, any other as a sequence."""

    name: str
    width: int = 0
    path: str = ''

    def value(self, msg: object) -> Any:
        """The field in a deserialised message."""
        return attrgetter(self.path or self.name)(msg)

    def floats(self, msg: object) -> list[float]:
        """The field's float64 values in a deserialised message."""
        v = self.value(msg)
        if self.width == 3:
            return [v.x, v.y, v.z]
        if self.width == 4:
            return [v.x, v.y, v.z, v.w]
        return list(v)


A = TypeVar('A', bound=tuple)


@dataclass(frozen=True)
class MessageType(Generic[A]):
    """A Header + strings + float64 block message type, described once.

    Attributes:
        name: ROS 2 type name, e.g. 'sensor_msgs/msg/Imu'.
        arrays: NamedTuple of decoded messages: stamps_ns, the strings, the fields.
        strings: String fields in wire order (frame_id first).
        fields: float64 fields in wire order: the block's layout.

    """

    name: str
    arrays: type[A]
    strings: tuple[Part, ...]
    fields: tuple[Part, ...]

    def __post_init__(self) -> None:
        """The arrays' attributes must be the table's fields (checked at import)."""
        names = ('stamps_ns', *(p.name for p in self.strings), *(p.name for p in self.fields))
        if tuple(getattr(self.arrays, '_fields', ())) != names:
            msg = f'{self.arrays.__name__} does not hold {names}'
            raise TypeError(msg)

    @property
    def nfloats(self) -> int:
        """Number of float64 values per message."""
        return sum(p.width for p in self.fields)

    def encode(
        self,
        stamps_ns: np.ndarray,
        strings: Sequence[str],
        values: Mapping[str, Any],
    ) -> CdrBlock:
        """Encode messages: one value of each string for all, ``values`` by field name
        ((N, width), or one row (width,) for all messages; missing or None: zeros)."""
        stamps = np.asarray(stamps_ns)
        if stamps.ndim != 1:
            msg = f'stamps_ns must have shape (N,), got {stamps.shape}.'
            raise CdrError(msg)
        count = stamps.shape[0]
        layout = message_layout(tuple(strings), self.nfloats)
        sec, nanosec = split_stamps(stamps)
        out = np.zeros(count, dtype=layout.dtype)
        raw = out.view(np.uint8).reshape(count, layout.size)
        raw[:, : len(layout.prefix)] = np.frombuffer(layout.prefix, dtype=np.uint8)
        out['sec'] = sec
        out['nanosec'] = nanosec
        block = out['f']
        col = 0
        for part in self.fields:
            value = values.get(part.name)
            if value is not None:
                arr = np.asarray(value, dtype=np.float64)
                if arr.shape == (part.width,):
                    arr = np.broadcast_to(arr, (count, part.width))
                if arr.shape != (count, part.width):
                    msg = (f'{part.name} must have shape ({count}, {part.width}) or '
                           f'({part.width},), got {arr.shape}.')
                    raise CdrError(msg)
                block[:, col : col + part.width] = arr
            col += part.width
        return CdrBlock(raw)

    def decode(self, messages: Sequence[bytes | memoryview] | CdrBlock) -> A:
        """Decode serialised messages (CDR, encapsulation included) into `arrays`.

        Equal-sized little-endian messages sharing their strings are decoded with numpy;
        anything else goes through the rosbags typestore, message by message. A string
        field is one str, or a list with one entry per message when they differ.

        Raises:
            CdrError: A message cannot be deserialised as this type.

        """
        nstrings, nfloats = len(self.strings), self.nfloats
        rows, count = _as_rows(messages)
        if count == 0:
            columns: list = [''] * nstrings
            stamps, floats = np.empty(0, np.int64), np.empty((0, nfloats), np.float64)
        elif (fast := _fast_decode(rows, nstrings, nfloats)) is not None:
            strings, stamps, floats = fast
            columns = list(strings)
        else:
            per_msg, stamps, floats = self._slow_decode(messages)
            columns = []
            for k in range(nstrings):
                column = [x[k] for x in per_msg]
                columns.append(column[0] if len(set(column)) == 1 else column)
        bounds = np.cumsum([0] + [p.width for p in self.fields]).tolist()
        blocks = [floats[:, a:b] for a, b in pairwise(bounds)]
        return self.arrays(stamps, *columns, *blocks)

    def _slow_decode(
        self, messages: Sequence[bytes | memoryview] | CdrBlock
    ) -> tuple[list[tuple[str, ...]], np.ndarray, np.ndarray]:
        """Decode with the rosbags typestore: (strings per message, stamps_ns, floats)."""
        listed = messages.tolist() if isinstance(messages, CdrBlock) else messages
        typestore = jazzy_typestore()
        count = len(listed)
        stamps = np.empty(count, dtype=np.int64)
        floats = np.empty((count, self.nfloats), dtype=np.float64)
        strings: list[tuple[str, ...]] = []
        for i, raw in enumerate(listed):
            try:
                msg: Any = typestore.deserialize_cdr(bytes(raw), self.name)
            except Exception as err:  # rosbags raises several types on bad input
                text = f'Cannot deserialise message {i} as {self.name}: {err}'
                raise CdrError(text) from err
            stamps[i] = msg.header.stamp.sec * _NS_PER_S + msg.header.stamp.nanosec
            strings.append(tuple(p.value(msg) for p in self.strings))
            floats[i] = [v for p in self.fields for v in p.floats(msg)]
        return strings, stamps, floats


def _encoder(mtype: MessageType, suffix: str) -> Callable[..., CdrBlock]:
    """``encode_<suffix>(stamps_ns, <strings>, *, <fields>=None)`` of a table entry."""
    signature = Signature(
        [Parameter('stamps_ns', Parameter.POSITIONAL_OR_KEYWORD)]
        + [Parameter(p.name, Parameter.POSITIONAL_OR_KEYWORD) for p in mtype.strings]
        + [Parameter(p.name, Parameter.KEYWORD_ONLY, default=None) for p in mtype.fields]
    )

    positional = 1 + len(mtype.strings)
    names = frozenset(p.name for p in mtype.fields)

    def encode(*args: Any, **kwargs: Any) -> CdrBlock:
        if len(args) == positional and names.issuperset(kwargs):   # the usual call
            return mtype.encode(args[0], list(args[1:]), kwargs)
        given = signature.bind(*args, **kwargs).arguments   # TypeError as for a def
        return mtype.encode(given['stamps_ns'], [given[p.name] for p in mtype.strings], given)

    encode.__signature__ = signature  # type: ignore[attr-defined]
    encode.__name__ = encode.__qualname__ = f'encode_{suffix}'
    encode.__doc__ = (
        f'Encode {mtype.name} messages: arrays as in `{mtype.arrays.__name__}`, each of '
        'shape (N, width) or one row (width,) for all messages; None gives zeros.'
    )
    return encode


# --------------------------------------------------------------------------- the types


class ImuArrays(NamedTuple):
    """sensor_msgs/msg/Imu messages as arrays (frame_id: a list per message if they differ)."""

    stamps_ns: np.ndarray                         # int64 (N,) header stamps, ns
    frame_id: str | list[str]                     # the sensor frame
    orientation: np.ndarray                       # (N, 4) x, y, z, w of frame_id in its reference
    orientation_covariance: np.ndarray            # (N, 9) row-major, rad^2; [0] == -1: none
    angular_velocity: np.ndarray                  # (N, 3) rad/s in frame_id
    angular_velocity_covariance: np.ndarray       # (N, 9) row-major, (rad/s)^2
    linear_acceleration: np.ndarray               # (N, 3) m/s^2 in frame_id (specific force)
    linear_acceleration_covariance: np.ndarray    # (N, 9) row-major, (m/s^2)^2


class OdometryArrays(NamedTuple):
    """nav_msgs/msg/Odometry messages as arrays (strings: a list per message if they differ)."""

    stamps_ns: np.ndarray             # int64 (N,) header stamps, ns
    frame_id: str | list[str]         # pose frame
    child_frame_id: str | list[str]   # twist frame
    position: np.ndarray              # (N, 3) m, child_frame_id origin in frame_id
    orientation: np.ndarray           # (N, 4) x, y, z, w of child_frame_id in frame_id
    pose_covariance: np.ndarray       # (N, 36) row-major (x, y, z, rot x, rot y, rot z)
    linear: np.ndarray                # (N, 3) m/s in child_frame_id
    angular: np.ndarray               # (N, 3) rad/s in child_frame_id
    twist_covariance: np.ndarray      # (N, 36) row-major


class AccelStampedArrays(NamedTuple):
    """geometry_msgs/msg/AccelStamped messages as arrays."""

    stamps_ns: np.ndarray         # int64 (N,) header stamps, ns
    frame_id: str | list[str]     # a list per message if they differ
    linear: np.ndarray            # (N, 3) m/s^2 in frame_id
    angular: np.ndarray           # (N, 3) rad/s^2 in frame_id


class Vector3StampedArrays(NamedTuple):
    """geometry_msgs/msg/Vector3Stamped messages as arrays."""

    stamps_ns: np.ndarray         # int64 (N,) header stamps, ns
    frame_id: str | list[str]     # a list per message if they differ
    vector: np.ndarray            # (N, 3) in frame_id, units as the topic defines


class QuaternionStampedArrays(NamedTuple):
    """geometry_msgs/msg/QuaternionStamped messages as arrays."""

    stamps_ns: np.ndarray         # int64 (N,) header stamps, ns
    frame_id: str | list[str]     # a list per message if they differ
    quaternion: np.ndarray        # (N, 4) x, y, z, w (encoding None gives zeros: not unit!)


_FRAME = Part('frame_id', 0, 'header.frame_id')
IMU_TYPE = MessageType(IMU, ImuArrays, (_FRAME,), (
    Part('orientation', 4), Part('orientation_covariance', 9),
    Part('angular_velocity', 3), Part('angular_velocity_covariance', 9),
    Part('linear_acceleration', 3), Part('linear_acceleration_covariance', 9)))
ODOMETRY_TYPE = MessageType(ODOMETRY, OdometryArrays, (_FRAME, Part('child_frame_id')), (
    Part('position', 3, 'pose.pose.position'), Part('orientation', 4, 'pose.pose.orientation'),
    Part('pose_covariance', 36, 'pose.covariance'), Part('linear', 3, 'twist.twist.linear'),
    Part('angular', 3, 'twist.twist.angular'), Part('twist_covariance', 36, 'twist.covariance')))
ACCEL_STAMPED_TYPE = MessageType(ACCEL_STAMPED, AccelStampedArrays, (_FRAME,), (
    Part('linear', 3, 'accel.linear'), Part('angular', 3, 'accel.angular')))
VECTOR3_STAMPED_TYPE = MessageType(VECTOR3_STAMPED, Vector3StampedArrays, (_FRAME,),
                                   (Part('vector', 3),))
QUATERNION_STAMPED_TYPE = MessageType(QUATERNION_STAMPED, QuaternionStampedArrays, (_FRAME,),
                                      (Part('quaternion', 4),))

TYPES: dict[str, MessageType] = {t.name: t for t in (
    IMU_TYPE, ODOMETRY_TYPE, ACCEL_STAMPED_TYPE, VECTOR3_STAMPED_TYPE, QUATERNION_STAMPED_TYPE)}
"""Every message type of this module, by ROS 2 type name."""

encode_imu = _encoder(IMU_TYPE, 'imu')
encode_odometry = _encoder(ODOMETRY_TYPE, 'odometry')
encode_accel_stamped = _encoder(ACCEL_STAMPED_TYPE, 'accel_stamped')
encode_vector3_stamped = _encoder(VECTOR3_STAMPED_TYPE, 'vector3_stamped')
encode_quaternion_stamped = _encoder(QUATERNION_STAMPED_TYPE, 'quaternion_stamped')
decode_imu = IMU_TYPE.decode
decode_odometry = ODOMETRY_TYPE.decode
decode_accel_stamped = ACCEL_STAMPED_TYPE.decode
decode_vector3_stamped = VECTOR3_STAMPED_TYPE.decode
decode_quaternion_stamped = QUATERNION_STAMPED_TYPE.decode
