"""A node's parameters as one table: name, type, default, range, unit, description, read-only.

The floor every room may use (no middleware): a math core validates and defaults from its node's
table (e.g. ``servo/parameters.py``), the node declares from the same table
(:func:`vsa_cubebot_control.transport.parameter_table.declare_table`, which gives
``ros2 param describe`` the type, description, ``FloatingPointRange`` / ``IntegerRange`` and
read-only flag), ``config/*.yaml`` defaults are tested against it, and ``msg_docs/parameters/``
is generated from it (``tools/gen_param_docs.py``).
"""

import math
from dataclasses import dataclass
from typing import Any, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from .errors import InputError

#: ROS 2 parameter type names (rcl_interfaces/ParameterType).
PARAMETER_TYPES = ('bool', 'integer', 'double', 'string', 'byte_array', 'bool_array',
                   'integer_array', 'double_array', 'string_array')


def type_of(value: Any) -> str:
    """ROS parameter type name of a Python value; InputError for unsupported values."""
    if isinstance(value, bool):
        return 'bool'
    if isinstance(value, int):
        return 'integer'
    if isinstance(value, float):
        return 'double'
    if isinstance(value, str):
        return 'string'
    if isinstance(value, (bytes, bytearray)):
        return 'byte_array'
    if hasattr(value, 'tolist') and not isinstance(value, (list, tuple)):
        value = value.tolist()
    if isinstance(value, (list, tuple)) and value:
        kinds = {type_of(v) for v in value}
        if kinds <= {'integer', 'double'} and 'double' in kinds:
            return 'double_array'
        if len(kinds) == 1 and next(iter(kinds)) in ('bool', 'integer', 'double', 'string'):
            return next(iter(kinds)) + '_array'
    raise InputError('parameter value', value, 'bool, int, float, str, bytes or a non-empty '
                     'homogeneous list of bool/int/float/str')


def _number_text(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    return 'inf' if x == math.inf else '-inf' if x == -math.inf else f'{x:g}'


@dataclass(frozen=True)
class Param:
    """One parameter of a node.

    ``range``: (lo, hi) of a number, or of every element of a number array, inclusive unless
    ``exclusive_min`` (then lo itself is refused, e.g. a damping ratio in (0, 5]); ``hi = inf``
    admits inf (e.g. ``.inf`` disables a limit). ``read_only``: read at start only.
    ``default_from``: the node takes the start value from there (e.g. the arm set-up); ``default``
    is then what the core uses without one (None: no fixed value).
    """

    name: str
    default: Any
    description: str
    unit: str = ''
    range: Optional[Tuple[float, float]] = None
    type: Optional[str] = None          # ROS parameter type name; None: from the default
    read_only: bool = False
    exclusive_min: bool = False
    default_from: str = ''

    @property
    def kind(self) -> str:
        """The ROS parameter type name."""
        return self.type or type_of(self.default)

    @property
    def interval(self) -> str:
        """The range as an interval, '(0, 5]' or '[1, 10000]' ('(0, inf]': inf itself is accepted); '' without one."""
        if self.range is None:
            return ''
        lo, hi = self.range
        return ('(' if self.exclusive_min else '[') + f'{_number_text(lo)}, {_number_text(hi)}]'

    @property
    def descriptor_range(self) -> Optional[Tuple[float, float]]:
        """The range ``ros2 param describe`` shows and the transport enforces: scalar numbers only
        (rcl_interfaces has ranges for 'double' and 'integer'), inclusive (an open lower end is
        enforced by :meth:`check`, i.e. by the core)."""
        return self.range if self.kind in ('double', 'integer') else None

    @property
    def full_description(self) -> str:
        """The description ``ros2 param describe`` shows: text, unit, range, 'read at start only'."""
        extra = ', '.join(x for x in (self.unit, self.interval and
                                      ('each in ' if self.kind.endswith('_array') else 'in ') + self.interval) if x)
        text = self.description + (f' ({extra})' if extra else '')
        return text + ('; read at start only' if self.read_only else '')

    def expected(self) -> str:
        """What :meth:`check` accepts, for the error message."""
        what = {'integer': 'an integer', 'double': 'a number'}.get(self.kind, 'numbers')
        return f'{what} in {self.interval}' + (f' ({self.unit})' if self.unit else '') if self.range else what

    def in_range(self, x: float) -> bool:
        """True if the number ``x`` lies in :attr:`range` (NaN never does)."""
        lo, hi = self.range
        return (lo < x if self.exclusive_min else lo <= x) and x <= hi

    def check(self, value: Any, field: Optional[str] = None) -> Any:
        """``value`` as this parameter's number (float / int), checked against the range;
        :class:`~vsa_cubebot_control.errors.InputError` naming the parameter (or ``field``) and the range."""
        field = field or self.name
        try:
            if self.kind == 'integer':
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError
                x: Any = int(value)
            else:
                x = float(value)
        except (TypeError, ValueError, OverflowError):
            raise InputError(field, value, self.expected()) from None
        if self.range is not None and not self.in_range(x):
            raise InputError(field, value, self.expected())
        return x

    def check_vector(self, values: Any, n: int, field: Optional[str] = None) -> np.ndarray:
        """One number or ``n`` numbers, each in :attr:`range`, as a new float array of ``n``."""
        field = field or self.name
        try:
            arr = np.broadcast_to(np.asarray(values, dtype=float), (n,)).copy()
        except (TypeError, ValueError):
            raise InputError(field, values, f'one number or {n} numbers') from None
        if self.range is not None and not all(self.in_range(x) for x in arr.tolist()):
            raise InputError(field, values, f'{n} values, each in {self.interval}' +
                             (f' ({self.unit})' if self.unit else ''))
        return arr


class ParameterTable:
    """The parameters of one node, in declaration order, looked up by name."""

    def __init__(self, node: str, params: Sequence[Param]) -> None:
        self.node = node
        self.params: Tuple[Param, ...] = tuple(params)
        self._by_name = {p.name: p for p in self.params}
        if len(self._by_name) != len(self.params):
            raise InputError(f'{node} parameter table', [p.name for p in self.params], 'distinct names')
        for p in self.params:
            if p.kind not in PARAMETER_TYPES:
                raise InputError(f'{node} parameter {p.name} type', p.kind, ', '.join(PARAMETER_TYPES))

    def __iter__(self) -> Iterator[Param]:
        return iter(self.params)

    def __len__(self) -> int:
        return len(self.params)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> Param:
        try:
            return self._by_name[name]
        except KeyError:
            raise InputError(f'{self.node} parameter', name, 'one of ' + ', '.join(self._by_name)) from None

    def default(self, name: str) -> Any:
        """The table's default of ``name`` (a list is copied)."""
        value = self[name].default
        return list(value) if isinstance(value, (list, tuple)) else value

    def check(self, name: str, value: Any) -> Any:
        """:meth:`Param.check` of ``name``."""
        return self[name].check(value)

    def names(self, read_only: Optional[bool] = None) -> List[str]:
        """Names in table order; ``read_only`` True / False: only those read at start / changeable."""
        return [p.name for p in self.params if read_only is None or p.read_only == read_only]


def table_defaults(table: Sequence[Param]) -> Dict[str, Any]:
    """name -> default of every parameter of ``table``."""
    return {p.name: p.default for p in table}


def _yaml_text(value: Any) -> str:
    """A value as it would be written in a ROS 2 parameter YAML file."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return '.nan' if math.isnan(value) else '.inf' if value == math.inf else '-.inf' if value == -math.inf \
            else repr(value)
    if isinstance(value, str):
        return value if value else "''"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_yaml_text(v) for v in value) + ']'
    return repr(value)


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def markdown_page(node: str, table: Sequence[Param], source: str) -> str:
    """The ``msg_docs/parameters/<node>.md`` page of a node's table (``source``: where the table is)."""
    lines = [f'# `{node}` parameters', '',
             f'Generated from `{source}` by `tools/gen_param_docs.py`; do not edit by hand '
             '(`test/test_params_docs.py` fails when this page and the table disagree). The node declares each '
             'parameter from that table: `ros2 param describe` shows the type, the description (unit, range, '
             "'read at start only') and, for a number, the range as `FloatingPointRange` / `IntegerRange`. "
             "A range's open end `(` is refused with the table's reason (the descriptor's range is inclusive). "
             'Read-only parameters are read at start only (set them in the parameter file or with `-p`).', '',
             '| name | type | default | range | unit | read-only | description |', '|---|---|---|---|---|---|---|']
    for p in table:
        if p.default_from:
            default = f'from {p.default_from}' + ('' if p.default is None else
                                                  f' (the core without one: `{_yaml_text(p.default)}`)')
        else:
            default = f'`{_yaml_text(p.default)}`'
        rng = p.interval and (('each ' if p.kind.endswith('_array') else '') + p.interval)
        lines.append('| ' + ' | '.join(_cell(x) for x in (f'`{p.name}`', p.kind, default, rng, p.unit,
                                                           'yes' if p.read_only else '', p.description)) + ' |')
    return '\n'.join(lines) + '\n'
