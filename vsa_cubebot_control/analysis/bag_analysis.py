"""Offline analysis of a bag: find what it holds, run the matching analyses, JSON + PNG.

Analyses (each runs when its topics are present; otherwise the missing topics are reported):

- ``drawing`` (seed 000 circle drawing): needs ``/vsa_cube_sim/pen_tip`` and
  ``/circle/desired_path``; uses ``/vsa_cube_sim/in_contact`` and ``/vsa_cube_sim/contact_wrench``
  when present. Metrics from :func:`~vsa_cubebot_control.metrics.drawing.drawing_metrics`
  (the demo's own function): the desired path is the last Path message, the plane normal its
  best-fit plane normal. Sample times: header stamps (log times when stamps are zero / not
  monotonic; Bool has no header, so contact flags use log times). Each series is weighted on its
  own clock, so no cross-series time alignment is needed.
- ``steps`` (seed 001 dynamic tests): needs ``/cartesian_stiffness_servo/target_pose`` and
  ``/cartesian_stiffness_servo/current_pose`` and no ``/ft_sensor/wrench``; times are log
  (receive) times for both, as targets are often published unstamped. Every target whose
  position moves by more than 0.1 mm starts a step along the axis of largest change; the
  response is the current pose along that axis until the next target (or the bag end);
  :func:`~vsa_cubebot_control.metrics.step.step_response_metrics`.
- ``static_stiffness`` (seed 001 pedestal tests): needs ``/ft_sensor/wrench`` and
  ``/cartesian_stiffness_servo/target_pose``. Each target starts a hold; the hold's wrench is
  the mean of the second half of its ``/ft_sensor/wrench`` samples; offsets are commanded poses
  relative to the first target; zero-offset holds are nominal readings, subtracted from the
  holds that follow them; 6x6 fit by
  :func:`~vsa_cubebot_control.metrics.stiffness_fit.fit_stiffness_matrix` with
  ``wrench_sign=-1`` (the sensor reports the pedestal's wrench on the tool). The desired
  stiffness (last ``/cartesian_stiffness_servo/target_stiffness``) is reported beside it.
- ``joint_states``: any ``sensor_msgs/JointState`` on ``/joint_states``: rate, gaps, ranges.

Time windows (``start_s``/``end_s``) are seconds from the first message of the bag, on the log
(receive) clock, applied when reading; the desired path and target stiffness published before
the window start still apply (they are latched plans / settings).
"""

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ..bags import extract
from ..bags.info import CLOCK_NAMES, log_clock
from ..bags.reader import BagReader, TopicInfo
from ..bags.window import check_window
from ..errors import BagError, InputError, VsaCubebotError
from ..metrics.drawing import REPORT_FIELDS, drawing_metrics, error_over_time, plane_axes, plane_normal_from_path
from ..metrics.step import step_response_metrics
from ..metrics.stiffness_fit import fit_stiffness_matrix, offset_between
from ..plotting import pyplot, save_figure
from ..transport import messages
from ..topics import (CONTACT_WRENCH, CURRENT_POSE, DESIRED_PATH, FT_WRENCH, IN_CONTACT, JOINT_STATES, PEN_TIP,
                      TARGET_POSE, TARGET_STIFFNESS)

#: Topic -> ROS type each analysis expects.
EXPECTED_TYPES = {
    PEN_TIP: 'geometry_msgs/msg/PointStamped', IN_CONTACT: 'std_msgs/msg/Bool',
    CONTACT_WRENCH: 'geometry_msgs/msg/WrenchStamped', DESIRED_PATH: 'nav_msgs/msg/Path',
    TARGET_POSE: 'geometry_msgs/msg/PoseStamped', CURRENT_POSE: 'geometry_msgs/msg/PoseStamped',
    TARGET_STIFFNESS: 'std_msgs/msg/Float64MultiArray', FT_WRENCH: 'geometry_msgs/msg/WrenchStamped',
    JOINT_STATES: 'sensor_msgs/msg/JointState',
}
NEEDS = {
    'drawing': (PEN_TIP, DESIRED_PATH),
    'steps': (TARGET_POSE, CURRENT_POSE),
    'static_stiffness': (TARGET_POSE, FT_WRENCH),
    'joint_states': (JOINT_STATES,),
}
_STEP_MIN_M = 1e-4
#: Latched plans / settings: a time window keeps those published before its start.
_SETTINGS = (DESIRED_PATH, TARGET_STIFFNESS)


@dataclass
class Series:
    """Raw messages of one topic: log times (ns) and CDR payloads."""

    log_ns: np.ndarray
    datas: List[bytes]


@dataclass
class Analysis:
    """Everything ``vsa-cubebot analyze`` reports about one bag."""

    bag: str
    name: str
    read: Dict[str, Any]
    topics: List[Dict[str, Any]]
    results: Dict[str, Any] = field(default_factory=dict)
    missing: Dict[str, List[str]] = field(default_factory=dict)
    skipped: List[Dict[str, str]] = field(default_factory=list)
    problems: List[str] = field(default_factory=list)
    plots: List[str] = field(default_factory=list)
    time_range_s: Tuple[float, float] = (0.0, 0.0)

    @property
    def analysed(self) -> bool:
        return bool(self.results)

    def to_json(self) -> Dict[str, Any]:
        """Top level: the demo's report.json trial-entry fields (``name``, ``bag``, and for a
        drawing run ``mse_mm2``, ``contact_share``, ``peak_force_n``, ``mean_force_n``) plus
        ``messages_read`` / ``messages_lost``; servo results under ``steps`` /
        ``static_stiffness``; everything else under ``details``."""
        out: Dict[str, Any] = {'name': self.name}
        drawing = self.results.get('drawing')
        if drawing:
            for key in REPORT_FIELDS:
                out[key] = drawing[key]
        out['bag'] = self.bag
        out['messages_read'] = int(self.read['messages_read'])
        out['messages_lost'] = int(self.read['messages_lost'])
        for key in ('steps', 'static_stiffness'):
            if key in self.results:
                out[key] = self.results[key]
        out['details'] = {
            'read': self.read, 'time_range_s': list(self.time_range_s), 'topics': self.topics,
            'results': self.results, 'missing_topics': self.missing, 'skipped_topics': self.skipped,
            'problems': self.problems, 'plots': self.plots}
        return json_safe(out)


def json_safe(value: Any) -> Any:
    """Plain JSON values: numpy scalars/arrays converted, NaN and infinities -> None."""
    if isinstance(value, dict):
        return {str(k): json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if isinstance(value, (np.floating, float)):
        f = float(value)
        return f if np.isfinite(f) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _known_types() -> set:
    return set(messages.all_types())


def analyze_bag(path, *, plots_dir: Optional[os.PathLike] = None, start_s: Optional[float] = None,
                end_s: Optional[float] = None, name: Optional[str] = None,
                progress=None) -> Analysis:
    """Analyse the bag at ``path`` (file, ``.part`` or rosbag2 directory); see module docstring.

    Raises :class:`BagError` only when the bag cannot be opened at all, :class:`InputError` for
    a bad time window.
    """
    check_window(start_s, end_s)
    plots = Path(plots_dir) if plots_dir is not None else None
    if plots is not None and plots.exists() and not plots.is_dir():
        raise InputError('--plots', str(plots), 'a directory (or a name that does not exist yet), not a file')
    reader = BagReader(path)
    topics = reader.topics()
    known = _known_types()
    wanted = {t for t, info in topics.items()
              if t in EXPECTED_TYPES and info.ros_type == EXPECTED_TYPES[t]}
    first_ns = _first_log_time(reader) if (start_s is not None or end_s is not None) else None
    start_ns = None if start_s is None else first_ns + int(start_s * 1e9)
    end_ns = None if end_s is None else first_ns + int(end_s * 1e9)
    series = reader.collect(wanted, end_ns=end_ns)
    report = reader.report
    if progress is not None:
        progress(report.messages_read)
    if start_ns is not None:  # plans and settings published before the window still apply
        for topic, (times, datas) in series.items():
            if topic not in _SETTINGS:
                keep = [k for k, t in enumerate(times) if t >= start_ns]
                series[topic] = ([times[k] for k in keep], [datas[k] for k in keep])
    data = {t: Series(np.array(v[0], dtype=np.int64), v[1]) for t, v in series.items() if v[1]}
    stem = Path(path).name
    for suffix in ('.part', '.mcap'):
        stem = stem[:-len(suffix)] if stem.endswith(suffix) else stem
    t0 = report.first_time_ns or 0
    read = report.as_dict()
    read['log_clock'] = log_clock(report.first_time_ns, topics)  # the clock of the topic rates
    result = Analysis(
        bag=str(path), name=name or stem, read=read,
        topics=_topic_table(topics, known, report, data),
        time_range_s=(0.0, ((report.last_time_ns or t0) - t0) * 1e-9))
    for topic, info in sorted(topics.items()):
        if info.ros_type not in known:
            result.skipped.append({'topic': topic, 'type': info.ros_type, 'reason': 'unknown type'})
        elif topic in EXPECTED_TYPES and info.ros_type != EXPECTED_TYPES[topic]:
            result.skipped.append({'topic': topic, 'type': info.ros_type,
                                   'reason': f'expected {EXPECTED_TYPES[topic]}'})
        elif topic not in EXPECTED_TYPES:
            result.skipped.append({'topic': topic, 'type': info.ros_type, 'reason': 'not analysed'})
    if report.messages_lost or report.truncated or report.problems:
        result.problems.extend(report.problems)
    if plots is not None:
        try:
            plots.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError('--plots', str(plots), f'a directory that can be created ({exc.strerror})') from None
    malformed: Dict[str, int] = {}  # topic -> messages dropped because their CDR does not decode

    def absent(key: str) -> bool:
        """Record why ``key`` cannot run: a needed topic missing, or present with every message
        malformed (said as such, not as missing); True when it cannot."""
        gone = [t for t in NEEDS[key] if t not in data]
        lost = [t for t in gone if t in malformed]
        if lost:
            result.problems.append(f'{key}: not analysed: every message on ' + ', '.join(
                f'{t} ({malformed[t]})' for t in lost) + ' is malformed')
        if len(lost) < len(gone):
            result.missing[key] = [t for t in gone if t not in lost]
        return bool(gone)

    def attempt(key: str, func) -> None:
        if key == 'steps' and FT_WRENCH in data:
            return  # a pedestal run: its steps are static holds
        if absent(key):
            return
        try:
            try:
                value, figures = func(data, plots, result.name)
            except (struct.error, IndexError, ValueError, UnicodeDecodeError):
                # the fast extractors met a malformed payload: drop what does not decode, retry once
                dropped = _drop_malformed(data)
                if not dropped:
                    raise
                for topic, count in sorted(dropped.items()):
                    result.problems.append(f'{topic}: {count} malformed message(s) skipped')
                    malformed[topic] = malformed.get(topic, 0) + count
                if absent(key):
                    return
                value, figures = func(data, plots, result.name)
        except VsaCubebotError as exc:
            result.problems.append(f'{key}: {exc}')
            return
        except (ValueError, IndexError, struct.error, np.linalg.LinAlgError) as exc:
            result.problems.append(f'{key}: cannot analyse: {exc}')
            return
        result.results[key] = value
        result.plots.extend(figures)

    attempt('drawing', _drawing)
    attempt('steps', _steps)
    attempt('static_stiffness', _static_stiffness)
    attempt('joint_states', _joint_states)
    return result


def _drop_malformed(data: Dict[str, Series]) -> Dict[str, int]:
    """Remove, in place, messages whose CDR payload does not decode as the topic's type (a bag
    written by a faulty tool: the chunk CRC is fine, the message is not); returns the count per
    topic. Topics left with no message are removed."""
    dropped: Dict[str, int] = {}
    for topic in list(data):
        series = data[topic]
        keep = []
        for k, payload in enumerate(series.datas):
            try:
                messages.deserialize(EXPECTED_TYPES[topic], payload)
            except VsaCubebotError:
                continue
            keep.append(k)
        if len(keep) < len(series.datas):
            dropped[topic] = len(series.datas) - len(keep)
            if keep:
                data[topic] = Series(series.log_ns[keep], [series.datas[k] for k in keep])
            else:
                del data[topic]
    return dropped


def _first_log_time(reader: BagReader) -> int:
    for msg in reader.messages():
        return msg.log_time_ns
    raise BagError(f'{reader.path}: no readable message')


def _topic_table(topics: Dict[str, TopicInfo], known: set, report, data) -> List[Dict[str, Any]]:
    rows = []
    for topic, info in sorted(topics.items()):
        row: Dict[str, Any] = {'topic': topic, 'type': info.ros_type,
                               'messages': info.message_count, 'known_type': info.ros_type in known}
        series = data.get(topic)
        if series is not None and series.log_ns.size:
            row['messages_read'] = int(series.log_ns.size)
            if series.log_ns.size > 1:
                span = (series.log_ns[-1] - series.log_ns[0]) * 1e-9
                row['rate_hz'] = float((series.log_ns.size - 1) / span) if span > 0 else None
        rows.append(row)
    return rows


def _seconds(ns: np.ndarray) -> np.ndarray:
    return (ns - ns[0]).astype(np.float64) * 1e-9 if ns.size else ns.astype(np.float64)


def _times(series: Series) -> np.ndarray:
    return _seconds(extract.sample_times(extract.header_stamps(series.datas), series.log_ns))


def _decode_last(series: Series, ros_type: str):
    last_error = None
    for data in reversed(series.datas):
        try:
            return messages.deserialize(ros_type, data)
        except Exception as exc:  # a damaged message: try the previous one
            last_error = exc
    raise BagError(f'no decodable {ros_type} message ({last_error})')


# -- drawing --------------------------------------------------------------------------------
def drawing_series(path) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pen-tip header stamps (T,) s, pen tips (T, 3) m, desired path points (M, 3) m) of a
    drawing bag: the series behind its ``drawing`` analysis, for plots."""
    reader = BagReader(path)
    datas: Dict[str, List[bytes]] = {PEN_TIP: [], DESIRED_PATH: []}
    for m in reader.messages(topics=list(datas)):
        datas[m.topic].append(m.data)
    if not datas[PEN_TIP] or not datas[DESIRED_PATH]:
        raise BagError(f'{path}: no drawing data (needs {PEN_TIP} and {DESIRED_PATH})')
    tips = extract.stamped_floats(datas[PEN_TIP], 3)
    times = extract.header_stamps(datas[PEN_TIP]) * 1e-9
    path_msg = messages.deserialize(EXPECTED_TYPES[DESIRED_PATH], datas[DESIRED_PATH][-1])
    points = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in path_msg.poses])
    return times, tips, points


def _drawing(data: Dict[str, Series], plots: Optional[Path], name: str):
    path_msg = _decode_last(data[DESIRED_PATH], EXPECTED_TYPES[DESIRED_PATH])
    points = np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z]
                       for p in path_msg.poses], dtype=float)
    if points.shape[0] < 3:
        raise BagError(f'{DESIRED_PATH} holds {points.shape[0]} poses; the circle needs at least 3')
    normal = plane_normal_from_path(points)
    tip_t = _times(data[PEN_TIP])
    tips = extract.stamped_floats(data[PEN_TIP].datas, 3)
    kwargs: Dict[str, Any] = {}
    if IN_CONTACT in data:
        kwargs['contact_times'] = _seconds(data[IN_CONTACT].log_ns)
        kwargs['in_contact'] = extract.bools(data[IN_CONTACT].datas)
    force_t = forces = None
    if CONTACT_WRENCH in data:
        force_t = _times(data[CONTACT_WRENCH])
        forces = extract.stamped_floats(data[CONTACT_WRENCH].datas, 6)[:, :3]
        kwargs['force_times'] = force_t
        kwargs['contact_forces'] = forces
    metrics = drawing_metrics(tip_t, tips, points, normal, **kwargs)
    value = metrics.as_dict()
    value.update({'plane_normal': normal.tolist(), 'path_points': int(points.shape[0]),
                  'uses': [t for t in (PEN_TIP, DESIRED_PATH, IN_CONTACT, CONTACT_WRENCH) if t in data]})
    figures = []
    if plots is not None:
        times, errors, running = error_over_time(tip_t, tips, points, normal)
        figures = _plot_drawing(plots, name, points, tips, normal, times, errors, running,
                                force_t, forces, kwargs.get('contact_times'), kwargs.get('in_contact'))
    return value, figures


# -- servo step responses ---------------------------------------------------------------------
def _poses(series: Series) -> Tuple[np.ndarray, np.ndarray]:
    values = extract.stamped_floats(series.datas, 7)
    return _log_seconds(series), values


def _log_seconds(series: Series) -> np.ndarray:
    """Log (receive) times in s: the servo analyses compare commands (often unstamped) with
    measurements, so they use the recorder's clock for both."""
    return series.log_ns.astype(np.float64) * 1e-9


def _steps(data: Dict[str, Series], plots: Optional[Path], name: str):
    target_t, targets = _poses(data[TARGET_POSE])
    current_t, current = _poses(data[CURRENT_POSE])
    if current_t.size < 3:
        raise BagError(f'{CURRENT_POSE} has {current_t.size} samples; a step needs at least 3')
    origin = min(target_t[0], current_t[0])
    steps = []
    figures_data = []
    previous = None
    for k in range(targets.shape[0]):
        goal = targets[k, :3]
        start = target_t[k]
        if previous is None:
            before = np.searchsorted(current_t, start, side='right') - 1
            previous = current[max(before, 0), :3]
        delta = goal - previous
        previous = goal
        axis = int(np.argmax(np.abs(delta)))
        if abs(delta[axis]) < _STEP_MIN_M:
            continue
        stop = target_t[k + 1] if k + 1 < targets.shape[0] else np.inf
        window = (current_t >= start) & (current_t < stop)
        if np.count_nonzero(window) < 3:
            continue
        before = np.searchsorted(current_t, start, side='right') - 1
        t = np.concatenate([[start], current_t[window]])
        y = np.concatenate([[current[max(before, 0), axis]], current[window, axis]])
        keep = np.concatenate([[True], np.diff(t) > 0])
        m = step_response_metrics(t[keep], y[keep], float(goal[axis]), step_time=float(start))
        entry = m.as_dict()
        entry.update({'axis': 'xyz'[axis], 'step_m': float(delta[axis]),
                      'start_s': float(start - origin)})
        steps.append(entry)
        figures_data.append((t[keep] - start, y[keep], float(goal[axis]), entry))
    if not steps:
        raise BagError(f'no position step larger than {_STEP_MIN_M * 1e3:.1f} mm in {TARGET_POSE}')
    figures = _plot_steps(plots, name, figures_data) if plots is not None else []
    return steps, figures


# -- static stiffness ------------------------------------------------------------------------
def _static_stiffness(data: Dict[str, Series], plots: Optional[Path], name: str):
    target_t, targets = _poses(data[TARGET_POSE])
    ft_t = _log_seconds(data[FT_WRENCH])
    wrenches = extract.stamped_floats(data[FT_WRENCH].datas, 6)
    p0, q0 = targets[0, :3], targets[0, 3:]
    offsets, measured, nominals = [], [], []
    nominal = None
    for k in range(targets.shape[0]):
        stop = target_t[k + 1] if k + 1 < targets.shape[0] else np.inf
        inside = np.nonzero((ft_t >= target_t[k]) & (ft_t < stop))[0]
        if inside.size < 2:
            continue
        hold = wrenches[inside[inside.size // 2:]].mean(axis=0)
        offset = offset_between(p0, q0, targets[k, :3], targets[k, 3:])
        if np.max(np.abs(offset)) < 1e-9:
            nominal = hold
            continue
        offsets.append(offset)
        measured.append(hold)
        nominals.append(nominal if nominal is not None else np.zeros(6))
    fit = fit_stiffness_matrix(np.array(offsets).reshape(-1, 6), np.array(measured).reshape(-1, 6),
                               np.array(nominals).reshape(-1, 6), wrench_sign=-1)
    value = fit.as_dict()
    value['nominal_subtracted'] = nominal is not None
    if TARGET_STIFFNESS in data:
        desired = extract.float64_multi_array(data[TARGET_STIFFNESS].datas[-1])
        if desired.size in (6, 36):
            diag = desired if desired.size == 6 else np.diag(desired.reshape(6, 6))
            value['desired_diagonal'] = diag.tolist()
            with np.errstate(divide='ignore', invalid='ignore'):
                value['ratio_to_desired'] = [float(v) if np.isfinite(v) else None
                                             for v in fit.diagonal() / diag]
    figures = _plot_stiffness(plots, name, fit.matrix) if plots is not None else []
    return value, figures


# -- joint states ----------------------------------------------------------------------------
def _joint_states(data: Dict[str, Series], plots: Optional[Path], name: str):
    series = data[JOINT_STATES]
    js = extract.joint_states(series.datas)
    t = _seconds(extract.sample_times(js.stamps_ns, series.log_ns))
    gaps = np.diff(t) if t.size > 1 else np.zeros(0)
    joints = {}
    with np.errstate(all='ignore'):
        for k, joint in enumerate(js.names):
            col = js.position[:, k]
            if np.all(np.isnan(col)):
                continue
            joints[joint] = {'min': float(np.nanmin(col)), 'max': float(np.nanmax(col)),
                             'mean': float(np.nanmean(col))}
    value = {'messages': int(t.size), 'duration_s': float(t[-1]) if t.size else 0.0,
             'rate_hz': float((t.size - 1) / t[-1]) if t.size > 1 and t[-1] > 0 else None,
             'max_gap_s': float(gaps.max()) if gaps.size else 0.0, 'joints': joints}
    figures = _plot_joints(plots, name, t, js) if plots is not None else []
    return value, figures


# -- plots ------------------------------------------------------------------------------------
def _decimate(n: int, limit: int = 20000) -> slice:
    return slice(None, None, max(1, n // limit))


def _plot_drawing(plots, name, points, tips, normal, times, errors, running,
                  force_t, forces, contact_t, contact) -> List[str]:
    plt = pyplot()
    u, v, n = plane_axes(normal)
    origin = points.mean(axis=0)
    out = []
    sl = _decimate(tips.shape[0])
    fig, ax = plt.subplots(figsize=(6, 6))
    closed = np.vstack([points, points[:1]])
    ax.plot((closed - origin) @ u * 1e3, (closed - origin) @ v * 1e3, 'k--', label='desired path')
    ax.plot((tips[sl] - origin) @ u * 1e3, (tips[sl] - origin) @ v * 1e3, lw=0.8, label='pen tip')
    ax.set_aspect('equal')
    ax.set_xlabel('in-plane u (mm)')
    ax.set_ylabel('in-plane v (mm)')
    ax.set_title(f'{name}: drawn path in the drawing plane')
    ax.legend()
    out.append(save_figure(fig, plots / f'{name}_drawing_path.png'))
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(times[sl], errors[sl], lw=0.6, label='in-plane error (mm)')
    ax.plot(times[sl], running[sl], lw=1.2, label='mean square error, 1 s window (mm$^2$)')
    ax.set_xlabel('time (s)')
    ax.set_title(f'{name}: error against the circle')
    ax.legend()
    out.append(save_figure(fig, plots / f'{name}_drawing_error.png'))
    if forces is not None:
        fig, ax = plt.subplots(figsize=(8, 4))
        fs = _decimate(forces.shape[0])
        ax.plot(force_t[fs], np.abs(forces[fs] @ n), lw=0.6, label='normal force (N)')
        if contact is not None:
            cs = _decimate(contact.size)
            ax.step(contact_t[cs], contact[cs].astype(float) * max(1e-9, float(np.abs(forces @ n).max())),
                    where='post', lw=0.6, alpha=0.5, label='in contact')
        ax.set_xlabel('time (s)')
        ax.set_title(f'{name}: contact force')
        ax.legend()
        out.append(save_figure(fig, plots / f'{name}_drawing_force.png'))
    return out


def _plot_steps(plots, name, figures_data) -> List[str]:
    plt = pyplot()
    out = []
    for k, (t, y, target, entry) in enumerate(figures_data):
        fig, ax = plt.subplots(figsize=(8, 4))
        ax.plot(t, y * 1e3, label=f'current pose {entry["axis"]} (mm)')
        ax.axhline(target * 1e3, color='k', ls='--', label='target')
        ax.set_xlabel('time from step (s)')
        ax.set_title(f'{name}: step {k + 1}, overshoot {entry["overshoot"] * 100:.1f} %, '
                     f'rise {entry["rise_time_s"]:.3f} s')
        ax.legend()
        out.append(save_figure(fig, plots / f'{name}_step_{k + 1}.png'))
    return out


def _plot_stiffness(plots, name, matrix) -> List[str]:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 5))
    image = ax.imshow(matrix, cmap='coolwarm')
    labels = ['x', 'y', 'z', 'rx', 'ry', 'rz']
    ax.set_xticks(range(6), labels)
    ax.set_yticks(range(6), labels)
    for i in range(6):
        for j in range(6):
            ax.text(j, i, f'{matrix[i, j]:.3g}', ha='center', va='center', fontsize=7)
    fig.colorbar(image)
    ax.set_title(f'{name}: fitted stiffness matrix')
    return [save_figure(fig, plots / f'{name}_stiffness.png')]


def _plot_joints(plots, name, t, js) -> List[str]:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    sl = _decimate(t.size)
    for k, joint in enumerate(js.names[:16]):
        ax.plot(t[sl], js.position[sl, k], lw=0.6, label=joint)
    ax.set_xlabel('time (s)')
    ax.set_ylabel('position')
    ax.set_title(f'{name}: {JOINT_STATES}')
    if js.names:
        ax.legend(fontsize=6, ncol=2)
    return [save_figure(fig, plots / f'{name}_joint_states.png')]


def summary_lines(a: Analysis) -> List[str]:
    """Human-readable report."""
    r = a.read
    lines = [f'bag: {a.bag}', f'messages read: {r["messages_read"]}, lost: {r["messages_lost"]}'
             + (' (estimate)' if r.get('lost_estimated') else '')
             + f', time range {a.time_range_s[0]:.3f}..{a.time_range_s[1]:.3f} s',
             f'log times (and topic rates): {CLOCK_NAMES[r.get("log_clock", "unknown")]}']
    # the bag starts at its earliest known message, read or lost (a lost first chunk, or nothing read)
    known = [r['first_time_s']] if r.get('first_time_s') is not None else []
    known += [start for start, _ in r.get('lost_ranges_s', [])]
    origin = min(known) if known else 0.0
    for start, end in r.get('lost_ranges_s', []):
        lines.append(f'  lost: {start - origin:.3f} .. {end - origin:.3f} s from the bag start '
                     f'(bag time {start:.3f} .. {end:.3f} s)')
    if r.get('truncated'):
        after = r.get('truncated_after_s')
        lines.append('  file is truncated' + (f'; nothing after {after - origin:.3f} s from the bag start '
                                             f'(bag time {after:.3f} s) is known' if after is not None else ''))
    for topic in a.topics:
        rate = topic.get('rate_hz')
        count = topic.get('messages_read', topic['messages'])
        lines.append(f'  {topic["topic"]} [{topic["type"]}] {"?" if count is None else count} msgs'
                     + (f', {rate:.1f} Hz' if rate else ''))
    for item in a.skipped:
        lines.append(f'  skipped {item["topic"]} [{item["type"]}]: {item["reason"]}')
    d = a.results.get('drawing')
    if d:
        lines.append(f'drawing: mse {d["mse_mm2"]:.4g} mm^2 (rms {d["rms_error_mm"]:.3g} mm, max '
                     f'{d["max_error_mm"]:.3g} mm), contact share {d["contact_share"]:.3f}, normal force '
                     f'peak {d["peak_force_n"]:.3g} N mean {d["mean_force_n"]:.3g} N')
    for k, s in enumerate(a.results.get('steps', [])):
        lines.append(f'step {k + 1} ({s["axis"]}, {s["step_m"] * 1e3:+.1f} mm at {s["start_s"]:.2f} s): '
                     f'rise {s["rise_time_s"]:.3f} s, overshoot {s["overshoot"] * 100:.1f} %, '
                     f'settling {s["settling_time_s"]:.3f} s, steady-state error '
                     f'{s["steady_state_error"] * 1e3:.2f} mm')
    st = a.results.get('static_stiffness')
    if st:
        diag = ', '.join(f'{v:.4g}' for v in st['stiffness_diagonal'])
        lines.append(f'static stiffness diagonal (N/m x3, Nm/rad x3): {diag}')
        if 'ratio_to_desired' in st:
            lines.append('  ratio to desired: ' + ', '.join(
                '-' if v is None else f'{v:.3f}' for v in st['ratio_to_desired']))
    js = a.results.get('joint_states')
    if js:
        lines.append(f'joint states: {js["messages"]} msgs over {js["duration_s"]:.2f} s of header stamps'
                     + f', largest gap {js["max_gap_s"] * 1e3:.2f} ms, {len(js["joints"])} joints')
    for key, topics in a.missing.items():
        lines.append(f'{key}: not analysed, missing ' + ', '.join(topics))
    for problem in a.problems:
        lines.append(f'problem: {problem}')
    for plot in a.plots:
        lines.append(f'plot: {plot}')
    return lines

