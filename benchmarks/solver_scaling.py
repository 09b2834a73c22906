"""Solver scaling: blockgraph's Schur LM vs a plain numpy-Schur reference vs scipy least_squares.

Synthetic RPC strips (tests/solvers/synthetic_block.py) of 1k → 64k observations (``--million``
adds ~1M), affine biases of ~10 px, 0.5 px noise, 10 GCPs, every solver from the same start
(zero bias, forward-intersected points) to the same plain least-squares optimum, with stopping
rules of the same strength (blockgraph's and numpy-Schur's relative cost change 1e-10; scipy's
ftol = xtol = gtol = 1e-10, LSMR atol = btol = 1e-10), each best of ``--repeats``; the run checks
that numpy-Schur and scipy reach blockgraph's optimum (``same_optimum``: projections within
1e-4 px, costs within 1e-8) and says so. Per size and
solver: wall time, iterations, final cost, max difference of the bias-corrected projections to
blockgraph's (px), and peak resident memory (VmHWM, reset before each run).

Targets (issue 3): blockgraph ≤ 1.5× the numpy-Schur reference; ≥ 3× faster than scipy at ~30k
observations; 4× observations → ≤ 4.5× time. Prints a table and writes
``benchmarks/results/solver_scaling.json``.

Run: ``python benchmarks/solver_scaling.py [--million] [--scipy-max 40000]``.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

# Small dense factorisations (the reduced system has a few hundred unknowns) are 100-500x slower
# with OpenBLAS's thread pool on a loaded 2-core machine than single-threaded (measured: a 240x240
# Cholesky 0.27 s vs 0.5 ms). Every solver below gets the same single-threaded BLAS.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
import time
from pathlib import Path

import numpy as np
import scipy.linalg
import scipy.sparse as sp
from scipy.optimize import least_squares

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks._util import positive_int, record_machine  # noqa: E402
from blockgraph.errors import InvalidInputError, UnderconstrainedError  # noqa: E402
from blockgraph.factors.bias import BiasModel  # noqa: E402
from blockgraph.factors.robust import RobustSchedule  # noqa: E402
from blockgraph.graphs.problem import RpcBlockProblem  # noqa: E402
from blockgraph.solvers.adjust import SolverOptions, adjust  # noqa: E402
from blockgraph.solvers.lm import LMOptions  # noqa: E402
from tests.solvers.synthetic_block import make_block  # noqa: E402

log = logging.getLogger("solver_scaling")


# ---------------------------------------------------------------------------- memory
def _reset_peak() -> None:
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def _peak_mib() -> float:
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


# ---------------------------------------------------------------------------- problems
def build(n_obs: int, n_scenes: int = 20, seed: int = 0) -> RpcBlockProblem:
    """A strip of ``n_scenes`` scenes × 2 views (the issue's 20-scene block by default) with about
    ``n_obs`` observations: the image count stays fixed, tie points grow with ``n_obs``."""
    n_points = int(n_obs / 2.2)
    blk = make_block(
        np.random.default_rng(seed),
        n_scenes=n_scenes,
        views=2,
        n_points=n_points,
        n_gcp=10,
        bias_model=BiasModel.AFFINE,
        shift_px=10.0,
    )
    return blk.problem


def _linearise_plain(problem: RpcBlockProblem, theta: np.ndarray, pts: np.ndarray):
    """Whitened residuals r (K,2), J_b (K,2,6), J_p (K,2,3) for an affine one-group-per-image block."""
    obs = problem.observations
    fams = obs.linearize(pts, [theta[6 * g : 6 * g + 6] for g in range(len(problem.groups))])
    (f,) = fams
    return f.residual, f.jac_block, f.jac_point, f.block_index, f.point_index


def _gcp_terms(problem: RpcBlockProblem, pts: np.ndarray):
    g = problem.gcp
    s = g.sigmas_enu
    return (g.points_enu - pts[g.point_index]) / s, g.point_index, 1.0 / s


# ---------------------------------------------------------------------------- numpy-Schur reference
def numpy_schur_reference(problem: RpcBlockProblem, max_iter: int = 50, ftol: float = 1e-10):
    """A plain normal-equation Gauss–Newton/LM with Schur complement of the points (np.add.at).

    Same stopping rule as blockgraph's default (relative cost decrease <= 1e-10)."""
    nimg = len(problem.groups)
    nb = 6 * nimg
    jn = problem.n_points
    theta = np.concatenate(problem.thetas0)
    pts = problem.points_enu0.copy()
    lam = 1e-8  # same start as blockgraph's LMOptions

    def cost_of(theta, pts):
        r, *_ = _linearise_plain(problem, theta, pts)
        rg, _, _ = _gcp_terms(problem, pts)
        return 0.5 * (np.sum(r * r) + np.sum(rg * rg))

    cost = cost_of(theta, pts)
    it = 0
    for _ in range(max_iter):
        it += 1
        r, jb, jp, bi, pi = _linearise_plain(problem, theta, pts)
        rg, gi, ginv = _gcp_terms(problem, pts)
        hpp = np.zeros((jn, 3, 3))
        gp = np.zeros((jn, 3))
        np.add.at(hpp, pi, np.einsum("kma,kmc->kac", jp, jp))
        np.add.at(gp, pi, np.einsum("kma,km->ka", jp, r))
        hpp[gi[:, None], [0, 1, 2], [0, 1, 2]] += ginv**2
        gp[gi] += -ginv * rg
        hbb = np.zeros((nimg, 6, 6))
        gb = np.zeros((nimg, 6))
        np.add.at(hbb, bi, np.einsum("kma,kmc->kac", jb, jb))
        np.add.at(gb, bi, np.einsum("kma,km->ka", jb, r))
        w = np.einsum("kma,kmc->kac", jb, jp)  # (K, 6, 3)
        hpp_d = hpp.copy()
        hpp_d[:, [0, 1, 2], [0, 1, 2]] *= 1 + lam
        hinv = np.linalg.inv(hpp_d)
        t = np.einsum("kac,kcd->kad", w, hinv[pi])  # W H⁻¹ per observation
        # S = Hbb - Σ_j W_j H_j⁻¹ W_jᵀ via a sparse (nb × 3J) E
        rows = (6 * bi[:, None, None] + np.arange(6)[None, :, None]) * np.ones((1, 1, 3), int)
        cols = (3 * pi[:, None, None] + np.arange(3)[None, None, :]) * np.ones((1, 6, 1), int)
        e = sp.csr_matrix((w.ravel(), (rows.ravel(), cols.ravel())), shape=(nb, 3 * jn))
        tm = sp.csr_matrix((t.ravel(), (rows.ravel(), cols.ravel())), shape=(nb, 3 * jn))
        s = scipy.linalg.block_diag(*hbb) - (tm @ e.T).toarray()
        s[np.diag_indices(nb)] *= 1 + lam
        rhs = -gb.ravel() + tm @ gp.ravel()
        db = scipy.linalg.cho_solve(scipy.linalg.cho_factor(s), rhs)
        dp = -np.einsum("jac,jc->ja", hinv, gp + (e.T @ db).reshape(-1, 3))
        new = cost_of(theta + db, pts + dp)
        if new < cost:
            theta, pts = theta + db, pts + dp
            done = cost - new <= ftol * cost
            cost = new
            lam = max(lam / 3, 1e-12)
            if done:
                break
        elif new - cost <= 1e-10 * cost:
            break  # numerically flat: converged
        else:
            lam *= 10
    return theta, pts, cost, it


# ---------------------------------------------------------------------------- scipy
#: scipy's stopping rule as strong as blockgraph's default (``LMOptions``: relative cost change,
#: scaled step and scaled gradient 1e-10; scipy stops when any of its ftol/xtol/gtol is met, as
#: blockgraph does), and LSMR's tolerances at the same level so that the inner solve does not cap
#: the accuracy. (Before: 1e-12 everywhere, i.e. scipy ran 2-3 evaluations past the optimum
#: blockgraph stops at — 7 instead of 4 at 4.4k observations — for no change of the answer.)
SCIPY_TOL = {"ftol": LMOptions().ftol, "xtol": LMOptions().xtol, "gtol": LMOptions().gtol}
SCIPY_LSMR_TOL = {"atol": 1e-10, "btol": 1e-10}
#: both solvers reached the same optimum: projections within this many px, costs within this
#: relative difference
SAME_OPTIMUM_PX, SAME_OPTIMUM_COST = 1e-4, 1e-8


def same_optimum(dpx: float, cost: float, cost_ref: float) -> bool:
    """Whether a solution is blockgraph's optimum (:data:`SAME_OPTIMUM_PX`, ``_COST``)."""
    return bool(dpx <= SAME_OPTIMUM_PX and abs(cost - cost_ref) <= SAME_OPTIMUM_COST * cost_ref)


def scipy_reference(problem: RpcBlockProblem):
    nimg = len(problem.groups)
    nb = 6 * nimg
    jn = problem.n_points
    x0 = np.concatenate([np.concatenate(problem.thetas0), problem.points_enu0.ravel()])
    g = problem.gcp

    def split(x):
        return x[:nb], x[nb:].reshape(jn, 3)

    def fun(x):
        th, pts = split(x)
        r, *_ = _linearise_plain(problem, th, pts)
        rg, _, _ = _gcp_terms(problem, pts)
        return -np.concatenate([r.ravel(), rg.ravel()])

    def jac(x):
        th, pts = split(x)
        _, jb, jp, bi, pi = _linearise_plain(problem, th, pts)
        k = bi.size
        rr = np.repeat(np.arange(2 * k).reshape(k, 2), 6, axis=1).reshape(k, 2, 6)
        cb = (6 * bi[:, None, None] + np.arange(6)[None, None, :]) * np.ones((1, 2, 1), int)
        rp = np.repeat(np.arange(2 * k).reshape(k, 2), 3, axis=1).reshape(k, 2, 3)
        cp = nb + (3 * pi[:, None, None] + np.arange(3)[None, None, :]) * np.ones((1, 2, 1), int)
        q = g.size
        rg = 2 * k + np.arange(3 * q)
        cg = nb + (3 * g.point_index[:, None] + np.arange(3)[None, :]).ravel()
        data = np.concatenate([-jb.ravel(), -jp.ravel(), (1.0 / g.sigmas_enu).ravel()])
        rows = np.concatenate([rr.ravel(), rp.ravel(), rg])
        cols = np.concatenate([cb.ravel(), cp.ravel(), cg])
        return sp.csr_matrix((data, (rows, cols)), shape=(2 * k + 3 * q, nb + 3 * jn))

    sol = least_squares(
        fun,
        x0,
        jac=jac,
        method="trf",
        x_scale="jac",
        tr_solver="lsmr",
        tr_options=SCIPY_LSMR_TOL,
        **SCIPY_TOL,
    )
    th, pts = split(sol.x)
    return th, pts, float(sol.cost), int(sol.nfev)


# ---------------------------------------------------------------------------- main
def _pred(problem, theta, pts):
    return problem.observations.predict(
        pts, [theta[6 * g : 6 * g + 6] for g in range(len(problem.groups))], jacobians=False
    ).predicted_px


def run(
    sizes: list[int], scipy_max: int, repeats: int, n_scenes: int = 20, robust: bool = True
) -> dict:
    rows = []
    opts = SolverOptions(robust=RobustSchedule.none(), compute_covariance=False)
    for n in sizes:
        prob = build(n, n_scenes)
        k = prob.observations.size
        entry: dict = {
            "target_obs": n,
            "observations": k,
            "points": prob.n_points,
            "images": len(prob.groups),
            "params": sum(prob.block_dims),
        }
        # blockgraph and the numpy-Schur reference alternate, best of ``repeats`` (wall and CPU):
        # the machine is shared, so interleaving keeps both exposed to the same load.
        bg_w = bg_c = ns_w = ns_c = np.inf
        res = ref = None
        for _ in range(repeats):
            _reset_peak()
            w0, c0 = time.perf_counter(), time.process_time()
            res = adjust(prob, opts)
            bg_w, bg_c = min(bg_w, time.perf_counter() - w0), min(bg_c, time.process_time() - c0)
            bg_mem = _peak_mib()
            _reset_peak()
            w0, c0 = time.perf_counter(), time.process_time()
            ref = numpy_schur_reference(prob)
            ns_w, ns_c = min(ns_w, time.perf_counter() - w0), min(ns_c, time.process_time() - c0)
            ns_mem = _peak_mib()
        assert res is not None and ref is not None
        entry["blockgraph"] = {"time_s": bg_w, "cpu_s": bg_c, "iterations": res.iterations, "final_cost": res.final_cost,
                               "peak_rss_mib": bg_mem, "termination": res.termination.value}  # fmt: skip
        pred_bg = _pred(prob, np.concatenate(res.thetas), res.points_enu)
        th, pts, cost, it = ref
        dpx = float(np.max(np.abs(_pred(prob, th, pts) - pred_bg)))
        entry["numpy_schur"] = {"time_s": ns_w, "cpu_s": ns_c, "iterations": it, "final_cost": cost, "peak_rss_mib": ns_mem,
                                "max_dpx_vs_blockgraph": dpx,
                                "same_optimum": same_optimum(dpx, cost, res.final_cost)}  # fmt: skip
        _reset_peak()
        w0, c0 = time.perf_counter(), time.process_time()
        res_rob = adjust(
            prob, SolverOptions() if robust else SolverOptions(robust=RobustSchedule.none())
        )
        entry["blockgraph_robust_default"] = {
            "time_s": time.perf_counter() - w0,
            "cpu_s": time.process_time() - c0,
            "iterations": res_rob.iterations,
            "stages": [
                [st.loss.value, st.iterations, st.termination.value] for st in res_rob.stages
            ],
            "outliers": int(res_rob.outliers.sum()),
            "peak_rss_mib": _peak_mib(),
        }
        _reset_peak()
        w0, c0 = time.perf_counter(), time.process_time()
        res_cov = adjust(prob, SolverOptions(robust=RobustSchedule.none()))
        entry["blockgraph_with_covariance"] = {
            "time_s": time.perf_counter() - w0,
            "cpu_s": time.process_time() - c0,
            "covariance_s": res_cov.timing.covariance_s,
            "peak_rss_mib": _peak_mib(),
        }
        if k <= scipy_max:
            sc_w = sc_c = np.inf  # best of ``repeats``, as blockgraph and numpy-Schur
            for _ in range(repeats):
                _reset_peak()
                w0, c0 = time.perf_counter(), time.process_time()
                th, pts, cost, nfev = scipy_reference(prob)
                sc_w, sc_c = (
                    min(sc_w, time.perf_counter() - w0),
                    min(sc_c, time.process_time() - c0),
                )
                sc_mem = _peak_mib()
            dpx = float(np.max(np.abs(_pred(prob, th, pts) - pred_bg)))
            entry["scipy"] = {"time_s": sc_w, "cpu_s": sc_c, "nfev": nfev, "final_cost": cost,
                              "peak_rss_mib": sc_mem, "max_dpx_vs_blockgraph": dpx,
                              "same_optimum": same_optimum(dpx, cost, res.final_cost),
                              "tolerances": SCIPY_TOL | {"lsmr": SCIPY_LSMR_TOL}}  # fmt: skip
        rows.append(entry)
        log.info("%d observations done", k)
    return {"sizes": rows}


def summarise(out: dict) -> list[str]:
    rows = out["sizes"]
    lines = [
        "blockgraph = L2 solve (no robust loss, no covariance); +cov = with covariance;",
        "robust = default schedule L2->Huber->Tukey with covariance; ratio = blockgraph / numpy-Schur;",
        "speed-up = scipy / blockgraph; dpx = max |bias-corrected projection difference| to blockgraph (px)",
        f"{'obs':>7} {'imgs':>4} {'par':>4} | {'bg s':>7} {'it':>2} {'ms/it':>6} {'MiB':>5} | {'+cov s':>6} {'robust s':>8} {'it':>3} | "
        f"{'Schur s':>7} {'it':>2} {'ratio':>5} {'dpx':>7} | {'scipy s':>7} {'spd-up':>6} {'dpx':>7}",
    ]
    for r in rows:
        bg, ns, rb = r["blockgraph"], r["numpy_schur"], r["blockgraph_robust_default"]
        sc = r.get("scipy")
        s_txt = (
            f"{sc['time_s']:7.2f} {sc['time_s'] / bg['time_s']:5.1f}x {sc['max_dpx_vs_blockgraph']:7.0e}"
            if sc
            else f"{'-':>7} {'-':>6} {'-':>7}"
        )
        lines.append(
            f"{r['observations']:>7} {r['images']:>4} {r['params']:>4} | {bg['time_s']:7.3f} {bg['iterations']:>2} "
            f"{1e3 * bg['time_s'] / max(bg['iterations'], 1):6.1f} {bg['peak_rss_mib']:5.0f} | "
            f"{r['blockgraph_with_covariance']['time_s']:6.3f} {rb['time_s']:8.2f} {rb['iterations']:>3} | "
            f"{ns['time_s']:7.3f} {ns['iterations']:>2} {bg['time_s'] / ns['time_s']:5.2f} {ns['max_dpx_vs_blockgraph']:7.0e} | {s_txt}"
        )
    for a, b in zip(rows, rows[1:], strict=False):
        fo = b["observations"] / a["observations"]
        ft = b["blockgraph"]["time_s"] / a["blockgraph"]["time_s"]
        fi = (b["blockgraph"]["time_s"] / b["blockgraph"]["iterations"]) / (
            a["blockgraph"]["time_s"] / a["blockgraph"]["iterations"]
        )
        lines.append(
            f"scaling {a['observations']} -> {b['observations']}: {fo:.2f}x observations -> {ft:.2f}x time ({fi:.2f}x per iteration)"
        )
    lines.append("CPU-time ratios (less sensitive to other load on the shared machine):")
    for r in rows:
        bg, ns, sc = r["blockgraph"], r["numpy_schur"], r.get("scipy")
        extra = f", scipy/blockgraph {sc['cpu_s'] / bg['cpu_s']:.1f}x" if sc else ""
        lines.append(
            f"  {r['observations']:>7} obs: blockgraph {bg['cpu_s']:.3f} s CPU, blockgraph/numpy-Schur {bg['cpu_s'] / ns['cpu_s']:.2f}{extra}"
        )
    for a, b in zip(rows, rows[1:], strict=False):
        lines.append(f"  scaling {a['observations']} -> {b['observations']}: {b['observations'] / a['observations']:.2f}x observations -> "
                     f"{b['blockgraph']['cpu_s'] / a['blockgraph']['cpu_s']:.2f}x CPU time")  # fmt: skip
    for r in rows:
        for name in ("numpy_schur", "scipy"):
            if name in r and not r[name]["same_optimum"]:
                lines.append(f"WARNING: {name} at {r['observations']} observations did not reach blockgraph's "
                             f"optimum (dpx {r[name]['max_dpx_vs_blockgraph']:.1e} px, cost "
                             f"{r[name]['final_cost']:.6f} vs {r['blockgraph']['final_cost']:.6f}): "
                             "its time is not comparable")  # fmt: skip
    if all(r[n]["same_optimum"] for r in rows for n in ("numpy_schur", "scipy") if n in r):
        lines.append(f"numpy-Schur and scipy reached blockgraph's optimum at every size (projections within "
                     f"{SAME_OPTIMUM_PX:g} px, costs within {SAME_OPTIMUM_COST:g} relative); scipy stops at "
                     f"ftol = xtol = gtol = {SCIPY_TOL['ftol']:g} as blockgraph")  # fmt: skip
    out["summary"] = lines
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Sets OPENBLAS_NUM_THREADS=1 and OMP_NUM_THREADS=1 unless already set "
        "(single-threaded BLAS).",
    )
    ap.add_argument(
        "--million", action="store_true", help="add a ~1M-observation block (minutes, several GiB)"
    )
    ap.add_argument(
        "--scipy-max", type=int, default=40000, help="largest block (observations) scipy is run on"
    )
    ap.add_argument(
        "--repeats",
        type=positive_int,
        default=2,
        help="best of N runs for blockgraph and numpy-Schur",
    )
    ap.add_argument(
        "--no-robust",
        action="store_true",
        help="skip the default-robust run (its column then repeats L2)",
    )
    ap.add_argument(
        "--scenes", type=positive_int, default=20, help="scenes in the strip (2 images each)"
    )
    ap.add_argument("--sizes", type=positive_int, nargs="*", default=[1000, 4000, 16000, 32000, 64000],
                    help="observation counts (each >= 1; a block too small to determine its "
                    "biases is refused)")  # fmt: skip
    ap.add_argument(
        "--out", type=Path, default=REPO / "benchmarks" / "results" / "solver_scaling.json"
    )
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    sizes = list(args.sizes) + ([1_000_000] if args.million else [])
    machine = record_machine("scipy")
    try:
        out = {"machine": machine} | run(
            sizes, args.scipy_max, args.repeats, args.scenes, not args.no_robust
        )
    except (UnderconstrainedError, InvalidInputError) as exc:
        first = str(exc).splitlines()[0][:200]
        ap.error(f"--sizes {' '.join(map(str, sizes))}: cannot build/solve the block: {first}")
    for line in summarise(out):
        print(line)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
