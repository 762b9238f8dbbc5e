"""Review of issue 6: layering of the arm set-up loader, bad inputs at the core, the node and the CLI.

Expected values come from the facts (libfranka's 1000 Nm/s torque-rate limit, the URDF effort
limits of arms.yaml) or from what the issue demands (reject, exit 2, never publish NaN or an
over-limit torque), not from the code's output.
"""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.errors import ConfigError, InputError
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo, parse_transform
from proc_util import fresh_domain

REPO = Path(__file__).resolve().parent.parent
PKG = REPO / 'vsa_cubebot_control'


def _imports(path: Path):
    package = '.'.join(path.relative_to(REPO).with_suffix('').parts[:-1])
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            base = package.split('.')[:len(package.split('.')) - node.level + 1] if node.level else []
            yield '.'.join(base + ([node.module] if node.module else []))
        elif isinstance(node, ast.Import):
            yield from (a.name for a in node.names)


@pytest.mark.parametrize('module', ['cartesian_stiffness_servo.py', 'torque_arm_sim.py', '_effort_commands.py',
                                    '_realtime.py', '_stamps.py', '_diagnostics.py'])
def test_servo_nodes_do_not_import_experiments(module):
    bad = [m for m in _imports(PKG / 'nodes' / module) if m.startswith('vsa_cubebot_control.experiments')]
    assert not bad, f'nodes/{module} imports {bad}: nodes may use cores and config loaders, not experiments'


@pytest.fixture(scope='module')
def k1607():
    return load_arm('k1607')


def test_load_arm_bad_inputs(tmp_path):
    with pytest.raises(InputError, match='arm'):
        load_arm('nosuch')
    with pytest.raises(ConfigError, match='cannot read'):
        load_arm('k1607', path=tmp_path / 'missing.yaml')
    good = (REPO / 'config' / 'nist_servo.yaml').read_text()
    bad_urdf = tmp_path / 'bad_urdf.yaml'
    bad_urdf.write_text(good.replace('config/urdf/k1607.urdf', str(tmp_path / 'nope.urdf')))
    with pytest.raises(ConfigError):
        load_arm('k1607', path=bad_urdf)
    short = tmp_path / 'short.yaml'
    short.write_text(good.replace('joint_damping: [600.0, 600.0, 400.0, 250.0, 70.0, 70.0, 50.0]',
                                  'joint_damping: [600.0, 600.0]'))
    with pytest.raises(ConfigError, match='joint_damping'):
        load_arm('k1607', path=short)
    missing = tmp_path / 'missing_key.yaml'
    missing.write_text(good.replace('  control_period: 0.0075187969924812', '  period: 0.0075'))
    with pytest.raises(ConfigError, match='control_period'):
        load_arm('k1607', path=missing)
    rate = tmp_path / 'rate.yaml'
    rate.write_text(good.replace('torque_rate_limit: 10000.0', 'torque_rate_limit: -5'))
    with pytest.raises(ConfigError, match='torque_rate_limit'):
        load_arm('k1607', path=rate)


def test_arm_rate_limits_are_finite_and_panda_obeys_libfranka():
    assert 0 < load_arm('panda').torque_rate_limit <= 1000.0      # libfranka kMaxTorqueRate: 1000 Nm/s
    assert math.isfinite(load_arm('k1607').torque_rate_limit)


def test_core_rejects_bad_parameters(k1607):
    servo = CartesianStiffnessServo(k1607.robot)
    cases = [('stiffness', [1.0] * 5), ('stiffness', [1.0] * 5 + [math.nan]), ('stiffness', [1.0] * 5 + [0.0]),
             ('algorithm', 'impedance'), ('torque_limit', [-1.0] * 7), ('torque_limit', [100.0] * 6),
             ('torque_rate_limit', -1.0), ('torque_rate_limit', 0.0), ('max_translation_error', -0.1),
             ('max_rotation_error', math.nan), ('stale_timeout', -1.0), ('joint_damping', [-1.0] * 7),
             ('self_motion_stiffness', -1.0), ('self_motion_target', 'up'), ('damping_ratio', 6.0),
             ('cartesian_damping', [1.0, 1.0, 1.0, 1.0, 1.0, -1.0]),
             ('tool', [0, 0, 0, 0, 0, math.inf]), ('tool', [1.0] * 16),             # 16 values, not rigid
             ('reference', [2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 2, 0, 0, 0, 0, 1])]       # scaling, not rigid
    for name, value in cases:
        with pytest.raises(InputError):
            servo.set_parameter(name, value)
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 0.1]
    assert np.allclose(parse_transform(T.ravel(), 'tool'), T)
    for position, quaternion in (([math.nan, 0, 0], [0, 0, 0, 1]), ([0, 0, 0], [0, 0, 0, 2.0]),
                                 ([0, 0, 0], [0, 0, math.nan, 1]), ([0, 0], [0, 0, 0, 1])):
        with pytest.raises(InputError, match='target'):
            servo.set_target_ros(position, quaternion)
    assert servo.p_d is None                                    # nothing half-applied


def test_cli_unknown_arm_exits_2_without_traceback(run_cli):
    out = run_cli('nist', 'static', '--arm', 'nosuch', '--quick')
    assert out.returncode == 2 and 'Traceback' not in out.stderr and 'nosuch' in out.stderr


# ------------------------------------------------------------ the node, in this process, no spinning
@pytest.fixture(scope='module')
def node():
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    from vsa_cubebot_control.transport import create_transport
    tr = create_transport('cartesian_stiffness_servo', backend='dds',
                          domain_id=fresh_domain())   # no params file: built-in defaults
    n = CartesianStiffnessServoNode(tr)
    sent = []
    n.cmd_pub.publish = lambda m: sent.append(np.array(m.data))
    n.sent = sent
    try:
        yield n
    finally:
        tr.shutdown()


def _state(node, q, qdot=None):
    from vsa_cubebot_control.transport.messages import Header, JointState
    from vsa_cubebot_control.nodes._stamps import time_msg
    node._on_joint_state(JointState(header=Header(stamp=time_msg(node.t.now_ns())), name=list(node.joints),
                                    position=[float(v) for v in q],
                                    velocity=[float(v) for v in (np.zeros(7) if qdot is None else qdot)]))


def _pose(x, y, z, qx, qy, qz, qw, frame='base_link'):
    from vsa_cubebot_control.transport.messages import Header, Point, Pose, PoseStamped, Quaternion
    return PoseStamped(header=Header(frame_id=frame), pose=Pose(position=Point(x=x, y=y, z=z),
                                                                orientation=Quaternion(x=qx, y=qy, z=qz, w=qw)))


def test_node_default_rate_limit_is_finite(node):
    assert node.t.get_parameter('torque_rate_limit') == pytest.approx(load_arm('k1607').torque_rate_limit)
    assert np.all(np.isfinite(node.servo.torque_rate_limit))


def test_node_rejects_bad_target_poses_and_keeps_the_last_one(node, k1607):
    q = k1607.configurations['figure3']
    _state(node, q)          # autostart: the first accepted state is held, and activates the servo ...
    _state(node, q)          # ... whose target is the pose of the next one
    p_d = node.servo.p_d.copy()
    for msg in (_pose(math.nan, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0), _pose(0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 2.0),
                _pose(0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0), _pose(0.5, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0, frame='moon')):
        bad = node.bad_messages
        node._on_target(msg)
        assert node.bad_messages == bad + 1 and 'target' in node._last_problem
        assert np.array_equal(node.servo.p_d, p_d)


def test_node_never_publishes_nan_or_over_limit_torque(node, k1607):
    q = k1607.configurations['figure3']
    limit = np.array(node.t.get_parameter('torque_limit'))
    assert np.allclose(limit, [800, 800, 400, 400, 150, 150, 60])   # config/arm_models.yaml effort limits
    assert node.t.set_parameters({'torque_limit': [50.0] * 7, 'torque_rate_limit': math.inf}).successful
    node._on_target(_pose(2.0, 2.0, 2.0, 1.0, 0.0, 0.0, 0.0))       # far away and flipped: saturates
    node.sent.clear()
    rng = np.random.default_rng(6)
    for k in range(40):
        qq = q + rng.normal(scale=0.3, size=7)
        qd = rng.normal(scale=3.0, size=7)
        if k % 5 == 0:
            qq[k % 7] = math.nan
        if k % 7 == 0:
            qd[3] = math.inf
        _state(node, qq, qd)
    assert len(node.sent) == 40
    taus = np.array(node.sent)
    assert np.all(np.isfinite(taus)) and np.abs(taus).max() <= 50.0
    assert np.isclose(np.abs(taus).max(), 50.0)                   # the limit was reached, so it was tested
    assert node.t.set_parameters({'torque_limit': limit.tolist()}).successful


# ------------------------------------------------------------ the sim's missed-cycle bookkeeping
def test_sim_counts_a_missed_cycle_per_state_not_answered_within_one_period():
    import time
    from vsa_cubebot_control.nodes._effort_commands import command_dimension
    from vsa_cubebot_control.nodes.torque_arm_sim import TorqueArmSimNode
    from vsa_cubebot_control.transport import create_transport
    from vsa_cubebot_control.transport.messages import Float64MultiArray, MultiArrayLayout
    tr = create_transport('torque_arm_sim', backend='dds', domain_id=fresh_domain(),
                          parameter_overrides=['latency_skip_s:=0.0'])
    try:
        sim = TorqueArmSimNode(tr)
        tau = np.zeros(7)

        def answer(stamp):
            sim._on_command(Float64MultiArray(layout=MultiArrayLayout(dim=[command_dimension(7, stamp)]),
                                              data=[0.0] * 7))
        answer(1)                                         # first command: bookkeeping starts
        sim._publish_state(tau)
        answer(sim._last_published_ns)                    # s1 answered at once
        sim._publish_state(tau)                           # s2: never answered
        time.sleep(0.003)
        sim._publish_state(tau)                           # s3: s2's 1-ms deadline has passed
        assert (sim.missed, sim.checked) == (1, 2) and sim.stale_steps == 1
        s3 = sim._last_published_ns
        sim._publish_state(tau)                           # s4 right after s3
        answer(sim._last_published_ns)                    # the answer to s4 also serves s3 (newer state)
        assert (sim.missed, sim.checked) == (1, 4)
        s5_time = time.time_ns()
        sim._publish_state(tau)
        time.sleep(0.003)
        answer(sim._last_published_ns)                    # s5 answered, but 3 ms late
        assert (sim.missed, sim.checked) == (2, 5) and s3 < s5_time
    finally:
        tr.shutdown()


def test_cli_unwritable_plot_directory_exits_2_before_running(run_cli, tmp_path):
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    out = run_cli('nist', 'dynamic', '--quick', '--json', '--plots', blocker / 'plots', timeout=60)
    assert out.returncode == 2 and 'Traceback' not in out.stderr and '--plots' in out.stderr
    assert out.stdout == ''                                   # nothing was run or printed


def test_node_rejected_stale_timeout_leaves_the_watchdog_alone(node):
    before = node._stale_timeout
    for bad in (-1.0, 0.0):
        r = node.t.set_parameters({'stale_timeout': bad})
        assert not r.successful and 'stale_timeout' in r.reason
        assert node._stale_timeout == before and node.servo.stale_timeout == before


# ------------------------------------------------------------ another URDF through arm_config
def _six_dof_setup(tmp_path):
    from vsa_cubebot_control.config_files import read_yaml
    from vsa_cubebot_control.servo.urdf_gen import panda_urdf
    facts = dict(read_yaml(REPO / 'config/arm_models.yaml')['panda'])
    facts['joints'], facts['links'], facts['tip_link'] = facts['joints'][:6], facts['links'][:7], 'flange'
    urdf = tmp_path / 'six.urdf'
    urdf.write_text(panda_urdf(facts))
    cfg = tmp_path / 'arms.yaml'
    cfg.write_text(f'''six:
  urdf: {urdf}
  tip: flange
  armature: [0.1, 0.1, 0.1, 0.1, 0.05, 0.05]
  control_period: 0.001
  torque_rate_limit: 500.0
  joint_damping: [10.0, 10.0, 5.0, 5.0, 1.0, 1.0]
  self_motion: {{stiffness: 0.0, damping: 0.0}}
  elbow_reference: [0.0, 0.0, 1.0]
  friction: {{viscous: [0.1, 0.1, 0.1, 0.1, 0.1, 0.1], coulomb: [0.2, 0.2, 0.2, 0.2, 0.2, 0.2],
             stiction: [0.3, 0.3, 0.3, 0.3, 0.3, 0.3]}}
  configurations: {{home: [0.1, -0.3, 0.2, -2.0, 0.1, 1.8]}}
''')
    return cfg


def test_servo_node_runs_a_six_dof_urdf_from_arm_config(tmp_path):
    from vsa_cubebot_control.nodes.cartesian_stiffness_servo import CartesianStiffnessServoNode
    from vsa_cubebot_control.transport import create_transport
    cfg = _six_dof_setup(tmp_path)
    with pytest.raises(InputError, match='arm'):
        load_arm('six')                                         # not in the installed file
    setup = load_arm('six', path=cfg)
    assert setup.robot.nv == 6 and setup.torque_rate_limit == 500.0
    tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=fresh_domain(),
                          parameter_overrides=['arm:=six', f'arm_config:={cfg}'])
    try:
        node = CartesianStiffnessServoNode(tr)
        sent = []
        node.cmd_pub.publish = lambda m: sent.append(list(m.data))
        for _ in range(2):                                          # autostart: hold, activate, servo
            _state(node, setup.configurations['home'], np.full(6, 0.01))
        assert len(sent) == 2 and all(len(s) == 6 and np.all(np.isfinite(s)) for s in sent)
        assert node.servo.status.mode == 'servo' and tr.get_parameter('torque_rate_limit') == 500.0
    finally:
        tr.shutdown()


def test_nodes_exit_2_on_a_bad_arm_config(tmp_path):
    import subprocess
    import sys
    cfg = _six_dof_setup(tmp_path)
    broken = tmp_path / 'broken.yaml'
    broken.write_text(cfg.read_text().replace(str(tmp_path / 'six.urdf'), str(tmp_path / 'missing.urdf')))
    env = dict(__import__('os').environ, ROS_DOMAIN_ID=str(fresh_domain()))
    for module in ('cartesian_stiffness_servo', 'torque_arm_sim'):
        out = subprocess.run([sys.executable, '-m', f'vsa_cubebot_control.nodes.{module}', '--transport', 'dds',
                              '--ros-args', '-p', 'arm:=six', '-p', f'arm_config:={broken}'],
                             capture_output=True, text=True, timeout=60, env=env)
        assert out.returncode == 2 and 'Traceback' not in out.stderr and 'missing.urdf' in out.stderr, out.stderr


# ------------------------------------------------------------ issue 15: smooth commands, null space, joint limits
#: the node parameters of the command filter, null-space stiffness, joint limits and the effort cap,
#: with their (feature-off) defaults
NEW = {'target_time_constant': 0.0, 'target_velocity_limit': math.inf, 'target_angular_velocity_limit': math.inf,
       'stiffness_time_constant': 0.0, 'stiffness_rate_limit': math.inf, 'rotational_stiffness_rate_limit': math.inf,
       'null_space_stiffness': [0.0], 'null_space_damping': [0.0], 'null_space_rest_is_start': True,
       'null_space_rest': [0.0], 'joint_limit_margin': 0.1, 'joint_limit_stiffness': [0.0],
       'joint_limit_damping': [0.0], 'cap_torque_at_effort_limit': True}


def test_new_parameters_are_declared_off(node):
    for name, default in NEW.items():
        assert node.t.get_parameter(name) == default, name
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
    assert node.t.set_parameters({'stiffness': [12000.0] * 3 + [1200.0] * 3}).successful   # the defaults again
