"""Whole graphs on real rclpy, and mixed graphs (half rclpy, half embedded dds on one domain).

- The drawing demo on ``--transport ros`` gives the dds demo's report (the same trials, the same
  numbers within the run-to-run spread), and with the graph split between the backends
  (``--node-transport``) the drawing graph still draws, with the same numbers.
- The servo + torque_arm_sim loop closes on rclpy and in both mixed splits: a target step moves
  the tool, the commands stay finite and within the torque limits, the servo reports ``servo`` mode.

Skipped, with the reason, where rclpy does not import.
"""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from proc_util import stop
from ros2_util import fresh_domain, requires_rclpy, ros2_env

pytestmark = [pytest.mark.integration, pytest.mark.rclpy, requires_rclpy]

SERVO = 'vsa_cubebot_control.nodes.cartesian_stiffness_servo'
SIM = 'vsa_cubebot_control.nodes.torque_arm_sim'
LIMIT = np.array([800.0, 800.0, 400.0, 400.0, 150.0, 150.0, 60.0])  # config: the servo's torque limits, Nm
PLANNING = ('trajectory_planner', 'stiffness_optimizer', 'preset_lookup')
EXECUTION = ('vsa_cube_sim', 'module_bridge')
#: allowed difference between two demo runs, relative (measured: <= 1e-4 over 3+3 runs, doc/transport.md)
REL_SPREAD = 0.005


#: the demo options of these tests: a 1 s circle (the default is 4 s; the lockstep graph is
#: quasi-static, so the period sets the run time, not the findings: all six claims hold at 1 s too,
#: and the comparison is between runs at the same period), no GIFs and no PNG figures (drawing them is
#: the demo's own business, test_viz_demo.py and test_graph_demo.py; these tests read report.json and
#: the bags); the sweep is off
PERIOD = 1.0
DEMO_OPTIONS = ('--period', str(PERIOD), '--sweep', '', '--no-animations', '--no-figures')


def run_demo(out, transport, *extra, timeout=800):
    """``vsa-cubebot demo --transport T DEMO_OPTIONS EXTRA`` into ``out``; its report.json. On timeout the
    demo gets SIGINT, so that it stops its nodes (they run in sessions of their own) before it exits."""
    env = ros2_env(fresh_domain())
    proc = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'demo', '--out', str(out), '--transport',
                             transport, *DEMO_OPTIONS, *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    try:
        stdout, stderr = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        code, stdout, stderr = stop(proc, signal.SIGINT, timeout=60)
        raise AssertionError(f'demo on {transport} {extra} not done in {timeout} s: {stderr[-2000:]}')
    assert proc.returncode == 0, stdout[-2000:] + stderr[-3000:]
    return json.loads((out / 'report.json').read_text())


#: the demos of this module (each on its own random domain): the all-dds
#: reference, the all-rclpy run and the two mixed splits (the optimised trial only, without the
#: visualisation nodes, which run on --transport's backend and draw nothing, and without the offline
#: worker, whose sag table and paper's pattern do not go through the graph)
DEMOS = {'dds': ('dds',), 'ros': ('ros',),
         'planning_on_ros': ('dds', '--trials', 'optimal', '--no-viz', '--no-offline',
                             *[a for node in PLANNING for a in ('--node-transport', f'{node}=ros')]),
         'execution_on_ros': ('dds', '--trials', 'optimal', '--no-viz', '--no-offline',
                              *[a for node in EXECUTION for a in ('--node-transport', f'{node}=ros')])}


#: demos run at once: all four (~16 node processes on 2 cores) put the rclpy demo's numbers out of the
#: run-to-run spread in 2 of 4 runs on a loaded machine (optimal: MSE 2.602 vs 2.582 mm^2), two at a
#: time in 1 of 5 (drawing_error: 1.606 vs 1.580), in about the same wall time (the demos are CPU-bound).
#: The lockstep was lost: in that trial's bag the bridge's command stamps skip sim-time steps (12 gaps,
#: up to 45 ms, vs 5 ms on dds), i.e. the sim stepped without a command of its own after its 0.5 s
#: lockstep_timeout_s. The demo's sim now waits 2 s (graph_demo.LOCKSTEP_TIMEOUT_S) and counts such
#: steps (timeout_steps in its diagnostics, and a warning). Two at a time still lost it once under
#: load in another way (the bridge's start-up repeats took 1-3 extra steps: trial I 6.33 vs 6.25 mm^2);
#: the sim now steps only on a command of its own time (vsa_cube_sim, lockstep with /clock). Since, all
#: four at once, load 3-8: the same numbers to 1e-5 mm^2 in every trial of every demo in 3 of 3 runs,
#: and 31 / 24 / 27 s for the demos' fixture instead of 35-49 s two at a time (load 5-12).
DEMOS_AT_ONCE = 4


@pytest.fixture(scope='module')
def demos(tmp_path_factory):
    """{name: report or the exception of that run} of every demo in DEMOS, DEMOS_AT_ONCE at a time
    (the two full ones first, then the one-trial mixed splits, when fewer than four run at once)."""
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(DEMOS_AT_ONCE) as pool:
        futures = {name: pool.submit(run_demo, tmp_path_factory.mktemp(f'demo_{name}') / 'out', *args)
                   for name, args in DEMOS.items()}
    out = {}
    for name, future in futures.items():
        try:
            out[name] = future.result()
        except Exception as exc:  # noqa: BLE001 - the tests of that demo fail with it, the others run
            out[name] = exc
    return out


def _demo(demos, name):
    if isinstance(demos[name], Exception):
        raise demos[name]
    return demos[name]


@pytest.fixture(scope='module')
def dds_demo(demos):
    return _demo(demos, 'dds')


def assert_same_drawing(got, want):
    """The trial's drawing numbers agree within the run-to-run spread."""
    for key in ('mse_mm2', 'peak_force_n', 'mean_force_n'):
        assert got[key] == pytest.approx(want[key], rel=REL_SPREAD, abs=1e-3), (got['name'], key, got[key], want[key])
    assert got['contact_share'] == pytest.approx(want['contact_share'], abs=0.01), got['name']


def assert_full_laps(report):
    """Every bag holds the whole lap: PERIOD / 5 ms pen tips, the last one 5 ms before the period ends."""
    from vsa_cubebot_control.bags import extract
    from vsa_cubebot_control.bags.reader import BagReader
    assert report['period_s'] == PERIOD and report['laps'] == 1
    for t in report['trials']:
        tips = extract.header_stamps([m.data for m in BagReader(t['bag']).messages(
            topics=['/vsa_cube_sim/pen_tip'])]) * 1e-9
        assert len(tips) == round(PERIOD / 0.005) and tips.max() == pytest.approx(PERIOD - 0.005, abs=1e-6), (
            t['name'], len(tips))


def assert_viz_recorded(report):
    """Each bag holds the visualisation nodes' /robot_description, /tf and tracking error."""
    from vsa_cubebot_control.bags.reader import BagReader
    for t in report['trials']:
        counts = {}
        for m in BagReader(t['bag']).messages(topics=['/robot_description', '/tf', '/drawing_markers/tracking_error']):
            counts[m.topic] = counts.get(m.topic, 0) + 1
        assert counts.get('/robot_description') == 1 and counts.get('/tf', 0) > 100 and \
            counts.get('/drawing_markers/tracking_error', 0) > 100, (t['name'], counts)


@pytest.mark.slow
@pytest.mark.timeout(1800)   # four demos, two at a time; rclpy processes start slowly on a loaded 2-core machine
def test_demo_on_rclpy_gives_the_dds_demos_report(demos):
    ros, dds_demo = _demo(demos, 'ros'), _demo(demos, 'dds')
    assert set(ros['node_transports'].values()) == {'ros'} and ros['transport'] == 'ros'
    assert set(dds_demo['node_transports'].values()) == {'dds'}
    assert_viz_recorded(ros)       # state_publisher and drawing_markers ran on rclpy too
    assert [t['name'] for t in ros['trial_details']] == ['stiff', 'soft', 'optimal', 'drawing_error']
    for got, want in zip(ros['trial_details'], dds_demo['trial_details']):
        assert_same_drawing(got, want)
    assert_full_laps(ros)
    assert_full_laps(dds_demo)
    # the paper's findings (and trial IV's two) hold on rclpy as on dds (the sweep is off: its two
    # claims are not made)
    assert [c['claim'] for c in ros['claims']] == [c['claim'] for c in dds_demo['claims']]
    assert [c['holds'] for c in ros['claims']] == [c['holds'] for c in dds_demo['claims']] == [True] * 6


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize('split', ['planning_on_ros', 'execution_on_ros'])
def test_mixed_drawing_graph_draws_like_the_dds_graph(demos, split):
    """Half of the graph on rclpy, half on dds, one domain: the latched plans cross the backends one
    way, the lockstep sim time, commands and measurements the other; the optimised trial draws as
    the all-dds graph does."""
    on_ros = PLANNING if split == 'planning_on_ros' else EXECUTION
    mixed, dds_demo = _demo(demos, split), _demo(demos, 'dds')
    assert {n for n, b in mixed['node_transports'].items() if b == 'ros'} == set(on_ros)
    (got,) = mixed['trial_details']
    want = next(t for t in dds_demo['trial_details'] if t['name'] == 'optimal')
    assert_same_drawing(got, want)
    assert_full_laps(mixed)


# ---------------------------------------------------------------- servo + torque_arm_sim
#: The 1 ms loop is not real time in Python on a loaded 2-core CI machine (bench_servo_loop.py measures
#: it at 1 kHz on both backends): here the sim publishes its states at 250 Hz (physics still at 1 kHz:
#: its timer ticks at 250 Hz too and takes 4 physics steps a tick, tick_rate_hz, which costs a fraction
#: of the CPU of a 1 kHz timer), so the loop closes at 250 Hz; so that a stall of the machine does not
#: open it, the sim waits 2 s (not 0.1 s) before it applies zero torque and the servo 0.5 s (not
#: 0.05 s) before it holds. (With 0.5 s the all-rclpy split failed once at load 12: joint2 ended at
#: -3.37 rad, beyond its URDF limit, and the servo stayed in fallback, as after a fall under zero torque.)
LOOP_PARAMS = {SIM: ['command_timeout:=2.0', 'publish_rate_hz:=250.0', 'tick_rate_hz:=250.0'],
               SERVO: ['stale_timeout:=0.5']}


def spawn(module, backend, domain):
    params = [a for p in LOOP_PARAMS[module] for a in ('-p', p)]
    return subprocess.Popen([sys.executable, '-m', module, '--transport', backend, '--ros-args', *params],
                            env=ros2_env(domain),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)


class LoopProbe:
    """Observer on the loop's domain (on ``backend``): the tool pose, commands, servo diagnostics."""

    def __init__(self, backend, domain):
        from vsa_cubebot_control.transport import QoS, create_transport
        from vsa_cubebot_control.transport.messages import (DiagnosticArray, Float64MultiArray, PoseStamped)
        self.t = create_transport('loop_probe', backend=backend, domain_id=domain)
        self.poses, self.commands, self.modes, self.reasons = [], [], [], []
        self.t.create_subscription(PoseStamped, '/cartesian_stiffness_servo/current_pose', self._pose, QoS.STREAM)
        self.t.create_subscription(Float64MultiArray, '/effort_controller/commands',
                                   lambda m: self.commands.append(np.array(m.data)), QoS('reliable', 'volatile',
                                                                                          'keep_last', 1000))
        self.t.create_subscription(DiagnosticArray, '/diagnostics', self._diag, QoS.STREAM)
        self.target = self.t.create_publisher(PoseStamped, '/cartesian_stiffness_servo/target_pose', QoS.COMMAND)

    def _pose(self, m):
        self.poses.append((np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z]), m.pose.orientation))

    def _diag(self, m):
        for s in m.status:
            if s.name.endswith('cartesian_stiffness_servo'):
                values = {kv.key: kv.value for kv in s.values}
                self.modes.append(values.get('mode'))
                self.reasons.append(values.get('reason', s.message))

    def spin(self, seconds):
        self.t.spin_until(lambda: False, seconds)

    def publish_target(self, p, o):
        from vsa_cubebot_control.transport.messages import Header, PoseStamped
        msg = PoseStamped(header=Header(frame_id='base_link'))
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = map(float, p)
        msg.pose.orientation = o
        self.target.publish(msg)


#: the splits of the servo loop (servo backend, sim backend): all rclpy, and both mixed ones
SPLITS = [('ros', 'ros'), ('ros', 'dds'), ('dds', 'ros')]


@pytest.fixture
def loop_starter():
    """Starts a split's sim and servo processes on a fresh domain (one split at a time: a split started
    ahead, to hide its start-up, ran its 1 kHz sim loop beside the test before it, for its whole length,
    two loops on a 2-core machine); kills what the test did not stop."""
    started = []

    def start(split):
        domain = fresh_domain()
        started.append((domain, spawn(SIM, split[1], domain), spawn(SERVO, split[0], domain)))
        return started[-1]
    yield start
    for _domain_, sim, servo in started:   # a test stops its own; these are the ones it did not
        for p in (servo, sim):
            if p.poll() is None:
                p.kill()
                p.communicate()


@pytest.mark.slow
@pytest.mark.timeout(600)
@pytest.mark.parametrize('servo_backend, sim_backend', SPLITS)
def test_servo_loop_closes(loop_starter, servo_backend, sim_backend):
    domain, sim, servo = loop_starter((servo_backend, sim_backend))
    probe = LoopProbe(servo_backend, domain)
    try:
        running = probe.t.spin_until(lambda: len(probe.poses) > 20 and len(probe.commands) > 200
                                     or sim.poll() is not None or servo.poll() is not None, 90)
        assert running and sim.poll() is None and servo.poll() is None, (
            len(probe.poses), len(probe.commands), [(p.poll(), p.stderr.read()[-3000:] if p.poll() is not None else '')
                                                    for p in (sim, servo)])
        p0, o0 = probe.poses[-1]
        step = np.array([0.0, 0.0, 0.025])                        # the NIST paper's 0.025 m z step
        n0 = len(probe.commands)
        probe.publish_target(p0 + step, o0)
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and (probe.poses[-1][0] - p0) @ step / (step @ step) < 0.8:
            probe.spin(0.2)
        moved = (probe.poses[-1][0] - p0) @ step / (step @ step)
        assert moved > 0.8, moved
        probe.spin(1.0)     # more commands to check (the in-process observer takes a fraction of them)
        taus = np.array(probe.commands[n0:])
        assert taus.shape[0] >= 5 and taus.shape[1] == 7
        assert np.all(np.isfinite(taus)) and np.all(np.abs(taus) <= LIMIT + 1e-9)
        # the servo's own report: servo mode (on a loaded 2-core machine an rclpy loop stalls past the 0.5 s
        # stale timeout now and then, and the servo reports fallback until the next joint state: wait for it)
        assert probe.t.spin_until(lambda: probe.modes and probe.modes[-1] == 'servo', 20), (
            probe.modes[-5:], probe.reasons[-3:])
    finally:
        probe.t.shutdown()
        results = []
        for p in (servo, sim):          # both, even when the first does not stop
            try:
                results.append(stop(p, signal.SIGINT, timeout=30))
            except AssertionError as exc:
                results.append((None, '', str(exc)))
    for (code, _out, err), name in zip(results, ('servo', 'sim')):
        assert code == 0, f'{name}: {err[-2000:]}'
        assert 'Traceback' not in err, err[-2000:]


@pytest.mark.slow
@pytest.mark.timeout(1800)   # the demos (module fixture) when this runs alone
def test_replay_on_rclpy_republishes_a_dds_bag_unchanged(dds_demo):
    """`vsa-cubebot replay --transport ros` of a bag the dds graph recorded: an rclpy subscriber
    gets every pen tip, the same values in the same order (the recorder ran on rclpy in the demo test)."""
    from vsa_cubebot_control.bags import extract
    from vsa_cubebot_control.bags.reader import BagReader
    from vsa_cubebot_control.transport import QoS, create_transport
    from vsa_cubebot_control.transport.messages import PointStamped
    bag = next(t['bag'] for t in dds_demo['trials'] if t['name'] == 'optimal')
    want = extract.stamped_floats([m.data for m in BagReader(bag).messages(topics=['/vsa_cube_sim/pen_tip'])], 3)
    domain = fresh_domain()
    probe = create_transport('replay_probe', backend='ros', domain_id=domain)
    got = []
    probe.create_subscription(PointStamped, '/vsa_cube_sim/pen_tip', lambda m: got.append(
        [m.point.x, m.point.y, m.point.z]), QoS('reliable', 'volatile', 'keep_last', 1000))
    replay = subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'replay', bag, '--transport', 'ros',
                               '--topics', '/vsa_cube_sim/pen_tip', '--delay', '2', '--quiet'],
                              env=ros2_env(domain), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert probe.spin_until(lambda: len(got) >= len(want) or replay.poll() is not None and not got, 300)
        probe.spin_until(lambda: replay.poll() is not None, 60)
    finally:
        probe.shutdown()
        code, out, err = stop(replay, timeout=30)
    assert code == 0, err[-2000:]
    assert np.array_equal(np.array(got), want), (len(got), len(want))
