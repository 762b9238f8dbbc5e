"""Launch the seed-001 Cartesian stiffness servo, optionally with the simulated K-1607.

    ros2 launch vsa_cubebot_control cartesian_stiffness_servo.launch.py [sim:=true]
        [algorithm:=dynamic_damping] [controller_name:=effort_controller]
        [servo_params:=/path/servo.yaml] [sim_params:=/path/sim.yaml] [urdf:=config/urdf/k1607.urdf]

``sim:=true`` (default) also starts ``torque_arm_sim``; with ``sim:=false`` the servo drives a
real ros2_control effort controller named ``controller_name`` (a
forward_command_controller/ForwardCommandController with interface_name effort, joints in the
servo's ``joints`` order) and reads the real /joint_states. ``state_publisher`` (the arm's URDF,
``urdf``, on /robot_description and /tf) and ``servo_markers`` (target pose, commanded stiffness
and wrench) let RViz / Foxglove show it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration

from vsa_cubebot_control.ros2_launch import package_node, share_config


def generate_launch_description() -> LaunchDescription:
    servo_yaml = share_config('cartesian_stiffness_servo.yaml')
    sim_yaml = share_config('torque_arm_sim.yaml')
    sim = LaunchConfiguration('sim')
    controller = LaunchConfiguration('controller_name')
    return LaunchDescription([
        DeclareLaunchArgument('sim', default_value='true', description='also start torque_arm_sim'),
        DeclareLaunchArgument('algorithm', default_value='jacobian_transpose',
                              description='jacobian_transpose | augmented_jacobian_transpose | operational_space | '
                                          'cartesian_damping | dynamic_damping | joint_stiffness'),
        DeclareLaunchArgument('controller_name', default_value='effort_controller',
                              description='ros2_control effort controller (/<name>/commands)'),
        DeclareLaunchArgument('servo_params', default_value=servo_yaml, description='servo parameter YAML'),
        DeclareLaunchArgument('sim_params', default_value=sim_yaml, description='sim parameter YAML'),
        DeclareLaunchArgument('urdf', default_value='config/urdf/k1607.urdf',
                              description='URDF for /robot_description and /tf (share-relative or absolute)'),
        package_node('cartesian_stiffness_servo', [
            LaunchConfiguration('servo_params'),
            {'algorithm': LaunchConfiguration('algorithm'), 'controller_name': controller}]),
        package_node('torque_arm_sim', [LaunchConfiguration('sim_params'), {'controller_name': controller}],
                     condition=IfCondition(sim)),
        package_node('state_publisher', [{'urdf_file': LaunchConfiguration('urdf'), 'publish_frequency': 50.0}]),
        package_node('servo_markers'),
    ])
