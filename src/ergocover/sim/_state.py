"""What the simulation holds: its state, declared once for the classes it is made of.

:class:`~ergocover.sim.engine.Simulation` is built from a few base classes, one per concept
(:class:`~ergocover.sim._events.EventSteps`, :class:`~ergocover.sim._checks.SafetyChecks`,
:class:`~ergocover.sim._saving.Saving`). Each reads the same state, which
:meth:`~ergocover.sim.engine.Simulation._init` sets: :class:`EngineState` declares it, with
its types, for all of them (for the type checker; nothing here exists at run time), and the
methods one base class calls on another.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from pathlib import Path

    from ergocover.control.contract import Controller
    from ergocover.geometry.shapes import ShapeSet
    from ergocover.sim.problem import Problem, SimConfig
    from ergocover.sim.records import Field, RecordBuffer, RecordStore

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


class EngineState:
    """The state of a simulation, as its base classes read it (see the module)."""

    if TYPE_CHECKING:
        # the problem and its constants
        problem: Problem
        config: SimConfig
        ctrl: Controller
        dt: float
        steps: int
        every: int
        second: bool
        _kernel: Any
        _shapes: ShapeSet | None
        _shapes_moving: bool
        _n_shapes: int
        # the team
        x: FloatArray
        v: FloatArray
        active: NDArray[np.bool_]
        u_sum: FloatArray
        anchor: FloatArray
        pending: IntArray
        # the records
        fields: tuple[Field, ...]
        buf: RecordBuffer
        store: RecordStore
        _provisional: bool
        done: int
        k: int
        # the safety bookkeeping and the run's counters
        min_clear: float
        min_agent: float
        inside: int
        inside_failed: int
        outside: int
        below_agent: int
        max_u2: float
        max_speed: float
        stuck_events: int
        cornered: int
        join_delays: int
        block_steps: int
        wall: float
        _window: int
        _block: int
        _nbuf: int
        _bx: FloatArray
        _bu: FloatArray
        _bv: FloatArray
        _bc: FloatArray
        _bs: FloatArray
        _brec: IntArray
        _last_block_clearance: FloatArray
        _last_block_agent: FloatArray
        # events
        _events: dict[int, list[Any]]
        _event_index: dict[int, int]

        def _init(
            self, problem: Problem, records: Path | None, fresh: bool, chunk_records: int | None
        ) -> None: ...

        def _centers(self, t: float) -> FloatArray: ...

        def _offsets(self, t: float) -> FloatArray | None: ...

        def _parked(self, velocities: bool = False) -> FloatArray | None: ...

        def _flush(self) -> None: ...

        def _clearance(
            self, x: FloatArray, centers: FloatArray, offsets: FloatArray | None = None
        ) -> float: ...

        def _agent_distances(
            self, x: FloatArray, parked: FloatArray | None, count: bool = True
        ) -> FloatArray: ...
