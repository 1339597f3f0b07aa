"""What the figures and the animation share: colours, the obstacle drawing, axis labels with
units, agent marker sizes, the legend, titles, samples inside obstacles and agent events (the
target density's image and colour bar: :mod:`ergocover.viz.density`).

matplotlib is imported inside the functions, so importing this module stays cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover.sim.results import Result

FloatArray = NDArray[np.float64]

OBSTACLE_FACE = (0.85, 0.1, 0.1, 0.55)  # translucent, so paths crossing an obstacle show
OBSTACLE_EDGE = (0.55, 0.0, 0.0, 1.0)
INSIDE_COLOR = (0.8, 0.0, 0.0, 1.0)
AXIS_NAMES = "xyz"
PROJECTIONS = ((0, 1), (0, 2), (1, 2))  # x-y, x-z, y-z
PARTIAL_RED = "#c00000"


def agent_colors(n: int) -> FloatArray:
    """``(n, 4)`` RGBA colours, all different: tab10 up to 10 agents, tab20 up to 20, else
    ``n`` evenly spaced hues.

    Parameters
    ----------
    n
        Number of agents.

    Returns
    -------
    numpy.ndarray
        One row per agent.
    """
    from matplotlib import colormaps

    if n <= 10:
        return np.asarray(colormaps["tab10"](np.arange(n)), dtype=np.float64)
    if n <= 20:
        return np.asarray(colormaps["tab20"](np.arange(n)), dtype=np.float64)
    # hsv is periodic: leave out the end point so the first and last hue differ
    return np.asarray(colormaps["hsv"](np.arange(n) / n), dtype=np.float64)


def obstacle_patch(center: Any, radius: float, **kwargs: Any) -> Any:
    """The obstacle as a vector disk (translucent red, dark red edge).

    Parameters
    ----------
    center
        Centre; its first two coordinates are used.
    radius
        Radius.
    **kwargs
        Patch properties that override the style.

    Returns
    -------
    matplotlib.patches.Circle
        The patch (not yet added to axes).
    """
    from matplotlib.patches import Circle

    style: dict[str, Any] = {"facecolor": OBSTACLE_FACE, "edgecolor": OBSTACLE_EDGE, "lw": 1.0}
    style.update(kwargs)
    return Circle((float(center[0]), float(center[1])), float(radius), **style)


def keepout_patch(center: Any, radius: float, **kwargs: Any) -> Any:
    """The keep-out circle ``radius + margin`` as a dashed outline.

    Parameters
    ----------
    center
        Centre; its first two coordinates are used.
    radius
        The keep-out radius ``radius + margin``.
    **kwargs
        Patch properties that override the style.

    Returns
    -------
    matplotlib.patches.Circle
        The patch (not yet added to axes).
    """
    from matplotlib.patches import Circle

    style: dict[str, Any] = {"fill": False, "edgecolor": OBSTACLE_EDGE, "lw": 0.8, "ls": "--"}
    style.update(kwargs)
    return Circle((float(center[0]), float(center[1])), float(radius), **style)


def length_unit(result: Result) -> str:
    """The unit of the coordinates: ``"m"`` for a map scenario (maps are in metres), else
    ``""`` (the paper's domains have no unit).

    Parameters
    ----------
    result
        The run.

    Returns
    -------
    str
    """
    if result.origin is not None:
        return "m"
    cache = result.__dict__.get("_viz_unit")
    if cache is None:
        import yaml

        try:
            data = yaml.safe_load(result.scenario_yaml) if result.scenario_yaml else None
        except yaml.YAMLError:
            data = None
        cache = "m" if isinstance(data, dict) and data.get("map") is not None else ""
        result.__dict__["_viz_unit"] = cache
    return str(cache)


def axis_label(result: Result, axis: int) -> str:
    """The label of coordinate ``axis``: ``"x"``, or ``"x (m)"`` with a unit.

    Parameters
    ----------
    result
        The run.
    axis
        0, 1 or 2.

    Returns
    -------
    str
    """
    unit = length_unit(result)
    name = AXIS_NAMES[axis]
    return f"{name} ({unit})" if unit else name


#: Diameter (points, edge included) of an agent marker when nothing limits it, and the
#: smallest one drawn.
MARKER_POINTS = 5.5
MARKER_FLOOR = 2.5


def marker_points(result: Result, points_per_unit: float, default: float = MARKER_POINTS) -> float:
    """The outer diameter (points) of an agent's marker: no larger than its keep-out.

    With a pair keep-out ``D = agent_radius + agent_margin > 0`` (the summary's
    ``agent_keepout``) no two agents come closer than ``D``, so disks of diameter ``D`` around
    the agents never overlap: the marker is that disk at the axes' scale, at most ``default``
    and at least :data:`MARKER_FLOOR` points (to stay visible; below it the markers of close
    agents can overlap although the agents keep their distance).

    Parameters
    ----------
    result
        The run.
    points_per_unit
        Points per unit of length on the axes.
    default
        The diameter without a keep-out, and the largest.

    Returns
    -------
    float
        The diameter in points, edge included.
    """
    keep = result.summary.get("agent_keepout")
    if not isinstance(keep, (int, float)) or not keep > 0 or not points_per_unit > 0:
        return default
    return float(np.clip(keep * points_per_unit, MARKER_FLOOR, default))


def marker_style(diameter: float, edge: float = 0.8) -> tuple[float, float]:
    """``(s, linewidths)`` of a scatter whose markers are ``diameter`` points across, edge
    included (the edge thins with small markers so that the colour still shows).

    Parameters
    ----------
    diameter
        Outer diameter in points.
    edge
        The edge width of a full-size marker.

    Returns
    -------
    (float, float)
        The scatter's ``s`` (points squared) and edge width.
    """
    lw = min(edge, 0.12 * diameter)
    return (max(diameter - lw, 0.5) ** 2, lw)


def points_per_unit(ax: Any) -> float:
    """Points per unit of length along the x axis of a 2-D ``Axes``, as it is laid out now.

    Parameters
    ----------
    ax
        The axes.

    Returns
    -------
    float
    """
    (x0, _), (x1, _) = ax.transData.transform([(0.0, 0.0), (1.0, 0.0)])
    return float(abs(x1 - x0) * 72.0 / ax.figure.dpi)


def frame_lower(result: Result) -> tuple[float, ...]:
    """The domain's lower corner in the result's frame (a map's origin; zeros otherwise).

    Parameters
    ----------
    result
        The result.

    Returns
    -------
    tuple of float
        One coordinate per axis.
    """
    if result.origin is None:
        return (0.0,) * result.ndim
    return tuple(float(v) for v in result.origin)


@dataclass(frozen=True)
class AgentEvent:
    """Agents failing or joining at one recorded time.

    Parameters
    ----------
    t
        The first recorded time at which the change shows.
    kind
        ``"fail"`` or ``"join"``.
    agents
        Indices of the agents concerned.
    """

    t: float
    kind: str  # "fail" or "join"
    agents: tuple[int, ...]

    @property
    def label(self) -> str:
        """E.g. ``"fail: agents 0, 1"``."""
        who = "agent" if len(self.agents) == 1 else "agents"
        return f"{self.kind}: {who} {', '.join(str(a) for a in self.agents)}"


def agent_events(result: Result) -> list[AgentEvent]:
    """Fail and join events read from ``agent_active``.

    Parameters
    ----------
    result
        The run.

    Returns
    -------
    list of AgentEvent
        In time order, a ``fail`` before a ``join`` at the same time; empty without
        ``agent_active``.
    """
    act = result.agent_active
    if act is None or act.shape[0] < 2:
        return []
    out: list[AgentEvent] = []
    change = act[1:] != act[:-1]
    for i in np.flatnonzero(change.any(axis=1)):
        t = float(result.t[i + 1])
        failed = np.flatnonzero(change[i] & act[i])
        joined = np.flatnonzero(change[i] & ~act[i])
        if failed.size:
            out.append(AgentEvent(t, "fail", tuple(int(a) for a in failed)))
        if joined.size:
            out.append(AgentEvent(t, "join", tuple(int(a) for a in joined)))
    return out


def title(result: Result, what: str) -> str:
    """A figure's title.

    Parameters
    ----------
    result
        The run.
    what
        What the figure shows.

    Returns
    -------
    str
        ``"<scenario>: <what>"`` (``"result"`` for a run without a name).
    """
    name = result.name or "result"
    return f"{name}: {what}"


def partial_note(result: Result) -> str:
    """The partial-run note of a figure.

    Parameters
    ----------
    result
        The run.

    Returns
    -------
    str
        ``""`` for a complete run, else e.g.
        ``"PARTIAL RUN: 300 of 5000 steps (stopped at t = 0.3)"``.
    """
    s = result.summary
    if s.complete:
        return ""
    return f"{s.status} (stopped at t = {float(result.t[-1]):.4g})"


def heading(result: Result, what: str) -> tuple[str, dict[str, Any]]:
    """A figure's title and its text style.

    Parameters
    ----------
    result
        The run.
    what
        What the figure shows.

    Returns
    -------
    (str, dict)
        The title and matplotlib text properties: for a partial run red and bold, with the
        partial-run note on a second line; otherwise no properties.
    """
    text = title(result, what)
    note = partial_note(result)
    if note:
        return f"{text}\n{note}", {"color": PARTIAL_RED, "fontweight": "bold"}
    return text, {}


#: Grey of a map's occupied cells (the background image of map scenarios).
MAP_GREY = "0.55"


def legend_handles(
    *,
    margins: bool,
    inside: bool,
    obstacle_paths: bool,
    failed: bool,
    starts: bool = True,
    map_cells: bool = False,
    obstacles: bool = True,
    failed_marker: str = "X",
    trail_label: str = "agent trail",
    inside_label: str = "sample inside an obstacle",
) -> list[Any]:
    """Proxy artists for the legend, only for what is drawn.

    Parameters
    ----------
    margins, inside, obstacle_paths, failed, starts
        Whether keep-out circles, samples inside obstacles, paths of moving obstacles, failed
        agents and start markers are drawn. (The target density has its colour bar.)
    map_cells
        Whether a map's occupied cells are drawn (grey).
    obstacles
        Whether obstacles (red) are drawn.
    failed_marker
        The marker of a failed agent (``"X"`` in snapshots, a hollow ``"o"`` in animations).
    trail_label, inside_label
        The labels of the trails and of the samples inside obstacles.

    Returns
    -------
    list
        Artists with labels, for ``legend(handles=...)``.
    """
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    out: list[Any] = []
    if obstacles:
        out.append(Patch(facecolor=OBSTACLE_FACE, edgecolor=OBSTACLE_EDGE, label="obstacle"))
    if map_cells:
        out.append(Patch(facecolor=MAP_GREY, label="occupied map cell"))
    if margins:
        out.append(
            Patch(fill=False, edgecolor=OBSTACLE_EDGE, ls="--", label="keep-out (radius + margin)")
        )
    if obstacle_paths:
        out.append(Line2D([], [], color="red", alpha=0.35, lw=1.0, label="obstacle path"))
    out.append(Line2D([], [], color="0.3", lw=1.0, label=trail_label))
    if starts:
        out.append(Line2D([], [], ls="", marker="s", ms=5, mfc="white", mec="0.2", label="start"))
    out.append(Line2D([], [], ls="", marker="o", ms=6, mfc="0.5", mec="k", label="agent now"))
    if failed:
        out.append(
            Line2D(
                [],
                [],
                ls="",
                marker=failed_marker,
                ms=7,
                mfc="none",
                mec="0.45",
                label="failed agent",
            )
        )
    if inside:
        out.append(Line2D([], [], ls="", marker="x", ms=6, color=INSIDE_COLOR, label=inside_label))
    return out
