"""Typed node parameters with ROS 2 semantics, for the ``dds`` backend (rclpy has its own).

- :meth:`ParameterStore.declare` fixes a parameter's type from the default (or ``type_``);
  a value from the parameter file / ``-p`` overrides the default and must have that type
  (an ``int`` is accepted for a ``double`` and converted, unlike rclpy, which rejects it).
- :meth:`ParameterStore.set` is atomic: every value is type checked, then each on-set callback
  sees the whole change and may reject it with a reason; on rejection nothing changes and the
  returned :class:`SetParametersResult` carries the reason to the caller.

Parameter files are ROS 2 parameter YAML (``node: ros__parameters: ...``), read by
``config_files.load_parameters``; ``-p name:=value`` values are parsed as YAML scalars, as
``ros2 run ... --ros-args -p`` does.
"""

import threading
from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

from ..config_files import load_parameters, load_yaml_text
from ..errors import ConfigError, InputError
from ..parameter_table import PARAMETER_TYPES, type_of  # noqa: F401 - re-exported for the backends


@dataclass(frozen=True)
class SetParametersResult:
    """Outcome of a parameter change (mirrors rcl_interfaces/msg/SetParametersResult)."""
    successful: bool
    reason: str = ''

    def __bool__(self) -> bool:
        return self.successful


@dataclass(frozen=True)
class ParameterDescriptor:
    """What ``ros2 param describe`` shows: type, description, read-only, and for a number its
    inclusive ``range`` (lo, hi) (``FloatingPointRange`` / ``IntegerRange`` of rcl_interfaces)."""

    name: str
    type: str
    description: str = ''
    read_only: bool = False
    range: Optional[Tuple[float, float]] = None


def check_range(name: str, kind: str, range_: Optional[Tuple[float, float]]) -> Optional[Tuple[float, float]]:
    """``range_`` checked for a parameter of type ``kind``: None, or (lo, hi) with lo <= hi for a
    'double' or 'integer' parameter (as rcl_interfaces allows ranges only there)."""
    if range_ is None:
        return None
    if kind not in ('double', 'integer'):
        raise InputError(f'parameter {name} range', range_, "no range: ranges are for 'double' and 'integer' parameters")
    try:
        lo, hi = (float(v) for v in range_)
    except (TypeError, ValueError):
        raise InputError(f'parameter {name} range', range_, '(lowest, highest)') from None
    if not lo <= hi:
        raise InputError(f'parameter {name} range', range_, 'lowest <= highest')
    return lo, hi


def outside_range(name: str, value: Any, range_: Optional[Tuple[float, float]]) -> Optional[str]:
    """Why ``value`` lies outside ``range_`` (the reason a change is rejected with), else None."""
    if range_ is None or range_[0] <= value <= range_[1]:
        return None
    return f'parameter "{name}" = {value!r} outside {range_[0]:g}..{range_[1]:g}'


OnSetCallback = Callable[[Mapping[str, Any]], Union[SetParametersResult, Tuple[bool, str], bool]]


def coerce(name: str, value: Any, expected: str) -> Any:
    """``value`` converted to parameter type ``expected``; InputError if it does not fit."""
    if hasattr(value, 'tolist') and not isinstance(value, (list, tuple, bytes)):
        value = value.tolist()
    if expected == 'double' and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if expected.endswith('_array') and isinstance(value, (list, tuple)) and not value:
        return []  # an empty list fits every array type
    if expected == 'double_array' and isinstance(value, (list, tuple)) and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    actual = type_of(value)
    if actual != expected:
        raise InputError(f'parameter {name}', value, f'a value of type {expected} (got {actual})')
    return list(value) if isinstance(value, tuple) else value


def parse_override(text: str) -> Tuple[str, Any]:
    """``'name:=value'`` (the ``-p`` argument) -> ``(name, value)``, value parsed as YAML."""
    if ':=' not in text:
        raise InputError('-p argument', text, 'name:=value')
    name, raw = text.split(':=', 1)
    if not name:
        raise InputError('-p argument', text, 'name:=value with a non-empty name')
    try:
        value = load_yaml_text(raw, f'-p {name}') if raw != '' else ''
    except ConfigError:
        value = raw
    return name, value


class ParameterStore:
    """Parameters of one node; thread-safe; ``overrides`` come from files and ``-p``."""

    def __init__(self, overrides: Optional[Mapping[str, Any]] = None) -> None:
        self._overrides: Dict[str, Any] = dict(overrides or {})
        self._values: Dict[str, Any] = {}
        self._descriptors: Dict[str, ParameterDescriptor] = {}
        self._callbacks: List[OnSetCallback] = []
        self._lock = threading.RLock()

    def declare(self, name: str, default: Any, type_: Optional[str] = None, description: str = '',
                read_only: bool = False, range_: Optional[Tuple[float, float]] = None) -> Any:
        """Declare ``name`` with ``default``; returns the effective value (override or default).
        ``range_`` (lo, hi): the inclusive bounds of a number; a value outside is refused."""
        with self._lock:
            if name in self._descriptors:
                raise InputError('parameter name', name, 'not yet declared (declare each parameter once)')
            kind = type_ or type_of(default)
            if kind not in PARAMETER_TYPES:
                raise InputError(f'parameter {name} type', kind, ', '.join(PARAMETER_TYPES))
            value = self._overrides.get(name, default)
            bounds = check_range(name, kind, range_)
            try:
                value = coerce(name, value, kind)
            except InputError as exc:
                source = 'parameter file / -p' if name in self._overrides else 'default'
                raise ConfigError(source, str(exc)) from None
            reason = outside_range(name, value, bounds)
            if reason:
                raise ConfigError('parameter file / -p' if name in self._overrides else 'default', reason)
            self._descriptors[name] = ParameterDescriptor(name, kind, description, read_only, bounds)
            self._values[name] = value
            return value

    def has(self, name: str) -> bool:
        return name in self._values

    def get(self, name: str) -> Any:
        with self._lock:
            if name not in self._values:
                raise InputError('parameter name', name, 'a declared parameter: ' + ', '.join(sorted(self._values)))
            return self._values[name]

    def descriptor(self, name: str) -> ParameterDescriptor:
        self.get(name)
        return self._descriptors[name]

    def names(self) -> List[str]:
        return sorted(self._values)

    def undeclared_overrides(self) -> List[str]:
        """Names given in the parameter file / ``-p`` that the node never declared."""
        return sorted(set(self._overrides) - set(self._values))

    def add_on_set_callback(self, callback: OnSetCallback) -> None:
        """``callback(changes: {name: new value})`` -> SetParametersResult | (ok, reason) | bool."""
        self._callbacks.append(callback)

    def set(self, changes: Mapping[str, Any]) -> SetParametersResult:
        """Atomically change parameters; returns the result (never raises for a rejection)."""
        with self._lock:
            coerced: Dict[str, Any] = {}
            for name, value in changes.items():
                if name not in self._descriptors:
                    return SetParametersResult(False, f'parameter "{name}" is not declared')
                desc = self._descriptors[name]
                if desc.read_only:
                    return SetParametersResult(False, f'parameter "{name}" is read-only (read at start only; '
                                                      'restart the node to change it)')
                try:
                    coerced[name] = coerce(name, value, desc.type)
                except InputError as exc:
                    return SetParametersResult(False, str(exc))
                reason = outside_range(name, coerced[name], desc.range)
                if reason:
                    return SetParametersResult(False, reason)
            for callback in self._callbacks:
                result = _as_result(callback(dict(coerced)))
                if not result.successful:
                    return result
            self._values.update(coerced)
            return SetParametersResult(True)


def _as_result(value: Any) -> SetParametersResult:
    if isinstance(value, SetParametersResult):
        return value
    if hasattr(value, 'successful'):  # rcl_interfaces SetParametersResult
        return SetParametersResult(bool(value.successful), str(getattr(value, 'reason', '')))
    if isinstance(value, tuple):
        return SetParametersResult(bool(value[0]), str(value[1]) if len(value) > 1 else '')
    if value is None or value is True:
        return SetParametersResult(True)
    return SetParametersResult(False, 'rejected by on-set callback')


def load_overrides(params_files: Sequence[str], cli_overrides: Sequence[str], node_name: str,
                   namespace: str) -> Dict[str, Any]:
    """Merge parameter files (in order) and then ``-p name:=value`` strings into one mapping."""
    merged: Dict[str, Any] = {}
    for path in params_files:
        merged.update(load_parameters(path, node_name, namespace))
    for text in cli_overrides:
        name, value = parse_override(text)
        merged[name] = value
    return merged
