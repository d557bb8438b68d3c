"""Plumbing shared by the pcac_ros nodes: environment, parameters from the scenario schema,
QoS, statistics, stop signals, a raw wait-set loop, and a ``main()`` that turns bad parameters
into a one-line error and exit code 2.

The nodes hold no numerics: they declare the parameters of
:data:`pcac_ros.core.scenario.PARAMETERS`, validate them with the same function the CLI uses,
and build the same core objects as :func:`pcac_ros.core.engine.run_scenario`.

Why no executor in the data path: a ``SingleThreadedExecutor`` wake-up costs 0.3-0.7 ms of
Python (it rebuilds its wait set from every entity of the node and runs a task per callback),
which capped the lock-step graph at ~300 samples/s. Each node instead waits on an rcl wait set
that holds only the subscriptions it needs at that moment (:class:`Inbox`) and takes messages
directly; the executor is spun without blocking a few times per second so that the parameter
services keep answering.
"""
from __future__ import annotations

import contextlib
import gc
import json
import os
import signal
import sys
import time

# One BLAS thread per node (before numpy is imported): the controllers' matrices are small
# (tens of rows), and OpenBLAS's worker threads busy-wait between calls -- under SCHED_FIFO
# (real time) a spinning worker ate a core and triggered the kernel's RT throttling, which
# stalled the controller for tens of ms once a second. Results are unchanged (each output
# element is computed by one thread either way; the lock-step equality tests check it).
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from pcac_ros.graph import ros_env  # noqa: E402

if "rclpy" not in sys.modules:   # (the recorder applies it itself, then imports this module)
    ros_env.apply()  # LOCALHOST discovery + own ROS_DOMAIN_ID unless the user set them

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rcl_interfaces.msg import (FloatingPointRange, IntegerRange,  # noqa: E402
                                ParameterDescriptor, ParameterType)
from rclpy.node import Node  # noqa: E402
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile,  # noqa: E402
                       ReliabilityPolicy)
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from pcac_ros.core import interfaces, scenario  # noqa: E402

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_BAD_PARAMETER = 2
EXIT_ABORTED = 3

#: Lock-step exchanges must lose nothing: reliable, keep everything until delivered. Fast DDS
#: caps a KEEP_ALL history at 5000 samples per writer/reader (resource limits); a writer whose
#: history is full of unacknowledged samples refuses new ones (see :func:`publish_blocking`).
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)
#: Statistics are published once, at the end; transient-local so a late recorder still gets them.
STATS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)

#: longest a loop blocks before it looks at the stop flag again [s]
POLL_S = 0.1
#: how often the executor is spun (parameter services) [s]
SERVICE_PERIOD_S = 0.25

_ROS_TYPES = {float: ParameterType.PARAMETER_DOUBLE, int: ParameterType.PARAMETER_INTEGER,
              bool: ParameterType.PARAMETER_BOOL, str: ParameterType.PARAMETER_STRING}


class FinishRun(Exception):
    """Raised inside a node's loop to end it; the node's ``exit_code`` is the exit code."""


class ParameterError(Exception):
    """Raised by a node's constructor for a bad parameter; main() prints it and exits 2."""


class StopRequested(Exception):
    """SIGINT/SIGTERM/SIGHUP arrived (see :func:`stop_requested`)."""


# --- stop signals ------------------------------------------------------------------------------
_STOP = {"signum": None}


def _on_signal(signum, _frame):
    # never raise here: the loops look at the flag between waits (at most POLL_S apart)
    _STOP["signum"] = signum


def install_stop_handlers() -> None:
    """SIGINT/SIGTERM/SIGHUP set the stop flag; SIGUSR1 prints every thread's Python stack to
    stderr (the node's log) and the node goes on: ``kill -USR1 <pid>`` shows where a node that
    seems stuck is waiting, without stopping it."""
    from pcac_ros.diagnostics import dump_stacks_on_sigusr1
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _on_signal)
    dump_stacks_on_sigusr1()


def stop_requested() -> bool:
    return _STOP["signum"] is not None


def stop_signal_name() -> str:
    s = _STOP["signum"]
    return signal.Signals(s).name if s is not None else ""


# --- parameters ---------------------------------------------------------------------------------
def _range_from_text(spec: scenario.Param):
    """Numeric ranges for descriptors where the schema's range is a simple bound."""
    text = spec.valid
    if spec.type is float and text.startswith(">"):
        lo = 0.0
        return dict(floating_point_range=[FloatingPointRange(from_value=lo, to_value=1e300)])
    if spec.type is int and text.startswith(">="):
        try:
            lo = int(text.split()[1])
        except (IndexError, ValueError):
            return {}
        return dict(integer_range=[IntegerRange(from_value=lo, to_value=2 ** 31 - 1, step=1)])
    return {}


def declare_scenario_parameters(node: Node, node_name: str) -> dict:
    """Declare the node's parameters from the schema, validate them, return the flat dict.

    Values come from ``--ros-args --params-file`` (sections ``/**`` and ``<node_name>``) or
    ``-p``. Unknown parameters in the node's sections, wrong types and out-of-range values raise
    :class:`ParameterError` naming the parameter, its value and its valid range.
    """
    specs = scenario.parameters_for_node(node_name)
    params = {}
    for spec in specs:
        default = spec.default
        if default is None and spec.name == "frequency":
            continue                               # declared below, default depends on others
        descriptor = ParameterDescriptor(
            name=spec.name, type=_ROS_TYPES[spec.type],
            description=f"{spec.description} (valid: {spec.valid})",
            additional_constraints=spec.valid, read_only=spec.read_only)
        params[spec.name] = _declare(node, spec, default, descriptor)
    if any(s.name == "frequency" for s in specs):
        spec = scenario.PARAMETERS["frequency"]
        from pcac_ros.core.plant import peak_frequency
        try:
            wp = peak_frequency(params["natural_frequency"], params["damping_ratio"])
        except ValueError as exc:
            raise ParameterError(f"parameter 'damping_ratio' = {params['damping_ratio']!r}: {exc}")
        descriptor = ParameterDescriptor(
            name="frequency", type=ParameterType.PARAMETER_DOUBLE,
            description=f"{spec.description} (valid: {spec.valid})",
            additional_constraints=spec.valid, read_only=True)
        params["frequency"] = _declare(node, spec, wp, descriptor)
    declared = {s.name for s in specs} | {"use_sim_time", "start_type_description_service"}
    unknown = sorted(set(node._parameter_overrides) - declared)   # noqa: SLF001
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) for node '{node_name}': {', '.join(unknown)} "
            f"(valid: {', '.join(sorted(s.name for s in specs))})")
    full = {k: v for k, v in params.items()}
    try:
        checked = scenario.validate(full)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None
    return {k: checked[k] for k in full}


def _declare(node: Node, spec: scenario.Param, default, descriptor):
    from rclpy.exceptions import InvalidParameterTypeException, ParameterException
    override = node._parameter_overrides.get(spec.name)                # noqa: SLF001
    if override is not None and spec.type is float and \
            override.type_ == override.Type.INTEGER:
        # an integer literal in the YAML for a float parameter: accept it, as the CLI does
        node._parameter_overrides[spec.name] = rclpy.parameter.Parameter(  # noqa: SLF001
            spec.name, rclpy.parameter.Parameter.Type.DOUBLE, float(override.value))
    try:
        value = node.declare_parameter(spec.name, default, descriptor).value
    except InvalidParameterTypeException:
        given = override.value if override is not None else None
        raise ParameterError(
            f"parameter '{spec.name}' = {given!r} has the wrong type "
            f"{type(given).__name__}: expected {spec.type.__name__} ({spec.valid})") from None
    except ParameterException as exc:
        raise ParameterError(f"parameter '{spec.name}': {exc} (valid: {spec.valid})") from None
    try:
        return scenario.coerce(spec.name, value)
    except scenario.ScenarioError as exc:
        raise ParameterError(str(exc)) from None


# --- statistics ---------------------------------------------------------------------------------
def percentiles_ms(seconds) -> dict:
    a = np.asarray(seconds, dtype=float) * 1e3
    if a.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)),
            "max": float(np.max(a))}


def publish_stats(node: Node, publisher, stats: dict) -> None:
    stats = {"node": node.get_name(), **stats}
    node.get_logger().info("statistics: " + json.dumps(stats))
    publisher.publish(String(data=json.dumps(stats)))


def flush_publishers(*publishers, timeout_s: float = 10.0, node: Node | None = None) -> bool:
    """Wait, bounded by ``timeout_s`` in all, until every subscriber acknowledged what was
    published (reliable QoS). A reader that died keeps counting as matched until its
    participant's lease expires, so the bound matters. True if everything was acknowledged;
    otherwise ``node`` (if given) logs a warning naming the topics."""
    from rclpy.duration import Duration
    end = time.monotonic() + timeout_s
    pending = []
    for pub in publishers:
        left = max(0.0, end - time.monotonic())
        if not pub.wait_for_all_acked(Duration(seconds=left)):
            pending.append(pub.topic_name)
    if pending and node is not None:
        node.get_logger().warning(f"not acknowledged by every subscriber within {timeout_s:g} s: "
                                  + ", ".join(pending))
    return not pending


def plant_end_event(msg: String):
    """The plant's end-of-run announcement on ``/pcac/stats`` ('end'/'abort'/'stopped'), or None."""
    try:
        info = json.loads(msg.data)
    except ValueError:
        return None
    if isinstance(info, dict) and info.get("node") == "plant_sim" and \
            info.get("event") in ("end", "abort", "stopped"):
        return info["event"]
    return None


# --- publishing ---------------------------------------------------------------------------------
def publish_blocking(publisher, msg, timeout_s: float = 30.0) -> None:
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
            time.sleep(0.001)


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
        it = iter(values)
        for v in it:
            msg.data = v
            try:
                publish(msg)
            except self._error:
                publish_blocking(self.publisher, msg)

    def matched(self) -> int:
        return self._handle.get_subscription_count()


#: real-time mode: SCHED_FIFO priority of the plant's and the controller's main thread
#: (``PCAC_ROS_RT_PRIORITY``, 0 = leave the scheduling alone)
RT_PRIORITY_ENV = "PCAC_ROS_RT_PRIORITY"
RT_PRIORITY_DEFAULT = 10


def use_realtime_priority(node: Node, boost: int = 0) -> str:
    """Move the process's threads (main and middleware) to SCHED_FIFO so a busy machine
    delays the tick, the samples and the controller's answer less. The plant
    asks for ``boost=1``: its tick must preempt a long controller step. Needs root or
    CAP_SYS_NICE / an rtprio limit; otherwise a warning and normal scheduling. Returns what
    was done (for the statistics)."""
    try:
        prio = int(os.environ.get(RT_PRIORITY_ENV, RT_PRIORITY_DEFAULT))
    except ValueError:
        prio = RT_PRIORITY_DEFAULT
    if prio <= 0 or not hasattr(os, "sched_setscheduler"):
        return "normal"
    try:
        prio = min(prio + boost, os.sched_get_priority_max(os.SCHED_FIFO))
        # every thread of the process: the middleware's receive threads hand the samples to
        # the main thread; at normal priority a busy machine delays them by milliseconds
        for tid in sorted(int(t) for t in os.listdir("/proc/self/task")):
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            except ProcessLookupError:
                pass
    except OSError as exc:
        node.get_logger().warning(f"real time: cannot use SCHED_FIFO ({exc.strerror}); "
                                  "normal scheduling")
        return "normal"
    return f"SCHED_FIFO {prio}"


def steal_ms() -> float | None:
    """CPU time the hypervisor took from this (virtual) machine since boot, all CPUs, in ms
    (``steal`` of ``/proc/stat``); None where there is no such file. A real-time tick that is
    late while this grew was delayed by the VM, not by the graph."""
    try:
        with open("/proc/stat", "rb") as f:
            fields = f.readline().split()
        return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


# --- start handshake ----------------------------------------------------------------------------
#: Readiness announcements of the nodes before a run (std_msgs/String JSON, not recorded).
READY_TOPIC = interfaces.READY
#: transient-local: the plant gets every node's latest announcement whenever it matches
READY_QOS = STATS_QOS


class ReadyAnnouncer:
    """Tells the plant how far this node's DDS endpoints are matched, before the run starts.

    DDS matches a writer and a reader separately on each side; a message published before the
    *reader's* side has matched the writer is lost for a volatile reader, and a publisher cannot
    see that. So every node announces, on ``/pcac/ready``, ``{"node", "role", "matched":
    {"pub:<topic>": n, "sub:<topic>": n}}`` (its writers' matched subscriptions and its readers'
    matched publishers) whenever the counts change, and the plant starts the run only when
    every side of every connection is matched (docs/graph.md, "Start").
    """

    def __init__(self, node: Node, role: str, publishers=(), subscriptions=()):
        self.node, self.role = node, role
        self.pub = node.create_publisher(String, READY_TOPIC, READY_QOS)
        self.counters = {}
        for pub in publishers:
            self.counters[f"pub:{pub.topic_name}"] = pub.get_subscription_count
        for sub in subscriptions:
            self.counters[f"sub:{sub.topic_name}"] = sub.get_publisher_count
        self.last = None

    def poll(self) -> None:
        counts = {k: int(f()) for k, f in self.counters.items()}
        if counts != self.last:
            self.last = counts
            self.pub.publish(String(data=json.dumps(
                {"node": self.node.get_name(), "role": self.role, "matched": counts})))


# --- waiting ------------------------------------------------------------------------------------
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
            self.entries.append((handle, sub.msg_type, handler))
        self.ws = _rclpy.WaitSet(len(self.entries), 0, 0, 0, 0, 0, node.context.handle)
        stack.enter_context(self.ws)

    def take_all(self) -> int:
        n = 0
        for handle, msg_type, handler in self.entries:
            take = handle.take_message
            while True:
                r = take(msg_type, False)
                if r is None:
                    break
                handler(r[0], r[1])
                n += 1
        return n

    def wait(self, timeout_s: float, only=None) -> int:
        """Take what is there; if nothing, block up to ``timeout_s`` on the subscriptions with
        indexes ``only`` (default all) and take again. Returns the number of messages taken."""
        n = self.take_all()
        if n:
            return n
        ws = self.ws
        ws.clear_entities()
        for i, (handle, _t, _h) in enumerate(self.entries):
            if only is None or i in only:
                ws.add_subscription(handle)
        ws.wait(max(0, int(timeout_s * 1e9)))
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

    def __init__(self):
        super().__init__(self.node_name)
        under_construction(self)
        self.exit_code = EXIT_OK
        self._stack = contextlib.ExitStack()
        self._subs = []
        self.inbox = None
        self._exec = None
        self._last_service = 0.0
        self._resolved: dict = {}

    def subscribe(self, msg_type, topic, handler, qos=DATA_QOS):
        sub = self.create_subscription(msg_type, topic, lambda m: handler(m, None), qos)
        self._subs.append((sub, handler))
        self._resolved[topic] = sub.topic_name
        return len(self._subs) - 1

    def subscription(self, index: int):
        return self._subs[index][0]

    def fast_publisher(self, msg_type, topic, qos=DATA_QOS) -> FastPublisher:
        pub = self.create_publisher(msg_type, topic, qos)
        self._resolved[topic] = pub.topic_name
        return FastPublisher(pub, self._stack)

    def resolved(self, topic: str) -> str:
        """The remapped, expanded name of one of this node's topics (default name in)."""
        return self._resolved.get(topic, topic)

    def open_inbox(self):
        from rclpy.executors import SingleThreadedExecutor
        self.inbox = Inbox(self, self._subs, self._stack)
        self._exec = SingleThreadedExecutor(context=self.context)
        self._exec.add_node(self)

    def service(self, force: bool = False) -> None:
        """Spin the executor without blocking (parameter services), at most every
        SERVICE_PERIOD_S; raise StopRequested after a stop signal."""
        if stop_requested():
            raise StopRequested()
        now = time.monotonic()
        if force or now - self._last_service >= SERVICE_PERIOD_S:
            self._last_service = now
            self._exec.spin_once(timeout_sec=0)

    def run(self) -> int:
        raise NotImplementedError

    def close(self) -> None:
        self._stack.close()
        if self._exec is not None:
            self._exec.shutdown(timeout_sec=0)


def freeze_heap() -> None:
    """Put every object alive now out of the garbage collector's reach (``gc.freeze``).

    Why: after the imports (numpy, scipy, rclpy, the solvers) a process holds ~80k tracked
    objects, and an automatic full collection walks all of them: 20-40 ms with the interpreter
    stopped, which in real time at T_s = 0.01 s is several missed ticks (seen: one 41 ms plant
    stall per minute). Frozen objects are never collected (nor freed: none of them is garbage
    at this point); collections during the run only see what the run creates.
    """
    gc.collect()
    gc.freeze()


#: how long destroying the node and shutting the context down may take at the end [s]
TEARDOWN_TIMEOUT_S = 15.0


@contextlib.contextmanager
def teardown_guard(name: str, code_of):
    """Bound the middleware teardown at the end of a process (after its results are out).

    Once, in CI, a plant that had published and flushed its final statistics never exited (the
    test gave up after 120 s), somewhere in destroying its DDS entities. So: after
    ``TEARDOWN_TIMEOUT_S`` a timer thread says so and ends the process with its exit code
    (``code_of()``); should the hang hold the GIL, faulthandler (a C thread) dumps every thread's
    stack to stderr after twice that and exits 1, so a hang can neither last nor go unexplained.
    """
    import faulthandler
    import threading

    def give_up():
        code = code_of()
        print(f"[{name}] warning: middleware teardown did not finish within "
              f"{TEARDOWN_TIMEOUT_S:g} s; exiting with code {code}", file=sys.stderr, flush=True)
        os._exit(code)
    timer = threading.Timer(TEARDOWN_TIMEOUT_S, give_up)
    timer.daemon = True
    timer.start()
    faulthandler.dump_traceback_later(2 * TEARDOWN_TIMEOUT_S, exit=True)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()
        timer.cancel()


def init_or_report(name: str, args=None) -> bool:
    """``rclpy.init``; False after one line on stderr if rcl refuses the arguments (e.g. a
    malformed ``-p name:=value``), instead of a traceback."""
    from rclpy._rclpy_pybind11 import RCLError
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except RCLError as exc:
        detail = str(exc).split(", at ")[0]          # drop rcl's source location
        # almost always a malformed --ros-args; rcl also refuses e.g. ROS_DOMAIN_ID=abc
        print(f"[{name}] error: bad ROS arguments or environment: {detail}", file=sys.stderr,
              flush=True)
        return False
    return True


def run_node(factory, args=None) -> int:
    """``rclpy.init``, build the node, run its loop, shut down; exit codes say what happened.

    0: finished, or stopped by SIGINT/SIGTERM/SIGHUP (after publishing its statistics);
    2: bad parameter (one line on stderr naming parameter, value and valid range);
    3: the node aborted the run (its message says why).
    """
    # rclpy's own handlers would shut the context down at once (no final statistics could be
    # published); a flag that the loops look at instead
    install_stop_handlers()
    name = getattr(factory, "node_name", getattr(factory, "__name__", "node"))
    if not init_or_report(name, args):
        return EXIT_BAD_PARAMETER
    node = None
    code = EXIT_OK
    take_partial_node()
    try:
        node = factory()
        take_partial_node()
        freeze_heap()          # after the imports and the controller's warm-up step
        code = node.run()
    except ParameterError as exc:
        print(f"[{name}] error: {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    except FinishRun:
        code = node.exit_code
    except (KeyboardInterrupt, StopRequested):
        code = node.exit_code if node is not None else EXIT_OK
    except Exception as exc:  # noqa: BLE001 - a bug or a middleware failure: say so, exit 1
        import traceback
        traceback.print_exc()
        print(f"[{name}] error: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        code = EXIT_FAILURE
    finally:
        # a node whose __init__ failed (bad parameter) is destroyed like any other before the
        # context shuts down: left to the interpreter's exit, its DDS entities were torn down
        # while the middleware's threads still ran (one segfault in Fast DDS's "dds.tls.request"
        # thread seen after a bad-parameter exit)
        if node is None:
            node = take_partial_node()
        with teardown_guard(name, lambda: code):
            if node is not None:
                for step in (node.close, node.destroy_node):
                    try:
                        step()
                    except Exception as exc:  # noqa: BLE001 - report, never hide the exit code
                        print(f"[{name}] shutdown error: {exc}", file=sys.stderr)
            rclpy.try_shutdown()
    return code
