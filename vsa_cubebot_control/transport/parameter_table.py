"""Declaring a node's parameter table (:mod:`vsa_cubebot_control.parameter_table`) on a transport.

The table is the single source: the node declares every parameter from it (:func:`declare_table`;
the transport shows type, description, range and read-only to ``ros2 param describe`` and
enforces range and read-only on every change), the core validates from it, the YAML defaults in
``config/`` are tested against it, and no node keeps a list of its read-only names by hand.
"""

from typing import Any, Dict, Mapping, Optional, Sequence

from ..errors import InputError
from ..parameter_table import Param, ParameterTable, table_defaults
from .parameters import SetParametersResult

__all__ = ['Param', 'ParameterTable', 'declare_table', 'table_defaults']


def declare_table(transport: Any, table: Sequence[Param],
                  defaults: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """Declare every parameter of ``table`` on ``transport``; their values (file / ``-p`` or default).

    ``defaults``: start values of the parameters whose default the node takes at start
    (``Param.default_from``, e.g. the arm set-up); each of those must be given."""
    defaults = dict(defaults or {})
    missing = [p.name for p in table if p.default_from and p.name not in defaults]
    unknown = sorted(set(defaults) - {p.name for p in table})
    if missing or unknown:
        raise InputError('declare_table defaults', sorted(defaults),
                         'a start value for ' + ', '.join(missing) if missing else 'names of the table',
                         'unknown: ' + ', '.join(unknown) if unknown else None)
    values = {p.name: transport.declare_parameter(p.name, defaults.get(p.name, p.default), p.kind,
                                                  p.full_description, p.read_only, p.descriptor_range)
              for p in table}
    ranged = {p.name: p for p in table if p.descriptor_range is not None}
    for name, p in ranged.items():      # the start values against what the descriptor cannot say (an open end)
        p.check(values[name])
    if any(p.exclusive_min and not p.read_only for p in ranged.values()):
        transport.add_on_set_parameters_callback(_range_guard(ranged))
    return values


def _range_guard(ranged: Mapping[str, Param]):
    """An on-set callback refusing a change outside a table range with the table's reason (the
    descriptor's inclusive range lets an open end's value through)."""
    def guard(changes: Mapping[str, Any]) -> SetParametersResult:
        for name, value in changes.items():
            if name in ranged:
                try:
                    ranged[name].check(value)
                except InputError as exc:
                    return SetParametersResult(False, str(exc))
        return SetParametersResult(True)
    return guard
