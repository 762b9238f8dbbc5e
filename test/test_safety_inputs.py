"""Issue 14: bad configuration, parameters and device text; each test fails on the code before the fix."""

import math

import numpy as np
import pytest

from graph_util import ParamClient, spawn_node
from proc_util import fresh_domain, make_env, stop
from vsa_cubebot_control.config_files import MAX_YAML_DEPTH, load_yaml_text, read_yaml
from vsa_cubebot_control.errors import ConfigError
from vsa_cubebot_control.transport.interface import NodeLogger
from vsa_cubebot_control.transport.parameters import parse_override
from vsa_cubebot_control.vsa.command_check import command_violation
from vsa_cubebot_control.vsa.emulator import ModuleEmulator

DOMAIN = fresh_domain()


# ------------------------------------------------------------------ YAML (items 8 and 11)
def test_yaml_nested_5000_deep_is_a_one_line_error(tmp_path, run_cli):
    deep = tmp_path / 'deep.yaml'
    deep.write_text('a: ' + '[' * 5000 + ']' * 5000 + '\n')
    with pytest.raises(ConfigError, match=f'nested deeper than {MAX_YAML_DEPTH}'):
        read_yaml(deep)
    mapping = tmp_path / 'deep_map.yaml'
    mapping.write_text(''.join(' ' * i + 'k:\n' for i in range(5000)) + ' ' * 5000 + 'k: 1\n')
    for path in (deep, mapping):
        res = run_cli('plan', '--json', '--config', path)
        assert res.returncode == 2, res.stderr[-500:]
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and 'nested deeper' in lines[0] and str(path) in lines[0]
        assert 'Traceback' not in res.stderr


@pytest.mark.parametrize('text,value', [('1.0e308', 1.0e308), ('1e300', 1e300), ('-2.5E-3', -2.5e-3),
                                        ('1.0e+308', 1.0e308), ('.inf', math.inf), ('3', 3), ('2.0', 2.0)])
def test_numbers_are_read_as_ros2_reads_them(text, value):
    """ROS 2 (rcl_yaml_param_parser: strtol, then strtod over the whole scalar) reads 1.0e308 as a
    double; PyYAML's YAML 1.1 rules read it as the string '1.0e308'."""
    got = load_yaml_text(f'x: {text}')['x']
    assert got == value and type(got) is type(value)
    assert parse_override(f'x:={text}') == ('x', value)


@pytest.mark.parametrize('text', ['1e999', "'1.0e308'", 'abc', '1.0e308x'])
def test_non_numbers_stay_strings_as_in_ros2(text):
    assert isinstance(load_yaml_text(f'x: {text}')['x'], str)   # 1e999: strtod ERANGE -> string in rcl


# ------------------------------------------------------------------ logging (item 11)
def test_rate_limit_is_per_topic():
    """One call site, two topics: the second topic's first warning is logged while the first is throttled."""
    lines = []
    log = NodeLogger('n', sink=lambda level, text: lines.append(text))
    for topic in ('/a', '/a', '/b', '/a', '/b'):
        log.warning(f'bad on {topic}', throttle_duration_sec=60.0, throttle_key=topic)
    assert lines == ['bad on /a', 'bad on /b']


# ------------------------------------------------------------------ module commands (item 3)
LIMITS = dict(position_limit=[2.876] * 4, preset_limit=[0.767] * 4)


def test_command_check_accepts_the_allowed_set():
    eq = np.array([[0.0, 1.2, -2.0, 2.876 - 0.767]])
    p = np.array([[0.0, 0.5, 0.767, 0.767]])
    assert command_violation(eq, p, **LIMITS) == ''
    assert command_violation(eq[0], p[0], **LIMITS) == ''


@pytest.mark.parametrize('j,eq,p,word', [(0, 1e300, 0.5, 'equilibrium 1e+300'), (1, 0.0, 0.8, 'preset 0.8'),
                                         (2, 2.5, 0.5, 'equilibrium 2.5'), (3, math.nan, 0.5, 'equilibrium nan'),
                                         (1, 0.0, -0.1, 'preset -0.1'), (2, 0.0, math.inf, 'preset inf')])
def test_command_check_names_module_and_value(j, eq, p, word):
    eqs, ps = np.zeros((3, 4)), np.full((3, 4), 0.3)
    eqs[2, j], ps[2, j] = eq, p
    reason = command_violation(eqs, ps, **LIMITS)
    assert reason.startswith(f'module {j + 1}: ') and word in reason and '(point 2)' in reason


# ------------------------------------------------------------------ module_bridge parameters (item 6)
@pytest.mark.integration
@pytest.mark.parametrize('param', ['module_timeout_s:=-1.0', 'module_timeout_s:=.inf', 'bus_failures_for_error:=-3',
                                   'rate_hz:=.inf', 'diagnostics_period_s:=0.0'])
def test_bridge_refuses_bad_parameters_at_start(param):
    proc = spawn_node(make_env(DOMAIN), 'module_bridge', param)
    proc.wait(timeout=60)                    # it must exit by itself
    code, _, err = stop(proc)
    name = param.split(':=')[0]
    assert code == 2 and name in err and 'Traceback' not in err, err[-1500:]


@pytest.mark.integration
def test_bridge_refuses_bad_parameters_at_run_time():
    from vsa_cubebot_control.transport.dds_backend import ensure_cyclonedds_config
    ensure_cyclonedds_config()                  # the raw parameter client's participant: loopback too
    proc = spawn_node(make_env(DOMAIN), 'module_bridge')
    try:
        client = ParamClient(DOMAIN, '/module_bridge')
        for name, value, kind in (('module_timeout_s', -1.0, 'double'), ('module_timeout_s', math.inf, 'double'),
                                  ('bus_failures_for_error', -3, 'integer')):
            ok, reason = client.set(name, value, kind)
            assert not ok and name in reason, reason
        assert client.set('module_timeout_s', 1.0, 'double') == (True, '')
        assert proc.poll() is None
    finally:
        code, _, err = stop(proc)
    assert code == 0 and 'Traceback' not in err, err[-1500:]


# ------------------------------------------------------------------ modules info (item 11)
@pytest.mark.integration
def test_modules_info_escapes_control_characters(run_cli):
    with ModuleEmulator([3], load=0.0) as emu:
        emu.modules[3].info = 'VSA-Cube\r\nID: 3\x1b[2J\x1b]0;owned\x07\r\nok\tdone\r\n'
        res = run_cli('modules', 'info', '--port', emu.port, '--id', '3')
    assert res.returncode == 0, res.stderr
    assert not any(c in res.stdout for c in '\x1b\x07\r')
    assert '\\x1b[2J' in res.stdout and '\\x07' in res.stdout and 'ok\tdone' in res.stdout
