"""Real physical models: recovery of a known attitude perturbation against GCPs from a reference.

Pleiades DIMAP v1 (2 files) and WorldView-1 (2 DG XMLs with EPH/ATT/GEO): GCPs (5x5 grid, random
heights) and check points (6x6) take their image coordinates from the file's own RPC (Pleiades
Global_RFM, DG RPB), treated as truth; the rigorous model is perturbed by roll/pitch/yaw offsets
(30, -20, 50) µrad and drifts (4, -3, 6) µrad per half image, then adjusted (attitude order 1,
image sigma 0.05 px, GCP sigma 0.01 m). The recovered correction should be minus the
perturbation, up to the model-vs-RPC misfit. usgscsm ISDs (Mars CTX, LRO NAC): the reference is the
model itself plus 0.1 px noise (self-consistency on a non-Earth ellipsoid).

Per case the JSON and the table record the GCPs the robust loss (the default Tukey schedule)
rejected every image mark of (``rejected_gcps``): they do not control the result.

Run: ``python benchmarks/pushbroom_realdata.py [--data DIR] [--out DIR]``; writes
``benchmarks/results/pushbroom_realdata.{json,md}`` and prints the table. Needs the shared data folder
(``--data``, else ``$BLOCKGRAPH_SHARED_DATA``, else ../shared/data next to the repository as in
tests/conftest.py); a missing file is a one-line error (exit 2) before anything runs.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # helpers live in tests/

from benchmarks._util import (  # noqa: E402
    add_data_arg,
    add_out_arg,
    machine_line,
    out_dir,
    record_machine,
    shared_data_path,
)
from blockgraph.io import read_rpc  # noqa: E402
from blockgraph.io.physical import read_physical_model  # noqa: E402
from tests.io.physical_refs import dimap_v1_global_rfm  # noqa: E402
from tests.pushbroom.realdata import run_real  # noqa: E402

FILES = (
    "pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2018122638935449CP.XML",
    "pleiades_shareloc/physical_model/PHRDIMAP_P1BP--2017030824934340CP.XML",
    "rpc_samples_rpcm/rpc_WV1.xml",
    "rpc_samples_rpcm/rpc_WV3.xml",
    "usgscsm_linescan_isd/ctxLineScan.json",
    "usgscsm_linescan_isd/toughLroNacLineScan.json",
)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_data_arg(ap)
    add_out_arg(ap)
    args = ap.parse_args()
    results = out_dir(args.out)  # (checked before the run, not after it)
    d = args.data or shared_data_path()
    missing = [f for f in FILES if not (d / f).is_file()]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        ap.exit(2, f"error: data file not found: {d / missing[0]}{more}; give --data DIR or set "
                   "BLOCKGRAPH_SHARED_DATA\n")  # fmt: skip
    machine = record_machine()
    cases = []
    for n in ("PHRDIMAP_P1BP--2018122638935449CP.XML", "PHRDIMAP_P1BP--2017030824934340CP.XML"):
        p = d / "pleiades_shareloc" / "physical_model" / n
        cases.append(
            (
                "Pleiades vs Global_RFM",
                p,
                dimap_v1_global_rfm(p).projection,
                (0.0, 500.0),
                0.0,
                0.05,
            )
        )
    for n in ("rpc_WV1.xml", "rpc_WV3.xml"):
        p = d / "rpc_samples_rpcm" / n
        cases.append(
            ("WorldView-1 vs RPB", p, read_rpc(p).image_from_ground, (0.0, 300.0), 0.0, 0.05)
        )
    for n in ("ctxLineScan.json", "toughLroNacLineScan.json"):
        p = d / "usgscsm_linescan_isd" / n
        m = read_physical_model(p)
        cases.append(
            ("usgscsm self-consistency", p, m.image_from_ground, (-1000.0, 1000.0), 0.1, 0.1)
        )
    rows = []
    for kind, path, ref, hr, noise, sigma in cases:
        t0 = time.perf_counter()
        run = run_real(read_physical_model(path), ref, hr, noise_px=noise, image_sigma_px=sigma)
        a = run.adjustment
        err = run.recovered_urad + run.perturbation_urad
        rows.append({
            "file": path.name, "kind": kind, "ellipsoid": a.block.models[0].ellipsoid.name,
            "reference_vs_model_rms_px": run.reference_vs_model_px,
            "recovery_error_urad": err.tolist(), "sigmas_urad": run.sigmas_urad.tolist(),
            "max_abs_recovery_error_urad": float(np.abs(err).max()),
            "check_rmse_px_before": a.initial_checkpoints.rmse_px, "check_rmse_px": a.checkpoints.rmse_px,
            "check_rmse_plane_m": a.checkpoints.rmse_plane_m, "gcp_rmse_px": a.gcps.rmse_px,
            "rpc_fit_max_px": a.rpc_fit_max_px if a.rpc_fits else None, "rpc_fit_errors": a.rpc_fit_errors,
            "gcps": len(a.info.gcp_ids), "rejected_gcps": a.rejected.as_dict(),
            "iterations": a.solution.iterations, "termination": a.solution.termination.value,
            "time_s": time.perf_counter() - t0,
        })  # fmt: skip
        print(f"{path.name}: done", file=sys.stderr, flush=True)
    meta = {
        "perturbation_urad": [[30, -20, 50], [4, -3, 6]],
        "robust": "tukey (the default schedule)",
    }
    # (another --data than the default: its own name, the committed result stays)
    default = args.data is None or args.data.resolve() == shared_data_path().resolve()
    stem = "pushbroom_realdata" if default else "pushbroom_realdata_otherdata"
    (results / f"{stem}.json").write_text(
        json.dumps({"machine": machine, "meta": meta, "runs": rows}, indent=1)
    )
    lines = [
        "| file | reference | ref−model RMS px | max recovery error µrad | check px before → after "
        "| plane m | RPC fit max px | GCPs rejected by the robust loss |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        fit = "n/a" if r["rpc_fit_max_px"] is None else f"{r['rpc_fit_max_px']:.3g}"
        rej = r["rejected_gcps"]["rejected"]
        rej_txt = f"{len(rej)} of {r['gcps']}: {', '.join(rej)}" if rej else f"none of {r['gcps']}"
        lines.append(f"| {r['file']} | {r['kind']} | {r['reference_vs_model_rms_px']:.4f} | {r['max_abs_recovery_error_urad']:.3f} | "
                     f"{r['check_rmse_px_before']:.1f} → {r['check_rmse_px']:.3f} | {r['check_rmse_plane_m']:.3f} | {fit} | {rej_txt} |")  # fmt: skip
    md = (
        "Attitude perturbation (30, −20, 50) µrad + (4, −3, 6) µrad drift recovered at order 1 "
        "against 5×5 GCPs from the reference, scored on 6×6 check points; the default robust "
        "schedule (L2 → Huber → Tukey). A GCP whose every image mark the robust loss rejected "
        f"does not control the result.\n\n{machine_line(machine)}\n\n" + "\n".join(lines) + "\n"
    )
    (results / f"{stem}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    main()
