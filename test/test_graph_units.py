"""Unit tests of the graph's message helpers, the stiffness-along-q core piece and the launcher."""

import math

import numpy as np
import pytest

from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.nodes._joint_names import module_state_names, shaft_names
from vsa_cubebot_control.nodes._trajectory_msgs import parse_trajectory, trajectory_msg
from vsa_cubebot_control.rotations import quaternion_xyzw


def test_parse_trajectory_reorders_by_name_and_rejects_bad_input():
    t = np.array([0.0, 0.5, 1.0])
    v = np.arange(12, dtype=float).reshape(3, 4)
    names = shaft_names()
    msg = trajectory_msg(names[::-1], t, v[:, ::-1])
    tt, vv = parse_trajectory(msg, names)
    assert np.array_equal(tt, t) and np.array_equal(vv, v)
    bad = trajectory_msg(names, t, v)
    bad.points[1].positions[2] = math.inf
    with pytest.raises(InputError, match='finite'):
        parse_trajectory(bad, names)
    short = trajectory_msg(names, t, v)
    short.points[0].positions = [1.0]
    with pytest.raises(InputError, match='positions'):
        parse_trajectory(short, names)
    with pytest.raises(InputError, match='joint_names'):
        parse_trajectory(trajectory_msg(names[:3] + ['x'], t, v), names)
    with pytest.raises(InputError, match='increasing'):
        parse_trajectory(trajectory_msg(names, [0.0, 1.0, 1.0], v), names)
    with pytest.raises(InputError, match='at least 2'):
        parse_trajectory(trajectory_msg(names, [0.0], v[:1]), names)


def test_qb_state_names():
    assert module_state_names(2) == ['cube1_motor_1_joint', 'cube1_motor_2_joint', 'cube1_shaft_joint',
                                     'cube2_motor_1_joint', 'cube2_motor_2_joint', 'cube2_shaft_joint']


def test_quaternion_of_rotations():
    assert quaternion_xyzw(np.eye(3)) == pytest.approx((0, 0, 0, 1))
    c, s = math.cos(0.3), math.sin(0.3)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert quaternion_xyzw(Rz) == pytest.approx((0, 0, math.sin(0.15), math.cos(0.15)))
    Rx180 = np.diag([1.0, -1.0, -1.0])
    assert np.abs(quaternion_xyzw(Rx180)) == pytest.approx((1, 0, 0, 0))


def test_stiffness_along_q_matches_the_offline_design():
    """The node's core piece gives the offline design's optimum for the design's own q."""
    from vsa_cubebot_control.experiments.circle_design import design_circle
    from vsa_cubebot_control.design_setup import load_design_config
    from vsa_cubebot_control.stiffness.joint import StiffnessBounds
    from vsa_cubebot_control.stiffness.trajectory import optimal_joint_stiffness
    cfg = load_design_config()
    d = design_circle(cfg)
    plan = optimal_joint_stiffness(cfg.chain, d.q, cfg.task.normal, cfg.sigma_ratio,
                                   StiffnessBounds(cfg.lower, cfg.upper))
    assert np.allclose(plan.stiffness, d.stiffness, rtol=1e-9, atol=1e-9)
    assert np.all(plan.stiffness >= 3.35 - 1e-12) and np.all(plan.stiffness <= 11.59 + 1e-12)  # seed 000 bounds
    with pytest.raises(InputError):
        optimal_joint_stiffness(cfg.chain, d.q[:, :3], cfg.task.normal, cfg.sigma_ratio,
                                StiffnessBounds(cfg.lower, cfg.upper))


def test_launcher_reports_a_child_that_exits(tmp_path):
    from vsa_cubebot_control.launcher import Launcher, NodeDied, NodeProcess
    spec = NodeProcess('no_such', 'no_such_node_module')
    with pytest.raises(NodeDied, match='node no_such died'):
        with Launcher([spec]) as launcher:
            launcher.start(ready_timeout_s=30)


def test_module_bridge_parameter_table_is_the_one_source():
    """module_bridge declares from PARAMETERS; config/circle_drawing.yaml names the same parameters
    with the same defaults and types; the read-only ones are marked in the table, not in a list."""
    import inspect

    from vsa_cubebot_control.config_files import load_parameters, share_file
    from vsa_cubebot_control.nodes import module_bridge
    from vsa_cubebot_control.transport.parameter_table import table_defaults
    defaults = table_defaults(module_bridge.PARAMETERS)
    yaml_values = load_parameters(share_file('config/circle_drawing.yaml'), 'module_bridge')
    assert set(yaml_values) == set(defaults)
    for name, value in yaml_values.items():
        assert value == defaults[name] and type(value) is type(defaults[name]), name
    read_only = {p.name for p in module_bridge.PARAMETERS if p.read_only}
    assert {'modules', 'port', 'rate_hz', 'baudrate', 'vsa_config'} <= read_only
    assert not read_only & {'fixed_stiffness_nm_per_rad', 'gravity_compensation', 'repeat'}
    source = inspect.getsource(module_bridge.ModuleBridge)
    assert 'declare_parameter(' not in source and 'read at start only' not in source


@pytest.mark.parametrize('node', ['trajectory_planner', 'stiffness_optimizer', 'preset_lookup'])
def test_planning_node_tables_agree_with_the_graph_yaml(node):
    """Each planning node's fixed-default parameters come from its PARAMETERS table, which
    config/circle_drawing.yaml agrees with; the read-only ones are no longer listed by hand."""
    import importlib
    import inspect

    from vsa_cubebot_control.config_files import load_parameters, share_file
    module = importlib.import_module(f'vsa_cubebot_control.nodes.{node}')
    yaml_values = load_parameters(share_file('config/circle_drawing.yaml'), node)
    for p in module.PARAMETERS:
        if p.default_from:        # the arm config's value (the graph YAML repeats config/vsa_cubebot_arm.yaml's)
            assert p.name in yaml_values and p.descriptor_range is None, p
            continue
        assert yaml_values.get(p.name, p.default) == p.default, p
        # config files are read at start; the optimiser's objective is the one run-time entry of a table
        assert p.read_only == p.name.endswith('_config'), p
    assert 'read at start only' not in inspect.getsource(module)
