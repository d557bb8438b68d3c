"""The outcomes of one PCAC QP step (:mod:`pcac_ros.core.mpc` documents each), in their own
module so that the statistics, the scoring and the figures name them without loading the
solver and its compiled kernels."""

STATUSES = ("exact", "active_set", "osqp", "fallback")
