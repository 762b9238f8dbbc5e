"""A managed node's ROS 2 interface on any :class:`~.interface.Transport` (dds or ros backend).

:class:`LifecycleInterface` serves a :class:`~.lifecycle.LifecycleStateMachine` the way rclpy's
``LifecycleNode`` (rcl_lifecycle) does, so that ``ros2 lifecycle nodes / get / list / set`` work
against either backend:

- services ``~/change_state`` (lifecycle_msgs/srv/ChangeState: by ``transition.label`` when
  given, else by ``transition.id``; ``success`` is true only for a callback that succeeded),
  ``~/get_state`` (GetState), ``~/get_available_states`` (GetAvailableStates),
  ``~/get_available_transitions`` (GetAvailableTransitions, those of the current state) and
  ``~/get_transition_graph`` (GetAvailableTransitions, all 25);
- topic ``~/transition_event`` (lifecycle_msgs/msg/TransitionEvent, reliable, volatile,
  keep-last 10 as rcl_lifecycle's): one event per edge taken. rcl_lifecycle sends
  ``timestamp`` 0 and an empty ``transition``; ours carry the node clock (ns) and the edge's id
  and label (same type, more information).

Requests run on the transport's spin thread (one at a time), as every other callback does.
"""

from typing import Any, Callable, Mapping, Optional

from .interface import QoS, Transport
from .lifecycle import (ERROR, FAILURE, STATE_LABELS, SUCCESS, TRANSITIONS, Callback, LifecycleStateMachine,
                        TransitionInfo)
from .messages import State, Transition, TransitionDescription, TransitionEvent
from .services import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState

SERVICES = ('change_state', 'get_state', 'get_available_states', 'get_available_transitions',
            'get_transition_graph')


def state_msg(state_id: int) -> State:
    return State(id=state_id, label=STATE_LABELS[state_id])


def description_msg(edge: TransitionInfo) -> TransitionDescription:
    return TransitionDescription(transition=Transition(id=edge.id, label=edge.label),
                                 start_state=state_msg(edge.start), goal_state=state_msg(edge.goal))


class LifecycleInterface:
    """The lifecycle services and transition events of one node (see the module docstring).

    ``callbacks`` as :class:`~.lifecycle.LifecycleStateMachine`; ``on_state(state id)`` is called
    after every completed request (e.g. to publish diagnostics)."""

    def __init__(self, transport: Transport, callbacks: Mapping[str, Callback],
                 on_state: Optional[Callable[[int], None]] = None) -> None:
        self.transport = transport
        self.on_state = on_state
        self.events = transport.create_publisher(TransitionEvent, '~/transition_event', QoS.STREAM)
        self.machine = LifecycleStateMachine(callbacks, on_transition=self._publish_event,
                                             on_callback_error=self._log_callback_error)
        transport.create_service('lifecycle_msgs/srv/ChangeState', '~/change_state', self._on_change_state)
        transport.create_service('lifecycle_msgs/srv/GetState', '~/get_state',
                                 lambda _req: GetState.response(current_state=state_msg(self.machine.state)))
        transport.create_service('lifecycle_msgs/srv/GetAvailableStates', '~/get_available_states',
                                 lambda _req: GetAvailableStates.response(
                                     available_states=[state_msg(s) for s in STATE_LABELS]))
        transport.create_service('lifecycle_msgs/srv/GetAvailableTransitions', '~/get_available_transitions',
                                 lambda _req: GetAvailableTransitions.response(available_transitions=[
                                     description_msg(e) for e in self.machine.available_transitions()]))
        transport.create_service('lifecycle_msgs/srv/GetAvailableTransitions', '~/get_transition_graph',
                                 lambda _req: GetAvailableTransitions.response(available_transitions=[
                                     description_msg(e) for e in TRANSITIONS]))

    @property
    def state(self) -> int:
        return self.machine.state

    @property
    def label(self) -> str:
        return self.machine.label

    def trigger(self, label: str) -> str:
        """Request a transition by label from inside the node (e.g. autostart); returns its result
        (SUCCESS, FAILURE or ERROR) and logs it; raises InputError if the state has no such transition."""
        before = self.machine.label
        result = self.machine.trigger(label=label)
        log = self.transport.logger.info if result == SUCCESS else self.transport.logger.error
        log(f'lifecycle {label}: {before} -> {self.machine.label}'
            + ('' if result == SUCCESS else f' ({result.replace("transition_", "")})'))
        if self.on_state is not None:
            self.on_state(self.machine.state)
        return result

    def _on_change_state(self, request: Any) -> Any:
        wanted = request.transition
        edge = self.machine.find(wanted.id, wanted.label)
        if edge is None or edge.label in (SUCCESS, FAILURE, ERROR):
            self.transport.logger.warning(
                f'lifecycle change_state refused: no transition {wanted.label or wanted.id!r} from state '
                f'{self.machine.label} (available: {", ".join(e.label for e in self.machine.available_transitions())})')
            return ChangeState.response(success=False)
        return ChangeState.response(success=self.trigger(edge.label) == SUCCESS)

    def _publish_event(self, edge: TransitionInfo) -> None:
        self.events.publish(TransitionEvent(timestamp=max(0, self.transport.now_ns()),
                                            transition=Transition(id=edge.id, label=edge.label),
                                            start_state=state_msg(edge.start), goal_state=state_msg(edge.goal)))

    def _log_callback_error(self, name: str, exc: BaseException) -> None:
        self.transport.logger.error(f'lifecycle on_{name} raised {type(exc).__name__}: {exc}')
