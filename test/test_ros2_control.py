"""The ros2_control example against the real controller_manager of ROS 2 Jazzy (mock hardware).

``ros2 launch vsa_cubebot_control ros2_control_servo.launch.py arm:=k1607|panda description:=none``, both arms, from the
session's colcon overlay (conftest.ros2_overlay): ``controller_manager/ros2_control_node`` with the
generated controllers YAML, one spawner for joint_state_broadcaster and effort_controller, and
cartesian_stiffness_servo (``ros2 run``, so rclpy); ``/robot_description`` published reliable +
transient-local by the test (robot_state_publisher's role; the fixture has none). Mock hardware does not move under effort: the test checks the wiring, the
joint names and their order -- each effort the servo commands (in its joint order) comes back as
that joint's effort state on ``/joint_states`` -- and that the arm rests at the URDF's initial
positions with the servo holding it against gravity (Pinocchio, straight from the URDF).
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from proc_util import REPO
from ros2_util import DDS_SETUP_LOCK, fresh_domain, overlay_env, requires_ros2
from test_ros2_packaging import start, stop_group

from vsa_cubebot_control.config_files import read_yaml
from vsa_cubebot_control.ros2_control_example import ros2_control_setup

pytestmark = [requires_ros2, pytest.mark.integration, pytest.mark.slow]


def test_both_arms_set_ups_agree_with_their_urdf_and_the_launch_file_builds():
    import xml.etree.ElementTree as ET
    for arm in ('k1607', 'panda'):
        setup = ros2_control_setup(arm)
        robot = ET.parse(setup.urdf).getroot()
        block = robot.find('ros2_control')
        assert block.find('hardware/plugin').text == 'mock_components/GenericSystem'
        joints = [j.get('name') for j in block.findall('joint')]
        revolute = [j.get('name') for j in robot.findall('joint') if j.get('type') == 'revolute']
        assert tuple(joints) == setup.joints == tuple(revolute), arm
        for j in block.findall('joint'):
            assert [c.get('name') for c in j.findall('command_interface')] == ['effort']
            assert [s.get('name') for s in j.findall('state_interface')] == ['position', 'velocity', 'effort']
        cm = read_yaml(setup.controllers)['controller_manager']['ros__parameters']
        assert cm['effort_controller']['type'] == 'effort_controllers/JointGroupEffortController'
        assert cm['joint_state_broadcaster']['type'] == 'joint_state_broadcaster/JointStateBroadcaster'
    # the launch file loads with launch's own machinery and declares its arguments
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    source = PythonLaunchDescriptionSource(str(REPO / 'launch' / 'ros2_control_servo.launch.py'))
    described = source.try_get_launch_description_without_context()
    assert {a.name for a in described.get_launch_arguments()} == {'arm', 'description', 'algorithm'}


#: arm -> its section of config/nist_servo.yaml (the URDFs' initial positions: configurations.figure3)
ARM_SECTIONS = {'k1607': 'rrc_k1607', 'panda': 'panda'}


def _launch_and_settle(ros2_overlay, arm):
    """``ros2 launch vsa_cubebot_control ros2_control_servo.launch.py arm:=ARM description:=none`` from
    the colcon overlay (this tree has no robot_state_publisher: a dds probe publishes /robot_description)
    until the servo's command has settled and the mock reports it back; (joint states, commands, launch output)."""
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import Float64MultiArray, JointState, String
    setup = ros2_control_setup(arm)
    domain = fresh_domain()
    states, commands = [], []
    with DDS_SETUP_LOCK:
        bus = create_transport('ros2_control_probe', backend='dds', domain_id=domain)
        description = bus.create_publisher(String, '/robot_description', QoS.PLAN)
        description.publish(String(data=setup.urdf.read_text()))
        bus.create_subscription(JointState, '/joint_states', states.append, QoS.STREAM)
        bus.create_subscription(Float64MultiArray, '/effort_controller/commands', commands.append, QoS.STREAM)
    launch = start(overlay_env(ros2_overlay, domain), 'launch', 'vsa_cubebot_control', 'ros2_control_servo.launch.py',
                   f'arm:={arm}', 'description:=none')
    try:
        def settled():
            # the servo's command has stopped changing and the mock reports it as the effort state
            if len(commands) < 50 or not states or launch.poll() is not None:
                return False
            last = np.array(commands[-1].data)
            return (np.allclose(np.array(commands[-20].data), last, atol=1e-9)
                    and _efforts_in(states[-1], setup.joints).tolist() == last.tolist())
        ok = bus.spin_until(settled, 180)
        assert launch.poll() is None, f'ros2 launch ended: {launch.stdout.read()[-3000:]}'
        assert ok, (f'commands {len(commands)}, states {len(states)}; last command '
                    f'{commands[-1].data if commands else None}, last effort {states[-1].effort if states else None}')
    finally:
        _code, out = stop_group(launch)
        with DDS_SETUP_LOCK:
            bus.shutdown()
    return states, commands, out


@pytest.fixture(scope='module')
def launched(ros2_overlay):
    """Both arms' launches side by side (each on its own domain); {arm: future of _launch_and_settle}."""
    with ThreadPoolExecutor(len(ARM_SECTIONS)) as pool:
        return {arm: pool.submit(_launch_and_settle, ros2_overlay, arm) for arm in sorted(ARM_SECTIONS)}


@pytest.mark.parametrize('arm', sorted(ARM_SECTIONS))
def test_launch_file_drives_the_real_controller_manager_in_joint_order(launched, arm):
    """The launch of ``arm`` (the ``launched`` fixture): the spawners activated both controllers, the
    servo's efforts come back in its joint order, the arm rests at its initial pose held against gravity."""
    setup = ros2_control_setup(arm)
    states, commands, out = launched[arm].result()
    assert 'Configured and activated joint_state_broadcaster' in out and \
        'Configured and activated effort_controller' in out, out[-3000:]
    js = states[-1]
    assert set(js.name) == set(setup.joints) and len(setup.joints) == 7
    assert setup.joints[0] == ('panda_joint1' if arm == 'panda' else 'joint1')
    initial = read_yaml(REPO / 'config' / 'nist_servo.yaml')[ARM_SECTIONS[arm]]['configurations']['figure3']
    positions = dict(zip(js.name, js.position))
    assert [positions[j] for j in setup.joints] == pytest.approx(initial, abs=1e-9)
    # at rest the servo's torque is the gravity torque of the URDF at that pose (spring and damper at zero)
    tau = np.array(commands[-1].data)
    assert np.abs(tau).max() > 10.0, tau     # K-1607: 388 Nm at joint 2; Panda: 19 Nm at joint 4
    np.testing.assert_allclose(tau, _gravity(setup.urdf, initial), atol=0.5)


def _efforts_in(js, order) -> np.ndarray:
    by_name = dict(zip(js.name, js.effort))
    return np.array([by_name[j] for j in order])


def _gravity(urdf, q) -> np.ndarray:
    import pinocchio as pin
    model = pin.buildModelFromUrdf(str(urdf))
    model.gravity = pin.Motion(np.array([0, 0, -9.80665, 0, 0, 0]))
    return np.array(pin.computeGeneralizedGravity(model, model.createData(), np.asarray(q, float)))
