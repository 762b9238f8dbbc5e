"""cartesian_stiffness_servo's parameter table is the one source (issues 15 item 4, 12 item 3).

The node declares from servo/parameters.py, the core (CartesianStiffnessServo, Gains, Limits)
defaults and validates from it, and config/cartesian_stiffness_servo.yaml agrees with it. The
seed-001 gains (sec. 6: 12000 N/m, 1200 Nm/rad, zeta 0.7071) are the expected defaults.
"""

import dataclasses
import inspect
import math

import numpy as np
import pytest

from vsa_cubebot_control.arm_setup import load_arm
from vsa_cubebot_control.config_files import load_parameters, share_file
from vsa_cubebot_control.errors import InputError
from vsa_cubebot_control.servo import laws, servo as servo_module
from vsa_cubebot_control.servo.parameters import PARAMETERS
from vsa_cubebot_control.servo.servo import CartesianStiffnessServo
from proc_util import fresh_domain


@pytest.fixture(scope='module')
def k1607():
    return load_arm('k1607')


def _swap(monkeypatch, name, **changes):
    """Replace one entry of the table (for this test only)."""
    monkeypatch.setitem(PARAMETERS._by_name, name, dataclasses.replace(PARAMETERS[name], **changes))


def test_core_defaults_are_the_papers_dynamic_test_gains(k1607):
    """The layers used to disagree (node 12000/1200, core 5000/500): one default now, the paper's."""
    s = CartesianStiffnessServo(k1607.robot)
    assert np.allclose(np.diag(s.gains.Kp), [12000.0] * 3 + [1200.0] * 3)
    assert s.gains.zeta == 0.7071 and laws.Gains(np.eye(6), np.ones(7)).zeta == 0.7071
    assert np.allclose(np.diag(s.gains.cartesian_damping), [400.0] * 3 + [40.0] * 3)
    assert (s.max_translation_error, s.max_rotation_error, s.stale_timeout) == (0.2, 0.6, 0.05)
    assert np.all(s.torque_rate_limit == math.inf)          # the core alone: no rate limit (nist experiments)
    assert np.array_equal(s.torque_limit, k1607.robot.effort_limit)


def test_yaml_agrees_with_the_table(k1607):
    """Every key of config/cartesian_stiffness_servo.yaml is a table entry with the table's default,
    or, for a default_from entry, the K-1607 arm set-up's value; only a NaN default may be left out."""
    yaml_values = load_parameters(share_file('config/cartesian_stiffness_servo.yaml'), 'cartesian_stiffness_servo')
    from_arm = {'joints': list(k1607.robot.joint_names), 'joint_damping': k1607.joint_damping.tolist(),
                'self_motion_stiffness': k1607.self_motion_stiffness,
                'self_motion_damping': k1607.self_motion_damping,
                'torque_limit': k1607.robot.effort_limit.tolist(), 'torque_rate_limit': k1607.torque_rate_limit}
    assert {p.name for p in PARAMETERS if p.default_from} == set(from_arm)
    assert set(yaml_values) <= set(PARAMETERS.names())
    for p in PARAMETERS:
        if p.name not in yaml_values:
            assert isinstance(p.default, float) and math.isnan(p.default), f'{p.name} missing from the YAML'
            continue
        expected = from_arm.get(p.name, p.default)
        assert yaml_values[p.name] == expected, p.name
        if p.descriptor_range is not None:
            assert p.in_range(yaml_values[p.name]), p.name


def test_core_validation_follows_the_table(monkeypatch, k1607):
    """Narrowing a range in the table narrows what the core accepts; the reason names the new range."""
    s = CartesianStiffnessServo(k1607.robot)
    s.set_parameter('damping_ratio', 2.0)
    s.set_parameter('max_future_stamp', 0.5)
    _swap(monkeypatch, 'damping_ratio', range=(0.0, 1.0))
    _swap(monkeypatch, 'max_future_stamp', range=(0.0, 0.1))
    with pytest.raises(InputError, match=r'damping_ratio: got 2.0, expected a number in \(0, 1\]'):
        s.set_parameter('damping_ratio', 2.0)
    with pytest.raises(InputError, match=r'max_future_stamp.*\(0, 0.1\] \(s\)'):
        s.set_parameter('max_future_stamp', 0.5)
    s.set_parameter('damping_ratio', 0.9)
    assert s.gains.zeta == 0.9
    _swap(monkeypatch, 'stiffness', default=[3000.0] * 3 + [300.0] * 3)      # defaults follow too
    assert np.allclose(np.diag(CartesianStiffnessServo(k1607.robot).gains.Kp), [3000.0] * 3 + [300.0] * 3)
    _swap(monkeypatch, 'joint_damping', range=(0.0, 10.0))
    with pytest.raises(InputError, match=r'joint_damping.*each in \[0, 10\]'):
        s.set_parameter('joint_damping', [11.0] * 7)
    with pytest.raises(InputError, match='joint_damping'):       # its own default (50) is now outside
        CartesianStiffnessServo(k1607.robot)


@pytest.mark.parametrize('name, bad, good', [
    ('damping_ratio', 0.0, 5.0), ('damping_ratio', 5.01, 1e-9), ('stale_timeout', 0.0, math.inf),
    ('torque_rate_limit', 0.0, math.inf), ('joint_space_damping', -1.0, 1e-3), ('max_rotation_error', math.nan, 0.1),
    ('self_motion_stiffness', -1e-9, 0.0), ('damping_update_cycles', 0, 50), ('damping_update_cycles', 2.5, 2),
    ('max_future_stamp', math.inf, 3600.0)])
def test_core_range_ends(k1607, name, bad, good):
    """Open and closed range ends as the table says ((0, 5] for zeta: seed 001 uses 0.7071)."""
    s = CartesianStiffnessServo(k1607.robot)
    with pytest.raises(InputError, match=name):
        s.set_parameter(name, bad)
    s.set_parameter(name, good)


def test_core_keeps_no_literal_defaults_or_ranges():
    """The numbers live in the table: the core's setters and the laws' dataclasses hold none."""
    source = inspect.getsource(CartesianStiffnessServo.__init__) + inspect.getsource(laws.Gains) + \
        inspect.getsource(laws.Limits)
    for literal in ('5000', '500.0', '0.7071', '2000.0', '400.0', '0.05', '0.2,', '0.6,'):
        assert literal not in source, literal
    assert 'def _positive' not in inspect.getsource(servo_module)
    assert 'in (0, 5]' not in inspect.getsource(servo_module)


def test_node_declares_the_table_with_ranges(k1607):
    """The node (dds transport, in this process) declares every entry: type, description with unit
    and range, read-only, and the range ros2 param describe shows; default_from ones from the arm."""
    from vsa_cubebot_control.nodes import cartesian_stiffness_servo as node_module
    from vsa_cubebot_control.transport import create_transport
    tr = create_transport('cartesian_stiffness_servo', backend='dds', domain_id=fresh_domain())
    try:
        node_module.CartesianStiffnessServoNode(tr)
        assert set(tr.parameters.names()) - {'use_sim_time'} == set(PARAMETERS.names())
        for p in PARAMETERS:
            d = tr.parameters.descriptor(p.name)
            assert (d.type, d.read_only, d.description) == (p.kind, p.read_only, p.full_description), p.name
            assert d.range == p.descriptor_range, p.name
        assert tr.parameters.descriptor('damping_ratio').range == (0.0, 5.0)
        assert tr.parameters.descriptor('publish_divider').range == (1, 1_000_000)
        assert tr.get_parameter('joint_damping') == k1607.joint_damping.tolist()
        assert tr.get_parameter('torque_rate_limit') == k1607.torque_rate_limit
        # the descriptor's closed 0 lets 0 through; the core refuses it with the table's reason
        r = tr.set_parameters({'damping_ratio': 0.0})
        assert not r.successful and 'expected a number in (0, 5]' in r.reason, r.reason
        r = tr.set_parameters({'damping_ratio': 7.0})
        assert not r.successful and 'damping_ratio' in r.reason and '0..5' in r.reason, r.reason
        assert node_module.CORE_PARAMETERS == tuple(PARAMETERS.names(read_only=False))
    finally:
        tr.shutdown()


def test_core_setters_are_exactly_the_tables_run_time_parameters(k1607):
    """The node forwards every changeable table entry to the core; the core has a setter for each
    and no other (the names are no longer listed twice)."""
    s = CartesianStiffnessServo(k1607.robot)
    start = {'torque_limit': k1607.robot.effort_limit.tolist(), 'joint_damping': k1607.joint_damping.tolist(),
             'self_motion_target': 0.3, 'torque_rate_limit': k1607.torque_rate_limit}
    for name in PARAMETERS.names(read_only=False):
        s.set_parameter(name, start.get(name, PARAMETERS.default(name)))
    with pytest.raises(InputError) as info:
        s.set_parameter('no_such_parameter', 1.0)
    listed = set(info.value.allowed.removeprefix('one of ').split(', '))
    assert listed == set(PARAMETERS.names(read_only=False))
