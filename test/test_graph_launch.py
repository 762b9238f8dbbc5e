"""`vsa-cubebot launch circle_drawing` (real processes, dds) and the ROS 2 launch file."""

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from proc_util import REPO, fresh_domain, make_env, read_until, setup_py_nodes
from ros2_util import requires_ros2

pytestmark = pytest.mark.integration

DOMAIN = fresh_domain()


def launch(env, *extra):
    return subprocess.Popen([sys.executable, '-m', 'vsa_cubebot_control.cli', 'launch', 'circle_drawing', *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def children(pid):
    """(pid, cmdline) of the direct children of ``pid``."""
    out = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            ppid = int(stat.rsplit(')', 1)[1].split()[1])
            if ppid == pid:
                out.append((int(entry.name), (entry / 'cmdline').read_bytes().replace(b'\0', b' ').decode()))
        except (OSError, ValueError, IndexError):
            continue
    return out


def wait_for(proc, text, timeout=60):
    return read_until(proc.stdout, text, timeout)


@pytest.mark.slow
def test_launch_starts_every_node_and_stops_cleanly_on_sigint():
    env = make_env(DOMAIN)
    proc = launch(env)
    try:
        wait_for(proc, 'all 7 nodes ready')
        kids = children(proc.pid)
        names = sorted(c.split('vsa_cubebot_control.nodes.')[1].split()[0] for _, c in kids if 'nodes.' in c)
        assert names == ['drawing_markers', 'module_bridge', 'preset_lookup', 'state_publisher',
                         'stiffness_optimizer', 'trajectory_planner', 'vsa_cube_sim']
        rates, stamp_dt, contact = _graph_rates(DOMAIN)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err[-3000:]
    assert 'stopped (' in out and 'Traceback' not in out + err
    for pid, _ in kids:
        assert not Path(f'/proc/{pid}').exists() or 'Z' in Path(f'/proc/{pid}/stat').read_text().split()[2]
    # the launched graph really runs: the bridge commands and the simulator publishes at its
    # 200 Hz (sim-time stamps 5 ms apart; wall rate at least half of it on a shared machine), and
    # at the configured reference height the optimised arm keeps the pen on the paper
    assert min(rates.values()) > 100.0, rates
    assert stamp_dt == pytest.approx(0.005, abs=1e-6)
    assert contact > 0.9


def _graph_rates(domain, seconds=2.0):
    """Wall-clock rate (Hz) of the graph's streams, median pen-tip stamp step (s), contact share."""
    import numpy as np
    from graph_util import Probe
    from vsa_cubebot_control.transport import QoS
    from vsa_cubebot_control.transport.messages import Bool, JointState, JointTrajectory, PointStamped, WrenchStamped
    probe = Probe(domain)
    try:
        streams = {'/vsa_cube_sim/pen_tip': PointStamped, '/vsa_cube_sim/contact_wrench': WrenchStamped,
                   '/vsa_cube_sim/in_contact': Bool, '/vsa_cube_sim/measurements': JointState,
                   '/joint_states': JointState}
        for topic, kind in streams.items():
            probe.listen(kind, topic, QoS.STREAM)
        probe.listen(JointTrajectory, '/vsa_cubes/command', QoS.COMMAND)
        assert probe.wait(lambda: all(probe.count(t) for t in probe.msgs), 20), {t: probe.count(t) for t in probe.msgs}
        for msgs in probe.msgs.values():
            msgs.clear()
        t0 = time.monotonic()
        probe.wait(lambda: False, seconds)
        dt = time.monotonic() - t0
        rates = {t: len(m) / dt for t, m in probe.msgs.items()}
        stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in probe.msgs['/vsa_cube_sim/pen_tip']]
        contact = float(np.mean([m.data for m in probe.msgs['/vsa_cube_sim/in_contact']]))
        return rates, float(np.median(np.diff(stamps))), contact
    finally:
        probe.close()


@pytest.mark.slow
def test_launch_exits_nonzero_naming_a_node_that_dies():
    env = make_env(DOMAIN + 1 if DOMAIN < 200 else DOMAIN - 1)
    proc = launch(env)
    try:
        wait_for(proc, 'all 7 nodes ready')
        victim = next(pid for pid, c in children(proc.pid) if 'nodes.preset_lookup' in c)
        os.kill(victim, signal.SIGKILL)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1
    assert 'node preset_lookup died (exit status -9)' in err
    assert 'started on the dds transport' in err  # its last log lines are shown
    assert not any(children(proc.pid))


def test_launch_reports_a_node_that_cannot_start(run_cli):
    r = run_cli('launch', 'circle_drawing', '--quiet', '-p', 'module_bridge:modules:=bogus',
                env={'ROS_DOMAIN_ID': str(DOMAIN)}, timeout=90)
    assert r.returncode == 1
    assert 'node module_bridge died (exit status 2)' in r.stderr and 'bogus' in r.stderr


@pytest.mark.parametrize('args, word', [(['--port', '/dev/ttyUSB0'], '--port'), (['--duration', 'nan'], '--duration'),
                                        (['-p', 'nobody:x:=1'], '-p node'), (['-p', 'module_bridge:rate_hz'], 'NODE:NAME')])
def test_launch_bad_arguments_exit_2_before_starting_nodes(run_cli, args, word):
    r = run_cli('launch', 'circle_drawing', '--quiet', *args, env={'ROS_DOMAIN_ID': str(DOMAIN)}, timeout=60)
    assert r.returncode == 2 and word in r.stderr and 'Traceback' not in r.stderr, r.stderr[-2000:]
    assert 'starting' not in r.stdout


LAUNCH_FILE = REPO / 'launch' / 'circle_drawing.launch.py'
GRAPH_NODES = ('trajectory_planner', 'stiffness_optimizer', 'preset_lookup', 'module_bridge', 'vsa_cube_sim',
               'state_publisher', 'drawing_markers')


class _Rec:
    """Stand-in for a launch / launch_ros class: remembers its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def _stub_launch_modules(monkeypatch):
    """Minimal launch, launch_ros and ament_index_python modules, so that the launch file can run
    here (no ROS 2): generate_launch_description() then returns the recorded actions."""
    import types
    kinds = {}
    for qualified, names in {
            'launch': ('LaunchDescription',),
            'launch.actions': ('DeclareLaunchArgument',),
            'launch.conditions': ('IfCondition',),
            'launch.substitutions': ('LaunchConfiguration', 'EqualsSubstitution'),
            'launch_ros': (),
            'launch_ros.actions': ('Node',),
            'launch_ros.parameter_descriptions': ('ParameterValue',),
            'ament_index_python': (),
            'ament_index_python.packages': ()}.items():
        module = types.ModuleType(qualified)
        for name in names:
            kinds[name] = type(name, (_Rec,), {})
            setattr(module, name, kinds[name])
        monkeypatch.setitem(sys.modules, qualified, module)
    shares = []

    def share(pkg):
        shares.append(pkg)
        return str(REPO)
    sys.modules['ament_index_python.packages'].get_package_share_directory = share
    return kinds, shares


def test_ros2_launch_file_runs_and_names_only_real_executables_files_and_parameters(monkeypatch):
    """What can be checked without ROS 2: the launch file is valid Python defining
    generate_launch_description(); run against stand-ins of launch / launch_ros it starts exactly
    the graph nodes, each an executable setup.py declares, with parameter files that exist
    and hold a section for that node, and parameters that the node really declares."""
    import importlib.util
    from vsa_cubebot_control.config_files import load_parameters
    tree = ast.parse(LAUNCH_FILE.read_text())
    assert any(isinstance(n, ast.FunctionDef) and n.name == 'generate_launch_description' for n in tree.body)
    kinds, shares = _stub_launch_modules(monkeypatch)
    spec = importlib.util.spec_from_file_location('circle_drawing_launch_stubbed', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    assert isinstance(ld, kinds['LaunchDescription']) and shares and set(shares) == {'vsa_cubebot_control'}
    entities = ld.args[0]
    arguments = {e.args[0]: e.kwargs.get('default_value') for e in entities
                 if isinstance(e, kinds['DeclareLaunchArgument'])}
    nodes = [e for e in entities if isinstance(e, kinds['Node'])]
    assert len(arguments) + len(nodes) == len(entities)
    assert sorted(n.kwargs['executable'] for n in nodes) == sorted(GRAPH_NODES)
    assert {n.kwargs['executable'] for n in nodes} <= setup_py_nodes()
    for n in nodes:
        exe = n.kwargs['executable']
        assert n.kwargs['package'] == 'vsa_cubebot_control'
        assert n.kwargs.get('name', exe) == exe  # the YAML sections are keyed by these names
        files = [p for p in n.kwargs['parameters'] if isinstance(p, str)]
        assert files, exe
        sections = []
        for f in files:
            assert Path(f).is_file(), f
            assert Path(f).resolve().parent == (REPO / 'config').resolve(), f  # installed from config/
            sections.append(load_parameters(Path(f), exe))
        assert any(sections), f'{exe}: no section for it in {files}'
        for d in (p for p in n.kwargs['parameters'] if isinstance(p, dict)):
            for key, value in d.items():
                assert isinstance(value, kinds['ParameterValue']), key
                config = value.args[0]
                assert isinstance(config, kinds['LaunchConfiguration']) and config.args[0] in arguments, key
    sim = next(n for n in nodes if n.kwargs['executable'] == 'vsa_cube_sim')
    cond = sim.kwargs['condition']
    assert isinstance(cond, kinds['IfCondition'])           # (the deprecated LaunchConfigurationEquals is gone)
    (equals,) = cond.args
    assert isinstance(equals, kinds['EqualsSubstitution']) and equals.args[1] == 'sim'
    assert isinstance(equals.args[0], kinds['LaunchConfiguration']) and equals.args[0].args == ('modules',)
    assert arguments['modules'] == 'sim'  # the simulated modules by default


@pytest.mark.parametrize('exe', GRAPH_NODES)
def test_every_parameter_the_launch_passes_is_declared_by_its_node(monkeypatch, exe):
    """No parameter of config/*.yaml or of the launch file is silently ignored: build the node on
    the dds backend with exactly what the launch file gives it and ask its parameter store."""
    import importlib
    from vsa_cubebot_control.transport import create_transport
    kinds, _ = _stub_launch_modules(monkeypatch)
    import importlib.util
    spec = importlib.util.spec_from_file_location('circle_drawing_launch_stubbed', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    arguments = {e.args[0]: e.kwargs.get('default_value') for e in ld.args[0]
                 if isinstance(e, kinds['DeclareLaunchArgument'])}
    node = next(e for e in ld.args[0] if isinstance(e, kinds['Node']) and e.kwargs['executable'] == exe)
    files = [p for p in node.kwargs['parameters'] if isinstance(p, str)]
    expected, overrides = {}, []
    for d in (p for p in node.kwargs['parameters'] if isinstance(p, dict)):
        for key, value in d.items():
            text = arguments[value.args[0].args[0]]
            kind = value.kwargs.get('value_type', str)
            expected[key] = (text.lower() == 'true') if kind is bool else kind(text)
            overrides.append(f"{key}:={text or repr('')}")  # as `ros2 run ... -p key:=value`
    node_class = {'trajectory_planner': 'TrajectoryPlanner', 'stiffness_optimizer': 'StiffnessOptimizer',
                  'preset_lookup': 'PresetLookupNode', 'module_bridge': 'ModuleBridge',
                  'vsa_cube_sim': 'VsaCubeSim', 'state_publisher': 'StatePublisher',
                  'drawing_markers': 'DrawingMarkers'}[exe]
    mod = importlib.import_module(f'vsa_cubebot_control.nodes.{exe}')
    t = create_transport(exe, backend='dds', domain_id=DOMAIN, params_files=files, parameter_overrides=overrides)
    try:
        instance = getattr(mod, node_class)(t)
        assert t.parameters.undeclared_overrides() == [], exe
        for key, value in expected.items():
            assert t.get_parameter(key) == value, key
        if hasattr(instance, 'close'):
            instance.close()
    finally:
        t.shutdown()


@requires_ros2
def test_ros2_launch_file_builds_with_the_real_launch_ros_without_warnings(monkeypatch):
    """The real launch / launch_ros build the description, with no warning (the deprecated
    LaunchConfigurationEquals warned); `ros2 launch` of the installed package: test_ros2_packaging.py."""
    import importlib.util
    import warnings
    import ament_index_python.packages as aip
    from launch import LaunchDescription
    from launch_ros.actions import Node
    monkeypatch.setattr(aip, 'get_package_share_directory', lambda _pkg: str(REPO))
    spec = importlib.util.spec_from_file_location('circle_drawing_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        spec.loader.exec_module(module)
        ld = module.generate_launch_description()
    assert isinstance(ld, LaunchDescription)
    nodes = [e for e in ld.entities if isinstance(e, Node)]
    assert sorted(n.node_executable for n in nodes) == sorted(GRAPH_NODES)
