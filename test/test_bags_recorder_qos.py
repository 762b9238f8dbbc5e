"""The recorder takes offered QoS from the transport's public discovery API (isolated domain)."""


import pytest

from vsa_cubebot_control.bags.recorder import Recorder
from vsa_cubebot_control.bags.writer import McapBagWriter
from vsa_cubebot_control.transport import QoS, create_transport
from vsa_cubebot_control.transport import messages as m
from proc_util import fresh_domain

pytestmark = [pytest.mark.integration, pytest.mark.filterwarnings('ignore::DeprecationWarning')]


@pytest.fixture
def pair(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(fresh_domain()))
    pub_side = create_transport('qos_probe_pub', backend='dds')
    rec_side = create_transport('qos_probe_rec', backend='dds')
    yield pub_side, rec_side
    rec_side.shutdown()
    pub_side.shutdown()


def test_offered_qos_from_discovery_is_stored_and_chosen(pair, tmp_path):
    """Topics outside the topic contract: only discovery can know a best-effort / transient-local
    publisher (the fallback would store reliable, volatile, keep-last 10)."""
    pub_side, rec_side = pair
    be = pub_side.create_publisher(m.String, '/qos_probe/best_effort', QoS(depth=5, reliability='best_effort'))
    tl = pub_side.create_publisher(m.String, '/qos_probe/latched', QoS.PLAN)
    tl.publish(m.String(data='latched before the recorder'))
    assert rec_side.spin_until(lambda: len(rec_side.get_publishers_qos('/qos_probe/best_effort')) == 1
                               and len(rec_side.get_publishers_qos('/qos_probe/latched')) == 1, 10)
    bag = tmp_path / 'probe.mcap'
    writer = McapBagWriter(bag)
    rec = Recorder(rec_side, writer, ['/qos_probe/best_effort', '/qos_probe/latched'])
    assert rec_side.spin_until(lambda: rec.counts.get('/qos_probe/latched', 0) == 1, 10), \
        'transient-local sample not delivered: the subscription was not transient-local'
    rec.close()
    writer.close()
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        offered = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    (p,) = offered['/qos_probe/best_effort']
    assert (p.reliability.name, p.durability.name, p.depth) == ('BEST_EFFORT', 'VOLATILE', 5)
    (p,) = offered['/qos_probe/latched']
    assert (p.reliability.name, p.durability.name, p.depth) == ('RELIABLE', 'TRANSIENT_LOCAL', 1)


def test_recorder_uses_the_public_transport_api(pair, tmp_path, monkeypatch):
    """Whatever ``get_publishers_qos`` says is what the bag stores (no private discovery path)."""
    pub_side, rec_side = pair
    pub_side.create_publisher(m.String, '/qos_probe/any', QoS.STREAM)
    assert rec_side.spin_until(lambda: rec_side.get_topic_names_and_types() and any(
        i.name == '/qos_probe/any' for i in rec_side.get_topic_names_and_types()), 10)
    told = [QoS('best_effort', 'volatile', 'keep_last', 3), QoS('reliable', 'volatile', 'keep_last', 7)]
    asked = []
    monkeypatch.setattr(rec_side, 'get_publishers_qos', lambda topic: asked.append(topic) or told)
    bag = tmp_path / 'any.mcap'
    with McapBagWriter(bag) as writer:
        Recorder(rec_side, writer, ['/qos_probe/any']).close()
    assert asked == ['/qos_probe/any']
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        (conn,) = reader.connections
        got = [(p.reliability.name, p.depth) for p in conn.ext.offered_qos_profiles]
    assert got == [('BEST_EFFORT', 3), ('RELIABLE', 7)]


def test_discovery_stops_once_every_requested_topic_is_subscribed(pair, tmp_path, monkeypatch):
    """As ros2 bag record: the bus is looked at until the last requested topic appears, then never
    again (each look reads every endpoint's QoS); a topic announced later is still recorded."""
    pub_side, rec_side = pair
    first = pub_side.create_publisher(m.String, '/qos_probe/first', QoS.STREAM)
    assert rec_side.spin_until(lambda: any(i.name == '/qos_probe/first' for i in rec_side.get_topic_names_and_types()),
                               10)
    looks = []
    real = rec_side.get_topic_names_and_types
    monkeypatch.setattr(rec_side, 'get_topic_names_and_types', lambda: looks.append(1) or real())
    with McapBagWriter(tmp_path / 'stop.mcap') as writer:
        rec = Recorder(rec_side, writer, ['/qos_probe/first', '/qos_probe/later'], discovery_period_s=0.02)
        rec_side.spin_until(lambda: False, 0.3)
        assert rec.discovering and len(looks) >= 5 and set(rec.counts) == {'/qos_probe/first'}
        later = pub_side.create_publisher(m.String, '/qos_probe/later', QoS.STREAM)
        assert rec_side.spin_until(lambda: not rec.discovering, 10)
        stopped_at = len(looks)
        rec_side.spin_until(lambda: False, 0.3)
        assert len(looks) == stopped_at            # no look at the bus after the last subscription
        assert rec_side.spin_until(lambda: later.get_subscription_count() == 1 and first.get_subscription_count() == 1,
                                   10)
        later.publish(m.String(data='x'))
        first.publish(m.String(data='y'))
        assert rec_side.spin_until(lambda: rec.counts['/qos_probe/later'] == 1 and rec.counts['/qos_probe/first'] == 1,
                                   10)
        rec.close()


def test_taps_get_every_recorded_message_of_their_topic(pair, tmp_path):
    """Recorder taps: the bytes written to the bag are handed on, in order, for the tapped topic only."""
    pub_side, rec_side = pair
    tapped = pub_side.create_publisher(m.String, '/qos_probe/tapped', QoS.STREAM)
    other = pub_side.create_publisher(m.String, '/qos_probe/other', QoS.STREAM)
    got = []
    bag = tmp_path / 'tap.mcap'
    with McapBagWriter(bag) as writer:
        rec = Recorder(rec_side, writer, ['/qos_probe/tapped', '/qos_probe/other'],
                       taps={'/qos_probe/tapped': lambda data, info: got.append(data)})
        assert rec_side.spin_until(lambda: tapped.get_subscription_count() == 1 and other.get_subscription_count() == 1,
                                   10)
        for k in range(5):
            tapped.publish(m.String(data=f't{k}'))
            other.publish(m.String(data=f'o{k}'))
        assert rec_side.spin_until(lambda: rec.counts['/qos_probe/tapped'] == 5 and rec.counts['/qos_probe/other'] == 5,
                                   10)
        rec.close()
    from vsa_cubebot_control.bags.reader import BagReader
    written = [msg.data for msg in BagReader(bag).messages(topics=['/qos_probe/tapped'])]
    assert got == written and [m.deserialize(m.String, d).data for d in got] == [f't{k}' for k in range(5)]
