"""``ros2 interface show`` of every message type we mirror vs. our definitions, schemas and msg_docs.

The real ROS 2 prints the ``.msg`` files with nested types expanded (one tab per level). Compared
semantically, as rosbag2 and rosbags read a definition: comments, blank lines and default values
dropped, same-package type names qualified with the package, ``pkg/msg/Name`` as ``pkg/Name``.
Then, per type:

- the root lines equal our :func:`messages.definition`;
- every nested block equals the ``MSG: pkg/Name`` block of our :func:`messages.schema_text`
  (the MCAP schema our bag writer stores), and the schema has exactly those blocks;
- every field path a msg_docs page documents (``header.stamp``, ``pose.position``) exists in the
  type that page names.

All types are shown by one Python process running ros2cli's own ``main`` (one start-up instead
of ~35).
"""

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest
from ros2_util import requires_ros2

from vsa_cubebot_control.transport import messages as msgs

pytestmark = [requires_ros2]

REPO = Path(__file__).resolve().parent.parent
PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32', 'uint32',
              'int64', 'uint64', 'string', 'wstring'}
SHOW_ALL = '''
import contextlib, io, json, sys
from ros2cli.cli import main
out = {}
for name in sys.argv[1:]:
    buf = io.StringIO()
    sys.argv = ['ros2', 'interface', 'show', '--no-comments', name]
    with contextlib.redirect_stdout(buf):
        rc = main(argv=sys.argv[1:])
    out[name] = [rc, buf.getvalue()]
print(json.dumps(out))
'''


#: message mirrors only, whatever else was imported first: service parts (pkg/srv/*,
#: service_msgs/ServiceEventInfo) are registered once transport.services is imported (by another
#: test module at collection, so `pytest -m ros2` and `make test` saw 25 more types than this file
#: alone) and are checked against the installed rosbag2_interfaces in test_bags_play_controls
MESSAGE_TYPES = [n for n in msgs.all_types() if '/srv/' not in n and not n.startswith('service_msgs/')]


@pytest.fixture(scope='module')
def shown():
    types = MESSAGE_TYPES
    res = subprocess.run([sys.executable, '-c', SHOW_ALL, *types], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _base_type(token: str) -> str:
    return re.split(r'[\[<]', token, maxsplit=1)[0]


def normalise(line: str, package: str) -> str:
    """One field or constant line in the rosbags normal form (package-qualified, no default)."""
    line = line.split('#', 1)[0].strip()
    if not line:
        return ''
    type_token, rest = line.split(None, 1)
    base = _base_type(type_token)
    suffix = type_token[len(base):]
    if base not in PRIMITIVES:
        parts = base.split('/')
        base = f'{parts[0]}/{parts[-1]}' if len(parts) > 1 else f'{package}/{base}'
    if '=' in rest.replace('<=', ''):
        name, value = rest.split('=', 1)
        return f'{base}{suffix} {name.strip()}={value.strip()}'
    return f'{base}{suffix} {rest.split()[0]}'


def parse_tree(text: str, package: str):
    """``ros2 interface show`` output -> (own lines, {nested type: its own lines}) recursively merged."""
    lines = [(len(raw) - len(raw.lstrip('\t')), raw.strip()) for raw in text.splitlines()]
    lines = [(d, s) for d, s in lines if s and not s.startswith('#')]
    blocks = {}

    def walk(i: int, depth: int, pkg: str):
        own = []
        while i < len(lines) and lines[i][0] == depth:
            norm = normalise(lines[i][1], pkg)
            own.append(norm)
            i += 1
            if i < len(lines) and lines[i][0] == depth + 1:
                nested = _base_type(norm.split()[0])
                child, i = walk(i, depth + 1, nested.split('/')[0])
                assert blocks.setdefault(nested, child) == child, f'{nested} shown twice, differently'
        return own, i
    own, end = walk(0, 0, package)
    assert end == len(lines), f'unparsed output from line {end}: {lines[end:end + 3]}'
    return own, blocks


def own_lines(definition: str, package: str):
    return [n for n in (normalise(line, package) for line in definition.splitlines()) if n]


def schema_blocks(schema: str):
    """Our MCAP schema text -> root definition, {pkg/Name: definition}."""
    parts = re.split(r'^={80}\n', schema, flags=re.M)
    blocks = {}
    for part in parts[1:]:
        head, _, body = part.partition('\n')
        assert head.startswith('MSG: '), head
        blocks[head[5:]] = body
    return parts[0], blocks


@pytest.mark.parametrize('ros_type', MESSAGE_TYPES)
def test_interface_show_matches_our_definition_and_schema(shown, ros_type):
    rc, text = shown[ros_type]
    assert rc in (None, 0) and text.strip(), f'ros2 interface show {ros_type}: rc {rc}, {text!r}'
    pkg = ros_type.split('/')[0]
    root, nested = parse_tree(text, pkg)
    assert root == own_lines(msgs.definition(ros_type), pkg)
    schema_root, schema_deps = schema_blocks(msgs.schema_text(ros_type))
    assert own_lines(schema_root, pkg) == root
    assert set(schema_deps) == set(nested), f'schema blocks {sorted(schema_deps)} vs shown {sorted(nested)}'
    for dep, body in schema_deps.items():
        assert own_lines(body, dep.split('/')[0]) == nested[dep], dep


def _field_paths(shown_text: str):
    """Every dotted field path of an ``interface show`` tree (``header.stamp.sec``, ``pose``...)."""
    paths, stack = set(), []
    for raw in shown_text.splitlines():
        depth = len(raw) - len(raw.lstrip('\t'))
        line = raw.split('#', 1)[0].strip()
        if not line or '=' in line.replace('<=', ''):
            continue
        name = line.split()[1]
        del stack[depth:]
        stack.append(name)
        paths.add('.'.join(stack))
    return paths


def _doc_pages():
    return sorted(p for p in (REPO / 'msg_docs').glob('*.md') if p.name != 'README.md')


@pytest.mark.parametrize('page', _doc_pages(), ids=lambda p: p.stem)
def test_msg_docs_fields_exist_in_the_real_type(shown, page):
    text = page.read_text()
    ros_type = re.search(r'\*\*Type:\*\* `([^`]+)`', text).group(1)
    assert ros_type in shown, f'{page.name}: {ros_type} is not one of our mirrored types'
    paths = _field_paths(shown[ros_type][1])
    documented = re.findall(r'^\| `([^`]+)` \|', text, re.M)
    assert documented, f'{page.name} documents no fields'
    for field in documented:
        for alternative in field.split('` / `'):
            stem = re.sub(r'\[[^\]]*\]', '', alternative)  # `status[].level` -> status.level
            assert stem in paths, f'{page.name}: `{alternative}` is not a field of {ros_type} ({sorted(paths)[:12]}...)'
