"""Write simulated blocks to disk in the formats the adjustment CLIs read, plus their truth.

Satellite block (:func:`write_satellite_block`), in ``out_dir``::

    <image>_RPC.TXT   delivered RPCs (GDAL text, via blockgraph.io.write_rpc_txt)
    points.csv        id,role,lon_deg,lat_deg,h_m,sigma_xy_m,sigma_h_m (surveyed gcp/check; ties empty)
    obs.csv           image,point,col,row,sigma_px (measured; internal pixel convention)
    strips.csv        image,strip
    dem.tif           the true terrain, EPSG:4979 float64 GeoTIFF (needs rasterio; optional)
    truth.json        seed, spec, per-scene truth (bias affine, fit accuracy, perturbation),
                      true point coordinates, per-observation truth (true col/row, noise,
                      blunder, RPC bias = true − RPC)

UAV block (:func:`write_uav_block`), in ``out_dir``::

    gcp_list.txt      ODM: first line the CRS (``EPSG:326zz`` UTM by default: ellipsoidal
                      heights), then ``x y z px py image name sigma_h_m=.. sigma_v_m=..`` per
                      GCP observation (measured; blockgraph.io.odm_gcp writer)
    check_list.txt    the check points in the same format, ``role=check`` (never for a solve)
    gps.csv           image,x,y,z,sigma_h_m,sigma_v_m (GPS centres; EPSG:4979 lon/lat/h by default)
    colmap/           COLMAP text model: TRUE poses and tie tracks in the local ENU frame
    truth.json        seed, spec, frame, cameras (true pose, centre), GPS noise and jumps,
                      true points and per-observation truth (tie tracks included)

Pixel coordinates are the internal convention (0-based, pixel centre) everywhere, also in
``gcp_list.txt``. Every number is written with ``repr`` (round-trips exactly); every file is
written atomically.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from blockgraph.errors import InvalidInputError
from blockgraph.frames.crs import GEODETIC_3D, transform_points
from blockgraph.frames.dem import GridDem
from blockgraph.graphs.observations import PointRole
from blockgraph.io import write_rpc_txt
from blockgraph.io.colmap import FrameModelParts, colmap_from_parts, write_colmap_text
from blockgraph.io.gps_csv import GpsTable, write_gps_csv
from blockgraph.io.odm_gcp import GcpList, write_odm_gcp_list
from blockgraph.io.outputs import to_jsonable
from blockgraph.io.tables import atomic_write_text, write_observations_csv, write_points_csv
from blockgraph.simulation.observations import SimulatedObservations, SimulatedPoints
from blockgraph.simulation.satellite import SatelliteBlock
from blockgraph.simulation.uav import UavBlock

__all__ = [
    "write_satellite_block",
    "write_uav_block",
    "write_dem_geotiff",
    "utm_crs_for",
    "to_jsonable",
]

logger = logging.getLogger(__name__)


def _r(v: float) -> str:
    return repr(float(v))


def _points_truth(points: SimulatedPoints) -> dict[str, Any]:
    return {
        "id": points.ids.tolist(),
        "role": points.roles.tolist(),
        "lon_deg": to_jsonable(points.lon_deg),
        "lat_deg": to_jsonable(points.lat_deg),
        "h_m": to_jsonable(points.h_m),
        "surveyed_lon_deg": to_jsonable(points.surveyed_lon_deg),
        "surveyed_lat_deg": to_jsonable(points.surveyed_lat_deg),
        "surveyed_h_m": to_jsonable(points.surveyed_h_m),
    }


def _obs_truth(
    obs: SimulatedObservations, image_names: tuple[str, ...], point_ids: list[str]
) -> dict[str, Any]:
    return {
        "image": [image_names[i] for i in obs.image_index.tolist()],
        "point": [point_ids[j] for j in obs.point_index.tolist()],
        "col_true_px": to_jsonable(obs.col_true_px),
        "row_true_px": to_jsonable(obs.row_true_px),
        "noise_col_px": to_jsonable(obs.noise_col_px),
        "noise_row_px": to_jsonable(obs.noise_row_px),
        "blunder_col_px": to_jsonable(obs.blunder_col_px),
        "blunder_row_px": to_jsonable(obs.blunder_row_px),
        "is_blunder": obs.is_blunder.tolist(),
    }


def _write_json(path: Path, data: dict[str, Any]) -> None:
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def _prepare(out_dir: str | Path) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if not out.is_dir():
        raise InvalidInputError(f"cannot write a block to {out}: not a directory")
    return out


def write_dem_geotiff(dem: GridDem, path: str | Path) -> Path:
    """Write a :class:`GridDem` as a float64 GeoTIFF in EPSG:4979 (ellipsoidal heights).

    Needs rasterio (the ``[raster]`` extra). The geotransform is the GDAL pixel-corner one of
    the DEM's node-centred grid, so :func:`blockgraph.io.read_dem` reads it back exactly and
    without a vertical-datum argument (a 3-D geographic CRS is ellipsoidal).
    """
    try:
        import rasterio
        from rasterio.transform import Affine
    except ImportError as exc:  # pragma: no cover - depends on the optional extra
        raise InvalidInputError(
            "writing a GeoTIFF DEM needs rasterio (pip install 'blockgraph[raster]')"
        ) from exc
    p = Path(path)
    h = dem.heights_m
    transform = Affine(
        dem.dlon_deg,
        0.0,
        dem.lon0_deg - 0.5 * dem.dlon_deg,
        0.0,
        dem.dlat_deg,
        dem.lat0_deg - 0.5 * dem.dlat_deg,
    )
    tmp = p.with_name(f".{p.name}.tmp")
    with rasterio.open(tmp, "w", driver="GTiff", height=h.shape[0], width=h.shape[1], count=1, dtype="float64",
                       crs="EPSG:4979", transform=transform, nodata=float("nan")) as ds:  # fmt: skip
        ds.write(h, 1)
    tmp.replace(p)
    return p


def write_satellite_block(block: SatelliteBlock, out_dir: str | Path, *, dem: bool = True) -> Path:
    """Write ``block`` to ``out_dir`` (created if needed); returns the directory.

    With ``dem`` (and rasterio installed) the true terrain is written as ``dem.tif`` (EPSG:4979,
    ellipsoidal heights) for ``--dem``; without rasterio it is skipped with a log message.
    """
    out = _prepare(out_dir)
    if dem:
        try:
            write_dem_geotiff(block.terrain.dem, out / "dem.tif")
        except InvalidInputError as exc:
            logger.info("dem.tif not written: %s", exc)
    for s in block.scenes:
        write_rpc_txt(s.rpc, out / f"{s.name}_RPC.TXT")
    names = block.image_names
    ids = block.points.ids.tolist()
    write_points_csv(out / "points.csv", block.points.delivered())
    write_observations_csv(out / "obs.csv", block.observations.delivered(names, ids))
    atomic_write_text(
        out / "strips.csv", "image,strip\n" + "".join(f"{s.name},{s.strip}\n" for s in block.scenes)
    )
    obs_truth = _obs_truth(block.observations, names, ids)
    obs_truth["rpc_bias_col_px"] = to_jsonable(block.rpc_bias_col_px)
    obs_truth["rpc_bias_row_px"] = to_jsonable(block.rpc_bias_row_px)
    scenes = []
    for s in block.scenes:
        corr = block.corrections[s.strip]
        scenes.append({
            "name": s.name, "strip": s.strip, "pass": s.pass_index, "view": s.view.value,
            "first_strip_row": s.first_strip_row, "n_cols": s.true_model.n_cols, "n_rows": s.true_model.n_rows,
            "bias_affine_col_px": to_jsonable(s.bias_affine_col_px), "bias_affine_row_px": to_jsonable(s.bias_affine_row_px),
            "bias_affine_residual_px": s.bias_affine_residual_px, "bias_mean_px": to_jsonable(s.bias_mean_px),
            "rpc_fit": {"fit_rms_px": s.fit.fit_rms_px, "fit_max_px": s.fit.fit_max_px,
                        "check_rms_px": s.fit.check_rms_px, "check_max_px": s.fit.check_max_px, "regularisation": s.fit.regularisation},
            "perturbation": to_jsonable(corr),
        })  # fmt: skip
    truth = {
        "kind": "satellite",
        "seed": block.seed,
        "spec": to_jsonable(block.spec),
        "conventions": {
            "pixels": "internal: 0-based, pixel centre, (col, row)",
            "heights": "ellipsoidal WGS84",
            "rpc_bias": "true projection - delivered RPC projection of the true ground point (px)",
            "bias_affine": "bias ~ c0 + c1*u + c2*v, u=(col-col0)/s, v=(row-row0)/s at the RPC projection; centre and half the larger side (blockgraph.factors.bias.BiasFrame.for_extent)",
        },
        "scenes": scenes,
        "points": _points_truth(block.points),
        "observations": obs_truth,
    }
    _write_json(out / "truth.json", truth)
    return out


def utm_crs_for(lon_deg: float, lat_deg: float) -> str:
    """The WGS84 UTM zone CRS (``EPSG:326zz`` north, ``EPSG:327zz`` south) containing a point."""
    zone = int(np.floor((lon_deg + 180.0) / 6.0)) % 60 + 1
    return f"EPSG:{32600 + zone if lat_deg >= 0 else 32700 + zone}"


def _gcp_list(block: UavBlock, role: PointRole, crs: str) -> GcpList:
    """The measured observations of the points of ``role`` as a :class:`GcpList` in ``crs``."""
    pts, obs = block.points, block.observations
    j_pts = np.flatnonzero(pts.mask(role))
    xyz = (
        transform_points(
            GEODETIC_3D,
            crs,
            np.column_stack(
                [pts.surveyed_lon_deg[j_pts], pts.surveyed_lat_deg[j_pts], pts.surveyed_h_m[j_pts]]
            ),
        )
        if j_pts.size
        else np.zeros((0, 3))
    )
    local = np.full(pts.size, -1)
    local[j_pts] = np.arange(j_pts.size)
    k = np.flatnonzero(local[obs.point_index] >= 0)
    names = block.image_names
    return GcpList(
        crs=crs, names=tuple(pts.ids[j_pts].tolist()), roles=tuple(role for _ in j_pts), xyz_map=xyz,
        sigma_h_m=pts.sigma_xy_m[j_pts], sigma_v_m=pts.sigma_h_m[j_pts], obs_point=local[obs.point_index[k]],
        obs_image=tuple(names[i] for i in obs.image_index[k].tolist()), obs_uv_px=np.column_stack([obs.col_px[k], obs.row_px[k]]),
    )  # fmt: skip


def _colmap_parts(block: UavBlock) -> FrameModelParts:
    """The TRUE cameras and the tie tracks (measured keypoints, true points) in the ENU frame."""
    pts, obs = block.points, block.observations
    j_tie = np.flatnonzero(pts.mask(PointRole.TIE))
    local = np.full(pts.size, -1)
    local[j_tie] = np.arange(j_tie.size)
    k = np.flatnonzero(local[obs.point_index] >= 0)
    return FrameModelParts(
        image_names=block.image_names, cameras=(block.intrinsics,), camera_index=np.zeros(len(block.cameras), np.int64),
        world_from_cam_rotation=np.array([c.world_from_cam_rotation for c in block.cameras]), centre=block.centres_enu,
        point_names=tuple(pts.ids[j_tie].tolist()), points_xyz=block.points_enu[j_tie],
        obs_image=obs.image_index[k], obs_point=local[obs.point_index[k]], obs_uv_px=np.column_stack([obs.col_px[k], obs.row_px[k]]),
    )  # fmt: skip


def write_uav_block(
    block: UavBlock,
    out_dir: str | Path,
    *,
    gcp_crs: str | None = None,
    gps_crs: str = GEODETIC_3D,
    colmap: bool = True,
) -> Path:
    """Write ``block`` to ``out_dir`` with the ``blockgraph.io`` writers.

    ``gcp_crs`` defaults to the UTM zone of the block centre (a horizontal-only CRS: heights
    are ellipsoidal); GCP sigmas go into the documented ``sigma_h_m=/sigma_v_m=`` extension and
    check points carry ``role=check``. With ``colmap`` a COLMAP text model ``colmap/`` holds the
    TRUE camera poses in the local ENU frame (``truth.json['frame']``) and the tie tracks with
    their measured keypoints and TRUE points — perturb it to make an initial model.
    """
    out = _prepare(out_dir)
    f = block.frame
    crs = utm_crs_for(f.lon0_deg, f.lat0_deg) if gcp_crs is None else gcp_crs
    write_odm_gcp_list(_gcp_list(block, PointRole.GCP, crs), out / "gcp_list.txt")
    write_odm_gcp_list(_gcp_list(block, PointRole.CHECK, crs), out / "check_list.txt")
    lon, lat, h = f.geodetic_from_enu(block.gps_enu)
    spec = block.spec
    n_img = len(block.cameras)
    gps = GpsTable(
        block.image_names, transform_points(GEODETIC_3D, gps_crs, np.column_stack([lon, lat, h])),
        np.full(n_img, spec.gps_sigma_h_m), np.full(n_img, spec.gps_sigma_v_m), gps_crs,
    )  # fmt: skip
    write_gps_csv(gps, out / "gps.csv")
    if colmap:
        write_colmap_text(colmap_from_parts(_colmap_parts(block)), out / "colmap")
    clon, clat, ch = f.geodetic_from_enu(block.centres_enu)
    truth = {
        "kind": "uav",
        "seed": block.seed,
        "spec": to_jsonable(spec),
        "gcp_crs": crs,
        "gps_crs": gps_crs,
        "conventions": {
            "pixels": "internal: 0-based, pixel centre, (col, row); gcp_list.txt uses the same (COLMAP files: +0.5)",
            "camera": "OpenCV axes (x right, y down, z forward); world = local ENU frame 'frame'; world_from_cam rotation",
            "heights": "ellipsoidal WGS84",
            "colmap": "colmap/ holds the TRUE poses and points in the ENU frame, tie tracks only",
        },
        "frame": {"lon0_deg": f.lon0_deg, "lat0_deg": f.lat0_deg, "h0_m": f.h0_m},
        "intrinsics": to_jsonable(block.intrinsics),
        "cameras": {
            "image": list(block.image_names),
            "centre_enu": to_jsonable(block.centres_enu),
            "world_from_cam_rotation": [
                to_jsonable(c.world_from_cam_rotation) for c in block.cameras
            ],
            "lon_deg": to_jsonable(clon),
            "lat_deg": to_jsonable(clat),
            "h_m": to_jsonable(ch),
            "gps_enu": to_jsonable(block.gps_enu),
            "gps_jump_enu": to_jsonable(block.gps_jump_enu),
            "gps_outlier": block.gps_outlier.tolist(),
        },  # fmt: skip
        "points": _points_truth(block.points),
        "observations": _obs_truth(
            block.observations, block.image_names, block.points.ids.tolist()
        ),
    }
    _write_json(out / "truth.json", truth)
    return out
