"""``view.html``: a self-contained, interactive page of one run.

The page shows the domain (the ``x``-``y`` plane; 3-D runs are projected onto it) with the
target density and its scale, the obstacles (moving ones moving) with their keep-out margins,
shaped obstacles as their outlines and a map's blocked cells in grey, the agents' trails, the
agents (no larger than their pair keep-out, with a floor), and the area seen so far (in a 3-D
run, the share of each x-y column's free volume seen, so that the tint adds up to the coverage),
at the time chosen with a slider or played back; ``phi(t)`` and ``coverage(t)`` are drawn
beside it with a cursor linked to the slider (clicking a chart moves the slider). Layers can be
switched on and off. A partial run says so in red above everything. The data are embedded as
JSON and the script is inline: no server, no network.
"""

from __future__ import annotations

import json
import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ergocover.core.errors import OutputError
from ergocover.sim.coverage import CoverageGrid, coverage_curve, shape_blocker
from ergocover.sim.results import Result, atomic_write, load_result
from ergocover.viz import density, style
from ergocover.viz import shapes as viz_shapes
from ergocover.viz._svg import esc

VIEW_FILE = "view.html"
# At most this many frames are embedded (the run is subsampled evenly, the last kept).
MAX_FRAMES = 1000
# Cells per axis of the embedded coverage layer (2-D runs; 3-D runs use the coverage grid's).
COVERAGE_CELLS = 100
# A 3-D run's tint: the share of each x-y column seen, in steps of 1 / COLUMN_LEVELS.
COLUMN_LEVELS = 8


def _round(a: np.ndarray, digits: int = 5) -> Any:
    out = np.round(np.asarray(a, dtype=float), digits)
    return np.where(np.isfinite(out), out, np.nan).tolist()


def _clean(value: Any) -> Any:
    """JSON-safe: NaN and inf become ``None``."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, list):
        return [_clean(v) for v in value]
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    return value


def view_data(result: Result, sensor_radius: float = 0.05, title: str = "run") -> dict[str, Any]:
    """The JSON payload of :func:`build_view`.

    Parameters
    ----------
    result
        The run (3-D runs are shown in the x-y plane).
    sensor_radius
        Radius of the coverage footprint.
    title
        The page title.

    Returns
    -------
    dict
        Plain JSON values (no NaN): at most :data:`MAX_FRAMES` frames of times, positions and
        activity, the obstacles (keep-out radii included), the density (scaled to 0-255, with
        its maximum over its mean), ``phi`` and ``coverage`` at the frames, the coverage layer
        (``coverage_grid``: in 2-D the frame at which each cell is first seen, ``levels = 1``;
        in 3-D per x-y column the frames at which the share of its free volume seen reaches
        ``k / levels`` (:func:`column_levels`); ``free``, each cell's or column's free cells),
        the agents' pair keep-out, the length unit, the partial-run note (``""`` for a
        complete run) and the scalar figures of the summary.
    """
    t = np.asarray(result.t, dtype=float)
    x = np.asarray(result.positions, dtype=float)
    n = x.shape[-1]
    # the page draws the engine's box [0, L]: a result in a map's frame is shifted back
    lo = np.zeros(n) if result.origin is None else np.asarray(result.origin, float)[:n]
    x = x - lo
    domain = result.domain
    upper = (
        np.asarray(domain.upper, dtype=float)
        if domain is not None
        else np.nanmax(x.reshape(-1, n), axis=0)
    )
    radii = np.asarray(result.obstacle_radii, dtype=float)
    known = viz_shapes.circle_margins(result)  # also for a loaded run that mixes shapes
    margins = np.zeros(radii.size) if known is None else np.asarray(known, dtype=float)
    centers = np.asarray(result.obstacle_centers, dtype=float) - lo
    moving = bool(radii.size and not np.all(centers == centers[:1]))
    frames = np.unique(np.linspace(0, t.size - 1, min(t.size, MAX_FRAMES)).round().astype(int))
    world = viz_shapes.world(result)
    blocked = (
        None
        if world is None
        else shape_blocker(world.shapes, result.shape_offsets, shift=lo)  # shapes: map frame
    )
    share, volume = coverage_curve(
        t,
        x,
        upper,
        sensor_radius,
        centers[0][~_moving_mask(centers)] if radii.size else None,
        radii[~_moving_mask(centers)] if radii.size else None,
        blocked=blocked,
    )
    if n == 2:
        static = ~_moving_mask(centers) if radii.size else np.zeros(0, dtype=bool)
        grid = CoverageGrid(
            upper[:2],
            sensor_radius,
            COVERAGE_CELLS,
            centers[0][static][:, :2] if radii.size else None,
            radii[static] if radii.size else None,
            blocked,
        )
        grid.add(x[..., :2].reshape(-1, 2), np.repeat(t, x.shape[1]))
        first = grid.first_seen.reshape(COVERAGE_CELLS, COVERAGE_CELLS)
        # frame index at which each cell is first seen (-1: never)
        free = grid.free.reshape(COVERAGE_CELLS, COVERAGE_CELLS)
        first_frame: Any = np.where(
            np.isfinite(first) & free, np.searchsorted(t[frames], first, side="left"), -1
        ).astype(int)
        cells, levels, column_free = COVERAGE_CELLS, 1, free.astype(int)
    else:
        # the x-y projection of a volume: a column is tinted by the share of its free cells
        # seen, so the tint adds up to the coverage (seen once in projection is not seen)
        first_frame = column_levels(volume, t[frames], COLUMN_LEVELS)
        cells, levels = int(volume.shape[0]), COLUMN_LEVELS
        column_free = volume.free.reshape(volume.shape).sum(axis=2)
    dens = _density_payload(result)
    phi = np.asarray(result.phi, dtype=float)
    active = result.agent_active
    data = {
        "title": title,
        "upper": upper[:2].tolist(),
        "ndim": int(n),
        "t": _round(t[frames], 6),
        "positions": _round(x[frames][..., :2]),
        "active": None if active is None else np.asarray(active)[frames].astype(int).tolist(),
        "obstacles": {
            "radius": radii.tolist(),
            "keepout": (radii + margins).tolist(),
            "centers": _round(centers[frames][..., :2] if moving else centers[:1][..., :2]),
            "moving": moving,
        },
        "density": dens,
        "shapes": _shape_payload(world, result, frames, lo),
        "phi": _round(phi[frames], 9),
        "coverage": _round(share[frames], 6),
        "sensor_radius": float(sensor_radius),
        "coverage_grid": {
            "cells": cells,
            "levels": levels,
            "first_frame": first_frame.tolist(),
            "free": np.asarray(column_free, dtype=int).tolist(),
        },
        "agent_keepout": _keepout(result),
        "unit": style.length_unit(result),
        "partial": style.partial_note(result),
        "summary": {
            k: v
            for k, v in result.summary.to_dict().items()
            if isinstance(v, (int, float, str, bool))
        },
    }
    return dict(_clean(data))


def column_levels(grid: CoverageGrid, times: np.ndarray, levels: int) -> np.ndarray:
    """For each x-y column of a 3-D coverage grid, the frame at which the share of its free
    cells seen first reaches ``k / levels``, ``k = 1..levels``.

    Parameters
    ----------
    grid
        A 3-D :class:`~ergocover.sim.coverage.CoverageGrid` with the run stamped.
    times
        The frames' times (non-decreasing).
    levels
        Steps of the share.

    Returns
    -------
    numpy.ndarray
        ``(cells, cells, levels)`` frame indices; ``-1`` where that share is never reached (or
        the column has no free cell).
    """
    shape = grid.shape
    first = np.asarray(grid.first_seen, dtype=float).reshape(shape)
    free = grid.free.reshape(shape)
    never = np.iinfo(np.int64).max
    seen = np.isfinite(first) & free
    frame = np.where(seen, np.searchsorted(times, np.where(seen, first, 0.0), side="left"), never)
    ordered = np.sort(frame, axis=2)  # the free cells' frames first, in order
    n_free = free.sum(axis=2)
    out = np.full((*shape[:2], levels), -1, dtype=np.int64)
    for k in range(1, levels + 1):
        need = np.ceil(k * n_free / levels).astype(np.int64)  # cells seen for a share k/levels
        at = np.take_along_axis(ordered, np.clip(need - 1, 0, shape[2] - 1)[..., None], axis=2)
        at = at[..., 0]
        out[..., k - 1] = np.where((n_free > 0) & (at != never), at, -1)
    return out


def _density_payload(result: Result) -> dict[str, Any] | None:
    """The target density scaled to 0-255 of its maximum, and that maximum over its mean (the
    page's scale); a 2-D run's without the holes of the obstacles' starting positions, a 3-D
    run's summed over z. ``None`` without a density."""
    if result.density_grid is None:
        return None
    d = density.background_density(result) if result.ndim == 2 else None
    if d is None:
        d = np.asarray(result.density_grid, dtype=float)
        if d.ndim == 3:
            d = d.sum(axis=2)
    top = float(d.max()) if d.size else 0.0
    if not top > 0:
        return None
    mean = float(d.mean())
    return {
        "shape": list(d.shape),
        "values": np.round(255 * d / top).astype(int).tolist(),
        "max_over_mean": top / mean if mean > 0 else None,
        "uniform": bool(np.ptp(d) <= 1e-9 * top),
    }


def _keepout(result: Result) -> float:
    value = result.summary.get("agent_keepout")
    return float(value) if isinstance(value, (int, float)) and value > 0 else 0.0


def _shape_payload(
    world: Any, result: Result, frames: np.ndarray, lo: np.ndarray
) -> dict[str, Any] | None:
    """Outlines of the shaped obstacles (faces and keep-out curves, in the page's frame), their
    translations per frame, and a map's blocked cells; ``None`` without shapes."""
    if world is None:
        return None
    faces: list[Any] = []
    keepouts: list[Any] = []
    owner: list[int] = []  # the shape of each outline (for its translation)
    owner_keep: list[int] = []
    for k in range(len(world.shapes)):
        for line in world.outlines(k, None, False):
            faces.append(_round(np.asarray(line)[:, :2] - lo[:2]))
            owner.append(k)
        for line in world.outlines(k, None, True):
            keepouts.append(_round(np.asarray(line)[:, :2] - lo[:2]))
            owner_keep.append(k)
    offsets = result.shape_offsets
    grid = world.grid
    blocked = None
    if grid is not None:
        mask = grid.blocked("free" if viz_shapes.unknown_free(world) else "occupied")
        blocked = {
            "shape": list(mask.shape),
            "lower": _round(np.asarray(grid.origin)[:2] - lo[:2]),
            "upper": _round(np.asarray(grid.upper)[:2] - lo[:2]),
            "values": np.asarray(mask, dtype=int).tolist(),
        }
    return {
        "faces": faces,
        "face_shape": owner,
        "keepouts": keepouts,
        "keepout_shape": owner_keep,
        "offsets": None if offsets is None else _round(np.asarray(offsets)[frames][..., :2]),
        "blocked": blocked,
    }


def _moving_mask(centers: np.ndarray) -> np.ndarray:
    if centers.ndim != 3 or centers.shape[1] == 0:
        return np.zeros(centers.shape[1] if centers.ndim == 3 else 0, dtype=bool)
    return np.asarray(~np.all(centers == centers[:1], axis=(0, 2)))


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:16px;color:#222}
h1{font-size:20px;margin:0 0 6px} .meta{color:#666;font-size:13px;margin-bottom:8px}
.wrap{display:flex;gap:16px;flex-wrap:wrap;align-items:flex-start}
#domain{border:1px solid #999;background:#fff}
.controls{display:flex;gap:10px;align-items:center;margin:8px 0;flex-wrap:wrap;font-size:14px}
#time-slider{width:420px} .layers label{margin-right:10px;font-size:13px;user-select:none}
.charts svg{display:block;border:1px solid #ddd;margin-bottom:10px;background:#fff;cursor:crosshair}
svg text{font-size:11px;fill:#444} button{font-size:14px;padding:3px 12px}
.partial{background:#c00000;color:#fff;font-weight:700;padding:6px 10px;margin:0 0 10px;
border-radius:4px;font-size:15px}
#density-scale .bar{display:inline-block;width:90px;height:10px;margin:0 4px;vertical-align:-1px;
border:1px solid #999;background:linear-gradient(to right,rgb(255,255,255),rgb(178,214,255))}
"""


def _script() -> str:
    """The page's script (``assets/view.js``, inlined into the page)."""
    return (resources.files("ergocover.viz") / "assets" / "view.js").read_text(encoding="utf-8")


def build_view(result: Result, sensor_radius: float = 0.05, title: str = "run") -> str:
    """The HTML of the view of one run (see the module docstring).

    Parameters
    ----------
    result, sensor_radius, title
        As for :func:`view_data`.

    Returns
    -------
    str
        A self-contained HTML page.
    """
    data = view_data(result, sensor_radius, title)
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    s = data["summary"]
    shaped = data.get("shapes")
    n_faces = len({*shaped["face_shape"]}) if shaped else 0
    world = (f", {n_faces} shaped obstacles" if n_faces else "") + (
        ", an occupancy map" if shaped and shaped["blocked"] else ""
    )
    unit = f" {data['unit']}" if data["unit"] else ""
    lengths = result.require_domain().lengths if result.domain is not None else data["upper"]
    box = " x ".join(f"{float(v):g}" for v in lengths) + unit
    frame = (
        f" (map frame, lower corner ({', '.join(f'{float(v):g}' for v in result.origin)}))"
        if result.origin is not None
        else ""
    )
    meta = (
        f"{len(data['positions'][0])} agents, {len(data['obstacles']['radius'])} circular "
        f"obstacles{' (moving)' if data['obstacles']['moving'] else ''}{world}, "
        f"domain {box}{frame}, T = {data['t'][-1]:g} s, "
        f"sensor radius {sensor_radius:g}{unit}"
        + (f", phi(T) = {s['phi_final']:.3e}" if isinstance(s.get("phi_final"), float) else "")
        + (", 3-D run shown in the x-y plane" if data["ndim"] == 3 else "")
    )
    layers = "".join(
        f'<label><input type="checkbox" id="layer-{name}" checked> {label}</label>'
        for name, label in (
            ("density", "density"),
            ("obstacles", "obstacles"),
            ("trails", "trails"),
            ("agents", "agents"),
            ("coverage", "sensor coverage"),
        )
    )
    partial = (
        f"<div id='partial' class='partial' role='alert'>{esc(data['partial'])}: the figures "
        "and charts end where the run stopped</div>"
        if data["partial"]
        else ""
    )
    seen = (
        "green tint: share of each x-y column's free volume seen so far (darker: more, in "
        f"steps of 1/{data['coverage_grid']['levels']})"
        if data["ndim"] == 3
        else "green tint: area seen so far"
    )
    dens = data["density"]
    if dens is None:
        density_key = "no target density recorded; "
    elif dens["uniform"]:
        density_key = "target density: uniform (not drawn); "
    else:
        density_key = (
            "<span id='density-scale'>target density (1 = its mean) "
            "<span class='scale'>0</span><span class='bar'></span>"
            f"<span class='scale'>{dens['max_over_mean']:.3g}</span></span>; "
        )
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>ergocover view: {esc(title)}{' (PARTIAL RUN)' if partial else ''}</title>"
        f"<style>{_CSS}</style></head><body>{partial}"
        f"<h1>{esc(title)}</h1><div class='meta'>{esc(meta)}</div>"
        "<div class='controls'><button id='play' type='button'>Play</button>"
        "<input id='time-slider' type='range' min='0' max='0' step='1' value='0' "
        "aria-label='time'>"
        "<label>speed <select id='speed'><option value='0.5'>0.5x</option>"
        "<option value='1' selected>1x</option><option value='2'>2x</option>"
        "<option value='4'>4x</option></select></label>"
        "<span id='time-readout'></span></div>"
        f"<div class='controls layers' id='layers'>{layers}</div>"
        "<div class='wrap'><div><canvas id='domain' width='560' height='560'></canvas>"
        f"<div class='meta' id='key' style='max-width:560px'>{density_key}{esc(seen)} "
        f"(sensor radius {sensor_radius:g}{esc(unit)}, circles around the agents); grey: "
        "obstacles, dashed: their keep-out margins; lines: trails; disks: the agents"
        + (
            f" (at most their keep-out {data['agent_keepout']:g}{esc(unit)} across, at least 3 px)"
            if data["agent_keepout"] > 0
            else ""
        )
        + "</div></div>"
        "<div class='charts'><svg id='chart-phi' width='440' height='250'></svg>"
        "<svg id='chart-coverage' width='440' height='250'></svg></div></div>"
        f"<script type='application/json' id='run-data'>{payload}</script>"
        f"<script>{_script()}</script></body></html>"
    )


def _scenario_radius(result: Result) -> float:
    """The run scenario's ``sensor.radius`` (0.05 if it has none)."""
    try:
        data = yaml.safe_load(result.scenario_yaml) if result.scenario_yaml else None
    except yaml.YAMLError:
        data = None
    sensor = data.get("sensor") if isinstance(data, dict) else None
    radius = sensor.get("radius") if isinstance(sensor, dict) else None
    return float(radius) if isinstance(radius, (int, float)) else 0.05


def find_run(folder: Path, run: str | None = None) -> Path:
    """The result folder to view: ``folder`` itself, or a run of a sweep folder.

    Parameters
    ----------
    folder
        A run folder (with ``result.npz``) or a sweep folder run with ``--keep-results``.
    run
        In a sweep folder: a run id or a row index (default: the first run with a result).

    Returns
    -------
    Path
        The folder with the ``result.npz`` to view.

    Raises
    ------
    OutputError
        If there is no such run, or no result to view.
    """
    folder = Path(folder)
    if (folder / "result.npz").exists() and run is None:
        return folder
    runs = folder / "runs"
    if not runs.is_dir():
        raise OutputError(
            f"{folder}: no result.npz here and no runs/ folder; view a run folder "
            "(`ergocover run --out DIR`) or a sweep run with `--keep-results`"
        )
    if run is None:
        found = sorted(p for p in runs.iterdir() if (p / "result.npz").exists())
        if not found:
            raise OutputError(f"{runs}: no run results here")
        from ergocover.io.study import read_rows

        order = {r["run_id"]: r["index"] for r in read_rows(folder)}
        return min(found, key=lambda p: (order.get(p.name, 1 << 60), p.name))
    if (runs / run / "result.npz").exists():
        return runs / run
    if run.isdigit():
        from ergocover.io.study import read_rows

        for r in read_rows(folder):
            if r.get("index") == int(run) and (runs / str(r["run_id"]) / "result.npz").exists():
                return runs / str(r["run_id"])
    raise OutputError(f"{folder}: no kept result for run {run!r} (a run id or a row index)")


def write_view(
    folder: Path,
    out: Path | None = None,
    sensor_radius: float | None = None,
    run: str | None = None,
) -> Path:
    """Write ``view.html`` for a run folder (or a run of a sweep folder), atomically.

    Parameters
    ----------
    folder, run
        As for :func:`find_run`.
    out
        The file to write; default ``view.html`` in the run's folder.
    sensor_radius
        Coverage footprint; default the summary's ``sensor_radius``, else the scenario's
        ``sensor.radius``, else 0.05.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OutputError
        If the run cannot be found or loaded, or the file cannot be written.
    """
    src = find_run(Path(folder), run)
    result = load_result(src, require_summary=True)
    radius = sensor_radius
    if radius is None:
        value = result.summary.get("sensor_radius")
        radius = float(value) if isinstance(value, (int, float)) else _scenario_radius(result)
    title = str(result.summary.scenario or src.name)
    method = result.summary.get("method")
    if isinstance(method, str):
        title = f"{title} ({method})"
    text = build_view(result, radius, title).encode()
    target = Path(out) if out is not None else src / VIEW_FILE

    def writer(fh: Any) -> None:
        fh.write(text)

    try:
        atomic_write(target, writer)
    except OSError as err:
        raise OutputError(f"{target}: cannot write the view ({err})") from None
    return target
