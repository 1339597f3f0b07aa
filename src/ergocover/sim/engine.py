"""The simulation engine: explicit Euler steps of a controller and its dynamics.

Each step follows the authors' order (see the reference sheet): the controller adds ``f_k`` at
the current positions times ``dt`` to the running sums, computes ``B_j`` and the bounded control,
and the dynamics then moves the agents. The engine also

* moves the obstacles (their centres at ``t`` and ``t + dt`` go to the controller),
* applies agent events (an agent fails, or a new one joins) between steps,
* re-masks the target around moving obstacles in ``masked`` mode,
* records every ``record_every`` steps, while checking safety (clearance, domain) at *every*
  step, recorded or not; the records stream to a :mod:`~ergocover.sim.records` store in
  chunks (in memory, or ``.npy`` files on disk), so the memory does not grow with the duration,
* flags agents that make no net progress (stuck),
* and can be stopped (signal, flag) and resumed from a checkpoint bit for bit.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ergocover._version import __version__
from ergocover.control.avoidance import agent_pairs
from ergocover.control.blocks import BlockRecord, BlockStepper, kernel_of, write_record
from ergocover.control.contract import (
    ControllerStats,
    Observation,
    has_obstacles,
    unproven_counts,
    unproven_quiet,
    warn_unproven,
)
from ergocover.control.dynamics import DoubleIntegrator, SingleIntegrator
from ergocover.core._tolerances import PREFILTER_SLACK
from ergocover.core.densities import mu_coefficients
from ergocover.core.errors import OutputError
from ergocover.geometry.masking import masked_density
from ergocover.geometry.obstacles import clearance as clearance_matrix
from ergocover.sim._events import EventSteps
from ergocover.sim.problem import Problem, check_consistent
from ergocover.sim.records import (
    MERGE_BYTES,
    MemoryStore,
    NpyStore,
    RecordBuffer,
    RecordStore,
    check_record_size,
    chunk_capacity,
    record_bytes,
    record_count,
    record_fields,
)
from ergocover.sim.results import Result, save_result
from ergocover.sim.summary import Summary

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

ProgressFn = Callable[[int, int, float, float], None]
CheckpointFn = Callable[[dict[str, Any]], None]


@dataclass
class StopFlag:
    """Set ``stop = True`` (e.g. from a signal handler) to end a run after the current step.

    Parameters
    ----------
    stop
        Whether the run should end.
    """

    stop: bool = False


def record_steps(steps: int, every: int) -> NDArray[np.int_]:
    """The step indices that are recorded.

    Parameters
    ----------
    steps
        Steps of the run.
    every
        Recording interval in steps.

    Returns
    -------
    NDArray[int]
        ``0, every, 2 every, ...`` and always ``steps`` itself.

    Examples
    --------
    >>> record_steps(10, 4).tolist()
    [0, 4, 8, 10]
    """
    idx = np.arange(0, steps + 1, every)
    if idx[-1] != steps:
        idx = np.append(idx, steps)
    return idx


def loglog_slope(t: FloatArray, phi: FloatArray, t0: float, t1: float) -> float:
    """Least-squares slope of ``log phi`` against ``log t`` over a time window.

    Parameters
    ----------
    t, phi
        Recorded times and metric values.
    t0, t1
        The window ``[t0, t1]``.

    Returns
    -------
    float
        The slope; ``nan`` with fewer than two positive finite samples in the window.
    """
    sel = (t >= t0) & (t <= t1) & np.isfinite(phi) & (phi > 0)
    if sel.sum() < 2:
        return float("nan")
    return float(np.polyfit(np.log(t[sel]), np.log(phi[sel]), 1)[0])


def phi_at(t: FloatArray, phi: FloatArray, when: float) -> float:
    """The metric at the recorded time closest to a given one.

    Parameters
    ----------
    t, phi
        Recorded times and metric values.
    when
        The time wanted.

    Returns
    -------
    float
        ``phi`` at the nearest recorded time.
    """
    i = int(np.argmin(np.abs(t - when)))
    return float(phi[i])


# Scalars of the engine state saved in checkpoints (arrays are listed in _ARRAYS). The records
# are not state: they are in the record store (a memory store's history is added under
# "records." keys, see Simulation.state).
_SCALARS = (
    "done",
    "k",
    "min_clear",
    "inside",
    "inside_failed",
    "outside",
    "max_u2",
    "max_speed",
    "stuck_events",
    "cornered",
    "wall",
    "min_agent",
    "below_agent",
    "join_delays",
)
# Scalars added after checkpoints were first written (absent from older ones).
_NEWER_SCALARS = frozenset({"inside_failed"})
_ARRAYS = ("x", "v", "active", "u_sum", "anchor", "pending")
# Record arrays of the checkpoints of earlier versions (the whole history), by store name.
_LEGACY = {
    "positions": "positions",
    "velocities": "velocities",
    "controls": "controls",
    "phi": "phi",
    "clear": "clearance",
    "agent_dist": "agent_distance",
    "centers": "obstacle_centers",
    "active_rec": "agent_active",
    "shape_rec": "shape_offsets",
}
# Elements of the largest temporary of the block checks ((steps, agents, obstacles, n) offsets).
_CHECK_ELEMENTS = 2**18


class Simulation(EventSteps):
    """One run of a :class:`~ergocover.sim.problem.Problem`, resumable.

    Use :meth:`run` to advance to the end (or until stopped) and :meth:`result` for the
    recorded arrays; :meth:`state` / :meth:`from_state` checkpoint and restore everything, so
    that an interrupted and resumed run equals an uninterrupted one bit for bit.

    Parameters
    ----------
    problem
        What to run: controller, dynamics, obstacles, initial state and settings.
    records
        A folder for the records (:class:`~ergocover.sim.records.NpyStore`: appended ``.npy``
        files, so the memory stays flat whatever the duration, and checkpoints hold the state
        only), or ``None`` to keep them in memory.
    chunk_records
        Records kept in memory before they go to the store (default: about
        :data:`~ergocover.sim.records.CHUNK_BYTES` of them). The result does not depend on it.
    """

    def __init__(
        self, problem: Problem, records: Path | None = None, chunk_records: int | None = None
    ) -> None:
        self._init(problem, records, True, chunk_records)

    def _init(
        self, problem: Problem, records: Path | None, fresh: bool, chunk_records: int | None
    ) -> None:
        check_consistent(problem)  # a controller's dt may have been set after the problem
        self.problem = problem
        cfg = problem.config
        self.config = cfg
        self.dt = cfg.dt
        self.steps = cfg.steps
        self.ctrl = problem.controller
        # the compiled engine keeps its safety bookkeeping in compiled code too (the same
        # checks, the same numbers to rounding); the numpy engine stays numpy
        self._kernel = _compiled_kernel() if kernel_of(self.ctrl) == "numba" else None
        # whether the dynamics has a velocity state of its own (recorded, speed-checked)
        self.second = problem.dynamics.has_velocity
        self.every = cfg.record_every
        n_rec = record_count(self.steps, self.every)
        n_total = problem.total_agents
        n = problem.domain.ndim
        n0 = problem.initial_positions.shape[0]
        m = len(problem.obstacles)
        activity = bool(problem.events)
        shapes = problem.shapes
        self._shapes = shapes if shapes is not None and len(shapes) else None
        motion_s = problem.shape_motion
        self._shapes_moving = self._shapes is not None and motion_s is not None and motion_s.moving
        # moving shapes: their translations are recorded (shape_offsets)
        moving_shapes = self._shapes if self._shapes_moving else None
        self._n_shapes = len(moving_shapes) if moving_shapes is not None else 0
        check_record_size(
            record_bytes(n_rec, n_total, n, m, self.second, activity, self._n_shapes),
            n_rec,
            self.every,
        )
        self.fields = record_fields(n_total, n, m, self.second, activity, self._n_shapes)
        cap = chunk_capacity(self.fields) if chunk_records is None else max(1, chunk_records)
        # a run whose records all fit never fills its window: nothing is written before the end
        self.buf = RecordBuffer(self.fields, min(cap, n_rec + 1))
        self.store: RecordStore = (
            MemoryStore(self.fields)
            if records is None
            else NpyStore(records, self.fields, fresh=fresh)
        )
        # whether the store ends with the extra record of a partial result (see result())
        self._provisional = False
        self.x = np.full((n_total, n), np.nan)
        self.x[:n0] = problem.initial_positions
        self.v = np.zeros((n_total, n))
        if problem.initial_velocities is not None:
            self.v[:n0] = problem.initial_velocities
        self.active = np.zeros(n_total, dtype=bool)
        self.active[:n0] = True
        self.u_sum = np.zeros((n_total, n))
        self.anchor = self.x.copy()
        self.done = 0
        self.k = 1
        self.inside = 0
        self.inside_failed = 0  # of which failed (parked) agents
        self.outside = 0
        self.max_u2 = 0.0
        self.stuck_events = 0
        # steps taken by the compiled engine loop (the controller's run_block), for diagnostics
        self.block_steps = 0
        self.cornered = 0
        self.wall = 0.0
        self._window = cfg.stuck_window
        # steps checked together: up to 64, fewer for large teams (buffers of ~8 MB at most)
        self._block = int(max(1, min(64, 2**20 // max(1, n_total * n))))
        self._nbuf = 0
        self._last_block_clearance = np.zeros(0)
        self._last_block_agent = np.zeros(0)
        self.min_agent = float("inf")
        self.below_agent = 0
        self.join_delays = 0
        # indices into problem.events of joins waiting for a free place, in agent order
        self.pending = np.zeros(0, dtype=np.int64)
        self._event_index = {id(e): i for i, e in enumerate(problem.events)}
        self._events: dict[int, list[Any]] = {e.step: [] for e in problem.events}
        for e in problem.events:
            self._events[e.step].append(e)
        self._apply_events(0)
        c0 = self._centers(0.0)
        rows = self.buf.rows
        rows["t"][0] = 0.0
        rows["positions"][0] = self.x
        if self.second:
            rows["velocities"][0] = self.v
        rows["obstacle_centers"][0] = c0
        if activity:
            rows["agent_active"][0] = self.active
        if self._shapes_moving:
            rows["shape_offsets"][0] = self._offsets(0.0)
        self.min_clear = self._clearance(self.x[self.active], c0, self._offsets(0.0))
        rows["clearance"][0] = self.min_clear
        d0 = self._agent_distances(self.x[self.active][None], self._parked())[0]
        rows["agent_distance"][0] = d0
        self.min_agent = float(d0)
        x0 = self.x[self.active]
        self.outside = int((~problem.domain.contains(x0)).sum())
        self.max_speed = float(np.sqrt(np.einsum("ni,ni->n", self.v, self.v).max(initial=0.0)))

    # ------------------------------------------------------------------ helpers
    def _centers(self, t: float) -> FloatArray:
        p = self.problem
        if p.moving:
            assert p.motion is not None
            return p.motion.centers(t)
        return p.obstacles.centers

    def _offsets(self, t: float) -> FloatArray | None:
        """Translations of the moving shapes at ``t`` (``None``: static or no shapes)."""
        return self.problem.shape_offsets(t) if self._shapes_moving else None

    def _clearance(
        self, x: FloatArray, centers: FloatArray, offsets: FloatArray | None = None
    ) -> float:
        radii = self.problem.obstacles.radii
        out = float("inf")
        if radii.size and x.shape[0]:
            out = float(clearance_matrix(x, centers, radii).min())
        if self._shapes is not None and x.shape[0]:
            d, _ = self._shapes.distance_normal(x, offsets)
            out = min(out, float(d.min()))
        return out

    def _shape_distances(self, x: FloatArray, offsets: FloatArray | None) -> FloatArray:
        """``(T, N)`` smallest signed distance to a shape; ``offsets`` ``(T, S, n)`` or None."""
        shapes = self._shapes
        assert shapes is not None
        n_steps, n_agents, n = x.shape
        flat = x.reshape(-1, n)
        out = np.full(flat.shape[0], np.inf)
        for i, it in enumerate(shapes.items):
            if offsets is None:
                pts = flat
            else:
                pts = (x - offsets[:, None, i, :]).reshape(-1, n)
            out = np.minimum(out, it.shape.distance(pts))
        return out.reshape(n_steps, n_agents)

    def _remask(self, t: float) -> None:
        p = self.problem
        assert p.motion is not None and p.base_density is not None
        moving = np.array([mm.moves for mm in p.motion.models], dtype=bool)
        c = p.motion.centers(t)
        dens = masked_density(p.base_density, c[moving], p.obstacles.radii[moving])
        res = self.config.remask_resolution
        self.ctrl.metric.set_target(mu_coefficients(dens, p.basis, res))

    # ------------------------------------------------------------------ stepping
    def run(
        self,
        progress: ProgressFn | None = None,
        stop: StopFlag | None = None,
        checkpoint: CheckpointFn | None = None,
        checkpoint_every: int = 0,
        progress_every: int = 250,
    ) -> bool:
        """Advance until the end or until stopped; returns whether the run is complete.

        Parameters
        ----------
        progress
            Called as ``progress(done, steps, t, phi)`` every ``progress_every`` steps.
        stop
            Set ``stop.stop = True`` (e.g. from a signal handler) to end after the current step.
        checkpoint
            Called with :meth:`state` every ``checkpoint_every`` steps.
        checkpoint_every
            Steps between checkpoints (0: none).
        progress_every
            Steps between progress calls.

        Returns
        -------
        bool
            Whether every planned step is done.

        Notes
        -----
        A ``KeyboardInterrupt`` is not swallowed: the caller (the CLI) owns signals. The state
        stays consistent up to the last completed step, so :meth:`result` still works after one.
        """
        ctrl = self.ctrl
        stats = getattr(ctrl, "stats", None)
        before = unproven_counts(stats) if isinstance(stats, ControllerStats) else None
        first = self.done + 1
        # one report for the run instead of one per step (summary.json has the counts)
        with unproven_quiet(ctrl):
            complete = self._run(progress, stop, checkpoint, checkpoint_every, progress_every)
        stats = getattr(ctrl, "stats", None)
        if before is not None and isinstance(stats, ControllerStats):
            warn_unproven(
                stats,
                before,
                f"steps {first}-{self.done}",
                "agent-step",
                "slow the obstacles down or widen the bands or margins (summary.json has the "
                "counts; see 'Moving obstacles' in docs/method.md)",
                obstacles=has_obstacles(ctrl),
            )
        return complete

    def _run(
        self,
        progress: ProgressFn | None,
        stop: StopFlag | None,
        checkpoint: CheckpointFn | None,
        checkpoint_every: int,
        progress_every: int,
    ) -> bool:
        """:meth:`run` inside its report of steps not proven safe."""
        p = self.problem
        cfg = self.config
        dt = self.dt
        ctrl = self.ctrl
        dyn = p.dynamics
        radii = p.obstacles.radii
        remask_every = cfg.remask_every if p.moving else None
        every = self.every
        n_steps = self.steps
        moving = p.moving
        motion = p.motion
        second = self.second
        # without events every agent is active all the time: skip the index gathers
        everyone = not self._events
        every_step = every == 1  # as the compiled loops and write_record decide
        block = self._block
        n_agents, ndim = self.x.shape
        bx = self._bx = np.empty((block, n_agents, ndim))
        bu = self._bu = np.empty((block, n_agents, ndim))
        bv = self._bv = np.empty((block, n_agents, ndim)) if second else bx[:0]
        bc = self._bc = np.empty((block, radii.size, ndim)) if moving else bx[:0]
        shapes_moving = self._shapes_moving
        n_sh = self._n_shapes
        self._bs = np.empty((block, n_sh, ndim)) if shapes_moving else bx[:0]
        s_now: FloatArray | None = None
        s_next: FloatArray | None = None
        s_vel: FloatArray | None = None
        brec = self._brec = np.empty(block, dtype=np.int64)
        self._nbuf = 0
        static_centers = p.obstacles.centers
        # static obstacles: None tells the controller to use its own centres
        c_now: FloatArray | None = None
        c_next: FloatArray | None = None
        c_vel: FloatArray | None = None
        if self._provisional:  # drop the extra record of a partial result() before going on
            self.store.truncate(self.buf.base)
            self._provisional = False
        buf = self.buf
        cap = buf.capacity
        rows = buf.rows
        r_t, r_pos, r_ctl, r_phi = rows["t"], rows["positions"], rows["controls"], rows["phi"]
        r_vel = rows["velocities"] if second else r_pos
        r_cen = rows["obstacle_centers"]
        # the step of the next record: 0, every, 2 every, ... and always the last step
        due = min(self.k * every, n_steps)
        # the compiled engine loop: circles, every agent active (both orders); with events,
        # between them, while every agent is active and no join waits
        event_steps = np.array(sorted(self._events), dtype=np.int64)
        blocks = (
            n_sh == 0
            and isinstance(dyn, DoubleIntegrator if second else SingleIntegrator)
            and isinstance(ctrl, BlockStepper)
            and ctrl.runs_blocks
        )
        rec = BlockRecord(
            every=every,
            n_steps=n_steps,
            cap=cap,
            u_sum=self.u_sum,
            r_t=r_t,
            r_pos=r_pos,
            r_ctl=r_ctl,
            r_phi=r_phi,
            r_vel=r_vel,
            r_cen=r_cen,
            bx=bx,
            bu=bu,
            bv=bv,
            bc=bc,
            brec=brec,
        )
        retry, backoff = 0, 1
        t_start = time.perf_counter()
        try:
            while self.done < self.steps:
                if stop is not None and stop.stop:
                    break
                i = self.done
                t = i * dt
                if remask_every is not None and i % remask_every == 0 and i > 0:
                    self._remask(t)
                if blocks and i >= retry and (everyone or self._may_block()):
                    limit = self._block_limit(
                        i,
                        None if everyone else event_steps,
                        remask_every,
                        progress_every if progress is not None else 0,
                        checkpoint_every if checkpoint is not None else 0,
                    )
                    rec.start(i, self.k, buf.base, self._nbuf)
                    x = self.x if self.x.flags.c_contiguous else np.ascontiguousarray(self.x)
                    if second:
                        v = self.v if self.v.flags.c_contiguous else np.ascontiguousarray(self.v)
                        rec.v = v
                    taken = 0
                    k_next = self.k
                    if limit > 0 and moving:
                        # the obstacles' centres over the block, as the per-step path takes them
                        assert motion is not None
                        times = [(i + j) * dt for j in range(limit)]
                        rec.c_now = np.array([motion.centers(tj) for tj in times])
                        rec.c_next = np.array([motion.centers(tj + dt) for tj in times])
                        if second:  # and their velocities, for the braking filter
                            rec.c_vel = np.array([motion.velocities(tj) for tj in times])
                    if limit > 0:
                        assert isinstance(ctrl, BlockStepper)
                        taken, k_next = ctrl.run_block(x, limit, rec)
                    if taken and "agent_active" in buf.rows:
                        buf.rows["agent_active"][self.k - buf.base : k_next - buf.base] = True
                    if taken:
                        self.block_steps += taken
                        self.x = x
                        if second:
                            self.v = v
                        self.k = k_next
                        self.done = done = i + taken
                        self._nbuf += taken
                        if self._nbuf == block:
                            self._flush()
                        due = min(self.k * every, n_steps)
                        if self.k - buf.base == cap:
                            self._write_records()
                        t_start = self._between_steps(
                            done, progress, progress_every, checkpoint, checkpoint_every, t_start
                        )
                        backoff = 1
                        continue
                    if limit > 0:
                        # the next step needs the full path (agents close to each other or to
                        # an obstacle): try again after a while, later each time it fails again
                        retry = i + backoff
                        backoff = min(2 * backoff, 64)
                if everyone:
                    x = self.x
                    v = self.v
                else:
                    ids = np.flatnonzero(self.active)
                    x = self.x[ids]
                    v = self.v[ids]
                if moving:
                    assert motion is not None
                    c_now = motion.centers(t)
                    c_next = motion.centers(t + dt)
                    c_vel = motion.velocities(t)
                if shapes_moving:
                    assert p.shape_motion is not None
                    s_now = self._offsets(t)
                    s_next = self._offsets(t + dt)
                    s_vel = p.shape_motion.velocities(t)
                u = ctrl.step(
                    Observation(
                        positions=x,
                        velocities=v,
                        obstacle_centers=c_now,
                        obstacle_velocities=c_vel,
                        next_obstacle_centers=c_next,
                        parked_agents=None if everyone else self._parked(),
                        shape_offsets=s_now,
                        next_shape_offsets=s_next,
                        shape_velocities=s_vel,
                        parked_velocities=None if everyone or not second else self._parked(True),
                    )
                )
                x, v = dyn.advance(x, v, u, dt)
                if second and not everyone:
                    self._brake_failed()
                if everyone:
                    self.x = x
                    self.v = v
                    if not every_step:
                        self.u_sum += u
                else:
                    self.x[ids] = x
                    self.v[ids] = v
                    self.u_sum[ids] += u
                self.done = done = i + 1
                k = self.k
                recorded = done == due
                c_end = static_centers if c_next is None else c_next
                if everyone:
                    self._lean_step(done, k, recorded, x, u, v, c_end, s_next)
                else:
                    self._full_step(done, k, recorded, x, u, v, c_end, s_next)
                if recorded:
                    due = min(self.k * every, n_steps)
                    if self.k - buf.base == cap:
                        self._write_records()  # a full window goes to the store
                t_start = self._between_steps(
                    done, progress, progress_every, checkpoint, checkpoint_every, t_start
                )
        finally:
            self._flush()
            self.wall += time.perf_counter() - t_start
        return self.done == self.steps

    def _block_limit(
        self,
        i: int,
        event_steps: IntArray | None,
        remask_every: int | None,
        progress_every: int,
        checkpoint_every: int,
    ) -> int:
        """How many steps the block starting after step ``i`` may take: it ends where the
        per-step path does something between steps (records flushed, the stuck window, events,
        a re-mask, progress, a checkpoint; 0 for the last two: none)."""
        limit = min(self.steps - i, self._block - self._nbuf, self._window - i % self._window)
        if event_steps is not None:  # the steps after which events apply take the full path
            later = event_steps[np.searchsorted(event_steps, i + 1) :]
            if later.size:
                limit = min(limit, int(later[0]) - i - 1)
        for every in (remask_every or 0, progress_every, checkpoint_every):
            if every:
                limit = min(limit, every - i % every)
        return limit

    def _lean_step(
        self,
        done: int,
        k: int,
        recorded: bool,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray,
        c_end: FloatArray,
        s_next: FloatArray | None,
    ) -> None:
        """After a step of the whole team: its record (if due) and its place in the block of
        steps whose safety is checked at once (:meth:`_flush`)."""
        second, moving, shapes_moving = self.second, self.problem.moving, self._shapes_moving
        if recorded:
            # lean record: the clearance comes with the flush; static obstacle centres are
            # filled in when the window is written
            rows = self.buf.rows
            r = k - self.buf.base
            write_record(
                rows["t"],
                rows["positions"],
                rows["controls"],
                r,
                done,
                self.dt,
                x,
                u,
                self.u_sum,
                self.every,
                k,
                self.steps,
            )
            if second:
                rows["velocities"][r] = v
            rows["phi"][r] = self.ctrl.phi
            if moving:
                rows["obstacle_centers"][r] = c_end
            if shapes_moving:
                rows["shape_offsets"][r] = s_next
            self.k = k + 1
        # safety bookkeeping in blocks of steps: one vectorised check per block
        j = self._nbuf
        self._bx[j] = x
        self._bu[j] = u
        if second:
            self._bv[j] = v
        if moving:
            self._bc[j] = c_end
        if shapes_moving:
            self._bs[j] = s_next
        self._brec[j] = k if recorded else -1
        self._nbuf = j + 1
        if j + 1 == self._block:
            self._flush()  # also fills in the clearance of the records above

    def _full_step(
        self,
        done: int,
        k: int,
        recorded: bool,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray,
        c_end: FloatArray,
        s_next: FloatArray | None,
    ) -> None:
        """After a step of the active agents: its checks, the events due, and its record."""
        cmin, amin = self._check_step(x, u, v if self.second else None, c_end, s_next)
        if (done in self._events or self.pending.size) and self._apply_events(done):
            # the record shows the team after the events (a joined agent, a failed pair); the
            # step itself was checked above, before them
            cmin = self._clearance(self.x[self.active], c_end, s_next)
            amin = self._agent_distances(self.x[self.active][None], self._parked(), count=False)[0]
            self.min_agent = min(self.min_agent, float(amin))
        if recorded:
            self._record(k, cmin, amin, c_end, done - min((k - 1) * self.every, self.steps))
            if self._shapes_moving:
                self.buf.rows["shape_offsets"][k - self.buf.base] = s_next
            self.k = k + 1

    def _between_steps(
        self,
        done: int,
        progress: ProgressFn | None,
        progress_every: int,
        checkpoint: CheckpointFn | None,
        checkpoint_every: int,
        t_start: float,
    ) -> float:
        """What happens after step ``done``: the stuck window, progress, checkpoints.

        Returns the start of the wall clock (a checkpoint's own time is not counted).
        """
        if done % self._window == 0:
            moved = self.x - self.anchor
            stuck_r2 = self.config.stuck_radius**2
            still = self.active & (np.einsum("ni,ni->n", moved, moved) < stuck_r2)
            self.stuck_events += int(still.sum())
            self.anchor = self.x.copy()
            if self.config.escape:
                # escape mode for the next window (order of the active agents)
                self.ctrl.set_escaping(still[self.active] if still.any() else None)
        if progress is not None and done % progress_every == 0:
            progress(done, self.steps, done * self.dt, self.ctrl.phi)
        if (
            checkpoint is not None
            and checkpoint_every
            and (done % checkpoint_every == 0 and done < self.steps)
        ):
            self.wall += time.perf_counter() - t_start
            t_start = time.perf_counter()
            checkpoint(self.state())
        return t_start

    def _check_step(
        self,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray | None,
        centers: FloatArray,
        offsets: FloatArray | None = None,
    ) -> tuple[float, float]:
        """Bookkeeping of one step; returns its clearance and its minimum agent distance."""
        self._check_block(
            x[None],
            u[None],
            None if v is None else v[None],
            centers[None],
            self._parked(),
            None if offsets is None else offsets[None],
        )
        return float(self._last_block_clearance[0]), float(self._last_block_agent[0])

    def _flush(self) -> None:
        """Check the buffered steps of the current block (see :meth:`_check_block`)."""
        j = self._nbuf
        if j == 0:
            return
        self._nbuf = 0
        centers = self._bc[:j] if self.problem.moving else self.problem.obstacles.centers[None]
        self._check_block(
            self._bx[:j],
            self._bu[:j],
            self._bv[:j] if self.second else None,
            centers,
            offsets=self._bs[:j] if self._shapes_moving else None,
        )
        rec = self._brec[:j]
        sel = rec >= 0
        row = rec[sel] - self.buf.base  # every pending record is in the current window
        self.buf.rows["clearance"][row] = self._last_block_clearance[sel]
        self.buf.rows["agent_distance"][row] = self._last_block_agent[sel]

    def _window_rows(self) -> dict[str, NDArray[Any]]:
        """The records of the window, complete (their steps checked, constant centres in)."""
        self._flush()  # fills in the clearances of the window's records
        buf = self.buf
        if not self.problem.moving:  # lean records leave the constant centres out
            buf.rows["obstacle_centers"][: self.k - buf.base] = self.problem.obstacles.centers
        return self._user_frame(buf.chunk(self.k))

    def _user_frame(self, rows: dict[str, NDArray[Any]]) -> dict[str, NDArray[Any]]:
        """``rows`` in the user's frame (a map's ``origin``); the engine works from ``0``.

        Copies the shifted arrays, so the window itself stays in the engine's frame.
        """
        origin = self.problem.origin
        if origin is None:
            return rows
        shift = np.asarray(origin, dtype=np.float64)
        out = dict(rows)
        for name in ("positions", "obstacle_centers"):
            out[name] = rows[name] + shift
        return out

    def _write_records(self) -> None:
        """Append the records of the window to the store."""
        chunk = self._window_rows()
        if self._provisional:
            self.store.truncate(self.buf.base)
            self._provisional = False
        if self.k == self.buf.base:
            return
        self.store.append(chunk)
        self.buf.base = self.k

    def _agent_distances(
        self, x: FloatArray, parked: FloatArray | None, count: bool = True
    ) -> FloatArray:
        """Per step, the smallest distance between two agents (active, or active and parked).

        ``x`` has shape ``(T, N, n)``; returns ``(T,)``, ``inf`` with fewer than two agents.
        Small teams compare all pairs of a block at once; large ones search a cell grid per
        step (:func:`closest_pair`: ``O(N)`` time and memory at a bounded density).
        """
        n_steps, n_agents, _ = x.shape
        n_parked = 0 if parked is None else parked.shape[0]
        if n_agents == 0 or n_agents + n_parked < 2:
            return np.full(n_steps, np.inf)
        if parked is not None:
            x = np.concatenate([x, np.broadcast_to(parked, (n_steps, *parked.shape))], axis=1)
        total = n_agents + n_parked
        kernel = self._kernel
        if total <= 32 and kernel is not None:
            per_step, below = kernel.block_agent_distances(
                np.ascontiguousarray(x, dtype=np.float64), n_agents, self.config.agent_keepout
            )
            if count and below:
                self.below_agent += int(below)
            return np.asarray(per_step)
        if total <= 32:
            diff = x[:, :, None, :] - x[:, None, :, :]
            d2 = np.einsum("tabi,tabi->tab", diff, diff)
            d2[:, np.arange(total), np.arange(total)] = np.inf
            if n_parked:  # two parked agents are not a pair of the team
                d2[:, n_agents:, n_agents:] = np.inf
            nearest = np.sqrt(d2.min(axis=2))
        else:
            keep = self.config.agent_keepout
            upper = self.problem.domain.upper
            # the compiled engine's bookkeeping on its grid (the same numbers)
            compiled = kernel is not None
            per_step = np.empty(n_steps)
            below = 0
            for t in range(n_steps):
                per_step[t], close = closest_pair(x[t], n_agents, keep, upper, compiled)
                below += close
            if count:
                self.below_agent += below
            return per_step
        per_step = nearest.min(axis=1)
        keep = self.config.agent_keepout
        if count and keep > 0 and per_step.min() < keep:
            self.below_agent += int((nearest < keep).sum())
        return np.asarray(per_step)

    def _check_block(
        self,
        x: FloatArray,
        u: FloatArray,
        v: FloatArray | None,
        centers: FloatArray,
        parked: FloatArray | None = None,
        offsets: FloatArray | None = None,
    ) -> None:
        """Clearance, samples inside obstacles / outside the domain, largest control and speed.

        ``x``, ``u``, ``v`` have shape ``(T, N, n)`` for ``T`` steps and ``centers`` ``(T or 1,
        M, n)``; ``parked`` ``(P, n)`` are failed agents, whose clearance and samples inside
        count too (a moving obstacle can run over an agent that cannot move). Computed from the
        positions alone, independently of the controller.
        """
        agent = self._agent_distances(x, parked)
        self._last_block_agent = agent
        self.min_agent = min(self.min_agent, float(agent.min(initial=np.inf)))
        radii = self.problem.obstacles.radii
        upper = self.problem.domain.upper
        if u.size:
            self.max_u2 = max(self.max_u2, float(np.einsum("tni,tni->tn", u, u).max()))
        if v is not None and v.size:
            speed2 = float(np.einsum("tni,tni->tn", v, v).max())
            self.max_speed = max(self.max_speed, float(np.sqrt(speed2)))
        out = (x < 0.0) | (x > upper)
        if out.any():
            self.outside += int(out.any(axis=2).sum())
        kernel = self._kernel
        if radii.size and x.shape[1] and kernel is not None:
            per_step, inside = kernel.block_clearance(
                np.ascontiguousarray(x, dtype=np.float64),
                np.ascontiguousarray(centers, dtype=np.float64),
                np.ascontiguousarray(radii, dtype=np.float64),
            )
            self.min_clear = min(self.min_clear, float(per_step.min()))
            if per_step.min() < 0:
                self.inside += int(inside)
            self._last_block_clearance = per_step
        elif radii.size and x.shape[1]:
            # (T, N, M, n) offsets in slices of agents: memory bounded for large teams (the
            # minimum over agents does not depend on the slicing)
            n_steps, n_agents = x.shape[:2]
            width = max(1, _CHECK_ELEMENTS // (n_steps * radii.size * x.shape[2]))
            nearest2 = np.full((n_steps, radii.size), np.inf)
            r2 = radii * radii
            inside = 0
            for lo in range(0, n_agents, width):
                diff = x[:, lo : lo + width, None, :] - centers[:, None, :, :]
                d2 = np.einsum("tnmi,tnmi->tnm", diff, diff)
                slice_min = d2.min(axis=1)
                np.minimum(nearest2, slice_min, out=nearest2)
                if np.any(slice_min < r2):  # rare: count the samples inside
                    inside += int((d2 < r2).any(axis=2).sum())
            per_step = (np.sqrt(nearest2) - radii).min(axis=1)
            self.min_clear = min(self.min_clear, float(per_step.min()))
            if per_step.min() < 0:
                self.inside += inside
            self._last_block_clearance = per_step
        else:
            self._last_block_clearance = np.full(x.shape[0], np.inf)
        if parked is not None and parked.shape[0] and radii.size:
            # failed agents cannot give way: a moving obstacle that runs over one is counted
            # and shown, not hidden behind the active agents' clearance
            diff = parked[None, :, None, :] - centers[:, None, :, :]
            gap = np.sqrt(np.einsum("tpmi,tpmi->tpm", diff, diff)) - radii  # (T or 1, P, M)
            per_parked = np.broadcast_to(gap.min(axis=(1, 2)), (x.shape[0],))
            self._last_block_clearance = np.minimum(self._last_block_clearance, per_parked)
            self.min_clear = min(self.min_clear, float(per_parked.min()))
            hit = np.broadcast_to((gap < 0).any(axis=2).sum(axis=1), (x.shape[0],))
            self.inside += int(hit.sum())
            self.inside_failed += int(hit.sum())
        if self._shapes is not None and x.shape[1]:
            # shaped obstacles and maps: the signed distance of every sample
            d = self._shape_distances(x, offsets)
            per = d.min(axis=1)
            self.min_clear = min(self.min_clear, float(per.min()))
            self.inside += int((d < 0).sum())
            self._last_block_clearance = np.minimum(self._last_block_clearance, per)

    def _record(self, k: int, cmin: float, amin: float, centers: FloatArray, span: int) -> None:
        rows = self.buf.rows
        r = k - self.buf.base
        rows["t"][r] = self.done * self.dt
        rows["positions"][r] = self.x
        if self.second:
            rows["velocities"][r] = self.v
        # mean control per agent over the interval; NaN for agents inactive at its end
        ctl = rows["controls"][r]
        np.divide(self.u_sum, span, out=ctl)
        if not self.active.all():
            ctl[~self.active] = np.nan
        self.u_sum[...] = 0.0
        rows["phi"][r] = self.ctrl.phi
        rows["clearance"][r] = cmin
        rows["agent_distance"][r] = amin
        rows["obstacle_centers"][r] = centers
        if "agent_active" in rows:
            rows["agent_active"][r] = self.active

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        """Everything needed to continue this run exactly (numpy arrays and scalars).

        The records written so far are not part of it when they are on disk (the ``records``
        folder of :class:`Simulation`): the state is then a few arrays of the size of the
        team and the controller's coefficients, whatever the duration. A run that keeps its
        records in memory adds them under ``records.`` keys (they have no other copy).

        Returns
        -------
        dict
            The engine's arrays and scalars, and the controller's
            :meth:`~ergocover.control.contract.Controller.state` under ``ctrl.`` keys.
        """
        self._write_records()  # the state refers to the records up to self.k
        if isinstance(self.store, NpyStore):
            self.store.sync()
        out: dict[str, Any] = {name: np.asarray(getattr(self, name)) for name in _ARRAYS}
        out.update({name: np.asarray(getattr(self, name)) for name in _SCALARS})
        out.update({f"ctrl.{k}": v for k, v in self.ctrl.state().items()})
        if isinstance(self.store, MemoryStore):
            out.update({f"records.{k}": v for k, v in self.store.state().items()})
        return out

    @classmethod
    def from_state(
        cls,
        problem: Problem,
        state: dict[str, Any],
        records: Path | None = None,
        chunk_records: int | None = None,
    ) -> Simulation:
        """A simulation continuing from :meth:`state`.

        Parameters
        ----------
        problem
            The same problem the state was saved from.
        state
            The output of :meth:`state` (e.g. read back from ``checkpoint.npz``).
        records
            The records folder the saved run wrote to (its files are cut back to the state's
            record count; later records of the interrupted run are dropped), or ``None`` for
            records in memory (then taken from the state).
        chunk_records
            As in :class:`Simulation`.

        Returns
        -------
        Simulation
            Continuing exactly where the saved one was.

        Raises
        ------
        OutputError
            If the records folder does not hold the state's records.
        """
        sim = cls.__new__(cls)
        sim._init(problem, records, False, chunk_records)
        for name in _ARRAYS:
            setattr(sim, name, np.asarray(state[name]).copy())
        for name in _SCALARS:
            # checkpoints of earlier versions lack the newer counters: they start at 0
            value = state[name] if name in state or name not in _NEWER_SCALARS else 0
            setattr(sim, name, np.asarray(value).item())
        k = sim.k
        store = sim.store
        # a state of a run in memory carries its history (older versions: under other names)
        history: dict[str, Any] | None = {
            n.removeprefix("records."): np.asarray(v)
            for n, v in state.items()
            if n.startswith("records.")
        } or _legacy_records(sim, state, k)
        if isinstance(store, MemoryStore):
            if history is not None:
                store.load(history, k)
        elif history is not None and store.rows("t") == 0:  # now continued on disk
            store.append(history)
        store.truncate(k)
        short = [f.name for f in sim.fields if store.rows(f.name) < (k - 1 if f.interval else k)]
        if short:
            where = records if records is not None else "the state"
            raise OutputError(
                f"{where}: holds fewer than the {k} records of the checkpoint "
                f"({', '.join(short)}), so the run cannot continue from it; start it again "
                "with --force"
            )
        sim.buf.base = k
        sim.ctrl.load_state(
            {
                k.removeprefix("ctrl."): np.asarray(v)
                for k, v in state.items()
                if k.startswith("ctrl.")
            }
        )
        return sim

    # ------------------------------------------------------------------ results
    def result(self, mapped: bool | None = None) -> Result:
        """The recorded arrays up to the last completed step.

        A run stopped between two records gets one more record, at its last completed step.

        Parameters
        ----------
        mapped
            Return the records of a records folder memory-mapped: they are written there first
            (with that extra record, dropped again if the run goes on). ``None``: when they
            take more than :data:`~ergocover.sim.records.MERGE_BYTES`. Otherwise the arrays
            are read into memory, and the folder is left as it is.

        Returns
        -------
        Result
            With its summary (:meth:`summary`).
        """
        p = self.problem
        store = self.store
        last = min((self.k - 1) * self.every, self.steps)
        # keep the last completed step even if it was not due
        extra = self._extra_record(last) if self.done != last else None
        if mapped is None:
            mapped = self._record_nbytes() > MERGE_BYTES
        arrays: dict[str, NDArray[Any]]
        if isinstance(store, NpyStore) and mapped:
            self._write_records()
            if extra is not None:
                store.append(extra)
                self._provisional = True
            arrays = {f.name: store.read(f.name, mmap=True) for f in self.fields}
        else:
            window = self._window_rows()
            # the concatenation is the copy: in memory, join the held chunks without another
            held = store.state() if isinstance(store, MemoryStore) else None
            arrays = {
                f.name: np.concatenate(
                    [
                        store.read(f.name) if held is None else held[f.name],
                        window[f.name],
                        *([] if extra is None else [extra[f.name]]),
                    ]
                )
                for f in self.fields
            }
        result = Result(
            t=arrays["t"],
            positions=arrays["positions"],
            controls=arrays["controls"],
            phi=arrays["phi"],
            obstacle_centers=arrays["obstacle_centers"],
            obstacle_radii=p.obstacles.radii.copy(),
            clearance=arrays["clearance"],
            agent_distance=arrays["agent_distance"],
            velocities=arrays.get("velocities"),
            agent_active=arrays.get("agent_active"),
            density_grid=p.density_grid,
            scenario_yaml=self.config.scenario_yaml,
            domain=p.domain,
            obstacle_margins=p.obstacles.margins.copy(),
            dt=self.dt,
            shape_offsets=arrays.get("shape_offsets"),
            origin=None if p.origin is None else np.asarray(p.origin, dtype=float).copy(),
        )
        result.summary = self.summary(result)
        return result

    def _record_nbytes(self) -> int:
        """Bytes of the records so far (in the store and in the window)."""
        window = sum(v.nbytes for v in self.buf.chunk(self.k).values())
        return int(self.store.nbytes) + window

    def _extra_record(self, last: int) -> dict[str, NDArray[Any]]:
        """The record of the last completed step of a run stopped between two records."""
        c = self._centers(self.done * self.dt)
        x_active = self.x[self.active]
        row: dict[str, NDArray[Any]] = {
            "t": np.array([self.done * self.dt]),
            "positions": self.x[None].copy(),
            "controls": np.where(self.active[:, None], self.u_sum / (self.done - last), np.nan)[
                None
            ],
            "phi": np.array([self.ctrl.phi]),
            "clearance": np.array(
                [self._clearance(x_active, c, self._offsets(self.done * self.dt))]
            ),
            "agent_distance": self._agent_distances(x_active[None], self._parked(), count=False),
            "obstacle_centers": np.asarray(c)[None].copy(),
        }
        if self.second:
            row["velocities"] = self.v[None].copy()
        if any(f.name == "agent_active" for f in self.fields):
            row["agent_active"] = self.active[None].copy()
        if self._shapes_moving:
            off = self._offsets(self.done * self.dt)
            assert off is not None
            row["shape_offsets"] = off[None].copy()
        return self._user_frame(row)

    def save(
        self,
        folder: Path,
        merge_bytes: int = MERGE_BYTES,
        amend: Callable[[Result], Result] | None = None,
    ) -> Result:
        """Write :meth:`result` into ``folder`` (``result.npz``, ``scenario.yaml``,
        ``summary.json``) and return it.

        With records on disk, a finished run whose records take at most
        :data:`~ergocover.sim.records.MERGE_BYTES` merges them into ``result.npz`` and removes
        the ``records/`` folder; larger records stay there as the result (one ``.npy`` per
        array, the radii and the density grid added, no ``result.npz``), which
        :func:`~ergocover.sim.results.load_result` reads the same way. An unfinished run keeps
        its records for ``--resume``.

        Parameters
        ----------
        folder
            The result folder (created if needed; an earlier result there is replaced).
        merge_bytes
            Largest records merged into ``result.npz``.
        amend
            Applied to the result before it is written (e.g. figures added to its summary).

        Returns
        -------
        Result
            What was written.
        """
        store = self.store
        keep = isinstance(store, NpyStore) and self._record_nbytes() > merge_bytes
        result = self.result(mapped=keep)
        if amend is not None:
            result = amend(result)
        if not keep:
            save_result(result, folder, force=True)
            if isinstance(store, NpyStore) and self.done == self.steps:
                store.remove()
                # merged into result.npz: the records live on in memory (a later result())
                self.store = MemoryStore(self.fields)
                self.store.load(result.arrays(), self.k)
                self.buf.base = self.k
        else:
            assert isinstance(store, NpyStore)
            static = {"obstacle_radii": result.obstacle_radii}
            if result.density_grid is not None:
                static["density_grid"] = result.density_grid
            if result.origin is not None:
                static["origin"] = result.origin
            store.write_static(static)
            save_result(result, folder, force=True, arrays=False)
        return result

    def summary(self, result: Result) -> Summary:
        """The figures written to ``summary.json``.

        Parameters
        ----------
        result
            The run's result (:meth:`result`), for the metric figures.

        Returns
        -------
        Summary
            Counts, ``phi`` figures, clearances, filter counters, timing, and the controller's
            :meth:`~ergocover.control.contract.Controller.summary_figures`.
        """
        p = self.problem
        cfg = self.config
        duration = cfg.duration
        ctrl = self.ctrl
        t = result.t
        t_end = self.done * self.dt
        n_shapes = 0 if self._shapes is None else len(self._shapes)
        has_obs = len(p.obstacles) + n_shapes > 0
        out: dict[str, Any] = {
            "scenario": cfg.name,
            "ergocover_version": __version__,
            "complete": self.done == self.steps,
            "dynamics": p.dynamics.name,
            "n_agents": int(p.initial_positions.shape[0]),
            "n_agents_total": int(p.total_agents),
            "n_obstacles": len(p.obstacles) + n_shapes,
            "moving_obstacles": bool(p.moving or self._shapes_moving),
            "steps_completed": self.done,
            "steps_planned": self.steps,
            "dt": self.dt,
            "t_final": t_end,
            "phi_final": float(ctrl.phi) if self.done else float("nan"),
            "phi_at": {
                f"{frac * duration:g}": phi_at(t, result.phi, frac * duration)
                for frac in (0.1, 0.5, 1.0)
                if self.done and frac * duration <= t_end + 1e-12
            },
            "loglog_slope": loglog_slope(t, result.phi, 0.1 * duration, duration),
            "min_clearance": self.min_clear if has_obs else None,
            "samples_inside_obstacles": self.inside,
            "samples_outside_domain": self.outside,
            "failed_inside_obstacles": self.inside_failed,
            "max_control_norm": float(np.sqrt(self.max_u2)),
            "control_bound": float(ctrl.bound),
            "safety_filter_acted": ctrl.stats.filter_acted,
            "safety_filter_held": ctrl.stats.filter_held,
            "fallback_directions": ctrl.stats.fallback,
            "cornered": ctrl.stats.cornered,
            "stuck_events": self.stuck_events,
            "escape_steps": ctrl.stats.escapes,
            "agent_keepout": cfg.agent_keepout,
            "min_agent_distance": self.min_agent if p.total_agents > 1 else None,
            "samples_below_agent_keepout": self.below_agent,
            "pair_filter_acted": ctrl.stats.pair_acted,
            "pair_filter_held": ctrl.stats.pair_held,
            "pair_conflicts": ctrl.stats.pair_conflicts,
            "join_delays": self.join_delays,
            "wall_time_s": self.wall,
            "time_per_step_us": self.wall / max(self.done, 1) * 1e6,
        }
        if self.second:
            out["max_speed"] = self.max_speed
        out.update(ctrl.summary_figures())
        return Summary.from_dict(out)


def _compiled_kernel() -> Any:
    """The compiled kernels (:mod:`ergocover.control._kernels`), or ``None`` without numba."""
    global _KERNEL
    if _KERNEL is None:
        from ergocover.control import _kernels

        _KERNEL = False if _kernels.unavailable() else _kernels.load("first_order")
    return _KERNEL or None


_KERNEL: Any = None


def closest_pair(
    points: FloatArray, n_team: int, keep: float, upper: FloatArray, compiled: bool = False
) -> tuple[float, int]:
    """The smallest distance between two points of which one is in the team, by a cell grid.

    Parameters
    ----------
    points
        ``(P, n)``: the team's ``n_team`` agents first, then parked (failed) agents; two
        parked agents are not a pair.
    n_team
        Agents of the team.
    keep
        Keep-out distance (``0``: none).
    upper
        The domain's upper corner (sizes the grid).
    compiled
        Search on the compiled kernel's grid
        (:func:`ergocover.control._kernels.first_order.closest_pair`,
        the same numbers) when numba imports.

    Returns
    -------
    tuple
        The smallest distance, and how many points have a partner closer than ``keep``.

    Notes
    -----
    :func:`~ergocover.control.avoidance.agent_pairs` finds every pair closer than a radius
    ``r`` in ``O(P + pairs)`` time and memory. Starting from ``r = keep`` (or the mean spacing),
    ``r`` doubles until some pair is closer than ``r``: the closest pair is then among those
    found. For teams at a bounded density this is one search; no ``P x P`` array is formed.
    """
    total, n = points.shape
    span = float(np.sqrt(np.sum((points.max(axis=0) - points.min(axis=0)) ** 2)))
    r = keep if keep > 0 else float(np.prod(np.maximum(upper, 1e-12)) / total) ** (1.0 / n)
    r = max(r, 1e-12)
    kernel = _compiled_kernel() if compiled else None
    if kernel is not None:
        # the same search and distances on the compiled grid: the same numbers, faster
        best, below = kernel.closest_pair(
            np.ascontiguousarray(points, dtype=np.float64),
            n_team,
            float(keep),
            r,
            span,
            float(PREFILTER_SLACK),
        )
        return float(best), int(below)
    while True:
        a, b, _, q = agent_pairs(points, r, upper)
        if n_team < total:
            team = (a < n_team) | (b < n_team)
            a, b, q = a[team], b[team], q[team]
        d = np.sqrt(q)
        if np.any(d < r) or r > span:
            break
        r *= 2.0
    if d.size == 0:  # no pair with a team member (fewer than two points)
        return float("inf"), 0
    below = 0
    if keep > 0:
        close = d < keep
        if close.any():
            hit = np.zeros(total, dtype=bool)
            hit[a[close]] = True
            hit[b[close]] = True
            below = int(hit.sum())
    return float(d.min()), below


def _legacy_records(sim: Simulation, state: dict[str, Any], k: int) -> dict[str, Any] | None:
    """The first ``k`` records of a checkpoint of an earlier version (it held the history)."""
    if "positions" not in state or "rec" not in state:
        return None
    names = {f.name for f in sim.fields}
    out: dict[str, Any] = {"t": np.asarray(state["rec"])[:k] * sim.dt}
    for old, new in _LEGACY.items():
        if new in names and old in state:
            out[new] = np.asarray(state[old])[: k - 1 if new == "controls" else k]
    if not sim.problem.moving:  # those versions left constant centres unwritten
        out["obstacle_centers"] = np.broadcast_to(
            sim.problem.obstacles.centers, out["obstacle_centers"].shape
        )
    return out


def simulate(
    problem: Problem,
    progress: ProgressFn | None = None,
    stop: StopFlag | None = None,
    progress_every: int = 250,
    checkpoint: CheckpointFn | None = None,
    checkpoint_every: int = 0,
    records: Path | None = None,
) -> Result:
    """Run a problem to its duration (or until ``stop`` is set) and return the result.

    Parameters
    ----------
    problem
        What to run.
    progress, stop, progress_every, checkpoint, checkpoint_every
        As in :meth:`Simulation.run`.
    records
        As in :class:`Simulation`: a folder to stream the records to, or ``None`` (memory).

    Returns
    -------
    Result
        A run stopped early returns what it computed up to the last completed step, with
        ``summary.complete = False``.
    """
    sim = Simulation(problem, records)
    sim.run(progress, stop, checkpoint, checkpoint_every, progress_every)
    return sim.result()
