"""The README's hand recipe as a user runs it: one real ``ros2 run`` per node, each in a session
of its own (its own shell), in four start orders (recorder first, recorder last, plant first,
plant last), two of them in a namespace, while two CPU-bound processes keep both cores busy.
Every bag must be complete from ``y_0`` and score as ``pcac-ros sim`` to the last bit.

The runs are bench/hand_recipe.py's :func:`run_once` (``--runs 20`` there); the nodes' command
lines are exactly the recipe's. The user exports no ROS_DOMAIN_ID; here each graph gets a
private free domain (test_graph.locked_domain), exported for all of its nodes.
"""
from __future__ import annotations

import importlib.util
import subprocess
import sys

import pytest
from test_graph import LIB, REPO, locked_domain
from test_ros_tools import needs_tools, ros2tools  # noqa: F401 - the session fixture

pytestmark = [pytest.mark.skipif(not LIB.is_dir(), reason="no ament prefix: run scripts/bootstrap.sh"),
              needs_tools]

_spec = importlib.util.spec_from_file_location("hand_recipe", REPO / "bench" / "hand_recipe.py")
hand_recipe = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(hand_recipe)

#: (order, namespace): every order once, two of them in a namespace
RUNS = [("recorder first", ""), ("recorder last", "robot1"), ("plant first", "robot1"),
        ("plant last", "")]


@pytest.fixture(scope="module")
def busy_machine():
    """Two CPU-bound processes for the module's runs (both cores busy)."""
    load = [subprocess.Popen([sys.executable, "-c", "while True: pass"],
                             stdin=subprocess.DEVNULL) for _ in range(2)]
    yield load
    for p in load:
        p.kill()
        p.wait(timeout=10)


@pytest.fixture(scope="module")
def sim(setup_bash_vars_module):
    with locked_domain() as env:
        env.update(setup_bash_vars_module)
        return hand_recipe.sim_score("lqg_im_ts0.25", hand_recipe.DEFAULT_OVERRIDES, env)


@pytest.fixture(scope="module")
def setup_bash_vars_module():
    return hand_recipe.setup_bash_vars()


@pytest.mark.parametrize("order,namespace", RUNS)
def test_hand_recipe_start_order(order, namespace, ros2tools, busy_machine, sim,
                                 setup_bash_vars_module, tmp_path):
    assert all(p.poll() is None for p in busy_machine)
    with locked_domain() as env:
        env.update(setup_bash_vars_module)
        row = hand_recipe.run_once(ros2tools / "bin" / "ros2", env, tmp_path, order, namespace,
                                   sim=sim)
    logs = "\n".join(f"----- {p.name}\n{p.read_text(errors='replace')[-3000:]}"
                     for p in sorted(tmp_path.glob("*.log")))
    assert all(c == 0 for c in row["exits"].values()), f"{row}\n{logs}"
    assert row["first_step"] == 0, f"{row}\n{logs}"
    assert row["complete"], f"{row}\n{logs}"
    assert row["equal"], f"{row}\n{logs}"
