"""The agreed architecture: math cores never reach middleware, nodes hold no algorithm."""

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / 'vsa_cubebot_control'
CORES = ('arm', 'stiffness', 'vsa', 'servo', 'sim')
FORBIDDEN_IN_CORES = ('rclpy', 'cyclonedds', 'vsa_cubebot_control.transport', 'vsa_cubebot_control.nodes',
                      'vsa_cubebot_control.bags', 'vsa_cubebot_control.commands', 'mcap', 'serial')


def _import_targets(path: Path):
    """(module, imported names) of every import in ``path``; relative imports resolved."""
    tree = ast.parse(path.read_text(), str(path))
    package = '.'.join(path.relative_to(PKG.parent).with_suffix('').parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name, []
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ''
            yield module, [alias.name for alias in node.names]


def _imports(path: Path):
    for module, _ in _import_targets(path):
        yield module


@pytest.mark.parametrize('core', CORES)
def test_cores_free_of_middleware(core):
    offenders = []
    for path in sorted((PKG / core).rglob('*.py')):
        for name in _imports(path):
            # pyserial is allowed only in the serial bus module of vsa/
            if core == 'vsa' and name == 'serial' and path.name == 'bus.py':
                continue
            if any(name == f or name.startswith(f + '.') for f in FORBIDDEN_IN_CORES):
                offenders.append(f'{path.relative_to(PKG)} imports {name}')
    assert not offenders, offenders


@pytest.mark.parametrize('core', CORES)
def test_cores_do_not_print(core):
    offenders = []
    for path in sorted((PKG / core).rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'print':
                offenders.append(f'{path.relative_to(PKG)}:{node.lineno}')
    assert not offenders, offenders


def test_package_files_present():
    root = PKG.parent
    for rel in ('package.xml', 'setup.py', 'setup.cfg', 'resource/vsa_cubebot_control', 'Makefile',
                '.ci/run', 'README.md'):
        assert (root / rel).is_file(), rel
    assert 'make test' in (root / '.ci/run').read_text()
    xml = (root / 'package.xml').read_text()
    assert '<build_type>ament_python</build_type>' in xml and 'format="3"' in xml
    cfg = (root / 'setup.cfg').read_text()
    assert 'script_dir=$base/lib/vsa_cubebot_control' in cfg
    assert 'install_scripts=$base/lib/vsa_cubebot_control' in cfg


def test_nodes_do_not_import_experiments():
    """Nodes wire cores to topics; experiments sit above them, never below."""
    offenders = []
    for path in sorted((PKG / 'nodes').rglob('*.py')):
        for name in _imports(path):
            if name == 'vsa_cubebot_control.experiments' or name.startswith('vsa_cubebot_control.experiments.'):
                offenders.append(f'{path.relative_to(PKG)} imports {name}')
    assert not offenders, offenders


def _imported_names(path: Path):
    """Like :func:`_imports`, but ``from a import b`` gives ``a.b`` (the module or the name)."""
    for module, names in _import_targets(path):
        yield from ([f'{module}.{name}' for name in names] if names else [module])


def _package_imports(room: str):
    """(file relative to the package, imported module or name) for every package import in ``room``."""
    for path in sorted((PKG / room).rglob('*.py')):
        for name in _imported_names(path):
            if name.startswith('vsa_cubebot_control.'):
                yield str(path.relative_to(PKG)), name


def _room(name: str) -> str:
    parts = name.split('.')
    return parts[1] if len(parts) > 1 else ''


#: What bags/ (a generic rosbag2/MCAP library) may use of the package: errors, the message
#: mirrors and QoS of transport/ (to encode, decode and subscribe), the package version, and the
#: one atomic-write helper (output_files, for export's CSV files).
BAGS_MAY_USE = {'__version__', 'errors', 'bags', 'transport', 'output_files'}


def test_bags_is_a_generic_library():
    """bags/ knows no node, core, metric, analysis or experiment, and no topic of this package."""
    offenders = [f'{f} imports {n}' for f, n in _package_imports('bags') if _room(n) not in BAGS_MAY_USE]
    assert not offenders, offenders
    topics = []
    for path in sorted((PKG / 'bags').rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and any(
                    node.value.startswith(p) for p in ('/vsa_cube', '/circle/', '/cartesian_stiffness_servo',
                                                       '/ft_sensor', '/joint_states')):
                topics.append(f'{path.relative_to(PKG)}:{node.lineno} {node.value}')
    assert not topics, topics


def test_metrics_are_pure():
    """metrics/ uses numpy, the package's exception types and rotations only: no middleware, no node."""
    offenders = [f'{f} imports {n}' for f, n in _package_imports('metrics')
                 if _room(n) not in ('errors', 'metrics', 'rotations')]
    for path in sorted((PKG / 'metrics').rglob('*.py')):
        for name in _imports(path):
            if any(name == f or name.startswith(f + '.') for f in ('rclpy', 'cyclonedds', 'mcap', 'matplotlib')):
                offenders.append(f'{path.relative_to(PKG)} imports {name}')
    assert not offenders, offenders


def test_analysis_sits_on_bags_and_metrics():
    """analysis/ reads bags (bags/), decodes messages (transport.messages), measures (metrics/), plots."""
    allowed = {'errors', 'bags', 'metrics', 'analysis', 'transport', 'plotting'}
    offenders = [f'{f} imports {n}' for f, n in _package_imports('analysis') if _room(n) not in allowed]
    offenders += [f'{f} imports {n}' for f, n in _package_imports('analysis')
                  if _room(n) == 'transport' and n != 'vsa_cubebot_control.transport.messages']
    assert not offenders, offenders


def test_only_commands_and_bench_import_experiments():
    """experiments/ is the top floor: commands/ and bench/ use it, nothing below does."""
    offenders = []
    for path in sorted(PKG.rglob('*.py')):
        rel = path.relative_to(PKG)
        if rel.parts[0] in ('experiments', 'commands'):
            continue
        for name in _imports(path):
            if _room(name) == 'experiments' and name.startswith('vsa_cubebot_control.'):
                offenders.append(f'{rel} imports {name}')
    for folder in ('launch', 'tools'):
        for path in sorted((PKG.parent / folder).rglob('*.py')):
            offenders += [f'{folder}/{path.name} imports {n}' for n in _imports(path)
                          if n.startswith('vsa_cubebot_control.experiments')]
    assert not offenders, offenders


def _calls(path: Path, attribute: str):
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == attribute:
            yield node.lineno


def _project_files():
    root = PKG.parent
    for folder in ('vsa_cubebot_control', 'bench', 'tools'):
        yield from sorted((root / folder).rglob('*.py'))


def test_one_atomic_write_helper_and_one_matplotlib_setup():
    """Temp-file-and-rename lives in output_files.py (bags/writer.py renames its own .part file,
    vsa/emulator.py its pty link); the Agg backend is chosen in plotting.py only."""
    own_rename = {'output_files.py', 'writer.py', 'emulator.py'}
    offenders = []
    for path in _project_files():
        rel = path.relative_to(PKG.parent)
        if path.name not in own_rename:
            offenders += [f'{rel}:{line} mkstemp' for line in _calls(path, 'mkstemp')]
            offenders += [f'{rel}:{line} os.replace' for line in _calls(path, 'replace')
                          if 'os.replace(' in path.read_text().splitlines()[line - 1]]
        if path.name != 'plotting.py':
            offenders += [f'{rel}:{line} matplotlib.use' for line in _calls(path, 'use')
                          if 'matplotlib.use' in path.read_text().splitlines()[line - 1]]
    assert not offenders, offenders


def test_quaternions_are_written_once():
    """Quaternion conversions live in rotations.py (on Pinocchio); no other module defines one.
    (servo/pose_error.pose_error_quaternion is the paper's literal error formula, built from them.)"""
    offenders = []
    for path in sorted(PKG.rglob('*.py')):
        if path.name == 'rotations.py':
            continue
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.FunctionDef) and 'quat' in node.name.lower() \
                    and node.name != 'pose_error_quaternion':
                offenders.append(f'{path.relative_to(PKG)}:{node.lineno} {node.name}')
    assert not offenders, offenders


def test_node_helpers_are_named_by_what_they_hold():
    """Each nodes/_*.py helper holds one kind of thing; no helper defines a name another defines."""
    defined = {}
    for path in sorted((PKG / 'nodes').glob('_*.py')):
        if path.name == '__init__.py':
            continue
        for node in ast.parse(path.read_text()).body:
            names = [node.name] if isinstance(node, (ast.FunctionDef, ast.ClassDef)) else \
                [t.id for t in getattr(node, 'targets', []) if isinstance(t, ast.Name)]
            for name in names:
                if not name.startswith('__'):
                    defined.setdefault(name, []).append(path.name)
    twice = {name: files for name, files in defined.items() if len(files) > 1}
    assert not twice, twice


def test_private_cyclonedds_internals_only_in_dds_backend_and_pinned():
    """``cyclonedds._clayer`` and ``Entity._ref`` are used in transport/dds_backend.py only, which
    says why; requirements.txt pins cyclonedds to the release they were checked with."""
    offenders = []
    for path in _project_files():
        if path.name == 'dds_backend.py':
            continue
        text = path.read_text()
        if '_clayer' in text or '.writer._ref' in text or '.reader._ref' in text:
            offenders.append(str(path.relative_to(PKG.parent)))
    assert not offenders, offenders
    backend = (PKG / 'transport' / 'dds_backend.py').read_text()
    assert 'Private cyclonedds internals' in backend and '11.0.1' in backend
    line = next(l for l in (PKG.parent / 'requirements.txt').read_text().splitlines() if l.startswith('cyclonedds'))
    assert '<' in line.split('#')[0] and '11.0.1' in line, line
    from importlib.metadata import version
    assert version('cyclonedds').startswith('11.0.'), version('cyclonedds')


def test_test_only_requirements_stay_out_of_the_runtime():
    """mcap-ros2-support and rosbags check our bags in the tests; the package never imports them."""
    runtime = (PKG.parent / 'requirements.txt').read_text()
    assert 'mcap-ros2-support' not in runtime and 'rosbags' not in runtime
    tests = (PKG.parent / 'requirements-test.txt').read_text()
    assert 'mcap-ros2-support' in tests and 'rosbags' in tests
    offenders = [f'{p.relative_to(PKG)} imports {n}' for p in sorted(PKG.rglob('*.py')) for n in _imports(p)
                 if n.split('.')[0] in ('mcap_ros2', 'rosbags')]
    assert not offenders, offenders


#: Deferred package imports not yet explained in place (none: the bags split explained its own).
DEFERRED_ELSEWHERE: set = set()


def test_deferred_package_imports_say_why():
    """A package import inside a function (outside commands/, whose modules load on demand) hides an
    arrow; one is kept only where start-up time or an optional dependency needs it, and a comment
    saying so stands on its line or the line before."""
    offenders = []
    for path in sorted(PKG.rglob('*.py')):
        rel = str(path.relative_to(PKG))
        if rel.startswith('commands/') or rel in DEFERRED_ELSEWHERE:
            continue
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse('\n'.join(lines))):
            if not isinstance(node, ast.FunctionDef):
                continue
            for sub in ast.walk(node):
                internal = isinstance(sub, ast.ImportFrom) and (
                    sub.level > 0 or (sub.module or '').startswith('vsa_cubebot_control'))
                if internal and not any('#' in lines[k] for k in (sub.lineno - 1, sub.lineno - 2)):
                    offenders.append(f'{rel}:{sub.lineno} {lines[sub.lineno - 1].strip()}')
    assert not offenders, offenders


def test_viz_reads_bags_and_urdfs_only_no_middleware():
    """viz/ (URDF trees, marker geometry, rendering from bags) uses the message mirrors to decode
    bag bytes, never a transport, a node or a DDS / ROS library."""
    allowed = ('vsa_cubebot_control.transport.messages',)
    banned = ('rclpy', 'cyclonedds', 'vsa_cubebot_control.transport', 'vsa_cubebot_control.nodes',
              'vsa_cubebot_control.commands', 'vsa_cubebot_control.experiments')
    offenders = []
    for path in sorted((PKG / 'viz').rglob('*.py')):
        for name in _imports(path):
            if name in allowed or any(name == a or name.startswith(a + '.') for a in allowed):
                continue
            if any(name == b or name.startswith(b + '.') for b in banned):
                offenders.append(f'{path.relative_to(PKG)} imports {name}')
    assert not offenders, offenders


def test_parameter_tables_sit_on_the_floor():
    """parameter_table.py (Param, ParameterTable) is on the floor: a core validates from its node's
    table (servo/parameters.py, sim/world.py), so it imports no middleware and of the package only errors."""
    path = PKG / 'parameter_table.py'
    package = [n for n in _imported_names(path) if n.startswith('vsa_cubebot_control.')]
    assert all(_room(n) == 'errors' for n in package), package
    assert not [n for n in _imports(path) if n.split('.')[0] in ('rclpy', 'cyclonedds', 'mcap')]
    for core_table in ('servo/parameters.py', 'sim/world.py'):
        assert 'vsa_cubebot_control.parameter_table' in set(_imports(PKG / core_table)), core_table
