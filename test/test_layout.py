"""The agreed architecture: math cores never reach middleware, nodes hold no algorithm."""

import ast
import io
import re
import tokenize
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parent.parent / 'vsa_cubebot_control'
CORES = ('arm', 'stiffness', 'vsa', 'servo', 'sim')
FORBIDDEN_IN_CORES = ('rclpy', 'cyclonedds', 'vsa_cubebot_control.transport', 'vsa_cubebot_control.nodes',
                      'vsa_cubebot_control.bags', 'vsa_cubebot_control.commands', 'mcap', 'serial')


def _import_targets(path: Path, pkg: Path = PKG, lines: bool = False):
    """(module, imported names) of every import in ``path`` (a file below ``pkg``'s parent);
    relative imports resolved. With ``lines``: (line, module, names)."""
    tree = ast.parse(path.read_text(), str(path))
    package = '.'.join(path.relative_to(pkg.parent).with_suffix('').parts[:-1])
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield (node.lineno, alias.name, []) if lines else (alias.name, [])
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                module = '.'.join(base + ([node.module] if node.module else []))
            else:
                module = node.module or ''
            names = [alias.name for alias in node.names]
            yield (node.lineno, module, names) if lines else (module, names)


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
    """analysis/ reads bags (bags/), decodes messages (transport.messages), measures (metrics/), plots,
    and finds the package's topics by their contract names (topics.py)."""
    allowed = {'errors', 'bags', 'metrics', 'analysis', 'transport', 'plotting', 'topics'}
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


# ---------------------------------------------------------------- who may import whom (one table)

#: Room (folder or floor module of the package) -> the rooms it may import. README's "Layout"
#: table shows the same (test_readme_layout_table_matches). Arrows point down: the math cores use
#: only each other and the floor; bags/ is generic; analysis/ and viz/ read bags; nodes/ wire cores
#: to topics; experiments/ sit on everything but commands/; commands/ may use all.
FLOOR = ('errors', 'config_files', 'rotations', 'output_files', 'plotting', 'topics', 'parameter_table')
MAY_IMPORT = {
    'arm': {'errors'},
    'stiffness': {'errors', 'arm'},
    'vsa': {'errors', 'config_files'},
    'servo': {'errors', 'rotations', 'parameter_table'},
    'sim': {'errors', 'config_files', 'arm', 'servo', 'vsa', 'metrics', 'parameter_table'},
    'metrics': {'errors', 'rotations'},
    'transport': {'errors', 'config_files', 'parameter_table'},
    'bags': {'__init__', 'errors', 'transport', 'output_files'},
    'analysis': {'errors', 'bags', 'metrics', 'transport', 'plotting', 'topics'},
    'viz': {'errors', 'bags', 'transport', 'output_files', 'plotting', 'rotations', 'topics'},
    'nodes': {'__init__', *FLOOR, 'arm', 'stiffness', 'vsa', 'servo', 'sim', 'transport', 'bags', 'viz',
              'design_setup', 'arm_setup'},
    'experiments': {'__init__', *FLOOR, 'arm', 'stiffness', 'vsa', 'servo', 'sim', 'metrics', 'transport', 'bags',
                    'analysis', 'viz', 'design_setup', 'arm_setup', 'urdf_setup', 'launcher'},
    'commands': None,   # anything: one module per sub-command, at the top
    # the floor: shared by the rooms above, importing only what sits below it
    'errors': set(), 'output_files': set(), 'rotations': {'errors'},
    'config_files': {'__init__', 'errors'}, 'plotting': {'output_files'}, 'topics': {'transport'},
    'parameter_table': {'errors'},
    'launcher': {'errors'}, 'ros2_launch': {'__init__'}, 'ros2_control_example': {'config_files', 'errors'},
    'design_setup': {'errors', 'config_files', 'arm', 'stiffness', 'vsa', 'sim'},
    'arm_setup': {'errors', 'config_files', 'servo'},
    'urdf_setup': {'errors', 'config_files', 'design_setup', 'servo', 'sim', 'vsa'},
    'cli': {'__init__', 'errors'},
}


def _module_room(name: str) -> str:
    """The room of an imported ``vsa_cubebot_control[.room[...]]`` name (``__init__`` for the package's own names)."""
    room = _room(name)
    return '__init__' if room in ('', '__version__', 'PACKAGE_NAME') else room


def room_offenders(pkg: Path, table=MAY_IMPORT):
    """``file imports name`` for every package import that the table does not allow (and every
    module of a room the table does not know)."""
    offenders = []
    for path in sorted(pkg.rglob('*.py')):
        rel = path.relative_to(pkg)
        room = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        if room == '__init__':
            continue
        if room not in table:
            offenders.append(f'{rel}: room {room!r} is not in the layout table')
            continue
        allowed = table[room]
        if allowed is None:
            continue
        for line, module, names in _import_targets(path, pkg, lines=True):
            for name in ([f'{module}.{n}' for n in names] if names else [module]):
                if name.split('.')[0] != pkg.name:
                    continue
                target = _module_room(name)
                if target != room and target not in allowed:
                    offenders.append(f'{rel}:{line} imports {name} ({room} may import {sorted(allowed)})')
    return offenders


def test_rooms_import_only_what_the_layout_allows():
    offenders = room_offenders(PKG)
    assert not offenders, offenders


@pytest.mark.parametrize('room, source', [
    ('bags', 'from ..analysis import bag_analysis\n'),            # bags/ stays generic
    ('bags', 'from ..experiments.paper_report import Trial\n'),
    ('metrics', 'from ..nodes import _stamps\n'),                  # metrics are pure
    ('metrics', 'import vsa_cubebot_control.transport.messages\n'),
    ('servo', 'from ..transport import QoS\n'),                   # math cores know no middleware
    ('arm', 'from ..nodes._stamps import time_msg\n'),
    ('nodes', 'from ..experiments import graph_demo\n'),          # only commands/ and bench/ use experiments/
    ('analysis', 'from ..nodes import state_publisher\n'),
    ('newroom', 'x = 1\n'),                                        # every room is in the table
])
def test_the_layout_rule_catches_a_wrong_arrow(tmp_path, room, source):
    """The checker reports a forbidden import, so the rule above can fail."""
    pkg = tmp_path / 'vsa_cubebot_control'
    (pkg / room).mkdir(parents=True)
    (pkg / '__init__.py').write_text('')
    (pkg / room / '__init__.py').write_text('')
    (pkg / room / 'probe.py').write_text(source)
    assert room_offenders(pkg), source


def test_readme_layout_table_matches():
    """README's "Layout" table lists each room with what it may import, the same as MAY_IMPORT."""
    text = (PKG.parent / 'README.md').read_text()
    section = text.split('\n## Layout', 1)[1].split('\n## ', 1)[0]
    rows = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip('|').split('|')]
        if len(cells) == 3 and cells[0].startswith('`') and cells[0].endswith('/`'):
            rows[cells[0].strip('`/')] = cells[2]
    folders = {p.name for p in PKG.iterdir() if p.is_dir() and (p / '__init__.py').is_file()}
    assert set(rows) == folders, (sorted(rows), sorted(folders))
    for room, cell in rows.items():
        allowed = MAY_IMPORT[room]
        if allowed is None:
            assert 'anything' in cell, (room, cell)
            continue
        named = set(re.findall(r'`([a-z_]+)/?`', cell))
        permitted = {r for r in allowed if r != '__init__'} - (set(FLOOR) if 'the floor' in cell else set())
        present = {r for r in permitted if (PKG / r).is_dir() or (PKG / f'{r}.py').is_file()}
        # README names exactly what the table permits (a permitted module may still be on its way)
        assert present <= named <= permitted, (room, sorted(named), sorted(permitted))


# ---------------------------------------------------------------- topic names: one source

#: ROS 2 conventions that the layers below topics.py implement themselves (bags' replay publishes
#: /clock, the transports follow it for use_sim_time, the recorder skips /rosout ...).
ROS_CONVENTIONS_BELOW_TOPICS = {('bags', '/clock'), ('transport', '/clock')}


def _contract_topics():
    from vsa_cubebot_control import topics
    return {v: k for k, v in vars(topics).items() if k.isupper() and isinstance(v, str) and v.startswith('/')}


def _string_literals(path: Path):
    """(line, value) of the string constants of ``path`` that are not docstrings."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))
            and n.body and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def topic_literal_offenders(pkg: Path, names, pending=frozenset(), conventions=frozenset()):
    offenders = []
    for path in sorted(pkg.rglob('*.py')):
        rel = str(path.relative_to(pkg))
        if rel == 'topics.py' or rel in pending:
            continue
        for line, value in _string_literals(path):
            if value in names and (rel.split('/')[0], value) not in conventions:
                offenders.append(f'{rel}:{line} {value!r} (use topics.{names[value]})')
    return offenders


def test_topic_names_are_written_in_topics_py_only():
    """A topic of the contract is named once, in topics.py; everyone else imports the name."""
    offenders = topic_literal_offenders(PKG, _contract_topics(), conventions=ROS_CONVENTIONS_BELOW_TOPICS)
    assert not offenders, offenders


def test_the_topic_rule_catches_a_literal(tmp_path):
    pkg = tmp_path / 'vsa_cubebot_control'
    (pkg / 'viz').mkdir(parents=True)
    (pkg / 'viz' / 'probe.py').write_text('"""Reads /vsa_cube_sim/pen_tip (a docstring may say so)."""\n'
                                          "TIP = '/vsa_cube_sim/pen_tip'\n")
    offenders = topic_literal_offenders(pkg, _contract_topics())
    assert offenders == ["viz/probe.py:2 '/vsa_cube_sim/pen_tip' (use topics.PEN_TIP)"], offenders


def test_every_contract_topic_has_its_page_and_every_page_its_name():
    """topics.py and msg_docs/ list the same topics (``/a/b`` -> ``msg_docs/a__b.md``)."""
    pages = {p.stem for p in (PKG.parent / 'msg_docs').glob('*.md') if p.name != 'README.md'}
    named = {topic[1:].replace('/', '__') for topic in _contract_topics()}
    assert named == pages, (sorted(named - pages), sorted(pages - named))


# ---------------------------------------------------------------- hygiene rules

def test_pyplot_is_imported_through_plotting_only():
    """plotting.pyplot() picks the Agg backend first; a direct ``import matplotlib.pyplot`` elsewhere
    could pick an interactive one."""
    offenders = []
    for path in _project_files():
        if path.name == 'plotting.py':
            continue
        offenders += [f'{path.relative_to(PKG.parent)} imports {n}' for n in _imported_names(path)
                      if n.startswith('matplotlib.pyplot') or n == 'matplotlib.pyplot' or n == 'pylab']
    assert not offenders, offenders


def write_offenders(paths, own_files=frozenset()):
    """``open(x, 'w'...)`` / ``'a'`` / ``'x'`` calls whose target is not the temporary file (``tmp``)
    of an output_files.atomic_output callback, outside ``own_files``; a live stream (a child's log)
    says ``# streamed:`` and why on the line before."""
    offenders = []
    for path in paths:
        if path.name in own_files:
            continue
        lines = path.read_text().splitlines()
        for node in ast.walk(ast.parse(path.read_text())):
            if not (isinstance(node, ast.Call) and getattr(node.func, 'id', None) == 'open' and node.args):
                continue
            mode = node.args[1] if len(node.args) > 1 else next((k.value for k in node.keywords if k.arg == 'mode'), None)
            if isinstance(mode, ast.Constant) and isinstance(mode.value, str) and set(mode.value) & set('wax'):
                target = node.args[0]
                streamed = node.lineno > 1 and '# streamed:' in lines[node.lineno - 2]
                if not (isinstance(target, ast.Name) and target.id == 'tmp') and not streamed:
                    offenders.append(f'{path}:{node.lineno} open({ast.unparse(target)}, {mode.value!r})')
    return offenders


def test_files_are_written_through_output_files():
    """Every file the package, its benches and tools write goes through output_files (temp + rename):
    the only ``open(..., 'w')`` calls write the temporary file of an atomic_output callback."""
    offenders = write_offenders(_project_files(), own_files={'output_files.py'})
    assert not offenders, offenders


def test_the_write_rule_catches_a_direct_write(tmp_path):
    probe = tmp_path / 'probe.py'
    probe.write_text("def save(path, text):\n    with open(path, 'w') as fh:\n        fh.write(text)\n")
    assert write_offenders([probe]) == [f"{probe}:2 open(path, 'w')"]


#: Paths a docstring names as an example of the user's own file, not one of the repository.
EXAMPLE_PATHS = {'datasheets/measured_3.csv'}
_CITED = re.compile(r'(?<![\w/.$<-])((?:[\w.-]+/)+[\w-]+\.(?:py|md|yaml|xml|csv|urdf|json|sh|txt)|[A-Z][A-Z_]+\.md)'
                    r'(?![\w/])')


def cited_file_offenders(paths, repo: Path, examples=frozenset()):
    """Files named in docstrings and comments (``dir/name.ext`` or ``NAME.md``) that exist neither
    from the repository root, the package, the citing file's folder nor config/."""
    offenders = []
    for path in paths:
        source = path.read_text()
        tree = ast.parse(source)
        texts = [(getattr(n, 'lineno', 1), ast.get_docstring(n, clean=False) or '') for n in ast.walk(tree)
                 if isinstance(n, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef))]
        texts += [(tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(source).readline)
                  if tok.type == tokenize.COMMENT]
        for line, text in texts:
            for ref in _CITED.findall(text):
                bases = (repo, repo / 'vsa_cubebot_control', path.parent, repo / 'config')
                if ref not in examples and not any((b / ref).exists() for b in bases):
                    offenders.append(f'{path.relative_to(repo)}:{line} cites {ref}')
    return offenders


def test_docstrings_cite_files_that_exist():
    root = PKG.parent
    paths = list(_project_files()) + sorted((root / 'launch').glob('*.py'))
    offenders = cited_file_offenders(paths, root, EXAMPLE_PATHS)
    assert not offenders, offenders


def test_the_citation_rule_catches_a_missing_file(tmp_path):
    probe = tmp_path / 'probe.py'
    probe.write_text('"""Presets: the topic contract in TOPICS.md and config/nowhere.yaml."""\n')
    assert cited_file_offenders([probe], tmp_path) == ['probe.py:1 cites TOPICS.md',
                                                       'probe.py:1 cites config/nowhere.yaml']
