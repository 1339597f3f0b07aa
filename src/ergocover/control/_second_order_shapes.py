"""The second-order controller's braking among shapes, parked agents and moving obstacles.

:class:`ShapeBraking` holds the methods of
:class:`~ergocover.control.second_order.SecondOrderController` that keep the braking invariant
where the compiled circles' filter does not reach: the check of the measured state against
every obstacle kind (circles, shapes, maps, the walls), the circles with parked agents added,
the braking filter among shapes and its escape fan among moving shapes; the controller
inherits them.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.braking import (
    brake_velocity,
    braking_distance,
    braking_path_clear,
    segment_safe,
    stopping_time,
)
from ergocover.control.safety.guard import describe_agents
from ergocover.control.safety.shapes import braking_clear
from ergocover.control.safety.static import clip_to_bound
from ergocover.control.speed_scaling import SpeedScaling, compute_s_star
from ergocover.core._tolerances import MEASURED_BRAKE_SLACK
from ergocover.core.errors import UnsafeStateError, UnsafeStateWarning, user_stacklevel

if TYPE_CHECKING:
    from ergocover.control.second_order import SecondOrderStats
    from ergocover.core.basis import SpectralBasis
    from ergocover.geometry.obstacles import ObstacleSet
    from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]

_NOT_SAVED = (
    "not kept clear of a static obstacle, a shape or the domain's walls by full braking (too "
    "fast to stop, or already past one)"
)


class ShapeBraking:
    """The braking of the second-order controller beyond the circles (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        agent_band: float
        agent_keepout: float
        avoidance: bool
        basis: SpectralBasis
        dt: float
        epsilon: float
        f_max: float
        obstacles: ObstacleSet | None
        on_unsafe: str
        scaling: SpeedScaling
        stats: SecondOrderStats
        _parked_cache: tuple[bytes, ObstacleSet, SpeedScaling] | None

        def _obstacle_speeds(self, velocities: FloatArray) -> FloatArray: ...

    def _check_braking(
        self,
        x: FloatArray,
        v: FloatArray,
        centers: FloatArray,
        radii: FloatArray,
        ovel: FloatArray | None,
        skip: NDArray[np.bool_],
        shapes: ShapeSet | None = None,
        shape_offsets: FloatArray | None = None,
        shape_velocities: FloatArray | None = None,
    ) -> None:
        """Raise for measured agents whose full braking runs into a static obstacle, a static
        shape (or map) or a wall.

        Such a state breaks the braking invariant
        (:func:`~ergocover.control.safety.braking.braking_path_clear`): the filter can no
        longer prove any control safe. With ``on_unsafe="recover"`` the filter does its best
        (a clear turn, else braking) and the agents are counted in ``stats.recoveries``.
        Obstacles that move (a speed or a speed bound above 0) are left to the filter's grown
        balls and its escape fan: where one will be is not known. ``skip``: agents already
        braked for their speed.
        """
        index = np.arange(centers.shape[0])  # the obstacles' own numbers, for the message
        if ovel is not None and centers.shape[0]:
            static = self._obstacle_speeds(ovel)[: centers.shape[0]] == 0.0
            centers, radii, index = centers[static], radii[static], index[static]
        domain = self.basis.domain
        clear = braking_path_clear(x, v, self.f_max, self.dt, domain, centers, radii) | skip
        into_shape = np.zeros(x.shape[0], dtype=bool)
        static_shapes = shape_velocities is None or not np.any(shape_velocities)
        if shapes is not None and len(shapes) and static_shapes:
            # the same path against the shapes' surfaces: the shapes' contact test takes
            # levels above the surface, so the path must keep d >= slack (their margins are
            # far larger, so a state the filter made always does)
            speed = np.sqrt(np.einsum("ni,ni->n", v, v))
            path = v / np.where(speed > 0, speed, 1.0)[:, None]
            path = path * braking_distance(speed, self.f_max, self.dt)[:, None]
            slack = MEASURED_BRAKE_SLACK * float(np.max(domain.upper))
            levels = np.full((x.shape[0], len(shapes)), slack)
            reach = shapes.first_contact(x, path, shape_offsets, levels=levels)
            into_shape = ~skip & (reach < 1.0)
            clear &= ~into_shape
        if clear.all():
            return
        if self.on_unsafe == "recover":
            self.stats.recoveries += int((~clear).sum())
            # said, not hidden: the filter turns (the escape fan) or brakes them, but no
            # control is proven to keep such an agent out
            warnings.warn(
                f"unsafe measured state: {describe_agents(~clear, _NOT_SAVED)}; on_unsafe="
                "'recover' turns or brakes them as best it can (stats.recoveries), but no "
                "control is proven to keep them out; check the measurements",
                UnsafeStateWarning,
                stacklevel=user_stacklevel(),
            )
            return
        lost = np.flatnonzero(~clear)
        where = []
        for j in lost[:4]:  # the error path only: name what each agent runs into
            xj, vj = x[j : j + 1], v[j : j + 1]
            # the wall ahead (along the velocity), for the boundary case
            ahead = np.where(vj[0] > 0, domain.upper - xj[0], np.where(vj[0] < 0, xj[0], np.inf))
            what, gap = "the domain's boundary", float(ahead.min())
            if into_shape[j] and shapes is not None:
                gap = float(shapes.distance_normal(xj, shape_offsets)[0].min())
                what = f"a shape or the map's walls (the nearest surface is {gap:.4g} away)"
            elif braking_path_clear(xj, vj, self.f_max, self.dt, domain, centers[:0], radii[:0])[0]:
                hit = [
                    m
                    for m in range(centers.shape[0])
                    if not braking_path_clear(
                        xj, vj, self.f_max, self.dt, domain, centers[m : m + 1], radii[m : m + 1]
                    )[0]
                ]
                what = ("obstacles " if len(hit) > 1 else "obstacle ") + ", ".join(
                    str(index[m]) for m in hit
                )
                gap = float(min(np.linalg.norm(xj[0] - centers[m]) - radii[m] for m in hit))
            speed = float(np.linalg.norm(v[j]))
            stop = float(braking_distance(speed, self.f_max, self.dt))
            away = "" if into_shape[j] else f", {gap:.4g} away"
            where.append(
                f"agent {j} (speed {speed:.4g}, stopping distance {stop:.4g}) into {what}{away}"
            )
        more = f" and {lost.size - 4} more" if lost.size > 4 else ""
        raise UnsafeStateError(
            "unsafe measured state: braking at f_max = "
            f"{self.f_max:g} from here would carry "
            + "; ".join(where)
            + more
            + ". The braking invariant does not hold, so no control can be proven safe; check "
            "the measurements, or use on_unsafe='recover' to let the filter try"
        )

    def _with_parked(self, parked: FloatArray) -> tuple[ObstacleSet, SpeedScaling]:
        """Obstacles and speed scaling with the parked agents as balls (cached)."""
        key = parked.tobytes()
        cached = self._parked_cache
        if cached is not None and cached[0] == key:
            return cached[1], cached[2]
        assert self.obstacles is not None
        half = 0.5 * self.agent_keepout
        obs = self.obstacles.with_balls(parked, half, half, self.agent_band)
        s_star = compute_s_star(obs.keepout, obs.influence, self.f_max, self.epsilon)
        scaling = SpeedScaling(s_star, self.epsilon, float(self.scaling.v_max))
        self._parked_cache = (key, obs, scaling)
        return obs, scaling

    def _shape_braking(
        self,
        x: FloatArray,
        v: FloatArray,
        u: FloatArray,
        u_law: FloatArray,
        shapes: ShapeSet,
        offsets: FloatArray | None,
        shape_velocities: FloatArray | None,
        centers: FloatArray,
        keepout: FloatArray,
        obstacle_velocities: FloatArray | None,
    ) -> FloatArray:
        """Keep the braking invariant for the shapes too: the circle filter's choice if its
        braking segment clears every shape, else a half-way blend with braking, else braking
        (which continues a segment that was clear, so it stays clear among static shapes).
        Among moving shapes an agent for which none is clear tries a fan of full-force
        directions (clear of the circles too) and is counted cornered if none is."""
        dt, f_max = self.dt, self.f_max
        start = x + v * dt
        shape_speed = None
        if shape_velocities is not None:
            shape_speed = np.linalg.norm(shape_velocities, axis=1)

        def clear(vel: FloatArray) -> NDArray[np.bool_]:
            return self._shapes_clear(start, vel, shapes, offsets, shape_velocities)

        v_next = v + u * dt
        ok = clear(v_next)
        if ok.all():
            return u
        v_brake = brake_velocity(v, f_max, dt)
        v_mid = 0.5 * (v + u_law * dt + v_brake)
        mid_ok = clear(v_mid)
        chosen = np.where(ok[:, None], v_next, np.where(mid_ok[:, None], v_mid, v_brake))
        self.stats.filter_acted += int((~ok).sum())
        if shape_speed is not None:
            lost = ~(ok | mid_ok | clear(v_brake))
            if lost.any():
                assert shape_velocities is not None
                chosen[lost], cornered = self._shape_fan(
                    lost,
                    x,
                    v,
                    v_next,
                    shapes,
                    offsets,
                    shape_velocities,
                    centers,
                    keepout,
                    obstacle_velocities,
                )
                self.stats.cornered += int(cornered.sum())
        return clip_to_bound((chosen - v) / dt, f_max)

    def _shapes_clear(
        self,
        start: FloatArray,
        vel: FloatArray,
        shapes: ShapeSet,
        offsets: FloatArray | None,
        shape_velocities: FloatArray | None,
    ) -> NDArray[np.bool_]:
        """Whether the braking segments from ``(start, vel)`` clear every shape's margin.

        Parameters
        ----------
        start, vel
            Next positions and velocities ``(K, n)``.
        shapes, offsets, shape_velocities
            The shapes, their translations and velocities (``None``: static).

        Returns
        -------
        numpy.ndarray
            ``(K,)`` bool; among moving shapes each shape may come closer by its speed times
            the time until the agent is at rest.
        """
        speed = np.sqrt(np.einsum("ni,ni->n", vel, vel))
        dist = braking_distance(speed, self.f_max, self.dt)
        grow = None
        if shape_velocities is not None:
            # a moving shape may come this much closer until the agent is at rest
            horizon = stopping_time(speed, self.f_max, self.dt) + 2.0 * self.dt
            grow = np.linalg.norm(shape_velocities, axis=1)[None] * horizon[:, None]
        return braking_clear(start, vel, dist, shapes, offsets, grow)

    def _shape_fan(
        self,
        lost: NDArray[np.bool_],
        x: FloatArray,
        v: FloatArray,
        v_prop: FloatArray,
        shapes: ShapeSet,
        offsets: FloatArray | None,
        shape_velocities: FloatArray,
        centers: FloatArray,
        keepout: FloatArray,
        obstacle_velocities: FloatArray | None,
    ) -> tuple[FloatArray, NDArray[np.bool_]]:
        """Full-force escape from a moving shape that no braking segment clears.

        The next position is fixed by the current velocity; a fan direction is admissible if
        the position after it keeps the margin from every shape where the shape will be then
        (two steps on) and gains on it (the relative velocity does not point inwards), and its
        braking segment clears the circles. The admissible direction nearest the proposal is
        taken; without one the agent brakes and is counted cornered.
        """
        from ergocover.control.safety.moving import escape_directions

        dt, f_max = self.dt, self.f_max
        v_max = float(self.scaling.v_max)
        idx = np.flatnonzero(lost)
        n = x.shape[1]
        fan = escape_directions(n) * (f_max * dt * (1.0 - 1e-12))
        cands = v[idx][:, None, :] + fan[None]
        sp = np.linalg.norm(cands, axis=-1, keepdims=True)
        cands = np.where(sp > v_max, cands * (v_max / np.maximum(sp, 1e-300)), cands)
        b, k = cands.shape[:2]
        flat = cands.reshape(-1, n)
        rows = np.repeat(idx, k)
        start = (x + v * dt)[rows]
        base = np.zeros_like(shape_velocities) if offsets is None else offsets
        later = base + 2.0 * dt * shape_velocities
        d, nrm = shapes.distance_normal(start + flat * dt, later)
        gain = np.einsum("psi,psi->ps", flat[:, None, :] - shape_velocities[None], nrm)
        near = d < shapes.margins[None] + shapes.bands[None]
        ok = np.all((d >= shapes.margins[None]) & (~near | (gain >= 0.0)), axis=1)
        speeds = None if obstacle_velocities is None else self._obstacle_speeds(obstacle_velocities)
        ok &= segment_safe(start, flat, f_max, dt, self.basis.domain, centers, keepout, speeds)
        ok = ok.reshape(b, k)
        score = np.where(ok, np.einsum("bki,bi->bk", cands, v_prop[idx]), -np.inf)
        best = np.argmax(score, axis=1)
        none = np.asarray(~ok.any(axis=1), dtype=bool)
        chosen = cands[np.arange(b), best]
        chosen = np.where(none[:, None], brake_velocity(v[idx], f_max, dt), chosen)
        return np.asarray(chosen, dtype=float), none
