"""Trajectory, path and joint-state messages of the VSA-CubeBot graph nodes (parsing, validation, builders).

- :func:`trajectory_msg` / :func:`parse_trajectory`: ``trajectory_msgs/JointTrajectory`` <->
  ``(t (N,) s, values (N, m))`` ordered by the expected joint names (the message may list them in
  any order; names: :mod:`._joint_names`). :func:`parse_trajectory` raises :class:`InputError`
  naming what is wrong: missing or extra names, a point with the wrong number of positions,
  NaN/inf, times not increasing.
- :func:`path_msg`, :func:`joint_state_msg`: builders.
"""

from typing import Optional, Sequence, Tuple

import numpy as np

from ..errors import InputError
from ..transport.messages import (Header, JointState, JointTrajectory, JointTrajectoryPoint, Path, Point, Pose,
                                  PoseStamped, Quaternion, Time)
from ._stamps import duration, seconds

FRAME_ID = 'base_link'


def trajectory_msg(names: Sequence[str], t: np.ndarray, values: np.ndarray, stamp: Optional[Time] = None,
                   frame_id: str = FRAME_ID) -> JointTrajectory:
    """A JointTrajectory with one point per row of ``values`` (N, len(names)) at ``t`` (N,) s."""
    values = np.asarray(values, dtype=float)
    points = [JointTrajectoryPoint(positions=row.tolist(), time_from_start=duration(tk))
              for tk, row in zip(np.asarray(t, dtype=float), values)]
    return JointTrajectory(header=Header(stamp=stamp or Time(), frame_id=frame_id),
                           joint_names=list(names), points=points)


def name_order(given: Sequence[str], expected: Sequence[str], field: str) -> np.ndarray:
    """Index into ``given`` for each expected name; InputError for missing, extra or repeated names."""
    given = list(given)
    if len(set(given)) != len(given):
        raise InputError(f'{field} joint_names', given, 'distinct names')
    missing = [n for n in expected if n not in given]
    extra = [n for n in given if n not in expected]
    if missing or extra:
        raise InputError(f'{field} joint_names', given,
                         f'exactly {list(expected)} (missing {missing}, unexpected {extra})')
    return np.array([given.index(n) for n in expected], dtype=int)


def parse_trajectory(msg: JointTrajectory, expected: Sequence[str], field: str = 'trajectory',
                     min_points: int = 2) -> Tuple[np.ndarray, np.ndarray]:
    """``(t (N,) s, values (N, len(expected)))`` from ``msg``, reordered to ``expected``.

    Rejects (InputError): wrong joint names, fewer than ``min_points`` points, a point whose
    positions do not match the joint names in length, non-finite values, times not strictly
    increasing or negative.
    """
    order = name_order(msg.joint_names, expected, field)
    m = len(msg.joint_names)
    pts = msg.points
    if len(pts) < min_points:
        raise InputError(f'{field} points', len(pts), f'at least {min_points} points')
    values = np.empty((len(pts), m))
    t = np.empty(len(pts))
    for k, p in enumerate(pts):
        if len(p.positions) != m:
            raise InputError(f'{field} point {k} positions', f'{len(p.positions)} values',
                             f'{m} (one per joint name)')
        values[k] = p.positions
        t[k] = seconds(p.time_from_start)
    if not np.all(np.isfinite(values)):
        k, j = np.argwhere(~np.isfinite(values))[0]
        raise InputError(f'{field} point {int(k)} {msg.joint_names[int(j)]}', float(values[k, j]), 'a finite number')
    if t[0] < 0 or np.any(np.diff(t) <= 0):
        raise InputError(f'{field} time_from_start', t.tolist()[:8], 'non-negative, strictly increasing times (s)')
    return t, values[:, order]


def joint_state_msg(names: Sequence[str], position: Sequence[float], velocity: Sequence[float],
                    effort: Sequence[float], stamp: Time) -> JointState:
    return JointState(header=Header(stamp=stamp, frame_id=''), name=list(names), position=list(map(float, position)),
                      velocity=list(map(float, velocity)), effort=list(map(float, effort)))


def path_msg(t: np.ndarray, positions: np.ndarray, rotations: np.ndarray, stamp: Time, frame_id: str = FRAME_ID):
    """nav_msgs/Path: pose k at ``positions[k]`` (m) with orientation ``rotations[k]`` (3x3);
    ``poses[k].header.stamp`` = time from the start of the period (s, as the topic contract says)."""
    # here: rotations imports Pinocchio (~0.1 s CPU), which the nodes that only parse or build
    # trajectories here (preset_lookup, stiffness_optimizer, module_bridge) need not load at start-up
    from ..rotations import quaternion_xyzw
    poses = []
    for tk, p, R in zip(t, positions, rotations):
        x, y, z, w = quaternion_xyzw(R)
        d = duration(tk)
        poses.append(PoseStamped(header=Header(stamp=Time(sec=d.sec, nanosec=d.nanosec), frame_id=frame_id),
                                 pose=Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                           orientation=Quaternion(x=x, y=y, z=z, w=w))))
    return Path(header=Header(stamp=stamp, frame_id=frame_id), poses=poses)
