"""The start gate: the plant publishes ``y_0`` (and ``/clock`` 0) only when the run is connected.

Connected means, for every connection of the run, both DDS sides matched: the plant counts its
own writers' matched readers and its readers' matched writers, and each peer (disturbance,
controller, recorder) announces its own on ``/pcac/ready``
(:mod:`~pcac_ros.graph.runtime.handshake`); a message published before the reader's side has
matched is lost for a volatile reader. A recorded run (``wait_for_recorder``, the default) also
waits for the recorder's subscriptions to every recorded topic, so a run started by hand in any
order records from ``y_0``. A peer that does not announce itself (not a pcac_ros node, e.g. the
user's own controller) is waited for on the ROS graph's word plus a grace. docs/graph.md,
"Start and stop".
"""
from __future__ import annotations

import json
import os
import time

from std_msgs.msg import String

from pcac_ros.core import interfaces
from pcac_ros.graph import timing
from pcac_ros.graph.runtime.handshake import READY_QOS, READY_TOPIC, ready_topic
from pcac_ros.graph.runtime.parameters import ParameterError

#: prefix of a missing peer that does not take part in the handshake (not a pcac_ros node)
SILENT = "(silent) "
#: what rmw reports for an endpoint whose node is not discovered yet
NODE_NAME_UNKNOWN = "_NODE_NAME_UNKNOWN_"


class StartGate:
    """Who must match whom before the plant's first sample, judged on the plant's endpoints.

    Parameters
    ----------
    plant : LoopNode
        The plant node: its publishers ``pub_clock`` (None in real time), ``pub_ys``,
        ``pub_yfs`` (fast publishers with ``matched()``), subscriptions ``SUB_US``, ``SUB_WS``,
        its topic lists ``y_topics``, ``yf_topics``, ``u_topics``, ``w_topics`` (default
        names) and ``lockstep``, ``open_loop``.
    recorded : bool
        ``wait_for_recorder``: the run waits for a recorder.
    """

    def __init__(self, plant, recorded: bool):
        self.plant = plant
        self.recorded = recorded
        self.ready: dict = {}                        # node name -> its latest announcement
        self.sub_ready = plant.subscribe(String, ready_topic(), self.on_ready, READY_QOS)
        self._clock_conflict_since: float | None = None

    def on_ready(self, msg: String, _info) -> None:
        try:
            info = json.loads(msg.data)
            self.ready[str(info["node"])] = info
        except (ValueError, KeyError, TypeError):
            pass

    def name_of(self, topic: str) -> str:
        """The resolved name of one of the run's topics (default name in)."""
        return self.plant.resolved(interfaces.node_relative(topic))

    def waits_for_recorder(self) -> bool:
        """With ``wait_for_recorder``, or when a recorder has announced itself on the ready
        topic (one started by hand beside a run that said it is not recorded)."""
        return self.recorded or any(r.get("role") == "recorder" for r in self.ready.values())

    def _y_subscribers(self, i: int) -> int:
        """Subscribers output channel i must have besides the recorder's: the controller, and
        in real time on the first channel the disturbance (its tick)."""
        p = self.plant
        return (0 if p.open_loop else 1) + (1 if i == 0 and not p.lockstep else 0)

    def expected_peers(self) -> dict:
        """(kind, topic) -> how many endpoints the ROS graph must show (subscriber counts
        include our own subscriptions)."""
        p = self.plant
        rec = 1 if self.waits_for_recorder() else 0
        want = {}
        if p.lockstep:
            want[("sub", interfaces.CLOCK)] = 1 + rec          # disturbance (+ recorder)
        for t in p.yf_topics:
            want[("sub", t)] = rec
        for t in p.w_topics:
            want[("pub", t)] = 1                                # disturbance
            want[("sub", t)] = 1 + rec
        for i, t in enumerate(p.y_topics):
            n = self._y_subscribers(i) + (0 if p.open_loop else rec)
            if n:
                want[("sub", t)] = n                            # controller (+ recorder)
        if not p.open_loop:
            for t in p.u_topics:
                want[("pub", t)] = 1                            # controller
                want[("sub", t)] = 1 + rec
        return want

    def own_matches(self) -> list[tuple[int, int, str]]:
        """(matched, needed, ``pub:<topic>`` | ``sub:<topic>``) of the plant's own endpoints:
        its writers' matched readers, its readers' matched writers (DDS, not announcements)."""
        p = self.plant
        rec = 1 if self.waits_for_recorder() else 0
        N = self.name_of
        own = []
        if p.lockstep:
            own.append((p.pub_clock.matched(), 1 + rec, f"pub:{N(interfaces.CLOCK)}"))
        own += [(pub.matched(), rec, f"pub:{N(t)}") for pub, t in zip(p.pub_yfs, p.yf_topics)]
        own += [(p.subscription(s).get_publisher_count(), 1, f"sub:{N(t)}")
                for s, t in zip(p.SUB_WS, p.w_topics)]
        for i, (pub, t) in enumerate(zip(p.pub_ys, p.y_topics)):
            n = self._y_subscribers(i) + (0 if p.open_loop else rec)
            if n:
                own.append((pub.matched(), n, f"pub:{N(t)}"))
        if not p.open_loop:
            own += [(p.subscription(s).get_publisher_count(), 1, f"sub:{N(t)}")
                    for s, t in zip(p.SUB_US, p.u_topics)]
        return own

    def peer_requirements(self) -> dict:
        """Role -> {"pub:<topic>" | "sub:<topic>": matched count it must announce}, with
        resolved topic names (what the peers' announcers report)."""
        p = self.plant
        rec = 1 if self.waits_for_recorder() else 0
        N = self.name_of
        tick = interfaces.CLOCK if p.lockstep else p.y_topics[0]
        dist = {f"pub:{N(t)}": 1 + rec for t in p.w_topics}
        dist[f"sub:{N(tick)}"] = 1
        need = {"disturbance": dist}
        if not p.open_loop:
            ctrl = {f"pub:{N(t)}": 1 + rec for t in p.u_topics}
            ctrl.update({f"sub:{N(t)}": 1 for t in p.y_topics})
            need["controller"] = ctrl
        if rec:
            recorded = ([interfaces.CLOCK] if p.lockstep else []) + p.yf_topics + p.w_topics
            if not p.open_loop:
                recorded += p.y_topics + p.u_topics
            need["recorder"] = {f"sub:{N(t)}": 1 for t in recorded}
        return need

    def missing(self) -> list[str]:
        """What keeps the run from starting: endpoints the ROS graph does not show yet, and
        DDS matches not yet made -- on our side and on the peers' (their announcements)."""
        p = self.plant
        missing = []
        for (kind, topic), n in self.expected_peers().items():
            topic = self.name_of(topic)
            have = p.count_subscribers(topic) if kind == "sub" else p.count_publishers(topic)
            if have < n:
                what = "subscriber" if kind == "sub" else "publisher"
                missing.append(f"{n} {what}(s) of {topic} in the ROS graph (found {have})")
        for have, want, key in self.own_matches():
            if have < want:
                missing.append(f"plant_sim {key} matched {have} of {want}")
        if self.waits_for_recorder():
            # the recorder writes the scenario record from the nodes' sections: it must hold
            # those of the announced peers before y_0 (the plant's comes just before y_0)
            owners = {r["section"] for r in self.ready.values()
                      if r.get("role") in ("disturbance", "controller") and r.get("section")}
            for r in self.ready.values():
                if r.get("role") == "recorder" and isinstance(r.get("sections"), list):
                    for section in sorted(owners - set(r["sections"])):
                        missing.append(f"{r['node']} has the scenario section of {section}")
        for role, want in self.peer_requirements().items():
            peers = [r for r in self.ready.values() if r.get("role") == role]
            if not peers:
                missing.append(f"{SILENT}a {role} announcing itself on "
                               f"{self.name_of(READY_TOPIC)}")
            for r in peers:
                got = r.get("matched", {})
                for key, n in want.items():
                    if got.get(key, 0) < n:
                        missing.append(f"{r['node']} {key} matched {got.get(key, 0)} of {n}")
        return missing

    def domain_text(self) -> str:
        """``ROS domain 17 (ROS_DOMAIN_ID=17), discovery range LOCALHOST``: where the plant
        looks for its peers."""
        env = os.environ.get("ROS_DOMAIN_ID", "")
        domain = self.plant.context.get_domain_id()
        given = f"ROS_DOMAIN_ID={env}" if env else "ROS_DOMAIN_ID unset: ROS's default"
        scope = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
        scope = scope or "SUBNET (ROS_AUTOMATIC_DISCOVERY_RANGE unset: ROS's default)"
        peers = os.environ.get("ROS_STATIC_PEERS", "")
        return (f"ROS domain {domain} ({given}), discovery range {scope}"
                + (f", static peers {peers}" if peers else ""))

    def check_clock(self) -> None:
        """Lock-step: refuse to start while another node publishes /clock in this domain (it
        is global: that graph's nodes and ours would hear both plants). Raises
        :class:`ParameterError` (exit 2): no statistics are published, since in a shared
        namespace our ``event: abort`` would end the other graph's nodes."""
        p = self.plant
        if p.count_publishers(interfaces.CLOCK) <= 1:
            return
        me = (p.get_name(), p.get_namespace())
        others, own_seen = [], False
        for info in p.get_publishers_info_by_topic(interfaces.CLOCK):
            if (info.node_name, info.node_namespace) == me and not own_seen:
                own_seen = True
                continue
            if info.node_name == NODE_NAME_UNKNOWN:
                others.append("a node not discovered yet")
            else:
                others.append(f"{info.node_namespace.rstrip('/')}/{info.node_name}")
        # discovery can list a writer before its node's name: give the name a moment
        now = time.monotonic()
        self._clock_conflict_since = self._clock_conflict_since or now
        if "a node not discovered yet" in others and \
                now - self._clock_conflict_since < timing.CLOCK_NAME_GRACE_S:
            return
        raise ParameterError(
            f"another node publishes {interfaces.CLOCK} in {self.domain_text()}: "
            f"{', '.join(others)}. Two lock-step graphs cannot share {interfaces.CLOCK} (it is "
            "global, whatever the namespace): start this graph with a ROS_DOMAIN_ID of its own "
            "(every one of its nodes), or with clock_mode: realtime")

    def not_connected_text(self, limit: float, missing: list[str]) -> str:
        """The abort message of a graph that did not connect: where the plant looked, what it
        found, what it waited for, and what every shell must share."""
        p = self.plant
        me = (p.get_name(), p.get_namespace())
        nodes = sorted(f"{ns.rstrip('/')}/{name}" for name, ns in
                       p.get_node_names_and_namespaces() if (name, ns) != me)
        announced = sorted(self.ready)
        hint = ("; a run without a recorder: -p wait_for_recorder:=false"
                if self.waits_for_recorder() and not any(
                    r.get("role") == "recorder" for r in self.ready.values()) else "")
        return (f"graph not connected after {limit:g} s in {self.domain_text()}, namespace "
                f"{p.get_namespace()}: found nodes: {', '.join(nodes) or 'none'}; "
                f"announced on {self.name_of(READY_TOPIC)}: {', '.join(announced) or 'nobody'}; "
                "waited for: " + "; ".join(m.removeprefix(SILENT) for m in missing)
                + ". Every node of the run must be started with the same ROS_DOMAIN_ID (in "
                "every shell) and the same namespace (-r __ns:=...), and within the discovery "
                "range of each other" + hint)

    def wait(self, limit: float) -> float:
        """Block until the run is connected; returns the seconds waited. After ``limit`` s
        the plant aborts with :meth:`not_connected_text`."""
        p = self.plant
        t0 = time.monotonic()
        silent_since = None
        while True:
            if p.lockstep:
                self.check_clock()
            missing = self.missing()
            if not missing:
                break
            if all(m.startswith(SILENT) for m in missing):
                # a node that does not take part in the handshake (not a pcac_ros node):
                # everything else is connected; start on the ROS graph's word after a grace
                silent_since = silent_since or time.monotonic()
                if time.monotonic() - silent_since > timing.SILENT_GRACE_S:
                    p.get_logger().warning(
                        "starting without the readiness announcement of: "
                        + ", ".join(m[len(SILENT):] for m in missing)
                        + " (its first messages may be lost)")
                    break
            else:
                silent_since = None
            if time.monotonic() - t0 > limit:
                p.abort(self.not_connected_text(limit, missing))
            p.inbox.wait(timing.HANDSHAKE_POLL_S, only=(self.sub_ready,))
            p.service()
        return time.monotonic() - t0
