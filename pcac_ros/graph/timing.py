"""Timing constants of the ROS graph (not of the numerics): how long nodes and the launcher
wait for each other at start, on an abort and at the end."""
from __future__ import annotations

#: after an abort (``input_timeout``) the plant flushes its last messages for at most this long
#: [s]: a dead reader keeps counting as matched until its lease expires, so that flush usually
#: takes all of it; the launcher waits that long too before it reports the plant's message
PLANT_ABORT_FLUSH_S = 4.0
