"""Results of a run and their files: ``result.npz``, ``scenario.yaml``, ``summary.json``.

Every file is written atomically (a temporary file in the same folder, then a rename), so a
reader never sees a partial file.
"""

from __future__ import annotations

import importlib
import json
import os
import tempfile
import zipfile
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Protocol

import numpy as np
from numpy.typing import NDArray

from ergocover.core.domain import Domain
from ergocover.core.errors import OutputError
from ergocover.sim.records import RECORDS, read_records
from ergocover.sim.summary import Summary

FloatArray = NDArray[np.float64]

_UMASK = os.umask(0)
os.umask(_UMASK)

RESULT_FILES = ("result.npz", "scenario.yaml", "summary.json")
ARRAY_KEYS = (
    "t",
    "positions",
    "controls",
    "phi",
    "obstacle_centers",
    "obstacle_radii",
    "clearance",
)
OPTIONAL_KEYS = (
    "velocities",
    "agent_active",
    "agent_distance",
    "density_grid",
    "shape_offsets",
    "origin",
)


@dataclass(frozen=True)
class ScenarioInfo:
    """What a result's ``scenario.yaml`` says about the geometry it was run in.

    Parameters
    ----------
    domain
        The domain.
    obstacle_margins
        ``(M,)`` keep-out margins, or ``None`` if the file does not give them.
    dt
        The time step, or ``None``.
    name
        The scenario's name (``""`` if absent).
    """

    domain: Domain
    obstacle_margins: FloatArray | None = None
    dt: float | None = None
    name: str = ""


ScenarioReader = Callable[[str], ScenarioInfo | None]


class Plotter(Protocol):
    """Draws a :class:`Result`; the ``viz`` layer provides one (see :func:`register_plotter`)."""

    def plot_metric(self, result: Result, ax: Any = None) -> Any:
        """Draw ``phi(t)``.

        Parameters
        ----------
        result
            The run.
        ax
            Axes to draw on, or ``None`` for a new figure.

        Returns
        -------
        object
            The artists drawn.
        """

    def plot_snapshots(
        self, result: Result, axes: Any = None, times: Sequence[float] | None = None
    ) -> Any:
        """Draw trajectory snapshots.

        Parameters
        ----------
        result
            The run.
        axes
            Axes to draw on, or ``None`` for a new figure.
        times
            Snapshot times, or ``None`` for the default.

        Returns
        -------
        object
            The artists drawn.
        """

    def animate(self, result: Result, path: Path | str, **options: Any) -> Any:
        """Write an animation.

        Parameters
        ----------
        result
            The run.
        path
            Folder or file to write.
        **options
            Rendering options of the provider.

        Returns
        -------
        object
            A description of what was written.
        """


# The sim layer may not import io (YAML) or viz (matplotlib): the layers contract. Yet a loaded
# result has to read its domain from scenario.yaml, and Result.plot_* have to draw. So sim names
# the two services it needs (ScenarioReader, Plotter); io and viz provide them when imported,
# through register_*(). On first use a missing service is imported from its default provider,
# named here as data, the way matplotlib loads a backend by name: sim has no import of io or
# viz, and neither has to be imported by the user first.
_PROVIDERS = {"plotter": "ergocover.viz", "scenario_reader": "ergocover.io.saved"}
_services: dict[str, Any] = {}


def register_plotter(plotter: Plotter) -> None:
    """Make ``plotter`` draw :meth:`Result.plot_metric`, :meth:`Result.plot_snapshots` and
    :meth:`Result.animate` (``ergocover.viz`` registers itself on import).

    Parameters
    ----------
    plotter
        An object with the :class:`Plotter` methods.
    """
    _services["plotter"] = plotter


def register_scenario_reader(reader: ScenarioReader) -> None:
    """Make ``reader`` turn a result's scenario text into its :class:`ScenarioInfo`
    (``ergocover.io.saved`` registers itself on import).

    Parameters
    ----------
    reader
        ``reader(text)`` returns the info, or ``None`` if the text does not give a domain.
    """
    _services["scenario_reader"] = reader


def _service(kind: str) -> Any:
    if kind not in _services:
        importlib.import_module(_PROVIDERS[kind])  # registers itself
    if kind not in _services:
        raise OutputError(f"no {kind} is registered (importing {_PROVIDERS[kind]} did not)")
    return _services[kind]


@dataclass
class Result:
    """The recorded trajectory of a run, its geometry and its summary.

    Parameters
    ----------
    t
        ``(S+1,)`` recorded times, ``t[0] = 0``.
    positions
        ``(S+1, N, n)``.
    controls
        ``(S, N, n)``: the mean control applied from ``t[i]`` to ``t[i+1]``.
    phi
        ``(S+1,)`` ergodic metric, ``phi[0] = NaN``.
    obstacle_centers
        ``(S+1, M, n)``.
    obstacle_radii
        ``(M,)``.
    clearance
        ``(S+1,)`` minimum over agents and obstacles of the distance to the obstacle surface
        (negative inside, ``inf`` without obstacles).
    velocities
        ``(S+1, N, n)`` for second-order runs, else ``None``.
    agent_active
        ``(S+1, N)`` for runs with agent events, else ``None``.
    agent_distance
        ``(S+1,)`` smallest centre distance between two agents (active, or active and failed)
        at each record; ``inf`` with a single agent.
    density_grid
        The sampled target density at ``t = 0`` (for plots), or ``None``.
    summary
        The figures written to ``summary.json`` (a mapping is converted to a :class:`Summary`).
    scenario_yaml
        The fully resolved scenario.
    domain
        The domain; if not given, read from ``scenario_yaml`` (``None`` if it has none).
    obstacle_margins
        ``(M,)`` keep-out margins (``radius + margin`` is where agents may not enter); if not
        given, read from ``scenario_yaml`` when it has them, else ``None``.
    dt
        The time step of the run (not of the records); if not given, from the summary or the
        scenario, else NaN.
    shape_offsets
        ``(S+1, K, n)`` translations of the shaped obstacles from their reference placement
        (runs with moving shapes), else ``None``.
    origin
        ``(n,)`` position of the domain's lower corner in the frame of the positions (a map's
        ``origin``), or ``None`` for ``0``: positions and obstacle centres are in that frame.

    Examples
    --------
    >>> import ergocover
    >>> res = ergocover.run("paper-fig3", overrides=["simulation.duration=0.05"])
    >>> res.domain.lengths, res.dt, res.summary.complete
    ((1.0, 1.0), 0.001, True)
    >>> res.obstacle_margins
    array([0.01, 0.01, 0.01, 0.01])
    """

    t: FloatArray
    positions: FloatArray
    controls: FloatArray
    phi: FloatArray
    obstacle_centers: FloatArray
    obstacle_radii: FloatArray
    clearance: FloatArray
    velocities: FloatArray | None = None
    agent_active: NDArray[np.bool_] | None = None
    agent_distance: FloatArray | None = None
    density_grid: FloatArray | None = None
    summary: Summary = field(default_factory=Summary)
    scenario_yaml: str = ""
    domain: Domain | None = None
    obstacle_margins: FloatArray | None = None
    dt: float = float("nan")
    shape_offsets: FloatArray | None = None
    origin: FloatArray | None = None

    def __post_init__(self) -> None:
        given: Any = self.summary
        if isinstance(given, Mapping):  # the dictionary of older code and of summary.json
            self.summary = Summary.from_dict(given)
        info: ScenarioInfo | None = None
        if (self.domain is None or self.obstacle_margins is None) and self.scenario_yaml:
            info = _service("scenario_reader")(self.scenario_yaml)
        if info is not None:
            if self.domain is None:
                self.domain = info.domain
            if self.obstacle_margins is None and info.obstacle_margins is not None:
                if info.obstacle_margins.shape == self.obstacle_radii.shape:
                    self.obstacle_margins = info.obstacle_margins
        if not np.isfinite(self.dt):
            if np.isfinite(self.summary.dt):
                self.dt = float(self.summary.dt)
            elif info is not None and info.dt is not None:
                self.dt = float(info.dt)

    @property
    def ndim(self) -> int:
        """Number of spatial dimensions ``n``."""
        return int(self.positions.shape[2])

    @property
    def name(self) -> str:
        """The scenario's name (from the summary)."""
        return self.summary.scenario

    def require_domain(self) -> Domain:
        """The domain, or a clear :class:`~ergocover.core.errors.OutputError` if unknown.

        Returns
        -------
        Domain
        """
        if self.domain is None:
            raise OutputError(
                "the result has no readable scenario.yaml with domain.lengths; cannot size the plot"
            )
        return self.domain

    def arrays(self) -> dict[str, NDArray[Any]]:
        """The arrays stored in ``result.npz``.

        Returns
        -------
        dict
            Every array of :data:`ARRAY_KEYS` and those of :data:`OPTIONAL_KEYS` that are not
            ``None``, by name (not copies).
        """
        out: dict[str, NDArray[Any]] = {k: getattr(self, k) for k in ARRAY_KEYS}
        for k in OPTIONAL_KEYS:
            v = getattr(self, k)
            if v is not None:
                out[k] = v
        return out

    # ------------------------------------------------------------------ files and figures
    def save(self, out: Path | str, force: bool = False) -> Path:
        """Write ``result.npz``, ``scenario.yaml`` and ``summary.json`` into ``out``.

        Parameters
        ----------
        out
            The folder (created if needed).
        force
            Overwrite a result already there.

        Returns
        -------
        Path
            ``out``.
        """
        return save_result(self, Path(out), force=force)

    def plot_metric(self, ax: Any = None) -> Any:
        """Draw ``phi(t)`` (eq. 2) on log-log axes, with agent events and a partial-run note.

        Parameters
        ----------
        ax
            A matplotlib ``Axes`` to draw on; ``None`` makes a new figure.

        Returns
        -------
        ergocover.viz.figures.MetricArtists
            The figure, axes and every artist drawn.
        """
        return _service("plotter").plot_metric(self, ax=ax)

    def plot_snapshots(self, axes: Any = None, times: Sequence[float] | None = None) -> Any:
        """Draw the trajectories up to each of ``times`` (default ``0, T/2, T``).

        Parameters
        ----------
        axes
            Axes to draw on, one per time (2-D runs; a single ``Axes`` for one time), or ``None``
            for a new figure (3-D runs always get a new figure: three projections and a 3-D
            view per time).
        times
            Snapshot times; each shows the record nearest to it.

        Returns
        -------
        ergocover.viz.figures.SnapshotArtists
            The figure, the panels and every artist drawn, and the legend.
        """
        return _service("plotter").plot_snapshots(self, axes=axes, times=times)

    def animate(self, path: Path | str, **options: Any) -> Any:
        """Write an MP4 or GIF animation (see :func:`ergocover.viz.animation.render_animation`).

        Parameters
        ----------
        path
            A folder (the file is ``animation.mp4``/``.gif`` in it) or a file path.
        **options
            ``fps``, ``duration``, ``trail``, ``fmt``, ``size``.

        Returns
        -------
        ergocover.viz.animation.AnimationInfo
            The file, frame count and size, render time and file size.
        """
        return _service("plotter").animate(self, path, **options)


def publish(tmp: Path, path: Path) -> None:
    """Give the finished temporary file ``tmp`` normal permissions and rename it to ``path``.

    Parameters
    ----------
    tmp
        A complete file written next to ``path`` (same file system, so the rename is atomic).
    path
        The final name.
    """
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give results normal permissions
    os.replace(tmp, path)


def atomic_write(path: Path, writer: Callable[[IO[bytes]], None]) -> None:
    """Write ``path`` through ``writer(fileobj)`` into a temporary file, then rename it.

    The temporary file is synced before the rename and removed if ``writer`` fails.

    Parameters
    ----------
    path
        The final file; its folder must exist.
    writer
        Writes the content to the binary file object it is given.
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600; give results normal permissions
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def prepare_output_dir(out: Path, force: bool) -> Path:
    """Create ``out`` (and parents); refuse to overwrite a result without ``force``.

    Parameters
    ----------
    out
        The result folder.
    force
        Allow a folder that already holds a result (``result.npz`` or ``records/``).

    Returns
    -------
    Path
        ``out``, existing and writable.

    Raises
    ------
    OutputError
        If ``out`` is a file, holds a result and ``force`` is false, or cannot be written.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if not force and ((out / "result.npz").exists() or (out / RECORDS).is_dir()):
        raise OutputError(f"{out}: already holds a result; pass --force to overwrite it")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.NamedTemporaryFile(dir=out, prefix=".probe", delete=True)
        probe.close()
    except OSError as err:
        raise OutputError(f"{out}: cannot write there ({err.strerror or err})") from None
    return out


def _write(fh: IO[bytes], data: bytes) -> None:
    fh.write(data)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _clean_json(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean_json(v) for v in value]
    if isinstance(value, (float, np.floating)) and not np.isfinite(value):
        return None
    return value


def save_result(result: Result, out: Path, force: bool = False, arrays: bool = True) -> Path:
    """Write the three result files into ``out``, each atomically.

    Parameters
    ----------
    result
        The run.
    out
        The folder (created if needed).
    force
        Overwrite a result already there.
    arrays
        Write ``result.npz``. With ``False`` it is not written (and an older one is removed):
        the arrays are in the folder's ``records/`` (see
        :meth:`ergocover.sim.engine.Simulation.save`).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    OutputError
        If the folder is refused (:func:`prepare_output_dir`) or a write fails.
    """
    out = prepare_output_dir(Path(out), force)
    try:
        if arrays:
            data: dict[str, Any] = result.arrays()
            atomic_write(out / "result.npz", lambda fh: np.savez_compressed(fh, **data))
        else:
            (out / "result.npz").unlink(missing_ok=True)
        atomic_write(out / "scenario.yaml", lambda fh: _write(fh, result.scenario_yaml.encode()))
        summary = result.summary.to_dict()
        text = json.dumps(_clean_json(summary), indent=2, default=_json_default) + "\n"
        atomic_write(out / "summary.json", lambda fh: _write(fh, text.encode()))
    except OSError as err:
        raise OutputError(f"{out}: writing the result failed ({err})") from None
    return out


# What a folder needs to be recreated when one of its files is damaged (the folder's own
# scenario.yaml is fully resolved, so re-running it gives the same result bit for bit).
def _rerun_hint(folder: Path) -> str:
    return f"re-create it with `ergocover run {folder / 'scenario.yaml'} --out {folder} --force`"


def _npz_reason(err: BaseException) -> str:
    """Why an ``.npz`` file could not be read, in words (never numpy's pickle advice)."""
    text = str(err)
    if isinstance(err, EOFError) or "No data left" in text:
        return "the file is empty"
    if isinstance(err, zipfile.BadZipFile):
        if "CRC" in text:
            return f"its data is corrupt ({text})"
        return "it is not a complete zip archive (truncated, or another kind of file)"
    if isinstance(err, zlib.error):
        return "its compressed data is corrupt"
    if "allow_pickle" in text or "pickled" in text:
        return "it holds pickled Python objects instead of plain arrays"
    if isinstance(err, MemoryError):
        return "its headers claim arrays larger than the memory of this machine"
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _read_npz(path: Path) -> dict[str, NDArray[Any]]:
    """Every array of ``path``, decoded completely (so that damage shows here, not later).

    Raises
    ------
    ValueError
        With the reason in words, for anything that is not a complete ``.npz`` of plain arrays.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(6)
    except OSError as err:
        raise ValueError(f"it cannot be read ({err.strerror or err})") from None
    if head and not head.startswith((b"PK", b"\x93NUMPY")):
        # numpy would take any other bytes for a pickle and say so
        raise ValueError("it is not an .npz file (neither a zip archive nor a NumPy array)")
    try:
        data = np.load(path, allow_pickle=False)
    except Exception as err:  # any failure to decode an untrusted file means it is damaged
        raise ValueError(_npz_reason(err)) from None
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise ValueError("it is a single .npy array or another file, not an .npz archive")
    try:
        with data:
            return {k: np.asarray(data[k]) for k in data.files}
    except Exception as err:  # truncated members, bad CRC, bad headers, object arrays
        raise ValueError(_npz_reason(err)) from None


def _check_result_arrays(arrays: dict[str, NDArray[Any]]) -> str | None:
    """What is wrong with the arrays of a ``result.npz`` (``None``: consistent)."""
    missing = [k for k in ARRAY_KEYS if k not in arrays]
    if missing:
        return f"arrays {missing} are missing"
    for k in (*ARRAY_KEYS, *OPTIONAL_KEYS):
        if k in arrays and arrays[k].dtype.kind not in "biuf":
            return f"'{k}' holds {arrays[k].dtype} values, not numbers"
    pos = arrays["positions"]
    if pos.ndim != 3 or pos.shape[0] < 1 or pos.shape[2] not in (2, 3):
        return f"'positions' has shape {pos.shape}, expected (records, agents, 2 or 3)"
    r, n, d = pos.shape
    m = arrays["obstacle_radii"].shape[0] if arrays["obstacle_radii"].ndim == 1 else -1
    expected = {
        "t": (r,),
        "controls": (r - 1, n, d),
        "phi": (r,),
        "obstacle_centers": (r, m, d),
        "obstacle_radii": (m,),
        "clearance": (r,),
        "velocities": (r, n, d),
        "agent_active": (r, n),
        "agent_distance": (r,),
    }
    for k, shape in expected.items():
        if k in arrays and arrays[k].shape != shape:
            return f"'{k}' has shape {arrays[k].shape}, expected {shape} from positions {pos.shape}"
    t = arrays["t"]
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) < 0):
        return "the recorded times 't' are not finite and increasing"
    grid = arrays.get("density_grid")
    if grid is not None and (grid.ndim not in (2, 3) or grid.size == 0):
        return f"'density_grid' has shape {grid.shape}, expected a 2-D or 3-D grid"
    return _non_finite(arrays)


def _non_finite(arrays: dict[str, NDArray[Any]]) -> str | None:
    """The first value that is not a number where a run writes one (``None``: none).

    NaN is written only for agents that are not active (not joined yet, or failed: their
    positions, velocities and the controls of the interval they end inactive) and for ``phi``
    at ``t = 0``; anywhere else it would be drawn as a gap, or not at all.
    """
    t = arrays["t"]
    active = arrays.get("agent_active")
    active = None if active is None else active.astype(bool)
    for k in ("positions", "velocities", "controls"):
        a = arrays.get(k)
        if a is None or a.size == 0:
            continue
        on = None if active is None else (active[1:] if k == "controls" else active)
        bad = ~np.isfinite(a).all(axis=-1)
        if on is not None:
            bad &= on
        if bad.any():
            r, j = (int(v[0]) for v in np.nonzero(bad))
            who = "active agent" if on is not None else "agent"
            when = t[r + 1] if k == "controls" else t[r]
            return f"'{k}' holds {a[r, j].tolist()} for {who} {j} at record {r} (t = {when:g})"
    checks = (
        ("phi", arrays["phi"][1:], 1),  # phi(0) is NaN before the first step
        ("obstacle_centers", arrays["obstacle_centers"], 0),
        ("obstacle_radii", arrays["obstacle_radii"], 0),
        ("density_grid", arrays.get("density_grid"), 0),
    )
    for k, a, first in checks:
        if a is None or a.size == 0 or np.isfinite(a).all():
            continue
        at = np.argwhere(~np.isfinite(a))[0]
        where = f"record {int(at[0]) + first}" if k != "density_grid" else f"cell {at.tolist()}"
        return f"'{k}' holds {a[tuple(at)]} at {where}"
    return None


#: Keys every ``summary.json`` written by a run has (since the first version): one without them
#: is not a run's summary, and would be printed or drawn as if it were.
SUMMARY_KEYS = (
    "scenario",
    "complete",
    "dynamics",
    "n_agents",
    "n_obstacles",
    "steps_completed",
    "steps_planned",
    "dt",
    "t_final",
    "phi_final",
    "min_clearance",
    "samples_inside_obstacles",
)


def load_summary(path: Path, required: bool = False) -> dict[str, Any]:
    """Read the ``summary.json`` of a result folder.

    Parameters
    ----------
    path
        The result folder.
    required
        Raise if the file is absent (otherwise ``{}`` is returned) or lacks one of
        :data:`SUMMARY_KEYS`.

    Returns
    -------
    dict
        The JSON object as written (``null`` numbers stay ``None``).

    Raises
    ------
    OutputError
        If it is required and missing or incomplete, or is not a JSON object (truncated,
        damaged, another kind of file): the message names the file (and the missing keys) and
        how to re-create it.
    """
    folder = Path(path)
    file = folder / "summary.json"
    if not file.exists():
        if required:
            raise OutputError(
                f"{folder}: no summary.json here; it is written by `ergocover run --out {folder}`"
            )
        return {}
    try:
        text = file.read_bytes().decode("utf-8")
        data = json.loads(text)
    except UnicodeDecodeError:
        reason = "it is not UTF-8 text"
    except json.JSONDecodeError as err:
        where = f"line {err.lineno}, column {err.colno}"
        reason = f"not valid JSON ({err.msg} at {where})" if text.strip() else "the file is empty"
    except RecursionError:
        reason = "not valid JSON (nested too deeply)"
    except OSError as err:
        raise OutputError(f"{file}: cannot be read ({err.strerror or err})") from None
    else:
        if isinstance(data, dict):
            missing = [k for k in SUMMARY_KEYS if k not in data] if required else []
            if not missing:
                return data
            reason = f"it lacks {', '.join(missing)} ({len(missing)} of the keys a run writes)"
        else:
            reason = f"it holds a JSON {type(data).__name__}, not an object of figures"
    raise OutputError(f"{file}: damaged, {reason}; {_rerun_hint(folder)}")


def load_result(path: Path, require_summary: bool = False) -> Result:
    """Read a result folder written by :func:`save_result`.

    Its arrays are in ``result.npz``, or, for results too large to merge, one ``.npy`` file
    per array in ``records/`` (memory-mapped, see :mod:`ergocover.sim.records`). Every array
    is decoded and its shape checked against the others, so a truncated, damaged or foreign
    file is reported here, once, and never half-drawn later.

    Parameters
    ----------
    path
        The result folder.
    require_summary
        Refuse a folder without a complete ``summary.json`` (see :func:`load_summary`), as the
        command line does before drawing or printing it.

    Returns
    -------
    Result
        The arrays (as float64, ``agent_active`` as bool), the summary and the scenario text;
        the domain and margins come from ``scenario.yaml`` when it gives them.

    Raises
    ------
    OutputError
        If ``result.npz`` (or ``records/``) is missing or damaged, or ``summary.json`` or
        ``scenario.yaml`` is damaged (see :func:`load_summary`), or the arrays and the summary
        come from different runs.

    Examples
    --------
    A one-agent, one-step result written to a temporary folder and read back:

    >>> import tempfile
    >>> import numpy as np
    >>> res = Result(
    ...     t=np.array([0.0, 0.1]),
    ...     positions=np.array([[[0.2, 0.2]], [[0.3, 0.2]]]),
    ...     controls=np.array([[[1.0, 0.0]]]),
    ...     phi=np.array([np.nan, 0.5]),
    ...     obstacle_centers=np.zeros((2, 0, 2)),
    ...     obstacle_radii=np.zeros(0),
    ...     clearance=np.full(2, np.inf),
    ...     summary={"scenario": "tiny", "steps_completed": 1, "dt": 0.1},
    ... )
    >>> with tempfile.TemporaryDirectory() as folder:
    ...     _ = save_result(res, Path(folder))
    ...     back = load_result(Path(folder))
    >>> back.name, back.dt, back.positions.shape
    ('tiny', 0.1, (2, 1, 2))
    >>> back.phi.tolist()
    [nan, 0.5]
    >>> back.domain is None  # no scenario.yaml text, so no domain
    True
    """
    folder = Path(path)
    npz = folder / "result.npz"
    records = folder / RECORDS
    if not npz.exists() and not records.is_dir():
        raise OutputError(
            f"{folder}: no result.npz here; run a scenario into it first (`ergocover run "
            f"SCENARIO --out {folder}`; `ergocover scenarios` lists the built-ins)"
        )
    if npz.is_dir():
        raise OutputError(f"{npz}: is a folder, not a result file")
    try:
        # a result too large to merge is its records/ folder, memory-mapped
        arrays = _read_npz(npz) if npz.exists() else read_records(records)
        problem = _check_result_arrays(arrays)
    except ValueError as err:
        problem = str(err)
    except OSError as err:
        raise OutputError(f"{npz}: cannot be read ({err.strerror or err})") from None
    if problem is not None:
        source = npz if npz.exists() else records
        raise OutputError(f"{source}: damaged, {problem}; {_rerun_hint(folder)}")
    summary = load_summary(folder, required=require_summary)
    steps, dt = summary.get("steps_completed"), summary.get("dt")
    if (
        isinstance(steps, int)
        and isinstance(dt, float)
        and not np.isclose(arrays["t"][-1], steps * dt, rtol=1e-9, atol=0.0)
    ):
        # e.g. a run killed between writing result.npz and summary.json
        raise OutputError(
            f"{folder}: result.npz (up to t = {arrays['t'][-1]:g}) and summary.json "
            f"({steps} steps of {dt:g}) are from different runs; {_rerun_hint(folder)}"
        )
    scen_file = folder / "scenario.yaml"
    try:
        scen = scen_file.read_bytes().decode("utf-8") if scen_file.is_file() else ""
    except UnicodeDecodeError:
        raise OutputError(f"{scen_file}: damaged, it is not UTF-8 text") from None
    except OSError as err:
        raise OutputError(f"{scen_file}: cannot be read ({err.strerror or err})") from None
    fields: dict[str, Any] = {
        k: np.asarray(arrays[k], dtype=np.float64) for k in ARRAY_KEYS if k in arrays
    }
    for k in OPTIONAL_KEYS:
        v = arrays.get(k)
        if v is not None:
            # asarray, not astype: no copy of a memory-mapped array of the right type
            v = np.asarray(v, dtype=bool if k == "agent_active" else np.float64)
        fields[k] = v
    try:
        typed = Summary.from_dict(summary)
    except (TypeError, ValueError) as err:  # a JSON object whose values have the wrong types
        raise OutputError(
            f"{folder / 'summary.json'}: damaged, {err}; {_rerun_hint(folder)}"
        ) from None
    return Result(**fields, summary=typed, scenario_yaml=scen)


CHECKPOINT = "checkpoint.npz"


def save_checkpoint(folder: Path, state: dict[str, Any]) -> Path:
    """Write the engine state to ``folder/checkpoint.npz`` atomically.

    Parameters
    ----------
    folder
        The result folder (must exist).
    state
        Arrays and numbers by name (e.g. :meth:`~ergocover.sim.engine.Simulation.state`).

    Returns
    -------
    Path
        The checkpoint file.

    Raises
    ------
    OutputError
        If the write fails.
    """
    path = Path(folder) / CHECKPOINT
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in state.items()}
    try:
        atomic_write(path, lambda fh: np.savez(fh, **arrays))
    except OSError as err:
        raise OutputError(f"{path}: writing the checkpoint failed ({err})") from None
    return path


def _check_state(state: dict[str, NDArray[Any]], like: Mapping[str, Any]) -> str | None:
    """What makes ``state`` unusable where ``like`` is expected (``None``: it fits)."""
    kinds = {"b": "bool", "i": "int", "u": "int", "f": "float"}
    for k, v in state.items():
        if v.dtype.kind not in kinds:
            return f"'{k}' holds {v.dtype} values, not numbers"
    for k, ref in like.items():
        ref = np.asarray(ref)
        if k not in state:
            return f"'{k}' is missing"
        v = state[k]
        # the history of a run kept in memory ("records." keys) has a row per record so far
        grows = k.startswith("records.") and v.ndim == ref.ndim
        if (v.shape[1:] if grows else v.shape) != (ref.shape[1:] if grows else ref.shape):
            return f"'{k}' has shape {v.shape}, this run needs {ref.shape}"
        if kinds[v.dtype.kind] != kinds.get(ref.dtype.kind, "?"):
            return f"'{k}' holds {v.dtype} values, this run needs {ref.dtype}"
    return None


def load_checkpoint(folder: Path, like: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Read ``folder/checkpoint.npz`` (written by an interrupted or long run).

    Parameters
    ----------
    folder
        The result folder.
    like
        The state of a fresh run of the same problem
        (:meth:`~ergocover.sim.engine.Simulation.state`): the checkpoint must hold every one of
        its arrays, with the same shapes and kinds (bool, int, float). ``None``: no check.

    Returns
    -------
    dict
        The arrays by name.

    Raises
    ------
    OutputError
        If there is no checkpoint, or it is damaged (truncated, not an archive of plain
        arrays, or arrays that do not fit the run): the message says what to do instead.
    """
    folder = Path(folder)
    path = folder / CHECKPOINT
    if not path.exists():
        raise OutputError(
            f"{folder}: no {CHECKPOINT} to resume from (the run finished, or was never started "
            "with `ergocover run --out`)"
        )
    try:
        state = _read_npz(path)
        problem = None if like is None else _check_state(state, like)
    except ValueError as err:
        problem = str(err)
    except OSError as err:
        raise OutputError(f"{path}: cannot be read ({err.strerror or err})") from None
    if problem is not None:
        raise OutputError(
            f"{path}: the checkpoint is damaged ({problem}), so the run cannot be resumed; "
            f"start it again with `ergocover run {folder / 'scenario.yaml'} --out {folder} "
            "--force`"
        )
    return dict(state)
