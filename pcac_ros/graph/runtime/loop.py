"""How the nodes wait and publish: an rcl wait set instead of an executor in the data path.

An executor wake-up costs a fraction of a millisecond of Python (it rebuilds its wait set from
every entity of the node and runs a task per callback), more than the rest of a sample's work
(docs/graph.md, "How the nodes wait"). So each node waits on a wait set holding only the
subscriptions it needs at that moment (:class:`Inbox`), takes messages directly, publishes
through the rcl handle (:class:`FastPublisher`), and spins its executor without blocking a few
times per second so that the parameter services keep answering (:meth:`LoopNode.service`).
"""
from __future__ import annotations

import contextlib
import time

from rclpy.node import Node

from pcac_ros.base import EXIT_OK
from pcac_ros.graph import timing
from pcac_ros.graph.qos import DATA_QOS
from pcac_ros.graph.runtime.signals import StopRequested, check_stop, stop_requested


class FinishRun(Exception):
    """Raised inside a node's loop to end it; the node's ``exit_code`` is the exit code."""


def publish_blocking(publisher, msg, timeout_s: float = timing.PUBLISH_RETRY_TIMEOUT_S) -> None:
    """Publish with back-pressure: Fast DDS caps a KEEP_ALL writer's history (5000 samples) and
    refuses new samples while a reliable reader (e.g. a busy recorder) has not acknowledged the
    old ones; then we wait for it instead of losing data or failing. Raises after ``timeout_s``
    (the RCLError) or when a stop signal arrives (:class:`StopRequested`).
    """
    from rclpy._rclpy_pybind11 import RCLError
    deadline = None
    while True:
        try:
            publisher.publish(msg)
            return
        except RCLError:
            now = time.monotonic()
            deadline = deadline or now + timeout_s
            if now > deadline:
                raise
            if stop_requested():
                raise StopRequested() from None
            time.sleep(timing.PUBLISH_RETRY_S)


class FastPublisher:
    """A publisher of one message type with the per-message Python overhead cut down.

    Calls the rcl publisher handle directly (the handle is held "in use" for the node's lifetime
    instead of being entered per message) and falls back to :func:`publish_blocking` when the
    middleware refuses a sample (full KEEP_ALL history).
    """

    def __init__(self, publisher, stack: contextlib.ExitStack):
        from rclpy._rclpy_pybind11 import RCLError
        self.publisher = publisher
        self._handle = publisher.handle
        stack.enter_context(self._handle)          # held "in use" until the node closes
        self._error = RCLError
        self.msg = publisher.msg_type()

    def publish(self, msg) -> None:
        try:
            self._handle.publish(msg)
        except self._error:
            publish_blocking(self.publisher, msg)

    def publish_values(self, values) -> None:
        """Publish ``msg.data = v`` for every v (Python floats), in order."""
        msg, publish = self.msg, self._handle.publish
        for v in values:
            msg.data = v
            try:
                publish(msg)
            except self._error:
                publish_blocking(self.publisher, msg)

    def matched(self) -> int:
        return self._handle.get_subscription_count()


class Inbox:
    """An rcl wait set over some of a node's subscriptions; messages go to their handlers.

    ``wait(timeout, only=...)`` blocks until one of the chosen subscriptions has data (or the
    timeout), then takes *everything* waiting on *all* subscriptions, in subscription order.
    Messages of a subscription keep their order. Waiting only on the subscription whose message
    the node needs next (e.g. the plant on ``u``) means the others (e.g. the disturbance stream)
    never wake the process; they are taken with the next message.
    """

    def __init__(self, node: Node, entries, stack: contextlib.ExitStack):
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        stack.enter_context(node.context.handle)
        self.entries = []
        for sub, handler in entries:
            handle = sub.handle
            stack.enter_context(handle)
            self.entries.append((handle, sub.msg_type, sub.raw, handler))
        self.ws = _rclpy.WaitSet(len(self.entries), 0, 0, 0, 0, 0, node.context.handle)
        stack.enter_context(self.ws)

    def take_all(self) -> int:
        n = 0
        for handle, msg_type, raw, handler in self.entries:
            take = handle.take_message
            while True:
                r = take(msg_type, raw)
                if r is None:
                    break
                handler(r[0], r[1])
                n += 1
        return n

    def block(self, timeout_s: float, only=None) -> None:
        """Block up to ``timeout_s`` until a subscription with an index in ``only`` (default
        all) has a message; take nothing."""
        ws = self.ws
        ws.clear_entities()
        for i, (handle, _t, _r, _h) in enumerate(self.entries):
            if only is None or i in only:
                ws.add_subscription(handle)
        ws.wait(max(0, int(timeout_s * 1e9)))

    def wait(self, timeout_s: float, only=None) -> int:
        """Take what is there; if nothing, block up to ``timeout_s`` on the subscriptions with
        indexes ``only`` (default all) and take again. Returns the number of messages taken."""
        n = self.take_all()
        if n:
            return n
        self.block(timeout_s, only)
        return self.take_all()


#: the node under construction in this process (see :func:`under_construction`)
_PARTIAL_NODE: list = [None]


def under_construction(node) -> None:
    """Note ``node`` (called right after ``Node.__init__``) so that, should the rest of its
    ``__init__`` fail (bad parameter), the process can still destroy it before the context shuts
    down (:func:`take_partial_node`)."""
    _PARTIAL_NODE[0] = node


def take_partial_node():
    """The node whose construction was noted last, or None; forgets it."""
    node, _PARTIAL_NODE[0] = _PARTIAL_NODE[0], None
    return node


class LoopNode(Node):
    """Base of the pcac_ros nodes: a ``run()`` loop instead of executor callbacks.

    Subclasses create their subscriptions with :meth:`subscribe` (handler gets ``(msg, info)``;
    the same handler also serves the rare message the executor dispatches while it runs the
    services) and publishers with :meth:`fast_publisher`, then call :meth:`open_inbox`.
    """

    node_name = "node"

    def __init__(self, **node_options):
        super().__init__(self.node_name, **node_options)
        under_construction(self)
        self.exit_code = EXIT_OK
        self._stack = contextlib.ExitStack()
        self._inbox_entries = []                  # (subscription, handler), inbox order
        self.inbox: Inbox | None = None
        self._exec = None
        self._last_service = 0.0
        self._resolved: dict = {}

    def subscribe(self, msg_type, topic, handler, qos=DATA_QOS, **options) -> int:
        """Subscribe (``options``: ``raw``, ``event_callbacks``); returns the inbox index."""
        sub = self.create_subscription(msg_type, topic, lambda m, info: handler(m, info), qos,
                                       **options)
        self._inbox_entries.append((sub, handler))
        self._resolved[topic] = sub.topic_name
        return len(self._inbox_entries) - 1

    def subscription(self, index: int):
        return self._inbox_entries[index][0]

    def fast_publisher(self, msg_type, topic, qos=DATA_QOS) -> FastPublisher:
        pub = self.create_publisher(msg_type, topic, qos)
        self._resolved[topic] = pub.topic_name
        return FastPublisher(pub, self._stack)

    def resolved(self, topic: str) -> str:
        """The remapped, expanded name of one of this node's topics (default name in)."""
        return self._resolved.get(topic, topic)

    def unsubscribe(self, subscription) -> None:
        """Drop a subscription made with :meth:`subscribe` (the indexes of later ones shift);
        call :meth:`open_inbox` again once the set of subscriptions is settled."""
        self._inbox_entries[:] = [e for e in self._inbox_entries if e[0] is not subscription]
        self.destroy_subscription(subscription)

    def open_inbox(self) -> None:
        """Build the wait set of the subscriptions made so far; again after a change (a wait
        set is made for a fixed set of subscriptions)."""
        from rclpy.executors import SingleThreadedExecutor
        self.inbox = Inbox(self, self._inbox_entries, self._stack)
        if getattr(self, "_exec", None) is None:
            self._exec = SingleThreadedExecutor(context=self.context)
            self._exec.add_node(self)

    def spin_services(self, force: bool = False,
                      period_s: float = timing.SERVICE_PERIOD_S) -> bool:
        """Spin the executor without blocking (parameter services, time source, QoS events),
        at most every ``period_s``; True if it did."""
        now = time.monotonic()
        if force or now - self._last_service >= period_s:
            self._last_service = now
            self._exec.spin_once(timeout_sec=0)
            return True
        return False

    def service(self, force: bool = False) -> None:
        """:meth:`spin_services`; raise StopRequested after a stop signal."""
        check_stop()
        self.spin_services(force)

    def run(self) -> int:
        raise NotImplementedError

    def finalize(self) -> None:
        """Write what must outlive the process (the recorder's bag); called before the bounded
        teardown, so it is never cut short."""

    def close(self) -> None:
        self._stack.close()
        if self._exec is not None:
            self._exec.shutdown(timeout_sec=0)
            self._exec = None
