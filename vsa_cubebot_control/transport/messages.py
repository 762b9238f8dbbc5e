"""Python mirrors of the ROS 2 (Jazzy) common_interfaces messages this package uses.

Each class is a cyclonedds ``IdlStruct`` dataclass whose DDS type name follows rmw_cyclonedds
(``sensor_msgs::msg::dds_::JointState_``) and whose fields are those of the ROS 2 ``.msg`` file in
the same order, so that ``msg.serialize()`` produces exactly the XCDR1 bytes a ROS 2 node puts
on the wire and rosbag2 stores in a bag (4-byte encapsulation header ``00 01 00 00``, then
little-endian classic CDR). Every message is default-constructible with ROS defaults (zeros,
empty strings and lists, ``Quaternion.w = 1``).

Field types in Python: integers and floats are ``int`` / ``float``; ``byte`` and ``char`` are
``int`` (0..255; rclpy uses ``bytes`` of length 1 for ``byte``, the ros backend converts), fixed
arrays of them are ``bytes`` and sequences of them lists of int (as cyclonedds-python
deserialises them; both forms are accepted when sending);
``bool`` is ``bool``; strings are ``str``; sequences are ``list`` (numpy arrays are accepted by
:func:`serialize`, which converts them with ``tolist()`` on the slow path).

Per type the registry (:func:`info`, :func:`get_type`) holds:

- ``ros_type``: ``'sensor_msgs/msg/JointState'``,
- ``definition``: the ``.msg`` text in the normalised form the rosbags Jazzy typestore carries
  (the official field and constant lines, package-qualified type names, comments and default
  values stripped; byte-for-byte what ``rosbags`` ``generate_msgdef(t, ros_version=2)`` gives
  for the root). Decision: comments are not reproduced; readers (rosbag2, rosbags, Foxglove)
  parse the text, and the RIHS01 hash does not depend on comments or defaults.
- :func:`schema_text`: the rosbag2 ``ros2msg`` schema (root text, then per dependency, in
  depth-first first-use order, a line of 80 ``=``, ``MSG: pkg/Name`` and its text),
- :func:`type_hash`: the RIHS01 type hash (``RIHS01_<sha256 hex>``) as rosidl computes it.

The module also defines the ``rmw_dds_common`` discovery types (Gid, NodeEntitiesInfo,
ParticipantEntitiesInfo) used by the dds backend for ``ros_discovery_info`` and the
``rcl_interfaces`` parameter messages used by its parameter services.

NOTE: no ``from __future__ import annotations`` here: cyclonedds needs the real annotations.
The classes come from :mod:`.idl`: cyclonedds' IDL layer without its C bindings, so that importing
this module does not load libddsc (which a node on the rclpy backend does not use).
"""

import hashlib
import json
import re
import struct
from dataclasses import dataclass, field
from typing import Any, Dict, List, Sequence, Tuple, Type, TypeVar, Union

from ..errors import InputError
from .idl import IdlStruct
from .idl import types as t

M = TypeVar('M')

# --------------------------------------------------------------------------------------------
# builtin_interfaces


@dataclass
class Time(IdlStruct, typename='builtin_interfaces::msg::dds_::Time_'):
    """A point in time: ``sec`` (s, int32) + ``nanosec`` (ns, uint32, < 1e9)."""
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


@dataclass
class Duration(IdlStruct, typename='builtin_interfaces::msg::dds_::Duration_'):
    """A time span: ``sec`` (s, int32) + ``nanosec`` (ns, uint32, < 1e9)."""
    sec: t.int32 = 0
    nanosec: t.uint32 = 0


# --------------------------------------------------------------------------------------------
# std_msgs


@dataclass
class Header(IdlStruct, typename='std_msgs::msg::dds_::Header_'):
    stamp: Time = field(default_factory=Time)
    frame_id: str = ''


@dataclass
class Bool(IdlStruct, typename='std_msgs::msg::dds_::Bool_'):
    data: bool = False


@dataclass
class Float64(IdlStruct, typename='std_msgs::msg::dds_::Float64_'):
    data: t.float64 = 0.0


@dataclass
class String(IdlStruct, typename='std_msgs::msg::dds_::String_'):
    data: str = ''


@dataclass
class ColorRGBA(IdlStruct, typename='std_msgs::msg::dds_::ColorRGBA_'):
    """Colour components 0..1 (float32)."""
    r: t.float32 = 0.0
    g: t.float32 = 0.0
    b: t.float32 = 0.0
    a: t.float32 = 0.0


@dataclass
class MultiArrayDimension(IdlStruct, typename='std_msgs::msg::dds_::MultiArrayDimension_'):
    label: str = ''
    size: t.uint32 = 0
    stride: t.uint32 = 0


@dataclass
class MultiArrayLayout(IdlStruct, typename='std_msgs::msg::dds_::MultiArrayLayout_'):
    dim: t.sequence[MultiArrayDimension] = field(default_factory=list)
    data_offset: t.uint32 = 0


@dataclass
class Float64MultiArray(IdlStruct, typename='std_msgs::msg::dds_::Float64MultiArray_'):
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: t.sequence[t.float64] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# geometry_msgs


@dataclass
class Point(IdlStruct, typename='geometry_msgs::msg::dds_::Point_'):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Vector3(IdlStruct, typename='geometry_msgs::msg::dds_::Vector3_'):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0


@dataclass
class Quaternion(IdlStruct, typename='geometry_msgs::msg::dds_::Quaternion_'):
    x: t.float64 = 0.0
    y: t.float64 = 0.0
    z: t.float64 = 0.0
    w: t.float64 = 1.0


@dataclass
class Pose(IdlStruct, typename='geometry_msgs::msg::dds_::Pose_'):
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass
class PoseStamped(IdlStruct, typename='geometry_msgs::msg::dds_::PoseStamped_'):
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass
class PointStamped(IdlStruct, typename='geometry_msgs::msg::dds_::PointStamped_'):
    header: Header = field(default_factory=Header)
    point: Point = field(default_factory=Point)


@dataclass
class Wrench(IdlStruct, typename='geometry_msgs::msg::dds_::Wrench_'):
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass
class WrenchStamped(IdlStruct, typename='geometry_msgs::msg::dds_::WrenchStamped_'):
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


@dataclass
class Vector3Stamped(IdlStruct, typename='geometry_msgs::msg::dds_::Vector3Stamped_'):
    header: Header = field(default_factory=Header)
    vector: Vector3 = field(default_factory=Vector3)


@dataclass
class Transform(IdlStruct, typename='geometry_msgs::msg::dds_::Transform_'):
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass
class TransformStamped(IdlStruct, typename='geometry_msgs::msg::dds_::TransformStamped_'):
    """Pose of ``child_frame_id`` in ``header.frame_id`` (m, unit quaternion x, y, z, w)."""
    header: Header = field(default_factory=Header)
    child_frame_id: str = ''
    transform: Transform = field(default_factory=Transform)


# --------------------------------------------------------------------------------------------
# sensor_msgs, trajectory_msgs, nav_msgs


@dataclass
class JointState(IdlStruct, typename='sensor_msgs::msg::dds_::JointState_'):
    header: Header = field(default_factory=Header)
    name: t.sequence[str] = field(default_factory=list)
    position: t.sequence[t.float64] = field(default_factory=list)
    velocity: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)


@dataclass
class JointTrajectoryPoint(IdlStruct, typename='trajectory_msgs::msg::dds_::JointTrajectoryPoint_'):
    positions: t.sequence[t.float64] = field(default_factory=list)
    velocities: t.sequence[t.float64] = field(default_factory=list)
    accelerations: t.sequence[t.float64] = field(default_factory=list)
    effort: t.sequence[t.float64] = field(default_factory=list)
    time_from_start: Duration = field(default_factory=Duration)


@dataclass
class JointTrajectory(IdlStruct, typename='trajectory_msgs::msg::dds_::JointTrajectory_'):
    header: Header = field(default_factory=Header)
    joint_names: t.sequence[str] = field(default_factory=list)
    points: t.sequence[JointTrajectoryPoint] = field(default_factory=list)


@dataclass
class Path(IdlStruct, typename='nav_msgs::msg::dds_::Path_'):
    header: Header = field(default_factory=Header)
    poses: t.sequence[PoseStamped] = field(default_factory=list)


@dataclass
class CompressedImage(IdlStruct, typename='sensor_msgs::msg::dds_::CompressedImage_'):
    header: Header = field(default_factory=Header)
    format: str = ''
    data: t.sequence[t.uint8] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# tf2_msgs, visualization_msgs


@dataclass
class TFMessage(IdlStruct, typename='tf2_msgs::msg::dds_::TFMessage_'):
    transforms: t.sequence[TransformStamped] = field(default_factory=list)


@dataclass
class UVCoordinate(IdlStruct, typename='visualization_msgs::msg::dds_::UVCoordinate_'):
    u: t.float32 = 0.0
    v: t.float32 = 0.0


@dataclass
class MeshFile(IdlStruct, typename='visualization_msgs::msg::dds_::MeshFile_'):
    filename: str = ''
    data: t.sequence[t.uint8] = field(default_factory=list)


@dataclass
class Marker(IdlStruct, typename='visualization_msgs::msg::dds_::Marker_'):
    """RViz / Foxglove marker. ``type``: ARROW 0, CUBE 1, SPHERE 2, CYLINDER 3, LINE_STRIP 4,
    LINE_LIST 5, CUBE_LIST 6, SPHERE_LIST 7, POINTS 8, TEXT_VIEW_FACING 9, MESH_RESOURCE 10,
    TRIANGLE_LIST 11, ARROW_STRIP 12; ``action``: ADD/MODIFY 0, DELETE 2, DELETEALL 3 (class constants)."""
    header: Header = field(default_factory=Header)
    ns: str = ''
    id: t.int32 = 0
    type: t.int32 = 0
    action: t.int32 = 0
    pose: Pose = field(default_factory=Pose)
    scale: Vector3 = field(default_factory=Vector3)
    color: ColorRGBA = field(default_factory=ColorRGBA)
    lifetime: Duration = field(default_factory=Duration)
    frame_locked: bool = False
    points: t.sequence[Point] = field(default_factory=list)
    colors: t.sequence[ColorRGBA] = field(default_factory=list)
    texture_resource: str = ''
    texture: CompressedImage = field(default_factory=CompressedImage)
    uv_coordinates: t.sequence[UVCoordinate] = field(default_factory=list)
    text: str = ''
    mesh_resource: str = ''
    mesh_file: MeshFile = field(default_factory=MeshFile)
    mesh_use_embedded_materials: bool = False


for _name, _value in (('ARROW', 0), ('CUBE', 1), ('SPHERE', 2), ('CYLINDER', 3), ('LINE_STRIP', 4),
                      ('LINE_LIST', 5), ('CUBE_LIST', 6), ('SPHERE_LIST', 7), ('POINTS', 8),
                      ('TEXT_VIEW_FACING', 9), ('MESH_RESOURCE', 10), ('TRIANGLE_LIST', 11), ('ARROW_STRIP', 12),
                      ('ADD', 0), ('MODIFY', 0), ('DELETE', 2), ('DELETEALL', 3)):
    setattr(Marker, _name, _value)
del _name, _value


@dataclass
class MarkerArray(IdlStruct, typename='visualization_msgs::msg::dds_::MarkerArray_'):
    markers: t.sequence[Marker] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# diagnostic_msgs, rosgraph_msgs


@dataclass
class KeyValue(IdlStruct, typename='diagnostic_msgs::msg::dds_::KeyValue_'):
    key: str = ''
    value: str = ''


@dataclass
class DiagnosticStatus(IdlStruct, typename='diagnostic_msgs::msg::dds_::DiagnosticStatus_'):
    """``level`` is a ROS ``byte`` (octet): OK 0, WARN 1, ERROR 2, STALE 3 (class constants)."""
    level: t.uint8 = 0
    name: str = ''
    message: str = ''
    hardware_id: str = ''
    values: t.sequence[KeyValue] = field(default_factory=list)


DiagnosticStatus.OK = 0
DiagnosticStatus.WARN = 1
DiagnosticStatus.ERROR = 2
DiagnosticStatus.STALE = 3


@dataclass
class DiagnosticArray(IdlStruct, typename='diagnostic_msgs::msg::dds_::DiagnosticArray_'):
    header: Header = field(default_factory=Header)
    status: t.sequence[DiagnosticStatus] = field(default_factory=list)


@dataclass
class Clock(IdlStruct, typename='rosgraph_msgs::msg::dds_::Clock_'):
    clock: Time = field(default_factory=Time)


# --------------------------------------------------------------------------------------------
# rcl_interfaces (parameter services of the dds backend)


@dataclass
class ParameterValue(IdlStruct, typename='rcl_interfaces::msg::dds_::ParameterValue_'):
    """``type``: NOT_SET 0, BOOL 1, INTEGER 2, DOUBLE 3, STRING 4, BYTE_ARRAY 5, BOOL_ARRAY 6,
    INTEGER_ARRAY 7, DOUBLE_ARRAY 8, STRING_ARRAY 9; the matching ``*_value`` field holds it."""
    type: t.uint8 = 0
    bool_value: bool = False
    integer_value: t.int64 = 0
    double_value: t.float64 = 0.0
    string_value: str = ''
    byte_array_value: t.sequence[t.uint8] = field(default_factory=list)
    bool_array_value: t.sequence[bool] = field(default_factory=list)
    integer_array_value: t.sequence[t.int64] = field(default_factory=list)
    double_array_value: t.sequence[t.float64] = field(default_factory=list)
    string_array_value: t.sequence[str] = field(default_factory=list)


@dataclass
class Parameter(IdlStruct, typename='rcl_interfaces::msg::dds_::Parameter_'):
    name: str = ''
    value: ParameterValue = field(default_factory=ParameterValue)


@dataclass
class SetParametersResult(IdlStruct, typename='rcl_interfaces::msg::dds_::SetParametersResult_'):
    successful: bool = False
    reason: str = ''


@dataclass
class FloatingPointRange(IdlStruct, typename='rcl_interfaces::msg::dds_::FloatingPointRange_'):
    from_value: t.float64 = 0.0
    to_value: t.float64 = 0.0
    step: t.float64 = 0.0


@dataclass
class IntegerRange(IdlStruct, typename='rcl_interfaces::msg::dds_::IntegerRange_'):
    from_value: t.int64 = 0
    to_value: t.int64 = 0
    step: t.uint64 = 0


@dataclass
class ParameterDescriptor(IdlStruct, typename='rcl_interfaces::msg::dds_::ParameterDescriptor_'):
    name: str = ''
    type: t.uint8 = 0
    description: str = ''
    additional_constraints: str = ''
    read_only: bool = False
    dynamic_typing: bool = False
    floating_point_range: t.sequence[FloatingPointRange, 1] = field(default_factory=list)
    integer_range: t.sequence[IntegerRange, 1] = field(default_factory=list)


@dataclass
class ListParametersResult(IdlStruct, typename='rcl_interfaces::msg::dds_::ListParametersResult_'):
    names: t.sequence[str] = field(default_factory=list)
    prefixes: t.sequence[str] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# lifecycle_msgs (the managed-node interface, see .lifecycle and .lifecycle_services)


@dataclass
class State(IdlStruct, typename='lifecycle_msgs::msg::dds_::State_'):
    """A lifecycle state: ``id`` (the ``PRIMARY_STATE_*`` / ``TRANSITION_STATE_*`` class constants)
    and its ``label`` (``'unconfigured'``, ``'inactive'``, ``'active'``, ``'finalized'``, ...)."""
    id: t.uint8 = 0
    label: str = ''


@dataclass
class Transition(IdlStruct, typename='lifecycle_msgs::msg::dds_::Transition_'):
    """A lifecycle transition: ``id`` (the ``TRANSITION_*`` class constants) and ``label``
    (``'configure'``, ``'activate'``, ``'transition_success'``, ...); a request may give either."""
    id: t.uint8 = 0
    label: str = ''


@dataclass
class TransitionDescription(IdlStruct, typename='lifecycle_msgs::msg::dds_::TransitionDescription_'):
    transition: Transition = field(default_factory=Transition)
    start_state: State = field(default_factory=State)
    goal_state: State = field(default_factory=State)


@dataclass
class TransitionEvent(IdlStruct, typename='lifecycle_msgs::msg::dds_::TransitionEvent_'):
    """One transition taken (``~/transition_event``); ``timestamp`` in ns (rcl_lifecycle sends 0)."""
    timestamp: t.uint64 = 0
    transition: Transition = field(default_factory=Transition)
    start_state: State = field(default_factory=State)
    goal_state: State = field(default_factory=State)


STATE_CONSTANTS = (
    ('PRIMARY_STATE_UNKNOWN', 0), ('PRIMARY_STATE_UNCONFIGURED', 1), ('PRIMARY_STATE_INACTIVE', 2),
    ('PRIMARY_STATE_ACTIVE', 3), ('PRIMARY_STATE_FINALIZED', 4), ('TRANSITION_STATE_CONFIGURING', 10),
    ('TRANSITION_STATE_CLEANINGUP', 11), ('TRANSITION_STATE_SHUTTINGDOWN', 12), ('TRANSITION_STATE_ACTIVATING', 13),
    ('TRANSITION_STATE_DEACTIVATING', 14), ('TRANSITION_STATE_ERRORPROCESSING', 15))
TRANSITION_CONSTANTS = (
    ('TRANSITION_CREATE', 0), ('TRANSITION_CONFIGURE', 1), ('TRANSITION_CLEANUP', 2), ('TRANSITION_ACTIVATE', 3),
    ('TRANSITION_DEACTIVATE', 4), ('TRANSITION_UNCONFIGURED_SHUTDOWN', 5), ('TRANSITION_INACTIVE_SHUTDOWN', 6),
    ('TRANSITION_ACTIVE_SHUTDOWN', 7), ('TRANSITION_DESTROY', 8),
    ('TRANSITION_ON_CONFIGURE_SUCCESS', 10), ('TRANSITION_ON_CONFIGURE_FAILURE', 11),
    ('TRANSITION_ON_CONFIGURE_ERROR', 12), ('TRANSITION_ON_CLEANUP_SUCCESS', 20),
    ('TRANSITION_ON_CLEANUP_FAILURE', 21), ('TRANSITION_ON_CLEANUP_ERROR', 22),
    ('TRANSITION_ON_ACTIVATE_SUCCESS', 30), ('TRANSITION_ON_ACTIVATE_FAILURE', 31),
    ('TRANSITION_ON_ACTIVATE_ERROR', 32), ('TRANSITION_ON_DEACTIVATE_SUCCESS', 40),
    ('TRANSITION_ON_DEACTIVATE_FAILURE', 41), ('TRANSITION_ON_DEACTIVATE_ERROR', 42),
    ('TRANSITION_ON_SHUTDOWN_SUCCESS', 50), ('TRANSITION_ON_SHUTDOWN_FAILURE', 51),
    ('TRANSITION_ON_SHUTDOWN_ERROR', 52), ('TRANSITION_ON_ERROR_SUCCESS', 60), ('TRANSITION_ON_ERROR_FAILURE', 61),
    ('TRANSITION_ON_ERROR_ERROR', 62), ('TRANSITION_CALLBACK_SUCCESS', 97), ('TRANSITION_CALLBACK_FAILURE', 98),
    ('TRANSITION_CALLBACK_ERROR', 99))
for _cls, _constants in ((State, STATE_CONSTANTS), (Transition, TRANSITION_CONSTANTS)):
    for _name, _value in _constants:
        setattr(_cls, _name, _value)
del _cls, _constants, _name, _value


# --------------------------------------------------------------------------------------------
# rmw_dds_common (ROS graph discovery, topic ``ros_discovery_info``)


@dataclass
class Gid(IdlStruct, typename='rmw_dds_common::msg::dds_::Gid_'):
    """A 16-byte global id of a DDS entity (ROS ``char[16]``; ``bytes`` of length 16)."""
    data: t.array[t.uint8, 16] = bytes(16)


@dataclass
class NodeEntitiesInfo(IdlStruct, typename='rmw_dds_common::msg::dds_::NodeEntitiesInfo_'):
    node_namespace: t.bounded_str[256] = ''
    node_name: t.bounded_str[256] = ''
    reader_gid_seq: t.sequence[Gid] = field(default_factory=list)
    writer_gid_seq: t.sequence[Gid] = field(default_factory=list)


@dataclass
class ParticipantEntitiesInfo(IdlStruct, typename='rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_'):
    gid: Gid = field(default_factory=Gid)
    node_entities_info_seq: t.sequence[NodeEntitiesInfo] = field(default_factory=list)


# --------------------------------------------------------------------------------------------
# Registry: ROS names, definitions, schemas, hashes

_DEFINITIONS: Tuple[Tuple[type, str, str], ...] = (
    (Time, 'builtin_interfaces/msg/Time', 'int32 sec\nuint32 nanosec\n'),
    (Duration, 'builtin_interfaces/msg/Duration', 'int32 sec\nuint32 nanosec\n'),
    (Header, 'std_msgs/msg/Header', 'builtin_interfaces/Time stamp\nstring frame_id\n'),
    (Bool, 'std_msgs/msg/Bool', 'bool data\n'),
    (Float64, 'std_msgs/msg/Float64', 'float64 data\n'),
    (String, 'std_msgs/msg/String', 'string data\n'),
    (MultiArrayDimension, 'std_msgs/msg/MultiArrayDimension',
     'string label\nuint32 size\nuint32 stride\n'),
    (MultiArrayLayout, 'std_msgs/msg/MultiArrayLayout',
     'std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n'),
    (Float64MultiArray, 'std_msgs/msg/Float64MultiArray',
     'std_msgs/MultiArrayLayout layout\nfloat64[] data\n'),
    (Point, 'geometry_msgs/msg/Point', 'float64 x\nfloat64 y\nfloat64 z\n'),
    (Vector3, 'geometry_msgs/msg/Vector3', 'float64 x\nfloat64 y\nfloat64 z\n'),
    (Quaternion, 'geometry_msgs/msg/Quaternion', 'float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n'),
    (Pose, 'geometry_msgs/msg/Pose',
     'geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n'),
    (PoseStamped, 'geometry_msgs/msg/PoseStamped', 'std_msgs/Header header\ngeometry_msgs/Pose pose\n'),
    (PointStamped, 'geometry_msgs/msg/PointStamped',
     'std_msgs/Header header\ngeometry_msgs/Point point\n'),
    (Wrench, 'geometry_msgs/msg/Wrench', 'geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n'),
    (WrenchStamped, 'geometry_msgs/msg/WrenchStamped',
     'std_msgs/Header header\ngeometry_msgs/Wrench wrench\n'),
    (JointState, 'sensor_msgs/msg/JointState',
     'std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n'),
    (JointTrajectoryPoint, 'trajectory_msgs/msg/JointTrajectoryPoint',
     'float64[] positions\nfloat64[] velocities\nfloat64[] accelerations\nfloat64[] effort\n'
     'builtin_interfaces/Duration time_from_start\n'),
    (JointTrajectory, 'trajectory_msgs/msg/JointTrajectory',
     'std_msgs/Header header\nstring[] joint_names\ntrajectory_msgs/JointTrajectoryPoint[] points\n'),
    (Path, 'nav_msgs/msg/Path', 'std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n'),
    (ColorRGBA, 'std_msgs/msg/ColorRGBA', 'float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n'),
    (Vector3Stamped, 'geometry_msgs/msg/Vector3Stamped', 'std_msgs/Header header\ngeometry_msgs/Vector3 vector\n'),
    (Transform, 'geometry_msgs/msg/Transform',
     'geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n'),
    (TransformStamped, 'geometry_msgs/msg/TransformStamped',
     'std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n'),
    (TFMessage, 'tf2_msgs/msg/TFMessage', 'geometry_msgs/TransformStamped[] transforms\n'),
    (CompressedImage, 'sensor_msgs/msg/CompressedImage', 'std_msgs/Header header\nstring format\nuint8[] data\n'),
    (UVCoordinate, 'visualization_msgs/msg/UVCoordinate', 'float32 u\nfloat32 v\n'),
    (MeshFile, 'visualization_msgs/msg/MeshFile', 'string filename\nuint8[] data\n'),
    (Marker, 'visualization_msgs/msg/Marker',
     'int32 ARROW=0\nint32 CUBE=1\nint32 SPHERE=2\nint32 CYLINDER=3\nint32 LINE_STRIP=4\nint32 LINE_LIST=5\nint32 CUBE_LIST=6\nint32 SPHERE_LIST=7\nint32 POINTS=8\nint32 TEXT_VIEW_FACING=9\nint32 MESH_RESOURCE=10\nint32 TRIANGLE_LIST=11\nint32 ARROW_STRIP=12\nint32 ADD=0\nint32 MODIFY=0\nint32 DELETE=2\nint32 DELETEALL=3\n'
     'std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n'
     'geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nbuiltin_interfaces/Duration lifetime\n'
     'bool frame_locked\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring texture_resource\n'
     'sensor_msgs/CompressedImage texture\nvisualization_msgs/UVCoordinate[] uv_coordinates\nstring text\n'
     'string mesh_resource\nvisualization_msgs/MeshFile mesh_file\nbool mesh_use_embedded_materials\n'),
    (MarkerArray, 'visualization_msgs/msg/MarkerArray', 'visualization_msgs/Marker[] markers\n'),
    (KeyValue, 'diagnostic_msgs/msg/KeyValue', 'string key\nstring value\n'),
    (DiagnosticStatus, 'diagnostic_msgs/msg/DiagnosticStatus',
     'byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\n'
     'string hardware_id\ndiagnostic_msgs/KeyValue[] values\n'),
    (DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray',
     'std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n'),
    (Clock, 'rosgraph_msgs/msg/Clock', 'builtin_interfaces/Time clock\n'),
    (ParameterValue, 'rcl_interfaces/msg/ParameterValue',
     'uint8 type\nbool bool_value\nint64 integer_value\nfloat64 double_value\nstring string_value\n'
     'byte[] byte_array_value\nbool[] bool_array_value\nint64[] integer_array_value\n'
     'float64[] double_array_value\nstring[] string_array_value\n'),
    (Parameter, 'rcl_interfaces/msg/Parameter', 'string name\nrcl_interfaces/ParameterValue value\n'),
    (SetParametersResult, 'rcl_interfaces/msg/SetParametersResult', 'bool successful\nstring reason\n'),
    (FloatingPointRange, 'rcl_interfaces/msg/FloatingPointRange',
     'float64 from_value\nfloat64 to_value\nfloat64 step\n'),
    (IntegerRange, 'rcl_interfaces/msg/IntegerRange', 'int64 from_value\nint64 to_value\nuint64 step\n'),
    (ParameterDescriptor, 'rcl_interfaces/msg/ParameterDescriptor',
     'string name\nuint8 type\nstring description\nstring additional_constraints\nbool read_only\n'
     'bool dynamic_typing\nrcl_interfaces/FloatingPointRange[<=1] floating_point_range\n'
     'rcl_interfaces/IntegerRange[<=1] integer_range\n'),
    (ListParametersResult, 'rcl_interfaces/msg/ListParametersResult', 'string[] names\nstring[] prefixes\n'),
    (State, 'lifecycle_msgs/msg/State',
     ''.join(f'uint8 {k}={v}\n' for k, v in STATE_CONSTANTS) + 'uint8 id\nstring label\n'),
    (Transition, 'lifecycle_msgs/msg/Transition',
     ''.join(f'uint8 {k}={v}\n' for k, v in TRANSITION_CONSTANTS) + 'uint8 id\nstring label\n'),
    (TransitionDescription, 'lifecycle_msgs/msg/TransitionDescription',
     'lifecycle_msgs/Transition transition\nlifecycle_msgs/State start_state\nlifecycle_msgs/State goal_state\n'),
    (TransitionEvent, 'lifecycle_msgs/msg/TransitionEvent',
     'uint64 timestamp\nlifecycle_msgs/Transition transition\nlifecycle_msgs/State start_state\n'
     'lifecycle_msgs/State goal_state\n'),
    (Gid, 'rmw_dds_common/msg/Gid', 'char[16] data\n'),
    (NodeEntitiesInfo, 'rmw_dds_common/msg/NodeEntitiesInfo',
     'string<=256 node_namespace\nstring<=256 node_name\nrmw_dds_common/Gid[] reader_gid_seq\n'
     'rmw_dds_common/Gid[] writer_gid_seq\n'),
    (ParticipantEntitiesInfo, 'rmw_dds_common/msg/ParticipantEntitiesInfo',
     'rmw_dds_common/Gid gid\nrmw_dds_common/NodeEntitiesInfo[] node_entities_info_seq\n'),
)

#: rosidl field type ids (type_description_interfaces/FieldType), before the array offsets.
_TYPE_IDS = {
    'int8': 2, 'uint8': 3, 'int16': 4, 'uint16': 5, 'int32': 6, 'uint32': 7, 'int64': 8,
    'uint64': 9, 'float32': 10, 'float64': 11, 'char': 13, 'wchar': 14, 'bool': 15, 'byte': 16,
    'string': 17, 'wstring': 18,
}
_BOUNDED_STRING = 21
_FIELD_RE = re.compile(r'^(?P<type>[A-Za-z0-9_/]+)(?P<bound><=\d+)?(?P<array>\[(?:<=)?\d*\])?\s+'
                       r'(?P<name>[a-z][a-z0-9_]*)\s*$')


@dataclass(frozen=True)
class FieldSpec:
    """One field of a .msg: ``base`` is a primitive or a ``pkg/msg/Name``; ``array`` is
    ``None`` (scalar), ``('seq', 0)`` unbounded, ``('seq', n)`` bounded or ``('fixed', n)``."""
    name: str
    base: str
    string_bound: int
    array: Any


@dataclass(frozen=True)
class MessageInfo:
    """Registry entry of one message type."""
    cls: type
    ros_type: str
    dds_type: str
    definition: str
    fields: Tuple[FieldSpec, ...]

    @property
    def dependencies(self) -> Tuple[str, ...]:
        """ROS names of the directly nested message types, in field order, without repeats."""
        seen: List[str] = []
        for f in self.fields:
            if '/' in f.base and f.base not in seen:
                seen.append(f.base)
        return tuple(seen)


def _full_name(short: str) -> str:
    """'std_msgs/Header' -> 'std_msgs/msg/Header' (primitives and full names such as
    'rosbag2_interfaces/srv/Pause_Request' unchanged)."""
    if '/' not in short or short.count('/') == 2:
        return short
    pkg, name = short.split('/')[0], short.split('/')[-1]
    return f'{pkg}/msg/{name}'


def _parse_fields(text: str, source: str) -> Tuple[FieldSpec, ...]:
    fields = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line or '=' in line.replace('<=', ''):
            continue  # blank, comment or constant
        match = _FIELD_RE.match(line)
        if not match:
            raise ValueError(f'{source}: cannot parse field line {line!r}')
        array = None
        if match['array']:
            inner = match['array'][1:-1]
            if inner == '':
                array = ('seq', 0)
            elif inner.startswith('<='):
                array = ('seq', int(inner[2:]))
            else:
                array = ('fixed', int(inner))
        bound = int(match['bound'][2:]) if match['bound'] else 0
        fields.append(FieldSpec(match['name'], _full_name(match['type']), bound, array))
    return tuple(fields)


_BY_ROS: Dict[str, MessageInfo] = {}
_BY_CLS: Dict[type, MessageInfo] = {}


def register(cls: type, ros_type: str, definition: str) -> MessageInfo:
    """Add a mirror (an IdlStruct class) with its ROS name and normalised .msg text to the
    registry; used here and by :mod:`.services` for the parts of service types."""
    entry = MessageInfo(cls, ros_type, cls.__idl_typename__, definition, _parse_fields(definition, ros_type))
    _BY_ROS[ros_type] = entry
    _BY_CLS[cls] = entry
    cls.__ros_type__ = ros_type
    return entry


for _cls, _ros, _text in _DEFINITIONS:
    register(_cls, _ros, _text)
del _cls, _ros, _text

TypeRef = Union[str, type, Any]


def info(msg_type: TypeRef) -> MessageInfo:
    """Registry entry for a ROS name (``'sensor_msgs/msg/JointState'``, also
    ``'sensor_msgs/JointState'``), a message class or a message instance."""
    if isinstance(msg_type, str):
        entry = _BY_ROS.get(_full_name(msg_type))
        if entry is None:
            raise InputError('message type', msg_type, 'one of ' + ', '.join(sorted(_BY_ROS)))
        return entry
    cls = msg_type if isinstance(msg_type, type) else type(msg_type)
    entry = _BY_CLS.get(cls)
    if entry is None:
        raise InputError('message type', getattr(cls, '__name__', repr(cls)),
                         'a class of vsa_cubebot_control.transport.messages')
    return entry


def get_type(ros_type: str) -> type:
    """The message class for a ROS type name, e.g. ``get_type('std_msgs/msg/Bool') is Bool``."""
    return info(ros_type).cls


def ros_type_name(msg_type: TypeRef) -> str:
    """``'sensor_msgs/msg/JointState'`` for the class, an instance or a name."""
    return info(msg_type).ros_type


def dds_type_name(msg_type: TypeRef) -> str:
    """``'sensor_msgs::msg::dds_::JointState_'``."""
    return info(msg_type).dds_type


def all_types() -> List[str]:
    """ROS names of every registered type (sorted), including rmw_dds_common's."""
    return sorted(_BY_ROS)


def definition(msg_type: TypeRef) -> str:
    """The type's own ``.msg`` text (normalised form, see module docstring)."""
    return info(msg_type).definition


def _closure(root: str) -> List[str]:
    """Dependencies of ``root``, depth-first in order of first use (rosbag2 / rosbags order)."""
    order: List[str] = []

    def visit(name: str) -> None:
        for dep in _BY_ROS[name].dependencies:
            if dep not in order and dep != root:
                order.append(dep)
                visit(dep)
    visit(root)
    return order


def schema_text(msg_type: TypeRef) -> str:
    """rosbag2 ``ros2msg`` schema: root text + per dependency ``'='*80``, ``MSG: pkg/Name``, text."""
    root = info(msg_type).ros_type
    parts = [_BY_ROS[root].definition]
    for dep in _closure(root):
        pkg, _, name = dep.split('/')
        parts.append('=' * 80 + f'\nMSG: {pkg}/{name}\n' + _BY_ROS[dep].definition)
    return ''.join(parts)


def _type_description(name: str, specs: Tuple[FieldSpec, ...] = ()) -> Dict[str, Any]:
    fields = []
    specs = specs or _BY_ROS[name].fields or (FieldSpec('structure_needs_at_least_one_member', 'uint8', 0, None),)
    for f in specs:
        offset, capacity = 0, 0
        if f.array is not None:
            kind, capacity = f.array
            offset = 48 if kind == 'fixed' else (96 if capacity else 144)
        nested = ''
        if '/' in f.base:
            type_id, nested = 1, f.base
        elif f.base == 'string' and f.string_bound:
            type_id = _BOUNDED_STRING
        else:
            type_id = _TYPE_IDS[f.base]
        fields.append({'name': f.name, 'type': {'type_id': offset + type_id, 'capacity': capacity,
                                               'string_capacity': f.string_bound,
                                               'nested_type_name': nested}})
    return {'type_name': name, 'fields': fields}


_HASHES: Dict[str, str] = {}


def _rihs01(document: Dict[str, Any]) -> str:
    return 'RIHS01_' + hashlib.sha256(json.dumps(document, separators=(', ', ': ')).encode()).hexdigest()


def composite_type_hash(type_name: str, definition: str) -> str:
    """RIHS01 hash of a type that is not a registered message, given its field text over
    registered types: a service (``request_message``, ``response_message``, ``event_message``)."""
    specs = _parse_fields(definition, type_name)
    referenced: List[str] = []
    for f in specs:
        for name in [f.base] + _closure(f.base) if '/' in f.base else []:
            if name not in referenced:
                referenced.append(name)
    return _rihs01({'type_description': _type_description(type_name, specs),
                    'referenced_type_descriptions': [_type_description(n) for n in sorted(referenced)]})


def type_hash(msg_type: TypeRef) -> str:
    """RIHS01 type hash, ``'RIHS01_' + sha256 hex`` of the rosidl type description JSON."""
    root = info(msg_type).ros_type
    cached = _HASHES.get(root)
    if cached is None:
        document = {
            'type_description': _type_description(root),
            'referenced_type_descriptions': [_type_description(n) for n in sorted(_closure(root))],
        }
        cached = _HASHES[root] = _rihs01(document)
    return cached


# --------------------------------------------------------------------------------------------
# CDR


def _normalise(value: Any) -> Any:
    """Replace numpy arrays / scalars / tuples inside a message by plain Python values, in place."""
    if isinstance(value, IdlStruct):
        for name in value.__dataclass_fields__:
            setattr(value, name, _normalise(getattr(value, name)))
        return value
    if hasattr(value, 'tolist'):  # numpy array or scalar
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_normalise(v) for v in value]
    return value


def serialize(msg: Any) -> bytes:
    """XCDR1 bytes with the 4-byte encapsulation header (``00 01 00 00``), as on the wire / in bags.

    Numpy arrays in sequence fields are converted (on a slower retry path); the message is then
    modified in place to hold lists.
    """
    info(msg)  # type check: only registered types cross the wire
    try:
        return msg.serialize()
    except Exception:
        _normalise(msg)
        return msg.serialize()


def tf_message_bytes(transforms: Sequence[Tuple[int, int, str, str, Sequence[float], Sequence[float]]]) -> bytes:
    """CDR bytes of a tf2_msgs/TFMessage, packed directly (the generic serializer takes ~1 ms for a
    4-transform message in Python; this ~10 us). Each entry: ``(sec, nanosec, frame_id,
    child_frame_id, (x, y, z) m, (qx, qy, qz, qw))``. Equal to :func:`serialize` of the mirror
    (tested against it and against rosbags). The layout (names, padding) of a frame-name list is
    built once and kept (:func:`_tf_layout`): a publisher sends the same frames every time."""
    layout, blocks = _tf_layout(tuple((t[2], t[3]) for t in transforms))
    values: List[Any] = []
    add, floats = values.extend, map
    for (sec, nsec, _, _, xyz, q), block in zip(transforms, blocks):
        add((int(sec), int(nsec), block))
        add(floats(float, xyz))
        add(floats(float, q))
    return layout.pack(b'\x00\x01\x00\x00', len(blocks), *values)


_TF_LAYOUTS: Dict[Tuple[Tuple[str, str], ...], Tuple[struct.Struct, List[bytes]]] = {}


def _tf_layout(frames: Tuple[Tuple[str, str], ...]) -> Tuple[struct.Struct, List[bytes]]:
    """(struct of a whole TFMessage with these (frame_id, child_frame_id) pairs, their CDR name blocks):
    per transform ``iI`` stamp, the two strings as one ``s`` field, pad, ``7d`` pose."""
    found = _TF_LAYOUTS.get(frames)
    if found is not None:
        return found
    fmt, blocks, off = ['<4sI'], [], 4        # payload offset after the sequence length
    for names in frames:
        fmt.append('x' * (-off % 4) + 'iI')
        off += -off % 4 + 8
        block = b''
        for name in names:
            raw = name.encode('utf-8')
            pad = -(off + len(block)) % 4
            block += bytes(pad) + _U32.pack(len(raw) + 1) + raw + b'\x00'
        blocks.append(block)
        off += len(block)
        fmt.append(f'{len(block)}s' + 'x' * (-off % 8) + '7d')
        off += -off % 8 + 56
    found = (struct.Struct(''.join(fmt)), blocks)
    if len(_TF_LAYOUTS) < 256:                 # bounded: a node has a few frame lists
        _TF_LAYOUTS[frames] = found
    return found


def vector3_stamped_bytes(sec: int, nanosec: int, frame_id: str, xyz: Sequence[float]) -> bytes:
    """CDR bytes of a geometry_msgs/Vector3Stamped, packed directly (see :func:`tf_message_bytes`)."""
    out = bytearray(b'\x00\x01\x00\x00')
    raw = frame_id.encode('utf-8')
    out += _TIME.pack(int(sec), int(nanosec)) + _U32.pack(len(raw) + 1) + raw + b'\x00'
    _align(out, 8)
    out += _THREE_F64.pack(*(float(v) for v in xyz))
    return bytes(out)


_U32 = struct.Struct('<I')
_TIME = struct.Struct('<iI')
_THREE_F64 = struct.Struct('<3d')
_SEVEN_F64 = struct.Struct('<7d')


def _align(buf: bytearray, n: int) -> None:
    """Pad ``buf`` so that the CDR payload (after the 4-byte encapsulation header) is ``n``-aligned."""
    pad = (-(len(buf) - 4)) % n
    if pad:
        buf += bytes(pad)


#: CDR encapsulation identifiers accepted by :func:`deserialize` (plain CDR, big/little endian)
_CDR_HEADERS = (b'\x00\x00', b'\x00\x01')


def deserialize(msg_type: Union[str, Type[M]], data: Union[bytes, bytearray, memoryview]) -> M:
    """Inverse of :func:`serialize` for a ROS type name or message class.

    Raises:
        InputError: ``data`` is not a complete CDR message of that type (no 4-byte encapsulation
            header, an unknown encapsulation, or too short for its fields). An empty buffer is
            an error, never a default message.
    """
    entry = info(msg_type)
    raw = bytes(data)
    field_name = f'{entry.ros_type} CDR data'
    allowed = 'a 4-byte CDR header (00 01 00 00) followed by the complete message'
    if len(raw) < 4 or raw[:2] not in _CDR_HEADERS:
        raise InputError(field_name, f'{len(raw)} bytes starting {raw[:4].hex() or "(empty)"}', allowed)
    try:
        return entry.cls.deserialize(raw)
    except Exception as exc:  # struct.error, IndexError, UnicodeDecodeError ... from the decoder
        raise InputError(field_name, f'{len(raw)} bytes', allowed, f'{type(exc).__name__}: {exc}') from None


def copy_message(msg: M) -> M:
    """A deep copy (through CDR)."""
    return type(msg).deserialize(serialize(msg))


__all__ = [
    'Time', 'Duration', 'Header', 'Bool', 'Float64', 'String', 'MultiArrayDimension',
    'MultiArrayLayout', 'Float64MultiArray', 'Point', 'Vector3', 'Quaternion', 'Pose', 'PoseStamped',
    'PointStamped', 'Wrench', 'WrenchStamped', 'JointState', 'JointTrajectoryPoint', 'JointTrajectory',
    'Path', 'KeyValue', 'DiagnosticStatus', 'DiagnosticArray', 'Clock', 'Gid', 'NodeEntitiesInfo',
    'ParameterValue', 'Parameter', 'SetParametersResult', 'FloatingPointRange', 'IntegerRange',
    'ParameterDescriptor', 'ListParametersResult', 'State', 'Transition', 'TransitionDescription', 'TransitionEvent',
    'ParticipantEntitiesInfo', 'MessageInfo', 'FieldSpec', 'info', 'get_type', 'ros_type_name',
    'dds_type_name', 'all_types', 'definition', 'schema_text', 'type_hash', 'composite_type_hash',
    'serialize', 'deserialize',
    'copy_message',
]
