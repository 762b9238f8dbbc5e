"""Graph integration, module bridge and simulator: real processes on the dds backend (random domain).

The bridge plays a plan to vsa_cube_sim; bad plans / commands are rejected and never sent; the
fixed-stiffness override commands one preset on every joint; when the plan's publisher goes away
the bridge holds the last reference and says so; a simulated module that stops answering is
ERROR in diagnostics while everything keeps running; the serial path drives 4 emulated modules
on a pseudo-terminal.
"""

import math

import numpy as np
import pytest

from graph_util import ParamClient, Probe, domain_fixtures, spawn_node
from proc_util import fresh_domain, stop
from vsa_cubebot_control.nodes._joint_names import preset_names, shaft_names
from vsa_cubebot_control.nodes._trajectory_msgs import trajectory_msg
from vsa_cubebot_control.transport import QoS
from vsa_cubebot_control.transport.messages import JointState, JointTrajectory

pytestmark = pytest.mark.integration

DOMAIN = fresh_domain()
PRESET, CMD = '/circle/preset_trajectory', '/vsa_cubes/command'
NAMES = shaft_names() + preset_names()


env, probe = domain_fixtures(DOMAIN)


def plan_values(n=40, preset=0.5):
    """A plan with presets and equilibria in range (|eq| <= 2.876 rad position limit - preset: the
    bridge range-checks every command, issue 14), q3 constant."""
    t = np.arange(n) * 0.1
    q = np.column_stack([0.2 * np.sin(t), 1.2 + 0.1 * np.cos(t), -1.64 + 0 * t, -1.77 + 0.2 * np.sin(t)])
    p = np.full((n, 4), preset)
    return t, q, p


def commands(probe):
    return [np.array(m.points[0].positions) for m in probe.msgs.get(CMD, [])]


@pytest.mark.slow
def test_bridge_plays_rejects_bad_plans_and_holds_when_input_stops(env, probe):
    bridge = spawn_node(env, 'module_bridge', 'gravity_compensation:=false')
    try:
        probe.listen(JointTrajectory, CMD, QoS.COMMAND)
        probe.listen_diagnostics()
        planner = Probe(DOMAIN, 'fake_lookup')
        pub = planner.t.create_publisher(JointTrajectory, PRESET, QoS.PLAN)
        t, q, p = plan_values()
        pub.publish(trajectory_msg(NAMES, t, np.hstack([q, p])))
        assert probe.wait(lambda: len(commands(probe)) > 50, 30)
        cmds = np.array(commands(probe))
        assert cmds.shape[1] == 8
        assert np.allclose(cmds[:, 4:], 0.5)  # presets as planned (gravity compensation off)
        assert np.all(np.abs(cmds[:, 2] + 1.64) < 1e-9)  # q3 interpolated exactly
        assert cmds[:, 0].std() > 1e-3  # the plan is being played (q1 moves)
        # bad plans: NaN, wrong length, preset beyond the firmware limit -> rejected, never sent
        bad = trajectory_msg(NAMES, t, np.hstack([q, p]))
        bad.points[5].positions[6] = float('nan')
        short = trajectory_msg(NAMES, t, np.hstack([q, p]))
        short.points[1].positions = short.points[1].positions[:7]
        over = trajectory_msg(NAMES, t, np.hstack([q, np.full_like(p, 2.0)]))  # 2 rad > 0.767 rad limit
        for msg, word in ((bad, 'finite'), (short, 'positions'), (over, 'firmware limit')):
            pub.publish(msg)
            assert planner.wait(lambda: False, 0.01) or probe.wait(
                lambda: (s := probe.last_diag('module_bridge: playback')) is not None and s.level == 2
                and word in s.message, 10), word
        probe.msgs[CMD].clear()
        probe.wait(lambda: len(commands(probe)) > 40, 10)
        cmds = np.array(commands(probe))
        assert np.all(np.isfinite(cmds)) and np.allclose(cmds[:, 4:], 0.5)  # still the last good plan
        # the plan's publisher goes away -> HOLD at the last reference, WARN
        probe.msgs[CMD].clear()
        probe.wait(lambda: len(commands(probe)) > 20, 10)  # still playing right before
        planner.close()
        assert probe.wait(lambda: (s := probe.last_diag('module_bridge: playback')) is not None
                          and s.level == 1 and 'HOLD' in s.message, 10)
        n_hold = len(commands(probe))
        probe.wait(lambda: len(commands(probe)) > n_hold + 30, 10)
        cmds = np.array(commands(probe))
        held = cmds[n_hold:]
        assert len(held) > 30 and np.ptp(held, axis=0).max() == 0.0  # constant ...
        moving = np.flatnonzero(np.any(np.diff(cmds, axis=0) != 0.0, axis=1))
        assert len(moving) > 10  # ... after the plan was played (q1 moving) ...
        k = moving[-1]
        assert np.array_equal(cmds[k + 1], held[0])  # ... and it is the reference that was playing:
        assert np.abs(cmds[k + 1] - cmds[k]).max() < 0.05  # one tick on from the last one, no jump
        assert np.allclose(held[0][4:], 0.5) and q.min(axis=0)[0] <= held[0][0] <= q.max(axis=0)[0]
        held_diag = probe.last_diag('module_bridge: playback')
        ref = [float(v) for v in {kv.key: kv.value for kv in held_diag.values}['reference'].strip('[]').split(',')]
        assert np.allclose(ref, held[0], atol=1e-5)  # and /diagnostics reports what is held
        assert bridge.poll() is None
    finally:
        code, _, err = stop(bridge)
    assert code == 0, err[-2000:]
    assert 'holding the modules' in err and 'Traceback' not in err


@pytest.mark.slow
def test_fixed_stiffness_override_and_unanswering_module(env, probe):
    from vsa_cubebot_control.vsa.module_config import load_vsa_config
    spec = load_vsa_config().joint_modules()[0]
    expected = float(spec.lookup.preset(11.59).preset)  # seed 000's maximum stiffness
    sim = spawn_node(env, 'vsa_cube_sim', 'unresponsive_modules:=[3]', 'unresponsive_after_s:=1.0')
    bridge = spawn_node(env, 'module_bridge', 'fixed_stiffness_nm_per_rad:=11.59')
    try:
        probe.listen(JointTrajectory, CMD, QoS.COMMAND)
        probe.listen(JointState, '/joint_states', QoS.STREAM)
        probe.listen_diagnostics()
        pub = probe.t.create_publisher(JointTrajectory, PRESET, QoS.PLAN)
        t, q, p = plan_values(preset=0.47)
        pub.publish(trajectory_msg(NAMES, t, np.hstack([q, p])))
        assert probe.wait(lambda: probe.count('/joint_states') > 20, 40)
        cmds = np.array(commands(probe))
        assert np.allclose(cmds[:, 4:], expected, atol=1e-12)  # one preset for every joint, not the plan's
        # switch to all-minimum at run time (trial II) over the parameter services; out of range refused
        client = ParamClient(DOMAIN, '/module_bridge')
        ok, reason = client.set('fixed_stiffness_nm_per_rad', 20.0, 'double')
        assert not ok and 'usable range' in reason, reason
        assert client.set('fixed_stiffness_nm_per_rad', 3.35, 'double') == (True, '')
        low = float(spec.lookup.preset(3.35).preset)
        probe.msgs[CMD].clear()
        assert probe.wait(lambda: len(commands(probe)) > 5 and np.allclose(commands(probe)[-1][4:], low), 15)
        names = set(probe.msgs['/joint_states'][-1].name)
        assert {'cube1_motor_1_joint', 'cube1_motor_2_joint', 'cube1_shaft_joint'} <= names
        # module 3 stops answering at t = 1 s: ERROR for it, OK for the others, nobody crashes
        assert probe.wait(lambda: (s := probe.last_diag('module_bridge: cube3')) is not None
                          and s.level == 2 and 'not answering' in s.message, 30)
        assert probe.wait(lambda: probe.last_diag('module_bridge: cube1').level == 0, 10)
        assert 'cube3_shaft_joint' not in probe.msgs['/joint_states'][-1].name
        assert sim.poll() is None and bridge.poll() is None
    finally:
        c1, _, e1 = stop(bridge)
        c2, _, e2 = stop(sim)
    assert c1 == 0 and c2 == 0, e1[-1500:] + e2[-1500:]
    assert 'Traceback' not in e1 + e2


@pytest.mark.slow
def test_bridge_gravity_compensation_balances_gravity_and_can_be_switched_off(env, probe):
    """With compensation on (the default) the equilibrium commanded for a held pose q is shifted so
    that the springs at the commanded preset carry the arm's weight at q (elastic model of the
    module issue; gravity torque as dV/dq by finite differences of the potential); off: eq = q."""
    from vsa_cubebot_control.arm.gravity import gravity_potential
    from vsa_cubebot_control.config_files import load_parameters, share_file
    from vsa_cubebot_control.design_setup import load_chain, load_links
    from vsa_cubebot_control.sim.world import CONFIG_FILE, NODE_NAME, world_config_from_parameters
    from vsa_cubebot_control.vsa import elastic
    from vsa_cubebot_control.vsa.module_config import load_vsa_config
    bridge = spawn_node(env, 'module_bridge')
    try:
        probe.listen(JointTrajectory, CMD, QoS.COMMAND)
        pub = probe.t.create_publisher(JointTrajectory, PRESET, QoS.PLAN)
        q0 = np.array([0.2, 1.2, -2.14, -2.27])  # motors within the 2.876 rad position limit (range-checked)
        t = np.arange(10) * 0.1
        pub.publish(trajectory_msg(NAMES, t, np.hstack([np.tile(q0, (10, 1)), np.full((10, 4), 0.3)])))
        assert probe.wait(lambda: len(commands(probe)) > 10, 30)
        on = commands(probe)[-1]
        client = ParamClient(DOMAIN, '/module_bridge')
        assert client.set('gravity_compensation', False, 'bool') == (True, '')
        probe.msgs[CMD].clear()
        assert probe.wait(lambda: len(commands(probe)) > 3 and np.array_equal(commands(probe)[-1][:4], q0), 15)
        assert bridge.poll() is None
    finally:
        code, _, err = stop(bridge)
    assert code == 0 and 'Traceback' not in err, err[-2000:]
    path = str(share_file(CONFIG_FILE))
    world = world_config_from_parameters(load_parameters(path, NODE_NAME), path)
    chain, links = load_chain(), load_links()      # the arm config's link masses, as the bridge reads them
    h = 1e-6
    g = np.array([(gravity_potential(chain, links, q0 + h * e, world.sim.gravity)
                   - gravity_potential(chain, links, q0 - h * e, world.sim.gravity)) / (2 * h)
                  for e in np.eye(4)])
    assert np.abs(g).max() > 0.3  # the arm's weight matters here (Nm)
    eq, preset = on[:4], on[4:]
    assert np.allclose(preset, 0.3)
    assert np.abs(eq - q0).max() > 0.02  # shifted by tenths of a radian's order, not a rounding
    for j, spec in enumerate(load_vsa_config().joint_modules()):
        th1, th2 = elastic.motors_from_eq_preset(eq[j], preset[j])
        assert float(elastic.torque(spec.params, q0[j], th1, th2)) == pytest.approx(-g[j], abs=1e-4)


@pytest.mark.slow
def test_sim_rejects_bad_commands(env, probe):
    sim = spawn_node(env, 'vsa_cube_sim')
    try:
        probe.listen(JointState, '/vsa_cube_sim/measurements', QoS.STREAM)
        probe.listen_diagnostics()
        pub = probe.t.create_publisher(JointTrajectory, CMD, QoS.COMMAND)
        good = trajectory_msg(NAMES, [0.0], [[0.0, 1.2, -1.64, -1.77, 0.5, 0.5, 0.5, 0.5]])
        nan = trajectory_msg(NAMES, [0.0], [[0.0, float('nan'), -1.64, -1.77, 0.5, 0.5, 0.5, 0.5]])
        assert probe.wait(lambda: pub.get_subscription_count() > 0, 20)
        pub.publish(nan)
        assert probe.wait(lambda: (s := probe.last_diag('vsa_cube_sim: simulation')) is not None
                          and s.level == 2 and 'non-finite' in s.message, 20)
        assert probe.count('/vsa_cube_sim/measurements') == 0  # never reset at a NaN reference
        pub.publish(good)
        assert probe.wait(lambda: probe.count('/vsa_cube_sim/measurements') > 10, 20)
        # the world is read at start; fault injection can be switched at run time
        client = ParamClient(DOMAIN, '/vsa_cube_sim')
        ok, reason = client.set('reference_height_mm', 0.0, 'double')
        assert not ok and 'read at start only' in reason
        assert client.set('unresponsive_modules', [2], 'integer_array') == (True, '')
        probe.msgs['/vsa_cube_sim/measurements'].clear()
        assert probe.wait(lambda: probe.count('/vsa_cube_sim/measurements') > 5
                          and 'cube2_shaft_joint' not in probe.msgs['/vsa_cube_sim/measurements'][-1].name, 20)
        assert 'cube1_shaft_joint' in probe.msgs['/vsa_cube_sim/measurements'][-1].name
        assert sim.poll() is None
    finally:
        code, _, err = stop(sim)
    assert code == 0 and 'Traceback' not in err, err[-2000:]


def test_lockstep_sim_counts_and_reports_the_steps_it_takes_without_a_command(env, probe):
    """Lockstep: one step per command; once commands stop, a step every lockstep_timeout_s, each
    counted in the diagnostics (timeout_steps) and logged, so a trial that lost the lockstep shows it."""
    sim = spawn_node(env, 'vsa_cube_sim', 'step_mode:=lockstep', 'lockstep_timeout_s:=0.2')
    try:
        probe.listen(JointState, '/vsa_cube_sim/measurements', QoS.STREAM)
        probe.listen_diagnostics()
        pub = probe.t.create_publisher(JointTrajectory, CMD, QoS.COMMAND)
        good = trajectory_msg(NAMES, [0.0], [[0.0, 1.2, -1.64, -1.77, 0.5, 0.5, 0.5, 0.5]])
        assert probe.wait(lambda: pub.get_subscription_count() > 0, 20)

        def timeout_steps():
            s = probe.last_diag('vsa_cube_sim: simulation')
            values = {kv.key: kv.value for kv in s.values} if s is not None else {}
            return int(values['timeout_steps']) if 'timeout_steps' in values else None
        for _ in range(5):          # the sim starts: five commands 50 ms apart (within the timeout), a step each
            pub.publish(good)
            probe.wait(lambda: False, 0.05)
        assert probe.wait(lambda: timeout_steps() is not None, 20)
        assert probe.wait(lambda: (timeout_steps() or 0) >= 3, 20)   # then it steps alone, and counts
        assert sim.poll() is None
    finally:
        code, _, err = stop(sim)
    assert code == 0 and 'Traceback' not in err, err[-2000:]
    assert 'lockstep: no command for 0.2 s (lockstep_timeout_s): stepped without one' in err, err[-2000:]


@pytest.mark.slow
def test_bridge_drives_four_emulated_modules_over_a_pty(env, probe):
    from vsa_cubebot_control.vsa import protocol
    from vsa_cubebot_control.vsa.emulator import ModuleEmulator
    with ModuleEmulator(ids=(1, 2, 3, 4), time_constant=0.0) as emu:
        bridge = spawn_node(env, 'module_bridge', 'modules:=serial', f'port:={emu.path}', 'rate_hz:=100.0',
                            'gravity_compensation:=false')
        try:
            probe.listen(JointState, '/joint_states', QoS.STREAM)
            probe.listen_diagnostics()
            pub = probe.t.create_publisher(JointTrajectory, PRESET, QoS.PLAN)
            t, q, p = plan_values(preset=0.4)
            q[:, 2] = -1.0  # within the firmware position limit (+-164.8 deg minus the preset)
            pub.publish(trajectory_msg(NAMES, t, np.hstack([q, p])))
            seen = {}

            def all_modules():
                for m in probe.msgs.get('/joint_states', []):
                    for name, pos in zip(m.name, m.position):
                        seen[name] = pos
                return all(f'cube{i}_shaft_joint' in seen for i in range(1, 5))
            assert probe.wait(all_modules, 30)
            assert probe.wait(lambda: all((s := probe.last_diag(f'module_bridge: cube{i}')) is not None
                                          and s.level == 0 for i in range(1, 5)), 15)
            sets = [f for f in emu.requests if f.command == protocol.Command.SET_POS_STIFF]
            assert {f.device_id for f in sets} == {1, 2, 3, 4}
            assert abs(seen['cube3_shaft_joint'] - (-1.0)) < 0.05  # the emulated shaft follows eq
            emu.silent_ids.add(2)  # module 2 stops answering
            assert probe.wait(lambda: (s := probe.last_diag('module_bridge: cube2')) is not None
                              and s.level == 2, 15)
            assert bridge.poll() is None
        finally:
            code, _, err = stop(bridge)
    assert code == 0 and 'Traceback' not in err, err[-2000:]


@pytest.mark.slow
def test_bridge_rejects_non_finite_measurements(env, probe):
    """A simulator message with NaN for one module: that module's state is not forwarded to
    /joint_states (the others are), it is reported in diagnostics, and the bridge keeps running."""
    bridge = spawn_node(env, 'module_bridge', 'gravity_compensation:=false', 'module_timeout_s:=2.0')
    try:
        probe.listen(JointState, '/joint_states', QoS.STREAM)
        probe.listen_diagnostics()
        fake_sim = Probe(DOMAIN, 'fake_sim')
        meas = fake_sim.t.create_publisher(JointState, '/vsa_cube_sim/measurements', QoS.STREAM)
        names = [f'cube{i}_{j}' for i in range(1, 5) for j in ('motor_1_joint', 'motor_2_joint', 'shaft_joint')]
        good = [0.1 * (k + 1) for k in range(12)]
        assert probe.wait(lambda: meas.get_subscription_count() > 0, 20)

        def send(position):
            meas.publish(JointState(name=names, position=position, velocity=[0.0] * 12, effort=[0.0] * 12))

        assert probe.wait(lambda: (send(good), probe.count('/joint_states') > 3)[1], 20)
        bad = list(good)
        bad[4] = float('nan')  # cube2 motor 2
        probe.msgs['/joint_states'].clear()
        assert probe.wait(lambda: (send(bad), probe.count('/joint_states') > 5)[1], 20)
        forwarded = probe.msgs['/joint_states'][-3:]
        for msg in forwarded:
            assert 'cube2_motor_2_joint' not in msg.name and 'cube1_shaft_joint' in msg.name
            assert all(math.isfinite(v) for v in msg.position)
        assert probe.wait(lambda: (send(bad), (s := probe.last_diag('module_bridge: cube2')) is not None
                                   and s.level >= 1 and 'non-finite' in s.message)[1], 20)
        assert probe.last_diag('module_bridge: cube1').level == 0
        assert bridge.poll() is None
        fake_sim.close()
    finally:
        code, _, err = stop(bridge)
    assert code == 0, err[-2000:]
    assert 'non-finite measurement rejected' in err and 'Traceback' not in err
