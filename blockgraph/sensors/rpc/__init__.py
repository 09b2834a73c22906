"""RPC00B rational polynomial camera models (numpy only)."""

from blockgraph.sensors.rpc.model import (
    MONOMIAL_EXPONENTS,
    RpcInverse,
    RpcModel,
    RpcProjection,
    rpc_monomial_derivatives,
    rpc_monomials,
)

__all__ = [
    "MONOMIAL_EXPONENTS",
    "RpcInverse",
    "RpcModel",
    "RpcProjection",
    "rpc_monomial_derivatives",
    "rpc_monomials",
]
