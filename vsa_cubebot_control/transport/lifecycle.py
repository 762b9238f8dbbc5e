"""The ROS 2 managed-node (lifecycle) state machine, free of any middleware.

The states, transitions, ids and labels of rcl_lifecycle's default state machine (what rclpy's
``LifecycleNode`` runs, lifecycle_msgs/msg/State and Transition): four primary states
(unconfigured 1, inactive 2, active 3, finalized 4), six transition states (configuring 10,
cleaningup 11, shuttingdown 12, activating 13, deactivating 14, errorprocessing 15) and 25
transitions. A request (``configure``, ``cleanup``, ``activate``, ``deactivate``, ``shutdown``)
moves a primary state to its transition state, runs the node's callback there, and the
callback's result picks the next state (rcl_lifecycle's table, tested against rclpy):

==============  ======================  =====================  =========================
transition      success                 failure                error (callback raised)
==============  ======================  =====================  =========================
configure       inactive                unconfigured           errorprocessing
cleanup         unconfigured            inactive               errorprocessing
activate        active                  inactive               errorprocessing
deactivate      inactive                active                 errorprocessing
shutdown        finalized               finalized              errorprocessing
==============  ======================  =====================  =========================

In errorprocessing the ``error`` callback runs: success -> unconfigured, failure or error ->
finalized. A callback returns :data:`SUCCESS`, :data:`FAILURE` (or ``True`` / ``False``); one
that raises counts as :data:`ERROR`, as in rclpy. :mod:`.lifecycle_services` serves a machine
on a transport (``~/change_state`` ... and ``~/transition_event``).
"""

from dataclasses import dataclass
from typing import Callable, Dict, List, Mapping, Optional, Tuple

from ..errors import InputError

UNKNOWN, UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED = 0, 1, 2, 3, 4
CONFIGURING, CLEANINGUP, SHUTTINGDOWN, ACTIVATING, DEACTIVATING, ERRORPROCESSING = 10, 11, 12, 13, 14, 15

#: state id -> label, in rcl_lifecycle's registration order (what ``get_available_states`` lists)
STATE_LABELS: Dict[int, str] = {
    UNKNOWN: 'unknown', UNCONFIGURED: 'unconfigured', INACTIVE: 'inactive', ACTIVE: 'active',
    FINALIZED: 'finalized', CONFIGURING: 'configuring', CLEANINGUP: 'cleaningup', SHUTTINGDOWN: 'shuttingdown',
    ACTIVATING: 'activating', DEACTIVATING: 'deactivating', ERRORPROCESSING: 'errorprocessing'}
PRIMARY_STATES = (UNCONFIGURED, INACTIVE, ACTIVE, FINALIZED)

SUCCESS, FAILURE, ERROR = 'transition_success', 'transition_failure', 'transition_error'
#: the callback a transition state runs (the rclpy ``on_<name>`` callbacks)
CALLBACK_OF_STATE = {CONFIGURING: 'configure', CLEANINGUP: 'cleanup', SHUTTINGDOWN: 'shutdown',
                     ACTIVATING: 'activate', DEACTIVATING: 'deactivate', ERRORPROCESSING: 'error'}


@dataclass(frozen=True)
class TransitionInfo:
    """One edge of the graph: ``id`` and ``label`` (lifecycle_msgs/Transition), start and goal state ids."""
    id: int
    label: str
    start: int
    goal: int


def _graph() -> Tuple[TransitionInfo, ...]:
    edges: List[TransitionInfo] = []
    # (request id, label, from, through, base id of the results, success, failure) in rcl's order
    for request, label, start, through, base, ok, failed in (
            (1, 'configure', UNCONFIGURED, CONFIGURING, 10, INACTIVE, UNCONFIGURED),
            (2, 'cleanup', INACTIVE, CLEANINGUP, 20, UNCONFIGURED, INACTIVE),
            (3, 'activate', INACTIVE, ACTIVATING, 30, ACTIVE, INACTIVE),
            (4, 'deactivate', ACTIVE, DEACTIVATING, 40, INACTIVE, ACTIVE)):
        edges += [TransitionInfo(request, label, start, through), TransitionInfo(base, SUCCESS, through, ok),
                  TransitionInfo(base + 1, FAILURE, through, failed),
                  TransitionInfo(base + 2, ERROR, through, ERRORPROCESSING)]
    edges += [TransitionInfo(5, 'shutdown', UNCONFIGURED, SHUTTINGDOWN),
              TransitionInfo(6, 'shutdown', INACTIVE, SHUTTINGDOWN),
              TransitionInfo(7, 'shutdown', ACTIVE, SHUTTINGDOWN),
              TransitionInfo(50, SUCCESS, SHUTTINGDOWN, FINALIZED), TransitionInfo(51, FAILURE, SHUTTINGDOWN, FINALIZED),
              TransitionInfo(52, ERROR, SHUTTINGDOWN, ERRORPROCESSING),
              TransitionInfo(60, SUCCESS, ERRORPROCESSING, UNCONFIGURED),
              TransitionInfo(61, FAILURE, ERRORPROCESSING, FINALIZED),
              TransitionInfo(62, ERROR, ERRORPROCESSING, FINALIZED)]
    return tuple(edges)


#: every transition of rcl_lifecycle's default state machine, in its order (``get_transition_graph``)
TRANSITIONS: Tuple[TransitionInfo, ...] = _graph()
#: the requests a user can make, by label
REQUEST_LABELS = ('configure', 'cleanup', 'activate', 'deactivate', 'shutdown')

Callback = Callable[[int], object]
#: ``on_transition(edge)``: called for every edge taken (the ``~/transition_event`` topic)
Listener = Callable[[TransitionInfo], None]


class LifecycleStateMachine:
    """rcl_lifecycle's default state machine with the node's callbacks.

    ``callbacks``: ``{'configure' | 'cleanup' | 'activate' | 'deactivate' | 'shutdown' | 'error':
    f(previous primary state id) -> SUCCESS | FAILURE | True | False}``; a missing one succeeds.
    ``on_transition(edge)`` is called for each edge taken (two per request, four via error).
    """

    def __init__(self, callbacks: Optional[Mapping[str, Callback]] = None,
                 on_transition: Optional[Listener] = None,
                 on_callback_error: Optional[Callable[[str, BaseException], None]] = None) -> None:
        unknown = set(callbacks or {}) - set(CALLBACK_OF_STATE.values())
        if unknown:
            raise InputError('lifecycle callbacks', sorted(unknown), 'of ' + ', '.join(CALLBACK_OF_STATE.values()))
        self.callbacks: Dict[str, Callback] = dict(callbacks or {})
        self.on_transition = on_transition
        self.on_callback_error = on_callback_error
        self.state = UNCONFIGURED
        self.history: List[TransitionInfo] = []

    @property
    def label(self) -> str:
        return STATE_LABELS[self.state]

    def available_transitions(self) -> List[TransitionInfo]:
        """The transitions that start in the current state (what ``ros2 lifecycle list`` shows)."""
        return [e for e in TRANSITIONS if e.start == self.state]

    def find(self, transition_id: int = 0, label: str = '') -> Optional[TransitionInfo]:
        """The transition of the current state named by ``label`` (if given, as rcl does) or ``id``."""
        for edge in self.available_transitions():
            if (edge.label == label) if label else (edge.id == transition_id):
                return edge
        return None

    def trigger(self, transition_id: int = 0, label: str = '') -> str:
        """Take a requested transition and run its callback(s); returns SUCCESS, FAILURE or ERROR
        (the callback's result) or raises InputError when the current state has no such transition."""
        edge = self.find(transition_id, label)
        if edge is None or edge.label in (SUCCESS, FAILURE, ERROR):
            raise InputError('lifecycle transition', label or transition_id,
                             f'one of {[f"{e.label} [{e.id}]" for e in self.available_transitions()]} '
                             f'in state {self.label}')
        previous = self.state
        self._take(edge)
        result = self._run(edge.goal, previous)
        self._take(self._result_edge(result))
        if result == ERROR:
            self._take(self._result_edge(self._run(ERRORPROCESSING, previous)))
        return result

    def _run(self, state: int, previous: int) -> str:
        name = CALLBACK_OF_STATE[state]
        callback = self.callbacks.get(name)
        if callback is None:
            return SUCCESS
        try:
            ret = callback(previous)
        except Exception as exc:  # noqa: BLE001 - a raising callback is an ERROR result, as in rclpy
            if self.on_callback_error is not None:
                self.on_callback_error(name, exc)
            return ERROR
        if ret is True or ret == SUCCESS:
            return SUCCESS
        if ret is False or ret == FAILURE:
            return FAILURE
        if ret == ERROR:
            return ERROR
        if self.on_callback_error is not None:
            self.on_callback_error(name, InputError(f'on_{name} result', ret, 'SUCCESS, FAILURE, ERROR or a bool'))
        return ERROR

    def _result_edge(self, result: str) -> TransitionInfo:
        return next(e for e in TRANSITIONS if e.start == self.state and e.label == result)

    def _take(self, edge: TransitionInfo) -> None:
        self.state = edge.goal
        self.history.append(edge)
        if self.on_transition is not None:
            self.on_transition(edge)
