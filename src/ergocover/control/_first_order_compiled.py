"""The compiled part of the first-order controller: its kernel, steps and blocks.

:class:`CompiledSteps` holds the methods of
:class:`~ergocover.control.first_order.FirstOrderController` that drive
:mod:`ergocover.control._kernels.first_order`: the compiled step for a team size (built once
per size, :meth:`CompiledSteps._stepper`), one compiled step, and the compiled engine loop
(:meth:`CompiledSteps.run_block`, the :class:`~ergocover.control.blocks.BlockStepper`
protocol); the controller inherits them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.blocks import BlockRecord

if TYPE_CHECKING:
    from ergocover.control.avoidance import AvoidanceOptions
    from ergocover.control.contract import TeamSize
    from ergocover.control.first_order import FirstOrderStats, _Geometry
    from ergocover.core.basis import SpectralBasis
    from ergocover.core.metric import ErgodicMetric
    from ergocover.geometry.obstacles import ObstacleSet
    from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


def _import_numba_kernel() -> Any:
    """:mod:`ergocover.control._kernels.first_order`, imported on first use."""
    from ergocover.control import _kernels

    return _kernels.load("first_order")


class CompiledSteps:
    """The compiled steps of the first-order controller (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        avoidance: AvoidanceOptions | None
        basis: SpectralBasis
        blocks: bool
        dt: float
        kernel: str
        metric: ErgodicMetric
        obstacles: ObstacleSet | None
        on_unsafe: str
        shapes: ShapeSet | None
        stats: FirstOrderStats
        u_max: float
        _compiled: object
        _phi_numba: Any
        _team: TeamSize
        escaping: NDArray[np.bool_] | None

        def _geometry(self, obs: ObstacleSet) -> _Geometry: ...

    @property
    def runs_blocks(self) -> bool:
        """Whether :meth:`run_block` can take steps: the compiled kernel, circles only."""
        return self.blocks and self.kernel == "numba" and self.shapes is None

    def run_block(self, x: FloatArray, steps: int, rec: BlockRecord) -> tuple[int, int]:
        """Take up to ``steps`` steps inside compiled code, recording them (engines only).

        The engine's fast path for first-order agents among static circles with every agent
        active: whole blocks of steps, with their records and safety bookkeeping, run in one
        compiled call
        (:func:`~ergocover.control._kernels.first_order._block`), so Python is entered once
        per block. Each step is exactly the step :meth:`step` would take, because the block
        stops *before* any step where the per-step path would do more than the compiled
        kernel, the compiled guard steering agents out of a keep-out margin, and the compiled
        pair filter: a measured agent inside an obstacle or outside the box, a measured pair
        closer than the keep-out, a non-finite position, or an agent in escape mode. The
        engine then takes that step with :meth:`step`.

        Parameters
        ----------
        x
            Positions ``(N, n)`` of every agent, C-contiguous; advanced in place.
        steps
            Most steps to take.
        rec
            The engine's record buffers and counters (see
            :meth:`~ergocover.control._kernels.first_order.NumbaStep.run_block`).

        Returns
        -------
        tuple of int
            Steps taken (0: take the next one with :meth:`step`) and the next record index.
        """
        esc = self.escaping
        if not self.runs_blocks or (esc is not None and esc.any()):
            return 0, int(rec.k)
        self._team.check(x.shape[0])
        obs = self.obstacles
        assert obs is not None
        geo = self._geometry(obs)
        stepper = self._stepper(x.shape[0], geo)
        kernel = _import_numba_kernel()
        fn = self._phi_numba
        if fn is None:
            fn = self._phi_numba = kernel.CompiledPhi(self.basis.lambdas)
        opts = self.avoidance
        pair_keep = 0.0
        if opts is not None and opts.safety_filter and opts.inter_agent and x.shape[0] > 1:
            pair_keep = opts.agent_keepout
        total = np.zeros(3, dtype=np.int64)
        pairs = np.zeros(3, dtype=np.int64)
        exits = np.zeros(1, dtype=np.int64)
        done, k = stepper.run_block(  # type: ignore[attr-defined]
            x,
            steps,
            obs.centers,
            self.metric,
            fn,
            opts is not None,
            obs.radii,
            exits,
            pair_keep,
            total,
            pairs,
            rec,
        )
        st = self.stats
        st.steps += done
        st.margin_exits += int(exits[0])
        if total.any():
            st.filter_acted += int(total[0])
            st.filter_held += int(total[1])
            st.fallback += int(total[2])
        if pairs.any():
            st.pair_acted += int(pairs[0])
            st.pair_held += int(pairs[1])
            st.pair_conflicts += int(pairs[2])
        return done, k

    def _stepper(self, n_agents: int, geo: _Geometry) -> object:
        """The compiled step for ``n_agents`` agents (built once per team size)."""
        stepper = self._compiled
        if stepper is None or getattr(stepper, "n_agents", None) != n_agents:
            stepper = _import_numba_kernel().NumbaStep(
                self.basis,
                n_agents,
                dt=self.dt,
                u_max=self.u_max,
                avoidance=self.avoidance,
                keepout=geo.keepout,
                outer_sq=geo.outer_sq,
                reach_sq=geo.reach_sq,
                table=geo.table,
                agent_outer=geo.agent_outer,
            )
            self._compiled = stepper
        return stepper

    def _step_numba(
        self, x: FloatArray, centers: FloatArray, geo: _Geometry, filtered: bool = True
    ) -> FloatArray:
        n_agents = x.shape[0]
        stepper = self._stepper(n_agents, geo)
        # the kernel adds to the trajectory sums in place and returns its counts; the
        # controller keeps its own metric and counters
        metric = self.metric
        metric.tick(n_agents, self.dt)
        u, counts = stepper.step(  # type: ignore[attr-defined]
            x, centers, metric.trajectory_sum, metric.mu, metric.agent_time, filtered
        )
        st = self.stats
        st.steps += 1
        if counts.any():
            st.filter_acted += int(counts[0])
            st.filter_held += int(counts[1])
            st.fallback += int(counts[2])
        return np.asarray(u)
