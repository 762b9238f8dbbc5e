"""The demo behind ``vsa-cubebot demo``: seed 000's trials through the node graph (see commands/demo.py).

Timing design (measured, see doc/circle_drawing.md): the simulator runs in ``lockstep`` with the
bridge (one 5 ms step per command, ``/clock`` from the simulator, ``use_sim_time`` on the bridge),
so simulated time is exact and the graph runs as fast as the simulator core allows; the circle
period is shortened for the demo (``--period``, default 4 s) because the run time is proportional
to it. The planning nodes start once; each trial gets a fresh simulator and bridge. The trial I
reference-height sweep runs at the same time in a separate (spawned) process through the cores.
"""

import json
from concurrent.futures import ProcessPoolExecutor
import math
import multiprocessing
import os
import random
import socket
import struct
import sys
import threading
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from ..analysis.bag_analysis import analyze_bag, drawing_series
from ..bags.recorder import Recorder
from ..bags.writer import McapBagWriter
from ..config_files import load_parameters, share_file
from ..errors import InputError, VsaCubebotError
from ..launcher import Launcher, NodeProcess
from ..metrics.drawing import REPORT_FIELDS
from ..output_files import atomic_write_text, exclusive_lock
from ..topics import CONTRACT_QOS
from ..transport import QoS, create_transport
from ..transport import messages as msgs
from ..transport.dds_backend import ensure_cyclonedds_config, other_participants
from ..transport.select import choose_backend
from ..vsa.module_config import load_vsa_config
from .paper_report import GRAPH_TRIALS, PAPER_PATTERN, Trial, TrialRecord, paper_claims, print_report, write_figures
from ..topics import (CLOCK, CONTACT_WRENCH, DESIRED_PATH, DIAGNOSTICS, DRAWING_LIVE, DRAWING_SCENE,
                      EQUILIBRIUM_TRAJECTORY, IN_CONTACT, JOINT_STATES, MODULE_COMMAND, MODULE_MEASUREMENTS,
                      PEN_TIP, PRESET_TRAJECTORY, ROBOT_DESCRIPTION, STIFFNESS_TRAJECTORY, TF, TF_STATIC,
                      TRACKING_ERROR)

#: vsa_cube_sim's lockstep_timeout_s in the demo (s of wall time without a command)
LOCKSTEP_TIMEOUT_S = 2.0

PARAMS_FILE = 'config/circle_drawing.yaml'  # the drawing graph's parameters
MAX_REFERENCE_HEIGHT_MM = 50.0  # |reference height| accepted by --reference-height (waviness is 11.7 mm)
RECORDED = (CLOCK, DESIRED_PATH, EQUILIBRIUM_TRAJECTORY, STIFFNESS_TRAJECTORY,
            PRESET_TRAJECTORY, MODULE_COMMAND, MODULE_MEASUREMENTS, JOINT_STATES,
            PEN_TIP, CONTACT_WRENCH, IN_CONTACT, DIAGNOSTICS)
#: What RViz / Foxglove / `vsa-cubebot render` draw (vsa_cube_sim's publish_tf, drawing_markers; --no-viz leaves
#: them out).
VIZ_RECORDED = (ROBOT_DESCRIPTION, TF, TF_STATIC, DRAWING_SCENE, DRAWING_LIVE,
                TRACKING_ERROR)
VIZ_STREAMS = ((TF, 'TFMessage', 'TF'), (DRAWING_LIVE, 'MarkerArray', 'STREAM'),
               (TRACKING_ERROR, 'Vector3Stamped', 'STREAM'))


#: Topics published by the per-trial nodes (vsa_cube_sim, module_bridge): announced by the demo
#: before they start, so the recorder is subscribed from their first message on.
TRIAL_STREAMS = ((PEN_TIP, 'PointStamped', 'STREAM'),
                 (CONTACT_WRENCH, 'WrenchStamped', 'STREAM'),
                 (IN_CONTACT, 'Bool', 'STREAM'),
                 (MODULE_MEASUREMENTS, 'JointState', 'STREAM'),
                 (JOINT_STATES, 'JointState', 'STREAM'),
                 (MODULE_COMMAND, 'JointTrajectory', 'COMMAND'),
                 (CLOCK, 'Clock', 'CLOCK'))
#: Topics whose first field is a sim-time stamp (std_msgs/Header or builtin_interfaces/Time).
#: (/diagnostics is not among them: the planning nodes stamp it with wall time.)
SIM_STAMPED = frozenset({PEN_TIP, CONTACT_WRENCH, MODULE_MEASUREMENTS,
                         JOINT_STATES, MODULE_COMMAND, CLOCK, TRACKING_ERROR})
#: Topics whose first field is a sequence of stamped messages (TFMessage, MarkerArray): stamp of the first.
SEQ_STAMPED = frozenset({TF, DRAWING_LIVE})


class _LapWriter:
    """Bag writer wrapper that keeps one trial to exactly its laps of simulated time.

    The graph runs on for a few steps between the demo seeing the end and the nodes stopping;
    those messages (stamp >= ``end_s``; the unstamped in_contact, once a pen tip at or after
    ``end_s`` was seen, beyond the count of pen tips written) are not written, so each bag, and the numbers taken from it, cover the same span of sim time."""

    def __init__(self, writer, duration_s: float) -> None:
        self._w = writer
        self._topic: Dict[int, str] = {}
        self.duration_s = float(duration_s)
        self.first_s: Optional[float] = None  # stamp of the first pen tip written (sim s)
        self.end_s = math.inf
        self.latest_s = -math.inf
        self.dropped = 0
        self._tips = self._contacts = 0  # written

    def __getattr__(self, name):
        return getattr(self._w, name)

    @property
    def tips_written(self) -> int:
        return self._tips

    @property
    def contacts_written(self) -> int:
        return self._contacts

    def add_topic(self, topic, *args, **kwargs):
        channel = self._w.add_topic(topic, *args, **kwargs)
        self._topic[channel] = topic
        return channel

    def write(self, channel, data, log_time_ns, *args, **kwargs):
        topic = self._topic.get(channel, '')
        seq = topic in SEQ_STAMPED
        if (topic in SIM_STAMPED or seq) and len(data) >= 12 + 4 * seq:
            sec, nsec = struct.unpack_from('<iI' if data[1] == 1 else '>iI', data, 8 if seq else 4)
            stamp = sec + nsec * 1e-9
            if topic == PEN_TIP:  # published with in_contact, once per sim step
                self.latest_s = max(self.latest_s, stamp)
                if self.first_s is None:
                    self.first_s = stamp
                    self.end_s = stamp + self.duration_s
            late = stamp >= self.end_s - 1e-9
        elif topic == IN_CONTACT:
            # one per sim step, like the pen tip, but it may arrive a few steps out of order with it
            late = self.latest_s >= self.end_s - 1e-9 and self._contacts >= self._tips
            self._contacts += not late
        else:
            late = False
        if late:
            self.dropped += 1
            return None
        self._tips += topic == PEN_TIP
        return self._w.write(channel, data, log_time_ns, *args, **kwargs)


class Progress:
    """A one-line progress bar on stderr: ``[#####.....]  45 %  text``."""

    def __init__(self, total: float, stream=sys.stderr, width: int = 30):
        self.total, self.done, self.stream, self.width = float(total), 0.0, stream, width
        self.text = ''
        self.t0 = time.monotonic()
        self._lock = threading.Lock()
        self.tty = hasattr(stream, 'isatty') and stream.isatty()
        self._last_print = 0.0

    def update(self, done: Optional[float] = None, text: Optional[str] = None, force: bool = False) -> None:
        with self._lock:
            if done is not None:
                self.done = min(self.total, done)
            if text is not None:
                self.text = text
            now = time.monotonic()
            if not force and now - self._last_print < (0.1 if self.tty else 2.0):
                return
            self._last_print = now
            frac = self.done / self.total if self.total else 1.0
            bar = '#' * int(round(frac * self.width))
            line = f'[{bar:<{self.width}}] {100 * frac:3.0f} % {now - self.t0:5.1f} s  {self.text}'
            self.stream.write(('\r' + line[:118].ljust(118)) if self.tty else line + '\n')
            self.stream.flush()

    def finish(self) -> None:
        self.update(self.total, 'done', force=True)
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()


def _sweep_worker(heights_m: Sequence[float], period: float, laps: float, gravity: Optional[bool], queue,
                  reference_height: Optional[float] = None) -> None:
    """Spawned process, through the cores: the free arm's gravity sag with and without compensation,
    the paper's two-level pattern at the demo's reference height (m), then trial I at each reference height."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and terminates us
    try:
        # deferred: only the spawned worker simulates; the parent process need not import the cores
        from .drawing_trials import gravity_sag_effect, load_setup, run_trial
        setup = load_setup(laps=1)
        setup = replace(setup, period=float(period))
        queue.put(('sag', gravity_sag_effect(setup)))
        # the paper's two-level pattern (per-joint stiffness: not a fixed bridge setting), offline
        run = run_trial(setup, PAPER_PATTERN.key, reference_height=reference_height, gravity_compensation=gravity,
                        duration=float(laps) * float(period))
        queue.put(('paper', (run.summary(), run.times, run.tips, setup.design.positions)))
        for h in heights_m:
            run = run_trial(setup, 'I', reference_height=h, gravity_compensation=gravity,
                            duration=float(laps) * float(period))
            queue.put(('row', run.summary()))
        queue.put(('done', None))
    except Exception as exc:  # noqa: BLE001 - reported by the parent
        queue.put(('error', f'{type(exc).__name__}: {exc}'))


def _parse_heights(text: str) -> List[float]:
    if not text.strip():
        return []
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise InputError('--sweep', text, 'comma-separated heights in mm, e.g. 4,0,-4') from None
    if not all(math.isfinite(v) and abs(v) <= MAX_REFERENCE_HEIGHT_MM for v in values):
        raise InputError('--sweep', text, f'finite heights within -{MAX_REFERENCE_HEIGHT_MM:g}..'
                         f'{MAX_REFERENCE_HEIGHT_MM:g} mm')
    return values


GRAPH_NODES = ('trajectory_planner', 'stiffness_optimizer', 'preset_lookup', 'vsa_cube_sim', 'module_bridge')


def _parse_node_transports(items: Sequence[str]) -> Dict[str, str]:
    """``['module_bridge=ros', ...]`` (``--node-transport``) -> ``{node: backend}``."""
    out: Dict[str, str] = {}
    for item in items:
        node, sep, backend = item.partition('=')
        if not sep or node not in GRAPH_NODES or backend not in ('ros', 'dds'):
            raise InputError('--node-transport', item, 'NODE=ros|dds with NODE one of ' + ', '.join(GRAPH_NODES))
        out[node] = backend
    return out


#: The demo's default trials: the paper's three and IV (issue 18).
DEFAULT_TRIALS = ','.join(t.name for t in GRAPH_TRIALS)


def _parse_trials(text: str) -> Tuple[Trial, ...]:
    names = [n.strip() for n in text.split(',') if n.strip()]
    known = [t.name for t in GRAPH_TRIALS]
    if not names or any(n not in known for n in names) or len(set(names)) != len(names):
        raise InputError('--trials', text, 'distinct names of ' + ', '.join(known))
    return tuple(t for t in GRAPH_TRIALS if t.name in names)


@dataclass(frozen=True)
class DemoOptions:
    """The demo's settings, checked: output folder, circle period (s of sim time), laps per trial,
    sweep heights (mm), reference height (mm), gravity compensation, ROS domain, node output echo,
    transport (``ros`` / ``dds``) and the nodes on the other one, the trials to run."""

    out: Path
    period: float
    laps: float
    sweep_heights_mm: Tuple[float, ...]
    reference_height_mm: float
    gravity_compensation: bool
    domain: Optional[int]       # None: an isolated one (isolated_domain), chosen when the demo starts
    verbose: bool = False
    backend: str = 'dds'
    node_backends: Tuple[Tuple[str, str], ...] = ()
    trials: Tuple[Trial, ...] = GRAPH_TRIALS

    def backend_of(self, node: str) -> str:
        """The transport ``node`` runs on."""
        return dict(self.node_backends).get(node, self.backend)
    viz: bool = True               # vsa_cube_sim publishes /tf, drawing_markers runs; both recorded
    animations: bool = True        # one GIF per trial (needs viz)
    animation_fps: float = 20.0
    figures: bool = True           # the PNG figures (fig11_paths, fig12_mse, sweep_trial_I)
    offline: bool = True           # the offline worker: gravity-sag table, the paper's pattern, the sweep

    @property
    def sim_duration(self) -> float:
        """Simulated seconds per trial."""
        return self.laps * self.period


def demo_options(args) -> DemoOptions:
    """Check the ``vsa-cubebot demo`` arguments (InputError names the bad one) and create ``--out``."""
    if not (args.period > 0 and math.isfinite(args.period)):
        raise InputError('--period', args.period, 'a positive number of seconds')
    if not (args.laps > 0 and math.isfinite(args.laps)):
        raise InputError('--laps', args.laps, 'a positive number of circles')
    fps = getattr(args, 'animation_fps', 20.0)
    if not (isinstance(fps, (int, float)) and math.isfinite(fps) and 0 < fps <= 60):
        raise InputError('--animation-fps', fps, '0 < frames per second <= 60')
    heights = _parse_heights(args.sweep)
    offline = not getattr(args, 'no_offline', False)
    if heights and not offline:
        raise InputError('--sweep', args.sweep, "'' with --no-offline (the sweep is one of the offline runs)")
    node_backends = _parse_node_transports(getattr(args, 'node_transport', None) or [])
    trials = _parse_trials(getattr(args, 'trials', None) or DEFAULT_TRIALS)
    backend = choose_backend(getattr(args, 'transport', None))
    if 'ros' in node_backends.values():
        choose_backend('ros')  # a clear error where rclpy does not import
    if args.reference_height is not None and not (math.isfinite(args.reference_height)
                                                  and abs(args.reference_height) <= MAX_REFERENCE_HEIGHT_MM):
        raise InputError('--reference-height', args.reference_height,
                         f'-{MAX_REFERENCE_HEIGHT_MM:g}..{MAX_REFERENCE_HEIGHT_MM:g} mm above the surface mean plane')
    if args.domain_id is not None:
        if not 0 <= args.domain_id <= 232:
            raise InputError('--domain-id', args.domain_id, '0..232')
        domain = args.domain_id
    else:   # an isolated domain (chosen in run_demo): $ROS_DOMAIN_ID may hold other people's nodes
        text = os.environ.get('ROS_DOMAIN_ID', '').strip()
        if text and not (text.isdigit() and 0 <= int(text) <= 232):
            raise InputError('ROS_DOMAIN_ID', text, 'an integer 0..232 (or unset, or --domain-id)')
        domain = None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise InputError('--out', str(out), 'a directory (existing or to be created), not a file')
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError('--out', str(out), f'a directory that can be created ({exc.strerror})') from None
    sim_defaults = load_parameters(share_file('config/vsa_cube_sim.yaml'), 'vsa_cube_sim')
    file_ref = load_parameters(share_file(PARAMS_FILE), 'vsa_cube_sim').get(
        'reference_height_mm', sim_defaults.get('reference_height_mm', 0.0))
    ref_mm = float(args.reference_height if args.reference_height is not None else file_ref)
    return DemoOptions(out=out, period=args.period, laps=args.laps, sweep_heights_mm=tuple(heights),
                       reference_height_mm=ref_mm, gravity_compensation=not args.no_gravity_compensation,
                       domain=domain, verbose=bool(args.verbose), backend=backend,
                       node_backends=tuple(sorted(node_backends.items())), trials=trials,
                       viz=not getattr(args, 'no_viz', False),
                       animations=not (getattr(args, 'no_viz', False) or getattr(args, 'no_animations', False)),
                       animation_fps=float(fps), figures=not getattr(args, 'no_figures', False), offline=offline)


#: domain claims held by this process (an open, flock-ed file each): released when it exits
_DOMAIN_CLAIMS: Dict[int, Any] = {}


def _claim_domain(domain: int) -> bool:
    """Claim ``domain`` among the demos of this machine (an exclusive flock on a file in the temp
    directory, held until this process exits): two demos started at the same moment both find a
    domain without participants, and without the claim they may take the same one."""
    import tempfile
    if domain in _DOMAIN_CLAIMS:
        return True
    try:
        fh = exclusive_lock(os.path.join(tempfile.gettempdir(), f'vsa_cubebot_domain_{domain}.lock'))
    except OSError:
        return True                  # no shared temp directory: the participant probe alone decides
    if fh is None:
        return False
    _DOMAIN_CLAIMS[domain] = fh
    return True


def isolated_domain(tries: int = 8, rng: Optional[random.Random] = None) -> int:
    """A random ROS_DOMAIN_ID in 101..200 that no other demo on this machine has claimed and on which
    no DDS participant answers (VsaCubebotError if ``tries`` random domains are all in use)."""
    rng = rng or random.SystemRandom()
    for domain in rng.sample(range(101, 201), tries):
        if not _claim_domain(domain):
            continue
        if other_participants(domain, wait_s=0.4) == 0:
            return domain
        _DOMAIN_CLAIMS.pop(domain).close()
    raise VsaCubebotError(f'demo: {tries} random ROS domains in 101..200 all have participants; pass --domain-id')


def check_own_publishers(transport, own_pids, topics: Sequence[str]) -> None:
    """Fail loudly (VsaCubebotError) when a process other than ``own_pids`` publishes on ``topics``:
    a foreign trajectory_planner on the domain silently changes the trials' numbers (issue 14)."""
    host = socket.gethostname()
    foreign = set()
    if hasattr(transport, 'get_publisher_processes'):   # dds: Cyclone announces host and pid
        foreign = {f'{topic} (host {h}, pid {pid})' for topic in topics
                   for h, pid in transport.get_publisher_processes(topic)
                   if (pid is not None and pid not in own_pids) or (h and h != host)}
    # every transport (and participants that announce no pid): a node name twice means a foreign one
    names = [name for name, _ in transport.get_node_names_and_namespaces()]
    foreign |= {f'a second node named {n}' for n in names if names.count(n) > 1}
    foreign = sorted(foreign)
    if foreign:
        raise VsaCubebotError('demo: processes outside this run publish on its topics: ' + ', '.join(foreign)
                              + f'; the results would not be this run\'s. Stop them or use another --domain-id '
                              f'(this run: ROS_DOMAIN_ID {os.environ.get("ROS_DOMAIN_ID", "0")})')


def start_offline_worker(opts: DemoOptions):
    """The spawned process that runs the gravity-sag table, the paper's pattern and the trial I sweep
    through the cores; returns (process, queue)."""
    ctx = multiprocessing.get_context('spawn')
    queue = ctx.Queue()
    proc = ctx.Process(target=_sweep_worker, args=([h * 1e-3 for h in opts.sweep_heights_mm], opts.period,
                                                   opts.laps, opts.gravity_compensation, queue,
                                                   opts.reference_height_mm * 1e-3), daemon=True)
    proc.start()
    return proc, queue


class InProcessNode:
    """A node of ``nodes/<name>.py`` in this process, on a transport of its own spun by a thread
    (what ``python -m vsa_cubebot_control.nodes.<name> --params-file FILE -p k:=v`` runs, without
    the process): the demo runs ``drawing_markers`` so, which saves a Python start-up, and hands
    it the pen tip, wrench and measurements its recorder receives anyway (``subscribe_streams=False``,
    Recorder ``taps``: no second reader and no thread wake-up per 200 Hz message; what this costs
    is measured in bench/bench_demo.py part 0). Its thread spins the rest (the latched plan, timers).
    A node error at start raises here; ``error`` holds an exception that ended the spinning thread
    (callback errors are logged by the transport and do not)."""

    def __init__(self, node_class: Callable[..., Any], name: str, params_file: str, parameters: Dict[str, Any],
                 backend: str, **node_kwargs: Any) -> None:
        overrides = [f'{k}:={json.dumps(v)}' for k, v in parameters.items()]
        self.transport = create_transport(name, backend=backend, params_files=[params_file],
                                          parameter_overrides=overrides)
        try:
            self.node = node_class(self.transport, **node_kwargs)
        except BaseException:
            self.transport.shutdown()
            raise
        self.error: Optional[BaseException] = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name=name, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._stop.is_set() and self.transport.ok():
                self.transport.spin_once(0.25)
        except BaseException as exc:  # noqa: BLE001 - handed to the demo's loop
            self.error = VsaCubebotError(f'{self.transport.node_name} (in the demo process) stopped: '
                                         f'{type(exc).__name__}: {exc}')

    def close(self) -> None:
        """Stop the thread (woken from its wait), then the transport (not under a spinning thread)."""
        self._stop.set()
        self.transport.wake()
        self._thread.join(timeout=10.0)
        self.transport.shutdown()


class _TrialGraph:
    """The drawing graph of the demo: planning nodes once, a simulator and bridge per trial, and an
    in-process recorder writing each trial's bag."""

    def __init__(self, opts: DemoOptions, progress: 'Progress', markers_node: Optional[Callable[..., Any]] = None
                 ) -> None:
        if opts.viz and markers_node is None:
            raise ValueError('the viz demo needs the drawing_markers node class (commands/demo.py passes it)')
        self.opts, self.progress, self.markers_node = opts, progress, markers_node
        self.params_file = str(share_file(PARAMS_FILE))
        self.launcher = Launcher([], backend=opts.backend, echo=sys.stderr if opts.verbose else None)
        self.transport = None
        self.writer = None
        self.markers: Optional[InProcessNode] = None
        self.clock: Dict[str, Any] = {'now': 0.0, 'first_tip': None}
        self.announced: Dict[str, Any] = {}
        lower, upper = load_vsa_config().joint_stiffness_range()  # one value for every joint, as the bridge
        self.lo, self.hi = float(lower.max()), float(upper.min())

    def start(self) -> None:
        """Start the planning nodes and the recorder's transport (plan latched, trial topics announced)."""
        opts, clock = self.opts, self.clock
        self.progress.update(0, 'starting trajectory_planner, stiffness_optimizer, preset_lookup', force=True)
        planners = [NodeProcess('trajectory_planner', 'trajectory_planner', [self.params_file],
                                {'circle.period_s': float(opts.period)}, backend=opts.backend_of('trajectory_planner')),
                    NodeProcess('stiffness_optimizer', 'stiffness_optimizer', [self.params_file],
                                backend=opts.backend_of('stiffness_optimizer')),
                    NodeProcess('preset_lookup', 'preset_lookup', [self.params_file],
                                backend=opts.backend_of('preset_lookup'))]

        def start_markers() -> None:   # the markers, for RViz / Foxglove / render (/tf: the simulator, publish_tf)
            # its 200 Hz inputs come from the recorder's subscriptions (Recorder taps), not from readers of its own
            self.markers = InProcessNode(self.markers_node, 'drawing_markers', self.params_file,
                                         {'reference_height_mm': opts.reference_height_mm}, opts.backend,
                                         subscribe_streams=False)
        self.launcher.start(nodes=planners, while_starting=start_markers if opts.viz else None)
        transport = self.transport = create_transport('demo_recorder', backend=opts.backend)
        transport.create_subscription(msgs.Clock, CLOCK, lambda m: clock.__setitem__(
            'now', m.clock.sec + m.clock.nanosec * 1e-9), QoS.CLOCK_SUB)

        def on_tip(m):
            if clock['first_tip'] is None:
                clock['first_tip'] = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                clock['first_wall'] = time.monotonic()
        transport.create_subscription(msgs.PointStamped, PEN_TIP, on_tip, QoS.STREAM)
        self.presets = {'count': 0}
        transport.create_subscription(msgs.JointTrajectory, PRESET_TRAJECTORY,
                                      lambda m: self.presets.__setitem__('count', self.presets['count'] + 1), QoS.PLAN)
        self.announced = {topic: transport.create_publisher(getattr(msgs, kind), topic, getattr(QoS, qos))
                          for topic, kind, qos in TRIAL_STREAMS + (VIZ_STREAMS if opts.viz else ())}  # never published on
        self.progress.update(1, 'plan ready')
        transport.spin_until(lambda: False, 0.3)           # discovery of whoever else is on the domain
        self.check_publishers()

    def check_publishers(self) -> None:
        """Only this run's processes publish on its topics (else VsaCubebotError, exit 2)."""
        own = {os.getpid()} | {child.proc.pid for child in self.launcher.children.values()}
        check_own_publishers(self.transport, own, RECORDED)

    def _switch_objective(self, name: str, base: float) -> None:
        """Restart ``stiffness_optimizer`` with ``objective: drawing_error`` and wait until
        ``preset_lookup`` has published the presets of its new stiffness trajectory (latched: the
        next bridge starts from them)."""
        before = self.presets['count']
        self.progress.update(base, f'trial {name}: stiffness_optimizer with objective drawing_error', force=True)
        self.launcher.stop_nodes(['stiffness_optimizer'])
        self.launcher.start(nodes=[NodeProcess('stiffness_optimizer', 'stiffness_optimizer', [self.params_file],
                                               {'objective': 'drawing_error'},
                                               backend=self.opts.backend_of('stiffness_optimizer'))])
        if not self.transport.spin_until(lambda: self.presets['count'] > before, 60.0):
            raise VsaCubebotError(f'trial {name}: no preset trajectory from the drawing-error optimiser within 60 s')

    def run_trial(self, k: int, trial: Trial) -> Dict[str, Any]:
        """Record trial ``trial`` (the ``k``-th) into ``<out>/<name>.mcap``; its report entry, from the bag."""
        opts, clock, launcher, transport = self.opts, self.clock, self.launcher, self.transport
        name, sim_duration = trial.name, opts.sim_duration
        if launcher.signal_received:
            raise KeyboardInterrupt
        base = 1 + 3 * k
        bag = opts.out / f'{name}.mcap'
        writer = self.writer = McapBagWriter(bag, chunk_interval_s=0.5)
        lap_writer = _LapWriter(writer, sim_duration)
        recorder = Recorder(transport, lap_writer, topics=list(RECORDED + (VIZ_RECORDED if opts.viz else ())),
                            discovery_period_s=0.05, fallback_qos=CONTRACT_QOS,
                            use_sim_time=True,   # log times = sim time, as ros2 bag record --use-sim-time
                            taps=self.markers.node.stream_handlers() if self.markers is not None else None)
        announced = self.announced
        if not transport.spin_until(lambda: set(announced) <= set(recorder.counts), 10.0):
            raise VsaCubebotError(f'trial {name}: the recorder did not subscribe to '
                                  f'{sorted(set(announced) - set(recorder.counts))}')
        fixed = {'max': self.hi, 'min': self.lo}.get(trial.stiffness, 0.0) if trial.stiffness else 0.0
        if trial.stiffness == 'drawing_error':
            self._switch_objective(name, base)
        clock['now'], clock['first_tip'] = 0.0, None
        self.progress.update(base, f'trial {name}: starting vsa_cube_sim and module_bridge', force=True)
        sim = NodeProcess('vsa_cube_sim', 'vsa_cube_sim', [self.params_file],
                          # the bridge answers every step; the timeout only keeps a dead bridge from freezing
                          # the sim: 2 s, not the config's 0.5 s, so a node stalled on a loaded machine does not
                          # make the sim step without a command (the trial would then differ from run to run)
                          {'step_mode': 'lockstep', 'publish_clock': True, 'publish_tf': opts.viz,
                           'lockstep_timeout_s': LOCKSTEP_TIMEOUT_S,
                           'reference_height_mm': opts.reference_height_mm}, backend=opts.backend_of('vsa_cube_sim'))
        bridge = NodeProcess('module_bridge', 'module_bridge', [self.params_file],
                             {'use_sim_time': True, 'fixed_stiffness_nm_per_rad': float(fixed),
                              'gravity_compensation': opts.gravity_compensation},
                             backend=opts.backend_of('module_bridge'))
        wall0 = time.monotonic()
        launcher.start(nodes=[sim, bridge])
        self.progress.update(base + 1, f'trial {name}: running')

        def finished() -> bool:
            # the bag itself got a pen tip at or past its first one + the laps: every tip before it is in
            # (one reliable stream, in order), however far the recorder lags behind /clock
            first = lap_writer.first_s
            return first is not None and clock['first_tip'] is not None and lap_writer.latest_s >= lap_writer.end_s - 1e-9

        deadline = time.monotonic() + max(120.0, 40 * sim_duration)
        while not finished():
            transport.spin_once(0.05)
            died = launcher.poll() or (self.markers.error if self.markers is not None else None)
            if died is not None:
                raise died
            if launcher.signal_received:
                raise KeyboardInterrupt
            if time.monotonic() > deadline:
                raise VsaCubebotError(f'trial {name}: sim time stuck at {clock["now"]:.3f} s')
            first = clock['first_tip'] or 0.0
            self.progress.update(base + 1 + 1.5 * min(1.0, max(0.0, clock['now'] - first) / sim_duration),
                                 f'trial {name}: sim {max(0.0, clock["now"] - first):4.2f}/{sim_duration:g} s')
        start_wall = clock['first_wall'] - wall0
        run_wall = time.monotonic() - clock['first_wall']
        self.check_publishers()
        launcher.stop_nodes(['module_bridge', 'vsa_cube_sim'])
        # the other streams of the last steps (in_contact comes with each tip) may still be queued
        transport.spin_until(lambda: lap_writer.contacts_written >= lap_writer.tips_written, 1.0)
        transport.spin_until(lambda: False, 0.2)
        recorder.close()
        writer.close()
        analysis = analyze_bag(bag, name=name)
        if 'drawing' not in analysis.results:
            raise VsaCubebotError(f'trial {name}: the bag {bag} has no drawing data '
                                  f'(missing {analysis.missing}, problems {analysis.problems})')
        d = analysis.results['drawing']
        self.progress.update(base + 3, f'trial {name} done: MSE {d["mse_mm2"]:.2f} mm^2')
        return {'name': name, 'label': trial.label, 'mse_mm2': d['mse_mm2'],
                'contact_share': d['contact_share'], 'peak_force_n': d['peak_force_n'],
                'mean_force_n': d['mean_force_n'], 'bag': str(bag.resolve()),
                'rms_error_mm': d['rms_error_mm'], 'max_error_mm': d['max_error_mm'],
                'fixed_stiffness_nm_per_rad': fixed or None, 'messages': recorder.message_count - lap_writer.dropped,
                'wall_s': run_wall, 'sim_s': sim_duration, 'startup_wall_s': start_wall,
                'achieved_real_time_factor': sim_duration / run_wall if run_wall > 0 else None}

    def close(self, completed: bool) -> None:
        """Stop every node and the transport; an unfinished bag is removed (nothing half-written)."""
        if self.markers is not None:
            self.markers.close()
        self.launcher.stop()
        if self.transport is not None:
            self.transport.shutdown()
        if not completed and self.writer is not None and not self.writer.closed:
            self.writer.abort()
            Path(self.writer.part_path).unlink(missing_ok=True)


def record_trials(opts: DemoOptions, progress: 'Progress', markers_node: Optional[Callable[..., Any]] = None
                  ) -> List[Dict[str, Any]]:
    """Run the paper's three trials and IV through the node graph; their report entries (from their bags).
    ``markers_node``: the drawing_markers node class, run in this process (needed with ``opts.viz``).
    Raises KeyboardInterrupt on Ctrl-C / SIGTERM, after stopping every node."""
    graph = _TrialGraph(opts, progress, markers_node)
    restore = graph.launcher.install_signal_handlers()
    completed = False
    try:
        graph.start()
        results = [graph.run_trial(k, trial) for k, trial in enumerate(opts.trials)]
        completed = True
        return results
    finally:
        graph.close(completed)
        restore()


def collect_offline(proc, queue, heights: int, progress: 'Progress'):
    """Wait for the offline worker: (sweep rows, gravity-sag rows, error or None, the paper's pattern:
    (summary row, times, tips, path points) or None)."""
    sweep_rows: List[Dict[str, Any]] = []
    sag_rows: List[Dict[str, Any]] = []
    sweep_error = None
    paper = None
    progress.update(text='waiting for the offline sweep / gravity sag', force=True)
    while True:
        try:
            kind, value = queue.get(timeout=120)
        except Exception:  # noqa: BLE001 - queue.Empty
            sweep_error = 'sweep worker timed out'
            break
        if kind == 'sag':
            sag_rows = value
        elif kind == 'paper':
            paper = value
        elif kind == 'row':
            sweep_rows.append(value)
            progress.update(text=f'sweep: {len(sweep_rows)}/{heights} heights')
        elif kind == 'error':
            sweep_error = value
            break
        else:
            break
    proc.join(timeout=5)
    return sweep_rows, sag_rows, sweep_error, paper


def trial_records(results: Sequence[Dict[str, Any]]) -> List[TrialRecord]:
    """The report records of the graph's trials: their entries plus the series of their bags."""
    key = {t.name: t.key for t in GRAPH_TRIALS}
    records = []
    for r in results:
        record = TrialRecord.from_row(r, trial=key[r['name']])
        record.times, record.tips, record.path_points = drawing_series(Path(r['bag']))
        records.append(record)
    return records


def _render_one(bag: str, gif: str, fps: float) -> str:
    """Spawned worker: one trial's animation (viz/render.py), from its bag alone."""
    # deferred: only the spawned render workers import matplotlib and the renderer
    from ..viz.render import render
    render(bag, gif, fps=fps)
    return gif


def start_animations(opts: DemoOptions, results):
    """One GIF per trial (``<out>/<trial>.gif``), rendered by two spawned processes while the demo
    collects the offline results and draws its figures; :func:`finish_animations` waits for them."""
    pool = ProcessPoolExecutor(max_workers=2, mp_context=multiprocessing.get_context('spawn'))
    return pool, [pool.submit(_render_one, r['bag'], str(opts.out / f'{r["name"]}.gif'), opts.animation_fps)
                  for r in results]


def finish_animations(animations) -> List[Path]:
    pool, futures = animations
    try:
        return [Path(f.result(timeout=300)) for f in futures]
    finally:
        pool.shutdown(cancel_futures=True)


#: The offline paper-pattern row's label in the demo's table and figures.
OFFLINE_PAPER_LABEL = "paper: joints 1, 3 min; 2, 4 max [offline]"


def paper_record(paper) -> Optional[TrialRecord]:
    """The report record of the offline paper-pattern run (None if the worker did not deliver it)."""
    if paper is None:
        return None
    row, times, tips, points = paper
    record = TrialRecord.from_row(dict(row, label=OFFLINE_PAPER_LABEL), trial=PAPER_PATTERN.key)
    record.times, record.tips, record.path_points = times, tips, points
    return record


def write_report(opts: DemoOptions, results, sweep_rows, sag_rows, sweep_error, t_start: float, paper=None,
                 animations=None):
    """Claims, figures, the animations (awaited; ``report['animations']``) and ``<out>/report.json``;
    returns (report, claims, figures, wall s)."""
    trials, sweep = trial_records(results), [TrialRecord.from_row(r) for r in sweep_rows]
    pattern = paper_record(paper)
    if pattern is not None:
        trials.append(pattern)
    figures = write_figures(trials, sweep, opts.out) if opts.figures else []
    gifs = finish_animations(animations) if animations is not None else []
    claims = paper_claims(trials, sweep)
    wall = time.monotonic() - t_start
    report = {'wall_s': wall, 'trials': [{k: r[k] for k in ('name',) + REPORT_FIELDS + ('bag',)} for r in results],
              'trial_details': list(results), 'reference_height_mm': opts.reference_height_mm,
              'period_s': opts.period, 'laps': opts.laps,
              'gravity_compensation': opts.gravity_compensation, 'ros_domain_id': opts.domain,
              'transport': opts.backend, 'node_transports': {n: opts.backend_of(n) for n in GRAPH_NODES},
              'sweep_trial_I': {'source': 'offline through the cores (experiments/drawing_trials.py), not the graph',
                                'rows': sweep_rows, 'error': sweep_error},
              'gravity_sag_effect': {'source': 'offline through the cores (experiments/drawing_trials.py): free arm, '
                                               'no surface, at the first circle point; pen displacement (mm)',
                                     'rows': sag_rows},
              'paper_pattern': {'source': "offline through the cores (experiments/drawing_trials.py): the paper's "
                                          'two-level pattern needs per-joint fixed stiffness, which the bridge does not '
                                          'offer', 'row': None if paper is None else
                                {k: paper[0][k] for k in ('name', 'label') + REPORT_FIELDS}},
              'offline': opts.offline, 'claims': claims, 'figures': [str(f) for f in figures], 'animations': [str(g) for g in gifs]}
    atomic_write_text(opts.out / 'report.json', json.dumps(report, indent=2, default=float))
    return report, claims, figures, wall


def run_demo(args, markers_node: Optional[Callable[..., Any]] = None) -> int:
    """``vsa-cubebot demo``: options -> offline worker -> trials through the graph -> report
    (``markers_node``: see :func:`record_trials`; commands/demo.py passes it)."""
    t_start = time.monotonic()
    opts = demo_options(args)
    if opts.domain is None:
        text = os.environ.get('ROS_DOMAIN_ID', '').strip()
        if text:
            print(f'demo: not joining $ROS_DOMAIN_ID={text}: the demo runs on a domain of its own '
                  '(--domain-id N joins one)', file=sys.stderr)
        opts = replace(opts, domain=isolated_domain())
    os.environ['ROS_DOMAIN_ID'] = str(opts.domain)
    ensure_cyclonedds_config()  # the demo's graph stays on this machine (loopback) unless CYCLONEDDS_URI says otherwise
    print(f'VSA-CubeBot demo (seed 000): circle r = 45 mm, period {opts.period:g} s (sim time), {opts.laps:g} '
          f'lap(s) per trial, reference height {opts.reference_height_mm:+g} mm, gravity compensation '
          f'{"on" if opts.gravity_compensation else "off"}, ROS_DOMAIN_ID {opts.domain}, transport {opts.backend}'
          + ''.join(f', {n} on {b}' for n, b in opts.node_backends) + f', output {opts.out}', flush=True)
    progress = Progress(total=1 + 3 * len(opts.trials) + 1)
    # the gravity sag table and the paper's pattern (and the sweep when heights are given), unless --no-offline
    proc, queue = start_offline_worker(opts) if opts.offline else (None, None)
    try:
        results = record_trials(opts, progress, markers_node)
    except KeyboardInterrupt:
        if proc is not None:
            proc.terminate()
        print('\ndemo: interrupted', file=sys.stderr)
        return 130
    except BaseException:
        if proc is not None:
            proc.terminate()
        raise
    animations = start_animations(opts, results) if opts.animations else None
    sweep_rows, sag_rows, sweep_error, paper = (collect_offline(proc, queue, len(opts.sweep_heights_mm), progress)
                                                if proc is not None else ([], [], None, None))
    progress.update(1 + 3 * len(opts.trials), 'plots and animations' if animations else 'plots')
    report, claims, figures, wall = write_report(opts, results, sweep_rows, sag_rows, sweep_error, t_start, paper,
                                                 animations)
    progress.finish()
    offline = [] if paper is None else [dict(paper[0], label=OFFLINE_PAPER_LABEL)]
    print_report(results, sweep_rows, sweep_error, claims, wall, opts.out, sag_rows, figures, offline)
    for gif in report['animations']:
        print(f'animation: {gif}')
    return 0
