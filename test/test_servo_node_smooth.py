"""The servo node's wiring of smooth commands, null-space stiffness, joint limits and the effort cap
(issue 15, items 2 and 3): parameters declared off by default, forwarded to the core, validated."""

import math
import random

import numpy as np
import pytest

from vsa_cubebot_control.arm_setup import load_arm

NEW = {'target_time_constant': 0.0, 'target_velocity_limit': math.inf, 'target_angular_velocity_limit': math.inf,
       'stiffness_time_constant': 0.0, 'stiffness_rate_limit': math.inf, 'rotational_stiffness_rate_limit': math.inf,
       'null_space_stiffness': [0.0] * 7, 'null_space_damping': [0.0] * 7, 'joint_limit_margin': 0.1,
       'joint_limit_stiffness': [0.0] * 7, 'joint_limit_damping': [0.0] * 7, 'cap_torque_at_effort_limit': True}


@pytest.fixture(scope='module')
def node():
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    from vsa_cubebot_control.transport import create_transport
    tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=random.SystemRandom().randint(1, 200))
    n = CartesianStiffnessServoNode(tr)
    sent = []
    n.cmd_pub.publish = lambda m: sent.append(np.array(m.data))
    n.sent = sent
    try:
        yield n
    finally:
        tr.shutdown()


def _state(node, q):
    from vsa_cubebot_control.nodes._stamps import time_msg
    from vsa_cubebot_control.transport.messages import Header, JointState
    node._on_joint_state(JointState(header=Header(stamp=time_msg(node.t.now_ns())), name=list(node.joints),
                                    position=[float(v) for v in q], velocity=[0.0] * 7))


def test_new_parameters_are_declared_off(node):
    for name, default in NEW.items():
        assert node.t.get_parameter(name) == default, name
    assert all(math.isnan(v) for v in node.t.get_parameter('null_space_rest'))
    servo = node.servo
    assert not servo.command_filter.filters_target and not servo.command_filter.filters_stiffness
    assert not servo.null_space.active and not servo.joint_limits.active


def test_stiffness_topic_changes_pass_through_the_filter(node):
    from vsa_cubebot_control.transport.messages import Float64MultiArray
    q = load_arm('k1607').configurations['figure3']
    assert node.t.set_parameters({'stiffness_time_constant': 0.5, 'stiffness_rate_limit': 1000.0}).successful
    _state(node, q)
    before = node.servo.gains.Kp[0, 0]
    node._on_stiffness(Float64MultiArray(data=[15000.0] * 3 + [1200.0] * 3))
    assert node.t.get_parameter('stiffness')[0] == 15000.0              # the command is taken ...
    _state(node, q)
    assert before < node.servo.gains.Kp[0, 0] < 15000.0                 # ... and applied gradually
    assert node.t.set_parameters({'stiffness_time_constant': 0.0, 'stiffness_rate_limit': math.inf}).successful
    assert node.servo.gains.Kp[0, 0] == 15000.0                         # filter off: applied at once


def test_bad_values_are_rejected_atomically_with_the_reason(node):
    result = node.t.set_parameters({'target_time_constant': 0.1, 'null_space_damping': [-1.0] * 7})
    assert not result.successful and 'null_space_damping' in result.reason
    assert node.servo.command_filter.target_time_constant == 0.0          # the first one was rolled back
    result = node.t.set_parameters({'joint_limit_margin': 5.0})
    assert not result.successful and 'joint_limit_margin' in result.reason


def test_null_space_and_joint_limits_reach_the_core(node):
    assert node.t.set_parameters({'null_space_stiffness': [20.0] * 7, 'null_space_damping': [2.0] * 7,
                                  'joint_limit_stiffness': [100.0] * 7, 'joint_limit_margin': 0.2}).successful
    assert node.servo.null_space.active and node.servo.joint_limits.active
    assert node.servo.joint_limits.margin == 0.2
    q = load_arm('k1607').configurations['figure3'].copy()
    q[6] = 3.0                                                          # inside the margin of +pi
    node.sent.clear()
    _state(node, q)
    assert node.servo.status.joint_limits.tolist() == [False] * 6 + [True]
    assert node.t.set_parameters({'null_space_stiffness': [0.0] * 7, 'null_space_damping': [0.0] * 7,
                                  'joint_limit_stiffness': [0.0] * 7, 'joint_limit_margin': 0.1}).successful


def test_torque_limit_is_capped_at_the_urdf_effort(node):
    effort = node.servo.robot.effort_limit
    assert node.t.set_parameters({'torque_limit': [1000.0] * 7}).successful
    assert np.array_equal(node.servo.torque_limit, effort)              # 800 800 400 400 150 150 60
    assert node.servo.torque_limit_capped.all()
    assert node.t.set_parameters({'cap_torque_at_effort_limit': False}).successful
    assert np.array_equal(node.servo.torque_limit, [1000.0] * 7)
    assert node.t.set_parameters({'cap_torque_at_effort_limit': True, 'torque_limit': effort.tolist()}).successful
    assert not node.servo.torque_limit_capped.any()
