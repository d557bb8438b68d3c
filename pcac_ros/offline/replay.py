"""Replay of a recording: the recorded ``y_k`` fed to a fresh controller, its inputs compared.

``pcac-ros replay BAG.mcap [--config CONFIG.yaml] [--param NAME=VALUE ...] [--atol A]
[--namespace NS] [--json]``
    Feeds the recorded ``y_k`` to a fresh controller built from the bag's own parameters (or from
    CONFIG) and compares the inputs it computes with the recorded ``u_{k+1}``: for p outputs and
    m inputs the p channels of step k (``/pcac/y_1 ..``) as one vector, every one of the m input
    channels compared. The run's topics are found in whatever namespace they were recorded
    (:func:`pcac_ros.offline.scoring.run_namespace`).

    The bag may be a pcac_ros MCAP file or a rosbag2 bag (:func:`pcac_ros.offline.bag.read_bag`);
    its scenario is its own (:func:`pcac_ros.offline.bag.bag_scenario`), else CONFIG's. The
    replay needs the run from ``y_0`` and ``u_1`` on: a bag whose samples or inputs do not begin
    at step 0 is refused (the controller's state depends on every earlier step), a gap ends the
    comparison before it.

Exit codes: 0 identical (or within ``--atol``); 1 the replayed inputs differ, or the bag cannot be
used (one line on stderr naming the file and what is missing); 2 bad command line or CONFIG, a
bag that does not begin at step 0, or a run of a controller pcac_ros cannot build
(``controller: external``).
"""
from __future__ import annotations

import json
import sys

import numpy as np

from pcac_ros.base import (EXIT_FAILURE, EXIT_OK, EXIT_USAGE, CommandError, load_params,
                           parse_overrides)
from pcac_ros.core import interfaces
from pcac_ros.core.controller import ControllerDesignError
from pcac_ros.core.registry import ExternalControllerError, build_controller, controller_label
from pcac_ros.core.scenario import ScenarioError, validate
from pcac_ros.offline.bag import BagData, BagError, bag_scenario, require_topics, run_channels
from pcac_ros.offline.scoring import (coverage, describe_steps, load_bag, run_namespace,
                                      scenario_name, signal_values)


def replay_bag(path, params: dict | None = None, *, atol: float = 0.0,
               bag: BagData | None = None, namespace: str | None = None,
               fallback: dict | None = None) -> dict:
    """Feed the recorded ``y_k`` to a fresh controller and compare with the recorded ``u``.

    ``params``: the controller's scenario (default: the bag's own). Returns a dict with
    ``identical`` (bitwise equal over all compared steps and input channels), ``match`` (max
    abs difference ``<= atol``), ``max_abs_diff``, and for a mismatch ``first_diff_step`` k (the
    step whose ``y_k`` produced the differing ``u_{k+1}``) with the recorded and replayed values
    (of the first differing channel, ``first_diff_channel``, for m > 1). ``fallback``: the
    recorded scenario when the bag has none (default ``params``).

    Raises
    ------
    CommandError
        Exit 2: the recorded samples or inputs do not begin at step 0, or the controller is
        not pcac_ros's (``external``).
    BagError
        The bag cannot be used (missing topics, no scenario, ...).
    """
    bag = bag or load_bag(path)
    bag_params = bag_scenario(bag, namespace, params if fallback is None else fallback)[0]
    params = bag_params if params is None else params
    ns = run_namespace(bag, bag_params, namespace)
    topics = run_channels(bag_params, ns)
    y_topics, u_topics = topics[interfaces.Y], topics[interfaces.U]
    if params["controller"] == "external":
        raise CommandError(f"{bag.path}: cannot replay controller 'external' (your own node: "
                           "pcac_ros cannot build it); --config CONFIG.yaml of a pcac_ros "
                           "controller replays that one on the recorded y_k", EXIT_USAGE)
    if bag_params["controller"] == "open_loop" and not any(t in bag.topics for t in u_topics):
        raise BagError(f"{bag.path}: open-loop recording has no {interfaces.U}: nothing to replay")
    require_topics(bag, y_topics + u_topics)
    y = signal_values(bag, y_topics)
    u = signal_values(bag, u_topics)
    cov = coverage(bag, bag_params, topics, ns)
    Ts = bag_params["sample_interval"]
    k = cov.sample_steps
    if k[0] != 0 or cov.input_first != 0:
        what = (f"samples y_k start at k = {int(k[0])}" if k[0] != 0 else
                f"inputs u_(k+1) start at k = {cov.input_first}")
        raise CommandError(f"{bag.path}: the recording does not begin at step 0 ({what}; "
                           f"missing {describe_steps([(0, int(k[0] if k[0] else cov.input_first) - 1)], Ts)}): "
                           "a replay needs every step from y_0", EXIT_USAGE)
    n = min(y.shape[0], u.shape[0])
    gaps = np.nonzero(np.diff(k) > 1)[0]
    gap_note = ""
    if gaps.size and gaps[0] + 1 < n:
        n = int(gaps[0]) + 1                 # after a gap the controller's state is unknown
        gap_note = (f"samples {describe_steps([(int(k[n - 1]) + 1, int(k[n]) - 1)], Ts)} are "
                    f"missing: compared steps 0..{n - 1}")
    try:
        controller = build_controller(params)
    except ExternalControllerError as exc:
        raise CommandError(f"{bag.path}: {exc}", EXIT_USAGE) from None
    except ControllerDesignError as exc:
        raise BagError(f"{bag.path}: cannot build the controller to replay: its design "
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
    if gap_note:
        out["warning"] = f"{bag.path}: {gap_note}"
    elif not bag.complete:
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
            params = validate({**bag_scenario(bag, args.namespace)[0],
                               **parse_overrides(args.param)})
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
                       "overrides) and compare its u_(k+1) with the recorded ones. BAG: a "
                       "pcac_ros .mcap, an .mcap or directory written by rosbag2, a rosbag2 "
                       "sqlite3 directory or .db3. Exit 0 if identical (or within --atol), 1 if "
                       "they differ or the bag is unusable, 2 bad input, a bag that does not "
                       "begin at step 0 or a controller pcac_ros cannot build (external).")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--config", help="scenario file of the controller to replay (default: the "
                                    "parameters stored in the bag); also the recorded scenario "
                                    "of a bag that stores none")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="override a parameter of the replayed controller (repeatable)")
    p.add_argument("--atol", type=float, default=0.0,
                   help="accept differences up to this (default 0: bitwise identical)")
    p.add_argument("--namespace", metavar="NS",
                   help="replay the run recorded under namespace NS (default: the one namespace "
                        "the bag's topics are in)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=cmd_replay)
