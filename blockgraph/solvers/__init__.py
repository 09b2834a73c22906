"""Solvers: batch LM with Schur elimination of the points, IRLS schedules, covariance.

* :mod:`~blockgraph.solvers.adjust` — :func:`adjust` and :class:`SolverOptions`;
* :mod:`~blockgraph.solvers.pushbroom` — :func:`solve_pushbroom`, the same engine on a rigorous
  pushbroom problem;
* :mod:`~blockgraph.solvers.lm` — the Levenberg–Marquardt loop and :class:`Termination`;
* :mod:`~blockgraph.solvers.schur` — normal equations and point elimination;
* :mod:`~blockgraph.solvers.rank` — free-parameter detection (``UnderconstrainedError``);
* :mod:`~blockgraph.solvers.covariance` — posterior covariances;
* :mod:`~blockgraph.solvers.intersection` — multi-ray forward intersection;
* :mod:`~blockgraph.solvers.result` — :class:`BlockSolution` and :class:`AdjustmentResult`.
"""

# Submodules are imported by their full path (no eager imports here: other families, e.g. the
# frame-camera factors, live in this package too and must not pay for or depend on these).
