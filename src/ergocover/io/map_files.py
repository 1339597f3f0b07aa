"""Reading occupancy maps: ROS ``map_server`` YAML with a PGM or PNG image, and ``.npy`` grids.

A ROS map is a YAML file such as::

    image: office.pgm          # relative to the YAML file
    resolution: 0.05           # metres per pixel
    origin: [-10.0, -7.5, 0.0] # map-frame pose (x, y, yaw) of the lower-left pixel
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    mode: trinary              # optional: trinary (default), scale or raw

PGM images (binary ``P5`` and ASCII ``P2``, 8 or 16 bits) are read here without any image
library; PNG (and other formats) through Pillow. ``.npy`` grids are indexed ``[ix, iy]`` like
density grids: booleans (true = occupied), ROS occupancy integers (0-100, -1 unknown) or
probabilities in ``[0, 1]``. The pixels become cells exactly as ``map_server`` reads them
(:func:`ergocover.geometry.maps.ros_cells`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray

from ergocover.core.errors import ScenarioError
from ergocover.geometry.maps import FREE, OCCUPIED, UNKNOWN, OccupancyGrid, ros_cells
from ergocover.geometry.shapes import ShapeError

_DEFAULTS: dict[str, Any] = {
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
    "mode": "trinary",
}


def _pgm_tokens(data: bytes, count: int) -> tuple[list[bytes], int]:
    """The first ``count`` header tokens of a PNM file (comments skipped) and where they end."""
    tokens: list[bytes] = []
    i = 0
    while len(tokens) < count:
        while i < len(data) and data[i : i + 1].isspace():
            i += 1
        if i < len(data) and data[i : i + 1] == b"#":
            while i < len(data) and data[i : i + 1] not in (b"\n", b"\r"):
                i += 1
            continue
        start = i
        while i < len(data) and not data[i : i + 1].isspace() and data[i : i + 1] != b"#":
            i += 1
        if start == i:
            break
        tokens.append(data[start:i])
    return tokens, i


def read_pgm(path: str | Path) -> tuple[NDArray[np.int64], int]:
    """Pixels ``(H, W)`` (rows top to bottom) and the largest value of a PGM file.

    Parameters
    ----------
    path
        The ``.pgm`` file (binary ``P5`` or ASCII ``P2``, comments allowed).

    Returns
    -------
    tuple
        The pixels and the header's ``maxval``.

    Raises
    ------
    ScenarioError
        If the file is missing or not a well-formed ``P5``/``P2`` PGM.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as err:
        raise ScenarioError(f"map image {p} cannot be read ({err.strerror})") from None
    tokens, end = _pgm_tokens(data, 4)
    if len(tokens) < 4 or tokens[0] not in (b"P5", b"P2"):
        raise ScenarioError(f"map image {p} is not a PGM file (it must start with P5 or P2)")
    try:
        width, height, max_value = (int(t) for t in tokens[1:4])
    except ValueError:
        raise ScenarioError(f"map image {p} has a malformed PGM header") from None
    if width < 1 or height < 1 or not 0 < max_value < 65536:
        raise ScenarioError(f"map image {p}: bad PGM size {width}x{height} or maxval {max_value}")
    if tokens[0] == b"P5":
        dtype = np.dtype(">u2") if max_value > 255 else np.dtype("u1")
        body = data[end + 1 :]  # exactly one whitespace byte after maxval
        need = width * height * dtype.itemsize
        if len(body) < need:
            raise ScenarioError(
                f"map image {p} is truncated: {len(body)} bytes of pixels, {need} expected"
            )
        pixels = np.frombuffer(body[:need], dtype=dtype).reshape(height, width)
    else:
        values = data[end:].split()
        if len(values) < width * height:
            raise ScenarioError(f"map image {p} is truncated: {len(values)} ASCII pixels")
        pixels = np.array([int(v) for v in values[: width * height]]).reshape(height, width)
    return np.asarray(pixels, dtype=np.int64), max_value


def write_pgm(path: str | Path, pixels: ArrayLike, max_value: int = 255) -> Path:
    """Write pixels as a binary PGM (``P5``).

    Parameters
    ----------
    path
        The file to write.
    pixels
        ``(H, W)`` grey levels, rows top to bottom (clipped to ``[0, max_value]``).
    max_value
        The ``maxval``; above 255 the pixels take two bytes (big-endian).

    Returns
    -------
    pathlib.Path
        The path written.
    """
    px = np.asarray(pixels)
    if px.ndim != 2:
        raise ValueError(f"pixels must be 2-D, got shape {px.shape}")
    dtype = np.dtype(">u2") if max_value > 255 else np.dtype("u1")
    header = f"P5\n{px.shape[1]} {px.shape[0]}\n{max_value}\n".encode()
    p = Path(path)
    p.write_bytes(header + np.clip(px, 0, max_value).astype(dtype).tobytes())
    return p


def _read_image(path: Path) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, float]:
    """Grey pixels ``(H, W)``, alpha or ``None``, and the largest value."""
    if path.suffix.lower() == ".pgm":
        px, pgm_max = read_pgm(path)
        return px.astype(float), None, float(pgm_max)
    try:
        from PIL import Image

        with Image.open(path) as img:
            img.load()
            arr: NDArray[np.float64] = np.asarray(img, dtype=float)
            raw_dtype = np.asarray(img).dtype
            mode = img.mode
    except FileNotFoundError:
        raise ScenarioError(f"map image {path} does not exist") from None
    except Exception as err:
        raise ScenarioError(f"map image {path} cannot be read ({err})") from None
    max_value = 65535.0 if raw_dtype == np.uint16 or mode.startswith("I;16") else 255.0
    if raw_dtype == np.bool_:
        arr, max_value = arr * 255.0, 255.0
    alpha = None
    if arr.ndim == 3:
        if arr.shape[2] in (2, 4):
            alpha = arr[..., -1].astype(float)
            arr = arr[..., :-1]
        arr = arr.astype(float).mean(axis=2)
    return arr.astype(float), alpha, max_value


def grid_from_array(
    values: ArrayLike,
    resolution: float,
    origin: ArrayLike,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
) -> OccupancyGrid:
    """An occupancy grid from an ``[ix, iy]`` array (see the module docstring).

    Parameters
    ----------
    values
        Booleans (true = occupied), ROS occupancy integers (0-100, -1 unknown) or
        probabilities in ``[0, 1]`` (NaN unknown).
    resolution
        Cell size.
    origin
        Map-frame position of the lower-left corner.
    occupied_thresh, free_thresh
        Thresholds on the occupancy probability.

    Returns
    -------
    OccupancyGrid
        The cells (1 occupied, 0 free, -1 unknown).
    """
    v = np.asarray(values)
    if v.ndim != 2:
        raise ShapeError(f"a map grid must be 2-D, got {v.ndim} axes")
    cells = np.full(v.shape, UNKNOWN, dtype=np.int8)
    if v.dtype == bool:
        cells[:] = np.where(v, OCCUPIED, FREE)
    elif np.issubdtype(v.dtype, np.integer):
        known = (v >= 0) & (v <= 100)
        cells[known & (v >= occupied_thresh * 100)] = OCCUPIED
        cells[known & (v <= free_thresh * 100)] = FREE
    else:
        f = v.astype(float)
        if not np.all(np.isfinite(f) | np.isnan(f)):
            raise ShapeError("a map grid must not hold infinities")
        known = np.isfinite(f) & (f >= 0) & (f <= 1)
        cells[known & (f > occupied_thresh)] = OCCUPIED
        cells[known & (f < free_thresh)] = FREE
    return OccupancyGrid(cells, float(resolution), np.asarray(origin, dtype=float)[:2])


def _number(meta: dict[str, Any], key: str, where: Path) -> float:
    value = meta[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ScenarioError(f"map file {where}: '{key}' must be a number, got {value!r}")
    return float(value)


def load_map(
    path: str | Path,
    resolution: float | None = None,
    origin: ArrayLike | None = None,
) -> OccupancyGrid:
    """Load a ROS map YAML (PGM, PNG or ``.npy`` image) or a bare ``.npy`` grid.

    Parameters
    ----------
    path
        The ``.yaml`` file, or a ``.npy`` grid.
    resolution, origin
        For a bare ``.npy`` grid (a YAML file gives its own): the cell size and the map-frame
        position of the lower-left corner (default ``(0, 0)``).

    Returns
    -------
    OccupancyGrid
        Cells ``[ix, iy]`` with the map's resolution and origin.

    Raises
    ------
    ScenarioError
        Missing files or keys, bad values, a rotated origin (``yaw != 0``).
    """
    p = Path(path)
    if not p.exists():
        raise ScenarioError(f"map file {p} does not exist")
    try:
        if p.suffix.lower() == ".npy":
            if resolution is None:
                raise ScenarioError(
                    f"map grid {p}: a bare .npy grid needs map.resolution (metres per cell)"
                )
            return grid_from_array(
                np.load(p, allow_pickle=False), resolution, (0, 0) if origin is None else origin
            )
        try:
            meta = yaml.safe_load(p.read_text())
        except (OSError, yaml.YAMLError) as err:
            raise ScenarioError(f"map file {p} is not readable YAML ({err})") from None
        if not isinstance(meta, dict):
            raise ScenarioError(f"map file {p} must be a YAML mapping of map_server keys")
        missing = [k for k in ("image", "resolution", "origin") if k not in meta]
        if missing:
            raise ScenarioError(
                f"map file {p} lacks {', '.join(missing)}; a ROS map YAML needs image, "
                "resolution and origin"
            )
        unknown_keys = set(meta) - {"image", "resolution", "origin", *_DEFAULTS}
        if unknown_keys:
            raise ScenarioError(
                f"map file {p}: unknown keys {', '.join(sorted(unknown_keys))}; the map_server "
                "keys are image, resolution, origin, negate, occupied_thresh, free_thresh, mode"
            )
        meta = {**_DEFAULTS, **meta}
        res = _number(meta, "resolution", p)
        org = meta["origin"]
        if not isinstance(org, list) or len(org) not in (2, 3):
            raise ScenarioError(f"map file {p}: origin must be [x, y, yaw], got {org!r}")
        org_f = [_number({"origin": v}, "origin", p) for v in org]
        if len(org_f) == 3 and org_f[2] != 0.0:
            raise ScenarioError(
                f"map file {p}: origin yaw {org_f[2]:g} is not supported; rotate the image "
                "so that yaw is 0"
            )
        occ_t = _number(meta, "occupied_thresh", p)
        free_t = _number(meta, "free_thresh", p)
        image = p.parent / str(meta["image"])
        if not image.exists():
            raise ScenarioError(f"map file {p}: its image {image} does not exist")
        if image.suffix.lower() == ".npy":
            return grid_from_array(np.load(image, allow_pickle=False), res, org_f, occ_t, free_t)
        pixels, alpha, max_value = _read_image(image)
        negate = meta["negate"]
        if negate not in (0, 1, True, False):
            raise ScenarioError(f"map file {p}: negate must be 0 or 1, got {negate!r}")
        cells = ros_cells(pixels, bool(negate), occ_t, free_t, str(meta["mode"]), alpha, max_value)
        return OccupancyGrid(cells, res, np.asarray(org_f[:2]))
    except ShapeError as err:
        raise ScenarioError(f"map file {p}: {err}") from None


def write_map(
    path: str | Path, occupied: ArrayLike, resolution: float, origin: ArrayLike = (0.0, 0.0)
) -> Path:
    """Write an ``[ix, iy]`` grid as a ROS ``map_server`` map: ``path`` (YAML) and its PGM.

    Occupied cells are black (0), free ones white (254), as ``map_saver`` writes them; the
    YAML says ``negate: 0``, ``occupied_thresh: 0.65``, ``free_thresh: 0.196``, so
    :func:`load_map` (and ``map_server``) read the same grid back. Both files are written
    atomically.

    Parameters
    ----------
    path
        The ``.yaml`` file; the image is the same name with ``.pgm``.
    occupied
        ``(nx, ny)`` booleans, ``[ix, iy]`` with ``iy`` up.
    resolution
        Cell size (metres).
    origin
        Map-frame position of the lower-left corner.

    Returns
    -------
    pathlib.Path
        The YAML written.
    """
    occ = np.asarray(occupied, dtype=bool)
    if occ.ndim != 2:
        raise ValueError(f"a map grid must be 2-D, got shape {occ.shape}")
    yaml_path = Path(path)
    image = yaml_path.with_suffix(".pgm")
    pixels = np.where(occ.T[::-1], 0, 254)  # rows top (largest y) to bottom
    ox, oy = (float(v) for v in np.asarray(origin, dtype=float)[:2])
    text = (
        f"image: {image.name}\n"
        f"resolution: {float(resolution)!r}\n"
        f"origin: [{ox!r}, {oy!r}, 0.0]\n"
        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    _atomic(image, lambda tmp: write_pgm(tmp, pixels))
    _atomic(yaml_path, lambda tmp: tmp.write_text(text))
    return yaml_path


def _atomic(target: Path, write: Any) -> None:
    """``write(tmp)`` then rename ``tmp`` over ``target``."""
    tmp = target.with_name(f".{target.name}.tmp")
    try:
        write(tmp)
        os.replace(tmp, target)
    finally:
        if tmp.exists():
            tmp.unlink()
