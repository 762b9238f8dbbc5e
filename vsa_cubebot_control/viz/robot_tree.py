"""A URDF's kinematic tree as robot_state_publisher sees it: one transform per joint, by Pinocchio FK.

robot_state_publisher (ROS 2) publishes, for every joint of the URDF, the pose of the child link in
the parent link: fixed joints once on ``/tf_static``, moving joints on ``/tf`` for every joint state
that names them. :class:`RobotTree` computes exactly those transforms: the URDF is loaded into
Pinocchio (``buildModelFromXML``); each URDF link is a body frame there, and the transform of joint
(parent -> child) is ``oMf[parent]^-1 oMf[child]`` after forward kinematics. Joints whose value is
not given are left out of the result (as robot_state_publisher does). Lengths m, angles rad.

API: :class:`RobotTree` (``from_urdf``), :class:`UrdfJoint`, :class:`UrdfVisual`,
:func:`compose`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import List, Mapping, Optional, Sequence, Tuple

import numpy as np
import pinocchio as pin

from ..errors import InputError

MOVING = ('revolute', 'continuous', 'prismatic')


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    type: str
    parent: str
    child: str


@dataclass(frozen=True)
class UrdfVisual:
    """One ``<visual>`` of a link: ``kind`` box / cylinder / sphere, ``size`` (m: box edges (3,),
    cylinder (radius, length), sphere (radius,)), ``origin`` (4x4, in the link frame), ``rgba``."""
    link: str
    kind: str
    size: Tuple[float, ...]
    origin: np.ndarray
    rgba: Tuple[float, float, float, float]


def _floats(text: Optional[str], n: int, what: str) -> List[float]:
    values = [float(v) for v in (text or ' '.join(['0'] * n)).split()]
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise InputError(what, text, f'{n} finite numbers')
    return values


def _origin(elem: Optional[ET.Element], what: str) -> np.ndarray:
    xyz = _floats(elem.get('xyz') if elem is not None else None, 3, f'{what} origin xyz')
    roll, pitch, yaw = _floats(elem.get('rpy') if elem is not None else None, 3, f'{what} origin rpy')
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    T = np.eye(4)
    T[:3, :3] = [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                 [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                 [-sp, cp * sr, cp * cr]]
    T[:3, 3] = xyz
    return T


class RobotTree:
    """Joint transforms of a URDF (see module docstring). Build with :meth:`from_urdf`."""

    def __init__(self, urdf: str) -> None:
        if not isinstance(urdf, str) or not urdf.strip():
            raise InputError('robot_description', type(urdf).__name__, 'URDF text (non-empty)')
        try:
            root = ET.fromstring(urdf)
        except ET.ParseError as exc:
            raise InputError('robot_description', f'XML error {exc}', 'well-formed URDF XML') from None
        if root.tag != 'robot':
            raise InputError('robot_description', f'<{root.tag}>', 'a URDF whose root element is <robot>')
        self.name = root.get('name', '')
        self.links = [link.get('name') for link in root.findall('link')]
        self.joints: List[UrdfJoint] = []
        for j in root.findall('joint'):
            parent, child = j.find('parent'), j.find('child')
            if parent is None or child is None:
                raise InputError(f'joint {j.get("name")!r}', 'no parent/child', '<parent link=...> and <child link=...>')
            self.joints.append(UrdfJoint(j.get('name'), j.get('type'), parent.get('link'), child.get('link')))
        children = {j.child for j in self.joints}
        roots = [name for name in self.links if name not in children]
        if len(roots) != 1:
            raise InputError('robot_description', f'root links {roots}', 'exactly one root link (a tree)')
        self.root_link = roots[0]
        materials = {m.get('name'): m.find('color') for m in root.findall('material')}
        self.visuals: List[UrdfVisual] = []
        for link in root.findall('link'):
            for vis in link.findall('visual'):
                geom = vis.find('geometry')
                shape = geom[0] if geom is not None and len(geom) else None
                if shape is None or shape.tag not in ('box', 'cylinder', 'sphere'):
                    continue   # meshes are not drawn by the renderer
                if shape.tag == 'box':
                    size = tuple(_floats(shape.get('size'), 3, 'box size'))
                elif shape.tag == 'cylinder':
                    size = (float(shape.get('radius')), float(shape.get('length')))
                else:
                    size = (float(shape.get('radius')),)
                mat = vis.find('material')
                color = mat.find('color') if mat is not None else None
                if color is None and mat is not None:
                    color = materials.get(mat.get('name'))
                rgba = tuple(_floats(color.get('rgba'), 4, 'rgba')) if color is not None else (0.6, 0.6, 0.6, 1.0)
                self.visuals.append(UrdfVisual(link.get('name'), shape.tag, size,
                                               _origin(vis.find('origin'), f'link {link.get("name")} visual'), rgba))
        try:
            self.model = pin.buildModelFromXML(urdf)
        except (RuntimeError, ValueError) as exc:
            raise InputError('robot_description', str(exc)[:200], 'a URDF Pinocchio can load') from None
        self.data = self.model.createData()
        self._pin = pin
        self._frame = {name: self.model.getFrameId(name) for name in self.links}
        self._joint_index = {}
        for jid in range(1, self.model.njoints):
            self._joint_index[self.model.names[jid]] = (self.model.joints[jid].idx_q, self.model.joints[jid].nq)
        self.moving = [j for j in self.joints if j.type in MOVING]
        self.fixed = [j for j in self.joints if j.type not in MOVING]

    @classmethod
    def from_urdf(cls, urdf: str) -> 'RobotTree':
        return cls(urdf)

    def _configuration(self, positions: Mapping[str, float]) -> np.ndarray:
        q = self._pin.neutral(self.model)
        for name, value in positions.items():
            where = self._joint_index.get(name)
            if where is None:
                continue
            idx, nq = where
            if nq == 2:                       # continuous joint: (cos, sin)
                q[idx], q[idx + 1] = math.cos(value), math.sin(value)
            else:
                q[idx] = value
        return q

    def joint_transforms(self, positions: Mapping[str, float],
                         joints: Optional[Sequence[UrdfJoint]] = None) -> List[Tuple[UrdfJoint, np.ndarray]]:
        """(joint, 4x4 pose of its child link in its parent link) for the moving joints named in
        ``positions`` (or for ``joints``, e.g. :attr:`fixed`)."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, self._configuration(positions))
        wanted = joints if joints is not None else [j for j in self.moving if j.name in positions]
        out = []
        for j in wanted:
            T = self.data.oMf[self._frame[j.parent]].actInv(self.data.oMf[self._frame[j.child]])
            out.append((j, T.homogeneous.copy()))
        return out

    def joint_poses(self, positions: Mapping[str, float]) -> List[Tuple[UrdfJoint, np.ndarray]]:
        """As :meth:`joint_transforms` for the moving joints, each pose as (x, y, z, qx, qy, qz, qw)
        (m; unit quaternion, Pinocchio's ``SE3ToXYZQUAT``): what a TransformStamped carries."""
        pin = self._pin
        pin.framesForwardKinematics(self.model, self.data, self._configuration(positions))
        oMf = self.data.oMf
        return [(j, pin.SE3ToXYZQUAT(oMf[self._frame[j.parent]].actInv(oMf[self._frame[j.child]])))
                for j in self.moving if j.name in positions]

    def fixed_transforms(self) -> List[Tuple[UrdfJoint, np.ndarray]]:
        """The fixed joints' transforms (the /tf_static content)."""
        return self.joint_transforms({}, self.fixed)


def compose(transforms: Mapping[str, Tuple[str, np.ndarray]], frame: str, target: str) -> np.ndarray:
    """Pose (4x4) of ``frame`` in ``target`` from a child -> (parent, parent_T_child) map (a TF tree)."""
    T = np.eye(4)
    seen = 0
    while frame != target:
        if frame not in transforms or seen > 1000:
            raise InputError('frame', frame, f'a frame connected to {target!r} in the TF tree')
        parent, P = transforms[frame]
        T = P @ T
        frame = parent
        seen += 1
    return T


__all__ = ['RobotTree', 'UrdfJoint', 'UrdfVisual', 'compose', 'MOVING']
