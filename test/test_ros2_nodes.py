"""The nodes on rclpy behave as on dds: the same planning pipeline (trajectory_planner,
stiffness_optimizer, preset_lookup, module_bridge on use_sim_time) runs once on ``--transport ros``
and once on ``--transport dds``, each on its own domain, and real rclpy observers compare them:

- names, types and offered QoS of every publisher and subscription of every node;
- the latched (transient-local) plans: a late joiner gets exactly the last one, with the same numbers;
- parameters through the rcl parameter services: list, get, an accepted change that re-plans and a
  rejected one with the node's reason;
- /clock: with use_sim_time the bridge's commands are stamped with, and paced by, the published sim time;
- /diagnostics: the same statuses (names, levels, keys).

Other nodes on rclpy: test_ros2_graphs.py (vsa_cube_sim, servo, torque_arm_sim) and
test_ros2_packaging.py (`ros2 run` of every node). Skipped, with the reason, without rclpy.
"""

import numpy as np
import pytest

from proc_util import REPO
from ros2_util import NodeGroup, RclpyObserver, on_each, requires_rclpy

pytestmark = [pytest.mark.integration, pytest.mark.rclpy, requires_rclpy]

PARAMS = str(REPO / 'config' / 'circle_drawing.yaml')
NODES = ('trajectory_planner', 'stiffness_optimizer', 'preset_lookup', 'module_bridge')
PLANS = ('/circle/equilibrium_trajectory', '/circle/desired_path', '/circle/stiffness_trajectory',
         '/circle/preset_trajectory')
SIM_TIME_0 = 50.0   # s: the sim time the test's /clock starts at


class Side:
    """One backend's pipeline on its own domain, and a real rclpy observer on that domain."""

    def __init__(self, backend):
        self.backend = backend
        self.nodes = NodeGroup(backend, {node: ['--params-file', PARAMS, '--ros-args'] + (
            ['-p', 'use_sim_time:=true'] if node == 'module_bridge' else []) for node in NODES})
        self.domain = self.nodes.domain
        self.observer = RclpyObserver(self.domain, f'observer_{backend}')
        self.node = self.observer.node

    def spin_until(self, predicate, timeout):
        return self.observer.spin_until(predicate, timeout)

    def call(self, srv_type, name, request, timeout=60.0):
        """One service call (rcl parameter services), retried while the server is not matched yet."""
        try:
            return self.observer.call(srv_type, name, request, timeout)
        except AssertionError as exc:
            raise AssertionError(f'{self.backend}: {exc}') from None

    def close(self):
        self.observer.close()
        return self.nodes.close()


@pytest.fixture(scope='module')
def sides():
    both = {b: Side(b) for b in ('ros', 'dds')}
    try:
        for side in both.values():
            names = lambda s=side: {n for n, _ns in s.node.get_node_names_and_namespaces()}  # noqa: E731
            assert side.spin_until(lambda s=side, f=names: set(NODES) <= f(), 120), (side.backend, names())
        yield both
    finally:
        from concurrent.futures import ThreadPoolExecutor
        with ThreadPoolExecutor(len(both)) as pool:   # both sides' shutdowns overlap
            results = dict(zip(both, pool.map(lambda s: s.close(), both.values())))
        for backend, per_node in results.items():
            both[backend].nodes.assert_clean(per_node)


def endpoints(side, node):
    """{(kind, topic): (types, reliability, durability)} of one node, as rclpy's graph sees it."""
    n = side.node
    out = {}
    for kind, by_node, info in (('pub', n.get_publisher_names_and_types_by_node, n.get_publishers_info_by_topic),
                                ('sub', n.get_subscriber_names_and_types_by_node, n.get_subscriptions_info_by_topic)):
        for topic, types in by_node(node, '/'):
            if topic in ('/parameter_events', '/rosout'):
                continue   # rclpy's own (the dds backend does not implement them: doc/transport.md)
            qos = {(i.qos_profile.reliability.name, i.qos_profile.durability.name)
                   for i in info(topic) if i.node_name == node}
            out[(kind, topic)] = (tuple(types), tuple(sorted(qos)))
    return out


@pytest.mark.parametrize('node', NODES)
def test_names_types_and_qos_of_every_endpoint_match_dds(sides, node):
    want = lambda: endpoints(sides['dds'], node)  # noqa: E731
    # discovery fills in over a moment: wait until both views are complete and stable
    assert sides['dds'].spin_until(lambda: len(want()) >= 3, 30)
    assert sides['ros'].spin_until(lambda: endpoints(sides['ros'], node) == want(), 30), \
        (endpoints(sides['ros'], node), want())
    kinds = {kind for kind, _ in want()}
    assert kinds == {'pub', 'sub'} or node == 'trajectory_planner', want()
    assert ('pub', '/diagnostics') in want()


def late_joiners(side, kinds):
    """{topic: messages} that a fresh transient-local (PLAN QoS) subscription per topic of ``kinds``
    ({topic: message class}, all subscribed at once) gets within a few seconds."""
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.ros_backend import ros_class, ros_qos
    from vsa_cubebot_control.transport import messages as m
    got = {topic: [] for topic in kinds}
    subs = [side.node.create_subscription(ros_class(m.ros_type_name(kind)), topic, got[topic].append, ros_qos(QoS.PLAN))
            for topic, kind in kinds.items()]
    try:
        side.spin_until(lambda: all(got.values()), 15.0)
        side.spin_until(lambda: False, 0.5)     # and nothing more (keep-last 1)
        return got
    finally:
        for sub in subs:
            side.node.destroy_subscription(sub)


def test_latched_plans_reach_a_late_joiner_once_with_the_same_numbers(sides):
    from vsa_cubebot_control.transport import messages as m
    kinds = {'/circle/equilibrium_trajectory': m.JointTrajectory, '/circle/desired_path': m.Path,
             '/circle/stiffness_trajectory': m.JointTrajectory, '/circle/preset_trajectory': m.JointTrajectory}
    def joiners(side):    # each side on its own thread (its own rclpy context): side by side
        assert side.spin_until(lambda: all(side.node.count_publishers(t) for t in PLANS), 60)
        return late_joiners(side, kinds)
    got = on_each(sides, joiners)
    for topic, kind in kinds.items():
        ros, dds = got['ros'][topic], got['dds'][topic]
        assert len(ros) == len(dds) == 1, (topic, len(ros), len(dds))   # keep-last 1: only the last plan
        if kind is m.Path:
            a = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in ros[0].poses])
            b = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in dds[0].poses])
        else:
            assert list(ros[0].joint_names) == list(dds[0].joint_names)
            a = np.array([list(p.positions) for p in ros[0].points])
            b = np.array([list(p.positions) for p in dds[0].points])
        assert a.shape == b.shape and a.shape[0] == 100 and np.allclose(a, b, rtol=0, atol=1e-12), topic


def test_parameters_list_get_accept_and_reject_with_the_same_reason(sides):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, ListParameters, SetParameters
    def calls(side):   # each side on its own thread (its own rclpy context): side by side
        names = side.call(ListParameters, '/trajectory_planner/list_parameters', ListParameters.Request()).result.names
        got = side.call(GetParameters, '/trajectory_planner/get_parameters',
                        GetParameters.Request(names=['circle.radius_mm', 'circle.points']))
        values = [(v.type, v.double_value, v.integer_value) for v in got.values]
        bad = SetParameters.Request(parameters=[Parameter(name='circle.radius_mm', value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=900.0))])
        rejected = side.call(SetParameters, '/trajectory_planner/set_parameters', bad).results[0]
        good = SetParameters.Request(parameters=[Parameter(name='circle.radius_mm', value=ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=40.0))])
        accepted = side.call(SetParameters, '/trajectory_planner/set_parameters', good).results[0]
        after = side.call(GetParameters, '/trajectory_planner/get_parameters',
                          GetParameters.Request(names=['circle.radius_mm'])).values[0].double_value
        return set(names), values, rejected.successful, rejected.reason, accepted.successful, after
    seen = on_each(sides, calls)
    ros, dds = seen['ros'], seen['dds']
    # rclpy (Jazzy) also declares start_type_description_service (read-only; it starts the
    # ~/get_type_description service, which the dds backend does not serve: doc/transport.md)
    assert ros[0] - dds[0] == {'start_type_description_service'} and dds[0] <= ros[0], (ros[0], dds[0])
    assert {'circle.radius_mm', 'circle.points', 'arm_config', 'use_sim_time'} <= dds[0]
    assert ros[1] == dds[1] == [(ParameterType.PARAMETER_DOUBLE, 45.0, 0), (ParameterType.PARAMETER_INTEGER, 0.0, 100)]
    assert ros[2] is dds[2] is False and ros[3] == dds[3] and 'no plan for these parameters' in ros[3]
    assert ros[4] is dds[4] is True and ros[5] == dds[5] == 40.0


def test_use_sim_time_commands_follow_the_published_clock(sides):
    """module_bridge (use_sim_time) stamps /vsa_cubes/command with the sim time it got on /clock
    and, with the clock stopped, sends nothing (its 200 Hz timer runs on sim time)."""
    from rosgraph_msgs.msg import Clock
    from trajectory_msgs.msg import JointTrajectory
    from rclpy.qos import QoSProfile
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.ros_backend import ros_qos

    def run(side):   # each side on its own thread (its own rclpy context): side by side
        got = []
        sub = side.node.create_subscription(JointTrajectory, '/vsa_cubes/command', got.append, ros_qos(QoS.COMMAND))
        pub = side.node.create_publisher(Clock, '/clock', QoSProfile(depth=1))
        try:
            assert side.spin_until(lambda: pub.get_subscription_count() >= 1 and sub.get_publisher_count() >= 1, 30)
            stamps = []
            for k in range(100):                        # 0.5 s of sim time in 5 ms steps, over ~1 s of wall time
                ns = int(SIM_TIME_0 * 1e9) + k * 5_000_000
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = ns // 10**9, ns % 10**9
                pub.publish(msg)
                stamps.append(ns)
                side.spin_until(lambda: False, 0.01)
            side.spin_until(lambda: False, 0.5)
            n_running = len(got)
            side.spin_until(lambda: False, 1.0)          # clock stopped: no tick, no command
            n_stopped = len(got) - n_running
            cmd_ns = [c.header.stamp.sec * 10**9 + c.header.stamp.nanosec for c in got]
            return n_running, n_stopped, set(cmd_ns) <= set(stamps), min(cmd_ns, default=0)
        finally:
            side.node.destroy_subscription(sub)
            side.node.destroy_publisher(pub)
    results = on_each(sides, run)
    for backend, (n_running, n_stopped, on_grid, first) in results.items():
        assert n_running >= 20, (backend, results)
        assert n_stopped == 0, (backend, results)
        assert on_grid and first >= SIM_TIME_0 * 1e9, (backend, results)


def test_diagnostics_report_the_same_statuses(sides):
    from diagnostic_msgs.msg import DiagnosticArray
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.ros_backend import ros_qos

    def run(side):   # each side on its own thread (its own rclpy context): side by side
        statuses = {}

        def on(msg):
            for s in msg.status:
                statuses[s.name] = (s.level, tuple(sorted(kv.key for kv in s.values)))
        sub = side.node.create_subscription(DiagnosticArray, '/diagnostics', on, ros_qos(QoS.STREAM))
        try:
            assert side.spin_until(lambda: {'trajectory_planner: plan', 'stiffness_optimizer: stiffness',
                                            'preset_lookup: presets'} <= set(statuses), 30), statuses
        finally:
            side.node.destroy_subscription(sub)
        return {k: v for k, v in statuses.items() if not k.startswith('module_bridge')}
    seen = on_each(sides, run)
    assert seen['ros'] == seen['dds']
    assert all(level == b'\x00' for level, _ in seen['ros'].values()), seen['ros']
