"""``pcac_controller``: predictive cost adaptive control, Section IV.

Wraps :class:`pcac_ros.core.pcac.PCAC` (RLS + VRF, block observable canonical realization,
MPC as a QP: DAQP and the verified least-squares finish, OSQP as stage 2); parameters in
section ``pcac_controller``.
"""
import sys

from pcac_ros.graph.nodes._controller_node import ControllerNode
from pcac_ros.graph.runtime.run import run_node
from pcac_ros.graph.runtime.stats import ignore_late_stops


class PCACControllerNode(ControllerNode):
    node_name = "pcac_controller"
    controller_kind = "pcac"


def main(args=None):
    sys.exit(ignore_late_stops(run_node(PCACControllerNode, args)))


if __name__ == "__main__":
    main()
