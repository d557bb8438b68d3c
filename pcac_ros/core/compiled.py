"""Compile every Numba kernel of the core once, into its on-disk cache.

``python -m pcac_ros.core.compiled`` (the bootstrap runs it): a kernel compiles on its first
call with each argument type, about a second each, and ``cache=True`` keeps the machine code in
``__pycache__`` next to its module; afterwards every process (the nodes, the reproduce workers,
the tests) loads it in milliseconds. Running a small PCAC loop here calls every kernel with the
argument types the controller uses; the PCAC controller node runs it too, before its run
(:attr:`pcac_ros.core.registry.ControllerKind.process_warm_up`), because loading a kernel from
the cache costs 3-7 ms at its first call, and a kernel first reached mid-run (the QR finish, the
forgetting, a primal start) would cost a real-time step that much (docs/graph.md).
"""
from __future__ import annotations

import sys
import time


def warm_up() -> float:
    """Call every kernel a PCAC run can reach (SISO and MIMO PCAC, a few steps each, and the
    feasibility test of a primal start); returns the seconds taken."""
    import numpy as np

    from .kkt import feasible
    from .pcac import PCAC
    t0 = time.perf_counter()
    # SISO past tau_d + 1 = 201 residuals (forgetting starts), with and without the snapped
    # DAQP point; MIMO for the general path
    for p, m, steps, snap in ((1, 1, 220, True), (1, 1, 20, False), (2, 2, 220, True)):
        ctrl = PCAC(p=p, m=m, model_order=4, horizon=8)
        ctrl.qp.snap = snap
        rng = np.random.default_rng(0)
        for _ in range(steps):
            ctrl.make_step(rng.standard_normal(p))
    # lsq.solve tests the feasibility of primal starts only when the guessed working set's
    # minimizer is infeasible, which short runs need not reach; the types are LeastSquaresQP's
    x, bound = np.zeros(8), np.ones(8)
    feasible(x, np.zeros(8, dtype=bool), -bound, bound, -bound, bound)
    return time.perf_counter() - t0


def main() -> int:
    seconds = warm_up()
    print(f"pcac_ros compiled kernels ready ({seconds:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
