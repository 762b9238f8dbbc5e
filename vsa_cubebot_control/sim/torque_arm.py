"""Simulated torque-controlled arm (seed 001): Pinocchio dynamics, joint friction with stiction,
torque offsets, an optional pedestal clamp of the tool through a 6-axis F/T sensor, and a
controller loop at its own rate (zero-order hold, optional one-cycle delay).

Integration (physics step dt, default 1 ms or less): linear-implicit Euler in the velocity,
    (M + dt D + dt Jc^T Dc Jc + dt^2 Jc^T Kc Jc) dv = dt (tau - nle - D v + f_c + Jc^T F_clamp)
with M from CRBA (armature included), nle from RNEA, D the viscous friction and (Kc, Dc) the
clamp's spring-damper, so that stiff clamps and friction stay stable; q += dt (v + dv).
Without stiff terms this is semi-implicit Euler of the ABA forward dynamics (tested against
``pinocchio.aba``). Stiction is a Karnopp stick-slip model: a stuck joint stays at rest while
the friction torque it needs stays within its breakaway level, then slides with Coulomb +
Stribeck friction until its velocity reverses.
"""

import math
from dataclasses import dataclass
from typing import Callable, Optional, Union

import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..servo.friction import FrictionModel, SigmoidFriction
from ..servo.kernel import choose as choose_kernel
from ..servo.robot_model import RobotModel

try:
    from . import _torque_arm_kernel
    KERNEL_IMPORT_ERROR = ''
except ImportError as exc:          # not built (no compiler at install time): the Python step
    _torque_arm_kernel = None
    KERNEL_IMPORT_ERROR = str(exc)

Controller = Callable[[np.ndarray, np.ndarray, float], np.ndarray]


@dataclass
class PedestalClamp:
    """Tool bolted to a rigid pedestal through a 6-axis F/T sensor: a stiff 6-axis spring-damper.

    ``stiffness``/``damping``: 3 translational (N/m, N s/m) then 3 rotational (Nm/rad, Nm s/rad),
    world axes, acting at the tool point. ``p0``, ``R0``: clamped tool pose (base frame).
    """

    p0: np.ndarray
    R0: np.ndarray
    stiffness: np.ndarray
    damping: np.ndarray


@dataclass
class SimState:
    """Joint state of the simulated arm: time (s), q (rad), qdot (rad/s), applied torque (Nm)."""

    t: float
    q: np.ndarray
    qdot: np.ndarray
    effort: np.ndarray


class TorqueArmSim:
    """A torque-controlled arm: ``step(tau)`` advances one physics step of ``dt`` seconds."""

    def __init__(self, robot: RobotModel, dt: float = 0.001, q0=None, qdot0=None,
                 friction: Union[FrictionModel, SigmoidFriction, None] = None, torque_offset=None,
                 fast: bool = True, kernel: str = 'auto'):
        if not (0 < dt <= 0.001 + 1e-12):
            raise InputError('dt', dt, 'a physics step in (0, 0.001] s (1 kHz or faster)')
        n = robot.nv
        self.robot = robot
        self.model = robot.model
        self.data = robot.new_data()
        self.dt = float(dt)
        self.q = np.zeros(n) if q0 is None else np.array(q0, dtype=float)
        self.qdot = np.zeros(n) if qdot0 is None else np.array(qdot0, dtype=float)
        self.t = 0.0
        self.friction = friction
        self.torque_offset = np.zeros(n) if torque_offset is None else np.array(torque_offset, dtype=float)
        self.clamp: Optional[PedestalClamp] = None
        self.wrench = np.zeros(6)          # pedestal on tool, world axes, at the tool point (N, Nm)
        self.effort = np.zeros(n)          # last commanded joint torque (Nm), before offsets
        self.friction_torque = np.zeros(n)
        self._stuck = np.zeros(n, bool)
        stiction = getattr(friction, 'stiction', None)
        self._has_stiction = stiction is not None and bool(np.any(stiction))
        if self._has_stiction:
            self._stuck[:] = stiction > 0
        self._slide_dir = np.zeros(n)
        self._eye = np.eye(n)
        #: the lean step (same numbers as ``fast=False``, the plain reference :meth:`step`) for the
        #: plain FrictionModel plant without a clamp, the 1 kHz loop's case; anything else: reference
        self.fast = bool(fast)
        #: the lean step's arithmetic in C (sim/_torque_arm_kernel.c) where built: 'auto', 'compiled', 'python'
        self.compiled = self.fast and choose_kernel(kernel, _torque_arm_kernel, KERNEL_IMPORT_ERROR,
                                                    'compiled sim step (sim._torque_arm_kernel)')
        iu = np.triu_indices(n, 1)
        self._upper, self._lower = iu[0] * n + iu[1], iu[1] * n + iu[0]
        self._A = np.zeros((n, n))
        self._index_sets: dict = {}
        if isinstance(friction, FrictionModel):
            self._fr_lists = (friction.viscous.tolist(), friction.coulomb.tolist(),
                              None if friction.stiction is None else friction.stiction.tolist())
            self._dt_viscous = self.dt * friction.viscous

    def state(self) -> SimState:
        """A copy of the current joint state."""
        return SimState(self.t, self.q.copy(), self.qdot.copy(), self.effort.copy())

    # ------------------------------------------------------------ clamp
    def clamp_tool(self, stiffness=(3e7, 3e7, 3e7, 3e6, 3e6, 3e6), damping=None) -> PedestalClamp:
        """Bolt the tool to the pedestal at its current pose; damping default ~critical for 10 kg / 0.1 kg m^2."""
        k = np.asarray(stiffness, dtype=float)
        if k.shape != (6,) or np.any(k <= 0):
            raise InputError('clamp stiffness', stiffness, '6 values > 0')
        d = 2 * np.sqrt(k * np.array([10.0] * 3 + [0.1] * 3)) if damping is None else np.asarray(damping, float)
        p, R, _ = self._tool(self.q)
        self.clamp = PedestalClamp(p.copy(), R.copy(), k, d)
        return self.clamp

    def release(self) -> None:
        """Remove the pedestal clamp."""
        self.clamp = None
        self.wrench[:] = 0.0

    def _tool(self, q):
        """Tool pose (base frame) and 6 x n world Jacobian at the tool point."""
        model, data, robot = self.model, self.data, self.robot
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacement(model, data, robot.tip_frame_id)
        oMf = data.oMf[robot.tip_frame_id]
        Jt = pin.getFrameJacobian(model, data, robot.tip_frame_id, pin.LOCAL_WORLD_ALIGNED)
        base_R = robot.root_T_base[:3, :3].T
        r = oMf.rotation @ robot.tool[:3, 3]
        J = np.vstack([Jt[:3] - np.cross(r, Jt[3:].T).T, Jt[3:]])
        p = oMf.translation + r - robot.root_T_base[:3, 3]
        return base_R @ p, base_R @ oMf.rotation @ robot.tool[:3, :3], np.vstack([base_R @ J[:3], base_R @ J[3:]])

    def sensor_wrench(self) -> np.ndarray:
        """F/T sensor reading: pedestal on tool in the sensor (tool) frame (N, Nm)."""
        if self.clamp is None:
            return np.zeros(6)
        _, R, _ = self._tool(self.q)
        return np.concatenate([R.T @ self.wrench[:3], R.T @ self.wrench[3:]])

    # ------------------------------------------------------------ dynamics
    def step(self, tau) -> None:
        """Advance dt with joint torque command tau (Nm) held constant."""
        if self.fast and self.clamp is None and isinstance(self.friction, FrictionModel) and self._has_stiction:
            return self._step_fast(tau)
        model, data, dt = self.model, self.data, self.dt
        q, v = self.q, self.qdot
        tau = np.asarray(tau, dtype=float)
        if tau.shape != v.shape or not np.all(np.isfinite(tau)):
            raise InputError('tau', tau, f'{len(v)} finite joint torques (Nm)')
        self.effort[:] = tau
        tau = tau + self.torque_offset
        pin.computeAllTerms(model, data, q, v)
        M = np.triu(data.M) + np.triu(data.M, 1).T
        A = M.copy()
        rhs = tau - data.nle
        fr = self.friction
        f_expl = np.zeros_like(v)
        if isinstance(fr, FrictionModel):
            A[np.diag_indices_from(A)] += dt * fr.viscous
            f_expl -= fr.viscous * v
            if self._has_stiction:
                s, c = fr.stiction, fr.coulomb
                level = c + (s - c) * np.exp(-(v / fr.stribeck_velocity) ** 2)
                direction = np.where(v != 0, np.sign(v), self._slide_dir)
                f_expl -= np.where(self._stuck, 0.0, level * direction)
            else:
                x = v / fr.smoothing_velocity
                f_expl -= fr.coulomb * np.tanh(x)
                A[np.diag_indices_from(A)] += dt * fr.coulomb / fr.smoothing_velocity / np.cosh(x) ** 2
        elif isinstance(fr, SigmoidFriction):
            f_expl -= fr.compensation(v)
            A[np.diag_indices_from(A)] += dt * fr.slope(v)
        rhs += f_expl
        if self.clamp is not None:
            cl = self.clamp
            p, R, Jc = self._tool(q)
            err = np.concatenate([p - cl.p0, pin.log3(R @ cl.R0.T)])
            F = -cl.stiffness * err - cl.damping * (Jc @ v)
            self.wrench[:] = F
            rhs += Jc.T @ F
            A += (dt * Jc.T * cl.damping) @ Jc + (dt * dt * Jc.T * cl.stiffness) @ Jc
        rhs *= dt
        self.friction_torque[:] = f_expl
        if self._has_stiction:
            dv = self._solve_stick_slip(A, rhs, v, fr)
        else:
            dv = np.linalg.solve(A, rhs)
        v_new = v + dv
        if self._has_stiction:
            # a sliding joint sticks when its velocity reverses (or reaches zero)
            free = ~self._stuck & (fr.stiction > 0)
            reverse = free & (v_new * np.where(v != 0, v, self._slide_dir) <= 0)
            v_new[reverse] = 0.0
            self._stuck |= reverse
            moving = ~self._stuck
            self._slide_dir[moving] = np.sign(v_new[moving])
        self.qdot = v_new
        self.q = q + dt * v_new
        self.t += dt

    def _step_fast(self, tau) -> None:
        """:meth:`step` for a FrictionModel plant with stiction and no clamp, with fewer numpy calls:
        M symmetrised in place, friction and the stick/slip bookkeeping per joint in plain floats,
        index sets of the stick-slip solve cached per pattern of stuck joints."""
        model, data, dt = self.model, self.data, self.dt
        q, v = self.q, self.qdot
        tau = np.asarray(tau, dtype=float)
        if tau.shape != v.shape or not math.isfinite(float(np.sum(tau))):
            if tau.shape != v.shape or not np.all(np.isfinite(tau)):
                raise InputError('tau', tau, f'{len(v)} finite joint torques (Nm)')
        self.effort[:] = tau
        pin.computeAllTerms(model, data, q, v)
        if self.compiled:
            fr = self.friction
            q_new, v_new = np.empty(len(v)), np.empty(len(v))
            try:
                _torque_arm_kernel.step(data.M, data.nle, q, v, tau, self.torque_offset, fr.viscous, fr.coulomb,
                                        fr.stiction, fr.stribeck_velocity, dt, self._stuck, self._slide_dir,
                                        self.friction_torque, q_new, v_new)
            except ValueError:            # e.g. M + dt D not positive definite: the Python step below
                pass
            else:
                self.qdot, self.q = v_new, q_new
                self.t += dt
                return
        A = self._A
        flat = A.reshape(-1)
        flat[:] = data.M.reshape(-1)
        flat[self._lower] = flat[self._upper]
        flat[::len(v) + 1] += self._dt_viscous
        fr = self.friction
        b, c, s = self._fr_lists
        vs = fr.stribeck_velocity
        exp = math.exp
        stuck = self._stuck.tolist()
        slide = self._slide_dir.tolist()
        vl = v.tolist()
        f_expl = []
        for vi, bi, ci, si, st, sd in zip(vl, b, c, s, stuck, slide):
            f = -(bi * vi)
            if not st:
                level = ci + (si - ci) * exp(-(vi / vs) ** 2)
                f -= level * ((1.0 if vi > 0 else -1.0 if vi < 0 else 0.0) if vi != 0 else sd)
            f_expl.append(f)
        rhs = [((t + o) - nl + f) * dt for t, o, nl, f in
               zip(tau.tolist(), self.torque_offset.tolist(), data.nle.tolist(), f_expl)]
        self.friction_torque[:] = f_expl
        dv = self._solve_stick_slip(A, np.array(rhs), v, fr)
        v_new = (v + dv).tolist()
        # stuck joints and slide directions after the solve (a breakaway changes both)
        for i, (vn, vi, st, si, sd) in enumerate(zip(v_new, vl, self._stuck.tolist(), s, self._slide_dir.tolist())):
            if not st and si > 0 and vn * (vi if vi != 0 else sd) <= 0:   # a sliding joint reverses: it sticks
                v_new[i] = vn = 0.0
                self._stuck[i] = True
            if not self._stuck[i]:
                self._slide_dir[i] = (1.0 if vn > 0 else -1.0 if vn < 0 else 0.0)
        self.qdot = np.array(v_new)
        self.q = q + dt * self.qdot
        self.t += dt

    def _solve_stick_slip(self, A, rhs, v, fr) -> np.ndarray:
        """Velocity change ``dv`` of the implicit step with stuck joints held (dv = -v) and, while a
        stuck joint would need more than its stiction torque, that joint breaking away (the worst
        first); the index sets of each stuck pattern are computed once and cached. Both steps use it."""
        n = len(v)
        stuck = self._stuck
        for _ in range(n + 1):
            key = stuck.tobytes()
            sets = self._index_sets.get(key)
            if sets is None:
                f = ~stuck
                sets = self._index_sets[key] = (f.copy(), stuck.copy(), np.ix_(f, f), np.ix_(f, stuck),
                                                np.flatnonzero(stuck), bool(np.any(f)), bool(np.any(stuck)))
            f, st, ff, fs, idx, any_free, any_stuck = sets
            dv = np.empty(n)
            dv[st] = -v[st]
            if any_free:
                dv[f] = np.linalg.solve(A[ff], rhs[f] - A[fs] @ dv[st])
            if not any_stuck:
                return dv
            need = (A[st] @ dv - rhs[st]) / self.dt       # friction torque the stuck joints need
            ratio = np.abs(need) / fr.stiction[idx]
            worst = int(np.argmax(ratio))
            if ratio[worst] <= 1.0:
                self.friction_torque[idx] = need
                return dv
            j = idx[worst]
            stuck[j] = False                                   # breakaway
            self._slide_dir[j] = -np.sign(need[worst])          # slides along the net drive
            rhs[j] += self.dt * (-fr.stiction[j] * self._slide_dir[j])
        return dv


class ControlLoop:
    """Runs a controller at its own period on a :class:`TorqueArmSim` (zero-order hold).

    The physics step must divide the control period. ``delay_cycles`` = 1 applies each command
    one control period after the state it was computed from.
    """

    def __init__(self, sim: TorqueArmSim, controller: Controller, period: float, delay_cycles: int = 0):
        ratio = period / sim.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise InputError('period', period, f'a whole multiple of the physics step {sim.dt} s')
        if delay_cycles not in (0, 1):
            raise InputError('delay_cycles', delay_cycles, '0 or 1')
        self.sim, self.controller, self.period = sim, controller, float(period)
        self.substeps = int(round(ratio))
        self.delay_cycles = delay_cycles
        self._held = None

    def run(self, duration: float, on_sample: Optional[Callable[[float, np.ndarray, np.ndarray, np.ndarray], None]] = None) -> None:
        """Run for ``duration`` s; ``on_sample(t, q, qdot, tau)`` is called at each control sample."""
        ticks = int(math.ceil(duration / self.period - 1e-9))
        sim = self.sim
        for _ in range(ticks):
            q, v, t = sim.q.copy(), sim.qdot.copy(), sim.t
            tau = np.asarray(self.controller(q, v, t), dtype=float)
            if self.delay_cycles:
                applied = self._held if self._held is not None else tau
                self._held = tau
            else:
                applied = tau
            if on_sample is not None:
                on_sample(t, q, v, applied)
            for _ in range(self.substeps):
                sim.step(applied)


def physics_step_for(period: float, max_dt: float = 0.001) -> float:
    """Largest physics step <= max_dt that divides the control period."""
    return period / math.ceil(period / max_dt - 1e-12)
