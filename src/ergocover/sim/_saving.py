"""The engine's state, result and files: checkpoints, results and summaries.

:class:`Saving` holds the methods of :class:`~ergocover.sim.engine.Simulation` that turn a
run into data: the record window written to the store (in the user's frame), the checkpoint
state and the simulation continued from it bit for bit, the
:class:`~ergocover.sim.results.Result` (a partial one for an interrupted run), its files and
its :class:`~ergocover.sim.summary.Summary`. The simulation inherits them.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray

from ergocover._version import __version__
from ergocover.core.errors import OutputError
from ergocover.core.free_space import FreeSpaceBasis
from ergocover.sim._state import EngineState
from ergocover.sim.problem import Problem
from ergocover.sim.records import MERGE_BYTES, MemoryStore, NpyStore
from ergocover.sim.results import Result, save_result
from ergocover.sim.summary import Summary, loglog_slope, phi_at

if TYPE_CHECKING:
    pass

FloatArray = NDArray[np.float64]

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


def _legacy_records(sim: Saving, state: dict[str, Any], k: int) -> dict[str, Any] | None:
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


class Saving(EngineState):
    """The state, result and files of the simulation (a base class of it)."""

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
    ) -> Self:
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
        # phi is measured in this basis: the box's cosines or the free space's eigenfunctions
        out["basis"] = "free-space" if isinstance(p.basis, FreeSpaceBasis) else "cosine"
        out["basis_modes"] = int(p.basis.size)
        out.update(ctrl.summary_figures())
        return Summary.from_dict(out)
