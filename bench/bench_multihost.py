"""dds latency and delivery across two network-namespace hosts, beside loopback, with and without loss.

One run, side by side: a 7-joint sensor_msgs/JointState at 1 kHz (demo_nodes talker -> listener,
one-way latency from header.stamp, the same machine clock) for ``--seconds`` s in each case:

- loopback: both processes in one namespace host, the default loopback-only configuration;
- two hosts: talker on "workstation", listener on "robot" (veth + bridge, the shipped
  config/cyclonedds_unicast_peers.xml), no loss;
- two hosts at 10 % random loss on every host's ingress (nftables ``numgen random``), reliable and
  best effort.

Reliable runs use a listener depth of 1000 so that only the network, not a descheduled listener,
could lose samples; the talker's writer keeps >= 1000 samples (``QoS.for_writer``). Needs root
(ip netns, nftables; see tools/netns_lab.py), otherwise it says so and exits 0.

    PYTHONPATH=. .venv/bin/python bench/bench_multihost.py [--seconds 10] [--rate 1000]
"""

import argparse
import os
import random
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'tools'))
from netns_lab import Lab, lab_unavailable  # noqa: E402

from latency_run import latency_run, latency_summary  # noqa: E402

def run_case(lab: Lab, talker_host: str, listener_host: str, config: str, reliability: str, seconds: float,
             rate: float) -> dict:
    count = int(seconds * rate)
    domain = str(random.SystemRandom().randint(1, 200))
    depth = 1000 if reliability == 'reliable' else 10
    envs = {h: dict(lab.env(h, config=config), ROS_DOMAIN_ID=domain) for h in (talker_host, listener_host)}
    hosts = iter((listener_host, talker_host))     # latency_run starts the listener first

    def start(argv):
        host = next(hosts)
        return lab.popen(host, argv, envs[host])

    lat, err = latency_run(start, 'dds', reliability, depth, rate, count, timeout=seconds + 30, settle=1.5,
                           stop_timeout=15)
    if not lat:
        print(f'    the listener received nothing: {err.strip().splitlines()[-1:]}', flush=True)
    summary = latency_summary(lat)
    return {'n': summary['n'], 'sent': count, 'p50': summary['p50'], 'p99': summary['p99'], 'max': summary['max']}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--seconds', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=1000.0)
    args = parser.parse_args()
    reason = lab_unavailable()
    if reason:
        print(f'bench_multihost: skipped: {reason}')
        return 0
    cases = [('loopback (one host)', 'robot', 'robot', 'loopback', 'reliable', 0),
             ('two hosts', 'workstation', 'robot', 'unicast', 'reliable', 0),
             ('two hosts', 'workstation', 'robot', 'unicast', 'best_effort', 0),
             ('two hosts, 10 % loss', 'workstation', 'robot', 'unicast', 'reliable', 10),
             ('two hosts, 10 % loss', 'workstation', 'robot', 'unicast', 'best_effort', 10)]
    print(f'dds latency, 7-joint JointState at {args.rate:.0f} Hz for {args.seconds:.0f} s per case, '
          f'network-namespace hosts (veth + bridge), {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}')
    results = []
    with Lab(['robot', 'workstation']) as lab:
        for k, (label, talker, listener, config, rel, loss) in enumerate(cases, 1):
            for host in lab.hosts:
                lab.loss(host, loss)
            print(f'  [{k}/{len(cases)}] {label}, {rel} ...', flush=True)
            results.append((label, rel, run_case(lab, talker, listener, config, rel, args.seconds, args.rate)))
    print(f'{"case":<22} {"QoS":<12} {"received":>9} {"delivered":>10} {"p50 ms":>8} {"p99 ms":>8} {"max ms":>8}')
    for label, rel, r in results:
        print(f'{label:<22} {rel:<12} {r["n"]:>9d} {100.0 * r["n"] / r["sent"]:>9.2f}% {r["p50"]:>8.3f} '
              f'{r["p99"]:>8.3f} {r["max"]:>8.3f}')
    by = {(label, rel): r for label, rel, r in results}
    loop, two = by[('loopback (one host)', 'reliable')], by[('two hosts', 'reliable')]
    lossy = by[('two hosts, 10 % loss', 'reliable')]
    be_lossy = by[('two hosts, 10 % loss', 'best_effort')]
    print(f'ratios: p99 two hosts / loopback {two["p99"] / loop["p99"]:.2f}; p99 at 10 % loss / no loss '
          f'{lossy["p99"] / two["p99"]:.2f}; reliable delivery at 10 % loss {100.0 * lossy["n"] / lossy["sent"]:.2f} % '
          f'(goal 100 %), best effort {100.0 * be_lossy["n"] / be_lossy["sent"]:.1f} %')
    return 0


if __name__ == '__main__':
    sys.exit(main())
