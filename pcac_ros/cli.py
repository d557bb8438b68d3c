"""``pcac-ros``: command-line tool of pcac_ros.

Subcommands::

    pcac-ros sim CONFIG.yaml [--param NAME=VALUE ...] [--json]     in-process run of a scenario
    pcac-ros bench [--json]                                         PCAC compute-time benchmark
    pcac-ros run CONFIG.yaml [--mode lockstep|realtime] [--bag PATH] [--param ...] [--json]
                                                                    ROS 2 graph run, recorded
    pcac-ros score BAG.mcap [BAG ...] [--window S] [--json|--csv]   score recordings
    pcac-ros replay BAG.mcap [--config CONFIG.yaml] [--json]        re-run a controller on a bag
    pcac-ros reproduce fig3|fig4|fig5|fig6|fig3-pcac|identification|all [--out DIR]
                       [--workers N] [--ensemble K] [--quick]           the paper's figures
    pcac-ros demo [--in-process]                                    the README's main job

Exit codes: 0 success, 1 run-time failure (a failed design, a node that died, a bad bag),
2 bad command line or scenario (the message names the parameter and its valid range),
4 incomplete recording (score; docs/bags.md), 130 interrupted (Ctrl-C), 143 terminated
(SIGTERM: run, demo).
"""
from __future__ import annotations

import argparse
import sys

# light: the subcommands' modules (numpy, SciPy, ...) are imported inside main(), where a Ctrl-C
# during the start is reported as one line
from .base import EXIT_INTERRUPTED, EXIT_OK, CommandError


# --- subcommands -------------------------------------------------------------------------------
def cmd_demo(args) -> int:
    if args.in_process:
        from .offline.sim import demo_in_process
        return demo_in_process()
    from .graph.launcher import demo_graph
    return demo_graph(args)


def build_parser() -> argparse.ArgumentParser:
    """The parser of every subcommand (importing the modules that implement them)."""
    from .graph.launcher import add_run_parser
    from .offline.replay import add_replay_parser
    from .offline.reproduce import add_reproduce_parser
    from .offline.scoring import add_score_parser
    from .offline.sim import add_bench_parser, add_sim_parser
    ap = argparse.ArgumentParser(prog="pcac-ros", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="exit codes: 0 ok, 1 run-time failure, 2 bad input, "
                                        "4 incomplete recording (score), 130 interrupted, "
                                        "143 terminated")
    sub = ap.add_subparsers(dest="command", required=True)

    add_sim_parser(sub)
    add_bench_parser(sub)
    p = sub.add_parser("demo", help="the README's main job")
    p.add_argument("--in-process", action="store_true",
                   help="all paper scenarios in-process (no ROS), one RMS table")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_demo)

    for add_parser in (add_run_parser, add_score_parser, add_replay_parser,
                       add_reproduce_parser):
        add_parser(sub)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Parse, run one subcommand, turn its errors into one line and an exit code."""
    previous = None                      # SIGINT's handler before main
    try:
        try:
            from .base import limit_blas_threads, record_interrupts
            previous = record_interrupts()     # first: no Ctrl-C from here on goes unnoticed
            limit_blas_threads()         # before numpy is imported (the subcommands import it)
            from .diagnostics import dump_stacks_on_sigusr1
            dump_stacks_on_sigusr1()     # as the nodes do: one "where are you" across the graph
            ap = build_parser()
            args = ap.parse_args(argv)
        except KeyboardInterrupt:
            print("pcac-ros: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        try:
            return int(args.func(args) or 0)
        except CommandError as exc:
            print(f"pcac-ros {args.command}: error: {exc}", file=sys.stderr)
            return exc.code
        except KeyboardInterrupt:
            print(f"pcac-ros {args.command}: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        except BrokenPipeError:
            return EXIT_OK
    finally:
        from .base import stop_recording_interrupts
        stop_recording_interrupts(previous)


if __name__ == "__main__":
    sys.exit(main())
