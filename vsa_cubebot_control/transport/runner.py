"""``run_node(NodeClass, argv, node_name)``: the whole ``main()`` of every node executable.

Command line (what ``ros2 run vsa_cubebot_control <node> ...`` passes)::

    <node> [--transport ros|dds|auto] [--params-file FILE]... [--log-level LEVEL]
           [--ros-args [-r __node:=NAME] [-r __ns:=/NS] [-r from:=to] [-p name:=value]
                       [--params-file FILE] [--log-level LEVEL] [--]]

Sequence: parse, create the transport (:func:`.select.create_transport`), ``node =
NodeClass(transport)``, spin until SIGINT / SIGTERM (or ``transport.shutdown()``), then call
``node.close()`` if it exists, shut the transport down and return 0. A configuration error
(bad parameter file / value, bad name) prints one line to stderr and returns 2.

Real-time options (environment, each logged at start-up, ignored with a logged reason when the
process lacks the right): ``VSA_CUBEBOT_RT_PRIORITY=1..99`` runs the node and the middleware
threads it starts with SCHED_FIFO; ``VSA_CUBEBOT_CPU_DMA_LATENCY_US=0..10000`` holds a PM QoS
request on ``/dev/cpu_dma_latency`` for the node's lifetime (no CPU idle state that takes longer
than that to wake from); ``VSA_CUBEBOT_CPU_AFFINITY=1`` (a cpulist: ``0,2-3``) pins the node and its
middleware threads to those CPUs; ``VSA_CUBEBOT_LOCK_MEMORY=1`` locks the process in RAM
(mlockall). A 1 kHz torque loop wants all four (doc/servo_nodes.md, benchmark).
"""

import argparse
import os
import signal
import struct
import sys
import threading
from typing import Any, Callable, Dict, List, Optional, Sequence, Set, Tuple

from ..errors import VsaCubebotError
from .interface import Transport
from .select import CHOICES, create_transport


def split_ros_args(argv: Sequence[str]) -> Tuple[List[str], List[str]]:
    """``(own_args, ros_args)``: everything between ``--ros-args`` and ``--`` (or the end) is ROS's."""
    own: List[str] = []
    ros: List[str] = []
    inside = False
    for arg in argv:
        if arg == '--ros-args':
            inside = True
        elif arg == '--' and inside:
            inside = False
        elif inside:
            ros.append(arg)
        else:
            own.append(arg)
    return own, ros


def parse_ros_args(ros: Sequence[str]) -> Dict[str, Any]:
    """``-r``, ``--remap``, ``-p``, ``--param``, ``--params-file``, ``--log-level`` of ``--ros-args``."""
    out: Dict[str, Any] = {'remap': {}, 'params': [], 'params_files': [], 'log_level': None}
    items = list(ros)
    i = 0
    while i < len(items):
        flag = items[i]
        if i + 1 >= len(items):
            raise VsaCubebotError(f'--ros-args: {flag} needs a value')
        value = items[i + 1]
        if flag in ('-r', '--remap'):
            if ':=' not in value:
                raise VsaCubebotError(f'--ros-args -r {value}: expected from:=to')
            source, target = value.split(':=', 1)
            out['remap'][source.split(':', 1)[-1] if source.count(':') == 1 else source] = target
        elif flag in ('-p', '--param'):
            out['params'].append(value)
        elif flag == '--params-file':
            out['params_files'].append(value)
        elif flag == '--log-level':
            out['log_level'] = value
        else:
            raise VsaCubebotError(f'--ros-args: unsupported argument {flag}')
        i += 2
    return out


RT_ENV_VAR = 'VSA_CUBEBOT_RT_PRIORITY'


def apply_realtime_priority() -> str:
    """If ``$VSA_CUBEBOT_RT_PRIORITY`` is 1..99, switch this thread to SCHED_FIFO at that priority
    before the middleware starts its threads (they inherit it). Returns a note for the log."""
    raw = os.environ.get(RT_ENV_VAR, '').strip()
    if not raw:
        return ''
    try:
        priority = int(raw)
        if not 1 <= priority <= 99:
            raise ValueError(raw)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (ValueError, AttributeError, OSError) as exc:
        return f'{RT_ENV_VAR}={raw!r}: real-time priority not applied ({exc})'
    return f'running with SCHED_FIFO priority {priority}'


AFFINITY_ENV_VAR = 'VSA_CUBEBOT_CPU_AFFINITY'


def parse_cpu_list(text: str) -> Set[int]:
    """``'1'``, ``'0,2'``, ``'2-3'`` or ``'0,2-3'`` (the Linux cpulist format) -> set of CPU numbers."""
    cpus: Set[int] = set()
    for part in text.split(','):
        part = part.strip()
        first, dash, last = part.partition('-')
        if not first.isdigit() or (dash and not last.isdigit()):
            raise ValueError(f'{part!r} is not a CPU number or range (e.g. 1 or 2-3)')
        lo, hi = int(first), int(last) if dash else int(first)
        if hi < lo:
            raise ValueError(f'range {part!r} runs backwards')
        cpus.update(range(lo, hi + 1))
    return cpus


def apply_cpu_affinity() -> str:
    """If ``$VSA_CUBEBOT_CPU_AFFINITY`` is a CPU list, pin this thread (and the middleware threads
    it starts later, which inherit it) to those CPUs, as ros2_control's ``cpu_affinity`` does.
    Returns a note for the log."""
    raw = os.environ.get(AFFINITY_ENV_VAR, '').strip()
    if not raw:
        return ''
    try:
        cpus = parse_cpu_list(raw)
        allowed = os.sched_getaffinity(0)
        if not cpus <= allowed:
            raise ValueError(f'CPU {min(cpus - allowed)} is not available (allowed: '
                             f'{",".join(str(c) for c in sorted(allowed))})')
        os.sched_setaffinity(0, cpus)
    except (ValueError, AttributeError, OSError) as exc:
        return f'{AFFINITY_ENV_VAR}={raw!r}: CPU affinity not applied ({exc})'
    return f'pinned to CPU {",".join(str(c) for c in sorted(cpus))}'


LOCK_MEMORY_ENV_VAR = 'VSA_CUBEBOT_LOCK_MEMORY'
_MCL_CURRENT, _MCL_FUTURE = 1, 2         # <sys/mman.h> on Linux


def lock_memory() -> str:
    """If ``$VSA_CUBEBOT_LOCK_MEMORY`` is 1 / true, lock every present and future page of the
    process in RAM (``mlockall``), as ros2_control's ``lock_memory`` does: no page of the loop's
    code or data is reclaimed and faulted back in the middle of a cycle. Returns a note for the log."""
    raw = os.environ.get(LOCK_MEMORY_ENV_VAR, '').strip().lower()
    if raw in ('', '0', 'false', 'no', 'off'):
        return ''
    if raw not in ('1', 'true', 'yes', 'on'):
        return f'{LOCK_MEMORY_ENV_VAR}={raw!r}: memory not locked (expected 1 / true or 0 / false)'
    try:
        import ctypes
        import ctypes.util
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) != 0:
            raise OSError(ctypes.get_errno(), os.strerror(ctypes.get_errno()))
    except (OSError, AttributeError) as exc:
        return f'{LOCK_MEMORY_ENV_VAR}={raw!r}: memory not locked ({exc})'
    return 'all memory locked in RAM (mlockall)'


DMA_LATENCY_ENV_VAR = 'VSA_CUBEBOT_CPU_DMA_LATENCY_US'
CPU_DMA_LATENCY_DEVICE = '/dev/cpu_dma_latency'
#: every real-time option; a note that names one of them (``VAR='value': ...``) says it was not applied
REAL_TIME_ENV_VARS = (RT_ENV_VAR, AFFINITY_ENV_VAR, LOCK_MEMORY_ENV_VAR, DMA_LATENCY_ENV_VAR)


def request_cpu_wakeup_latency(device: str = CPU_DMA_LATENCY_DEVICE) -> Tuple[Optional[int], str]:
    """If ``$VSA_CUBEBOT_CPU_DMA_LATENCY_US`` is 0..10000, ask the kernel (PM QoS, ``device``) to
    keep every CPU out of idle states that take longer than that to wake from (0: polling idle),
    as cyclictest and real-time control PCs do. The request lasts while the returned file
    descriptor is open (close it at exit). Returns ``(fd or None, note for the log)``."""
    raw = os.environ.get(DMA_LATENCY_ENV_VAR, '').strip()
    if not raw:
        return None, ''
    try:
        microseconds = int(raw)
        if not 0 <= microseconds <= 10000:
            raise ValueError(f'{raw} outside 0..10000 us')
    except ValueError as exc:
        return None, f'{DMA_LATENCY_ENV_VAR}={raw!r}: wake-up latency not requested ({exc})'
    fd = None
    try:
        fd = os.open(device, os.O_WRONLY)
        os.write(fd, struct.pack('i', microseconds))
    except OSError as exc:
        if fd is not None:
            os.close(fd)
        return None, f'{DMA_LATENCY_ENV_VAR}={raw!r}: wake-up latency not requested ({device}: {exc.strerror})'
    return fd, f'holding {device} at {microseconds} us (CPU idle states with a longer wake-up are off)'


def build_parser(prog: str) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description=f'ROS 2 node {prog} (vsa_cubebot_control)')
    parser.add_argument('--transport', choices=CHOICES, default=None,
                        help='middleware: ros (rclpy), dds (Cyclone DDS, no ROS needed) or auto '
                             '(default: $VSA_CUBEBOT_TRANSPORT or auto)')
    parser.add_argument('--params-file', action='append', default=[], metavar='FILE',
                        help='ROS 2 parameter YAML (node: ros__parameters: ...); repeatable')
    parser.add_argument('--log-level', default=None, help='debug, info, warn, error')
    return parser


def run_node(node_class: Callable[[Transport], Any], argv: Optional[Sequence[str]], node_name: str,
             namespace: str = '/') -> int:
    """Parse ``argv`` (``sys.argv[1:]`` if None), build and spin one node; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    own, ros = split_ros_args(argv)
    args = build_parser(node_name).parse_args(own)

    # signals first: Ctrl-C / SIGTERM during start-up must also end cleanly
    stop = threading.Event()
    holder: Dict[str, Transport] = {}

    def on_signal(signum: int, _frame: Any) -> None:
        stop.set()
        if 'transport' in holder:
            holder['transport'].wake()

    previous = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, on_signal)
    try:
        return _run(node_class, args, ros, node_name, namespace, stop, holder)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(node_class: Callable[[Transport], Any], args: argparse.Namespace, ros: List[str], node_name: str,
         namespace: str, stop: threading.Event, holder: Dict[str, Transport]) -> int:
    rt_notes = [apply_realtime_priority(), apply_cpu_affinity(), lock_memory()]
    dma_fd, dma_note = request_cpu_wakeup_latency()
    try:
        return _run_transport(node_class, args, ros, node_name, namespace, stop, holder, rt_notes + [dma_note])
    finally:
        if dma_fd is not None:
            os.close(dma_fd)          # ends the wake-up latency request


def _run_transport(node_class: Callable[[Transport], Any], args: argparse.Namespace, ros: List[str], node_name: str,
                   namespace: str, stop: threading.Event, holder: Dict[str, Transport], notes: List[str]) -> int:
    try:
        ros_opts = parse_ros_args(ros)
        remap = dict(ros_opts['remap'])
        name = remap.pop('__node', None) or remap.pop('__name', None) or node_name
        ns = remap.pop('__ns', None) or namespace
        transport = create_transport(name, ns, backend=args.transport,
                                     params_files=[*args.params_file, *ros_opts['params_files']],
                                     parameter_overrides=ros_opts['params'], remappings=remap)
    except VsaCubebotError as exc:
        print(f'{node_name}: error: {exc}', file=sys.stderr)
        return 2
    holder['transport'] = transport
    for note in notes:
        if note:
            transport.logger.info(note)
    level = ros_opts['log_level'] or args.log_level
    if level:
        transport.logger.set_level('WARNING' if level.lower() == 'warn' else level)
    node = None
    status = 0
    try:
        if not stop.is_set():
            node = node_class(transport)
            transport.logger.info(f'started on the {transport.backend} transport')
        while not stop.is_set() and transport.ok():
            transport.spin_once(0.25)
    except VsaCubebotError as exc:
        transport.logger.error(f'cannot start: {exc}')
        status = 2
    except KeyboardInterrupt:
        pass
    finally:
        close = getattr(node, 'close', None)
        if callable(close):
            try:
                close()
            except Exception as exc:  # noqa: BLE001 - still shut down the transport
                transport.logger.error(f'error while closing: {exc!r}')
        transport.shutdown()
    return status
