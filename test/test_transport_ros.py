"""The ros backend (rclpy). Skipped, with the reason, where rclpy does not import (ros2_util)."""

import os

import pytest

from vsa_cubebot_control.transport import QoS, SetParametersResult, create_transport
from vsa_cubebot_control.transport import messages as m
from proc_util import check_decoder_subscription, check_timer_reset, fresh_domain, spin_until
from ros2_util import requires_rclpy

pytestmark = [pytest.mark.rclpy, requires_rclpy]

os.environ.setdefault('ROS_DOMAIN_ID', str(fresh_domain()))
# message mirrors only: service parts (pkg/srv/*, service_msgs/ServiceEventInfo; registered once
# transport.services is imported) have no rclpy message class and are checked in test_bags_play_controls
GRAPH_TYPES = [n for n in m.all_types()
               if not n.startswith(('rmw_dds_common/', 'service_msgs/')) and '/srv/' not in n]


@pytest.mark.parametrize('name', GRAPH_TYPES)
def test_conversion_roundtrip_and_same_bytes(name):
    from rclpy.serialization import serialize_message
    from vsa_cubebot_control.transport.ros_backend import from_ros, to_ros
    cls = m.get_type(name)
    msg = cls()
    ros_msg = to_ros(msg)
    assert from_ros(ros_msg, cls) == msg
    # rmw may pad the serialized form to 4 bytes; the content must be ours
    assert m.deserialize(name, serialize_message(ros_msg)) == msg


def test_joint_state_and_diagnostics_values():
    from rclpy.serialization import serialize_message
    from vsa_cubebot_control.transport.ros_backend import from_ros, to_ros
    js = m.JointState(name=['a', 'b'], position=[1.0, 2.0], velocity=[0.5, 0.25], effort=[])
    assert m.deserialize(m.JointState, serialize_message(to_ros(js))) == js
    diag = m.DiagnosticArray(status=[m.DiagnosticStatus(level=2, name='n', values=[m.KeyValue('k', 'v')])])
    ros_diag = to_ros(diag)
    assert ros_diag.status[0].level == b'\x02'
    assert from_ros(ros_diag, m.DiagnosticArray) == diag


def test_parameter_rejection_on_rclpy():
    tr = create_transport('ros_param_node', backend='ros', parameter_overrides=['gain:=4.0'])
    try:
        assert tr.declare_parameter('gain', 1.0) == 4.0
        tr.add_on_set_parameters_callback(
            lambda c: SetParametersResult(False, 'too big') if c.get('gain', 0) > 10 else True)
        result = tr.set_parameters({'gain': 50.0})
        assert not result.successful and result.reason == 'too big'
        assert tr.get_parameter('gain') == 4.0
        assert tr.set_parameters({'gain': 5}).successful and tr.get_parameter('gain') == 5.0
    finally:
        tr.shutdown()


def test_pub_sub_on_rclpy():
    a = create_transport('ros_pub', backend='ros')
    b = create_transport('ros_sub', backend='ros')
    try:
        got, raw = [], []
        b.create_subscription(m.String, '/ros_chatter', lambda msg: got.append(msg.data), QoS.STREAM)
        b.create_serialized_subscription(m.String, '/ros_chatter', lambda d, i: raw.append(d), QoS.STREAM)
        pub = a.create_publisher(m.String, '/ros_chatter', QoS.STREAM)
        for _ in range(100):
            pub.publish(m.String(data='hi'))
            a.spin_once(0.01)
            b.spin_once(0.05)
            if got and raw:
                break
        assert got and got[0] == 'hi'
        assert raw and m.deserialize(m.String, raw[0]).data == 'hi'
    finally:
        a.shutdown(), b.shutdown()


def test_qos_matching_on_rclpy():
    """As on dds: a best-effort publisher does not feed a reliable subscription; transient-local
    reaches a late joiner (keep-last 1); get_publishers_qos reports the offered profiles."""
    a = create_transport('ros_qos_pub', backend='ros')
    plan = a.create_publisher(m.String, '/ros_plan', QoS.PLAN)
    plan.publish(m.String(data='plan 1'))
    plan.publish(m.String(data='plan 2'))
    b = create_transport('ros_qos_sub', backend='ros')
    try:
        reliable_got, best_effort_got, latched = [], [], []
        b.create_subscription(m.String, '/ros_be', lambda x: reliable_got.append(x), QoS.STREAM)
        b.create_subscription(m.String, '/ros_be', lambda x: best_effort_got.append(x), QoS.SENSOR_DATA)
        b.create_subscription(m.String, '/ros_plan', lambda x: latched.append(x.data), QoS.PLAN)
        pub = a.create_publisher(m.String, '/ros_be', QoS.SENSOR_DATA)
        for _ in range(200):
            pub.publish(m.String(data='x'))
            spin_until([a, b], lambda: False, 0.02)
            if len(best_effort_got) >= 5 and latched:
                break
        assert len(best_effort_got) >= 5 and reliable_got == []
        assert pub.get_subscription_count() == 1
        assert latched == ['plan 2']
        assert spin_until([b], lambda: len(b.get_publishers_qos('/ros_be')) == 1, 5)
        # DDS discovery does not carry the history depth (ros2 topic info -v: "UNKNOWN"): compare
        # the policies that matching uses
        assert [(q.reliability, q.durability) for q in b.get_publishers_qos('/ros_be')] == [('best_effort', 'volatile')]
        assert [(q.reliability, q.durability) for q in b.get_publishers_qos('/ros_plan')] == [('reliable', 'transient_local')]
    finally:
        a.shutdown(), b.shutdown()


def test_raising_callback_keeps_the_ros_node_running():
    a = create_transport('ros_raise_pub', backend='ros')
    b = create_transport('ros_raiser', backend='ros')
    try:
        got = []

        def bad(msg):
            got.append(msg.data)
            raise RuntimeError('boom in callback')
        b.create_subscription(m.String, '/ros_raise', bad, QoS.STREAM)
        pub = a.create_publisher(m.String, '/ros_raise', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 5)
        for i in range(3):
            pub.publish(m.String(data=str(i)))
        assert spin_until([b], lambda: len(got) == 3, 5) and b.ok()
    finally:
        a.shutdown(), b.shutdown()


def test_recorder_on_the_ros_backend_stores_offered_qos(tmp_path):
    """The recorder's public-API discovery (get_publishers_info_by_topic) on rclpy."""
    from vsa_cubebot_control.bags.reader import BagReader
    from vsa_cubebot_control.bags.recorder import Recorder
    from vsa_cubebot_control.bags.writer import McapBagWriter
    a = create_transport('ros_rec_pub', backend='ros')
    b = create_transport('ros_rec', backend='ros')
    try:
        pub = a.create_publisher(m.String, '/ros_rec_be', QoS(depth=5, reliability='best_effort'))
        assert spin_until([a, b], lambda: len(b.get_publishers_qos('/ros_rec_be')) == 1, 5)
        writer = McapBagWriter(tmp_path / 'ros.mcap')
        rec = Recorder(b, writer, ['/ros_rec_be'])
        for _ in range(200):
            pub.publish(m.String(data='x'))
            spin_until([a, b], lambda: False, 0.01)
            if rec.counts.get('/ros_rec_be', 0) >= 3:
                break
        rec.close()
        path = writer.close()
        assert rec.counts['/ros_rec_be'] >= 3
        (qos,) = BagReader(path).topics()['/ros_rec_be'].qos
        assert (qos.reliability, qos.durability) == ('best_effort', 'volatile')
    finally:
        a.shutdown(), b.shutdown()


def test_two_processes_talk_over_ros():
    import subprocess
    import sys
    env = dict(os.environ, PYTHONUNBUFFERED='1')
    args = [sys.executable, '-m', 'vsa_cubebot_control.transport.demo_nodes']
    talker = subprocess.Popen([*args, 'talker', '--transport', 'ros', '--ros-args', '-p', 'rate_hz:=50.0'],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        listener = subprocess.run([*args, 'listener', '--transport', 'ros', '--ros-args', '-p', 'count:=10'],
                                  env=env, capture_output=True, text=True, timeout=60)
        assert listener.returncode == 0, listener.stderr
        assert 'DONE 10' in listener.stdout
    finally:
        talker.terminate()
        talker.wait(timeout=30)


def test_spin_once_runs_every_ready_callback_and_domain_id_isolates():
    """One spin_once drains what is ready (rclpy's own spin_once runs one callback), as on dds; a
    transport given ``domain_id`` is alone on that domain (its own rclpy context)."""
    import time
    domain = fresh_domain()
    a = create_transport('ros_burst_pub', backend='ros', domain_id=domain)
    b = create_transport('ros_burst_sub', backend='ros', domain_id=domain)
    other = create_transport('ros_other_domain', backend='ros', domain_id=(domain % 200) + 1)
    try:
        got = []
        b.create_subscription(m.String, '/ros_burst', lambda x: got.append(x.data), QoS('reliable', 'volatile',
                                                                                         'keep_last', 100))
        pub = a.create_publisher(m.String, '/ros_burst', QoS('reliable', 'volatile', 'keep_last', 100))
        lonely = other.create_publisher(m.String, '/ros_burst', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 10)
        for i in range(50):
            pub.publish(m.String(data=str(i)))
        time.sleep(1.5)            # let all 50 arrive (reliable, loopback), then one spin_once takes them all
        b.spin_once(0.5)
        assert got == [str(i) for i in range(50)]
        assert lonely.get_subscription_count() == 0
        assert ('ros_other_domain', '/') not in b.get_node_names_and_namespaces()
    finally:
        a.shutdown(), b.shutdown(), other.shutdown()


def test_one_node_logs_at_every_severity_on_rclpy(capfd):
    """rclpy refuses a second severity from one call site ("Logger severity cannot be changed
    between calls"); the node logger must log info then warning then error (it once killed the
    torque_arm_sim on its first warning)."""
    tr = create_transport('ros_log_levels', backend='ros')
    try:
        for _ in range(2):
            tr.logger.info('an info line')
            tr.logger.warning('a warning line')
            tr.logger.error('an error line')
            tr.logger.fatal('a fatal line')
        err = capfd.readouterr().err
        for text in ('an info line', 'a warning line', 'an error line', 'a fatal line'):
            assert err.count(text) == 2, err
    finally:
        tr.shutdown()


def test_parameter_range_and_read_only_on_rclpy():
    """A declared range reaches rclpy's ParameterDescriptor (what ``ros2 param describe`` shows) and
    rclpy enforces it; read-only is enforced too (issue 12 item 3 / issue 15 item 4)."""
    tr = create_transport('ros_range_node', backend='ros')
    try:
        assert tr.declare_parameter('zeta', 0.7, description='damping ratio', range_=(0.05, 5.0)) == 0.7
        assert tr.declare_parameter('count', 3, range_=(1, 10)) == 3
        assert tr.declare_parameter('port', 'x', read_only=True) == 'x'
        d = tr.node.describe_parameter('zeta')
        assert (d.floating_point_range[0].from_value, d.floating_point_range[0].to_value) == (0.05, 5.0)
        assert tr.node.describe_parameter('count').integer_range[0].to_value == 10
        assert not tr.set_parameters({'zeta': 6.0}).successful and tr.get_parameter('zeta') == 0.7
        assert tr.set_parameters({'zeta': 1.0}).successful
        assert not tr.set_parameters({'count': 11}).successful
        assert not tr.set_parameters({'port': 'y'}).successful and tr.get_parameter('port') == 'x'
    finally:
        tr.shutdown()


def test_own_decoder_subscription_on_rclpy():
    """As on dds: ``decode=`` makes a serialized rclpy subscription whose callback gets the decoder's
    result (no rclpy message, no conversion); a sample it raises for is dropped and counted."""
    a = create_transport('ros_decode_pub', backend='ros')
    b = create_transport('ros_decode_sub', backend='ros')
    try:
        check_decoder_subscription(a, b, '/ros_decoded', bad_sample=1)
    finally:
        a.shutdown(), b.shutdown()


def test_timer_reset_on_rclpy():
    """rclpy's Timer.reset behind ``Timer.reset``: reset every ~10 ms, a 200 ms timer never fires;
    after the last reset it fires one period later."""
    tr = create_transport('ros_reset', backend='ros')
    try:
        check_timer_reset(tr)
    finally:
        tr.shutdown()


def _loop_messages():
    """Random messages of every type fixed_cdr encodes (what the ros backend now publishes as bytes)."""
    import numpy as np
    rng = np.random.default_rng(7)
    for i in range(40):
        n = int(rng.integers(0, 9))
        stamp = m.Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
        header = m.Header(stamp=stamp, frame_id='f' * int(rng.integers(0, 6)))
        vals = lambda k: [float(v) for v in rng.normal(size=k)]      # noqa: E731
        yield m.JointState(header=header, name=[f'j{k}' * (k + 1) for k in range(n)], position=vals(n),
                           velocity=vals(n if i % 3 else 0), effort=vals(n if i % 2 else 0))
        yield m.Float64MultiArray(layout=m.MultiArrayLayout(dim=[m.MultiArrayDimension(f'joints stamp={i}', n, n)]),
                                  data=vals(n))
        yield m.PoseStamped(header=header, pose=m.Pose(position=m.Point(*vals(3)), orientation=m.Quaternion(*vals(4))))
        yield m.WrenchStamped(header=header, wrench=m.Wrench(force=m.Vector3(*vals(3)), torque=m.Vector3(*vals(3))))
        yield m.MarkerArray(markers=[m.Marker(
            header=header, ns='ns', id=k, type=int(rng.integers(0, 12)), action=0,
            pose=m.Pose(position=m.Point(*vals(3)), orientation=m.Quaternion(*vals(4))), scale=m.Vector3(*vals(3)),
            color=m.ColorRGBA(0.25, 0.5, 1.0, 1.0), lifetime=m.Duration(sec=1, nanosec=5), frame_locked=bool(k % 2),
            points=[m.Point(*vals(3)) for _ in range(k)], colors=[m.ColorRGBA(1.0, 0.0, 0.5, 1.0)] * (k % 2),
            text='t' * k, mesh_resource='') for k in range(n % 4)])
        yield m.DiagnosticArray(header=header, status=[m.DiagnosticStatus(
            level=int(rng.integers(0, 4)), name='n' * (k + 1), message='msg', hardware_id='hw',
            values=[m.KeyValue(key='k', value=str(v)) for v in vals(k)]) for k in range(n % 3)])


def test_fixed_layout_bytes_are_what_rclpy_reads_and_writes():
    """The ros backend publishes fixed_cdr's bytes for these types and decodes rclpy's bytes with it:
    rclpy deserialises ours to the same message, and ours read rclpy's serialisation back."""
    from rclpy.serialization import deserialize_message, serialize_message
    from vsa_cubebot_control.transport.fixed_cdr import DECODERS, ENCODERS
    from vsa_cubebot_control.transport.ros_backend import from_ros, ros_class, to_ros
    seen = set()
    for msg in _loop_messages():
        cls = type(msg)
        seen.add(cls)
        ros_type = ros_class(m.ros_type_name(cls))
        assert from_ros(deserialize_message(ENCODERS[cls](msg), ros_type), cls) == msg
        if cls in DECODERS:
            assert DECODERS[cls](serialize_message(to_ros(msg))) == msg
    assert seen == set(ENCODERS)


def test_loop_messages_cross_rclpy_nodes_through_the_fixed_codec():
    """rclpy publisher -> rclpy subscriber, both through fixed_cdr: the values arrive unchanged."""
    import time
    a = create_transport('ros_fixed_pub', backend='ros')
    b = create_transport('ros_fixed_sub', backend='ros')
    try:
        got = []
        b.create_subscription(m.JointState, '/ros_fixed_states', got.append, QoS.STREAM)
        pub = a.create_publisher(m.JointState, '/ros_fixed_states', QoS.STREAM)
        assert spin_until([a, b], lambda: pub.get_subscription_count() == 1, 10)
        sent = m.JointState(header=m.Header(stamp=m.Time(sec=3, nanosec=4), frame_id='base'), name=['a', 'b'],
                            position=[1.5, -2.25], velocity=[0.125, 0.0], effort=[])
        pub.publish(sent)
        time.sleep(0.01)
        assert spin_until([b], lambda: got, 10)
        assert got[0] == sent and type(got[0].position) is list
    finally:
        a.shutdown(), b.shutdown()
