"""Issue 14, multi-host: the graphs across network-namespace hosts, with loss and link cuts (nftables).

Hosts (tools/netns_lab.py): ``robot`` (modules: vsa_cube_sim + module_bridge, or torque_arm_sim),
``workstation`` (planning: trajectory_planner, stiffness_optimizer, preset_lookup; or the servo)
and ``recorder`` (``vsa-cubebot record``), on one bridged subnet, each process using the shipped
example ``config/cyclonedds_unicast_peers.xml``. A second recorder on the robot host is the
reference: every message it has between the remote bag's first and last message of a topic must
be in the remote bag (reliable topics lose nothing). Needs root (ip netns, nftables); skipped
with the reason otherwise; CI runs as root.
"""

import hashlib
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from proc_util import fresh_domain

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / 'tools'))
sys.path.insert(0, str(REPO / 'bench'))
from netns_lab import Lab, lab_unavailable  # noqa: E402

pytestmark = [pytest.mark.integration, pytest.mark.slow]
PARAMS = str(REPO / 'config' / 'circle_drawing.yaml')
PY = sys.executable
ROBOT_TOPICS = ('/vsa_cubes/command', '/joint_states', '/vsa_cube_sim/measurements', '/vsa_cube_sim/pen_tip',
                '/vsa_cube_sim/contact_wrench', '/diagnostics')
PLAN_TOPICS = ('/circle/desired_path', '/circle/equilibrium_trajectory', '/circle/stiffness_trajectory',
               '/circle/preset_trajectory')
BEST_EFFORT = '/multihost/best_effort'
RECORDED = (*ROBOT_TOPICS, *PLAN_TOPICS, '/vsa_cube_sim/in_contact', BEST_EFFORT)


@pytest.fixture(scope='module')
def lab():
    reason = lab_unavailable()
    if reason:
        pytest.skip(reason)
    with Lab(['robot', 'workstation', 'recorder']) as lab:
        yield lab


def _domain():
    return str(fresh_domain())


def node(lab, host, name, domain, *params, config='unicast'):
    argv = [PY, '-m', f'vsa_cubebot_control.nodes.{name}', '--transport', 'dds', '--params-file', PARAMS]
    if params:
        argv.append('--ros-args')
        for p in params:
            argv += ['-p', p]
    env = lab.env(host, config=config)
    env['ROS_DOMAIN_ID'] = domain
    return lab.popen(host, argv, env)


def record(lab, host, domain, bag, topics=RECORDED):
    env = lab.env(host)
    env['ROS_DOMAIN_ID'] = domain
    return lab.popen(host, [PY, '-m', 'vsa_cubebot_control.cli', 'record', '-o', str(bag), '--transport', 'dds',
                            '--quiet', '--chunk-interval', '0.5', *topics], env)


def wait_line(proc, word, timeout=60.0):
    """Read the process's stderr until a line with ``word``; returns what was read."""
    seen = ''
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        seen += line
        if word in line:
            return seen
    raise AssertionError(f'no {word!r} within {timeout} s: {seen[-2000:]}')


def stop_all(procs, timeout=30):
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    out = {}
    for p in procs:
        try:
            _, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            _, err = p.communicate()
        out[p.pid] = (p.returncode, err)
    return out


def bag_messages(bag):
    from vsa_cubebot_control.bags.reader import BagReader
    by_topic = {}
    for m in BagReader(bag).messages():
        by_topic.setdefault(m.topic, []).append((m.log_time_ns, m.data))
    return by_topic


def missing_in_remote(local, remote):
    """Messages of ``local`` (reference, robot host) between the remote bag's first and last message
    that the remote bag does not have; and the size of that window."""
    rem = [hashlib.sha1(d).digest() for _, d in remote]
    loc = [hashlib.sha1(d).digest() for _, d in local]
    if not rem:
        return len(loc), len(loc)
    index = {h: i for i, h in enumerate(loc)}
    inside = [index[h] for h in rem if h in index]
    if not inside:
        return len(loc), len(loc)
    window = loc[min(inside):max(inside) + 1]
    have = set(rem)
    return sum(h not in have for h in window), len(window)


BE_TALKER = r'''
import sys, time
from vsa_cubebot_control.transport import QoS, create_transport
from vsa_cubebot_control.transport.messages import String
t = create_transport('best_effort_talker', backend='dds')
pub = t.create_publisher(String, sys.argv[1], QoS.SENSOR_DATA)
print('talker up', file=sys.stderr, flush=True)
i, period, nxt = 0, 1.0 / float(sys.argv[2]), time.monotonic()
while t.ok():
    pub.publish(String(data=str(i)))
    i += 1
    nxt += period
    t.spin_once(max(0.0, nxt - time.monotonic()))
'''


PHASES = (('warmup', 2.0, 0), ('clean', 6.0, 0), ('loss', 6.0, 10), ('settle', 1.5, 0))   # warmup: recorders subscribe
CUT_S, AFTER_CUT_S = 2.0, 4.5


@pytest.fixture(scope="module")
def drawing_run(lab, tmp_path_factory):
    """One run of the drawing graph split over robot / workstation, recorded on recorder (and on
    robot as the reference), through three phases after the plan arrived: 6 s clean, 6 s at 10 %
    random loss on every host, then a 2 s link cut of the workstation and 4.5 s after it.
    Returns the two bags' messages, the phase times (wall s) and the robot nodes' logs."""
    tmp_path = tmp_path_factory.mktemp('multihost')
    domain = _domain()
    procs, events = [], {}
    remote, local = tmp_path / 'remote.mcap', tmp_path / 'local.mcap'
    try:
        rec_remote = record(lab, 'recorder', domain, remote)
        rec_local = record(lab, 'robot', domain, local)
        procs += [rec_remote, rec_local]
        for p in (rec_remote, rec_local):
            wait_line(p, 'Ctrl-C to stop')
        env = lab.env('workstation')
        env['ROS_DOMAIN_ID'] = domain
        talker = lab.popen('workstation', [PY, '-c', BE_TALKER, BEST_EFFORT, '500'], env)
        procs.append(talker)
        robot = [node(lab, 'robot', 'vsa_cube_sim', domain), node(lab, 'robot', 'module_bridge', domain)]
        planning = [node(lab, 'workstation', 'trajectory_planner', domain, 'circle.period_s:=4.0'),
                    node(lab, 'workstation', 'stiffness_optimizer', domain),
                    node(lab, 'workstation', 'preset_lookup', domain)]
        procs += robot + planning
        wait_line(robot[1], 'plan 1:', timeout=120)            # the bridge has the plan from the workstation
        for name, seconds, loss in PHASES:
            for host in lab.hosts:
                lab.loss(host, loss)
            events[name] = (time.time(), time.time() + seconds)
            time.sleep(seconds)
        events['cut'] = time.time()
        lab.cut('workstation')
        time.sleep(CUT_S)
        events['restore'] = time.time()                         # just before the rules go
        lab.restore('workstation')
        time.sleep(AFTER_CUT_S)
        results = stop_all(robot + planning + [talker])
        time.sleep(1.0)
        results.update(stop_all([rec_remote, rec_local]))
        procs.clear()
        for proc in robot + planning:
            code, err = results[proc.pid]
            assert code == 0 and 'Traceback' not in err, err[-3000:]
        for proc in (rec_remote, rec_local):
            assert results[proc.pid][0] == 0, results[proc.pid][1][-2000:]
        yield {'local': bag_messages(local), 'remote': bag_messages(remote), 'events': events,
               'bridge_log': results[robot[1].pid][1], 'remote_bag': remote}
    finally:
        stop_all(procs)
        for host in lab.hosts:
            lab.restore(host)


def in_window(messages, window, margin_s=0.3):
    lo, hi = (window[0] + margin_s) * 1e9, (window[1] - margin_s) * 1e9
    return [(t, d) for t, d in messages if lo <= t <= hi]


def assert_reliable_complete(loc, rem, window):
    """Every reliable message the robot-host recorder got during ``window`` is in the remote bag."""
    report = {}
    for topic in ROBOT_TOPICS:
        mine = in_window(loc.get(topic, []), window)
        have = {d for _, d in rem.get(topic, [])}
        report[topic] = (sum(d not in have for _, d in mine), len(mine))
    print('reliable topics (missing in the remote bag / messages in the phase):', report)
    for topic, (missing, count) in report.items():
        assert count > (10 if topic == '/diagnostics' else 100) and missing == 0, (topic, missing, count)
    for topic in PLAN_TOPICS:                                  # latched plans: the same ones on both hosts
        assert rem.get(topic) and {d for _, d in rem[topic]} == {d for _, d in loc[topic]}, topic


def best_effort_loss(rem, window):
    seq = np.array(sorted(int(d[8:].split(b'\0')[0]) for _, d in in_window(rem.get(BEST_EFFORT, []), window)))
    span = seq[-1] - seq[0] + 1
    return 1.0 - len(np.unique(seq)) / span, int(span)


def assert_draws_the_papers_circle(rem, window):
    """The desired path is seed 000's circle (r 45 mm, centre (265, 0, 0) mm, plane y = 0) and,
    during ``window``, the pen went round it in the plane, in contact (its in-plane distance from
    the circle small; how small depends on how far the wall-clock simulator falls behind under load)."""
    from vsa_cubebot_control.transport import messages as msgs
    path = msgs.deserialize('nav_msgs/msg/Path', rem['/circle/desired_path'][-1][1])
    pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path.poses])
    assert len(pts) >= 50
    assert np.allclose(np.linalg.norm(pts - [0.265, 0.0, 0.0], axis=1), 0.045, atol=1e-9)
    assert np.allclose(pts[:, 1], 0.0, atol=1e-9)
    tips = []
    for _, data in in_window(rem['/vsa_cube_sim/pen_tip'], window):
        p = msgs.deserialize('geometry_msgs/msg/PointStamped', data).point
        tips.append([p.x, p.y, p.z])
    tips = np.array(tips)
    radial = np.hypot(tips[:, 0] - 0.265, tips[:, 2]) - 0.045          # in the plane y = 0
    angles = np.unwrap(np.arctan2(tips[:, 2], tips[:, 0] - 0.265))
    contact = [msgs.deserialize('std_msgs/msg/Bool', d).data for _, d in in_window(rem['/vsa_cube_sim/in_contact'], window)]
    print(f'pen tip: in-plane radial error rms {1e3 * np.sqrt(np.mean(radial ** 2)):.2f} mm, '
          f'{np.degrees(np.ptp(angles)):.0f} deg of the circle, contact {100 * np.mean(contact):.0f} %')
    assert np.sqrt(np.mean(radial ** 2)) < 0.005 and np.ptp(angles) > np.pi and np.mean(contact) > 0.9


def test_drawing_graph_across_three_hosts_records_every_reliable_message(drawing_run):
    run = drawing_run
    assert_reliable_complete(run['local'], run['remote'], run['events']['clean'])
    assert_draws_the_papers_circle(run['remote'], run['events']['clean'])
    loss, span = best_effort_loss(run['remote'], run['events']['clean'])
    print(f'best effort, no loss injected: {100 * loss:.1f} % of {span} lost')
    assert span > 1000 and loss < 0.03, (loss, span)


def test_ten_percent_loss_loses_no_reliable_message_and_counts_best_effort_loss(drawing_run):
    run = drawing_run
    assert_reliable_complete(run['local'], run['remote'], run['events']['loss'])
    loss, span = best_effort_loss(run['remote'], run['events']['loss'])
    print(f'best effort at 10 % packet loss: {100 * loss:.1f} % of {span} lost')
    assert span > 1000 and 0.05 < loss < 0.16, (loss, span)     # counted: about the injected 10 %


def test_link_cut_bridge_holds_then_resumes_on_the_relatched_plans(drawing_run):
    """Workstation cut for 2 s: the bridge (robot) holds its last safe reference with a WARN once
    the planning participant's lease (1 s) runs out; after the link is back the latched plans
    re-arrive and the bridge plays again within 2 s."""
    from vsa_cubebot_control.transport import messages as msgs
    run = drawing_run
    loc, ev = run['local'], run['events']
    cut_ns, restore_ns = ev['cut'] * 1e9, ev['restore'] * 1e9
    status = []
    for t_ns, data in loc['/diagnostics']:
        for st in msgs.deserialize('diagnostic_msgs/msg/DiagnosticArray', data).status:
            if st.name == 'module_bridge: playback':
                status.append((t_ns, st.level, st.message))
    hold = [t for t, level, msg in status if level == 1 and 'HOLD' in msg and t > cut_ns]
    assert hold, status[-20:]
    print(f'HOLD + WARN {(hold[0] - cut_ns) * 1e-9:.2f} s after the cut')
    assert hold[0] - cut_ns < 2.5e9 and 'holding the modules' in run['bridge_log']
    played = [t for t, level, msg in status if t > hold[0] and level == 0 and 'playing plan' in msg]
    assert played, status[-20:]
    print(f'playing again {(played[0] - restore_ns) * 1e-9:.2f} s after the link came back')
    assert played[0] - restore_ns < 2.0e9
    before = max(int(msg.split('playing plan ')[1].split()[0]) for t, level, msg in status
                 if t < cut_ns and 'playing plan' in msg)
    after = int(next(msg for t, level, msg in status if t == played[0] and 'playing plan' in msg)
                .split('playing plan ')[1].split()[0])
    assert after > before                # the bridge got the latched plan again (a new plan number)
    cmds = [(t, np.array(msgs.deserialize('trajectory_msgs/msg/JointTrajectory', d).points[0].positions))
            for t, d in loc['/vsa_cubes/command']]
    # held until the latched plan plays again: the hold may start late in the 2 s cut on a slow machine
    # (1.99 s once), so the window runs to the status that says the plan plays, not to the restore
    held = np.array([c for t, c in cmds if hold[0] + 0.1e9 < t < played[0] - 0.05e9])
    assert len(held) >= 2 and np.ptp(held, axis=0).max() == 0.0, (len(held), (played[0] - hold[0]) * 1e-9)
    moving = np.array([c for t, c in cmds if t > played[0] + 0.2e9])
    assert np.ptp(moving[:, :4], axis=0).max() > 1e-3               # playing again


def _diag(data, name):
    from vsa_cubebot_control.transport import messages as msgs
    for st in msgs.deserialize('diagnostic_msgs/msg/DiagnosticArray', data).status:
        if st.name == name:
            return st.level, st.message, {kv.key: kv.value for kv in st.values}
    return None


def test_servo_across_hosts_falls_back_within_its_watchdog_time_when_the_link_is_cut(lab, tmp_path):
    """torque_arm_sim (1 kHz) on the robot, cartesian_stiffness_servo on the workstation; cut the
    workstation: the servo's watchdog (arrival time, stale_timeout 50 ms) switches to gravity +
    damping within its watchdog time, and the arm simulator drops to zero torque after its own
    command_timeout (0.1 s). Both recorded on their own host (the link is cut)."""
    domain = _domain()
    ws_bag, robot_bag = tmp_path / 'ws.mcap', tmp_path / 'robot.mcap'
    procs = []
    try:
        topics = ('/diagnostics', '/effort_controller/commands', '/joint_states')
        recs = [record(lab, 'workstation', domain, ws_bag, topics), record(lab, 'robot', domain, robot_bag, topics)]
        procs += recs
        for p in recs:
            wait_line(p, 'Ctrl-C to stop')
        env_r, env_w = lab.env('robot'), lab.env('workstation')
        env_r['ROS_DOMAIN_ID'] = env_w['ROS_DOMAIN_ID'] = domain
        sim = lab.popen('robot', [PY, '-m', 'vsa_cubebot_control.nodes.torque_arm_sim', '--transport', 'dds'], env_r)
        servo = lab.popen('workstation', [PY, '-m', 'vsa_cubebot_control.nodes.cartesian_stiffness_servo',
                                          '--transport', 'dds', '--ros-args', '-p', 'torque_rate_limit:=.inf'], env_w)
        procs += [sim, servo]
        wait_line(servo, 'servoing with', timeout=120)
        time.sleep(3.0)                                        # servoing across the link
        cut = time.time()
        lab.cut('workstation')
        time.sleep(1.5)
        lab.restore('workstation')
        time.sleep(2.0)
        results = stop_all([sim, servo])
        time.sleep(0.5)
        results.update(stop_all(recs))
        procs.clear()
        for p in (sim, servo):
            code, err = results[p.pid]
            assert code == 0 and 'Traceback' not in err, err[-3000:]
    finally:
        stop_all(procs)
        lab.restore('workstation')
    ws, robot = bag_messages(ws_bag), bag_messages(robot_bag)
    servo_diag = [(t, _diag(d, 'cartesian_stiffness_servo')) for t, d in ws['/diagnostics']]
    servo_diag = [(t, s) for t, s in servo_diag if s is not None]
    before = [s for t, s in servo_diag if t < cut * 1e9]
    assert before and before[-1][2]['mode'] == 'servo', before[-3:]
    fallback = [(t, s) for t, s in servo_diag if t > cut * 1e9 and s[2]['mode'] == 'fallback']
    assert fallback, servo_diag[-5:]
    latency = fallback[0][0] * 1e-9 - cut
    print(f'servo fallback {1e3 * latency:.0f} ms after the cut: {fallback[0][1][1]}')
    age = float(fallback[0][1][1].split('no joint state received for ')[1].split(' s')[0])
    assert age < 0.05 + 0.005 + 0.045    # the servo's own clock: stale_timeout + a 5 ms watchdog tick + load
    assert latency < 1.0                 # as seen by the recorder: + applying the cut (4 nft calls) + delivery, loaded
    resumed = [t for t, s in servo_diag if t > fallback[0][0] and s[2]['mode'] == 'servo']
    assert resumed                                             # and servoing again once the link is back
    sim_diag = [(t, _diag(d, 'torque_arm_sim')) for t, d in robot['/diagnostics']]
    stale = [t for t, s in sim_diag if s and t > cut * 1e9 and 'stale' in s[1]]
    assert stale and stale[0] * 1e-9 - cut < 0.1 + 0.6         # command_timeout + its diagnostics period


def test_default_loopback_config_refuses_a_participant_on_another_host(lab, tmp_path):
    """The default (CYCLONEDDS_URI unset: config/cyclonedds_loopback.xml) on the robot; a peer on the
    workstation configured to reach the robot (unicast peers). Neither discovers the other and no
    data crosses either way, although the workstation's packets do arrive (nftables counter) and
    the robot's receive sockets are bound on 0.0.0.0 (what the README says is exposed)."""
    domain = _domain()
    script = r'''
import os, subprocess, sys, time
from vsa_cubebot_control.transport import QoS, create_transport
from vsa_cubebot_control.transport.messages import String
t = create_transport(sys.argv[1], backend='dds')
got = set()
t.create_subscription(String, '/chatter', lambda m: got.add(m.data), QoS.STREAM)
pub = t.create_publisher(String, '/chatter', QoS.STREAM)
end = time.monotonic() + float(sys.argv[2])
sockets = ''
while time.monotonic() < end:
    pub.publish(String(data=sys.argv[1]))
    t.spin_once(0.05)
    if not sockets:
        sockets = subprocess.run(['ss', '-uanp'], capture_output=True, text=True).stdout
print('NODES', sorted(n for n, _ in t.get_node_names_and_namespaces()))
print('GOT', sorted(got))
for line in sockets.splitlines():
    if f'pid={os.getpid()},' in line:
        print('SOCKET', line.split()[3])
'''
    env_r = lab.env('robot', config='loopback')
    env_w = lab.env('workstation')
    env_r['ROS_DOMAIN_ID'] = env_w['ROS_DOMAIN_ID'] = domain
    lab._nft('robot', 'add rule inet vsa input iifname eth0 udp dport 7400-65535 counter')
    try:
        a = lab.popen('robot', [PY, '-c', script, 'robot_node', '6'], env_r)
        b = lab.popen('workstation', [PY, '-c', script, 'workstation_node', '6'], env_w)
        out_a, err_a = a.communicate(timeout=120)
        out_b, err_b = b.communicate(timeout=120)
        counters = lab.counters('robot')
    finally:
        lab.restore('robot')
    print(out_a, out_b, sep='\n')
    assert "NODES ['robot_node']" in out_a and "GOT ['robot_node']" in out_a, out_a + err_a
    assert "NODES ['workstation_node']" in out_b and "GOT ['workstation_node']" in out_b, out_b + err_b
    packets = int(counters.split('counter packets ')[1].split()[0])
    assert packets > 10, counters                              # the workstation did try to reach it
    sockets = [line.split()[1] for line in out_a.splitlines() if line.startswith('SOCKET')]
    assert sorted(s.rsplit(':', 1)[0] for s in sockets) == ['0.0.0.0', '0.0.0.0', '127.0.0.1'], sockets


@pytest.mark.parametrize('config', ['shipped', 'slow_repair'])
def test_servo_loop_on_a_lossy_loopback_loses_single_cycles_not_a_repair_time(lab, tmp_path, config):
    """The closed loop of bench/bench_servo_loop.py (torque_arm_sim + cartesian_stiffness_servo, 1 kHz,
    the package's default loopback Cyclone config) on one host whose ``lo`` drops 1 % of the UDP
    datagrams (joint states, commands, discovery). Both nodes read their 1 kHz stream best effort,
    the newest sample only (QoS.LATEST), so a lost datagram costs the loop a cycle or a few. With
    reliable readers one loss held every later sample back until Cyclone's heartbeat-driven repair
    (100 ms with this config): stalls of ~100 missed cycles in a row, several per 10 s (session 7,
    doc/servo_nodes.md; on a quiet loopback without nftables, ~1 run of 30 s in 24). ``shipped``: the
    default config, whose 10 ms heartbeat also bounds a reliable reader's wait; ``slow_repair``: the
    same without that block (Cyclone's own 100 ms, as a user's config may have): the best-effort
    readers alone must keep the stalls short."""
    runs = tmp_path / 'runs.npz'
    shipped = REPO / 'config' / 'cyclonedds_loopback.xml'
    dds_config = tmp_path / 'cyclonedds_slow_repair.xml'
    text = shipped.read_text()
    dds_config.write_text(re.sub(r'<Internal>.*?</Internal>', '', text, flags=re.S) if config == 'slow_repair' else text)
    assert config == 'shipped' or 'HeartbeatInterval' not in dds_config.read_text()
    lab._nft('robot', 'add rule inet vsa input iifname lo meta l4proto udp numgen random mod 100 < 1 counter drop')
    try:
        res = lab.run('robot', [PY, str(REPO / 'bench' / 'bench_servo_loop.py'), '--modes', 'normal', '--transports',
                                'dds', '--partners', 'servo', '--rounds', '1', '--seconds', '10', '--save-runs', str(runs),
                                '--dds-config', str(dds_config),
                                '--plot', str(tmp_path / 'latency.png')], lab.env('robot', config='loopback'), timeout=300)
        dropped = [int(n) for n in re.findall(r'counter packets (\d+)', lab.counters('robot'))]
    finally:
        lab.restore('robot')
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-2000:]
    assert sum(dropped) > 100, dropped                          # the loss was there
    import bench_servo_loop                                     # (bench/: its stall grouping and saved runs)
    (run,), = bench_servo_loop.load_runs([runs])[0].values()
    checked, missed = int(run['checked']), int(run['missed'])
    longest = max(bench_servo_loop.stall_sizes(run['missed_stamps_ns']), default=0)
    print(f'{checked} cycles, {missed} missed ({100 * missed / checked:.2f} %), longest stall {longest} cycles, '
          f'datagrams dropped {dropped}')
    assert checked > 8000
    assert longest < 30, longest                                # never a repair time (~100 ms) in a row
    assert missed / checked < 0.1                                 # (~2 % of the cycles lose one of two hops)
