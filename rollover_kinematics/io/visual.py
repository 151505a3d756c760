"""What a viewer (Foxglove, RViz) needs besides the data: /tf, /tf_static and a vehicle model.

* ``/tf`` (tf2_msgs/msg/TFMessage): one TransformStamped per odometry message, world ->
  base_link, the odometry's stamp, pose and frames. tf2_msgs has no PyPI wheel, so rclpy
  without a ROS install cannot publish it; it is encoded here with numpy (a whole topic is
  one uint8 array, as io/cdr.py does for the other types) and its definition comes from the
  rosbags Jazzy typestore (the bag's schema). `tf_from_odometry` turns recorded odometry
  CDR rows into /tf rows, for the graph, where the recorder and the Foxglove bridge derive
  /tf from /rollover/odometry.
* ``/tf_static`` (TFMessage, one message, transient-local): base_link -> imu_link at
  imu_position_base and base_link -> each named body point (frame = the point's name).
* ``/rollover/vehicle`` (visualization_msgs/msg/MarkerArray, one message, frame base_link,
  transient-local, frame_locked): a box of the vehicle's size with the roof, the front,
  the rear, the left side and the floor in their own colours (FACE_COLOURS, those of
  report/figures' filmstrip) and four wheels, so that the roll direction reads at a glance.

Frames are passed in by the caller (io/outputs.py names them), so this module does not
import outputs (which imports it for its table).
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from rollover_kinematics.core.params import ReconstructionParams, point_positions
from rollover_kinematics.errors import CdrError
from rollover_kinematics.io.cdr import (
    ENCAPSULATION_LE,
    CdrBlock,
    decode_odometry,
    jazzy_typestore,
    split_stamps,
)
from rollover_kinematics.io.mcap_writer import TopicArrays

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

TF_TOPIC = '/tf'
TF_STATIC_TOPIC = '/tf_static'
VEHICLE_TOPIC = '/rollover/vehicle'
TF_MESSAGE = 'tf2_msgs/msg/TFMessage'
MARKER_ARRAY = 'visualization_msgs/msg/MarkerArray'
IMU_FRAME = 'imu_link'
VEHICLE_NS = 'vehicle'
MARKER_ADD = 0                 # visualization_msgs/Marker ADD (add or replace ns/id)

DEFAULT_VEHICLE_DIMENSIONS_M = ReconstructionParams().vehicle_dimensions_m
"""Length, width, height of a mid-size car, m (the default of vehicle_dimensions_m)."""

GROUND_FRACTION = 0.4     # the CG is this fraction of the height above the ground
WHEEL_RADIUS_FRACTION = 0.22   # of the height
WHEELBASE_FRACTION = 0.6       # of the length
WHEEL_WIDTH_FRACTION = 0.12    # of the width
PLATE_M = 0.03                 # thickness of the coloured faces

FACE_COLOURS = {'roof': '#d62728', 'floor': '#333333', 'front': '#ffbf00',
                'rear': '#8c8c8c', 'left': '#9ecae1', 'right': '#6baed6', 'wheel': '#111111'}
"""RGB hex of the vehicle's faces: the one palette (report/figures' attitude filmstrip too)."""

_NS_PER_S = 1_000_000_000


# --------------------------------------------------------------------------- TFMessage
class TfLayout(NamedTuple):
    """Byte layout of a TFMessage whose transforms have fixed frames.

    Attributes:
        template: One message with zero stamps and values (header, count, strings).
        stamps: Offset of each transform's header.stamp.sec (nanosec follows).
        values: Offset of each transform's 7 float64 (translation x, y, z, rotation
            x, y, z, w).

    """

    template: bytes
    stamps: tuple[int, ...]
    values: tuple[int, ...]

    @property
    def size(self) -> int:
        """Bytes per message."""
        return len(self.template)


def _string(text: str) -> bytes:
    data = text.encode()
    if b'\x00' in data or not data:
        msg = f'Frame id {text!r} must be non-empty and free of NUL bytes.'
        raise CdrError(msg)
    return (len(data) + 1).to_bytes(4, 'little') + data + b'\x00'


@lru_cache(maxsize=64)
def tf_layout(frames: tuple[tuple[str, str], ...]) -> TfLayout:
    """Layout of a TFMessage with one transform per (parent frame, child frame).

    XCDR1: alignment counts from the byte after the 4-byte encapsulation header; strings
    are a uint32 length (NUL included), the bytes and the NUL.
    """
    body = bytearray(len(frames).to_bytes(4, 'little'))
    stamps, values = [], []
    for parent, child in frames:
        stamps.append(4 + len(body))
        body += b'\x00' * 8                         # builtin_interfaces/Time
        for text in (parent, child):
            body += b'\x00' * (-len(body) % 4) + _string(text)
        body += b'\x00' * (-len(body) % 8)
        values.append(4 + len(body))
        body += b'\x00' * 56
    return TfLayout(ENCAPSULATION_LE + bytes(body), tuple(stamps), tuple(values))


def encode_tf(
    stamps_ns: np.ndarray,
    frames: Sequence[tuple[str, str]],
    translation: np.ndarray,
    rotation: np.ndarray,
) -> CdrBlock:
    """Encode TFMessages: message i holds one transform per (parent, child) of `frames`,
    all stamped stamps_ns[i].

    Args:
        stamps_ns: int64 (N,) header stamps.
        frames: K (parent frame_id, child_frame_id) pairs.
        translation: (N, K, 3) m, child origin in parent (or (N, 3) when K == 1).
        rotation: (N, K, 4) quaternion (x, y, z, w) of child in parent (or (N, 4)).

    """
    layout = tf_layout(tuple((str(p), str(c)) for p, c in frames))
    stamps = np.asarray(stamps_ns)
    count, k = stamps.shape[0], len(layout.stamps)
    values = np.concatenate([np.asarray(translation, np.float64).reshape(count, k, 3),
                             np.asarray(rotation, np.float64).reshape(count, k, 4)], axis=2)
    sec, nanosec = split_stamps(stamps)
    time = np.empty((count, 2), np.uint32)
    time[:, 0] = sec.view(np.uint32)
    time[:, 1] = nanosec
    time_bytes = time.astype('<u4').view(np.uint8)
    rows = np.tile(np.frombuffer(layout.template, np.uint8), (count, 1))
    for j, (stamp_at, value_at) in enumerate(zip(layout.stamps, layout.values)):
        rows[:, stamp_at:stamp_at + 8] = time_bytes
        rows[:, value_at:value_at + 56] = np.ascontiguousarray(
            values[:, j], '<f8').view(np.uint8)
    return CdrBlock(rows)


def tf_from_odometry(messages: Sequence[bytes | memoryview] | CdrBlock) -> CdrBlock:
    """/tf rows for nav_msgs/Odometry CDR rows: header.frame_id -> child_frame_id, the
    odometry's stamps and poses (what `outputs`' /tf encoder writes for the same chunk)."""
    odometry = decode_odometry(messages)
    if not isinstance(odometry.frame_id, str) or not isinstance(odometry.child_frame_id, str):
        msg = 'Odometry messages with differing frames cannot become one /tf block.'
        raise CdrError(msg)
    return encode_tf(odometry.stamps_ns, [(odometry.frame_id, odometry.child_frame_id)],
                     odometry.position, odometry.orientation)


def static_transforms(stamp_ns: int, base_frame: str, children: Mapping[str, Sequence[float]],
                      ) -> CdrBlock:
    """One /tf_static message: base_frame -> each child at its position (m, base_frame
    axes), identity rotations."""
    names = list(children)
    taken = {base_frame} & set(names)
    if taken or len(set(names)) != len(names):
        msg = f'Frame names must be unique and differ from {base_frame!r}: {names}.'
        raise CdrError(msg)
    translation = np.array([children[n] for n in names], np.float64).reshape(1, -1, 3)
    rotation = np.tile([0.0, 0.0, 0.0, 1.0], (1, len(names), 1))
    return encode_tf(np.array([stamp_ns], np.int64), [(base_frame, n) for n in names],
                     translation, rotation)


# --------------------------------------------------------------------------- vehicle model
class Part(NamedTuple):
    """One marker of the vehicle model (base_link, m)."""

    name: str
    kind: str                          # 'CUBE' or 'CYLINDER'
    centre: tuple[float, float, float]
    scale: tuple[float, float, float]  # CUBE: size; CYLINDER: diameter, diameter, width
    colour: str
    axle: bool = False                 # CYLINDER turned so that its axis lies along y


def vehicle_parts(dimensions: Sequence[float]) -> list[Part]:
    """The vehicle model: a box of length x width x height (m) about the CG (mid length
    and width, GROUND_FRACTION of the height above the ground) in the right side's colour,
    its roof, front, rear, left side and floor as plates in their own colours, and four
    wheels."""
    length, width, height = (float(v) for v in dimensions)
    if not (length > 0 and width > 0 and height > 0):
        msg = f'Vehicle dimensions must be positive, got {list(dimensions)}.'
        raise CdrError(msg)
    ground = -GROUND_FRACTION * height
    radius = WHEEL_RADIUS_FRACTION * height
    bottom, top = ground + radius, ground + height       # body between axles and roof
    mid = (bottom + top) / 2
    t = min(PLATE_M, 0.1 * height)
    body_h = top - bottom - t
    c = FACE_COLOURS
    parts = [
        Part('body', 'CUBE', (0.0, 0.0, mid - t / 2), (length, width, body_h), c['right']),
        Part('roof', 'CUBE', (0.0, 0.0, top - t / 2), (length, width, t), c['roof']),
        Part('front', 'CUBE', (length / 2 + t / 2, 0.0, mid - t / 2), (t, width, body_h),
             c['front']),
        Part('rear', 'CUBE', (-length / 2 - t / 2, 0.0, mid - t / 2), (t, width, body_h),
             c['rear']),
        Part('left', 'CUBE', (0.0, width / 2 + t / 2, mid - t / 2), (length, t, body_h),
             c['left']),
        Part('floor', 'CUBE', (0.0, 0.0, bottom - t / 2), (length, width, t), c['floor']),
    ]
    wheel_w = WHEEL_WIDTH_FRACTION * width
    for x_name, x in (('front', WHEELBASE_FRACTION * length / 2),
                      ('rear', -WHEELBASE_FRACTION * length / 2)):
        for y_name, y in (('left', (width - wheel_w) / 2), ('right', -(width - wheel_w) / 2)):
            parts.append(Part(f'wheel {x_name} {y_name}', 'CYLINDER', (x, y, ground + radius),
                              (2 * radius, 2 * radius, wheel_w), c['wheel'], axle=True))
    return parts


def _rgba(colour: str, alpha: float = 1.0) -> tuple[float, float, float, float]:
    r, g, b = (int(colour[i:i + 2], 16) / 255.0 for i in (1, 3, 5))
    return (r, g, b, alpha)


def vehicle_markers(stamp_ns: int, frame_id: str, dimensions: Sequence[float]) -> CdrBlock:
    """One visualization_msgs/MarkerArray of `vehicle_parts` in `frame_id` (ns 'vehicle',
    ids 0.., ADD, lifetime 0 = forever, frame_locked: it follows /tf at the viewer's time)."""
    store = jazzy_typestore()
    types = store.types
    marker = types['visualization_msgs/msg/Marker']
    header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=int(stamp_ns // _NS_PER_S),
                                                   nanosec=int(stamp_ns % _NS_PER_S)),
        frame_id=frame_id)
    empty_header = types['std_msgs/msg/Header'](
        stamp=types['builtin_interfaces/msg/Time'](sec=0, nanosec=0), frame_id='')
    half = float(np.sqrt(0.5))
    markers = []
    for index, part in enumerate(vehicle_parts(dimensions)):
        q = (half, 0.0, 0.0, half) if part.axle else (0.0, 0.0, 0.0, 1.0)
        r, g, b, a = _rgba(part.colour)
        markers.append(marker(
            header=header, ns=VEHICLE_NS, id=index, type=getattr(marker, part.kind),
            action=MARKER_ADD,
            pose=types['geometry_msgs/msg/Pose'](
                position=types['geometry_msgs/msg/Point'](x=part.centre[0], y=part.centre[1],
                                                          z=part.centre[2]),
                orientation=types['geometry_msgs/msg/Quaternion'](x=q[0], y=q[1], z=q[2],
                                                                  w=q[3])),
            scale=types['geometry_msgs/msg/Vector3'](x=part.scale[0], y=part.scale[1],
                                                     z=part.scale[2]),
            color=types['std_msgs/msg/ColorRGBA'](r=r, g=g, b=b, a=a),
            lifetime=types['builtin_interfaces/msg/Duration'](sec=0, nanosec=0),
            frame_locked=True, points=[], colors=[], texture_resource='',
            texture=types['sensor_msgs/msg/CompressedImage'](
                header=empty_header, format='', data=np.zeros(0, np.uint8)),
            uv_coordinates=[], text=part.name, mesh_resource='',
            mesh_file=types['visualization_msgs/msg/MeshFile'](filename='',
                                                               data=np.zeros(0, np.uint8)),
            mesh_use_embedded_materials=False))
    data = store.serialize_cdr(types[MARKER_ARRAY](markers=markers), MARKER_ARRAY)
    return CdrBlock(np.frombuffer(bytes(data), np.uint8).reshape(1, -1).copy())


# --------------------------------------------------------------------------- topics
def vehicle_dimensions(params: ReconstructionParams) -> tuple[float, float, float]:
    """params.vehicle_dimensions_m (length, width, height, m)."""
    value = params.vehicle_dimensions_m
    return (float(value[0]), float(value[1]), float(value[2]))


def fixed_frames(params: ReconstructionParams, reserved: Sequence[str] = ()
                 ) -> dict[str, tuple[float, float, float]]:
    """{child frame of base_link: position (m)}: the IMU (IMU_FRAME) and the named body
    points (frame = the point's name, which must not be IMU_FRAME or one of `reserved`)."""
    frames: dict[str, tuple[float, float, float]] = {
        IMU_FRAME: (float(params.imu_position_base[0]), float(params.imu_position_base[1]),
                    float(params.imu_position_base[2]))}
    for name, at in point_positions(params).items():
        if name in frames or name in reserved:
            msg = f'Body point {name!r}: its frame would clash with frame {name!r}; rename it.'
            raise CdrError(msg)
        frames[name] = (float(at[0]), float(at[1]), float(at[2]))
    return frames


def static_topics(params: ReconstructionParams, stamp_ns: int, world_frame: str,
                  base_frame: str, log_time_ns: int | None = None) -> list[TopicArrays]:
    """/tf_static and /rollover/vehicle, one message each, stamped `stamp_ns` (the first
    sample's), logged at `log_time_ns` (default the stamp). Recorded latched
    (io/outputs.LATCHED_TOPICS)."""
    log = np.array([stamp_ns if log_time_ns is None else log_time_ns], np.int64)
    frames = fixed_frames(params, (world_frame, base_frame))
    return [TopicArrays(TF_STATIC_TOPIC, TF_MESSAGE, log,
                        static_transforms(stamp_ns, base_frame, frames)),
            TopicArrays(VEHICLE_TOPIC, MARKER_ARRAY, log,
                        vehicle_markers(stamp_ns, base_frame, vehicle_dimensions(params)))]
