"""run_node: argument handling, parameters from files and -p, remapping, exit status."""

import os
import threading
import time

import pytest

from vsa_cubebot_control.transport import run_node
from proc_util import fresh_domain

DOMAIN = fresh_domain()


@pytest.fixture(autouse=True)
def domain(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', str(DOMAIN))


class Probe:
    instances = []

    def __init__(self, transport):
        self.t = transport
        self.gain = transport.declare_parameter('gain', 1.0)
        self.label = transport.declare_parameter('label', 'none')
        self.topic = transport.resolve_topic_name('in')
        self.closed = False
        Probe.instances.append(self)

    def close(self):
        self.closed = True


def run_in_thread(argv, name='probe'):
    result = {}
    Probe.instances.clear()
    thread = threading.Thread(target=lambda: result.setdefault('status', run_node(Probe, argv, name)), daemon=True)
    thread.start()
    deadline = time.monotonic() + 10
    while not Probe.instances and time.monotonic() < deadline and thread.is_alive():
        time.sleep(0.01)
    return thread, result


def test_params_file_overrides_and_remaps(tmp_path):
    params = tmp_path / 'p.yaml'
    params.write_text('/robot/renamed:\n  ros__parameters:\n    gain: 3.5\n    label: from_file\n')
    thread, result = run_in_thread(['--transport', 'dds', '--params-file', str(params), '--ros-args',
                                    '-r', '__node:=renamed', '-r', '__ns:=/robot', '-r', 'in:=/elsewhere',
                                    '-p', 'label:=from_cli'])
    assert Probe.instances, 'node was not constructed'
    probe = Probe.instances[0]
    assert probe.t.fully_qualified_name == '/robot/renamed'
    assert probe.gain == 3.5 and probe.label == 'from_cli'  # -p wins over the file
    assert probe.topic == '/elsewhere'
    probe.t.shutdown()
    thread.join(10)
    assert result['status'] == 0 and probe.closed


def test_bad_parameter_value_exits_2(capsys):
    thread, result = run_in_thread(['--transport', 'dds', '--ros-args', '-p', 'gain:=fast'])
    thread.join(10)
    assert result['status'] == 2
    assert 'gain' in capsys.readouterr().err


def test_bad_node_name_exits_2(capsys):
    thread, result = run_in_thread(['--transport', 'dds', '--ros-args', '-r', '__node:=bad-name'])
    thread.join(10)
    assert result['status'] == 2 and 'node name' in capsys.readouterr().err


def test_unknown_transport_is_rejected():
    with pytest.raises(SystemExit) as exc:
        run_node(Probe, ['--transport', 'zmq'], 'probe')
    assert exc.value.code == 2


@pytest.mark.parametrize('text, word', [
    ('probe:\n  ros__parameters:\n    gain: [1, 2\n', 'invalid YAML'),
    ('just a string\n', 'top level'),
    ('probe:\n  ros__parameters:\n    gain: "fast"\n', 'gain'),
    (None, 'cannot read'),
])
def test_bad_params_file_exits_2(tmp_path, capsys, text, word):
    """A params file that does not parse, has the wrong shape, a wrong-typed value or is missing:
    exit 2 with a message naming the problem; the node is never constructed."""
    params = tmp_path / 'p.yaml'
    if text is not None:
        params.write_text(text)
    thread, result = run_in_thread(['--transport', 'dds', '--params-file', str(params)])
    thread.join(10)
    assert result['status'] == 2
    assert word in capsys.readouterr().err
    assert not Probe.instances


@pytest.mark.parametrize('param, word', [('depth:=0', 'QoS depth'), ('reliability:=sometimes', 'QoS reliability'),
                                         ('depth:=abc', 'depth')])
def test_bad_qos_parameters_of_a_node_exit_2(param, word):
    import subprocess
    import sys
    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()))
    done = subprocess.run([sys.executable, '-m', 'vsa_cubebot_control.transport.demo_nodes', 'talker', '--transport',
                           'dds', '--ros-args', '-p', param, '-p', 'count:=1'], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and word in done.stderr and 'Traceback' not in done.stderr, done.stderr


def test_cpu_wakeup_latency_request_writes_int32_and_holds_the_fd(tmp_path, monkeypatch):
    import struct
    from vsa_cubebot_control.transport.runner import request_cpu_wakeup_latency
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    monkeypatch.setenv('VSA_CUBEBOT_CPU_DMA_LATENCY_US', '0')
    fd, note = request_cpu_wakeup_latency(str(device))
    assert fd is not None and 'at 0 us' in note
    os.fstat(fd)                                   # still open: the request lasts while it is
    os.close(fd)
    assert struct.unpack('i', device.read_bytes()) == (0,)    # the PM QoS ABI: one native int32


@pytest.mark.parametrize('value, word', [('-1', 'outside'), ('fast', 'fast'), ('20000', 'outside')])
def test_cpu_wakeup_latency_bad_value_is_named_and_not_requested(tmp_path, monkeypatch, value, word):
    from vsa_cubebot_control.transport.runner import request_cpu_wakeup_latency
    device = tmp_path / 'cpu_dma_latency'
    device.write_bytes(b'')
    monkeypatch.setenv('VSA_CUBEBOT_CPU_DMA_LATENCY_US', value)
    fd, note = request_cpu_wakeup_latency(str(device))
    assert fd is None and 'VSA_CUBEBOT_CPU_DMA_LATENCY_US' in note and word in note
    assert device.read_bytes() == b''


def test_cpu_wakeup_latency_missing_device_is_named(tmp_path, monkeypatch):
    from vsa_cubebot_control.transport.runner import request_cpu_wakeup_latency
    monkeypatch.setenv('VSA_CUBEBOT_CPU_DMA_LATENCY_US', '0')
    fd, note = request_cpu_wakeup_latency(str(tmp_path / 'absent'))
    assert fd is None and 'absent' in note and 'not requested' in note
    monkeypatch.delenv('VSA_CUBEBOT_CPU_DMA_LATENCY_US')
    assert request_cpu_wakeup_latency(str(tmp_path / 'absent')) == (None, '')   # unset: nothing asked


def test_run_node_logs_the_wakeup_latency_request_and_releases_it(monkeypatch, capfd):
    import vsa_cubebot_control.transport.runner as runner
    opened = []
    real = runner.request_cpu_wakeup_latency

    def fake(device=runner.CPU_DMA_LATENCY_DEVICE):
        fd, note = real(os.devnull)                # a writable stand-in for the device
        opened.append(fd)
        return fd, note
    closed = []
    real_close = os.close

    def close(fd):
        closed.append(fd)
        real_close(fd)
    monkeypatch.setattr(runner, 'request_cpu_wakeup_latency', fake)
    monkeypatch.setattr(os, 'close', close)
    monkeypatch.setenv('VSA_CUBEBOT_CPU_DMA_LATENCY_US', '5')
    thread, result = run_in_thread(['--transport', 'dds'])
    assert Probe.instances, 'node was not constructed'
    Probe.instances[0].t.shutdown()
    thread.join(10)
    assert result.get('status') == 0
    assert 'holding' in capfd.readouterr().err and opened[0] is not None
    assert opened[0] in closed                     # closed at exit: the request ended with the node


@pytest.mark.parametrize('text, cpus', [('1', {1}), ('0,2', {0, 2}), ('2-3', {2, 3}), (' 0, 2-4 ', {0, 2, 3, 4})])
def test_cpu_list_parses_the_linux_cpulist_format(text, cpus):
    from vsa_cubebot_control.transport.runner import parse_cpu_list
    assert parse_cpu_list(text) == cpus


@pytest.mark.parametrize('text, word', [('one', "'one'"), ('3-1', 'backwards'), ('1,', "''"), ('-2', "'-2'")])
def test_cpu_list_errors_name_the_bad_part(text, word):
    from vsa_cubebot_control.transport.runner import parse_cpu_list
    with pytest.raises(ValueError, match=word):
        parse_cpu_list(text)


def _child_lines(variable, value, code):
    """Run ``code`` in a fresh interpreter with ``variable=value``; its stdout lines."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, '-c', code], env=dict(os.environ, **{variable: value}),
                         capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


def _affinity_in_child(value):
    cpus, note = _child_lines('VSA_CUBEBOT_CPU_AFFINITY', value, (
        'import os; from vsa_cubebot_control.transport.runner import apply_cpu_affinity; '
        'note = apply_cpu_affinity(); print(" ".join(str(c) for c in sorted(os.sched_getaffinity(0)))); print(note)'))
    return [int(c) for c in cpus.split()], note


def test_cpu_affinity_pins_the_process():
    last = max(os.sched_getaffinity(0))
    cpus, note = _affinity_in_child(str(last))
    assert cpus == [last] and f'pinned to CPU {last}' in note


def test_cpu_affinity_unavailable_cpu_is_named_and_nothing_changes():
    before = sorted(os.sched_getaffinity(0))
    cpus, note = _affinity_in_child('4095')
    assert cpus == before
    assert 'VSA_CUBEBOT_CPU_AFFINITY' in note and 'CPU 4095 is not available' in note


def _lock_in_child(value):
    note, locked_kb = _child_lines('VSA_CUBEBOT_LOCK_MEMORY', value, (
        'from vsa_cubebot_control.transport.runner import lock_memory; print(lock_memory()); '
        "print([l for l in open('/proc/self/status') if l.startswith('VmLck')][0].split()[1])"))
    return note, int(locked_kb)


def test_lock_memory_locks_the_process_or_says_why():
    note, locked_kb = _lock_in_child('1')
    if 'not locked' in note:                       # no CAP_IPC_LOCK / RLIMIT_MEMLOCK too small: named
        assert 'VSA_CUBEBOT_LOCK_MEMORY' in note and locked_kb == 0
    else:
        assert note == 'all memory locked in RAM (mlockall)' and locked_kb > 1000   # the interpreter at least


@pytest.mark.parametrize('value, locked', [('0', False), ('', False), ('maybe', False)])
def test_lock_memory_off_or_bad_value_locks_nothing(value, locked):
    note, locked_kb = _lock_in_child(value)
    assert locked_kb == 0
    if value == 'maybe':
        assert "'maybe'" in note and 'expected 1 / true' in note
    else:
        assert note == ''
