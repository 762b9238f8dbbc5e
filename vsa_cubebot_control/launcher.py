"""Start a set of nodes as separate processes, watch them, stop them cleanly (the ``launch`` core).

:class:`Launcher` runs each :class:`NodeProcess` as ``python -m vsa_cubebot_control.nodes.<exe>
--transport <backend> --params-file ... --ros-args ...`` in its own session (so a terminal Ctrl-C
reaches the launcher only, which then stops the children in order), captures each child's stdout
and stderr line by line (prefixed with the node name to ``echo``, and kept in a ring buffer of the
last lines), and knows a node is ready when it logs ``started on the`` (what ``run_node`` prints).

- :meth:`Launcher.start` starts them all and waits for readiness (``ready_timeout_s``);
- :meth:`Launcher.watch` blocks until SIGINT/SIGTERM, a deadline, or a node that exits; a node
  that dies yields a :class:`NodeDied` with its name, exit status and last log lines;
- :meth:`Launcher.stop` sends SIGINT to every child, waits ``grace_s``, then SIGTERM, then SIGKILL.
"""

import collections
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Deque, Dict, List, Optional, Sequence, TextIO

from .errors import VsaCubebotError

READY_MARK = 'started on the'


@dataclass
class NodeProcess:
    """One node to run: ``name`` (its ROS name), ``executable`` (module under nodes/), arguments;
    ``backend`` (``ros`` / ``dds``) overrides the launcher's for this node (mixed graphs)."""

    name: str
    executable: str
    params_files: Sequence[str] = ()
    parameters: Dict[str, object] = field(default_factory=dict)
    extra_args: Sequence[str] = ()
    backend: Optional[str] = None

    def command(self, backend: str) -> List[str]:
        cmd = [sys.executable, '-u', '-m', f'vsa_cubebot_control.nodes.{self.executable}',
               '--transport', self.backend or backend]
        for path in self.params_files:
            cmd += ['--params-file', str(path)]
        ros = ['-r', f'__node:={self.name}'] if self.name != self.executable else []
        for key, value in self.parameters.items():
            ros += ['-p', f'{key}:={_yaml_scalar(value)}']
        cmd += list(self.extra_args)
        if ros:
            cmd += ['--ros-args', *ros]
        return cmd


def _yaml_scalar(value: object) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_scalar(v) for v in value) + ']'
    if isinstance(value, float):
        return repr(value)
    return str(value)


class NodeDied(VsaCubebotError):
    """A node exited while the graph was running."""

    def __init__(self, name: str, status: int, last_lines: List[str]):
        self.name, self.status, self.last_lines = name, status, last_lines
        text = '\n'.join('    ' + line for line in last_lines) or '    (no output)'
        super().__init__(f'node {name} died (exit status {status}); its last log lines:\n{text}')


class _Child:
    def __init__(self, spec: NodeProcess, proc: subprocess.Popen, keep: int):
        self.spec = spec
        self.proc = proc
        self.lines: Deque[str] = collections.deque(maxlen=keep)
        self.ready = threading.Event()
        self.readers: List[threading.Thread] = []
        self.expected_exit = False


class Launcher:
    """Runs and supervises node processes; see module docstring.

    ``echo``: stream for the children's output lines (``None`` = keep them quiet, only buffered);
    ``env``: extra environment variables (e.g. ``ROS_DOMAIN_ID``) on top of ``os.environ``.
    """

    def __init__(self, nodes: Sequence[NodeProcess], backend: str = 'dds', env: Optional[Dict[str, str]] = None,
                 echo: Optional[TextIO] = None, keep_lines: int = 30, grace_s: float = 5.0):
        names = [n.name for n in nodes]
        if len(set(names)) != len(names):
            raise VsaCubebotError(f'launch: duplicate node names {names}')
        self.nodes = list(nodes)
        self.backend = backend
        self.env = dict(os.environ)
        self.env.update(env or {})
        self.env.setdefault('PYTHONUNBUFFERED', '1')
        self.echo = echo
        self.keep_lines = keep_lines
        self.grace_s = grace_s
        self.children: Dict[str, _Child] = {}
        self._echo_lock = threading.Lock()
        self._stop = threading.Event()
        self._signal_received: Optional[int] = None

    # ---- starting
    def start(self, ready_timeout_s: float = 60.0, nodes: Optional[Sequence[NodeProcess]] = None,
              while_starting: Optional[Callable[[], None]] = None) -> None:
        """Start ``nodes`` (default: all) and wait until each logged readiness or died (NodeDied);
        ``while_starting()`` runs once the processes are spawned, before the wait (their start-up
        and its work overlap)."""
        batch = list(nodes) if nodes is not None else self.nodes
        for spec in batch:
            if nodes is not None and spec not in self.nodes:
                self.nodes.append(spec)
            proc = subprocess.Popen(spec.command(self.backend), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    stdin=subprocess.DEVNULL, env=self.env, start_new_session=True,
                                    text=True, bufsize=1)
            child = _Child(spec, proc, self.keep_lines)
            for stream in (proc.stdout, proc.stderr):
                th = threading.Thread(target=self._pump, args=(child, stream), daemon=True,
                                      name=f'launch-{spec.name}')
                th.start()
                child.readers.append(th)
            self.children[spec.name] = child
        if while_starting is not None:
            while_starting()
        deadline = time.monotonic() + ready_timeout_s
        for spec in batch:
            child = self.children[spec.name]
            while not child.ready.wait(0.05):
                if child.proc.poll() is not None:
                    self._drain(child)
                    raise NodeDied(spec.name, child.proc.returncode, list(child.lines))
                if time.monotonic() > deadline:
                    raise VsaCubebotError(f'launch: node {spec.name} not ready after {ready_timeout_s:g} s; '
                                          'last lines:\n' + '\n'.join(child.lines))

    def _pump(self, child: _Child, stream) -> None:
        for raw in iter(stream.readline, ''):
            line = raw.rstrip('\n')
            child.lines.append(line)
            if READY_MARK in line:
                child.ready.set()
            if self.echo is not None:
                with self._echo_lock:
                    try:
                        self.echo.write(f'[{child.spec.name}] {line}\n')
                        self.echo.flush()
                    except (ValueError, OSError):
                        pass
        stream.close()

    def _drain(self, child: _Child) -> None:
        for th in child.readers:
            th.join(timeout=1.0)

    # ---- watching
    def install_signal_handlers(self) -> Callable[[], None]:
        """SIGINT/SIGTERM make :meth:`watch` return; returns a function restoring the old handlers."""
        previous = {}

        def handler(signum, _frame):
            self._signal_received = signum
            self._stop.set()

        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)

        def restore():
            for sig, old in previous.items():
                signal.signal(sig, old)
        return restore

    def poll(self) -> Optional[NodeDied]:
        """The first child that exited on its own, as a NodeDied (None if all are running)."""
        for name, child in self.children.items():
            if not child.expected_exit and child.proc.poll() is not None:
                self._drain(child)
                return NodeDied(name, child.proc.returncode, list(child.lines))
        return None

    def watch(self, duration_s: Optional[float] = None,
              until: Optional[Callable[[], bool]] = None) -> Optional[NodeDied]:
        """Block until a signal, ``duration_s``, ``until()`` true, or a node exits (returned)."""
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while not self._stop.is_set():
            died = self.poll()
            if died is not None:
                return died
            if deadline is not None and time.monotonic() >= deadline:
                return None
            if until is not None and until():
                return None
            self._stop.wait(0.05)
        return None

    @property
    def signal_received(self) -> Optional[int]:
        return self._signal_received

    # ---- stopping
    def stop_nodes(self, names: Sequence[str]) -> Dict[str, int]:
        """Stop these children (SIGINT, then SIGTERM, then SIGKILL); returns their exit statuses."""
        children = [self.children[n] for n in names if n in self.children]
        for child in children:
            child.expected_exit = True
            if child.proc.poll() is None:
                try:
                    child.proc.send_signal(signal.SIGINT)
                except ProcessLookupError:
                    pass
        for sig, wait in ((signal.SIGTERM, self.grace_s), (signal.SIGKILL, 2.0), (None, 2.0)):
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in children):
                time.sleep(0.02)
            if sig is None:
                break
            for child in children:
                if child.proc.poll() is None:
                    try:
                        child.proc.send_signal(sig)
                    except ProcessLookupError:
                        pass
        out = {}
        for child in children:
            self._drain(child)
            out[child.spec.name] = child.proc.returncode
            del self.children[child.spec.name]
        return out

    def stop(self) -> Dict[str, int]:
        """Stop every child, last started first."""
        return self.stop_nodes(list(reversed(list(self.children))))

    def __enter__(self) -> 'Launcher':
        return self

    def __exit__(self, *exc) -> None:
        self.stop()
