"""Transport-floor stand-in for the servo in ``bench_servo_loop.py``: answers every joint state at once.

Same topics, QoS, reader depth, receive path (the joint state decoded straight into arrays),
command layout (source stamp) and process structure as
``cartesian_stiffness_servo`` with trigger joint_state, but no control law: the command is the
gravity torque of the sim's start configuration (Nm, computed once), so the arm roughly holds
still. What this loop misses is what the machine, the two DDS hops and the Python message
handling miss by themselves; the servo's own share is the difference::

    python bench/loop_echo_node.py --transport dds [--ros-args -p arm:=k1607 -p busy_us:=0.0 -p busy_after_us:=0.0]

``busy_us`` / ``busy_after_us`` > 0: spin that long on the CPU before / after each answer (a stand-in
for the servo's compute, most of which comes after its write: what a partner with the servo's CPU
time but none of its code misses).
"""

import os
import sys
import time

import numpy as np
import pinocchio as pin

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from vsa_cubebot_control.arm_setup import load_arm  # noqa: E402
from vsa_cubebot_control.nodes._effort_commands import command_dimension, command_label  # noqa: E402
from vsa_cubebot_control.nodes._realtime import freeze_startup_objects  # noqa: E402
from vsa_cubebot_control.transport import QoS, Transport, run_node  # noqa: E402
from vsa_cubebot_control.transport.fixed_cdr import decode_joint_state_arrays  # noqa: E402
from vsa_cubebot_control.transport.messages import Float64MultiArray, JointState, MultiArrayLayout  # noqa: E402


class LoopEchoNode:
    """/joint_states -> constant gravity command on /effort_controller/commands, stamp passed on."""

    def __init__(self, transport: Transport) -> None:
        arm = transport.declare_parameter('arm', 'k1607', description='arm set-up (start configuration figure3)')
        busy_us = transport.declare_parameter('busy_us', 0.0, description='busy CPU time before each answer (us)',
                                              range_=(0.0, 900.0))
        busy_after_us = transport.declare_parameter('busy_after_us', 0.0, range_=(0.0, 900.0),
                                                    description='busy CPU time after each answer (us)')
        self._busy_s, self._busy_after_s = busy_us * 1e-6, busy_after_us * 1e-6
        setup = load_arm(arm)
        model = setup.robot.model
        self.n = model.nv
        gravity = pin.computeGeneralizedGravity(model, model.createData(), setup.configurations['figure3'])
        self._msg = Float64MultiArray(layout=MultiArrayLayout(dim=[command_dimension(self.n, 0)]),
                                      data=np.asarray(gravity, dtype=float).tolist())
        self.pub = transport.create_publisher(Float64MultiArray, '/effort_controller/commands', QoS.COMMAND)
        # the servo's own receive path: the joint state read straight into arrays
        transport.create_subscription(JointState, '/joint_states', self._on_joint_state, QoS.LATEST,
                                      decode=decode_joint_state_arrays)
        freeze_startup_objects()

    def _on_joint_state(self, msg) -> None:
        stamp = msg.sec * 1_000_000_000 + msg.nanosec                          # (a fixed_cdr.JointStateArrays)
        if self._busy_s:
            spin(self._busy_s)
        self._msg.layout.dim[0].label = command_label(stamp)                   # as the servo does
        self.pub.publish(self._msg)
        if self._busy_after_s:
            spin(self._busy_after_s)


def spin(seconds: float) -> None:
    """Busy CPU time (s), no sleeping."""
    until = time.perf_counter() + seconds
    while time.perf_counter() < until:
        pass


if __name__ == '__main__':
    sys.exit(run_node(LoopEchoNode, sys.argv[1:], 'loop_echo'))
