"""Where ROS 2 (rclpy, ros2cli) is available to the tests, and how to call its CLI.

`make test` runs pytest through tools/with_ros2.sh, which sources a ROS 2 Jazzy where one is
present (a sourced shell, /opt/ros/jazzy, or the ../shared/ros2 test fixture). Tests that need it
use ``requires_ros2`` / ``requires_rclpy`` and are skipped, with the reason, where it is absent.
"""

import importlib.util
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from proc_util import REPO, fresh_domain, make_env, stop_together

LOOPBACK_URI = 'file://' + str(REPO / 'config' / 'cyclonedds_loopback.xml')


def _missing_ros2_cli() -> str:
    if not os.environ.get('ROS_DISTRO'):
        return 'ROS 2 not sourced (no ROS_DISTRO; make test sources /opt/ros/jazzy or ../shared/ros2 when present)'
    if shutil.which('ros2') is None:
        return 'ROS 2 sourced but the ros2 CLI is not on PATH'
    return ''


def _missing_rclpy() -> str:
    return '' if importlib.util.find_spec('rclpy') else 'rclpy (ROS 2 Jazzy) not importable: ros backend untested here'


ROS2_CLI_MISSING = _missing_ros2_cli()
RCLPY_MISSING = _missing_rclpy()
requires_ros2 = pytest.mark.skipif(bool(ROS2_CLI_MISSING or RCLPY_MISSING),
                                   reason=ROS2_CLI_MISSING or RCLPY_MISSING)
requires_rclpy = pytest.mark.skipif(bool(RCLPY_MISSING), reason=RCLPY_MISSING)


#: held while a thread creates or shuts down an in-test dds node (the Python Cyclone DDS bindings
#: register topic types process-wide: two threads creating topics at once failed with
#: ``DDS_RETCODE_ERROR ... upon initialisation of a cyclonedds.topic.Topic``)
DDS_SETUP_LOCK = threading.Lock()

#: what rmw_cyclonedds (or rcl/rclpy) prints when something on the wire is off
RMW_COMPLAINT = re.compile(r'\[(WARN|ERROR)\][^\n]*\[rmw_cyclonedds_cpp\]|Failed to parse type hash|USER_DATA')


def assert_no_rmw_warnings(stderr: str, what: str) -> None:
    """Fail on any rmw_cyclonedds warning / error line (issue 11: a test must fail on any such warning)."""
    bad = [line for line in stderr.splitlines() if RMW_COMPLAINT.search(line)]
    assert not bad, f'{what}: rmw complained {len(bad)} time(s), first: {bad[0]}'


def ros2_env(domain: int) -> dict:
    """Child environment for a ros2 CLI call or an rclpy node on the test's domain (loopback only)."""
    env = make_env(domain)
    env['CYCLONEDDS_URI'] = LOOPBACK_URI   # rmw_cyclonedds reads the same loopback-only config
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    return env


def ros2(*args, domain: int, timeout: float = 30.0, check: bool = True) -> subprocess.CompletedProcess:
    """Run ``ros2 ARGS`` on ``domain``; text CompletedProcess. (Pass ``--no-daemon`` where the verb
    takes it, unless the domain has a :class:`Ros2Daemon`.)"""
    res = subprocess.run(['ros2', *map(str, args)], capture_output=True, text=True,
                         timeout=timeout, env=ros2_env(domain))
    if check and res.returncode != 0:
        raise AssertionError(f'ros2 {" ".join(map(str, args))} exited {res.returncode}:\n'
                             f'{res.stdout[-2000:]}\n{res.stderr[-2000:]}')
    return res


#: ros2cli's daemon of domain N serves XML-RPC on 127.0.0.1:(11511 + N) (ros2cli.daemon.get_port)
DAEMON_BASE_PORT = 11511


def daemon_pids(domain: int) -> list:
    """PIDs of the ros2cli daemons of ``domain`` (their command line says ``ros2-daemon ...
    --ros-domain-id N``; ros2cli starts them detached, so they are nobody's child here)."""
    pids = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if b'ros2-daemon' in argv and b'--ros-domain-id' in argv:
            i = argv.index(b'--ros-domain-id')
            if argv[i + 1:i + 2] == [str(domain).encode()]:
                pids.append(int(entry.name))
    return pids


def _daemon_port_open(domain: int) -> bool:
    with socket.socket() as s:
        s.settimeout(1.0)
        return s.connect_ex(('127.0.0.1', DAEMON_BASE_PORT + domain)) == 0


def fresh_daemon_domain() -> int:
    """A :func:`fresh_domain` that no ros2cli daemon serves yet (so the one a :class:`Ros2Daemon`
    starts there is the test's own)."""
    for _ in range(50):
        domain = fresh_domain()
        if not _daemon_port_open(domain) and not daemon_pids(domain):
            return domain
    raise AssertionError('50 random ROS domains all had a ros2cli daemon already')


class Ros2Daemon:
    """The ros2cli daemon of one test graph's domain, as a user's ``ros2 node list``, ``ros2 param
    ...`` use it by default: it keeps one participant's view of the graph, so each CLI call asks it
    instead of making a participant of its own and spinning for discovery first. ``ros2 daemon
    start --debug`` starts it (it inherits ros2_env: the domain, loopback Cyclone; with --debug its
    output goes to a log file instead of /dev/null, so that :meth:`stop` fails on any rmw warning it
    printed, as for every CLI call). :meth:`stop` is ``ros2 daemon stop``; it fails when a daemon of
    the domain (also one that a later call started again) still runs after it (and kills it). A check
    of presence must also look at the graph's processes (:meth:`NodeGroup.check_alive`): a daemon
    forgets a crashed participant only when its lease ends."""

    def __init__(self, domain: int) -> None:
        import tempfile
        self.domain = domain
        self.final_log = None   # its output once stopped
        self._log = tempfile.NamedTemporaryFile('w+', prefix=f'ros2_daemon_{domain}_', suffix='.log')
        res = subprocess.run(['ros2', 'daemon', 'start', '--debug'], stdout=self._log, stderr=subprocess.STDOUT,
                             stdin=subprocess.DEVNULL, timeout=60, env=ros2_env(domain))
        self.pids = daemon_pids(domain)
        log = self.log()
        assert res.returncode == 0 and 'The daemon has been started' in log, \
            f'ros2 daemon start (domain {domain}) exited {res.returncode}: {log[-2000:]}'
        assert len(self.pids) == 1, f'ros2 daemon start (domain {domain}): daemon processes {self.pids}'

    def log(self) -> str:
        """What the daemon printed so far (its start, the calls it served, rmw's warnings)."""
        with open(self._log.name) as f:
            return f.read()

    def stop(self, timeout: float = 30.0) -> None:
        res = ros2('daemon', 'stop', domain=self.domain, timeout=60, check=False)
        deadline = time.monotonic() + timeout
        while daemon_pids(self.domain) and time.monotonic() < deadline:
            time.sleep(0.05)
        left = daemon_pids(self.domain)
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.final_log = log = self.log()
        self._log.close()
        assert res.returncode == 0 and res.stdout.strip() == 'The daemon has been stopped', \
            f'ros2 daemon stop (domain {self.domain}) exited {res.returncode}: {res.stdout} {res.stderr[-1000:]}'
        assert not left, f'ros2 daemon of domain {self.domain} (pids {left}) ran on {timeout} s after ros2 daemon stop'
        assert 'Remote shutdown requested' in log, log[-2000:]
        assert_no_rmw_warnings(log, f'ros2 daemon (domain {self.domain})')


def stop_daemon(daemon, domain: int):
    """Stop a graph's :class:`Ros2Daemon` (``None``: starting it failed; then whatever daemon of
    ``domain`` runs); its failure (an AssertionError, for the caller to raise after its other
    checks) or None."""
    try:
        if daemon is not None:
            daemon.stop()
        elif daemon_pids(domain):
            ros2('daemon', 'stop', domain=domain, check=False)
    except AssertionError as exc:
        return exc
    return None


class Ros2Call:
    """``ros2 ARGS`` started in the background (its output read by a thread): :meth:`done`,
    :meth:`result` (a text CompletedProcess, rmw warnings checked), :meth:`kill`."""

    def __init__(self, *args, domain: int) -> None:
        self.args = ['ros2', *map(str, args)]
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                     stdin=subprocess.DEVNULL, env=ros2_env(domain))
        self._out = ('', '')
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        self._out = self.proc.communicate()

    def done(self) -> bool:
        return not self._reader.is_alive()

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self._reader.join(30)

    def result(self, timeout: float = 60.0, check: bool = True) -> subprocess.CompletedProcess:
        self._reader.join(timeout)
        if self._reader.is_alive():
            self.kill()
            raise AssertionError(f'{" ".join(self.args)}: no exit within {timeout} s: {self._out[1][-1000:]}')
        res = subprocess.CompletedProcess(self.args, self.proc.returncode, *self._out)
        assert_no_rmw_warnings(res.stderr, ' '.join(self.args))
        if check and res.returncode != 0:
            raise AssertionError(f'{" ".join(self.args)} exited {res.returncode}:\n{res.stdout[-2000:]}\n'
                                 f'{res.stderr[-2000:]}')
        return res


def on_each(items: dict, check) -> dict:
    """``check(item)`` for every value of ``items`` side by side (threads: each one mostly waits for
    processes and discovery); ``{key: result}``. A failure is raised naming its key, after all ended."""
    with ThreadPoolExecutor(len(items)) as pool:
        futures = {key: pool.submit(check, item) for key, item in items.items()}
    out = {}
    for key, future in futures.items():
        exc = future.exception()
        if exc is not None:
            raise AssertionError(f'[{key}] {type(exc).__name__}: {exc}') from exc
        out[key] = future.result()
    return out


class NodeGroup:
    """Nodes of this package as processes on one domain (``python -m vsa_cubebot_control.nodes.NAME
    --transport BACKEND ARGS``); ``nodes``: {name: ARGS} (or {name: (BACKEND, ARGS)} to override
    ``backend`` for that node). :meth:`close` stops them together; :meth:`assert_clean` checks
    that each exited 0 on SIGINT without a traceback."""

    def __init__(self, backend: str, nodes: dict, domain: int = 0) -> None:
        self.backend = backend
        self.domain = domain or fresh_domain()
        self.env = ros2_env(self.domain)
        self.procs = {}
        for name, spec in nodes.items():
            node_backend, args = spec if isinstance(spec, tuple) else (backend, spec)
            self.procs[name] = subprocess.Popen(
                [sys.executable, '-m', f'vsa_cubebot_control.nodes.{name}', '--transport', node_backend, *args],
                env=self.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)

    def check_alive(self) -> None:
        for name, proc in self.procs.items():
            if proc.poll() is not None:
                raise AssertionError(f'{name} ({self.backend}) exited {proc.returncode}: {proc.stderr.read()[-2000:]}')

    def close(self, timeout: float = 60.0) -> dict:
        """SIGINT to every node at once, then wait; ``{name: (returncode, stdout, stderr)}``."""
        return stop_together(self.procs, timeout=timeout)

    def assert_clean(self, outputs: dict) -> None:
        for name, (code, _out, err) in outputs.items():
            assert code == 0, f'{name} ({self.backend}) exited {code} on SIGINT: {err[-1500:]}'
            assert 'Traceback' not in err, f'{name} ({self.backend}): {err[-2000:]}'


class RclpyObserver:
    """A real rclpy node of its own context on ``domain``: spins until a condition, calls services."""

    def __init__(self, domain: int, name: str) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            # (never past the deadline: a 10 ms spin_until took up to 50 ms)
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))
        return predicate()

    def call(self, srv_type, name: str, request, timeout: float = 60.0, check=None):
        """One service call, retried while the server is not matched yet; ``check()`` (e.g. that the
        node processes still run) is called between attempts."""
        client = self.node.create_client(srv_type, name)
        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if check is not None:
                    check()
                if client.wait_for_service(timeout_sec=1.0):
                    future = client.call_async(request)
                    if self.spin_until(future.done, 10.0):
                        return future.result()
            raise AssertionError(f'no reply from {name} within {timeout} s')
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self.node.destroy_node()
        self.context.try_shutdown()


def colcon_executable() -> str:
    """colcon from this interpreter's environment (requirements-test.txt), else from PATH; '' if none."""
    beside = Path(sys.executable).parent / 'colcon'
    return str(beside) if beside.exists() else (shutil.which('colcon') or '')


def package_files() -> list:
    """The package's files as a clone would have them (git: tracked + untracked-not-ignored)."""
    res = subprocess.run(['git', 'ls-files', '--cached', '--others', '--exclude-standard', '-z'], cwd=REPO,
                         capture_output=True, text=True)
    if res.returncode == 0:
        return [p for p in res.stdout.split('\0') if p and (REPO / p).is_file()]
    skip = {'.git', '.venv', 'build', 'install', 'log', 'out', '.pytest_cache', '__pycache__'}
    return [str(p.relative_to(REPO)) for p in REPO.rglob('*')
            if p.is_file() and not skip & set(p.relative_to(REPO).parts)]


def build_overlay(workspace: Path) -> dict:
    """``colcon build`` this package in ``workspace`` (src/ gets a copy of the package) on the
    sourced ROS 2; returns the environment of ``source install/setup.bash`` in this shell's ROS 2."""
    src = workspace / 'src' / 'vsa_cubebot_control'
    for rel in package_files():
        target = src / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, target)
    # setup.py install byte-compiles what it installs (as a user's colcon build does), unless
    # PYTHONDONTWRITEBYTECODE is set, as in this test environment: then every ros2 run / launch
    # process of the overlay compiled the package from source (~0.2 s CPU each)
    build_env = {k: v for k, v in os.environ.items() if k != 'PYTHONDONTWRITEBYTECODE'}
    res = subprocess.run([colcon_executable(), 'build', '--packages-select', 'vsa_cubebot_control'],
                         cwd=workspace, capture_output=True, text=True, timeout=600, env=build_env)
    if res.returncode != 0:
        raise AssertionError(f'colcon build failed ({res.returncode}):\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}')
    setup = workspace / 'install' / 'setup.bash'
    dump = subprocess.run(['bash', '-c', f'source "{setup}" >/dev/null && "{sys.executable}" -c '
                           '"import json, os; print(json.dumps(dict(os.environ)))"'],
                          capture_output=True, text=True, timeout=60)
    if dump.returncode != 0:
        raise AssertionError(f'sourcing {setup} failed: {dump.stderr[-2000:]}')
    import json
    env = json.loads(dump.stdout.strip().splitlines()[-1])
    env['VSA_OVERLAY_BUILD_LOG'] = res.stdout + res.stderr
    return env


def overlay_env(overlay: dict, domain: int) -> dict:
    """The overlay's environment on ``domain`` (loopback Cyclone), for ros2 run / launch / CLI calls."""
    env = dict(overlay)
    env['ROS_DOMAIN_ID'] = str(domain)
    env['CYCLONEDDS_URI'] = LOOPBACK_URI
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('VSA_OVERLAY_BUILD_LOG', None)
    env.pop('VSA_CUBEBOT_TRANSPORT', None)   # as a user's shell: auto = rclpy under ros2 run
    # the installed package, not this checkout, must be what runs
    env['PYTHONPATH'] = os.pathsep.join(p for p in env.get('PYTHONPATH', '').split(os.pathsep)
                                        if p and Path(p).resolve() != REPO.resolve())
    return env
