"""One parameter table per node (issue 15 item 4): every node of nodes/ declares from its table
only, msg_docs/parameters/ is generated from the tables (a page that disagrees fails here), the
config files agree with the tables, and each node declares exactly its table (dds, in this process;
the same on rclpy: test_params_ros2.py)."""

import dataclasses
import importlib
import inspect
import math
import sys
from pathlib import Path

import pytest

from vsa_cubebot_control.config_files import load_parameters, share_file
from vsa_cubebot_control.parameter_table import Param, markdown_page
from proc_util import fresh_domain

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'tools'))
import gen_param_docs  # noqa: E402

NODES = sorted(p.stem for p in (REPO / 'vsa_cubebot_control' / 'nodes').glob('*.py') if not p.stem.startswith('_'))


def test_every_node_has_a_table_and_a_page():
    assert len(NODES) == 10 and set(gen_param_docs.node_modules()) == set(NODES)
    for node in NODES:
        table = importlib.import_module(f'vsa_cubebot_control.nodes.{node}').PARAMETERS
        assert table and all(isinstance(p, Param) for p in table), node
        assert (REPO / 'msg_docs' / 'parameters' / f'{node}.md').is_file(), node


def test_committed_pages_are_the_generated_ones():
    """Run ``PYTHONPATH=. python tools/gen_param_docs.py`` after changing a table."""
    stale = [str(path.relative_to(REPO)) for path, text in gen_param_docs.generated().items()
             if not path.is_file() or path.read_text(encoding='utf-8') != text]
    assert not stale, f'out of date (run tools/gen_param_docs.py): {stale}'


def test_a_page_that_disagrees_with_its_table_is_caught(monkeypatch):
    """Change one range in the servo's table: its generated page no longer matches the committed one."""
    from vsa_cubebot_control.servo.parameters import PARAMETERS
    page = REPO / 'msg_docs' / 'parameters' / 'cartesian_stiffness_servo.md'
    assert gen_param_docs.generated()[page] == page.read_text()
    changed = dataclasses.replace(PARAMETERS['damping_ratio'], range=(0.0, 2.0))
    monkeypatch.setitem(PARAMETERS._by_name, 'damping_ratio', changed)
    monkeypatch.setattr(PARAMETERS, 'params', tuple(changed if p.name == 'damping_ratio' else p for p in PARAMETERS))
    text = gen_param_docs.generated()[page]
    assert text != page.read_text() and '| `damping_ratio` | double | `0.7071` | (0, 2] |' in text
    assert text == markdown_page('cartesian_stiffness_servo', PARAMETERS,
                                 'vsa_cubebot_control.nodes.cartesian_stiffness_servo.PARAMETERS')


@pytest.mark.parametrize('node', NODES)
def test_nodes_declare_only_from_their_table_and_list_no_read_only_names(node):
    module = importlib.import_module(f'vsa_cubebot_control.nodes.{node}')
    source = inspect.getsource(module)
    assert 'declare_parameter(' not in source, f'{node} declares a parameter outside its table'
    assert 'read at start only' not in source, f'{node} keeps its own read-only wording / list'


def _kind_ok(p, value):
    kind = p.kind
    if kind == 'double':
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if kind == 'integer':
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == 'bool':
        return isinstance(value, bool)
    if kind == 'string':
        return isinstance(value, str)
    return isinstance(value, list)


@pytest.mark.parametrize('file, node', [('circle_drawing.yaml', n) for n in (
    'trajectory_planner', 'stiffness_optimizer', 'preset_lookup', 'module_bridge', 'vsa_cube_sim', 'state_publisher',
    'drawing_markers')] + [('cartesian_stiffness_servo.yaml', 'cartesian_stiffness_servo'),
                           ('torque_arm_sim.yaml', 'torque_arm_sim')])
def test_config_files_name_table_entries_of_the_right_type_and_range(file, node):
    table = importlib.import_module(f'vsa_cubebot_control.nodes.{node}').PARAMETERS
    values = load_parameters(share_file(f'config/{file}'), node)
    by_name = {p.name: p for p in table}
    assert values and set(values) <= set(by_name), set(values) - set(by_name)
    for name, value in values.items():
        p = by_name[name]
        assert _kind_ok(p, value), (name, value, p.kind)
        if p.descriptor_range is not None:
            assert p.in_range(value), (name, value, p.interval)
        elif p.range is not None and isinstance(value, list):
            assert all(p.in_range(v) for v in value), (name, value, p.interval)


def test_torque_arm_sim_yaml_defaults_are_the_table_s():
    from vsa_cubebot_control.nodes.torque_arm_sim import PARAMETERS
    values = load_parameters(share_file('config/torque_arm_sim.yaml'), 'torque_arm_sim')
    for p in PARAMETERS:
        if not p.default_from and p.name in values:
            assert values[p.name] == p.default, p.name


def test_world_file_is_the_world_table():
    """config/vsa_cube_sim.yaml holds exactly the world keys, with the table's defaults; the link
    inertia moved to the arm config and a world file still carrying it is refused with the reason."""
    from vsa_cubebot_control.errors import ConfigError
    from vsa_cubebot_control.sim.world import CONFIG_FILE, NODE_NAME, WORLD_PARAMETERS, world_config_from_parameters
    values = load_parameters(share_file(CONFIG_FILE), NODE_NAME)
    assert set(values) == {p.name for p in WORLD_PARAMETERS}
    for p in WORLD_PARAMETERS:
        assert values[p.name] == p.default, p.name
    with pytest.raises(ConfigError, match='arm.links.mass_kg'):
        world_config_from_parameters(dict(values, **{'links.mass_kg': [0.2] * 4}), 'old.yaml')
    with pytest.raises(ConfigError, match=r'"contact.barrier_distance_mm" = 0.0 outside \(0, 1e\+06\] mm'):
        world_config_from_parameters(dict(values, **{'contact.barrier_distance_mm': 0.0}), 'x.yaml')


@pytest.fixture(scope='module')
def dds_domain():
    return fresh_domain()


@pytest.mark.parametrize('node, args', [
    ('torque_arm_sim', []), ('vsa_cube_sim', []), ('state_publisher', ['urdf_file:=config/urdf/k1607.urdf']),
    ('drawing_markers', []), ('servo_markers', []), ('module_bridge', []), ('trajectory_planner', []),
    ('stiffness_optimizer', []), ('preset_lookup', [])])
def test_each_node_declares_its_table(node, args, dds_domain):
    """Built in this process on the dds transport: the declared names, types, descriptions, read-only
    flags and descriptor ranges are the table's (cartesian_stiffness_servo: test_params_servo.py)."""
    from vsa_cubebot_control.transport import create_transport
    module = importlib.import_module(f'vsa_cubebot_control.nodes.{node}')
    cls = next(obj for obj in vars(module).values() if inspect.isclass(obj) and obj.__module__ == module.__name__
               and 'transport' in inspect.signature(obj).parameters)
    tr = create_transport(node, backend='dds', domain_id=dds_domain, parameter_overrides=args)
    try:
        cls(tr)
        declared = set(tr.parameters.names()) - {'use_sim_time'}
        expected = {p.name for p in module.PARAMETERS}
        assert declared == expected, declared ^ expected   # torque_arm_sim: the K-1607 plant has its friction_*
        for p in module.PARAMETERS:
            d = tr.parameters.descriptor(p.name)
            assert (d.type, d.read_only, d.description, d.range) == \
                (p.kind, p.read_only, p.full_description, p.descriptor_range), p.name
    finally:
        tr.shutdown()


def test_an_open_range_end_is_refused_with_the_tables_reason(dds_domain):
    """torque_arm_sim's command_timeout is (0, inf]: the inclusive descriptor lets 0 through, the
    table's guard refuses it, naming the range; at start the same value makes the node exit with it."""
    from vsa_cubebot_control.errors import InputError
    from vsa_cubebot_control.nodes.torque_arm_sim import TorqueArmSimNode
    from vsa_cubebot_control.transport import create_transport
    tr = create_transport('torque_arm_sim', backend='dds', domain_id=dds_domain)
    try:
        node = TorqueArmSimNode(tr)
        r = tr.set_parameters({'command_timeout': 0.0})
        assert not r.successful and r.reason == 'command_timeout: got 0.0, expected a number in (0, inf] (s)'
        assert tr.set_parameters({'command_timeout': math.inf}).successful and node.command_timeout == math.inf
        r = tr.set_parameters({'physics_rate_hz': 2000.0})
        assert not r.successful and 'read at start only' in r.reason
    finally:
        tr.shutdown()
    tr = create_transport('torque_arm_sim', backend='dds', domain_id=dds_domain,
                          parameter_overrides=['diagnostics_rate_hz:=0.0'])
    try:
        with pytest.raises(InputError, match=r'diagnostics_rate_hz: got 0.0, expected a number in \(0, 1000\] \(Hz\)'):
            TorqueArmSimNode(tr)
    finally:
        tr.shutdown()


def test_link_inertia_has_one_home_read_by_sim_and_bridge(tmp_path, dds_domain):
    """Issue 12 item 7: the link masses live in the arm config; a changed arm config changes what the
    simulator builds and what the module bridge compensates (real modules too), the world file has none."""
    import yaml

    from vsa_cubebot_control.nodes.module_bridge import ModuleBridge
    from vsa_cubebot_control.nodes.vsa_cube_sim import build_simulator
    from vsa_cubebot_control.transport import create_transport
    text = share_file('config/vsa_cubebot_arm.yaml').read_text()
    doc = yaml.safe_load(text)
    masses = [2 * m for m in doc['/**']['ros__parameters']['arm']['links']['mass_kg']]
    doc['/**']['ros__parameters']['arm']['links']['mass_kg'] = masses
    arm = tmp_path / 'heavy_arm.yaml'
    arm.write_text(yaml.safe_dump(doc))
    tr = create_transport('module_bridge', backend='dds', domain_id=dds_domain,
                          parameter_overrides=[f'arm_config:={arm}'])
    try:
        assert list(ModuleBridge(tr)._load_gravity()[1].masses) == masses
    finally:
        tr.shutdown()
    # the same model in serial mode: loading it does not look at the mode
    assert 'mode' not in inspect.getsource(ModuleBridge._load_gravity)
    tr = create_transport('vsa_cube_sim', backend='dds', domain_id=dds_domain, parameter_overrides=[f'arm_config:={arm}'])
    try:
        sim, _plane, _world = build_simulator(tr)
        built = [sim.model.inertias[j].mass for j in range(1, sim.model.njoints)]
        assert built[:4] == pytest.approx(masses), built
    finally:
        tr.shutdown()


def test_module_bridge_t_means_time_only():
    """Issue 12 item 7: the transport is ``self.transport``; ``t`` is a time (or times) where it appears."""
    from vsa_cubebot_control.nodes import _module_drivers, module_bridge
    for module in (module_bridge, _module_drivers):
        source = inspect.getsource(module)
        assert 'self.t.' not in source and 'self.t =' not in source and 'bridge.t\n' not in source, module.__name__
