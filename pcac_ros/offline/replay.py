"""Replay of a recording: the recorded ``y_k`` fed to a fresh controller, its inputs compared.

``pcac-ros replay BAG.mcap [--config CONFIG.yaml] [--param NAME=VALUE ...] [--atol A]
[--namespace NS] [--json]``
    Feeds the recorded ``y_k`` to a fresh controller built from the bag's own parameters (or from
    CONFIG) and compares the inputs it computes with the recorded ``u_{k+1}``: for p outputs and
    m inputs the p channels of step k (``/pcac/y_1 ..``) as one vector, every one of the m input
    channels compared. The run's topics are found in whatever namespace they were recorded
    (:func:`pcac_ros.offline.scoring.run_namespace`).

Exit codes: 0 identical (or within ``--atol``); 1 the replayed inputs differ, or the bag cannot be
used (one line on stderr naming the file and what is missing); 2 bad command line or CONFIG.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from pcac_ros.base import EXIT_FAILURE, EXIT_OK, load_params, parse_overrides
from pcac_ros.core import interfaces
from pcac_ros.core.lqg import LQGDesignError
from pcac_ros.core.registry import build_controller, controller_label
from pcac_ros.core.scenario import ScenarioError, validate
from pcac_ros.offline.bag import BagData, BagError, require_topics
from pcac_ros.offline.scoring import (load_bag, run_channels, run_namespace, scenario_from_bag,
                                      scenario_name, signal_values)


def replay_bag(path, params: dict | None = None, *, atol: float = 0.0,
               bag: BagData | None = None, namespace: str | None = None) -> dict:
    """Feed the recorded ``y_k`` to a fresh controller and compare with the recorded ``u``.

    ``params``: the controller's scenario (default: the bag's own). Returns a dict with
    ``identical`` (bitwise equal over all compared steps and input channels), ``match`` (max
    abs difference ``<= atol``), ``max_abs_diff``, and for a mismatch ``first_diff_step`` k (the
    step whose ``y_k`` produced the differing ``u_{k+1}``) with the recorded and replayed values
    (of the first differing channel, ``first_diff_channel``, for m > 1).
    """
    bag = bag or load_bag(path)
    bag_params = scenario_from_bag(bag)
    params = bag_params if params is None else params
    topics = run_channels(bag_params, run_namespace(bag, bag_params, namespace))
    y_topics, u_topics = topics[interfaces.Y], topics[interfaces.U]
    if bag_params["controller"] == "open_loop" and not any(t in bag.topics for t in u_topics):
        raise BagError(f"{bag.path}: open-loop recording has no {interfaces.U}: nothing to replay")
    require_topics(bag, y_topics + u_topics)
    y = signal_values(bag, y_topics)
    u = signal_values(bag, u_topics)
    n = min(y.shape[0], u.shape[0])
    try:
        controller = build_controller(params)
    except LQGDesignError as exc:
        raise BagError(f"{bag.path}: cannot build the controller to replay: LQG design "
                       f"failed: {exc}") from None
    m = len(u_topics)
    recorded = u[:n]
    if y.ndim == 1 and m == 1:
        replayed = np.empty(n)
        for k in range(n):
            replayed[k] = float(np.asarray(controller.make_step(np.array([y[k]]))).reshape(-1)[0])
    else:
        rows = y.reshape(y.shape[0], -1)
        recorded = u.reshape(u.shape[0], -1)[:n]
        replayed = np.empty((n, m))
        for k in range(n):
            # a fresh array of the p values in channel order, as the node passes it
            replayed[k] = np.asarray(controller.make_step(np.array(rows[k].tolist())),
                                     dtype=float).reshape(m)
    same = (replayed == recorded) | (np.isnan(replayed) & np.isnan(recorded))
    with np.errstate(invalid="ignore"):
        diff = np.abs(replayed - recorded)
    diff = np.where(same, 0.0, diff)
    max_diff = float(np.nanmax(np.where(np.isnan(diff), np.inf, diff))) if n else 0.0
    identical = bool(np.all(same))
    step_same = same if same.ndim == 1 else np.all(same, axis=1)
    out = {
        "bag": str(bag.path), "scenario": scenario_name(bag, bag_params),
        "recorded_controller": controller_label(bag_params),
        "replayed_controller": controller_label(params),
        "steps_compared": int(n), "steps_recorded_y": int(y.shape[0]),
        "steps_recorded_u": int(u.shape[0]), "identical": identical,
        "max_abs_diff": max_diff, "atol": float(atol),
        "match": bool(identical or max_diff <= atol),
        "changed_parameters": {k: [bag_params[k], params[k]] for k in params
                               if k in bag_params and bag_params[k] != params[k]
                               and k not in ("bag_path", "wait_for_recorder", "scenario_name")},
    }
    if not identical:
        k = int(np.argmin(step_same))
        j = 0 if same.ndim == 1 else int(np.argmin(same[k]))
        rec_k, rep_k = (recorded[k], replayed[k]) if same.ndim == 1 else \
            (recorded[k, j], replayed[k, j])
        out.update(first_diff_step=k, first_diff_time=k * bag_params["sample_interval"],
                   first_diff_recorded=float(rec_k), first_diff_replayed=float(rep_k),
                   first_diff=float(rep_k - rec_k),
                   steps_differing=int(np.count_nonzero(~step_same)))
        if same.ndim == 2:
            out["first_diff_channel"] = u_topics[j]
    out["verdict"] = "identical" if identical else ("match" if out["match"] else "differ")
    if not bag.complete:
        out["warning"] = f"{bag.path}: bag has no summary (recording was cut off); compared " \
                         f"the {n} recorded steps"
    return out



def cmd_replay(args) -> int:
    params = None
    try:
        if args.config:
            params = load_params(args.config, args.param)
        elif args.param:
            bag = load_bag(args.bag)
            params = validate({**scenario_from_bag(bag), **parse_overrides(args.param)})
        r = replay_bag(args.bag, params, atol=args.atol, namespace=args.namespace)
    except (BagError, ScenarioError) as exc:
        print(f"pcac-ros replay: error: {exc}", file=sys.stderr)
        return EXIT_FAILURE
    if "warning" in r:
        print(f"pcac-ros replay: warning: {r['warning']}", file=sys.stderr)
    if args.json:
        print(json.dumps(r))
    else:
        print(f"bag              {r['bag']}")
        print(f"controller       recorded {r['recorded_controller']}, replayed "
              f"{r['replayed_controller']}"
              + (f" (from {args.config})" if args.config else " (the bag's parameters"
                 + (" with --param overrides)" if args.param else ")")))
        for k, (a, b) in r["changed_parameters"].items():
            print(f"changed          {k}: {a!r} -> {b!r}")
        print(f"steps compared   {r['steps_compared']}")
        print(f"max abs diff     {r['max_abs_diff']:.6g}")
        if r["identical"]:
            print("verdict          identical")
        else:
            print(f"first difference step k = {r['first_diff_step']} (t = "
                  f"{r['first_diff_time']:g} s): recorded u_(k+1) = "
                  f"{r['first_diff_recorded']!r}, replayed {r['first_diff_replayed']!r}, "
                  f"difference {r['first_diff']:.6g}; {r['steps_differing']} steps differ")
            print(f"verdict          {r['verdict']}"
                  + (f" (max abs diff <= atol {r['atol']:g})" if r["verdict"] == "match" else ""))
    return EXIT_OK if r["match"] else EXIT_FAILURE


def add_replay_parser(sub):
    p = sub.add_parser("replay", help="re-run a controller on a bag's recorded outputs",
                       description="Feed the recorded y_k of BAG to a controller built from "
                       "the bag's own parameters (or CONFIG, or the bag's with --param "
                       "overrides) and compare its u_(k+1) with the recorded ones. Exit 0 if "
                       "identical (or within --atol), 1 if they differ or the bag is unusable.")
    p.add_argument("bag", metavar="BAG.mcap")
    p.add_argument("--config", help="scenario file of the controller to replay (default: the "
                                    "parameters stored in the bag)")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a parameter of the replayed controller (repeatable)")
    p.add_argument("--atol", type=float, default=0.0,
                   help="accept differences up to this (default 0: bitwise identical)")
    p.add_argument("--namespace", metavar="NS",
                   help="replay the run recorded under namespace NS (default: the one namespace "
                        "the bag's topics are in)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_replay)
