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
from ergocover.core.densities import mu_coefficients
from ergocover.geometry.masking import masked_density
from ergocover.sim._checks import SafetyChecks, _compiled_kernel
from ergocover.sim._checks import closest_pair as closest_pair
from ergocover.sim._events import EventSteps
from ergocover.sim._saving import Saving
from ergocover.sim.problem import Problem, check_consistent
from ergocover.sim.records import (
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
from ergocover.sim.results import Result
from ergocover.sim.summary import loglog_slope as loglog_slope
from ergocover.sim.summary import phi_at as phi_at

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


class Simulation(EventSteps, SafetyChecks, Saving):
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
        rec = self._start_run()
        remask_every = self.config.remask_every if self.problem.moving else None
        # the block ends where the per-step path acts between steps (0: never)
        marks = (
            remask_every or 0,
            progress_every if progress is not None else 0,
            checkpoint_every if checkpoint is not None else 0,
        )
        t_start = time.perf_counter()
        try:
            while self.done < self.steps:
                if stop is not None and stop.stop:
                    break
                i = self.done
                if remask_every is not None and i % remask_every == 0 and i > 0:
                    self._remask(i * self.dt)
                if rec is None or not self._block_steps(i, rec, marks):
                    self._single_step(i)
                t_start = self._between_steps(
                    self.done, progress, progress_every, checkpoint, checkpoint_every, t_start
                )
        finally:
            self._flush()
            self.wall += time.perf_counter() - t_start
        return self.done == self.steps

    def _start_run(self) -> BlockRecord | None:
        """Allocate the block buffers of a run (or of its rest) and say how to step it.

        Returns
        -------
        BlockRecord or None
            Where the compiled engine loop writes (circles, every agent active, both orders;
            with events, between them, while every agent is active and no join waits), or
            ``None`` when this run takes the per-step path only.
        """
        p = self.problem
        second = self.second
        # without events every agent is active all the time: skip the index gathers
        self._everyone = not self._events
        self._event_steps = np.array(sorted(self._events), dtype=np.int64)
        self._retry, self._backoff = 0, 1
        block = self._block
        n_agents, ndim = self.x.shape
        bx = self._bx = np.empty((block, n_agents, ndim))
        bu = self._bu = np.empty((block, n_agents, ndim))
        bv = self._bv = np.empty((block, n_agents, ndim)) if second else bx[:0]
        bc = self._bc = np.empty((block, p.obstacles.radii.size, ndim)) if p.moving else bx[:0]
        n_sh = self._n_shapes
        self._bs = np.empty((block, n_sh, ndim)) if self._shapes_moving else bx[:0]
        brec = self._brec = np.empty(block, dtype=np.int64)
        self._nbuf = 0
        if self._provisional:  # drop the extra record of a partial result() before going on
            self.store.truncate(self.buf.base)
            self._provisional = False
        blocks = (
            n_sh == 0
            and isinstance(p.dynamics, DoubleIntegrator if second else SingleIntegrator)
            and isinstance(self.ctrl, BlockStepper)
            and self.ctrl.runs_blocks
        )
        if not blocks:
            return None
        rows = self.buf.rows
        return BlockRecord(
            every=self.every,
            n_steps=self.steps,
            cap=self.buf.capacity,
            u_sum=self.u_sum,
            r_t=rows["t"],
            r_pos=rows["positions"],
            r_ctl=rows["controls"],
            r_phi=rows["phi"],
            r_vel=rows["velocities"] if second else rows["positions"],
            r_cen=rows["obstacle_centers"],
            bx=bx,
            bu=bu,
            bv=bv,
            bc=bc,
            brec=brec,
        )

    def _block_steps(self, i: int, rec: BlockRecord, marks: tuple[int, int, int]) -> bool:
        """Take a block of compiled steps after step ``i`` if it may run; returns whether it
        took any (if not, the next step takes the per-step path).

        ``marks`` are the re-mask, progress and checkpoint periods the block ends at.
        """
        if i < self._retry or not (self._everyone or self._may_block()):
            return False
        limit = self._block_limit(i, None if self._everyone else self._event_steps, *marks)
        if limit <= 0:
            return False
        second = self.second
        buf = self.buf
        rec.start(i, self.k, buf.base, self._nbuf)
        x = self.x if self.x.flags.c_contiguous else np.ascontiguousarray(self.x)
        v = self.v
        if second:
            v = self.v if self.v.flags.c_contiguous else np.ascontiguousarray(self.v)
            rec.v = v
        if self.problem.moving:
            self._block_motion(i, limit, rec)
        assert isinstance(self.ctrl, BlockStepper)
        taken, k_next = self.ctrl.run_block(x, limit, rec)
        if not taken:
            # the next step needs the full path (agents close to each other or to an
            # obstacle): try again after a while, later each time it fails again
            self._retry = i + self._backoff
            self._backoff = min(2 * self._backoff, 64)
            return False
        if "agent_active" in buf.rows:
            buf.rows["agent_active"][self.k - buf.base : k_next - buf.base] = True
        self.block_steps += taken
        self.x = x
        if second:
            self.v = v
        self.k = k_next
        self.done = i + taken
        self._nbuf += taken
        if self._nbuf == self._block:
            self._flush()
        if self.k - buf.base == buf.capacity:
            self._write_records()
        self._backoff = 1
        return True

    def _block_motion(self, i: int, limit: int, rec: BlockRecord) -> None:
        """The moving obstacles' centres over the block after step ``i``, as the per-step path
        takes them (and their velocities, for the second order's braking filter)."""
        motion = self.problem.motion
        assert motion is not None
        dt = self.dt
        times = [(i + j) * dt for j in range(limit)]
        rec.c_now = np.array([motion.centers(tj) for tj in times])
        rec.c_next = np.array([motion.centers(tj + dt) for tj in times])
        if self.second:
            rec.c_vel = np.array([motion.velocities(tj) for tj in times])

    def _single_step(self, i: int) -> None:
        """Step ``i`` on the per-step path: the controller's step on an :class:`Observation`,
        the dynamics, and the step's record and bookkeeping."""
        p = self.problem
        dt = self.dt
        t = i * dt
        everyone = self._everyone
        second = self.second
        if everyone:
            x = self.x
            v = self.v
        else:
            ids = np.flatnonzero(self.active)
            x = self.x[ids]
            v = self.v[ids]
        c_now = c_next = c_vel = None  # static obstacles: the controller's own centres
        if p.moving:
            assert p.motion is not None
            c_now = p.motion.centers(t)
            c_next = p.motion.centers(t + dt)
            c_vel = p.motion.velocities(t)
        s_now = s_next = s_vel = None
        if self._shapes_moving:
            assert p.shape_motion is not None
            s_now = self._offsets(t)
            s_next = self._offsets(t + dt)
            s_vel = p.shape_motion.velocities(t)
        u = self.ctrl.step(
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
        x, v = p.dynamics.advance(x, v, u, dt)
        if second and not everyone:
            self._brake_failed()
        if everyone:
            self.x = x
            self.v = v
            if self.every != 1:  # as the compiled loops and write_record decide
                self.u_sum += u
        else:
            self.x[ids] = x
            self.v[ids] = v
            self.u_sum[ids] += u
        self.done = done = i + 1
        k = self.k
        # the step of the next record: 0, every, 2 every, ... and always the last step
        recorded = done == min(k * self.every, self.steps)
        c_end = p.obstacles.centers if c_next is None else c_next
        if everyone:
            self._lean_step(done, k, recorded, x, u, v, c_end, s_next)
        else:
            self._full_step(done, k, recorded, x, u, v, c_end, s_next)
        if recorded and self.k - self.buf.base == self.buf.capacity:
            self._write_records()  # a full window goes to the store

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
