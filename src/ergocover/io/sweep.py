"""Sweep files: a base scenario, axes to vary, a random-world generator, expanded into runs.

A sweep file (YAML) names a base scenario and what to vary::

    name: my-study
    base: paper-fig3            # built-in scenario name, or a path relative to this file
    set:                        # fixed overrides of every run (dotted scenario paths)
      simulation.duration: 5
    sensor: {radius: 0.05}      # footprint of the coverage metric (and of lawnmower lanes)
    metrics: {phi_times: [1, 5]}
    world:                      # optional: random worlds, each with its own seed
      seed: 0
      count: 100                # worlds 0..99, an implicit outermost axis
      obstacles: {count: [2, 6], radius: [0.04, 0.12]}
    axes:                       # every combination of these values (mode: grid)
      method: [ergodic, hedac, mezic2011, lawnmower, random-walk]
      agents.count: [4, 8]
      agents.u_max: {from: 1, to: 5, step: 2}        # 1, 3, 5
      simulation.seed: {from: 0, to: 4}              # seeds 0..4
      avoidance.bump: [linear_b, cubic]
      world.obstacles.count: [2, 8]                  # a generator parameter
      methods.hedac.beta: {uniform: [0.005, 0.05], count: 3}   # random draws (seeded)
    methods:                    # options of the peer methods
      hedac: {solve_every: 1}

An axis is a list of values, a range ``{from, to, step}`` (inclusive; ``step`` 1 by default) or
``{from, to, num}`` (evenly spaced), or random draws ``{uniform: [lo, hi], count}``,
``{integers: [lo, hi], count}`` (inclusive) or ``{choice: [...], count}``, drawn from a
generator seeded with the sweep's ``seed`` and the axis name (so adding an axis does not change
the draws of the others). Its path says what it varies: ``method``, ``sensor.radius``,
``world.<generator field>``, ``methods.<method>.<option>``, and anything else is a scenario
field as for ``ergocover run --set``. With ``mode: zip`` the axes (all of the same length) are
walked together instead of crossed.

:func:`expand` turns a sweep into :class:`RunSpec` points: plain, picklable descriptions of
one run each, with a ``run_id`` that hashes everything the run depends on (so a resumed sweep
recognises finished runs, and a changed sweep reruns what changed).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ergocover.core.errors import ScenarioError
from ergocover.io.loading import (
    apply_overrides,
    builtin_names,
    load_scenario_dict,
    read_yaml,
    scenario_from_dict,
)
from ergocover.io.methods import METHODS

# Ranges longer than this are refused (a typo in `step` would otherwise expand forever).
MAX_AXIS_VALUES = 100_000
MAX_POINTS = 10_000_000


class SweepError(ScenarioError):
    """A sweep file is invalid; the message names the field and the fix."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class SensorSpec(_Model):
    """The sensor footprint of the coverage metric."""

    radius: float = Field(0.05, gt=0.0, description="a point is seen within this distance")


class MetricsSpec(_Model):
    """What every run reports besides the defaults."""

    phi_times: list[Annotated[float, Field(ge=0.0)]] = Field(
        default_factory=list, description="times of phi_at_<t>, within every run's duration"
    )
    coverage_resolution: int | None = Field(
        None, ge=8, le=4096, description="cells per axis of the coverage grid"
    )
    curve_points: int = Field(101, ge=2, le=10_000, description="samples of phi(t), coverage(t)")


class WorldObstaclesSpec(_Model):
    """Random circular obstacles: count and radius fixed, or ``[lo, hi]`` drawn per world."""

    count: int | list[int] = 4
    radius: float | list[float] = 0.08
    margin: float = Field(0.01, ge=0.0)
    band: float = Field(0.05, gt=0.0)

    @model_validator(mode="after")
    def _ranges(self) -> WorldObstaclesSpec:
        for name in ("count", "radius"):
            v = getattr(self, name)
            lo_hi = v if isinstance(v, list) else [v, v]
            if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
                raise ValueError(f"{name} must be a number or [low, high] with low <= high")
            if min(lo_hi) < 0 or (name == "radius" and min(lo_hi) <= 0):
                raise ValueError(f"{name} must be positive")
        return self


class WorldSpec(_Model):
    """The random-world generator: non-overlapping circles and agent starts in free space
    (``kind: circles``), or floor plans (``kind: floor-plan``, the parameters of
    :class:`~ergocover.io.schema.FloorPlanSpec` under ``plan``; each world's plan has its own
    seed, and the agents start at random free places, drawn from ``simulation.seed``)."""

    kind: Literal["circles", "floor-plan"] = "circles"
    seed: int = Field(0, ge=0)
    count: int = Field(1, ge=1, le=1_000_000, description="number of worlds")
    plan: dict[str, Any] = Field(default_factory=dict, description="floor-plan parameters")
    obstacles: WorldObstaclesSpec = Field(default_factory=WorldObstaclesSpec)
    gap: float = Field(0.02, ge=0.0, description="between keep-out balls")
    wall_gap: float = Field(0.0, ge=0.0, description="between keep-out balls and walls")
    agent_clearance: float = Field(0.02, ge=0.0, description="of agent starts from keep-out")
    agent_spacing: float = Field(0.05, ge=0.0, description="between agent starts")

    @model_validator(mode="after")
    def _plan_for_plans(self) -> WorldSpec:
        if self.plan and self.kind != "floor-plan":
            raise ValueError("world.plan gives floor-plan parameters; set world.kind: floor-plan")
        return self


class SweepSpec(_Model):
    """A sweep file (see the module docstring)."""

    name: str = "sweep"
    description: str = ""
    base: str = "paper-fig3"
    set: dict[str, Any] = Field(default_factory=dict)
    sensor: SensorSpec | None = None
    metrics: MetricsSpec = Field(default_factory=MetricsSpec)
    world: WorldSpec | None = None
    axes: dict[str, Any] = Field(default_factory=dict)
    mode: Literal["grid", "zip"] = "grid"
    seed: int = Field(0, ge=0, description="seed of the random draws of the axes")
    methods: dict[str, dict[str, Any]] = Field(default_factory=dict)
    method: str | None = Field(
        None, description="the method when no axis varies it (default: the base scenario's)"
    )


@dataclass(frozen=True)
class RunSpec:
    """One point of a sweep: everything a worker needs to run it (plain, picklable values).

    Parameters
    ----------
    index
        Position in the expansion order.
    run_id
        Hash of everything the run depends on (scenario, method, options, metrics).
    params
        The varied values by axis path, plus ``world`` and ``world_seed`` for random worlds.
    scenario
        The complete scenario dictionary of the run.
    method
        One of :data:`METHODS`.
    method_options
        Keyword options of the method's controller.
    sensor_radius
        Footprint radius of the coverage metric.
    phi_times, coverage_resolution, curve_points
        As :class:`MetricsSpec`.
    """

    index: int
    run_id: str
    params: dict[str, Any]
    scenario: dict[str, Any]
    method: str
    method_options: dict[str, Any] = field(default_factory=dict)
    sensor_radius: float = 0.05
    phi_times: tuple[float, ...] = ()
    coverage_resolution: int | None = None
    curve_points: int = 101


# ---------------------------------------------------------------------------- loading
def builtin_sweep_dir() -> Path:
    """Folder of the built-in sweep files.

    Returns
    -------
    Path
        ``ergocover/io/builtin/sweeps`` of the installed package.
    """
    return Path(str(resources.files("ergocover.io") / "builtin" / "sweeps"))


def builtin_sweep_names() -> list[str]:
    """Names of the built-in sweeps.

    Returns
    -------
    list of str
        The file stems, sorted.
    """
    return sorted(p.stem for p in builtin_sweep_dir().glob("*.yaml"))


def _format_error(err: ValidationError, source: str) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"] if not str(p).startswith("function-after"))
        lines.append(f"{loc or '(top level)'}: {e['msg']}")
    return f"{source}: invalid sweep\n  - " + "\n  - ".join(lines)


def sweep_from_dict(data: Any, source: str = "sweep") -> SweepSpec:
    """Validate a sweep dictionary.

    Parameters
    ----------
    data
        The parsed YAML.
    source
        Names the sweep in messages (file or built-in name).

    Returns
    -------
    SweepSpec
        The validated sweep.

    Raises
    ------
    SweepError
        Listing every problem: not a mapping, invalid fields, unknown methods.
    """
    if not isinstance(data, Mapping):
        raise SweepError(
            f"{source}: a sweep must be a mapping (base, axes, ...), got {type(data).__name__}"
        )
    try:
        spec = SweepSpec.model_validate(dict(data))
    except ValidationError as err:
        raise SweepError(_format_error(err, source)) from None
    for name in [spec.method or "ergodic", *spec.methods]:
        if name not in METHODS:
            raise SweepError(
                f"{source}: unknown method {name!r}; choose one of {', '.join(METHODS)}"
            )
    return spec


def load_sweep(name_or_path: str | Path) -> tuple[SweepSpec, Path | None]:
    """A built-in sweep or a sweep file, validated.

    Parameters
    ----------
    name_or_path
        A built-in sweep's name or a YAML path.

    Returns
    -------
    (SweepSpec, Path or None)
        The sweep and the folder its relative paths are relative to (for a built-in, the
        built-in sweeps' folder).

    Raises
    ------
    SweepError
        If it is neither a built-in nor an existing file, or invalid.

    Notes
    -----
    A file without a ``name`` is named after the file (``a.yaml``: ``a``).
    """
    text = str(name_or_path)
    if text in builtin_sweep_names():
        path = builtin_sweep_dir() / f"{text}.yaml"
        # a built-in's base is a built-in scenario, or a file beside it (sweeps/bases/)
        return sweep_from_dict(read_yaml(path), text), builtin_sweep_dir()
    path = Path(text)
    if not path.exists():
        raise SweepError(
            f"{path}: no such file, and not a built-in sweep "
            f"(built-ins: {', '.join(builtin_sweep_names())})"
        )
    data = read_yaml(path)
    if isinstance(data, dict) and "name" not in data:
        # named after its file, as scenario files are: the default folder and titles say which
        data = {**data, "name": path.stem}
    return sweep_from_dict(data, str(path)), path.parent


# ---------------------------------------------------------------------------- axes
def _axis_rng(seed: int, name: str) -> np.random.Generator:
    tag = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")
    return np.random.default_rng([seed, tag])


def _plain(v: Any) -> Any:
    """numpy scalars to Python numbers (tables and hashes see plain values)."""
    if isinstance(v, np.generic):
        return v.item()
    return v


def _check_cap(where: str, count: int, fix: str) -> None:
    """Refuse an axis of more than :data:`MAX_AXIS_VALUES` values before making them."""
    if count > MAX_AXIS_VALUES:
        raise SweepError(
            f"{where}: {count} values, above the cap of {MAX_AXIS_VALUES} values per axis; "
            f"use {fix}, or split the sweep"
        )


def axis_values(name: str, spec: Any, seed: int = 0) -> list[Any]:
    """The values of one axis (see the module docstring for the forms).

    Parameters
    ----------
    name
        The axis path (seeds random draws together with ``seed``, and names it in messages).
    spec
        The axis: a list, a range mapping, a random-draw mapping, or a single value.
    seed
        The sweep's seed.

    Returns
    -------
    list
        The values, as plain Python numbers or objects; a single value gives a list of one.

    Raises
    ------
    SweepError
        If the form is unknown or its numbers make no sense.
    """
    where = f"axes.{name}"
    if isinstance(spec, list):
        if not spec:
            raise SweepError(f"{where}: the list of values is empty")
        return [_plain(v) for v in spec]
    if not isinstance(spec, Mapping):
        return [spec]
    keys = set(spec)
    draws = keys & {"uniform", "integers", "choice"}
    if draws:
        if len(draws) > 1 or not keys <= draws | {"count"}:
            raise SweepError(
                f"{where}: random draws take one of uniform/integers/choice and count, got "
                f"{sorted(keys)}"
            )
        count = spec.get("count")
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise SweepError(f"{where}: count must be an integer >= 1, got {count!r}")
        # before the draws: 10**9 of them were 24 GB before a word
        _check_cap(where, count, "a smaller count")
        rng = _axis_rng(seed, name)
        kind = draws.pop()
        arg = spec[kind]
        if kind == "choice":
            if not isinstance(arg, list) or not arg:
                raise SweepError(f"{where}: choice needs a non-empty list")
            return [_plain(arg[int(i)]) for i in rng.integers(0, len(arg), size=count)]
        if not (isinstance(arg, list) and len(arg) == 2 and arg[0] <= arg[1]):
            raise SweepError(f"{where}: {kind} needs [low, high] with low <= high, got {arg!r}")
        if kind == "uniform":
            return [float(v) for v in rng.uniform(float(arg[0]), float(arg[1]), size=count)]
        return [int(v) for v in rng.integers(int(arg[0]), int(arg[1]) + 1, size=count)]
    if "from" in keys or "to" in keys:
        if not keys <= {"from", "to", "step", "num"} or not {"from", "to"} <= keys:
            raise SweepError(
                f"{where}: a range is {{from, to, step}} or {{from, to, num}}, got {sorted(keys)}"
            )
        lo, hi = spec["from"], spec["to"]
        if "num" in spec:
            num = spec["num"]
            if "step" in spec or not isinstance(num, int) or isinstance(num, bool) or num < 1:
                raise SweepError(f"{where}: num must be an integer >= 1 (and no step)")
            _check_cap(where, num, "a smaller num")
            return [float(v) for v in np.linspace(float(lo), float(hi), num)]
        step = spec.get("step", 1)
        if not step or (hi - lo) / step < 0:
            raise SweepError(f"{where}: step {step!r} does not lead from {lo} to {hi}")
        count = int(np.floor((hi - lo) / step + 1e-9)) + 1
        _check_cap(where, count, "a larger step")
        ints = all(isinstance(v, int) and not isinstance(v, bool) for v in (lo, hi, step))
        values = [lo + i * step for i in range(count)]
        return [int(v) for v in values] if ints else [float(v) for v in values]
    raise SweepError(
        f"{where}: unknown axis form {sorted(keys)}; use a list, {{from, to, step}}, "
        "{from, to, num} or random draws {uniform|integers|choice, count}"
    )


# ---------------------------------------------------------------------------- worlds
def _draw(rng: np.random.Generator, v: float | list[float], integer: bool) -> float:
    if not isinstance(v, list):
        return v
    if integer:
        return int(rng.integers(int(v[0]), int(v[1]) + 1))
    return float(rng.uniform(v[0], v[1]))


def random_world(
    world: WorldSpec, index: int, lengths: list[float], n_agents: int
) -> tuple[list[dict[str, Any]], list[list[float]], int]:
    """Obstacles and agent starts of world ``index``, from a generator seeded ``(seed, index)``.

    Circles are placed by rejection: a centre is uniform in the box shrunk by the keep-out
    radius and ``wall_gap``, and is kept if its keep-out ball is at least ``gap`` away from
    every keep-out ball placed before. Agents start uniform in the box, at least
    ``agent_clearance`` outside every keep-out ball and ``agent_spacing`` from each other.

    Parameters
    ----------
    world
        The generator's settings.
    index
        The world's number (seeds its generator with ``world.seed``).
    lengths
        Side lengths of the domain.
    n_agents
        Agent starts to place.

    Returns
    -------
    (list, list, int)
        Obstacle dictionaries (scenario form), agent positions, and the world's seed tag.

    Raises
    ------
    SweepError
        If the obstacles or the agents do not fit after many tries.
    """
    rng = np.random.default_rng([world.seed, index])
    upper = np.asarray(lengths, dtype=float)
    spec = world.obstacles
    count = int(_draw(rng, spec.count, integer=True))  # type: ignore[arg-type]
    centers: list[np.ndarray] = []
    keep: list[float] = []
    obstacles: list[dict[str, Any]] = []
    tries = 0
    while len(obstacles) < count:
        tries += 1
        if tries > 20_000:
            raise SweepError(
                f"world {index} (seed {world.seed}): could not place {count} obstacles without "
                f"overlap after 20000 tries; use fewer or smaller obstacles (world.obstacles) "
                "or a smaller world.gap"
            )
        r = float(_draw(rng, spec.radius, integer=False))
        k = r + spec.margin
        lo = np.full(upper.size, k + world.wall_gap)
        hi = upper - lo
        if np.any(hi < lo):
            continue
        c = rng.uniform(lo, hi)
        if any(np.linalg.norm(c - c2) < k + k2 + world.gap for c2, k2 in zip(centers, keep)):
            continue
        centers.append(c)
        keep.append(k)
        obstacles.append(
            {
                "center": [float(v) for v in c],
                "radius": r,
                "margin": spec.margin,
                "band": spec.band,
            }
        )
    agents: list[np.ndarray] = []
    tries = 0
    while len(agents) < n_agents:
        tries += 1
        if tries > 100_000:
            raise SweepError(
                f"world {index}: could not place {n_agents} agent starts in the free space; "
                "use fewer agents or obstacles, or a smaller world.agent_spacing"
            )
        p = rng.uniform(0.0, 1.0, size=upper.size) * upper
        if any(np.linalg.norm(p - c) < k + world.agent_clearance for c, k in zip(centers, keep)):
            continue
        if any(np.linalg.norm(p - q) < world.agent_spacing for q in agents):
            continue
        agents.append(p)
    return obstacles, [[float(v) for v in a] for a in agents], int(world.seed)


# ---------------------------------------------------------------------------- expansion
def _set_path(data: dict[str, Any], path: str, value: Any, where: str = "") -> dict[str, Any]:
    """A copy of ``data`` with the dotted ``path`` set to ``value`` (list items by index)."""
    # YAML round-trips every plain value exactly (floats by repr), as --set reads it
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 30).strip()
    try:
        return apply_overrides(data, [f"{path}={text}"])
    except ScenarioError as err:
        raise SweepError(f"{where}{str(err).removeprefix('--set ')}") from None


def run_id_of(payload: Mapping[str, Any]) -> str:
    """The run id: 16 hex digits of the SHA-256 of the canonical JSON of ``payload``.

    Parameters
    ----------
    payload
        Everything the run depends on (keys sorted; non-JSON values by ``str``).

    Returns
    -------
    str
        The id.
    """
    text = json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _base_dict(spec: SweepSpec, base_dir: Path | None) -> dict[str, Any]:
    name = spec.base
    if name not in builtin_names() and base_dir is not None and not Path(name).is_absolute():
        name = str(base_dir / name)
    data, _, _ = load_scenario_dict(name)
    return data


def expand(spec: SweepSpec, base_dir: Path | None = None, validate: bool = True) -> list[RunSpec]:
    """Every run of a sweep, in order: worlds outermost, then the axes in the file's order.

    Parameters
    ----------
    spec
        The sweep.
    base_dir
        Folder that a relative ``base`` path is relative to (the sweep file's).
    validate
        Validate every run's scenario now (a mistake then fails the whole sweep at once,
        before any run starts) rather than in the worker.

    Returns
    -------
    list of RunSpec
        The points, ``index`` 0, 1, ... in that order.

    Raises
    ------
    SweepError
        For a bad axis, a world that does not fit, or (with ``validate``) an invalid scenario,
        naming the point.
    """
    base = _base_dict(spec, base_dir)
    for path, value in spec.set.items():
        base = _set_path(base, path, value, "set.")
    names = list(spec.axes)
    values = [axis_values(n, spec.axes[n], spec.seed) for n in names]
    for n, vals in zip(names, values):
        if n == "method":
            bad = [v for v in vals if v not in METHODS]
            if bad:
                raise SweepError(
                    f"axes.method: unknown method(s) {bad}; choose from {', '.join(METHODS)}"
                )
        elif n.startswith("methods."):
            parts = n.split(".")
            if len(parts) != 3 or parts[1] not in METHODS:
                raise SweepError(f"axes.{n}: a method option is methods.<method>.<option>")
        elif n.startswith("world.") and spec.world is None:
            raise SweepError(f"axes.{n}: varies the random-world generator, but there is no world")
    if spec.mode == "zip":
        lengths = {len(v) for v in values}
        if len(lengths) > 1:
            raise SweepError(
                f"mode: zip needs axes of one length, got {dict(zip(names, map(len, values)))}"
            )
        total = len(values[0]) if values else 1
    else:
        total = int(np.prod([len(v) for v in values])) if values else 1
    if total * (spec.world.count if spec.world else 1) > MAX_POINTS:
        raise SweepError(f"the sweep has more than {MAX_POINTS} points; split it")
    combos: list[tuple[Any, ...]] = (
        (list(zip(*values)) if values else [()])
        if spec.mode == "zip"
        else list(itertools.product(*values))
    )
    worlds: list[int | None] = list(range(spec.world.count)) if spec.world else [None]
    out: list[RunSpec] = []
    for w in worlds:
        for combo in combos:
            out.append(_point(spec, base, names, combo, w, len(out), validate))
    return out


def _floor_plan_world(
    data: dict[str, Any], world: WorldSpec, index: int
) -> tuple[dict[str, Any], int]:
    """The scenario of floor-plan world ``index``: its own plan (seeded from the sweep's world
    seed and the index) as the map, the map's margins kept, random free starts."""
    seed = int(np.random.default_rng([world.seed, index]).integers(2**31 - 1))
    old = data.get("map") if isinstance(data.get("map"), dict) else {}
    keep = {k: v for k, v in (old or {}).items() if k in ("margin", "band", "unknown")}
    agents = dict(data.get("agents", {}))
    if "count" not in agents or agents.get("count") is None:
        agents["count"] = len(agents.get("positions") or []) or 1
    agents.pop("positions", None)
    out = {k: v for k, v in data.items() if k != "domain"}  # the plan sets the domain
    out["map"] = {**keep, "floor_plan": {**world.plan, "seed": seed}}
    out["agents"] = agents
    return out, seed


def _point(
    spec: SweepSpec,
    base: dict[str, Any],
    names: list[str],
    combo: tuple[Any, ...],
    world_index: int | None,
    index: int,
    validate: bool,
) -> RunSpec:
    data = base
    method = spec.method or str(base.get("method", "ergodic"))
    options = {k: dict(v) for k, v in spec.methods.items()}
    base_sensor = base.get("sensor") if isinstance(base.get("sensor"), dict) else {}
    radius = float(spec.sensor.radius if spec.sensor else (base_sensor or {}).get("radius", 0.05))
    world = spec.world
    params: dict[str, Any] = {}
    for name, value in zip(names, combo):
        params[name] = value
        if name == "method":
            method = value
        elif name == "sensor.radius":
            radius = float(value)
        elif name.startswith("methods."):
            _, m, opt = name.split(".")
            options.setdefault(m, {})[opt] = value
        elif name.startswith("world."):
            assert world is not None
            wd = world.model_dump()
            node = wd
            parts = name.split(".")[1:]
            for p in parts[:-1]:
                node = node.setdefault(p, {})
            node[parts[-1]] = value
            try:
                world = WorldSpec.model_validate(wd)
            except ValidationError as err:
                raise SweepError(_format_error(err, f"axes.{name} = {value!r}")) from None
        else:
            data = _set_path(data, name, value, "axes.")
            if name == "agents.count":
                data = dict(data)
                data["agents"] = {k: v for k, v in data["agents"].items() if k != "positions"}
    if world is not None and world_index is not None and world.kind == "floor-plan":
        data, seed = _floor_plan_world(data, world, world_index)
        params["world"] = world_index
        params["world_seed"] = seed
    elif world is not None and world_index is not None:
        agents = dict(data.get("agents", {}))
        n_agents = int(agents.get("count") or len(agents.get("positions") or []) or 1)
        lengths = list(data.get("domain", {}).get("lengths", [1.0, 1.0]))
        obstacles, starts, seed = random_world(world, world_index, lengths, n_agents)
        agents["positions"] = starts
        agents.pop("count", None)
        data = {**data, "obstacles": obstacles, "agents": agents}
        params["world"] = world_index
        params["world_seed"] = seed
    # the scenario of the run says everything: its method, the options and the sensor
    opts = {**dict(base.get("method_options") or {}), **options.get(method, {})}
    data = {
        **data,
        "name": f"{spec.name}-{index}",
        "method": method,
        "method_options": opts if method != "ergodic" else {},
        "sensor": {**(base_sensor or {}), "radius": radius},
    }
    if validate:
        where = f"{spec.name} point {index} ({_describe(params)})"
        try:
            scenario = scenario_from_dict(data, where)
        except ScenarioError as err:
            raise SweepError(str(err)) from None
        _check_phi_times(spec.metrics.phi_times, scenario.simulation.duration, where)
    payload = {
        "scenario": {k: v for k, v in data.items() if k != "name"},
        "metrics": spec.metrics.model_dump(),
    }
    return RunSpec(
        index=index,
        run_id=run_id_of(payload),
        params={"method": method, **params},
        scenario=data,
        method=method,
        method_options=data["method_options"],
        sensor_radius=radius,
        phi_times=tuple(spec.metrics.phi_times),
        coverage_resolution=spec.metrics.coverage_resolution,
        curve_points=spec.metrics.curve_points,
    )


def _check_phi_times(times: list[float], duration: float, where: str) -> None:
    """Refuse a ``metrics.phi_times`` entry after the end of a run (it was ``phi(T)``)."""
    late = [t for t in times if t > duration * (1.0 + 1e-9)]
    if late:
        raise SweepError(
            f"metrics.phi_times: {late[0]:g} after the end of the run at {where}, whose "
            f"simulation.duration is {duration:g}; use times <= {duration:g} (or a longer "
            "simulation.duration)"
        )


def sweep_notes(spec: SweepSpec, points: list[RunSpec], base_dir: Path | None = None) -> list[str]:
    """What a sweep does that its author may not expect, one line each (empty: nothing).

    * a ``simulation.seed`` axis over runs that nothing random depends on (agent starts
      given, no random walks or random joins): every seed gives the same run;
    * a random-world generator replaces the base scenario's obstacles and agent starts.

    Parameters
    ----------
    spec
        The sweep.
    points
        Its expansion (:func:`expand`).
    base_dir
        As in :func:`expand`.

    Returns
    -------
    list of str
        The notes.
    """
    from ergocover.io.build import seed_matters

    out: list[str] = []
    if "simulation.seed" in spec.axes and spec.world is None and points:
        if not any(seed_matters(scenario_from_dict(p.scenario)) for p in points):
            out.append(
                "note: axes.simulation.seed varies, but nothing in these runs is random (agent "
                "starts given, no random walks or random joins, no random-walk method): every "
                "seed gives the same run; drop agents.positions (random starts) to vary them"
            )
    if spec.world is not None:
        base = _base_dict(spec, base_dir)
        n_obs = len(base.get("obstacles") or [])
        if n_obs or (base.get("agents") or {}).get("positions"):
            out.append(
                f"note: world replaces the base scenario's {n_obs} obstacles and its agent "
                "starts with those of each random world"
            )
    return out


def _describe(params: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "no axes"


def dump_sweep(spec: SweepSpec) -> str:
    """The sweep as YAML (every field resolved).

    Parameters
    ----------
    spec
        The sweep.

    Returns
    -------
    str
        YAML text that :func:`sweep_from_dict` reads back.
    """
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False)
