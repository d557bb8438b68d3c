"""The run's status on ``/pcac/progress`` (std_msgs/String JSON, latched): the plant says when the
run starts and how far it is; the launcher reads it (readiness, progress bar) instead of the
plant's log.

Messages: ``{"node": "plant_sim", "event": "started", "step": 0, "steps": K}`` once the graph is
connected, then ``{"node": "plant_sim", "event": "progress", "step": k, "steps": K}`` now and
then (:data:`pcac_ros.graph.timing.PROGRESS_PERIOD_S`). Not recorded; no node waits for it.
The plant publishes it in its namespace (``/robot1/pcac/progress`` with ``-r __ns:=/robot1``):
a listener of a namespaced run gives that namespace.
"""
from __future__ import annotations

import json
import sys
import time

from pcac_ros.core import interfaces
from pcac_ros.graph import ros_env, timing

STARTED, PROGRESS = "started", "progress"
#: the words of the plant's log line as it starts the run, at the moment it publishes STARTED:
#: the launcher's evidence when that message has not reached it yet (a loaded machine)
STARTED_LOG_TEXT = "starting the run"


def log_says_started(plant_log: str) -> bool:
    """Whether the plant's log (its process's output) has the line of the run's start."""
    return any("plant_sim" in line and STARTED_LOG_TEXT in line
               for line in plant_log.splitlines())


def progress_message(event: str, step: int, steps: int) -> str:
    return json.dumps({"node": "plant_sim", "event": event, "step": step, "steps": steps})


class ProgressListener:
    """The launcher's own small ROS participant: one subscription to ``/pcac/progress``.

    Built with the run's environment (``env``: its ``ROS_DOMAIN_ID``, unset: 0) and without
    rclpy's signal handlers (the launcher handles SIGINT/SIGTERM itself); ``namespace``: the
    run's (``/`` the root); :meth:`poll` spins it without blocking; :meth:`close` destroys it.
    """

    def __init__(self, env: dict, topic: str = interfaces.PROGRESS, namespace: str = "/"):
        if "rclpy" not in sys.modules:
            ros_env.apply()                     # the policy before rclpy is imported
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from std_msgs.msg import String

        from pcac_ros.graph.qos import for_topic
        self.started = False
        self.step = 0
        self.steps: int | None = None
        self._received = 0
        self.context = Context()
        # the run's domain; unset: ROS's default, 0 (what the nodes of a run started by hand use)
        rclpy.init(context=self.context, domain_id=int(env.get("ROS_DOMAIN_ID") or 0),
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = self.executor = self.sub = None
        try:
            self.node = rclpy.create_node("pcac_ros_launcher", context=self.context,
                                          start_parameter_services=False, enable_rosout=False)
            self.sub = self.node.create_subscription(String,
                                                     interfaces.in_namespace(topic, namespace),
                                                     self._on_message,
                                                     for_topic(interfaces.PROGRESS))
            self.executor = SingleThreadedExecutor(context=self.context)
            self.executor.add_node(self.node)
        except BaseException:
            self.close()
            raise

    def _on_message(self, msg) -> None:
        self._received += 1
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        if not isinstance(info, dict) or info.get("event") not in (STARTED, PROGRESS):
            return
        self.started = True
        if isinstance(info.get("step"), int):
            self.step = max(self.step, info["step"])
        if isinstance(info.get("steps"), int):
            self.steps = info["steps"]

    def poll(self, max_messages: int = 16) -> None:
        """Take what has arrived, without blocking."""
        for _ in range(max_messages):
            before = self._received
            self.executor.spin_once(timeout_sec=0)
            if self._received == before:
                break

    def settle(self, timeout_s: float = timing.PROGRESS_SETTLE_S) -> bool:
        """Whether the run started, once the plant's progress publisher has matched (its
        latched messages then arrive): asked when a node failed, so discovery that is still
        under way cannot turn "died" into "failed to start". Waits at most ``timeout_s``."""
        end = time.monotonic() + timeout_s
        matched_at = None
        while not self.started and time.monotonic() < end:
            self.poll()
            if matched_at is None and self.sub.get_publisher_count() > 0:
                matched_at = time.monotonic()
            if matched_at is not None and \
                    time.monotonic() - matched_at > timing.PROGRESS_DELIVERY_S:
                break
            time.sleep(timing.HANDSHAKE_POLL_S)
        return self.started

    def close(self) -> None:
        """Destroy the node and shut the context down (idempotent)."""
        if self.executor is not None:
            self.executor.shutdown(timeout_sec=0)
            self.executor = None
        if self.node is not None:
            self.node.destroy_node()
            self.node = None
        self.context.try_shutdown()
