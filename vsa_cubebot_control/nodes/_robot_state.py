"""robot_state_publisher's three outputs for one URDF, shared by ``state_publisher`` and ``vsa_cube_sim``.

- ``/robot_description`` (std_msgs/String, ``QoS.PLAN``: reliable, transient-local, keep-last 1,
  as robot_state_publisher offers it): the URDF text, once (latched);
- ``/tf_static`` (tf2_msgs/TFMessage, ``QoS.PLAN``, as tf2's static broadcaster): one message with
  every fixed joint (parent link -> child link), stamped at start (node clock, or a given stamp);
- ``/tf`` (tf2_msgs/TFMessage, ``QoS.TF``): :meth:`RobotStatePublishers.publish_tf`, the transform
  of every moving joint named in a joint-position map, with the given stamp, packed straight into
  CDR (:func:`..transport.messages.tf_message_bytes`).

Kinematics: :class:`..viz.robot_tree.RobotTree` (Pinocchio FK of the URDF). Lengths m, angles rad.
"""

from pathlib import Path
from typing import Mapping

from ..config_files import share_file
from ..errors import ConfigError
from ..rotations import quaternion_xyzw
from ..transport import QoS, Transport
from ..transport.messages import (Header, Quaternion, String, TFMessage, Transform, TransformStamped, Vector3,
                                  tf_message_bytes)
from ..viz.robot_tree import RobotTree
from ..topics import ROBOT_DESCRIPTION, TF, TF_STATIC


def transform_msg(stamp, parent: str, child: str, T) -> TransformStamped:
    """TransformStamped of the 4x4 pose ``T`` of ``child`` in ``parent``."""
    x, y, z, w = quaternion_xyzw(T[:3, :3])
    p = T[:3, 3]
    return TransformStamped(header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
                            transform=Transform(translation=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                                rotation=Quaternion(x=x, y=y, z=z, w=w)))


def load_description(text: str, urdf_file: str, owner: str) -> str:
    """URDF text from a ``robot_description`` text / ``urdf_file`` path parameter pair (one is needed;
    a relative path not found as given is looked up in the package share dir). ``owner`` names the
    node in the ConfigError."""
    if text.strip():
        return text
    if not urdf_file.strip():
        raise ConfigError(owner, 'set robot_description (URDF text) or urdf_file (a URDF path)')
    path = Path(urdf_file)
    if not path.is_absolute() and not path.is_file():
        path = share_file(urdf_file)
    try:
        return path.read_text(encoding='utf-8')
    except OSError as exc:
        raise ConfigError(str(path), f'cannot read the URDF: {exc.strerror or exc}') from None


class RobotStatePublishers:
    """The publishers of ``/robot_description``, ``/tf_static`` and ``/tf`` of ``urdf`` on ``t``;
    the description and the static transforms are sent at construction (latched), the static ones
    stamped ``static_stamp`` (builtin_interfaces/Time; default: the node clock now)."""

    def __init__(self, t: Transport, urdf: str, frame_prefix: str = '', static_stamp=None) -> None:
        self.t = t
        self.tree = RobotTree.from_urdf(urdf)
        self.prefix = frame_prefix
        self.description_pub = t.create_publisher(String, ROBOT_DESCRIPTION, QoS.PLAN)
        self.static_pub = t.create_publisher(TFMessage, TF_STATIC, QoS.PLAN)
        self.tf_pub = t.create_publisher(TFMessage, TF, QoS.TF)
        self.description_pub.publish(String(data=urdf))
        stamp = static_stamp if static_stamp is not None else t.now_msg()
        p = frame_prefix
        self.static_pub.publish(TFMessage(transforms=[transform_msg(stamp, p + j.parent, p + j.child, T)
                                                      for j, T in self.tree.fixed_transforms()]))

    def publish_tf(self, stamp_ns: int, positions: Mapping[str, float]) -> bool:
        """One /tf message stamped ``stamp_ns`` (ns) with the moving joints named in ``positions``
        (rad or m; other names are ignored); False (nothing sent) when none is the URDF's."""
        transforms = self.tree.joint_poses(positions)
        if not transforms:
            return False
        p = self.prefix
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        poses = [(j, xq.tolist()) for j, xq in transforms]
        self.tf_pub.publish_serialized(tf_message_bytes([(sec, nsec, p + j.parent, p + j.child, xq[:3], xq[3:])
                                                         for j, xq in poses]))
        return True
