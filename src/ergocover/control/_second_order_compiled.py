"""The compiled part of the second-order controller: its kernel's state, steps and blocks.

:class:`CompiledSteps` holds the methods of
:class:`~ergocover.control.second_order.SecondOrderController` that drive
:mod:`ergocover.control._kernels.second_order`: the kernel's view of the circles (their
keep-out, influence and tracking radii, velocities and speeds), one compiled step with the
numpy pair filter after it, and the compiled engine loop (:meth:`CompiledSteps.run_block`,
the :class:`~ergocover.control.blocks.BlockStepper` protocol); the controller inherits them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.blocks import BlockRecord
from ergocover.control.safety.braking import braking_filter
from ergocover.control.safety.static import clip_to_bound
from ergocover.core._tolerances import PAIR_INFLATE

if TYPE_CHECKING:
    from ergocover.control.contract import TeamSize
    from ergocover.control.second_order import SecondOrderStats
    from ergocover.control.speed_scaling import SpeedScaling
    from ergocover.core.basis import SpectralBasis
    from ergocover.core.metric import ErgodicMetric
    from ergocover.geometry.obstacles import ObstacleSet
    from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


def _import_kernel() -> Any:
    """:mod:`ergocover.control._kernels.second_order`, imported on first use."""
    from ergocover.control import _kernels

    return _kernels.load("second_order")


class CompiledSteps:
    """The compiled steps of the second-order controller (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        avoidance: bool
        agent_keepout: float
        basis: SpectralBasis
        blocks: bool
        damping: float
        dt: float
        f_max: float
        gain: float
        kernel: str
        kernel_paths: NDArray[np.int64]
        metric: ErgodicMetric
        obstacle_max_speeds: FloatArray | None
        obstacles: ObstacleSet | None
        scaling: SpeedScaling
        shapes: ShapeSet | None
        stats: SecondOrderStats
        _compiled: Any
        _geometry_cache: Any
        _p: FloatArray | None
        _phi_numba: Any
        _team: TeamSize
        _tracked: NDArray[np.int_] | None

    def _compiled_phi(self) -> Any:
        """The compiled phi with its buffers
        (:class:`~ergocover.control._kernels.first_order.CompiledPhi`),
        built once: the property and the blocks record the same bits."""
        fn = self._phi_numba
        if fn is None:
            from ergocover.control import _kernels

            fn = self._phi_numba = _kernels.load("first_order").CompiledPhi(self.basis.lambdas)
        return fn

    def _step_compiled(
        self,
        x: FloatArray,
        v: FloatArray,
        centers: FloatArray,
        obs: ObstacleSet,
        ovel: FloatArray | None,
    ) -> tuple[FloatArray, NDArray[np.bool_] | None] | None:
        """The law, the tracking and the braking filter in one compiled call.

        Returns ``None`` (nothing changed) when the kernel declines the state; then the numpy
        step runs. Among moving obstacles an agent that neither the proposal, the blend nor
        braking keeps clear takes the numpy filter (its escape fan) on the compiled law.

        Returns
        -------
        tuple or None
            The controls before the pair filter and the agents the filter found cornered.
        """
        kernel = _import_kernel()
        n_agents = x.shape[0]
        buf, use_avoid, p_state, tracked = self._kernel_state(x, obs)
        moving = ovel is not None and self.avoidance
        geometry = self._kernel_geometry(centers, obs, ovel if moving else None)
        metric = self.metric
        v_cap = float(self.scaling.v_max)
        status, u_law, u = kernel.step(
            buf,
            x,
            v,
            metric.trajectory_sum,
            metric.mu,
            metric.agent_time + n_agents * self.dt,
            (self.dt, self.f_max, self.damping, self.gain, v_cap, self.scaling.epsilon),
            (*geometry, moving, use_avoid),
            p_state,
            tracked,
            self.stats.max_request,
        )
        self.kernel_paths[status] += 1
        if status == 1:
            return None
        metric.tick(n_agents, self.dt)
        st = self.stats
        st.steps += 1
        c = buf.counts
        st.fallback += int(c[0])
        st.tracking += int(c[1])
        st.force_cuts += int(c[2])
        st.max_request = float(buf.request[0])
        if status == 0:
            st.filter_acted += int(c[3])
            st.speed_caps += int(c[4])
            return u, None
        keep = obs.keepout if self.avoidance else obs.keepout[:0]
        res = braking_filter(
            x,
            v,
            u_law,
            self.f_max,
            v_cap,
            self.dt,
            self.basis.domain,
            centers if self.avoidance else centers[:0],
            keep,
            geometry[5],
        )
        st.cornered += int(res.cornered.sum())
        st.filter_acted += int(res.acted.sum())
        st.speed_caps += int(res.capped.sum())
        return clip_to_bound(res.controls, self.f_max), res.cornered

    def _kernel_state(
        self, x: FloatArray, obs: ObstacleSet
    ) -> tuple[Any, bool, FloatArray, NDArray[np.int_]]:
        """The compiled step's buffers for this team size, whether the law avoids circles, and
        the frozen orientations and tracked obstacles it updates in place."""
        n_agents = x.shape[0]
        buf = self._compiled
        if buf is None or buf.n_agents != n_agents:
            buf = self._compiled = _import_kernel().SecondOrderBuffers(self.basis, n_agents)
        use_avoid = bool(self.avoidance and len(obs))
        if use_avoid and (self._p is None or self._p.shape != x.shape):
            self._p = np.zeros_like(x)
            self._tracked = np.full(n_agents, -1)
        p_state, tracked = (self._p, self._tracked) if use_avoid else (buf.no_p, buf.no_tracked)
        assert p_state is not None and tracked is not None
        return buf, use_avoid, p_state, tracked

    def _obstacle_speeds(self, velocities: FloatArray) -> FloatArray:
        """Speeds ``(M,)`` the braking filter assumes: the current ones, or the bounds if larger.

        Rows past the obstacles (failed agents appended as balls) have no bound but their own
        speed (zero).
        """
        speeds = np.linalg.norm(velocities, axis=1)
        bounds = self.obstacle_max_speeds
        if bounds is None:
            return np.asarray(speeds)
        m = min(len(bounds), speeds.shape[0])
        out = speeds.copy()
        out[:m] = np.maximum(speeds[:m], bounds[:m])
        return np.asarray(out)

    def _kernel_geometry(
        self, centers: FloatArray, obs: ObstacleSet, ovel: FloatArray | None
    ) -> tuple[Any, ...]:
        """The circles as the compiled step takes them (C-contiguous float arrays).

        Cached for the static circles (the same ``centers`` object and no velocities), which
        is every step of a run without moving obstacles.
        """
        cached = self._geometry_cache
        if ovel is None and cached is not None and cached[0] is centers and cached[1] is obs:
            return cached[2]

        def flat(a: Any) -> FloatArray:
            return np.ascontiguousarray(a, dtype=np.float64)

        speeds = np.zeros(len(obs)) if ovel is None else self._obstacle_speeds(ovel)
        out = (
            flat(centers),
            flat(obs.keepout),
            flat(obs.influence),
            flat(self.scaling.s_star),
            flat(np.zeros_like(centers) if ovel is None else ovel),
            flat(speeds),
        )
        if ovel is None:
            self._geometry_cache = (centers, obs, out)
        return out

    @property
    def runs_blocks(self) -> bool:
        """Whether :meth:`run_block` can take steps: the compiled kernel, circles only."""
        return self.blocks and self.kernel == "numba" and self.shapes is None

    def run_block(self, x: FloatArray, steps: int, rec: BlockRecord) -> tuple[int, int]:
        """Take up to ``steps`` steps among circles inside compiled code (engines only).

        The engine's fast path with every agent active: whole blocks of steps, with their
        records, run in one compiled call
        (:func:`~ergocover.control._kernels.second_order.run_block`), so Python is entered once
        per block. Each step is exactly the step :meth:`step` would take: the block stops
        *before* any step where the per-step path would do more than the compiled step (an
        agent in a keep-out margin, inside, outside the box or above the speed cap, a pair
        within the pair filter's reach, a non-finite state; among moving obstacles also a step
        that needs the numpy escape fan, undone). The engine takes that step with :meth:`step`.

        Parameters
        ----------
        x
            Positions ``(N, n)`` of every agent, C-contiguous; advanced in place.
        steps
            Most steps to take.
        rec
            The engine's record buffers and counters, with the velocities ``rec.v``
            (C-contiguous, advanced in place) and, among moving obstacles, their centres and
            velocities over the block (see
            :func:`~ergocover.control._kernels.second_order.run_block`).

        Returns
        -------
        tuple of int
            Steps taken (0: take the next one with :meth:`step`) and the next record index.
        """
        if not self.runs_blocks:
            return 0, int(rec.k)
        v = rec.v
        self._team.check(x.shape[0])
        kernel = _import_kernel()
        obs = self.obstacles
        assert obs is not None
        buf, use_avoid, p_state, tracked = self._kernel_state(x, obs)
        fn = self._compiled_phi()
        moving = rec.c_now is not None and bool(self.avoidance)
        if moving:
            assert rec.c_vel is not None  # given with the centres
            rec.c_speeds = np.array([self._obstacle_speeds(w) for w in rec.c_vel])
        geometry = self._kernel_geometry(obs.centers, obs, None)
        v_cap = float(self.scaling.v_max)
        total = np.zeros(5, dtype=np.int64)
        pair_keep = self.agent_keepout * PAIR_INFLATE if self.agent_keepout > 0.0 else 0.0
        done, k = kernel.run_block(
            buf,
            x,
            v,
            steps,
            self.metric,
            fn,
            (self.dt, self.f_max, self.damping, self.gain, v_cap, self.scaling.epsilon),
            (*geometry, moving, use_avoid),
            p_state,
            tracked,
            self.stats.max_request,
            pair_keep,
            total,
            rec,
        )
        st = self.stats
        st.steps += done
        self.kernel_paths[0] += done
        st.fallback += int(total[0])
        st.tracking += int(total[1])
        st.force_cuts += int(total[2])
        st.filter_acted += int(total[3])
        st.speed_caps += int(total[4])
        st.max_request = float(buf.request[0])
        return done, k
