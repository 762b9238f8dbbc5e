"""``drawing_markers``: RViz / Foxglove markers of the drawing graph (thin node).

Geometry from :mod:`..viz.geometry` (pure numpy), messages from :mod:`._markers`. Frames:
``base_link`` (DH frame 0) and ``drawing_plane`` (published once on ``/tf_static``: origin at the
planned circle's centre, x = e1 towards its first point, z = the plane normal, y = z x x).

Publishes
- ``/drawing_markers/scene`` (visualization_msgs/MarkerArray, ``QoS.PLAN``, latched; re-sent when
  the plan changes): ns ``desired_circle`` id 0 (LINE_STRIP, the planned pen path),
  ``surface`` id 0 (TRIANGLE_LIST, the wavy surface as the simulator places it),
  ``planned_stiffness`` ids 0..K-1 (SPHERE ellipsoids of the achieved Cartesian stiffness at the
  pen K_x = (J K_q^-1 J^T)^-1 at K points of the plan, K_q = the planned joint stiffness) and
  ``desired_stiffness`` ids 0..K-1 (the desired Sigma_d of seed 000 eq. (17) at the same points,
  with the scale sigma_min fitted as the optimiser does); sent once the path and the stiffness
  plan are in (the path and surface alone after 2 s without a plan);
- ``/drawing_markers/live`` (MarkerArray, ``QoS.STREAM``, ``publish_rate_hz`` per second of sim
  time): ns ``pen_trace`` ids 0, 1, 2, ... (LINE_STRIP pieces: id k holds the pen tips since
  piece k-1, starting at its last point, so the pieces join into the whole trace and each message
  carries only the new points; the first piece of a run starts with a DELETEALL of ``pen_trace``,
  sent when sim time restarts, e.g. a new trial),
  ``contact_force`` id 0 (ARROW at the pen tip, ``force_scale_mm_per_n``; DELETE without contact),
  ``live_stiffness`` id 0 (the achieved K_x at the pen now, K_q from the measured shaft and motor
  angles through the modules' elastic model; in every live message closest to ``stiffness_rate_hz``
  per second of sim time, default 5: the stiffness changes slowly and its Jacobian and eigen
  decomposition are the costliest part of a live message);
- ``/drawing_markers/tracking_error`` (geometry_msgs/Vector3Stamped, ``QoS.STREAM``, one per pen
  tip, frame ``drawing_plane``): the pen tip's offset from the planned circle, x/y in-plane, z height.

Ellipsoid scale: semi-axis = ``ellipsoid_scale_mm`` x sqrt(eigenvalue in N/m) (see
:func:`..viz.geometry.ellipsoid`); all three ellipsoid namespaces use the same scale.
"""

import math
import pathlib
import sys
from typing import List, Optional

import numpy as np

from ..bags.extract import joint_state_message, stamped_message
from ..config_files import load_parameters, share_file
from ..design_setup import load_design_config
from ..errors import VsaCubebotError
from ..parameter_table import Param, ParameterTable
from ..sim.world import CONFIG_FILE, NODE_NAME, make_surface, world_config_from_parameters
from ..stiffness.conservative import fit_sigma_scale
from ..stiffness.joint import congruence
from ..stiffness.workspace import optimal_sigma
from ..vsa import elastic
from ..vsa.module_config import load_vsa_config
from ..transport import QoS, Transport, run_node
from ..transport.parameter_table import declare_table
from ..transport.messages import (Header, JointState, JointTrajectory, Marker, MarkerArray, Path, PointStamped, TFMessage,
                                  Time, Vector3Stamped, WrenchStamped, vector3_stamped_bytes)
from ..viz import geometry
from ._diagnostics import OK, Diagnostics
from ._joint_names import module_state_names, shaft_names, stiffness_names
from ._markers import arrow, color, delete, line_strip, stiffness_ellipsoid, triangle_list
from ._trajectory_msgs import FRAME_ID, name_order, parse_trajectory
from ._robot_state import transform_msg
from ..topics import (CONTACT_WRENCH, DESIRED_PATH, DRAWING_LIVE, DRAWING_SCENE, MODULE_MEASUREMENTS, PEN_TIP,
                      STIFFNESS_TRAJECTORY, TF_STATIC, TRACKING_ERROR)

PLANE_FRAME = 'drawing_plane'
#: The node's parameters, the one source (msg_docs/parameters/drawing_markers.md).
PARAMETERS = ParameterTable('drawing_markers', (
    Param('arm_config', '', "arm / circle / design file ('' = installed config/vsa_cubebot_arm.yaml)", read_only=True),
    Param('vsa_config', '', "module configuration ('' = installed config/vsa_cube.yaml)", read_only=True),
    Param('world_config', '', "simulated world whose surface is drawn ('' = installed config/vsa_cube_sim.yaml)",
          read_only=True),
    Param('reference_height_mm', None, 'commanded pen tip above the surface mean plane, as given to vsa_cube_sim',
          'mm', type='double', read_only=True, default_from="world_config's reference_height_mm"),
    Param('publish_rate_hz', 20.0, 'live markers per second of sim time', 'Hz', range=(0.0, 1e6), exclusive_min=True,
          read_only=True),
    Param('stiffness_rate_hz', 5.0, 'live stiffness ellipsoids per second of sim time (in the live messages closest '
          'to it; at most publish_rate_hz)', 'Hz', range=(0.0, 1e6), exclusive_min=True, read_only=True),
    Param('ellipsoid_points', 12, 'planned / desired stiffness ellipsoids along the circle', range=(1, 10_000),
          read_only=True),
    Param('ellipsoid_scale_mm', 1.0, 'ellipsoid semi-axis = this x sqrt(stiffness eigenvalue in N/m)', 'mm',
          range=(0.0, 1e6), exclusive_min=True, read_only=True),
    Param('force_scale_mm_per_n', 50.0, 'contact-force arrow length per newton', 'mm/N', range=(0.0, 1e6),
          read_only=True),
    Param('surface_half_size_mm', 75.0, 'surface marker half width', 'mm', range=(0.0, 1e6), read_only=True),
    Param('surface_cells', 24, 'surface grid cells per side', range=(1, 400), read_only=True),
))
DESIRED = color(0.1, 0.1, 0.1, 1.0)
SURFACE = color(0.85, 0.80, 0.65, 0.85)
PLANNED = color(1.0, 0.55, 0.0, 0.45)
SIGMA_D = color(0.1, 0.7, 0.2, 0.35)
LIVE = color(0.9, 0.2, 0.1, 0.6)
TRACE = color(0.1, 0.35, 0.8, 1.0)
FORCE = color(0.85, 0.0, 0.6, 1.0)


class DrawingMarkers:
    """The node. ``subscribe_streams=False`` (the demo, which runs it in its recorder's process):
    no subscriptions to the three 200 Hz inputs; whoever already receives them hands their CDR
    bytes to :meth:`stream_handlers` (same handlers, same order per topic)."""

    def __init__(self, transport: Transport, subscribe_streams: bool = True) -> None:
        t = self.t = transport
        files = declare_table(t, [PARAMETERS['arm_config'], PARAMETERS['vsa_config'], PARAMETERS['world_config']])
        cfg = load_design_config(files['arm_config'] or None)
        self.chain, self.task, self.sigma_ratio = cfg.chain, cfg.task, cfg.sigma_ratio
        self.sigma_min = cfg.sigma_min
        self.n = self.chain.n
        vsa = load_vsa_config(files['vsa_config'] or None)
        self.modules = [m.params for m in vsa.joint_modules()][:self.n]
        world_file = files['world_config'] or str(share_file(CONFIG_FILE))
        params = load_parameters(world_file, NODE_NAME)
        world = world_config_from_parameters(params, world_file, base_dir=pathlib.Path(world_file).parent)
        p = declare_table(t, [q for q in PARAMETERS if q.name not in files],
                          {'reference_height_mm': float(world.reference_height * 1e3)})
        self.surface = make_surface(world.surface, float(p['reference_height_mm']) * 1e-3)
        self.rate = p['publish_rate_hz']
        self.points = p['ellipsoid_points']
        self.scale = p['ellipsoid_scale_mm'] * 1e-3
        self.force_scale = p['force_scale_mm_per_n'] * 1e-3
        self.half = p['surface_half_size_mm'] * 1e-3
        self.cells = p['surface_cells']
        self.stiffness_rate = p['stiffness_rate_hz']
        self.interval_ns = int(1e9 / self.rate) - 1000
        self.stiffness_interval_ns = int(1e9 / self.stiffness_rate) - 1000
        self.last_stiffness_ns: Optional[int] = None
        self.error_of = None      # PointCircleError of the planned circle
        self.stiff_names = shaft_names(self.n) + stiffness_names(self.n)
        self.state_names = module_state_names(self.n)
        self.path = None          # (centre, radius, rotation) of the planned circle
        self.plan = None          # (q (N, n), k (N, n))
        self.trace: List[List[float]] = []     # pen tips not yet sent, after the last sent one
        self.piece = 0                          # id of the next pen_trace piece
        self.last_stamp_ns = -1
        self.last_live_ns: Optional[int] = None
        self.force = np.zeros(3)
        self.k_live: Optional[np.ndarray] = None
        self.q_live: Optional[np.ndarray] = None
        self._measurement: Optional[bytes] = None
        self._wrench: Optional[bytes] = None
        self._fallback = None
        self.diag = Diagnostics(t, f'{t.node_name}: markers')
        self.diag.set(OK, 'waiting for the plan')
        self.scene_pub = t.create_publisher(MarkerArray, DRAWING_SCENE, QoS.PLAN)
        self.live_pub = t.create_publisher(MarkerArray, DRAWING_LIVE, QoS.STREAM)
        self.error_pub = t.create_publisher(Vector3Stamped, TRACKING_ERROR, QoS.STREAM)
        self.static_pub = t.create_publisher(TFMessage, TF_STATIC, QoS.PLAN)
        t.create_subscription(Path, DESIRED_PATH, self._on_path, QoS.PLAN)
        t.create_subscription(JointTrajectory, STIFFNESS_TRAJECTORY, self._on_stiffness, QoS.PLAN)
        # 200 Hz streams: kept as bytes and read straight from the CDR (the wrench and the
        # measurements only at the live rate), a full decode of each costs ~10x more
        if subscribe_streams:
            t.create_serialized_subscription(PointStamped, PEN_TIP, self._on_tip, QoS.TF)  # 100 deep
            t.create_serialized_subscription(WrenchStamped, CONTACT_WRENCH, self._on_wrench, QoS.STREAM)
            t.create_serialized_subscription(JointState, MODULE_MEASUREMENTS, self._on_measurements, QoS.STREAM)

    def stream_handlers(self):
        """{topic: handler(cdr_bytes, info)} of the three 200 Hz inputs (pen tip, wrench, measurements)."""
        return {PEN_TIP: self._on_tip, CONTACT_WRENCH: self._on_wrench, MODULE_MEASUREMENTS: self._on_measurements}

    # ---- plan (latched scene)
    def _on_path(self, msg: Path) -> None:
        pts = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses])
        try:
            self.path = geometry.circle_of_path(pts)
        except VsaCubebotError as exc:
            self.diag.reject('desired path', str(exc))
            return
        self._path_points = pts
        self.error_of = geometry.PointCircleError(*self.path)
        c, _, R = self.path
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, c
        self.static_pub.publish(TFMessage(transforms=[transform_msg(self.t.now_msg(), FRAME_ID, PLANE_FRAME, T)]))
        if self.plan is not None:
            self._publish_scene()
        elif self._fallback is None:   # no stiffness plan within 2 s: the scene without ellipsoids
            self._fallback = self.t.create_timer(2.0, self._scene_without_plan)

    def _on_stiffness(self, msg: JointTrajectory) -> None:
        try:
            _, values = parse_trajectory(msg, self.stiff_names, 'stiffness trajectory')
            if not np.all(values[:, self.n:] > 0):
                raise VsaCubebotError('joint stiffness must be > 0 Nm/rad')
        except VsaCubebotError as exc:
            self.diag.reject('stiffness trajectory', str(exc))
            return
        self.plan = (values[:, :self.n], values[:, self.n:])
        if self.path is not None:
            self._publish_scene()

    def _scene_without_plan(self) -> None:
        if self._fallback is not None:
            self.t.destroy(self._fallback)
            self._fallback = None
        if self.plan is None:
            self._publish_scene()

    def _publish_scene(self) -> None:
        header = Header(stamp=self.t.now_msg(), frame_id=FRAME_ID)
        markers = []
        if self.path is not None:
            closed = np.vstack([self._path_points, self._path_points[:1]])
            markers.append(line_strip(header, 'desired_circle', 0, closed, 0.0015, DESIRED))
            c, _, R = self.path
            tri = geometry.surface_triangles(self.surface.height, c, R, self.half, self.cells)
            markers.append(triangle_list(header, 'surface', 0, tri, SURFACE))
        if self.plan is not None:
            q, k = self.plan
            idx = np.unique(np.linspace(0, len(q), self.points, endpoint=False).astype(int))
            J = self.chain.position_jacobian(q[idx])
            K = geometry.cartesian_stiffness(J, k[idx])
            tips = self.chain.fk(q[idx])[:, :3, 3]
            unit = optimal_sigma(self.sigma_ratio, self.task.normal, 1.0)
            scale = self.sigma_min if self.sigma_min > 0 else fit_sigma_scale(
                congruence(self.chain.position_jacobian(q), unit), k)      # over the whole plan, as the optimiser
            for i, (p, Kx) in enumerate(zip(tips, K)):
                markers.append(stiffness_ellipsoid(header, 'planned_stiffness', i, p, Kx, self.scale, PLANNED))
                markers.append(stiffness_ellipsoid(header, 'desired_stiffness', i, p, unit * scale, self.scale, SIGMA_D))
        if markers:
            self.scene_pub.publish(MarkerArray(markers=markers))
            self.diag.set(OK, 'scene published' if self.plan is not None else 'scene published (no stiffness plan yet)',
                          {'markers': len(markers)})

    # ---- live
    def _on_wrench(self, data: bytes, _info=None) -> None:
        self._wrench = data                  # read at the live rate only

    def _on_measurements(self, data: bytes, _info=None) -> None:
        self._measurement = data             # read at the live rate only (see _live_stiffness)

    def _live_stiffness(self) -> None:
        """K_q (Nm/rad) and q (rad) from the newest measurement: each module's spring stiffness at its
        measured shaft and motor angles; kept from before when a module is missing or not finite."""
        data, self._measurement = self._measurement, None
        if data is None:
            return
        try:
            _, names, values = joint_state_message(data)
            order = name_order(names, self.state_names, 'measurements')
            pos = np.asarray(values, dtype=float)[order].reshape(self.n, 3)
        except (VsaCubebotError, IndexError, ValueError):
            return            # a module not answering, or a malformed message: keep the last live stiffness
        if not np.all(np.isfinite(pos)):
            return
        th1, th2, q = pos[:, 0], pos[:, 1], pos[:, 2]
        self.k_live = np.array([float(elastic.stiffness(m, q[i], th1[i], th2[i])) for i, m in enumerate(self.modules)])
        self.q_live = q

    def _on_tip(self, data: bytes, _info=None) -> None:
        try:
            ns, p = stamped_message(data, 3)
        except VsaCubebotError as exc:
            self.diag.reject('pen tip', str(exc))
            return
        p = list(p)
        sec, nsec = divmod(ns, 1_000_000_000)
        if not all(math.isfinite(v) for v in p):
            self.diag.reject('pen tip', f'non-finite {p}')
            return
        if ns < self.last_stamp_ns:           # sim time restarted (a new trial): new trace
            self.trace.clear()
            self.piece = 0
            self.last_live_ns = self.last_stiffness_ns = None
        self.last_stamp_ns = ns
        self.trace.append(p)
        if self.error_of is not None:
            self.error_pub.publish_serialized(vector3_stamped_bytes(sec, nsec, PLANE_FRAME, self.error_of(p)))
        if self.last_live_ns is None or ns - self.last_live_ns >= self.interval_ns:
            self.last_live_ns = ns
            stiffness = self.last_stiffness_ns is None or ns - self.last_stiffness_ns >= self.stiffness_interval_ns
            if stiffness:
                self.last_stiffness_ns = ns
            self._publish_live(Time(sec=sec, nanosec=nsec), np.array(p), stiffness)

    def _publish_live(self, stamp, tip: np.ndarray, stiffness: bool = True) -> None:
        header = Header(stamp=stamp, frame_id=FRAME_ID)
        markers = []
        if self.piece == 0:
            markers.append(Marker(header=header, ns='pen_trace', action=Marker.DELETEALL))
        if len(self.trace) >= 2 or (self.piece == 0 and self.trace):
            markers.append(line_strip(header, 'pen_trace', self.piece, self.trace, 0.0015, TRACE))
            self.piece += 1
            del self.trace[:-1]                  # the next piece starts where this one ends
        if self._wrench is not None:
            try:
                self.force = np.array(stamped_message(self._wrench, 6)[1][:3])
            except VsaCubebotError:
                pass
            self._wrench = None
        if np.linalg.norm(self.force) > 1e-3:
            markers.append(arrow(header, 'contact_force', 0, tip, tip + self.force * self.force_scale, 0.003, FORCE))
        else:
            markers.append(delete(header, 'contact_force', 0))
        if not stiffness:
            self.live_pub.publish(MarkerArray(markers=markers))
            return
        self._live_stiffness()
        if self.k_live is not None and np.all(self.k_live > 0):
            J = self.chain.position_jacobian(self.q_live)
            K = geometry.cartesian_stiffness(J, self.k_live)
            markers.append(stiffness_ellipsoid(header, 'live_stiffness', 0, tip, K, self.scale, LIVE))
        self.live_pub.publish(MarkerArray(markers=markers))


def main(argv: Optional[List[str]] = None) -> int:
    return run_node(DrawingMarkers, argv, 'drawing_markers')


if __name__ == '__main__':
    sys.exit(main())
