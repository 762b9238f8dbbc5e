"""ROS 2 launch file of the VSA-CubeBot circle-drawing graph (seed 000).

    ros2 launch vsa_cubebot_control circle_drawing.launch.py [modules:=serial port:=/dev/ttyUSB0]

Starts trajectory_planner, stiffness_optimizer, preset_lookup, module_bridge and (with
``modules:=sim``, the default) vsa_cube_sim, each with ``config/circle_drawing.yaml`` from the
package's share directory (vsa_cube_sim also with ``config/vsa_cube_sim.yaml``, its world, first).
The same graph without ROS 2: ``vsa-cubebot launch circle_drawing``.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import EqualsSubstitution, LaunchConfiguration
from launch_ros.parameter_descriptions import ParameterValue

from vsa_cubebot_control.ros2_launch import package_node as node
from vsa_cubebot_control.ros2_launch import share_config


def generate_launch_description() -> LaunchDescription:
    params = share_config('circle_drawing.yaml')
    world = share_config('vsa_cube_sim.yaml')
    modules = LaunchConfiguration('modules')
    port = LaunchConfiguration('port')
    return LaunchDescription([
        DeclareLaunchArgument('modules', default_value='sim', description='sim or serial'),
        DeclareLaunchArgument('port', default_value='', description='serial port of the module bus'),
        DeclareLaunchArgument('gravity_compensation', default_value='true'),
        node('trajectory_planner', [params]),
        node('stiffness_optimizer', [params]),
        node('preset_lookup', [params]),
        node('vsa_cube_sim', [world, params], condition=IfCondition(EqualsSubstitution(modules, 'sim'))),
        node('module_bridge', [params, {
            'modules': ParameterValue(modules, value_type=str),
            'port': ParameterValue(port, value_type=str),
            'gravity_compensation': ParameterValue(LaunchConfiguration('gravity_compensation'), value_type=bool)}]),
        # /robot_description + /tf (robot_state_publisher's contract) and the markers, for RViz / Foxglove
        node('state_publisher', [params]),
        node('drawing_markers', [params]),
    ])
