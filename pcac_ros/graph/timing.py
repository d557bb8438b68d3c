"""Timing constants of the ROS graph (not of the numerics): how long nodes and the launcher
wait for each other at start, during a run, on an abort and at the end (docs/graph.md)."""
from __future__ import annotations

# --- the nodes' loops ----------------------------------------------------------------------------
#: longest a loop blocks before it looks at the stop flag again [s]
POLL_S = 0.1
#: before the run: how long a node waits for messages between two handshake checks [s]
HANDSHAKE_POLL_S = 0.02
#: how often the executor is spun without blocking, so the parameter services answer [s]
SERVICE_PERIOD_S = 0.25

# --- start ---------------------------------------------------------------------------------------
#: the plant waits at least this long for the graph to connect (else max(input_timeout, this)) [s]
GRAPH_TIMEOUT_S = 30.0
#: a peer that never announces itself on /pcac/ready (not a pcac_ros node) is waited for this
#: long once everything else is connected [s]
SILENT_GRACE_S = 3.0

# --- during the run ------------------------------------------------------------------------------
#: a writer whose KEEP_ALL history is full retries every RETRY_S, for at most this long [s]
PUBLISH_RETRY_TIMEOUT_S = 30.0
PUBLISH_RETRY_S = 0.001
#: at most one progress message of the plant per this interval (and per 1 % of the run) [s]
PROGRESS_PERIOD_S = 0.25
#: real time: the disturbance publishes this much ahead of the plant's need [s]
DISTURBANCE_LEAD_S = 0.5

# --- end -----------------------------------------------------------------------------------------
#: a node waits at most this long for its subscribers to acknowledge its last messages [s]
FINAL_FLUSH_S = 10.0
#: after an abort (``input_timeout``) the plant flushes its last messages for at most this long
#: [s]: a dead reader keeps counting as matched until its lease expires, so that flush usually
#: takes all of it; the launcher waits that long too before it reports the plant's message
PLANT_ABORT_FLUSH_S = 4.0
#: the disturbance's and the controller's final flush after the plant's abort [s]
PEER_ABORT_FLUSH_S = 2.0
#: destroying a node and shutting its context down may take this long; then the process exits
#: with its code (twice this: faulthandler dumps the stacks and exits 1) [s]
TEARDOWN_TIMEOUT_S = 15.0

#: how long a /clock publisher of another node may stay nameless (its node not discovered yet)
#: before the lock-step plant refuses to start without naming it [s]
CLOCK_NAME_GRACE_S = 2.0
#: stop signals within this long of the first are one stop: a terminal's Ctrl-C reaches the
#: whole foreground process group, and ros2 launch forwards it to its nodes as well [s]
SAME_STOP_S = 1.0

# --- the recorder --------------------------------------------------------------------------------
#: on a stop, the recorder's drain ends after this long without a message [s]
RECORDER_QUIET_S = 0.3
#: on a stop, the recorder records at most this long for the other nodes' final statistics
#: (their flush is bounded by PLANT_ABORT_FLUSH_S after a stop) [s]
RECORDER_STOP_DRAIN_S = PLANT_ABORT_FLUSH_S + 2.0
#: data arrived before every expected scenario section: the recorder opens the bag after this
#: long (with the sections there are; a later record completes them) [s]
SECTIONS_AFTER_DATA_S = 0.5
#: after the plant's end of the run: at most this long for the others' statistics and for the
#: plant to leave the graph (longer than the plant's flush after an abort) [s]
END_DRAIN_S = PLANT_ABORT_FLUSH_S + 2.0
#: how often the recorder spins its executor, announces its matches and looks at the graph [s]
RECORDER_SERVICE_PERIOD_S = 0.05
#: default of ``PCAC_ROS_RECORDER_BATCH_S``: while data keeps coming, sleep this long between
#: takes, so a burst is taken in batches, not message by message [s]
RECORDER_BATCH_S = 0.002

# --- the launcher --------------------------------------------------------------------------------
#: how often the launcher looks at its nodes and its progress subscription [s]
LAUNCHER_POLL_S = 0.05
#: after a node failed, the launcher waits at most this long for the plant's progress publisher
#: to match (discovery may still be under way) and then PROGRESS_DELIVERY_S for its latched
#: messages, to tell "died" from "failed to start" [s]
PROGRESS_SETTLE_S = 5.0
PROGRESS_DELIVERY_S = 0.5
#: a node other than the plant that exits 0 is an early end (stopped by a signal) unless the
#: plant's end-of-run message reaches the launcher within this long: it may trail the node's
#: own reaction to it [s]
EARLY_EXIT_GRACE_S = 2.0
#: the launcher waits this long for a node to stop after SIGINT, then kills it (> FINAL_FLUSH_S)
NODE_STOP_TIMEOUT_S = 15.0
#: a node still running NODE_STOP_TIMEOUT_S after the plant's end gets SIGUSR1 (every thread's
#: Python stack to its log) and this long to write it before it is stopped [s]
STACK_DUMP_S = 0.5
#: after a node died mid-run: the plant's input_timeout + PLANT_ABORT_FLUSH_S + this, for the
#: plant to report what it waited for [s]
ABORT_REPORT_MARGIN_S = 5.0
