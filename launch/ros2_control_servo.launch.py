"""cartesian_stiffness_servo on ros2_control: controller_manager, the controllers and the servo.

    ros2 launch vsa_cubebot_control ros2_control_servo.launch.py [arm:=k1607|panda]
        [description:=robot_state_publisher|none] [algorithm:=jacobian_transpose]

Starts robot_state_publisher with the arm's URDF (config/urdf/<arm>.urdf, which carries a
mock-hardware ``<ros2_control>`` block: mock_components/GenericSystem with effort command
interfaces), ``controller_manager/ros2_control_node`` with config/ros2_control/<arm>_controllers.yaml
(it reads the URDF from the ``/robot_description`` topic), one spawner for joint_state_broadcaster
and effort_controller (effort_controllers/JointGroupEffortController), and the servo commanding
``/effort_controller/commands`` in the controller's joint order. ``description:=none`` leaves
``/robot_description`` to another publisher. For a real arm, replace the ``<ros2_control>``
hardware plugin in the URDF by the arm's driver. See doc/servo_nodes.md ("ros2_control").
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node

from vsa_cubebot_control.ros2_control_example import ros2_control_setup
from vsa_cubebot_control.ros2_launch import package_node


def _nodes(context):
    setup = ros2_control_setup(LaunchConfiguration('arm').perform(context))
    describe = PythonExpression(["'", LaunchConfiguration('description'), "' == 'robot_state_publisher'"])
    return [
        Node(package='robot_state_publisher', executable='robot_state_publisher', output='screen',
             condition=IfCondition(describe), parameters=[{'robot_description': setup.urdf.read_text()}]),
        Node(package='controller_manager', executable='ros2_control_node', output='screen',
             parameters=[str(setup.controllers)]),
        Node(package='controller_manager', executable='spawner', output='screen',
             arguments=setup.spawner_arguments),
        package_node('cartesian_stiffness_servo',
                     [{**setup.servo_parameters, 'algorithm': LaunchConfiguration('algorithm')}]),
    ]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription([
        DeclareLaunchArgument('arm', default_value='k1607', description='k1607 | panda'),
        DeclareLaunchArgument('description', default_value='robot_state_publisher',
                              description='robot_state_publisher | none (someone else publishes /robot_description)'),
        DeclareLaunchArgument('algorithm', default_value='jacobian_transpose', description='servo control law'),
        OpaqueFunction(function=_nodes),
    ])
