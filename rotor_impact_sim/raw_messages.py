"""Taking raw (serialized) messages in batches: one executor dispatch, then direct takes.

rclpy's executor costs about 0.15 ms to dispatch one message (a wait set, a task and a
coroutine); the subscription handle's take_message costs a few microseconds. So the recorder
and the Foxglove relay handle the message the executor took and then take what else is queued
on the same subscription. And a round of their loops is one turn of the executor (a wait and
one callback, which may not be theirs: a service's, or the /clock callback rclpy adds under
use_sim_time) followed by a direct take from every subscription, so that no topic waits on
the executor's order until its queue overflows.
"""

from typing import Iterator, Optional, Tuple

DRAIN_BATCH = 5000  # messages taken from one subscription before the others get a turn


def queued_messages(subscription, message_class, first: Optional[Tuple] = None,
                    limit: int = DRAIN_BATCH) -> Iterator[Tuple[bytes, dict]]:
    """Yield `first` (a message and its info), then what is queued on a raw subscription.

    At most `limit` messages in all; each is (serialized bytes, message info dict).
    """
    if first is not None:
        yield first
        limit -= 1
    take = subscription.handle.take_message
    for _ in range(limit):
        taken = take(message_class, True)
        if taken is None:
            return
        yield taken
