"""Shared helpers of the graph integration tests: spawn nodes, probe topics on a test domain."""

import subprocess
import sys
import time
from pathlib import Path

import pytest

from proc_util import make_env, read_until
from vsa_cubebot_control.launcher import READY_MARK


REPO = Path(__file__).resolve().parent.parent
PARAMS = str(REPO / 'config' / 'circle_drawing.yaml')


def spawn_node(env, name, *params):
    args = [sys.executable, '-m', f'vsa_cubebot_control.nodes.{name}']
    args += ['--transport', 'dds', '--params-file', PARAMS]
    if params:
        args.append('--ros-args')
        for p in params:
            args += ['-p', p]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, bufsize=1)


class Probe:
    """An in-test dds node that records messages per topic and publishes test inputs."""

    def __init__(self, domain: int, name: str = 'probe'):
        from vsa_cubebot_control.transport import create_transport
        self.t = create_transport(name, backend='dds', domain_id=domain)
        self.msgs = {}
        self.diag = {}

    def listen(self, msg_type, topic, qos):
        self.msgs.setdefault(topic, [])
        return self.t.create_subscription(msg_type, topic, lambda m: self.msgs[topic].append(m), qos)

    def listen_diagnostics(self):
        from vsa_cubebot_control.transport import QoS
        from vsa_cubebot_control.transport.messages import DiagnosticArray

        def on(m):
            for s in m.status:
                self.diag.setdefault(s.name, []).append(s)
        self.t.create_subscription(DiagnosticArray, '/diagnostics', on, QoS.STREAM)

    def wait(self, predicate, timeout=20.0):
        return self.t.spin_until(predicate, timeout)

    def count(self, topic):
        return len(self.msgs.get(topic, []))

    def last_diag(self, name):
        items = self.diag.get(name)
        return items[-1] if items else None

    def close(self):
        self.t.shutdown()


class ParamClient:
    """Sets and reads parameters of a running dds node over its rcl parameter services (what ``ros2
    param set/get`` do with rmw_cyclonedds: ``rq/<node>/set_parametersRequest`` + 16-byte header)."""

    #: how long one request waits for its reply before it is sent again, s
    RESEND_S = 1.0

    def __init__(self, domain: int, node_fq_name: str):
        from cyclonedds.core import Policy, Qos
        from cyclonedds.domain import DomainParticipant
        from cyclonedds.pub import DataWriter
        from cyclonedds.sub import DataReader
        from cyclonedds.topic import Topic
        from vsa_cubebot_control.transport import param_services as ps
        self.ps = ps
        self.dp = DomainParticipant(domain)
        qos = Qos(Policy.Reliability.Reliable(10**9), Policy.History.KeepLast(10))
        name = node_fq_name.rstrip('/')

        def pair(service, request, reply):
            return (DataWriter(self.dp, Topic(self.dp, f'rq{name}/{service}Request', request), qos=qos),
                    DataReader(self.dp, Topic(self.dp, f'rr{name}/{service}Reply', reply), qos=qos))
        self.set_pair = pair('set_parameters', ps.SetParameters_Request, ps.SetParameters_Response)
        self.get_pair = pair('get_parameters', ps.GetParameters_Request, ps.GetParameters_Response)
        self.seq = 0

    def call(self, pair, request, what: str, timeout: float):
        """The reply to ``request``. This client has no ``clientid`` in its USER_DATA, so the server
        cannot wait for its reply writer to match our reader: a reply sent before that match is
        lost. The request is sent again (new ``seq``) every :attr:`RESEND_S` until one is answered;
        the calls made here are idempotent."""
        writer, reader = pair
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not (writer.get_matched_subscriptions()
                                                   and reader.get_matched_publications()):
            time.sleep(0.02)
        sent = set()
        while time.monotonic() < deadline:
            self.seq += 1
            request.guid, request.seq = 4242, self.seq
            sent.add(self.seq)
            writer.write(request)
            resend = time.monotonic() + self.RESEND_S
            while time.monotonic() < min(resend, deadline):
                for reply in reader.take(N=10):
                    if reply.guid == 4242 and reply.seq in sent:
                        return reply
                time.sleep(0.02)
        raise AssertionError(f'no reply from the parameter service for {what} within {timeout} s '
                             f'({len(sent)} requests sent)')

    def set(self, name: str, value, kind: str, timeout: float = 20.0):
        """``(successful, reason)`` of setting one parameter (``kind``: ROS parameter type name)."""
        from vsa_cubebot_control.transport.messages import Parameter
        req = self.ps.SetParameters_Request(parameters=[
            Parameter(name=name, value=self.ps.to_parameter_value(value, kind))])
        res = self.call(self.set_pair, req, f'setting {name}', timeout).results[0]
        return bool(res.successful), res.reason

    def get(self, name: str, timeout: float = 20.0):
        """The value of one parameter, as a Python value."""
        reply = self.call(self.get_pair, self.ps.GetParameters_Request(names=[name]), f'reading {name}', timeout)
        return self.ps.from_parameter_value(reply.values[0])

    def close(self):
        self.dp = None


def wait_ready(proc, timeout=30):
    """Read a node's stderr until its ready line (launcher.READY_MARK; returns the lines read) or fail."""
    return read_until(proc.stderr, READY_MARK, timeout, 'node not ready:')


def domain_fixtures(domain):
    """The ``env`` (module scope: a child's environment on ``domain``) and ``probe`` (a fresh
    :class:`Probe` on ``domain`` per test) fixtures a graph test module binds to its names."""
    @pytest.fixture(scope='module')
    def env():
        return make_env(domain)

    @pytest.fixture
    def probe():
        p = Probe(domain)
        yield p
        p.close()
    return env, probe
