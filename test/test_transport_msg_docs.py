"""msg_docs/: one page per topic of the agreed topic contract, consistent with the code."""

import re
from pathlib import Path

import pytest

from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport import messages as m

DOCS = Path(__file__).resolve().parent.parent / 'msg_docs'
#: topics of the topic contract (msg_docs/README.md, topics.py), both graphs, plus /clock for replay
CONTRACT = {
    '/circle/desired_path': ('nav_msgs/msg/Path', 'PLAN'),
    '/circle/equilibrium_trajectory': ('trajectory_msgs/msg/JointTrajectory', 'PLAN'),
    '/circle/stiffness_trajectory': ('trajectory_msgs/msg/JointTrajectory', 'PLAN'),
    '/circle/preset_trajectory': ('trajectory_msgs/msg/JointTrajectory', 'PLAN'),
    '/vsa_cubes/command': ('trajectory_msgs/msg/JointTrajectory', 'COMMAND'),
    '/vsa_cube_sim/measurements': ('sensor_msgs/msg/JointState', 'STREAM'),
    '/joint_states': ('sensor_msgs/msg/JointState', 'STREAM'),
    '/vsa_cube_sim/pen_tip': ('geometry_msgs/msg/PointStamped', 'STREAM'),
    '/vsa_cube_sim/contact_wrench': ('geometry_msgs/msg/WrenchStamped', 'STREAM'),
    '/vsa_cube_sim/in_contact': ('std_msgs/msg/Bool', 'STREAM'),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', 'STREAM'),
    '/cartesian_stiffness_servo/target_pose': ('geometry_msgs/msg/PoseStamped', 'COMMAND'),
    '/cartesian_stiffness_servo/target_stiffness': ('std_msgs/msg/Float64MultiArray', 'COMMAND'),
    '/effort_controller/commands': ('std_msgs/msg/Float64MultiArray', 'COMMAND'),
    '/cartesian_stiffness_servo/commanded_wrench': ('geometry_msgs/msg/WrenchStamped', 'STREAM'),
    '/cartesian_stiffness_servo/current_pose': ('geometry_msgs/msg/PoseStamped', 'STREAM'),
    '/ft_sensor/wrench': ('geometry_msgs/msg/WrenchStamped', 'STREAM'),
    '/clock': ('rosgraph_msgs/msg/Clock', 'CLOCK'),
    '/robot_description': ('std_msgs/msg/String', 'PLAN'),
    '/tf': ('tf2_msgs/msg/TFMessage', 'TF'),
    '/tf_static': ('tf2_msgs/msg/TFMessage', 'PLAN'),
    '/drawing_markers/scene': ('visualization_msgs/msg/MarkerArray', 'PLAN'),
    '/drawing_markers/live': ('visualization_msgs/msg/MarkerArray', 'STREAM'),
    '/drawing_markers/tracking_error': ('geometry_msgs/msg/Vector3Stamped', 'STREAM'),
    '/servo_markers/markers': ('visualization_msgs/msg/MarkerArray', 'STREAM'),
    '/cartesian_stiffness_servo/transition_event': ('lifecycle_msgs/msg/TransitionEvent', 'STREAM'),
    '/module_bridge/transition_event': ('lifecycle_msgs/msg/TransitionEvent', 'STREAM'),
}


def page_of(topic):
    return DOCS / (topic.strip('/').replace('/', '__') + '.md')


@pytest.mark.parametrize('topic', sorted(CONTRACT))
def test_page_states_type_and_qos(topic):
    text = page_of(topic).read_text()
    rostype, preset = CONTRACT[topic]
    assert text.startswith(f'# `{topic}`')
    assert f'**Type:** `{rostype}`' in text
    assert rostype in m.all_types()
    assert f'`QoS.{preset}`' in text
    # every top-level field of the type is explained
    for f in m.info(rostype).fields:
        assert re.search(rf'`{f.name}[`.\[]', text), f'{topic}: field {f.name} not documented'


def test_index_links_every_page_and_presets_match_code():
    index = (DOCS / 'README.md').read_text()
    pages = sorted(p.name for p in DOCS.glob('*.md') if p.name != 'README.md')
    assert pages == sorted(page_of(t).name for t in CONTRACT)
    for name in pages:
        assert f']({name})' in index
    for preset in ('PLAN', 'STREAM', 'COMMAND', 'CLOCK', 'TF'):
        q = getattr(QoS, preset)
        row = re.search(rf'\| `{preset}` \| (\w+) \| (\w+) \| KEEP_LAST (\d+)', index)
        assert row, preset
        assert (row[1].lower(), row[2].lower(), int(row[3])) == (q.reliability, q.durability, q.depth)
    assert '## Virtual joints' in index and 'cube1_stiffness_preset_virtual_joint' in index
