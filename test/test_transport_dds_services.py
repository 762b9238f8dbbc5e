"""Service endpoints of the dds backend as rmw_cyclonedds makes them: USER_DATA and reply timing.

rmw_cyclonedds (rmw_node.cpp) tags both endpoints of a service with ``serviceid=<id>;`` and of a
client with ``clientid=<id>;``, then ``typehash=<RIHS01 of the request / response type>;``, and
``rmw_send_response`` waits up to 100 ms for the client's reply reader (found by its clientid)
to match before it writes the reply. A client whose request writer has matched before its reply
reader (lopsided discovery) would otherwise never get its reply. Checked here with a plain
Cyclone client that follows those rules; test/test_ros2_cli.py runs the real ros2cli.
"""

import re
import threading
import time

import pytest
from cyclonedds.builtin import BuiltinDataReader, BuiltinTopicDcpsPublication, BuiltinTopicDcpsSubscription
from cyclonedds.core import Policy, Qos
from cyclonedds.domain import DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from vsa_cubebot_control.transport import create_transport
from vsa_cubebot_control.transport import param_services as ps
from vsa_cubebot_control.transport.dds_backend import REPLY_MATCH_TIMEOUT_S, service_user_data, user_data_value
from proc_util import fresh_domain

pytestmark = pytest.mark.integration
DOMAIN = fresh_domain()
CSID = re.compile(r'^(serviceid|clientid)=( [0-9a-f]|[0-9a-f]{2})(\.[0-9a-f]{1,2}){15};typehash=RIHS01_[0-9a-f]{64};$')


@pytest.fixture(scope='module')
def server():
    """A dds node with its parameter services, spun on a thread; a timer counts its ticks."""
    t = create_transport('srv_node', backend='dds', domain_id=DOMAIN)
    t.declare_parameter('gain', 2.0)
    ticks = []
    t.create_timer(0.01, lambda: ticks.append(time.monotonic()))
    thread = threading.Thread(target=t.spin, daemon=True)
    thread.start()
    yield t, ticks
    t.shutdown()
    thread.join(5)


def test_service_user_data_format():
    sid = bytes([0x01, 0x10, 0x02, 0xf5, 0x0c, 0xc0, 0x53, 0xcc, 0xdb, 0x98, 0x6f, 0xe9, 0, 0, 0, 1])
    # the layout rmw_cyclonedds' csid_to_string() writes (first octet std::setw(2), then ".%x")
    assert service_user_data('service', sid) == 'serviceid= 1.10.2.f5.c.c0.53.cc.db.98.6f.e9.0.0.0.1;'
    assert service_user_data('client', bytes(range(0xf0, 0x100))) == \
        'clientid=f0.f1.f2.f3.f4.f5.f6.f7.f8.f9.fa.fb.fc.fd.fe.ff;'
    with pytest.raises(Exception, match='16 bytes'):
        service_user_data('service', b'short')


def test_every_service_endpoint_carries_serviceid_and_typehash(server):
    t, _ = server
    dp = DomainParticipant(DOMAIN)
    pubs, subs = BuiltinDataReader(dp, BuiltinTopicDcpsPublication), BuiltinDataReader(dp, BuiltinTopicDcpsSubscription)
    found = {}
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and len(found) < 12:
        for s in pubs.take(N=500) + subs.take(N=500):
            if s.topic_name.startswith(('rq/srv_node/', 'rr/srv_node/')):
                found[s.topic_name] = bytes(s.qos[Policy.Userdata].data).decode()
        time.sleep(0.05)
    assert len(found) == 12, sorted(found)
    ids = {}
    for topic, ud in found.items():
        assert CSID.match(ud), f'{topic}: {ud!r}'
        service = topic[3:].rsplit('Re', 1)[0]
        ids.setdefault(service, set()).add(user_data_value(_qos(ud), 'serviceid'))
        kind = 'Request' if topic.startswith('rq/') else 'Response'
        cls = getattr(ps, ''.join(w.capitalize() for w in service.split('/')[-1].split('_')) + '_' + kind)
        assert user_data_value(_qos(ud), 'typehash') == cls.__type_hash__
    # the request reader and the reply writer of one service share one id; services differ
    assert all(len(v) == 1 for v in ids.values()), ids
    assert len({next(iter(v)) for v in ids.values()}) == 6


def _qos(user_data: str) -> Qos:
    return Qos(Policy.Userdata(data=user_data.encode()))


class Client:
    """A rmw_cyclonedds-style client of ``srv_node``'s get_parameters (clientid in USER_DATA)."""

    def __init__(self, client_id: bytes, with_id: bool = True):
        self.dp = DomainParticipant(DOMAIN)
        ud = (service_user_data('client', client_id) if with_id else '')
        self.req_qos = Qos(Policy.Reliability.Reliable(10**9), Policy.History.KeepLast(10),
                           Policy.Userdata(data=(ud + f'typehash={ps.GetParameters_Request.__type_hash__};').encode()))
        self.rep_qos = Qos(Policy.Reliability.Reliable(10**9), Policy.History.KeepLast(10),
                           Policy.Userdata(data=(ud + f'typehash={ps.GetParameters_Response.__type_hash__};').encode()))
        self.writer = DataWriter(self.dp, Topic(self.dp, 'rq/srv_node/get_parametersRequest', ps.GetParameters_Request),
                                 qos=self.req_qos)
        self.reader = None

    def open_reply_reader(self):
        self.reader = DataReader(self.dp, Topic(self.dp, 'rr/srv_node/get_parametersReply', ps.GetParameters_Response),
                                 qos=self.rep_qos)

    def wait_request_matched(self, timeout=15.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self.writer.get_matched_subscriptions():
            time.sleep(0.01)
        assert self.writer.get_matched_subscriptions(), 'request writer never matched the service'
        time.sleep(0.2)  # and the server's reader has matched us (discovery runs both ways)

    def request(self, seq: int):
        self.writer.write(ps.GetParameters_Request(guid=0xabc, seq=seq, names=['gain']))

    def replies(self, timeout: float):
        deadline = time.monotonic() + timeout
        got = []
        while time.monotonic() < deadline and not got:
            got = [s for s in self.reader.take(N=10)]
            time.sleep(0.005)
        return got


def test_reply_waits_for_a_late_reply_reader(server):
    """Lopsided discovery: the request arrives before the client's reply reader has matched."""
    client = Client(bytes(range(16)))
    client.wait_request_matched()
    client.request(seq=7)
    time.sleep(0.02)
    client.open_reply_reader()  # created 20 ms after the request; discovery of it takes a few ms more
    replies = client.replies(timeout=5.0)
    assert [(r.guid, r.seq) for r in replies] == [(0xabc, 7)], replies
    assert replies[0].values[0].double_value == 2.0


def test_reply_to_a_client_that_never_listens_is_dropped_after_the_bound_and_node_keeps_ticking(server, monkeypatch):
    t, ticks = server
    warned = []
    # the node's own warning call (stderr capture depends on which test first bound the log handler)
    monkeypatch.setattr(t.logger, 'warning', lambda msg, *a, **k: warned.append(msg) or True)
    client = Client(bytes(range(16, 32)))
    client.wait_request_matched()
    sent = time.monotonic()
    client.request(seq=9)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and not any('did not match' in w for w in warned):
        time.sleep(0.01)
    waited = time.monotonic() - sent
    assert REPLY_MATCH_TIMEOUT_S <= waited < REPLY_MATCH_TIMEOUT_S + 5.0, waited
    during = [x for x in ticks if sent <= x <= sent + REPLY_MATCH_TIMEOUT_S]
    assert len(during) >= 3, f'the node spun only {len(during)} timer ticks while the reply waited'
    assert not t._pending_replies


def test_client_without_id_is_answered_at_once(server):
    client = Client(bytes(16), with_id=False)
    client.open_reply_reader()
    client.wait_request_matched()
    client.request(seq=3)
    assert [(r.guid, r.seq) for r in client.replies(timeout=5.0)] == [(0xabc, 3)]
