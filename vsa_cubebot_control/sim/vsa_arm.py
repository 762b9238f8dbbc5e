"""The VSA-CubeBot arm holding a felt-tip pen over a surface: quasi-static contact simulation.

Model (see ``doc/simulation.md``):

* Modules: two motors per joint track their references through :class:`.module_servo.ModuleServo`;
  the shaft is driven by the antagonistic springs of :mod:`..vsa.elastic` (torque, stiffness).
* Arm: the DH chain of the arm branch (:class:`..arm.dh.DHChain`), link masses and centres of mass
  (:class:`..arm.gravity.LinkInertia`) in a Pinocchio model (gravity and its derivative, the
  Jacobian of the pen). The pen's felt tip is a sphere of radius ``pen_radius`` whose centre sits
  ``pen_radius`` behind the tool point (DH frame 4 origin, the planned pen tip) along +z4, the
  pen body (the arm branch's convention: the pen points along -z4 into the paper).
* Contact: the tip sphere may not penetrate the height map (:mod:`.surface`). Each step finds the
  quasi-static rest configuration of the compliant arm for the current motor angles (the paper's
  sec. III model, ``min U_el`` subject to staying on the surface, extended to the whole arm):

  ``min_q  U_el(q; theta) + V_grav(q) + B(phi(q)) + D_fric(q)``,
  ``phi(q) = c_n(q) - h_r(c_t(q))``

  with ``c`` the sphere centre in plane coordinates, ``h_r`` the surface offset by the sphere
  radius (:func:`.surface.sphere_support`) and ``B`` a smooth log barrier (IPC style,
  ``-kappa (phi - d)^2 ln(phi / d)`` for ``phi < d``) that is infinite at contact and zero beyond
  ``d`` = ``barrier_distance`` (0.1 mm): the pen never penetrates; the normal force is
  ``-B'(phi) |grad phi|``. Solved by Newton steps (exact elastic, gravity, barrier, surface
  curvature and kinematic-curvature Hessians, made positive definite if needed) with a
  backtracking line search on the total energy that stays on the feasible side and never closes
  more than 90 % of the clearance at once; warm-started from the previous two steps.
* Friction (Coulomb, coefficient ``friction``): an incremental dissipation potential
  ``D = mu N_prev sqrt(|P_t (c - c_prev)|^2 + eps^2)`` with the normal force ``N_prev`` and the
  tangent plane of the previous step (lagged) and ``eps = stick_velocity * dt``: the tangential
  force is ``mu N`` opposing the sliding step when sliding faster than ``stick_velocity`` and a
  stiff spring (stick) below it. Friction acts on the tip centre (no moment on the pen).

API: :class:`PlaneFrame`, :class:`ArmSimParams`, :class:`ArmState`, :class:`VsaArmSim`,
:func:`joint_state_arrays` (the measurement message's arrays).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

_dposv = None   # scipy.linalg.lapack.dposv (Cholesky solve of the Newton system), imported by the first
#               VsaArmSim: importing scipy.linalg costs ~0.5 s, which the modules that only read this
#               module's parameter classes (the marker node, the bridge) need not pay

from ..arm.dh import DHChain
from ..arm.gravity import DEFAULT_GRAVITY, LinkInertia, build_dynamic_model
from ..errors import InputError
from ..metrics.drawing import plane_axes
from ..vsa import elastic
from ..vsa.elastic import ElasticParams
from .module_servo import ModuleServo
from .surface import HeightMap, sphere_support

PEN_SPHERE_FRAME = 'pen_sphere'


class _Infeasible(InputError):
    """A start configuration with the pen inside the surface."""


@dataclass(frozen=True)
class PlaneFrame:
    """The drawing plane: ``origin`` (m, base frame), in-plane ``x_axis`` and ``normal`` (unit).

    Height-map coordinates of a point ``p``: ``x = (p - o).e1``, ``y = (p - o).e2``, height
    ``(p - o).n`` with ``e2 = n x e1``. The normal points from the paper towards the pen ("up").
    """

    origin: np.ndarray = field(default_factory=lambda: np.array([0.265, 0.0, 0.0]))
    x_axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0, 0.0]))

    def __post_init__(self) -> None:
        o = np.asarray(self.origin, dtype=float)
        n = np.asarray(self.normal, dtype=float)
        e1 = np.asarray(self.x_axis, dtype=float)
        for name, v in (('plane.origin', o), ('plane.normal', n), ('plane.x_axis', e1)):
            if v.shape != (3,) or not np.all(np.isfinite(v)):
                raise InputError(name, v, 'a finite 3-vector')
        if np.linalg.norm(n) < 1e-12:
            raise InputError('plane.normal', n, 'a non-zero vector')
        e1, _, n = plane_axes(n, e1, names=('plane.normal', 'plane.x_axis'))
        object.__setattr__(self, 'origin', o)
        object.__setattr__(self, 'normal', n)
        object.__setattr__(self, 'x_axis', e1)

    @property
    def rotation(self) -> np.ndarray:
        """Columns e1, e2, n (base coordinates)."""
        return np.column_stack([self.x_axis, np.cross(self.normal, self.x_axis), self.normal])

    def to_plane(self, p: np.ndarray) -> np.ndarray:
        """Base-frame points (..., 3) to plane coordinates (x, y, height) (m)."""
        return (np.asarray(p, dtype=float) - self.origin) @ self.rotation

    @classmethod
    def from_circle(cls, task) -> 'PlaneFrame':
        """The plane of an :class:`..arm.circle.CircleTask`: origin at its centre, x along its e1."""
        e1, _, n = task.basis()
        return cls(origin=np.asarray(task.centre, dtype=float), x_axis=e1, normal=n)


@dataclass(frozen=True)
class ArmSimParams:
    """Simulator settings (SI). Defaults and their reasons: ``config/vsa_cube_sim.yaml``."""

    rate_hz: float = 200.0
    pen_radius: float = 0.006
    friction: float = 0.3
    stick_velocity: float = 1e-3
    servo_bandwidth_hz: float = 8.0
    servo_speed_limit: float = 6.0
    gravity: Tuple[float, float, float] = DEFAULT_GRAVITY
    max_deflection: float = 0.8
    max_iterations: int = 80
    barrier_distance: float = 1e-4
    barrier_stiffness: float = 2e3
    torque_tolerance: float = 1e-5
    contact_threshold: float = 0.01
    dynamics: bool = False
    joint_damping: float = 0.05

    def __post_init__(self) -> None:
        for name in ('rate_hz', 'pen_radius', 'stick_velocity', 'servo_bandwidth_hz', 'servo_speed_limit',
                     'max_deflection', 'barrier_distance', 'barrier_stiffness', 'torque_tolerance',
                     'contact_threshold'):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise InputError(name, v, 'a finite number > 0')
        if not isinstance(self.friction, (int, float)) or not math.isfinite(self.friction) or self.friction < 0:
            raise InputError('friction', self.friction, 'a finite coefficient >= 0')
        g = np.asarray(self.gravity, dtype=float)
        if g.shape != (3,) or not np.all(np.isfinite(g)):
            raise InputError('gravity', self.gravity, 'a finite 3-vector (m/s^2)')
        if not isinstance(self.joint_damping, (int, float)) or not math.isfinite(self.joint_damping) \
                or self.joint_damping < 0:
            raise InputError('joint_damping', self.joint_damping, 'a finite viscous damping >= 0 Nm s/rad')
        if isinstance(self.max_iterations, bool) or not isinstance(self.max_iterations, int) or self.max_iterations < 1:
            raise InputError('max_iterations', self.max_iterations, 'an integer >= 1')


@dataclass
class ArmState:
    """Simulator state after a step (SI, base frame)."""

    time: float
    q: np.ndarray                 # shaft angles (rad), (n,)
    dq: np.ndarray                # shaft velocities (rad/s)
    theta: np.ndarray             # motor angles (rad), (n, 2)
    dtheta: np.ndarray            # motor velocities (rad/s), (n, 2)
    shaft_torque: np.ndarray      # spring torque on each shaft (Nm), elastic convention
    pen_tip: np.ndarray           # tool point (felt-tip point on the pen axis), (3,)
    sphere_centre: np.ndarray     # centre of the felt-tip sphere, (3,)
    contact_point: np.ndarray     # touching point on the surface (or the lowest sphere point), (3,)
    in_contact: bool
    normal_force: float           # N
    contact_force: np.ndarray     # force of the surface on the pen (N), (3,)
    contact_torque: np.ndarray    # its moment about the sphere centre (Nm), (3,): zero in this model
    clearance: float              # sphere-centre height above the offset surface (m); < 0 = penetration
    iterations: int
    converged: bool


class VsaArmSim:
    """Four (n) VSA modules, the arm, the pen and the surface; see module docstring.

    Usage: ``sim.reset(eq, preset)`` once (arm at rest), then per control cycle
    ``sim.set_references(eq, preset)`` and ``state = sim.step()`` (``dt = 1 / rate_hz`` unless given).
    Fault injection: :meth:`set_module_responding` (a module that stops answering keeps its last
    references); ``deflection_exceeded`` flags springs past ``max_deflection``.
    """

    def __init__(self, chain: DHChain, links: LinkInertia, modules: Sequence[ElasticParams],
                 surface: Optional[HeightMap], plane: PlaneFrame = PlaneFrame(),
                 params: ArmSimParams = ArmSimParams()):
        import pinocchio as pin
        global _dposv
        if _dposv is None:
            from scipy.linalg.lapack import dposv as _dposv

        self._pin = pin
        self.chain = chain
        self.n = chain.n
        modules = list(modules)
        if len(modules) != self.n or not all(isinstance(m, ElasticParams) for m in modules):
            raise InputError('modules', len(modules), f'{self.n} ElasticParams (one per joint)')
        self.modules = modules
        groups = {}
        for j, m in enumerate(modules):
            groups.setdefault(m, []).append(j)
        self._groups = [(m, np.array(idx)) for m, idx in groups.items()]
        self._single_group = len(self._groups) == 1
        self.surface = surface
        self.plane = plane
        self.params = params
        self.dt = 1.0 / params.rate_hz
        r = params.pen_radius
        self.model, ids = build_dynamic_model(chain, links, params.gravity, {PEN_SPHERE_FRAME: (0.0, 0.0, r)})
        self.data = self.model.createData()
        self._fid = ids[PEN_SPHERE_FRAME]
        self._tool = ids['tool']
        self._E = plane.rotation
        self._Et = np.ascontiguousarray(self._E[:, :2])
        self._o = plane.origin
        self.servo = ModuleServo(self.n, params.servo_bandwidth_hz, params.servo_speed_limit)
        self.time = 0.0
        self.q = np.zeros(self.n)
        self._q_prev = np.zeros(self.n)
        self._q_prev2 = np.zeros(self.n)
        self._v = np.zeros(self.n)
        self._inertial = None   # (M / dt^2, q_pred, c / dt, q_k) of the implicit-Euler step (dynamics)
        self._normal_force = 0.0
        self._n_prev = plane.normal.copy()
        self._P_prev = np.eye(3) - np.outer(self._n_prev, self._n_prev)
        self._c_prev = np.zeros(3)
        self._uv: Optional[Tuple[float, float]] = None
        self.deflection_exceeded = np.zeros(self.n, dtype=bool)
        self.state: Optional[ArmState] = None
        self._I3 = np.eye(3)
        self._ref_buffer = np.zeros((self.n, 2))
        self._upper = np.triu(np.ones((self.n, self.n)))
        self._strict_upper = np.triu(np.ones((self.n, self.n)), 1)

    # ------------------------------------------------------------------ commands
    def set_references(self, eq: np.ndarray, preset: np.ndarray) -> None:
        """Equilibrium (rad) and preset (rad) references, one per module (responding ones take them)."""
        th1, th2 = elastic.motors_from_eq_preset(self._vec('eq', eq), self._vec('preset', preset))
        ref = self._ref_buffer
        ref[:, 0] = th1
        ref[:, 1] = th2
        self.servo.set_reference(ref)

    def set_module_responding(self, index: int, responding: bool) -> None:
        """Fault injection: module ``index`` (0-based) stops (False) or resumes (True) answering."""
        if not isinstance(index, (int, np.integer)) or not 0 <= index < self.n:
            raise InputError('module index', index, f'0..{self.n - 1}')
        self.servo.responding[index] = bool(responding)

    @property
    def module_responding(self) -> np.ndarray:
        return self.servo.responding.copy()

    def _vec(self, name: str, v) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        if v.shape != (self.n,) or not np.all(np.isfinite(v)):
            raise InputError(name, v, f'{self.n} finite values (rad)')
        return v

    # ------------------------------------------------------------------ model pieces
    def _elastic(self, q: np.ndarray, th1: np.ndarray, th2: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        if self._single_group:
            m = self._groups[0][0]
            return elastic.torque(m, q, th1, th2), elastic.stiffness(m, q, th1, th2)
        tau = np.empty(self.n)
        sig = np.empty(self.n)
        for m, idx in self._groups:
            tau[idx] = elastic.torque(m, q[idx], th1[idx], th2[idx])
            sig[idx] = elastic.stiffness(m, q[idx], th1[idx], th2[idx])
        return tau, sig

    def _elastic_torque(self, q: np.ndarray, th1: np.ndarray, th2: np.ndarray) -> np.ndarray:
        if self._single_group:
            return elastic.torque(self._groups[0][0], q, th1, th2)
        tau = np.empty(self.n)
        for m, idx in self._groups:
            tau[idx] = elastic.torque(m, q[idx], th1[idx], th2[idx])
        return tau

    def gravity_torque(self, q: np.ndarray) -> np.ndarray:
        """``dV/dq`` (Nm) of the simulated arm (Pinocchio)."""
        return self._pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q, dtype=float)).copy()

    def sphere_centre(self, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Felt-tip sphere centre (m) and its Jacobian (3, n) at ``q``."""
        c, J6 = self._sphere_centre6(q)
        return c, J6[:3]

    def _sphere_centre6(self, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        pin = self._pin
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self._fid)
        c = self.data.oMf[self._fid].translation.copy()
        J6 = pin.getFrameJacobian(self.model, self.data, self._fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        return c, J6

    def _point_curvature(self, J6: np.ndarray, force: np.ndarray) -> np.ndarray:
        """``sum_k force_k d^2 c_k / dq_i dq_j`` (Nm/rad) for a point on the last link of a revolute chain.

        ``dJ_i / dq_j = z_j x J_i`` for ``j <= i`` (columns of the point Jacobian ``J_i``, joint axes
        ``z_j`` = angular rows of ``J6``), so the entry is ``J_i . (force x z_j)``; symmetric.
        """
        f0, f1, f2 = float(force[0]), float(force[1]), float(force[2])
        # (force x z) = S z with S the cross-product matrix of force
        S = np.array(((0.0, -f2, f1), (f2, 0.0, -f0), (-f1, f0, 0.0)))
        C = (S @ J6[3:]).T @ J6[:3]          # C[j, i] = (force x z_j) . J_i
        upper = C * self._upper
        return upper + (C * self._strict_upper).T

    # ------------------------------------------------------------------ solver
    def _barrier(self, d: float) -> Tuple[float, float, float]:
        """``kappa * b(d)`` and its first two derivatives (J, N, N/m); b = -(d - dh)^2 ln(d / dh)."""
        dh = self.params.barrier_distance
        if d >= dh:
            return 0.0, 0.0, 0.0
        if d <= 0.0:
            return math.inf, -math.inf, math.inf
        k = self.params.barrier_stiffness
        e = d - dh
        lg = math.log(d / dh)
        return (-k * e * e * lg, k * (-2.0 * e * lg - e * e / d),
                k * (-2.0 * lg - 4.0 * e / d + e * e / (d * d)))

    def _contact_geometry(self, c: np.ndarray):
        local = (c - self._o) @ self._E
        sup = sphere_support(self.surface, self.params.pen_radius, float(local[0]), float(local[1]), self._uv)
        self._uv = (sup.contact[0], sup.contact[1])
        return float(local[2] - sup.height), sup

    def _friction_terms(self, c: np.ndarray, fr: Optional[Tuple[float, float]]):
        """Friction potential (J), gradient in c (N) and Hessian (N/m) for the lagged (mu N, eps)."""
        mu_n, eps = fr
        d = self._P_prev @ (c - self._c_prev)
        s = math.sqrt(float(d @ d) + eps * eps)
        return mu_n * s, (mu_n / s) * d, d, s

    def _energy(self, q: np.ndarray, th1, th2, fr) -> Tuple[float, float]:
        """Total potential (J) and clearance (m) at ``q`` (line search: no derivatives)."""
        pin = self._pin
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self._fid)
        c = self.data.oMf[self._fid].translation
        energy = self.elastic_energy_split(q, th1, th2) + pin.computePotentialEnergy(self.model, self.data)
        if self._inertial is not None:
            Mdt2, q_pred, cdt, q_k = self._inertial
            e = q - q_pred
            d = q - q_k
            energy += 0.5 * float(e @ Mdt2 @ e) + 0.5 * cdt * float(d @ d)
        phi = math.inf
        if self.surface is not None:
            phi, _ = self._contact_geometry(c)
            b = self._barrier(phi)[0]
            if not math.isfinite(b):
                return math.inf, phi
            energy += b
            if fr is not None:
                energy += self._friction_terms(c, fr)[0]
        return energy, phi

    def elastic_energy_split(self, q, th1, th2) -> float:
        if self._single_group:
            return float(np.sum(elastic.energy(self._groups[0][0], q, th1, th2)))
        return float(sum(np.sum(elastic.energy(m, q[idx], th1[idx], th2[idx])) for m, idx in self._groups))

    def _evaluate(self, q, th1, th2, G: np.ndarray, fr):
        """Energy, gradient (Nm), Hessian (Nm/rad) and contact quantities at ``q``."""
        pin = self._pin
        c, J6 = self._sphere_centre6(q)
        J = J6[:3]
        energy = self.elastic_energy_split(q, th1, th2) + pin.computePotentialEnergy(self.model, self.data)
        g = pin.computeGeneralizedGravity(self.model, self.data, q)
        tau, sig = self._elastic(q, th1, th2)
        grad = tau + g
        H = G.copy()
        H.flat[::self.n + 1] += sig
        if self._inertial is not None:
            Mdt2, q_pred, cdt, q_k = self._inertial
            e = q - q_pred
            d = q - q_k
            Me = Mdt2 @ e
            energy += 0.5 * float(e @ Me) + 0.5 * cdt * float(d @ d)
            grad = grad + Me + cdt * d
            H += Mdt2
            H.flat[::self.n + 1] += cdt
        phi = math.inf
        lam = 0.0
        sup = None
        if self.surface is not None:
            phi, sup = self._contact_geometry(c)
            b, db, ddb = self._barrier(phi)
            if not math.isfinite(b):
                return math.inf, grad, H, phi, 0.0, c, sup
            K = None
            force_c = None
            if db != 0.0:
                energy += b
                gx, gy = sup.grad
                grad_c = self._E @ np.array((-gx, -gy, 1.0))
                a = J.T @ grad_c
                lam = -db
                grad = grad + db * a
                hxx, hxy, hyy = sup.hess
                K = lam * (self._Et @ np.array(((hxx, hxy), (hxy, hyy))) @ self._Et.T)
                force_c = db * grad_c   # gradient of the contact potentials with respect to c
                H += ddb * (a[:, None] * a)
            if fr is not None:  # lagged friction: acts for the step after a contact, wherever the pen goes
                dval, dgrad, d, s_ = self._friction_terms(c, fr)
                energy += dval
                grad = grad + J.T @ dgrad
                force_c = dgrad if force_c is None else force_c + dgrad
                Kf = (fr[0] / s_) * (self._P_prev - (d[:, None] * d) / (s_ * s_))
                K = Kf if K is None else K + Kf
            if K is not None:
                H += J.T @ K @ J
                H += self._point_curvature(J6, force_c)
        return energy, grad, H, phi, lam, c, sup

    @staticmethod
    def _descent(H: np.ndarray, grad: np.ndarray) -> np.ndarray:
        """Newton direction with the Hessian made positive definite (Levenberg shift if needed)."""
        _, x, info = _dposv(H, -grad)
        if info == 0:
            return x
        scale = float(np.max(np.abs(np.diag(H)))) or 1.0
        shift = 1e-6 * scale
        eye = np.eye(H.shape[0])
        for _ in range(40):
            _, x, info = _dposv(H + shift * eye, -grad)
            if info == 0:
                return x
            shift *= 3.0
        return -grad / scale

    def solve_rest(self, theta: np.ndarray, q0: np.ndarray, friction: Optional[Tuple[float, float]] = None,
                   max_iterations: Optional[int] = None, fallback: Optional[np.ndarray] = None):
        """Quasi-static rest configuration for motor angles ``theta`` (n, 2), warm-started at ``q0``.

        Minimises elastic + gravity energy + contact barrier (+ the lagged friction potential,
        ``friction = (mu N_prev, eps)``) by Newton steps with a positive-definite Hessian and a
        backtracking (Armijo) line search that never leaves the feasible side of the surface.
        ``fallback``: a second start (the last rest configuration) used when ``q0`` (an
        extrapolation) lies inside the surface or deep in the barrier zone.
        Returns ``(q, evaluation, iterations, converged)``.
        """
        pin = self._pin
        th1 = np.ascontiguousarray(theta[:, 0])
        th2 = np.ascontiguousarray(theta[:, 1])
        q = np.array(q0, dtype=float)
        max_it = max_iterations or self.params.max_iterations
        G = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q).copy()
        ev = self._evaluate(q, th1, th2, G, friction)
        if fallback is not None and (not math.isfinite(ev[0]) or (
                ev[3] < 0.5 * self.params.barrier_distance and self.state is not None
                and ev[3] < 0.5 * self.state.clearance)):
            q = np.array(fallback, dtype=float)
            ev = self._evaluate(q, th1, th2, G, friction)
        if not math.isfinite(ev[0]):
            raise _Infeasible('warm start', q0, 'a configuration with the pen above the surface')
        its = 0
        converged = False
        for its in range(1, max_it + 1):
            grad, H = ev[1], ev[2]
            if float(np.max(np.abs(grad))) < self.params.torque_tolerance:
                converged = True
                break
            dq = self._descent(H, grad)
            big = float(np.max(np.abs(dq)))
            if big > 0.2:
                dq *= 0.2 / big
            slope = float(grad @ dq)
            if slope >= 0.0:
                dq = -grad / max(1.0, float(np.max(np.abs(np.diag(H)))))
                slope = float(grad @ dq)
            alpha = 1.0
            e0 = ev[0]
            phi0 = ev[3]
            accepted = None
            while alpha > 1e-10:
                q_try = q + alpha * dq
                if alpha == 1.0:
                    trial = self._evaluate(q_try, th1, th2, G, friction)
                    e_try, phi_try = trial[0], trial[3]
                else:
                    e_try, phi_try = self._energy(q_try, th1, th2, friction)
                    trial = None
                # never close more than 90 % of the clearance in one iteration (keeps Newton off the
                # barrier's wall, where its steps become tiny), and decrease the energy (Armijo)
                if phi_try >= 0.1 * phi0 and e_try <= e0 + 1e-4 * alpha * slope + 1e-13 * (1.0 + abs(e0)):
                    accepted = (q_try, trial)
                    break
                alpha *= 0.5
            if accepted is None:
                break  # no descent possible at machine precision: at a minimum
            q = accepted[0]
            ev = accepted[1] if accepted[1] is not None else self._evaluate(q, th1, th2, G, friction)
            if alpha * big > 0.05:  # moved far: refresh the gravity Hessian
                G = pin.computeGeneralizedGravityDerivatives(self.model, self.data, q).copy()
        return q, ev, its, converged

    # ------------------------------------------------------------------ time stepping
    def reset(self, eq: np.ndarray, preset: np.ndarray, q_guess: Optional[np.ndarray] = None) -> ArmState:
        """Motors at the references ``eq``, ``preset`` (rad), arm at its rest configuration, time 0."""
        th1, th2 = elastic.motors_from_eq_preset(self._vec('eq', eq), self._vec('preset', preset))
        self.servo.reset(np.column_stack([th1, th2]))
        q0 = self._vec('eq', eq) if q_guess is None else self._vec('q_guess', q_guess)
        self.time = 0.0
        self._normal_force = 0.0
        self._uv = None
        if self.surface is not None:
            q0 = self._lift_clear(q0)
        self._inertial = None
        q, ev, its, ok = self.solve_rest(self.servo.theta, q0, None, max_iterations=300)
        self.q = q
        self._q_prev = q.copy()
        self._q_prev2 = q.copy()
        self._v = np.zeros(self.n)
        return self._record(q, ev, its, ok, 0.0)

    def set_state(self, q: np.ndarray, dq: Optional[np.ndarray] = None) -> None:
        """Place the shafts at ``q`` (rad) moving at ``dq`` (rad/s, dynamics only; default at rest).

        The pen must be clear of the surface at ``q``; the motors keep their state.
        """
        q = self._vec('q', q)
        dq = np.zeros(self.n) if dq is None else self._vec('dq', dq)
        if self.surface is not None:
            c, _ = self.sphere_centre(q)
            phi, _ = self._contact_geometry(c)
            if not phi > 0.0:
                raise InputError('q', q, 'a configuration with the pen clear of the surface')
        self.q = q.copy()
        self._v = dq.copy()
        self._q_prev = q - dq * self.dt
        self._q_prev2 = q - 2.0 * dq * self.dt
        self._normal_force = 0.0

    def _lift_clear(self, q0: np.ndarray) -> np.ndarray:
        """A start above the surface: ``q0``, or ``q0`` moved along the Jacobian pseudo-inverse until clear."""
        q = np.array(q0, dtype=float)
        for _ in range(60):
            c, J = self.sphere_centre(q)
            phi, _ = self._contact_geometry(c)
            if phi > 0.5 * self.params.barrier_distance:
                return q
            need = 0.5 * self.params.barrier_distance - phi + 1e-4
            q = q + np.linalg.pinv(J) @ (need * self.plane.normal)
        raise InputError('start configuration', q0, 'one from which the pen can be lifted clear of the surface')

    def step(self, dt: Optional[float] = None) -> ArmState:
        """Advance by ``dt`` (s, default ``1 / rate_hz``): motors, then the arm's rest configuration."""
        if dt is None:
            dt = self.dt
        elif not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise InputError('dt', dt, 'a finite time step > 0 s')
        if self.state is None:
            raise InputError('simulator', 'not reset', 'call reset(eq, preset) first')
        theta = self.servo.step(dt)
        self.time += dt
        friction = None
        if self._normal_force > 0.0 and self.params.friction > 0.0:
            friction = (self.params.friction * self._normal_force, self.params.stick_velocity * dt)
        # Warm start extrapolated at constant velocity (puts a sliding tip straight into the slip
        # regime of the friction potential); the previous configuration if that start is infeasible.
        if self.params.dynamics:
            # Implicit Euler as an incremental potential: + 1/2 |q - q_k - dt v_k|^2_M / dt^2
            # + 1/2 c |q - q_k|^2 / dt, with the mass matrix M (Pinocchio CRBA) frozen at q_k.
            M = self._pin.crba(self.model, self.data, self.q)
            M = np.triu(M) + np.triu(M, 1).T
            q_pred = self.q + dt * self._v
            self._inertial = (M / (dt * dt), q_pred, self.params.joint_damping / dt, self.q.copy())
            guess = q_pred
        else:
            self._inertial = None
            guess = 3.0 * (self.q - self._q_prev) + self._q_prev2   # quadratic extrapolation
        self._q_prev2 = self._q_prev
        self._q_prev = self.q.copy()
        q, ev, its, ok = self.solve_rest(theta, guess, friction, fallback=self.q)
        self._v = (q - self.q) / dt
        self.q = q
        return self._record(q, ev, its, ok, dt, friction)

    def _record(self, q, ev, its, ok, dt, friction=None) -> ArmState:
        pin = self._pin
        energy, grad, H, phi, lam, c, sup = ev
        theta = self.servo.theta
        tau = self._elastic_torque(q, theta[:, 0], theta[:, 1])
        pin.updateFramePlacement(self.model, self.data, self._tool)
        tip = self.data.oMf[self._tool].translation.copy()
        force = np.zeros(3)
        torque = np.zeros(3)
        rr = self.params.pen_radius
        normal_force = 0.0
        if sup is not None:
            gx, gy = sup.grad
            grad_c = self._E @ np.array((-gx, -gy, 1.0))
            nrm = math.sqrt(float(grad_c @ grad_c))
            n_c = grad_c / nrm
            normal_force = lam * nrm
        else:
            n_c = self.plane.normal
        in_contact = normal_force >= self.params.contact_threshold
        if normal_force > 0.0:
            contact_point = self._o + self._E @ np.array(sup.contact)
            force = normal_force * n_c
            if friction is not None:
                _, fgrad, _, _ = self._friction_terms(c, friction)
                force = force - fgrad   # friction acts on the tip centre in this model: no moment
        else:
            contact_point = c - rr * self.plane.normal
        self._normal_force = normal_force
        self._n_prev = n_c.copy()
        self._P_prev = self._I3 - n_c[:, None] * n_c
        self._c_prev = c.copy()
        defl = np.abs(q[:, None] - theta)
        self.deflection_exceeded = np.any(defl > self.params.max_deflection, axis=1)
        dq = (q - self._q_prev) / dt if dt > 0 else np.zeros(self.n)
        self.state = ArmState(self.time, q.copy(), dq, theta.copy(), self.servo.velocity.copy(), tau, tip, c,
                              contact_point, in_contact, normal_force, force, torque, phi, its, ok)
        return self.state


def joint_state_arrays(state: ArmState, responding: Optional[np.ndarray] = None, prefix: str = 'cube'
                       ) -> Tuple[List[str], np.ndarray, np.ndarray, np.ndarray]:
    """Names, positions (rad), velocities (rad/s), efforts (Nm) of a ``/vsa_cube_sim/measurements`` message.

    Per module i (1-based): ``<prefix><i>_motor_1_joint``, ``_motor_2_joint``, ``_shaft_joint``
    (msg_docs/vsa_cube_sim__measurements.md); effort is the spring torque on the shaft, 0 for the motors. Modules with
    ``responding[i] == False`` are left out (they stopped answering).
    """
    n = state.q.shape[0]
    keep = np.ones(n, dtype=bool) if responding is None else np.asarray(responding, dtype=bool)
    names: List[str] = []
    pos, vel, eff = [], [], []
    for i in range(n):
        if not keep[i]:
            continue
        names += [f'{prefix}{i + 1}_motor_1_joint', f'{prefix}{i + 1}_motor_2_joint', f'{prefix}{i + 1}_shaft_joint']
        pos += [state.theta[i, 0], state.theta[i, 1], state.q[i]]
        vel += [state.dtheta[i, 0], state.dtheta[i, 1], state.dq[i]]
        eff += [0.0, 0.0, state.shaft_torque[i]]
    return names, np.array(pos, dtype=float), np.array(vel, dtype=float), np.array(eff, dtype=float)

