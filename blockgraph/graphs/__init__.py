"""Problems and GTSAM graphs built from them.

* :mod:`~blockgraph.graphs.problem` — :class:`RpcBlockProblem`, the data the solvers see;
* :mod:`~blockgraph.graphs.keys` — every GTSAM key symbol;
* :mod:`~blockgraph.graphs.graph` — ``NonlinearFactorGraph`` + ``Values`` (GTSAM's own optimizers);
* :mod:`~blockgraph.graphs.linear` — Gaussian graphs from numpy linearisations (reduced system,
  per-factor JacobianFactors for iSAM2).
"""

# Submodules are imported by their full path (no eager imports here: other families, e.g. the
# frame-camera factors, live in this package too and must not pay for or depend on these).
