"""``lqg_controller``: LQG with or without the internal model, (6)-(23).

Wraps :class:`pcac_ros.core.lqg.LQGController`; parameters in section ``lqg_controller``
(``internal_model``, ``model_frequency_factor``, ``control_weight``, ``measurement_noise``,
``internal_model_noise``) plus the shared plant parameters it designs from.
"""
import sys

from pcac_ros.graph.nodes._controller_node import ControllerNode
from pcac_ros.graph.runtime.run import run_node


class LQGControllerNode(ControllerNode):
    node_name = "lqg_controller"
    controller_kind = "lqg"


def main(args=None):
    sys.exit(run_node(LQGControllerNode, args))


if __name__ == "__main__":
    main()
