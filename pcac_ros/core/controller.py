"""The one controller interface shared by LQG and PCAC.

Timing (docs/conventions.md, from (6)-(7) and (37)): both controllers are strictly proper. At step ``k``
:meth:`Controller.make_step` receives ``y_k`` and returns ``u_{k+1}``, the input the plant holds
over ``[(k+1) T_s, (k+2) T_s)``; ``u_0 = 0``. In a ROS graph this leaves the controller a whole
sample interval to compute.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np


class ControllerDesignError(ValueError):
    """A controller cannot be built from its scenario's parameters (e.g. an LQG design whose
    Riccati equations have no stabilizing solution); the message says why. The one type the
    engine, ``sim``, ``replay`` and the controller nodes catch for every controller kind."""


@runtime_checkable
class Controller(Protocol):
    """``make_step(y_k) -> u_{k+1}`` (like do-mpc's ``make_step``)."""

    #: number of measured outputs p
    p: int
    #: number of inputs m
    m: int

    def make_step(self, y: np.ndarray) -> np.ndarray:
        """Take the sample ``y_k`` (shape (p,)) and return ``u_{k+1}`` (shape (m,))."""
        ...

    def reset(self) -> None:
        """Return to the state before the first step (controller at rest, ``u_0 = 0``)."""
        ...

    def diagnostics(self) -> dict:
        """The controller's own numbers of the run so far, JSON-ready (plain ints, floats,
        strings, dicts of them): what ``sim --json`` and the node statistics report."""
        ...


class OpenLoop:
    """``u = 0`` always: the open-loop reference."""

    name = "open_loop"

    def __init__(self, p: int = 1, m: int = 1):
        self.p, self.m = p, m

    def make_step(self, y: np.ndarray) -> np.ndarray:
        return np.zeros(self.m)

    def reset(self) -> None:
        pass

    def diagnostics(self) -> dict:
        return {}


def open_loop_from_params(params: dict, **_options) -> OpenLoop:
    """The ``open_loop`` entry of :mod:`pcac_ros.core.registry`."""
    from .scenario import plant_input_count, plant_output_count
    return OpenLoop(plant_output_count(params), plant_input_count(params))
