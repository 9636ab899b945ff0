"""Serving a node with rclpy's EventsExecutor: why the controller uses it, and how it is spun.

The EventsExecutor (rclpy.experimental) runs each callback as its event comes in. At 2 x 1000
raw states per second the SingleThreadedExecutor's dispatch of each message (a wait set, a task
and a coroutine per message) costs about half a core on the project's 2-core machine, the
EventsExecutor about a tenth (both measured in a subscriber process, DDS threads included). In
this rclpy its subscription callbacks cannot receive the message info (a callback with two
parameters fails inside the executor), and its spin() busy-waits, so spin_in_slices() slices
the time with spin_until_future_complete(timeout_sec=SPIN_SLICE), which stays in the
executor's own loop. It handles SIGINT and SIGTERM itself (it shuts the context down, and the
loop ends) and does not support guard conditions. Events are handled in their order of
arrival.
"""

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

SPIN_SLICE = 1.0  # s (wall) the executor runs before the loop looks at the context again
ERROR_THROTTLE = 5.0  # s between repeated log lines about messages rclpy refused


def spin_in_slices(node: Node, executor: Executor) -> None:
    """Serve node with executor until its context shuts down."""
    while rclpy.ok(context=node.context):
        try:
            # A future of its own per slice: the executor keeps a callback on it.
            executor.spin_until_future_complete(Future(), timeout_sec=SPIN_SLICE)
        except ExternalShutdownException:
            raise
        except Exception as error:
            # The node's own callbacks catch what they raise, so this came from rclpy's
            # handling of an input: its time source takes /clock on use_sim_time, and a
            # /clock before 1970 (negative seconds) raises there. One bad message must not
            # end the node.
            if node.context.ok():
                node.get_logger().error(f'a message refused by rclpy was ignored: {error}',
                                        throttle_duration_sec=ERROR_THROTTLE)
