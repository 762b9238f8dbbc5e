"""Publish-to-receive latency of the dds and ros (rclpy) transports on loopback, between two processes.

A talker process publishes a 7-joint sensor_msgs/JointState at 1 kHz for 10 s (header.stamp =
wall time just before publish); a listener process takes each sample in its spin loop and
records now - stamp (same machine clock). Run once with reliable and once with best-effort
QoS (keep-last 10, plus reliable keep-last 100), first with normal scheduling, then with both processes at SCHED_FIFO
priority 20 (``VSA_CUBEBOT_RT_PRIORITY=20``, what a real-time deployment would use; needs root or
CAP_SYS_NICE, otherwise the nodes log that it was not applied). Goal: p99 < 1 ms, no loss on
reliable QoS. Each case runs on every transport of ``--transports`` (default dds,ros where rclpy
imports: run through ``bash tools/with_ros2.sh``), one after the other, and prints ros/dds ratios.

    PYTHONPATH=. /work/venv/bin/python bench/bench_transport.py [--seconds 10] [--rate 1000] [--transports dds,ros]
"""

import argparse
import os
import random
import subprocess
import sys

from latency_run import latency_run, latency_summary

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(reliability: str, seconds: float, rate: float, env: dict, depth: int = 10, transport: str = 'dds') -> dict:
    count = int(seconds * rate)
    def start(argv):
        return subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    lat, err = latency_run(start, transport, reliability, depth, rate, count, timeout=seconds + 20, on_started=lambda: print(
        f'  {transport} {reliability} depth {depth}: publishing {count} messages at {rate:.0f} Hz ...', flush=True))
    if not lat:   # the listener received nothing in time: a row of its own, not the end of the run
        print(f'  {transport}: the listener received nothing: {err.strip().splitlines()[-1:]}', flush=True)
    summary = latency_summary(lat)
    return {'n': summary['n'], 'lost': count - summary['n'], 'p50': summary['p50'], 'p99': summary['p99'],
            'max': summary['max']}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    parser.add_argument('--no-rt', action='store_true', help='skip the SCHED_FIFO runs')
    parser.add_argument('--transports', default=None,
                        help="comma list of dds, ros (rclpy); default dds,ros where rclpy imports, else dds")
    args = parser.parse_args()
    sys.path.insert(0, HERE)
    from vsa_cubebot_control.transport.select import rclpy_available
    transports = [t.strip() for t in (args.transports or ('dds,ros' if rclpy_available() else 'dds')).split(',')
                  if t.strip()]
    if not transports or any(t not in ('dds', 'ros') for t in transports):
        parser.error('--transports takes dds and/or ros')
    if 'ros' in transports and not rclpy_available():
        parser.error('--transports ros: rclpy does not import (source ROS 2 first, e.g. bash tools/with_ros2.sh ...)')
    env = dict(os.environ)
    env['ROS_DOMAIN_ID'] = str(random.SystemRandom().randint(1, 200))
    env['PYTHONPATH'] = HERE + os.pathsep + env.get('PYTHONPATH', '')
    env['CYCLONEDDS_URI'] = 'file://' + os.path.join(HERE, 'config', 'cyclonedds_loopback.xml')  # both on loopback
    print(f'{" and ".join(transports)} transport latency (ros = rclpy + rmw_cyclonedds_cpp), 7-joint JointState, '
          f'{args.rate:.0f} Hz for {args.seconds:.0f} s, two processes, loopback (domain {env["ROS_DOMAIN_ID"]}, '
          f'{os.cpu_count()} CPUs)')
    env.pop('VSA_CUBEBOT_RT_PRIORITY', None)
    results = {}
    cases = [('normal', 'reliable', 10), ('normal', 'best_effort', 10), ('normal', 'reliable', 100)]
    if not args.no_rt:
        cases += [('fifo20', 'reliable', 10), ('fifo20', 'best_effort', 10)]
    for sched, q, depth in cases:
        run_env = dict(env, VSA_CUBEBOT_RT_PRIORITY='20') if sched == 'fifo20' else env
        for tr in transports:
            results[(sched, q, depth, tr)] = run(q, args.seconds, args.rate, run_env, depth, tr)
    print(f'{"transport":<9} {"sched":<7} {"QoS":<12} {"depth":>5} {"received":>9} {"lost":>6} {"p50 ms":>8} '
          f'{"p99 ms":>8} {"max ms":>8} {"p99/1ms goal":>13}')
    for (sched, q, depth, tr), r in results.items():
        verdict = ''
        if q == 'reliable':
            verdict = '  goal met' if r['p99'] < 1.0 and r['lost'] == 0 else '  goal NOT met'
        print(f'{tr:<9} {sched:<7} {q:<12} {depth:>5d} {r["n"]:>9d} {r["lost"]:>6d} {r["p50"]:>8.3f} {r["p99"]:>8.3f} '
              f'{r["max"]:>8.3f} {r["p99"] / 1.0:>13.2f}{verdict}')
    if set(transports) == {'dds', 'ros'}:
        print()
        print(f'{"ros / dds":<9} {"sched":<7} {"QoS":<12} {"depth":>5} {"p50":>8} {"p99":>8} {"max":>8} {"lost ros-dds":>13}')
        for sched, q, depth in cases:
            a, b = results[(sched, q, depth, 'ros')], results[(sched, q, depth, 'dds')]
            print(f'{"":<9} {sched:<7} {q:<12} {depth:>5d} {a["p50"] / b["p50"]:>8.2f} {a["p99"] / b["p99"]:>8.2f} '
                  f'{a["max"] / b["max"]:>8.2f} {a["lost"] - b["lost"]:>13d}')
    print('goal: reliable p99 < 1 ms and no loss. With KEEP_LAST n a reliable reader still drops the oldest '
          'samples if its process stalls for more than n ms (DDS/ROS semantics), hence the depth-100 row.')
    return 0


if __name__ == '__main__':
    sys.exit(main())
