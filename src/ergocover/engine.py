"""The simulation engine: explicit Euler steps of a controller and its dynamics.

Each step follows the authors' order (see the reference sheet): the controller adds ``f_k`` at
the current positions times ``dt`` to the running sums, computes ``B_j`` and the bounded control,
and the dynamics then moves the agents. The engine records every ``record_every`` steps, and
checks safety (clearance, domain) at *every* step, recorded or not.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ergocover import __version__
from ergocover.build import Problem
from ergocover.obstacles import clearance as clearance_matrix
from ergocover.results import Result
from ergocover.scenario import Scenario, dump_scenario

FloatArray = NDArray[np.float64]

ProgressFn = Callable[[int, int, float, float], None]


@dataclass
class StopFlag:
    """Set ``stop = True`` (e.g. from a signal handler) to end a run after the current step."""

    stop: bool = False


def record_steps(steps: int, every: int) -> NDArray[np.int_]:
    """The step indices that are recorded: ``0, every, 2 every, ...`` and always the last."""
    idx = np.arange(0, steps + 1, every)
    if idx[-1] != steps:
        idx = np.append(idx, steps)
    return idx


def loglog_slope(t: FloatArray, phi: FloatArray, t0: float, t1: float) -> float:
    """Least-squares slope of ``log phi`` against ``log t`` over ``[t0, t1]``."""
    sel = (t >= t0) & (t <= t1) & np.isfinite(phi) & (phi > 0)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(t[sel]), np.log(phi[sel]), 1)[0])


def phi_at(t: FloatArray, phi: FloatArray, when: float) -> float:
    """``phi`` at the recorded time closest to ``when``."""
    i = int(np.argmin(np.abs(t - when)))
    return float(phi[i])


def simulate(
    problem: Problem,
    progress: ProgressFn | None = None,
    stop: StopFlag | None = None,
    progress_every: int = 250,
) -> Result:
    """Run a problem to its duration (or until ``stop`` is set / Ctrl-C) and return the result.

    An interrupted run returns what it computed up to the last completed step, with
    ``summary["complete"] = False``.
    """
    s = problem.scenario
    sim = s.simulation
    dt = sim.dt
    steps = sim.steps
    ctrl = problem.controller
    dyn = problem.dynamics
    rec = record_steps(steps, sim.record_every)
    n_rec = rec.size
    x = problem.initial_positions.copy()
    n_agents, ndim = x.shape
    second = ctrl.order == 2
    v = (
        problem.initial_velocities.copy()
        if second and problem.initial_velocities is not None
        else np.zeros_like(x)
    )
    centers = problem.obstacles.centers
    radii = problem.obstacles.radii
    upper = problem.domain.upper

    positions = np.empty((n_rec, n_agents, ndim))
    controls = np.empty((n_rec - 1, n_agents, ndim))
    phi = np.full(n_rec, np.nan)
    clear = np.full(n_rec, np.inf)
    velocities = np.empty((n_rec, n_agents, ndim)) if second else None
    positions[0] = x
    if velocities is not None:
        velocities[0] = v
    max_speed = float(np.sqrt(np.einsum("ni,ni->n", v, v).max()))
    has_obs = radii.size > 0
    if has_obs:
        clear[0] = clearance_matrix(x, centers, radii).min()
    min_clear = clear[0]
    inside = 0
    outside = int((~np.all((x >= 0) & (x <= upper), axis=1)).sum())
    max_u = 0.0
    u_sum = np.zeros_like(x)
    k = 1
    done = 0
    interrupted = False
    t_start = time.perf_counter()
    try:
        for i in range(steps):
            if stop is not None and stop.stop:
                interrupted = True
                break
            if second:
                u = ctrl.step(x, v)
                x, v = dyn.step(x, v, u, dt)
                sp = float(np.einsum("ni,ni->n", v, v).max())
                if sp > max_speed * max_speed:
                    max_speed = float(np.sqrt(sp))
            else:
                u = ctrl.step(x)
                x = dyn.step(x, u, dt)
            done = i + 1
            u_sum += u
            un = float(np.max(np.einsum("ni,ni->n", u, u)))
            if un > max_u:
                max_u = un
            if has_obs:
                c = clearance_matrix(x, centers, radii)
                cmin = float(c.min())
                if cmin < min_clear:
                    min_clear = cmin
                if cmin < 0:
                    inside += int((c.min(axis=1) < 0).sum())
            if np.any(x < 0) or np.any(x > upper):
                outside += int((~np.all((x >= 0) & (x <= upper), axis=1)).sum())
            if done == rec[k]:
                positions[k] = x
                if velocities is not None:
                    velocities[k] = v
                controls[k - 1] = u_sum / (rec[k] - rec[k - 1])
                u_sum[...] = 0.0
                phi[k] = ctrl.phi
                clear[k] = cmin if has_obs else np.inf
                k += 1
            if progress is not None and done % progress_every == 0:
                progress(done, steps, done * dt, ctrl.phi)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - t_start
    if done != rec[k - 1]:  # keep the last completed step even if it was not due
        positions[k] = x
        if velocities is not None:
            velocities[k] = v
        controls[k - 1] = u_sum / (done - rec[k - 1])
        phi[k] = ctrl.phi
        clear[k] = float(clearance_matrix(x, centers, radii).min()) if has_obs else np.inf
        rec = rec.copy()
        rec[k] = done
        k += 1
    t = np.asarray(rec[:k] * dt, dtype=np.float64)
    result = Result(
        t=t,
        positions=positions[:k].copy(),
        controls=controls[: k - 1].copy(),
        phi=phi[:k].copy(),
        obstacle_centers=np.broadcast_to(centers, (k, *centers.shape)).copy(),
        obstacle_radii=radii.copy(),
        clearance=clear[:k].copy(),
        velocities=None if velocities is None else velocities[:k].copy(),
        density_grid=problem.density_grid,
        scenario_yaml=dump_scenario(resolved_scenario(problem)),
    )
    t_end = done * dt
    result.summary = {
        "scenario": s.name,
        "ergocover_version": __version__,
        "complete": (not interrupted) and done == steps,
        "dynamics": s.agents.dynamics,
        "n_agents": n_agents,
        "n_obstacles": int(radii.size),
        "steps_completed": done,
        "steps_planned": steps,
        "dt": dt,
        "t_final": t_end,
        "phi_final": float(ctrl.phi) if done else float("nan"),
        "phi_at": {
            f"{frac * sim.duration:g}": phi_at(t, result.phi, frac * sim.duration)
            for frac in (0.1, 0.5, 1.0)
            if done and frac * sim.duration <= t_end + 1e-12
        },
        "loglog_slope": loglog_slope(t, result.phi, 0.1 * sim.duration, sim.duration),
        "min_clearance": min_clear if has_obs else None,
        "samples_inside_obstacles": inside,
        "samples_outside_domain": outside,
        "max_control_norm": float(np.sqrt(max_u)),
        "control_bound": s.agents.f_max if second else s.agents.u_max,
        "safety_filter_acted": ctrl.stats.filter_acted,
        "safety_filter_held": ctrl.stats.filter_held,
        "fallback_directions": ctrl.stats.fallback,
        "wall_time_s": wall,
        "time_per_step_us": wall / max(done, 1) * 1e6,
    }
    if second:
        st = ctrl.stats
        result.summary.update(
            {
                "max_speed": max_speed,
                "speed_cap": float(ctrl.scaling.v_max),
                "force_cuts": st.force_cuts,
                "speed_caps": st.speed_caps,
                "tracking_steps": st.tracking,
                "max_force_requested": st.max_request,
                "s_star": [float(v) for v in ctrl.scaling.s_star],
            }
        )
    return result


def resolved_scenario(problem: Problem) -> Scenario:
    """The scenario with its random starts written out, so re-running it is exact."""
    s = problem.scenario
    agents = s.agents.model_copy(
        update={
            "positions": problem.initial_positions.tolist(),
            "count": int(problem.initial_positions.shape[0]),
        }
    )
    return s.model_copy(update={"agents": agents})
