"""Factor families: vectorised numpy residuals, analytic Jacobians and thin GTSAM adapters.

* :mod:`~blockgraph.factors.bias` — image-space bias models (Grodecki & Dial) and bias groups;
* :mod:`~blockgraph.factors.rpc_reprojection` — RPC reprojection with bias (``CustomFactor`` adapter);
* :mod:`~blockgraph.factors.ground_prior` — GCP priors (``PriorFactorPoint3``);
* :mod:`~blockgraph.factors.bias_prior` — weak bias priors (``PriorFactorVector``);
* :mod:`~blockgraph.factors.robust` — M-estimators and the IRLS schedule;
* :mod:`~blockgraph.factors.linearized` — the per-observation linearisation the solvers consume.
"""

# Submodules are imported by their full path (no eager imports here: other families, e.g. the
# frame-camera factors, live in this package too and must not pay for or depend on these).
