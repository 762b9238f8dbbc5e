"""Regenerate msg_docs/parameters/ from the nodes' parameter tables:
``PYTHONPATH=. python tools/gen_param_docs.py`` (``--check``: exit 1 if a page is out of date).

One page per node of vsa_cubebot_control/nodes/ (each node module's ``PARAMETERS``) and an index.
test/test_params_docs.py fails when a committed page and its table disagree.
"""

import importlib
import sys
from pathlib import Path
from typing import Dict

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from vsa_cubebot_control.output_files import atomic_write_text  # noqa: E402
from vsa_cubebot_control.parameter_table import markdown_page  # noqa: E402

FOLDER = ROOT / 'msg_docs' / 'parameters'


def node_modules() -> Dict[str, object]:
    """node name -> its module, for every node of vsa_cubebot_control/nodes/ (helpers start with _)."""
    names = sorted(p.stem for p in (ROOT / 'vsa_cubebot_control' / 'nodes').glob('*.py') if not p.stem.startswith('_'))
    return {name: importlib.import_module(f'vsa_cubebot_control.nodes.{name}') for name in names}


def generated() -> Dict[Path, str]:
    """{path: text} of every generated page (the test compares the committed files to this)."""
    out = {}
    rows = []
    for node, module in node_modules().items():
        table = module.PARAMETERS
        out[FOLDER / f'{node}.md'] = markdown_page(node, table, f'vsa_cubebot_control.nodes.{node}.PARAMETERS')
        rows.append(f'| [`{node}`]({node}.md) | {len(table)} |')
    out[FOLDER / 'README.md'] = '\n'.join([
        '# Node parameters', '',
        'One page per node, generated from its parameter table (`tools/gen_param_docs.py`). Topics: '
        '[../README.md](../README.md).', '', '| node | parameters |', '|---|---|', *rows]) + '\n'
    return out


def main(argv=None) -> int:
    check = '--check' in (sys.argv[1:] if argv is None else argv)
    stale = []
    for path, text in generated().items():
        if path.is_file() and path.read_text(encoding='utf-8') == text:
            continue
        if check:
            stale.append(str(path.relative_to(ROOT)))
            continue
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
        print(f'wrote {path.relative_to(ROOT)}')
    if stale:
        print('out of date (run tools/gen_param_docs.py): ' + ', '.join(stale))
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
