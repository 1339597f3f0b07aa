"""What ``ergocover run`` says about a finished run: its one-line report, its warnings and the
safety promise it broke (exit code 3).

All are plain functions of the summary, so that each message is tested on a constructed summary
rather than on a chaotic run that happens to produce it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

#: Exit code of ``ergocover run`` when a run that promised safety broke the promise.
BROKEN_PROMISE = 3


def report_line(s: Mapping[str, Any], name: str, dt: float, engine: str, folder: object) -> str:
    """The one-line report of a run.

    Parameters
    ----------
    s
        The run's summary (a :class:`~ergocover.sim.summary.Summary` or its dict).
    name
        The scenario's name.
    dt
        The step (s): a partial run's phi is at its last completed step, not at ``T``.
    engine
        The engine that ran (``"numpy"`` or ``"numba"``).
    folder
        Where the result was written.

    Returns
    -------
    str
        ``NAME: phi(T)=...  min clearance=...  inside obstacles=...  ...  -> FOLDER``.
    """
    clear = s["min_clearance"]
    done, planned = s["steps_completed"], s["steps_planned"]
    partial = "" if s["complete"] else f" PARTIAL ({done} of {planned} steps)"
    closest = s["min_agent_distance"]
    agents = (
        ""
        if closest is None or not math.isfinite(float(closest))
        else f"  closest agents={closest:.4f}"
    )
    at = "T" if s["complete"] else f"t={done * dt:.10g}"
    return (
        f"{name}{partial}: phi({at})={s['phi_final']:.3e}  min clearance="
        f"{'n/a' if clear is None else f'{clear:.4f}'}  inside obstacles="
        f"{s['samples_inside_obstacles']}{agents}  filter={s['safety_filter_acted']}  "
        f"wall={s['wall_time_s']:.2f}s  engine={engine}  -> {folder}"
    )


def run_warnings(s: Mapping[str, Any], smallest_margin: float, failures: int = 0) -> list[str]:
    """The warnings of a run's safety figures, each one line, in the order they are printed.

    Parameters
    ----------
    s
        The run's summary.
    smallest_margin
        The smallest obstacle margin (``inf`` with no obstacles).
    failures
        The run's ``fail`` events: with moving obstacles, a failed agent that cannot give way
        is the likely cause of samples inside an obstacle (and only then is it named).

    Returns
    -------
    list of str
        Empty for a run with nothing to report.
    """
    out: list[str] = []
    clear = s["min_clearance"]
    inside = s["samples_inside_obstacles"]
    if inside:
        cause = (
            "; a failed agent cannot give way to a moving obstacle"
            if failures and s.get("moving_obstacles")
            else ""
        )
        out.append(
            f"{inside} agent-steps inside an obstacle (min clearance {clear:.4g}; "
            f"agents reported cornered: {s['cornered']}){cause}; see summary.json and "
            "docs/method.md"
        )
    cornered = s["cornered"]
    if cornered and not inside:
        within = clear is not None and math.isfinite(smallest_margin) and clear < smallest_margin
        out.append(
            f"{cornered} agent-steps cornered (no candidate the safety filter "
            f"could prove clear of the moving obstacles); min clearance {clear:.4g}"
            + (f", inside the margin {smallest_margin:g}" if within else "")
            + "; see 'Moving obstacles' in docs/method.md"
        )
    below = s["samples_below_agent_keepout"]
    if s["pair_conflicts"] and not below:
        out.append(
            f"{s['pair_conflicts']} agent pairs the pair filter could not keep "
            "apart without sending an agent into an obstacle's path (none came closer "
            "than the keep-out); see 'Agents' in docs/method.md"
        )
    if below:
        # the documented exception among moving obstacles (docs/method.md): never silent
        out.append(
            f"{below} agent-steps closer than the agents' keep-out distance "
            f"(closest {s['min_agent_distance']:.4g}; pair conflicts the filter could not "
            f"resolve: {s['pair_conflicts']}); see 'Agents' in docs/method.md"
        )
    return out


def broken_promise(s: Mapping[str, Any], promised: bool) -> str | None:
    """The safety promises a run broke, as one line (``None``: every promise kept, or none made).

    A run with avoidance and the safety filter on promises that no agent it steers is ever inside
    an obstacle (circle, shape or wall) or outside the domain, and, with a keep-out between
    agents (``agent_keepout > 0``), that no two agents come closer than it. Breaking any of them
    is exit code :data:`BROKEN_PROMISE`; the baseline without avoidance promises nothing. A
    failed agent is not steered: a moving obstacle that runs over it
    (``failed_inside_obstacles``) is warned about (:func:`run_warnings`) but breaks no promise.

    Parameters
    ----------
    s
        The run's summary.
    promised
        Whether the run promised to be safe (``avoidance.enabled`` and
        ``avoidance.safety_filter``).

    Returns
    -------
    str or None
        ``"safety promise broken: ..."`` naming each broken promise with its count.
    """
    if not promised:
        return None
    broken: list[str] = []
    inside = int(s["samples_inside_obstacles"]) - int(s.get("failed_inside_obstacles", 0))
    if inside:
        clear = s["min_clearance"]
        at = "" if clear is None else f", min clearance {float(clear):.4g}"
        broken.append(f"{inside} agent-steps inside an obstacle{at}")
    outside = int(s["samples_outside_domain"])
    if outside:
        broken.append(f"{outside} agent-steps outside the domain")
    below = int(s["samples_below_agent_keepout"])
    keepout = float(s["agent_keepout"])
    if below and keepout > 0:
        closest = s["min_agent_distance"]
        at = "" if closest is None else f", closest {float(closest):.4g}"
        broken.append(f"{below} agent-steps closer than the agents' keep-out {keepout:g}{at}")
    if not broken:
        return None
    return (
        "safety promise broken (avoidance is on): "
        + "; ".join(broken)
        + "; see summary.json and docs/method.md"
    )
