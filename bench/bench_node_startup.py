"""Start-up cost of every node process, per backend: from process start to "ready" (the line
``run_node`` logs once the node is built, ``started on the <backend> transport``), wall and CPU
seconds, and where the import time goes (``python -X importtime``: each module's own time, summed
per top-level package).

Every test and the demo start many node processes (about 45 for the four demos of
test/test_ros2_graphs.py), so their start-up is a large share of the ROS 2 tests' time. Give one or
more trees with ``--repo`` (default: this one) to compare them side by side in one run, e.g. main
against a branch: the runs are interleaved (tree A, tree B, A, B, ...) so that the machine's load
falls on both alike, and the table prints each tree's median and the ratio to the first tree.

    bash tools/with_ros2.sh .venv/bin/python bench/bench_node_startup.py [--repo /work/main --repo .]
        [--nodes cartesian_stiffness_servo,torque_arm_sim] [--transports ros,dds] [--reps 3]

Without ROS 2 sourced (rclpy does not import) only the dds backend is measured.
"""

import argparse
import ast
import os
import random
import re
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

from process_cpu import cpu_ns  # (bench/, this script's folder)

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))
from vsa_cubebot_control.launcher import READY_MARK  # noqa: E402  (what run_node logs once a node is built)
#: packages the import breakdown names (the rest is summed as "other")
NAMED = ('vsa_cubebot_control', 'cyclonedds', 'rclpy', 'rosidl', 'msgs', 'scipy', 'pinocchio', 'numpy', 'yaml')
#: the parameter file (config/) each node starts with, as test_ros2_packaging.py's `ros2 run` of it;
#: a node not named here gets the drawing graph's file
SERVO_PARAMS = {'cartesian_stiffness_servo': 'cartesian_stiffness_servo.yaml', 'servo_markers':
                'cartesian_stiffness_servo.yaml', 'torque_arm_sim': 'torque_arm_sim.yaml'}
DRAWING_PARAMS = 'circle_drawing.yaml'
_IMPORT_LINE = re.compile(r'^import time:\s+(\d+) \|\s+(\d+) \| (\s*)(\S+)')


def setup_py_nodes(repo: Path) -> list:
    """The node executables ``repo``'s setup.py declares (its NODES tuple, read without running it)."""
    tree = ast.parse((repo / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, 'id', None) == 'NODES' for t in node.targets):
            return list(ast.literal_eval(node.value))
    raise SystemExit(f'{repo}/setup.py has no NODES tuple')


def package_of(module: str) -> str:
    """The breakdown's group of a module: its top-level package; ``*_msgs`` / ``*_interfaces``
    (rosidl-generated message packages) as ``msgs``, ``rosidl_*`` / ``rpyutils`` as ``rosidl``."""
    top = module.split('.', 1)[0]
    if top.endswith(('_msgs', '_interfaces')):
        return 'msgs'
    if top.startswith('rosidl') or top in ('rpyutils', 'rcl_interfaces'):
        return 'rosidl'
    return top if top in NAMED else 'other'


def start_once(repo: Path, node: str, transport: str, importtime: bool, timeout: float = 120.0) -> dict:
    """One node process of ``repo`` on ``transport`` (fresh random domain, loopback only) until it logs
    READY_MARK; then SIGINT. {'wall': s, 'cpu': s, 'imports': {package: s}} (imports only with
    ``importtime``)."""
    env = dict(os.environ)
    env['PYTHONPATH'] = str(repo) + os.pathsep + env.get('PYTHONPATH', '')
    env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 200))
    env['CYCLONEDDS_URI'] = 'file://' + str(repo / 'config' / 'cyclonedds_loopback.xml')
    env.pop('PYTHONDONTWRITEBYTECODE', None)
    cmd = [sys.executable, *(['-X', 'importtime'] if importtime else []), '-m', f'vsa_cubebot_control.nodes.{node}',
           '--transport', transport, '--params-file',
           str(repo / 'config' / SERVO_PARAMS.get(node, DRAWING_PARAMS))]
    lines, ready = [], threading.Event()
    t0 = time.monotonic()
    # `python -m` puts the working directory first on sys.path: run each node from its own tree
    proc = subprocess.Popen(cmd, env=env, cwd=repo, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            stdin=subprocess.DEVNULL)

    def read():
        for line in proc.stdout:
            if not ready.is_set():
                lines.append(line)
                if READY_MARK in line:
                    ready.set()
    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    got = ready.wait(timeout)
    wall, cpu = time.monotonic() - t0, cpu_ns(proc.pid) * 1e-9
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    reader.join(10)
    if not got:
        raise SystemExit(f'{repo} {node} on {transport}: not ready in {timeout} s:\n{"".join(lines)[-3000:]}')
    imports = defaultdict(float)
    for line in lines:
        m = _IMPORT_LINE.match(line)
        if m:
            imports[package_of(m[4])] += int(m[1]) * 1e-6
    return {'wall': wall, 'cpu': cpu, 'imports': dict(imports)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--repo', action='append', type=Path,
                        help='a source tree to measure (repeatable; the first is the reference); default this one')
    parser.add_argument('--nodes', default='', help='comma list of nodes (default: every node of setup.py)')
    parser.add_argument('--transports', default='', help="comma list of 'ros' and 'dds' (default both where rclpy "
                        'imports, else dds)')
    parser.add_argument('--reps', type=int, default=3, help='timed starts per node, backend and tree (default 3)')
    args = parser.parse_args(argv)
    repos = [r.resolve() for r in (args.repo or [REPO])]
    nodes = [n for n in args.nodes.split(',') if n] or setup_py_nodes(repos[0])
    try:
        import rclpy  # noqa: F401
        have_rclpy = True
    except Exception:  # ImportError, or a broken ROS environment
        have_rclpy = False
    transports = [t for t in args.transports.split(',') if t] or (['ros', 'dds'] if have_rclpy else ['dds'])
    if 'ros' in transports and not have_rclpy:
        parser.error('--transports ros: rclpy does not import (run through tools/with_ros2.sh)')
    if args.reps < 1:
        parser.error('--reps must be >= 1')
    names = [str(r) for r in repos]
    print(f'trees: {", ".join(f"[{i}] {n}" for i, n in enumerate(names))}; {len(nodes)} nodes x '
          f'{len(transports)} backends x {args.reps} timed starts + 1 -X importtime start each; '
          f'load average {" ".join(f"{v:.1f}" for v in os.getloadavg())}, {os.cpu_count()} CPUs', flush=True)
    timed = defaultdict(list)          # (node, transport, tree index) -> [run]
    breakdown = {}
    total = len(nodes) * len(transports) * (args.reps + 1) * len(repos)
    done = 0
    for node in nodes:
        for transport in transports:
            for rep in range(args.reps + 1):
                for i, repo in enumerate(repos):     # interleaved: the load falls on every tree alike
                    run = start_once(repo, node, transport, importtime=rep == args.reps)
                    done += 1
                    if rep == args.reps:
                        breakdown[node, transport, i] = run['imports']
                    else:
                        timed[node, transport, i].append(run)
                    print(f'\r  {done}/{total} starts ({node} on {transport})' + ' ' * 20, end='', flush=True)
    print()

    def med(node, transport, i, key):
        return statistics.median(r[key] for r in timed[node, transport, i])
    head = f'{"node":28s} {"backend":7s}' + ''.join(f' {f"[{i}] wall s":>10s} {f"[{i}] CPU s":>9s}'
                                                     for i in range(len(repos)))
    if len(repos) > 1:
        head += ''.join(f' {f"CPU [{i}]/[0]":>12s}' for i in range(1, len(repos)))
    print(f'\nstart-up to ready, median of {args.reps} (wall, and CPU of all the process\'s threads):')
    print(head)
    sums = defaultdict(float)
    for node in nodes:
        for transport in transports:
            row = f'{node:28s} {transport:7s}'
            for i in range(len(repos)):
                w, c = med(node, transport, i, 'wall'), med(node, transport, i, 'cpu')
                sums[transport, i, 'wall'] += w
                sums[transport, i, 'cpu'] += c
                row += f' {w:10.2f} {c:9.2f}'
            for i in range(1, len(repos)):
                row += f' {med(node, transport, i, "cpu") / med(node, transport, 0, "cpu"):12.2f}'
            print(row)
    for transport in transports:
        row = f'{"sum of the medians":28s} {transport:7s}'
        for i in range(len(repos)):
            row += f' {sums[transport, i, "wall"]:10.2f} {sums[transport, i, "cpu"]:9.2f}'
        for i in range(1, len(repos)):
            row += f' {sums[transport, i, "cpu"] / sums[transport, 0, "cpu"]:12.2f}'
        print(row)
    print('\nimport time by package (s, each module\'s own time under -X importtime, one start, until ready):')
    groups = list(NAMED) + ['other']
    print(f'{"node":28s} {"backend":7s} {"tree":4s}' + ''.join(f' {g[:10]:>10s}' for g in groups) + f' {"total":>7s}')
    for node in nodes:
        for transport in transports:
            for i in range(len(repos)):
                imports = breakdown[node, transport, i]
                print(f'{node:28s} {transport:7s} {f"[{i}]":4s}' + ''.join(f' {imports.get(g, 0.0):10.3f}' for g in groups)
                      + f' {sum(imports.values()):7.3f}')
    print(f'load average after: {" ".join(f"{v:.1f}" for v in os.getloadavg())}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
