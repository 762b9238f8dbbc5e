"""``state_publisher``: /robot_description, /tf_static and /tf from a URDF and /joint_states.

A small stand-in for ROS 2's ``robot_state_publisher`` that runs on either transport (thin node;
the publishers are :class:`._robot_state.RobotStatePublishers`, the kinematics
:class:`..viz.robot_tree.RobotTree`, Pinocchio FK of the URDF; ``vsa_cube_sim`` with ``publish_tf``
sends the same three topics from its own state instead, see doc/visualization.md):

- ``/robot_description`` (std_msgs/String, ``QoS.PLAN``: reliable, transient-local, keep-last 1,
  as robot_state_publisher offers it): the URDF text, once at start (latched);
- ``/tf_static`` (tf2_msgs/TFMessage, ``QoS.PLAN``, as tf2's static broadcaster): one message
  with every fixed joint (parent link -> child link), stamped with the node clock at start;
- ``/tf`` (tf2_msgs/TFMessage, ``QoS.TF``): for each accepted ``/joint_states`` message, the
  transform of every moving joint it names, stamped with the joint state's ``header.stamp``
  as robot_state_publisher does (sim time in the drawing graph, where 0 is the first step). Names
  the URDF does not know (the modules' motor joints) are ignored.

Parameters (robot_state_publisher's names): ``robot_description`` (URDF text) or ``urdf_file``
(a path, or a path relative to the package share dir such as ``config/urdf/vsa_cubebot.urdf``);
``publish_frequency`` (Hz, default 20, > 0): the most /tf messages per second of joint-state time
(a joint state closer than 1/publish_frequency to the last published one is skipped; a stamp
going backwards, e.g. a restarted simulation, resets this); ``frame_prefix`` (prepended to every
frame id).

Bad input (unequal name/position lengths, non-finite positions) is rejected with a diagnostic; the
node keeps its last output.
"""

import math
import sys
from typing import List, Optional

from ..bags.extract import joint_state_message
from ..errors import VsaCubebotError
from ..parameter_table import Param, ParameterTable
from ..transport import QoS, Transport, run_node
from ..transport.parameter_table import declare_table
from ..transport.messages import JointState
from ._diagnostics import OK, Diagnostics
from ._robot_state import RobotStatePublishers, load_description
from ..topics import JOINT_STATES

NODE_NAME = 'state_publisher'
#: The node's parameters (robot_state_publisher's names); the one source, see msg_docs/parameters/.
PARAMETERS = ParameterTable(NODE_NAME, (
    Param('robot_description', '', 'URDF text (or set urdf_file)', read_only=True),
    Param('urdf_file', '', 'URDF path, absolute or relative to the package share directory', read_only=True),
    Param('publish_frequency', 20.0, 'most /tf messages per second of joint-state time', 'Hz', range=(0.0, 1e6),
          exclusive_min=True),
    Param('frame_prefix', '', 'prepended to every frame id', read_only=True),
))


class StatePublisher:
    def __init__(self, transport: Transport) -> None:
        t = self.t = transport
        p = declare_table(t, PARAMETERS)
        urdf = load_description(p['robot_description'], p['urdf_file'], NODE_NAME)
        self.min_interval_ns = int(1e9 / p['publish_frequency']) - 1000      # 1 us slack for stamp round-off
        self.last_ns: Optional[int] = None
        self.published = 0
        self.diag = Diagnostics(t, f'{t.node_name}: tf')
        t.add_on_set_parameters_callback(self._on_set)
        self.robot = RobotStatePublishers(t, urdf, p['frame_prefix'])    # description + static TF, latched
        self.tree = self.robot.tree
        self.diag.set(OK, f'{self.tree.name}: waiting for /joint_states')
        # keep up to 100 joint states queued (reliable, volatile: matches any STREAM publisher): at the
        # lockstep demo's pace a 10-deep reader history overflowed now and then and lost a /tf sample
        t.create_serialized_subscription(JointState, JOINT_STATES, self._on_joint_state, QoS.TF)

    def _on_set(self, changes):
        if 'publish_frequency' in changes:     # in the table's range (declare_table's guard ran first)
            self.min_interval_ns = int(1e9 / changes['publish_frequency']) - 1000
        return True, ''

    def _on_joint_state(self, data: bytes, _info=None) -> None:
        # read straight from the CDR bytes (a full decode costs ~10x more at 200 Hz .. 1 kHz)
        try:
            ns, names, values = joint_state_message(data)
        except VsaCubebotError as exc:
            self.diag.reject('joint state', str(exc))
            return
        if len(names) != len(values):
            self.diag.reject('joint state', f'{len(names)} names but {len(values)} positions')
            return
        positions = {}
        for name, value in zip(names, values):
            if not math.isfinite(value):
                self.diag.reject('joint state', f'{name} = {value!r} is not a finite angle')
                return
            positions[name] = value
        if self.last_ns is not None and ns >= self.last_ns and ns - self.last_ns < self.min_interval_ns:
            return
        if not self.robot.publish_tf(ns, positions):
            return
        self.last_ns = ns
        self.published += 1
        if self.published == 1:
            self.diag.set(OK, f'{self.tree.name}: publishing /tf', {'moving_joints': len(self.tree.moving)})


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(StatePublisher, argv, NODE_NAME)


if __name__ == '__main__':
    sys.exit(main())
