"""What a bag shows: the robot (URDF + TF), the markers and the pen tips, read from the bag alone.

:func:`read_scene` collects ``/robot_description``, ``/tf_static``, ``/tf``, the MarkerArray topics
(``/drawing_markers/scene``, ``/drawing_markers/live``, ``/servo_markers/markers``) and
``/vsa_cube_sim/pen_tip`` of a bag into a :class:`BagScene`; :meth:`BagScene.pose` composes TF
like a tf2 buffer: for each frame on the way to the target, the newest transform stamped at or
before the asked time (static transforms at any time). Times are ns of the messages' header
stamps (sim time in the drawing demo). No middleware: bytes from the bag, decoded by the message
mirrors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple, Union

import numpy as np

from ..bags import extract
from ..bags.reader import BagReader
from ..errors import BagError, InputError
from ..transport.messages import Marker, MarkerArray, String, TFMessage, deserialize
from ..rotations import matrix_from_wxyz
from .robot_tree import RobotTree
from ..topics import DRAWING_LIVE, DRAWING_SCENE, PEN_TIP, ROBOT_DESCRIPTION, SERVO_MARKERS, TF, TF_STATIC

MARKER_TOPICS = (DRAWING_SCENE, DRAWING_LIVE, SERVO_MARKERS)
TOPICS = (ROBOT_DESCRIPTION, TF_STATIC, TF, PEN_TIP) + MARKER_TOPICS


def _pose(t) -> np.ndarray:
    T = np.eye(4)
    r = t.rotation
    T[:3, :3] = matrix_from_wxyz((r.w, r.x, r.y, r.z))
    T[:3, 3] = (t.translation.x, t.translation.y, t.translation.z)
    return T


def _ns(stamp) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass
class FrameSeries:
    """The /tf history of one child frame: its parent, stamps (ns, sorted) and poses (N, 4, 4)."""
    parent: str
    stamps: np.ndarray
    poses: np.ndarray


@dataclass
class BagScene:
    urdf: Optional[str]
    tree: Optional[RobotTree]
    static: Dict[str, Tuple[str, np.ndarray]]           # child -> (parent, parent_T_child)
    frames: Dict[str, FrameSeries]                        # /tf, per child
    scene_markers: List[Marker]                      # the newest latched scene
    live: List[Tuple[int, Marker]]                   # (stamp ns, marker), in bag order
    tips: Tuple[np.ndarray, np.ndarray] = field(default_factory=lambda: (np.zeros(0, np.int64), np.zeros((0, 3))))
    window_ns: Optional[Tuple[int, int]] = None           # the --start/--end window (header-stamp ns)

    @property
    def time_range_ns(self) -> Tuple[int, int]:
        """First and last /tf stamp (else pen tip, else live marker stamps)."""
        stamps = [s.stamps for s in self.frames.values() if s.stamps.size]
        if not stamps and self.tips[0].size:
            stamps = [self.tips[0]]
        if not stamps and self.live:
            stamps = [np.array([t for t, _ in self.live])]
        if not stamps:
            raise BagError('the bag has no /tf, pen tip or live markers: nothing moves in it')
        allt = np.concatenate(stamps)
        return int(allt.min()), int(allt.max())

    def parent_of(self, frame: str) -> Optional[str]:
        if frame in self.frames:
            return self.frames[frame].parent
        if frame in self.static:
            return self.static[frame][0]
        return None

    def has_frame(self, frame: str) -> bool:
        return frame in self.frames or frame in self.static or any(
            p == frame for p, _ in self.static.values()) or any(s.parent == frame for s in self.frames.values())

    def pose(self, frame: str, target: str, t_ns: int) -> np.ndarray:
        """Pose (4x4) of ``frame`` in ``target`` at ``t_ns`` (newest /tf at or before it; the first one
        before the first stamp). InputError when the frames are not connected."""
        def chain(f: str) -> List[str]:
            out = [f]
            while len(out) < 1000:
                p = self.parent_of(out[-1])
                if p is None:
                    break
                out.append(p)
            return out
        up, down = chain(frame), chain(target)
        common = next((f for f in up if f in down), None)
        if common is None:
            raise InputError('TF frames', f'{frame} -> {target}', 'frames connected in /tf and /tf_static')

        def to_root(path: List[str]) -> np.ndarray:
            T = np.eye(4)
            for f in path[:path.index(common)]:
                if f in self.frames:
                    s = self.frames[f]
                    k = max(0, int(np.searchsorted(s.stamps, t_ns, side='right')) - 1)
                    P = s.poses[k]
                else:
                    P = self.static[f][1]
                T = P @ T
            return T
        return np.linalg.inv(to_root(down)) @ to_root(up)

    def live_at(self, t_ns: int) -> Dict[Tuple[str, int], Marker]:
        """The live markers shown at ``t_ns``: per (ns, id) the newest ADD at or before it, minus those
        deleted since (DELETE of the id, DELETEALL of the namespace or of everything)."""
        shown: Dict[Tuple[str, int], Marker] = {}
        for stamp, m in self.live:
            if stamp > t_ns:
                break
            if m.action == Marker.DELETEALL:
                for key in [k for k in shown if not m.ns or k[0] == m.ns]:
                    del shown[key]
            elif m.action == Marker.DELETE:
                shown.pop((m.ns, m.id), None)
            else:
                shown[(m.ns, m.id)] = m
        return shown


def read_scene(bag: Union[str, Path], start_s: Optional[float] = None, end_s: Optional[float] = None) -> BagScene:
    """Everything :mod:`.render` draws, from ``bag`` (see module docstring). ``start_s`` / ``end_s``
    limit the moving parts (pen tips, /tf, live markers) to that window of header-stamp seconds
    counted from the first /tf (else pen-tip) stamp; latched topics are always read."""
    reader = BagReader(bag)
    datas: Dict[str, List[bytes]] = {t: [] for t in TOPICS}
    for m in reader.messages(topics=list(TOPICS)):
        datas[m.topic].append(m.data)
    urdf = deserialize(String, datas[ROBOT_DESCRIPTION][-1]).data if datas[ROBOT_DESCRIPTION] else None
    tree = RobotTree.from_urdf(urdf) if urdf else None
    static: Dict[str, Tuple[str, np.ndarray]] = {}
    for d in datas[TF_STATIC]:
        for tr in deserialize(TFMessage, d).transforms:
            static[tr.child_frame_id] = (tr.header.frame_id, _pose(tr.transform))
    series: Dict[str, Tuple[str, List[int], List[np.ndarray]]] = {}
    for d in datas[TF]:
        for tr in deserialize(TFMessage, d).transforms:
            entry = series.setdefault(tr.child_frame_id, (tr.header.frame_id, [], []))
            entry[1].append(_ns(tr.header.stamp))
            entry[2].append(_pose(tr.transform))
    frames = {}
    for child, (parent, stamps, poses) in series.items():
        st = np.array(stamps, dtype=np.int64)
        order = np.argsort(st, kind='stable')
        frames[child] = FrameSeries(parent, st[order], np.array(poses)[order])
    tip_t = extract.header_stamps(datas[PEN_TIP])
    tips = extract.stamped_floats(datas[PEN_TIP], 3)
    scene: List[Marker] = []
    for d in datas[DRAWING_SCENE][-1:]:
        scene = list(deserialize(MarkerArray, d).markers)
    live: List[Tuple[int, Marker]] = []
    for topic in (DRAWING_LIVE, SERVO_MARKERS):
        for d in datas[topic]:
            for mk in deserialize(MarkerArray, d).markers:
                live.append((_ns(mk.header.stamp), mk))
    live.sort(key=lambda x: x[0])
    out = BagScene(urdf, tree, static, frames, scene, live, (tip_t, tips))
    if start_s is not None or end_s is not None:
        t0, _ = out.time_range_ns
        lo = t0 + int((start_s or 0.0) * 1e9)
        hi = t0 + int(end_s * 1e9) if end_s is not None else np.iinfo(np.int64).max
        if hi < lo:
            raise InputError('--end', end_s, f'a time after --start {start_s} s')
        for s in out.frames.values():
            keep = (s.stamps >= lo) & (s.stamps <= hi)
            s.stamps, s.poses = s.stamps[keep], s.poses[keep]
        keep = (tip_t >= lo) & (tip_t <= hi)
        out.tips = (tip_t[keep], tips[keep])
        # live markers before the window still define what is shown at its start
        out.live = [(t, m) for t, m in out.live if t <= hi]
        out.window_ns = (lo, hi)
    return out


__all__ = ['BagScene', 'FrameSeries', 'read_scene', 'visual_summary', 'MARKER_TOPICS', 'TOPICS']


def visual_summary(scene: BagScene) -> dict:
    """What a viewer would show of ``scene`` (for ``vsa-cubebot analyze``): the robot, the TF frames
    and their rate, the marker namespaces, and TF checked against the simulator's pen tip (the
    largest distance, m, between the ``pen_tip`` frame in ``base_link`` and ``/vsa_cube_sim/pen_tip``
    over the pen-tip samples that have a /tf message with the same stamp)."""
    out: dict = {}
    if scene.tree is not None:
        out['robot'] = {'name': scene.tree.name, 'root_link': scene.tree.root_link, 'links': len(scene.tree.links),
                        'moving_joints': [j.name for j in scene.tree.moving]}
    out['tf_static_frames'] = sorted(scene.static)
    out['tf_frames'] = sorted(scene.frames)
    stamps = [s.stamps for s in scene.frames.values() if s.stamps.size > 1]
    if stamps:
        s = max(stamps, key=len)
        span = (s[-1] - s[0]) * 1e-9
        out['tf_rate_hz'] = float((len(s) - 1) / span) if span > 0 else None
    namespaces: dict = {}
    for m in scene.scene_markers:
        namespaces.setdefault(m.ns, set()).add(m.id)
    for _, m in scene.live:
        if m.action != Marker.DELETEALL:
            namespaces.setdefault(m.ns, set()).add(m.id)
    out['marker_namespaces'] = {ns: len(ids) for ns, ids in sorted(namespaces.items())}
    t, tips = scene.tips
    if t.size and scene.has_frame('pen_tip') and scene.has_frame('base_link') and scene.frames:
        moving = next(iter(scene.frames.values())).stamps
        have = np.isin(t, moving)
        if have.any():
            err = [float(np.linalg.norm(scene.pose('pen_tip', 'base_link', int(ti))[:3, 3] - p))
                   for ti, p in zip(t[have], tips[have])]
            out['pen_tip_tf_vs_topic_max_m'] = max(err)
        out['pen_tip_samples_with_tf'] = int(have.sum())
        out['pen_tip_samples'] = int(t.size)
    return out
