"""The first-order controller's steering out of margins, its filters and its escape.

:class:`FilterSteps` holds the methods of
:class:`~ergocover.control.first_order.FirstOrderController` that keep the agents out of the
obstacles beyond the static circles' filter: the guard's steering out of a keep-out margin
(circles and shapes), the shape filter, the circles with parked agents added, the boundary
following of escaping agents, and the step among moving obstacles; the controller inherits
them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ergocover.control._first_order_compiled import _import_numba_kernel
from ergocover.control.safety.guard import GuardResult
from ergocover.control.safety.shapes import ShapeGuard, escape_tangent, shape_filter
from ergocover.control.safety.static import outside_walls, reflect_walls

if TYPE_CHECKING:
    from ergocover.control.avoidance import AvoidanceOptions
    from ergocover.control.first_order import FirstOrderStats, _Geometry, _ShapeStep
    from ergocover.core.basis import SpectralBasis
    from ergocover.geometry.obstacles import ObstacleSet

FloatArray = NDArray[np.float64]


class FilterSteps:
    """The obstacle-side safety steps of the first-order controller (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        avoidance: AvoidanceOptions | None
        basis: SpectralBasis
        dt: float
        kernel: str
        obstacles: ObstacleSet | None
        stats: FirstOrderStats
        u_max: float
        _parked_cache: tuple[bytes, ObstacleSet] | None

        def _step_numba(
            self, x: FloatArray, centers: FloatArray, geo: _Geometry, filtered: bool = True
        ) -> FloatArray: ...

        def _step_numpy(
            self,
            x: FloatArray,
            centers: FloatArray,
            geo: _Geometry,
            static_filter: bool = True,
            world: _ShapeStep | None = None,
        ) -> FloatArray: ...

    def _steer_out_shapes(self, x: FloatArray, u: FloatArray, guard: ShapeGuard) -> FloatArray:
        """Agents in a shape's margin (or recovered) leave along its outward normal."""
        out = u.copy()
        speed = self.u_max * (1.0 - 1e-12)
        out[guard.steer] = speed * guard.directions[guard.steer]
        out[guard.steer] = reflect_walls(
            x[guard.steer], out[guard.steer], self.dt, self.basis.domain
        )
        self.stats.margin_exits += int(guard.in_margin.sum())
        self.stats.recoveries += int(guard.recovered.sum())
        return out

    def _shape_filter(
        self,
        x: FloatArray,
        u: FloatArray,
        centers: FloatArray,
        keepout: FloatArray,
        c_next: FloatArray | None,
        world: _ShapeStep,
    ) -> FloatArray:
        """:func:`~ergocover.control.safety.shapes.shape_filter` with this step's obstacles."""
        cached = world._cache
        d0 = cached[1] if cached is not None and cached[0] is x else None
        res = shape_filter(
            x,
            u,
            self.dt,
            self.basis.domain.upper,
            world.shapes,
            world.offsets,
            world.next_offsets,
            centers,
            keepout,
            c_next,
            self.u_max * (1.0 - 1e-12),
            d0,
        )
        if res.acted.any():
            self.stats.filter_acted += int(res.acted.sum())
            self.stats.filter_held += int(res.held.sum())
            self.stats.cornered += int(res.cornered.sum())
        return res.velocities

    def _steer_out(self, x: FloatArray, u: FloatArray, guard: GuardResult) -> FloatArray:
        """Agents in a margin (or recovered) leave along the outward normal at full speed.

        At a wall the components that would leave the box are dropped, not reflected: a
        reflected way out points back into the obstacle (an agent between a keep-out ball and
        the wall below it would step into the margin), while what remains of the normal still
        has a non-negative dot product with it, so the step does not go deeper.
        """
        out = u.copy()
        speed = self.u_max * (1.0 - 1e-12)
        inside = guard.steer & ~guard.outside  # the way back into the domain is not clipped
        out[guard.steer] = speed * guard.directions[guard.steer]
        stay = out[inside]
        leaving = outside_walls(x[inside] + stay * self.dt, self.basis.domain.upper)
        out[inside] = np.where(leaving, 0.0, stay)
        self.stats.margin_exits += int(guard.in_margin.sum())
        self.stats.recoveries += int(guard.recovered.sum())
        return out

    def _with_parked(self, parked: FloatArray) -> ObstacleSet:
        """The obstacles plus the parked agents as balls, cached until the parked set changes."""
        key = parked.tobytes()
        cached = self._parked_cache
        if cached is not None and cached[0] == key:
            return cached[1]
        opts = self.avoidance
        assert opts is not None and self.obstacles is not None
        obs = self.obstacles.with_balls(
            parked, opts.agent_radius, opts.agent_margin, opts.agent_band
        )
        self._parked_cache = (key, obs)
        return obs

    def _escape(
        self,
        x: FloatArray,
        u: FloatArray,
        esc: NDArray[np.bool_],
        centers: FloatArray,
        c_next: FloatArray,
        geo: _Geometry,
        world: _ShapeStep | None = None,
    ) -> FloatArray:
        """Replace the controls of escaping agents by boundary following, made safe.

        The tangent is that of the nearest keep-out surface, circle or shape; the shape filter
        then picks the admissible direction nearest to it at concave corners.
        """
        from ergocover.control.safety.moving import filter_step_moving

        idx = np.flatnonzero(esc)
        xs = x[idx]
        speed = self.u_max * (1.0 - 1e-12)
        shapes = None if world is None else world.shapes
        offsets = None if world is None else world.offsets
        prop = escape_tangent(xs, centers, geo.keepout, shapes, offsets, speed)
        res = filter_step_moving(
            xs, prop, self.dt, self.basis.domain, centers, c_next, geo.keepout, self.u_max
        )
        v = res.velocities
        if world is not None:
            v = self._shape_filter(
                xs, v, centers, geo.keepout, None if c_next is centers else c_next, world
            )
        out = u.copy()
        out[idx] = v
        self.stats.escapes += int(idx.size)
        return out

    def _step_moving(
        self,
        x: FloatArray,
        centers: FloatArray,
        centers_next: FloatArray,
        geo: _Geometry,
        world: _ShapeStep | None = None,
    ) -> FloatArray:
        """The law without the static filter, then the moving-obstacle (and shape) filter."""
        from ergocover.control.safety.moving import filter_step_moving

        if self.kernel == "numba" and world is None:
            u = self._step_numba(x, centers, geo, filtered=False)
            v = np.empty_like(u)
            upper = self.basis.domain.upper
            kernel = _import_numba_kernel()
            if kernel.moving_is_clear(x, u, self.dt, upper, centers_next, geo.keepout, v):
                return v  # what the filter returns when every step is clear
        else:
            u = self._step_numpy(x, centers, geo, static_filter=False, world=world)
        res = filter_step_moving(
            x, u, self.dt, self.basis.domain, centers, centers_next, geo.keepout, self.u_max
        )
        self.stats.filter_acted += int(res.acted.sum())
        self.stats.cornered += int(res.cornered.sum())
        if world is None:
            return res.velocities
        return self._shape_filter(x, res.velocities, centers, geo.keepout, centers_next, world)
