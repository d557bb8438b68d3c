"""The runtime every pcac_ros node runs on (docs/graph.md, "How the nodes wait").

Importing this package prepares the process first (:mod:`.process`: one BLAS thread, the ROS
environment policy), so every module here may import numpy and rclpy after it:

:mod:`.signals`     stop flag set by SIGINT/SIGTERM/SIGHUP; SIGUSR1 dumps the stacks
:mod:`.parameters`  the scenario schema declared as ROS parameters, validated
:mod:`.stats`       statistics and the end of the run on ``/pcac/stats``, final flush
:mod:`.realtime`    SCHED_FIFO, the VM's steal time, the heap freeze
:mod:`.handshake`   the start handshake on ``/pcac/ready`` (:class:`~.handshake.ReadyAnnouncer`)
:mod:`.loop`        wait-set inbox, fast publishers, :class:`~.loop.LoopNode`
:mod:`.teardown`    the bounded middleware teardown
:mod:`.run`         ``rclpy.init`` and :func:`~.run.run_node`, the main of a node
"""
from pcac_ros.graph.runtime.process import prepare_process

prepare_process()
