"""The controllers pcac_ros knows: kind -> core builder, node executable, labels.

Adding a controller touches its own files (a core module with a ``from_params`` builder, a node
module under ``pcac_ros/graph/nodes/``) and this table only: the scenario schema's choices, the
in-process engine, the launcher, ``setup.py``'s executables, the launch file and the scoring
labels all read it. This module imports nothing (``setup.py`` reads it without the package's
dependencies installed).
"""
from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


class ExternalControllerError(ValueError):
    """A scenario's controller is not pcac_ros's, so pcac_ros cannot build it."""


@dataclass(frozen=True)
class ControllerKind:
    """One value of the scenario parameter ``controller``.

    Parameters
    ----------
    kind : str
        The value of ``controller``.
    builder : str
        ``"module:function"``; the function maps validated scenario parameters to a
        :class:`pcac_ros.core.controller.Controller`. ``""``: not pcac_ros's controller (the
        user's own node answers ``y_k``); it cannot run in-process or be replayed.
    executable : str
        The node that runs it in a ROS graph (``ros2 run pcac_ros <executable>``); ``""``: none.
    node_module : str
        The module of that node (its ``main()`` is the executable's entry point).
    label : callable
        Scenario parameters -> the label of a run in tables and bags (e.g. ``lqg_im``).
    section : str
        The scenario file's section of its own parameters (the node's name, as ROS applies a
        params file; :mod:`pcac_ros.core.scenario` files its parameter rows under it); ``""``:
        it has none.
    parameters : tuple of dict
        Parameter rows of a kind whose rows are not in :mod:`pcac_ros.core.scenario`: the
        keyword arguments of :class:`pcac_ros.core.scenario.Param` but ``section``, with
        ``range`` as the arguments of :class:`pcac_ros.core.scenario.Range` (a tuple).
    process_warm_up : str
        ``"module:function"`` (no arguments) that the kind's node calls once before its run,
        for first-call costs that one throwaway step does not reach (PCAC: every compiled
        kernel, :func:`pcac_ros.core.compiled.warm_up`); ``""``: none.
    """

    kind: str
    builder: str
    executable: str = ""
    node_module: str = ""
    label: Callable[[dict], str] = lambda params: params["controller"]
    section: str = ""
    parameters: tuple[dict[str, Any], ...] = ()
    process_warm_up: str = ""

    @property
    def in_process(self) -> bool:
        """Whether pcac_ros can build this controller (sim, replay, the engine)."""
        return bool(self.builder)

    def build(self, params: dict[str, Any], **options):
        """The controller of a validated scenario (``options`` go to the builder).

        Raises
        ------
        ExternalControllerError
            For a kind pcac_ros does not implement (``external``).
        """
        if not self.in_process:
            raise ExternalControllerError(
                f"controller {self.kind!r} is not pcac_ros's: it runs only as your own node in a "
                "ROS graph (docs/your_controller.md), not in-process or in a replay")
        module, function = self.builder.split(":")
        return getattr(importlib.import_module(module), function)(params, **options)

    def warm_up_process(self) -> None:
        """Run :attr:`process_warm_up`, if the kind has one."""
        if self.process_warm_up:
            module, function = self.process_warm_up.split(":")
            getattr(importlib.import_module(module), function)()


def _lqg_label(params: dict) -> str:
    return "lqg_im" if params["internal_model"] else "lqg"


CONTROLLERS: dict[str, ControllerKind] = {c.kind: c for c in (
    ControllerKind("open_loop", "pcac_ros.core.controller:open_loop_from_params"),
    ControllerKind("lqg", "pcac_ros.core.lqg:from_params", "lqg_controller",
                   "pcac_ros.graph.nodes.lqg_controller", _lqg_label, section="lqg_controller"),
    ControllerKind("pcac", "pcac_ros.core.pcac:from_params", "pcac_controller",
                   "pcac_ros.graph.nodes.pcac_controller", section="pcac_controller",
                   process_warm_up="pcac_ros.core.compiled:warm_up"),
    # the user's own controller node (docs/your_controller.md): the graph runs without one of ours
    ControllerKind("external", ""),
)}

#: the nodes every run has, besides its controller's: executable -> module
GRAPH_NODES: dict[str, str] = {
    "recorder": "pcac_ros.graph.nodes.recorder",
    "plant_sim": "pcac_ros.graph.nodes.plant_sim",
    "disturbance": "pcac_ros.graph.nodes.disturbance",
}

#: every executable of the package: executable -> module with ``main()``
NODE_EXECUTABLES: dict[str, str] = {
    **GRAPH_NODES,
    **{c.executable: c.node_module for c in CONTROLLERS.values() if c.executable},
}


#: the controller nodes' executables (their statistics carry the controller's numbers)
CONTROLLER_NODES: tuple[str, ...] = tuple(c.executable for c in CONTROLLERS.values()
                                          if c.executable)


def controller_kind(params: dict) -> ControllerKind:
    """The registry entry of a scenario's ``controller``."""
    return CONTROLLERS[params["controller"]]


def controller_label(params: dict) -> str:
    """``open_loop``, ``lqg``, ``lqg_im`` or ``pcac``: the label of a run."""
    return controller_kind(params).label(params)


def build_controller(params: dict, **options):
    """The controller a validated scenario names (builder errors, e.g. an unsolvable LQG
    design, propagate)."""
    return controller_kind(params).build(params, **options)


def nodes_for(params: dict) -> list[str]:
    """Executables of a scenario's graph, in start order (recorder first)."""
    nodes = list(GRAPH_NODES)
    executable = controller_kind(params).executable
    if executable:
        nodes.append(executable)
    return nodes
