"""Taking raw (serialized) messages in batches, in a loop of one's own beside the executor.

rclpy's executor costs about 0.15 ms to dispatch one message (a wait set, a task and a
coroutine); the subscription handle's take_message costs a few microseconds. So the recorder
and the Foxglove relay take their subscriptions' messages themselves, a batch from each queue
in turn, and leave the executor only what is not theirs: services (the parameter services
among them), timers, guard conditions and the /clock callback rclpy adds under use_sim_time.

Their subscriptions are in a `DrainedByTheLoop` callback group, which the executor neither
waits on nor dispatches. Were they in the executor's wait set, a topic at 1 kHz would be ready
at every wait, and rclpy serves the handlers of one wait in a fixed order (timers,
subscriptions, ..., services last) and starts again from a new wait whenever spin_once is
called with other arguments: a service request could then wait for seconds behind messages.
`serve_ready` waits for the executor's own work and runs all of it that is ready.
"""

from typing import Any, Iterator, Tuple, TYPE_CHECKING

from rclpy.callback_groups import CallbackGroup
from rclpy.executors import Executor, ShutdownException, TimeoutException
from rclpy.subscription import MessageInfo, Subscription

if TYPE_CHECKING:
    from rclpy.callback_groups import Entity

DRAIN_BATCH = 5000  # messages taken from one subscription before the others get a turn
SERVE_LIMIT = 100  # handlers run by one serve_ready: /clock at 1 kHz must not hold a round


class DrainedByTheLoop(CallbackGroup):
    """The group of the subscriptions a loop takes from itself: the executor leaves them."""

    def can_execute(self, entity: 'Entity') -> bool:
        """Never: the executor neither waits on nor dispatches these subscriptions."""
        return False

    def beginning_execution(self, entity: 'Entity') -> bool:
        """Refuse, as can_execute does."""
        return False

    def ending_execution(self, entity: 'Entity') -> None:
        """Nothing began."""


def not_dispatched(*_: object) -> None:
    """Stand in for the callback rclpy requires of a DrainedByTheLoop subscription."""


def serve_ready(executor: Executor, timeout: float, limit: int = SERVE_LIMIT) -> int:
    """Wait up to timeout [s] for the executor's work, then run what is ready; the count.

    Every handler that is ready then runs once (up to limit), in one round: a service request
    that arrives beside other work is answered now, not a round later.
    """
    served = 0
    wait = timeout
    while served < limit:
        try:
            handler, _, _ = executor.wait_for_ready_callbacks(timeout_sec=wait)
        except (TimeoutException, ShutdownException):
            break
        handler()
        error = handler.exception()
        if error is not None:
            raise error
        served += 1
        wait = 0.0
    return served


def queued_messages(subscription: Subscription[Any], message_class: type,
                    limit: int = DRAIN_BATCH) -> Iterator[Tuple[bytes, MessageInfo]]:
    """Yield what is queued on a raw subscription, at most `limit` messages.

    Each is (serialized bytes, message info dict).
    """
    take = subscription.handle.take_message
    for _ in range(limit):
        taken = take(message_class, True)
        if taken is None:
            return
        yield taken
