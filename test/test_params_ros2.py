"""The nodes' parameter tables as real ROS 2 sees them, on both transports (issue 15 item 4).

The six nodes whose tables are new run as processes on ``--transport ros`` and on ``--transport
dds`` (each backend on its own domain, both started side by side); a real rclpy observer calls their rcl
``describe_parameters`` service, which is what ``ros2 param describe`` prints: every table entry is
there with the table's type, description, read-only flag and ``FloatingPointRange`` /
``IntegerRange``. A value outside a range is refused; one at a range's open end is refused with the
table's reason. (``ros2 param describe`` itself, on the CLI: test_ros2_cli.py.)
"""

import importlib
import math

import pytest

from ros2_util import NodeGroup, RclpyObserver, requires_ros2

pytestmark = [requires_ros2, pytest.mark.integration, pytest.mark.slow]

#: the tables are what is checked, not the loops: torque_arm_sim's joint states (and so the servo's
#: cycles) at 50 Hz instead of 1 kHz and vsa_cube_sim at a tenth of real time leave the CPU of a
#: 2-core machine to the twelve processes' start-up and the service calls
NODES = {'cartesian_stiffness_servo': [], 'torque_arm_sim': ['-p', 'publish_rate_hz:=50.0'],
         'vsa_cube_sim': ['-p', 'real_time_factor:=0.1'],
         'state_publisher': ['-p', 'urdf_file:=config/urdf/k1607.urdf'], 'drawing_markers': [], 'servo_markers': []}
TYPES = {'bool': 1, 'integer': 2, 'double': 3, 'string': 4, 'byte_array': 5, 'bool_array': 6, 'integer_array': 7,
         'double_array': 8, 'string_array': 9}


class Backend:
    """The six nodes on one backend (:class:`ros2_util.NodeGroup`) and a real rclpy observer on their domain."""

    def __init__(self, backend):
        self.backend = backend
        self.nodes = NodeGroup(backend, {node: ['--ros-args', *args] for node, args in NODES.items()})
        self.observer = RclpyObserver(self.nodes.domain, f'param_observer_{backend}')

    def call(self, srv_type, name, request):
        return self.observer.call(srv_type, name, request, timeout=90.0, check=self.nodes.check_alive)

    def close(self):
        """SIGINT to every node at once, then wait (six nodes on a loaded machine: generously)."""
        self.observer.close()
        return self.nodes.close(timeout=90)


@pytest.fixture(scope='module')
def started():
    """Both backends' nodes, started side by side (each on its own domain); stopped at the end of the module."""
    both = {b: Backend(b) for b in ('dds', 'ros')}
    try:
        yield both
    finally:
        outputs = {b: side.close() for b, side in both.items()}
    for b, out in outputs.items():
        both[b].nodes.assert_clean(out)


@pytest.fixture(params=['dds', 'ros'])
def backend(request, started):
    return started[request.param]


def _table(node):
    return importlib.import_module(f'vsa_cubebot_control.nodes.{node}').PARAMETERS


@pytest.mark.parametrize('node', list(NODES))
def test_describe_shows_the_table(backend, node):
    from rcl_interfaces.srv import DescribeParameters
    table = list(_table(node))
    reply = backend.call(DescribeParameters, f'/{node}/describe_parameters',
                         DescribeParameters.Request(names=[p.name for p in table]))
    assert len(reply.descriptors) == len(table), (node, len(reply.descriptors))
    for p, d in zip(table, reply.descriptors):
        assert d.name == p.name and d.description == p.full_description and d.read_only == p.read_only, (node, d)
        if not (backend.backend == 'ros' and isinstance(p.default, list) and not p.default):
            assert d.type == TYPES[p.kind], (node, p.name, d.type)   # (rclpy types an empty list dynamically)
        fp = [(r.from_value, r.to_value) for r in d.floating_point_range]
        ir = [(r.from_value, r.to_value) for r in d.integer_range]
        rng = p.descriptor_range
        if rng is None:
            assert not fp and not ir, (node, p.name)
        elif p.kind == 'integer':
            assert ir == [rng] and not fp, (node, p.name, ir)
        else:
            assert fp == [rng] and not ir, (node, p.name, fp)


def _set(backend, node, name, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    request = SetParameters.Request(parameters=[Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE, double_value=value))])
    return backend.call(SetParameters, f'/{node}/set_parameters', request).results[0]


def test_out_of_range_and_open_ends_are_refused(backend):
    """publish_frequency of state_publisher is (0, 1e6] Hz: -1 is outside the descriptor (refused by the
    transport, naming the parameter), 0 passes the inclusive descriptor and is refused by the table's
    guard with its reason; a value inside is accepted. torque_arm_sim's command_timeout (0, inf]: inf is fine."""
    below = _set(backend, 'state_publisher', 'publish_frequency', -1.0)
    assert not below.successful and 'publish_frequency' in below.reason, below.reason
    zero = _set(backend, 'state_publisher', 'publish_frequency', 0.0)
    assert not zero.successful and zero.reason == 'publish_frequency: got 0.0, expected a number in (0, 1e+06] (Hz)'
    assert _set(backend, 'state_publisher', 'publish_frequency', 50.0).successful
    assert _set(backend, 'torque_arm_sim', 'command_timeout', math.inf).successful
    zeta = _set(backend, 'cartesian_stiffness_servo', 'damping_ratio', 0.0)
    assert not zeta.successful and 'expected a number in (0, 5]' in zeta.reason, zeta.reason
