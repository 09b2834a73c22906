"""Writers: GDAL ``_RPC.TXT`` and DigitalGlobe ``.RPB``, exact and atomic.

Both formats use the internal pixel convention (0-based, pixel centre), so coefficients and
offsets are written unchanged. Numbers are written so that they read back bit-for-bit:
``repr`` (the shortest string that round-trips, at most 17 significant digits) in the text
file and ``%+.16e`` (17 significant digits) in the RPB. A file is written to a temporary file
in the same directory, flushed and fsync'ed, then moved into place with :func:`os.replace`, so
readers never see a half-written file.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from blockgraph.errors import InvalidInputError
from blockgraph.io.tables import FILE_MODE
from blockgraph.sensors.rpc.model import RpcModel

__all__ = ["write_rpc_txt", "write_rpb", "atomic_write_text"]


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temp file in the same directory + ``os.replace``)."""
    p = Path(path)
    if not p.parent.is_dir():
        raise InvalidInputError(f"cannot write {p}: directory {p.parent} does not exist")
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        # mkstemp creates 0600: the adjusted RPCs are the main product, read by GDAL services
        # running as other users (before: 0600, every other output 0644)
        os.chmod(tmp, FILE_MODE)
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _r(v: float) -> str:
    return repr(float(v))


def _scalars(model: RpcModel) -> list[tuple[str, float]]:
    return [
        ("LINE_OFF", model.row_off), ("SAMP_OFF", model.col_off), ("LAT_OFF", model.lat_off),
        ("LONG_OFF", model.lon_off), ("HEIGHT_OFF", model.h_off),
        ("LINE_SCALE", model.row_scale), ("SAMP_SCALE", model.col_scale), ("LAT_SCALE", model.lat_scale),
        ("LONG_SCALE", model.lon_scale), ("HEIGHT_SCALE", model.h_scale),
    ]  # fmt: skip


def _coeffs(model: RpcModel) -> list[tuple[str, np.ndarray]]:
    return [
        ("LINE_NUM_COEFF", model.row_num), ("LINE_DEN_COEFF", model.row_den),
        ("SAMP_NUM_COEFF", model.col_num), ("SAMP_DEN_COEFF", model.col_den),
    ]  # fmt: skip


def write_rpc_txt(model: RpcModel, path: str | Path, *, include_inverse: bool = True) -> Path:
    """Write ``model`` as a GDAL ``KEY: value`` RPC text file (``<image>_RPC.TXT``).

    Keys as GDAL writes them (``ERR_BIAS``/``ERR_RAND`` when known, offsets, scales,
    ``LINE_NUM_COEFF_1`` … ``SAMP_DEN_COEFF_20``). With ``include_inverse`` an image→ground RFM
    is added as ``LON_NUM_COEFF_n`` … ``LAT_DEN_COEFF_n`` (rpcm's "extended IKONOS" keys; GDAL
    ignores them). Returns the path written.
    """
    lines = []
    if model.err_bias_m is not None:
        lines.append(f"ERR_BIAS: {_r(model.err_bias_m)}")
    if model.err_rand_m is not None:
        lines.append(f"ERR_RAND: {_r(model.err_rand_m)}")
    lines += [f"{k}: {_r(v)}" for k, v in _scalars(model)]
    blocks = _coeffs(model)
    if include_inverse and model.inverse is not None:
        inv = model.inverse
        blocks += [
            ("LON_NUM_COEFF", inv.lon_num),
            ("LON_DEN_COEFF", inv.lon_den),
            ("LAT_NUM_COEFF", inv.lat_num),
            ("LAT_DEN_COEFF", inv.lat_den),
        ]
    for key, arr in blocks:
        lines += [f"{key}_{i + 1}: {_r(c)}" for i, c in enumerate(arr)]
    return atomic_write_text(path, "\n".join(lines) + "\n")


def _q(text: str) -> str:
    if '"' in text or "\n" in text or ";" in text:
        raise InvalidInputError(
            f"RPB identifiers must not contain quotes, ';' or newlines, got {text!r}"
        )
    return f'"{text}"'


def write_rpb(
    model: RpcModel, path: str | Path, *, sat_id: str = "XXXX", band_id: str = "P"
) -> Path:
    """Write ``model`` as a DigitalGlobe ``.RPB`` file (``SpecId = "RPC00B"``).

    The RPB has no place for an image→ground RFM; ``model.inverse`` is not written.
    ``errBias``/``errRand`` are written when known. Returns the path written.
    """
    e = "{:+.16e}".format
    names = {
        "LINE_OFF": "lineOffset", "SAMP_OFF": "sampOffset", "LAT_OFF": "latOffset",
        "LONG_OFF": "longOffset", "HEIGHT_OFF": "heightOffset", "LINE_SCALE": "lineScale",
        "SAMP_SCALE": "sampScale", "LAT_SCALE": "latScale", "LONG_SCALE": "longScale",
        "HEIGHT_SCALE": "heightScale", "LINE_NUM_COEFF": "lineNumCoef", "LINE_DEN_COEFF": "lineDenCoef",
        "SAMP_NUM_COEFF": "sampNumCoef", "SAMP_DEN_COEFF": "sampDenCoef",
    }  # fmt: skip
    out = [
        f"satId = {_q(sat_id)};",
        f"bandId = {_q(band_id)};",
        'SpecId = "RPC00B";',
        "BEGIN_GROUP = IMAGE",
    ]
    if model.err_bias_m is not None:
        out.append(f"\terrBias = {e(model.err_bias_m)};")
    if model.err_rand_m is not None:
        out.append(f"\terrRand = {e(model.err_rand_m)};")
    out += [f"\t{names[k]} = {e(v)};" for k, v in _scalars(model)]
    for k, arr in _coeffs(model):
        body = ",\n".join(f"\t\t\t{e(c)}" for c in arr)
        out.append(f"\t{names[k]} = (\n{body});")
    out += ["END_GROUP = IMAGE", "END;"]
    return atomic_write_text(path, "\n".join(out) + "\n")
