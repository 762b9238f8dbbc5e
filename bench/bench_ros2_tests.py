"""How long the ROS 2 part of `make test` takes, against issue 11's goal of at most 3 minutes in CI.

"The ROS 2 part" is every test marked ``ros2`` (conftest gives the marker to every test that
``ros2_util.requires_ros2`` / ``requires_rclpy`` gate): ``pytest -m ros2`` runs exactly those. What
they add to CI is the time pytest spends in them -- setup + call + teardown of each, the session's
colcon overlay and the module graphs included -- i.e. the sum of their JUnit durations; collecting
the suite is not counted (CI collects it anyway). The wall time of the run is printed beside it, and
the load average before and after (on a shared machine both grow with the load), and the CPU time
of pytest and all its children, which grows less (a quiet machine's floor: CPU time / CPUs; it still grows
with the wall time, since the nodes' loops spin for as long as a graph runs), in total
and per test file (this file is also a pytest plugin, ``-p bench_ros2_tests``, that adds up each
test's CPU time: pytest's own and that of the processes reaped meanwhile, so a module's node
processes count in the test whose teardown stops them).

On a machine without ROS 2 (CI) the test fixture ``../shared/ros2`` is set up once before the
first test: unpacked, its venv made, its Python compiled. That counts too: the bench repeats it
in a fresh cache folder (what a clean CI machine does; pip may use this machine's download cache)
and adds it to the total that is held against the goal. ``--no-fixture-setup`` skips that step.

    bash tools/with_ros2.sh .venv/bin/python bench/bench_ros2_tests.py [--no-fixture-setup] [PYTEST ARGS ...]
    make test-ros2-time                                                   # the same, all ROS 2 tests
"""

import os
import resource
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
GOAL_S = 180.0


CPU_FILE_ENV = 'VSA_BENCH_CPU_FILE'


def _cpu_s() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


_cpu_at_start, _cpu_per_test = {}, []


def pytest_runtest_logstart(nodeid, location):
    """(plugin) CPU time when a test's setup starts."""
    _cpu_at_start[nodeid] = _cpu_s()


def pytest_runtest_logfinish(nodeid, location):
    """(plugin) The test's CPU time, setup to teardown."""
    if nodeid in _cpu_at_start:
        _cpu_per_test.append((Path(nodeid.split('::')[0]).name, _cpu_s() - _cpu_at_start.pop(nodeid)))


def pytest_sessionfinish(session, exitstatus):
    """(plugin) ``file<TAB>CPU seconds`` per test into $VSA_BENCH_CPU_FILE."""
    path = os.environ.get(CPU_FILE_ENV)
    if path:
        from vsa_cubebot_control.output_files import atomic_write_text
        atomic_write_text(path, ''.join(f'{name}\t{seconds:.3f}\n' for name, seconds in _cpu_per_test))


def _fixture_setup_s():
    """Wall seconds of a clean machine's one-time set-up of the ROS 2 test fixture (unpack, venv,
    bytecode) in a fresh cache folder; None when no fixture is in use (a sourced ROS 2 or
    /opt/ros/jazzy costs CI nothing)."""
    activate = os.environ.get('VSA_ROS2_ACTIVATE_USED')
    if not activate or not Path(activate).is_file():
        return None
    with tempfile.TemporaryDirectory(prefix='vsa-ros2-setup-') as cache:
        env = {'PATH': '/usr/local/bin:/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/root'),
               'TMPDIR': cache, 'VSA_ROS2_CACHE': cache, 'VSA_ROS2_ACTIVATE': activate}
        print(f'timing a fresh set-up of the ROS 2 fixture {activate} in {cache} ...', flush=True)
        t0 = time.monotonic()
        done = subprocess.run(['bash', str(REPO / 'tools' / 'with_ros2.sh'), 'true'], env=env, cwd=REPO,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        seconds = time.monotonic() - t0
    if done.returncode != 0 or 'test fixture' not in done.stdout:
        print(f'the fixture set-up failed (exit {done.returncode}):\n{done.stdout}')
        return float('nan')
    return seconds


def main(argv) -> int:
    if not os.environ.get('ROS_DISTRO'):   # source ROS 2 first (as make test does), else the tests skip
        return subprocess.call(['bash', str(REPO / 'tools' / 'with_ros2.sh'), sys.executable, *sys.argv])
    setup_s = None
    if '--no-fixture-setup' in argv:
        argv = [a for a in argv if a != '--no-fixture-setup']
    else:
        setup_s = _fixture_setup_s()
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join([str(REPO), str(REPO / 'bench')] +
                                        [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    with tempfile.TemporaryDirectory() as tmp:
        junit = Path(tmp) / 'ros2.xml'
        env[CPU_FILE_ENV] = str(Path(tmp) / 'cpu.tsv')
        cmd = [sys.executable, '-m', 'pytest', '-m', 'ros2', '-q', '-p', 'no:cacheprovider', '-p', 'bench_ros2_tests',
               f'--junitxml={junit}', '--durations=15', *argv]
        load0 = os.getloadavg()
        print(f'running: {" ".join(cmd[2:])}  (load average {load0[0]:.1f} {load0[1]:.1f} {load0[2]:.1f}, '
              f'{os.cpu_count()} CPUs)', flush=True)
        t0, r0 = time.monotonic(), resource.getrusage(resource.RUSAGE_CHILDREN)
        code = subprocess.call(cmd, cwd=REPO, env=env)     # pytest's own progress and --durations table
        wall, r1 = time.monotonic() - t0, resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)   # pytest and every process it reaped
        load1 = os.getloadavg()
        if not junit.is_file():
            print(f'pytest wrote no JUnit report (exit {code})')
            return code or 1
        suite = ET.parse(junit).getroot()
        suite = suite if suite.tag == 'testsuite' else suite.find('testsuite')
        per_file, outcome = defaultdict(float), defaultdict(int)
        for case in suite.iter('testcase'):
            path = case.get('classname', '').replace('.', '/') + '.py'
            per_file[Path(path).name] += float(case.get('time', 0.0))
            kind = next((c.tag for c in case if c.tag in ('failure', 'error', 'skipped')), 'passed')
            outcome[kind] += 1
        cpu_per_file = defaultdict(float)
        cpu_file = Path(env[CPU_FILE_ENV])
        for line in (cpu_file.read_text().splitlines() if cpu_file.is_file() else []):
            name, seconds = line.split('\t')
            cpu_per_file[name] += float(seconds)
    total = sum(per_file.values())
    print()
    print(f'{"test file":<34} {"seconds":>8} {"CPU s":>8}')
    for name, seconds in sorted(per_file.items(), key=lambda kv: -kv[1]):
        print(f'{name:<34} {seconds:>8.1f} {cpu_per_file.get(name, float("nan")):>8.1f}')
    if setup_s is None:
        print(f'{"sum of test durations":<34} {total:>8.1f}   goal <= {GOAL_S:.0f} s: '
              f'{"met" if total <= GOAL_S else "NOT met"} ({total / GOAL_S:.2f}x the goal; fixture set-up not counted)')
    else:
        added = total + setup_s
        print(f'{"sum of test durations":<34} {total:>8.1f}')
        print(f'{"one-time fixture set-up":<34} {setup_s:>8.1f}   (unpack, venv, bytecode in a fresh cache folder)')
        print(f'{"what ROS 2 adds to CI":<34} {added:>8.1f}   goal <= {GOAL_S:.0f} s: '
              f'{"met" if added <= GOAL_S else "NOT met"} ({added / GOAL_S:.2f}x the goal)')
    print(f'{"wall time of pytest -m ros2":<34} {wall:>8.1f}   (collection of the whole suite included; '
          f'pytest says {float(suite.get("time", 0)):.1f} s)')
    print(f'{"CPU time (user + sys)":<34} {cpu:>8.1f}   of pytest and every node / CLI process it started (the nodes\' loops: per second of wall time);'
          f' on {os.cpu_count()} idle CPUs the run needs at least {cpu / (os.cpu_count() or 1):.0f} s')
    print(f'outcomes: {dict(outcome)}; load average before {load0[0]:.1f}, after {load1[0]:.1f} '
          f'(1 min), {load1[1]:.1f} (5 min) on {os.cpu_count()} CPUs')
    if outcome['skipped'] == sum(outcome.values()):
        print('every ROS 2 test skipped: no ROS 2 found (see tools/with_ros2.sh)')
    return code


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
