"""The team's part of the second-order step: measured pairs too close, the pair filter and
the evasion of held agents.

:class:`TeamSteps` holds the methods of
:class:`~ergocover.control.second_order.SecondOrderController` that keep the agents apart: the
braking pair filter of :mod:`ergocover.control.safety.team` after the obstacle filters, the
slides it allows (each keeps the obstacles' braking invariant), and the evasion of an agent it
holds; the controller inherits them.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ergocover.control.safety.braking import braking_distance, segment_safe
from ergocover.control.safety.static import clip_to_bound
from ergocover.control.safety.team import (
    SlideCheck,
    TeamFilterResult,
    away_directions,
    close_pairs,
    describe_close_pairs,
    pairs_are_apart,
    second_order_team_filter,
)
from ergocover.core._tolerances import PAIR_INFLATE
from ergocover.core.errors import UnsafeStateWarning, user_stacklevel

if TYPE_CHECKING:
    from ergocover.control.contract import Observation
    from ergocover.control.second_order import SecondOrderStats, _World
    from ergocover.control.speed_scaling import SpeedScaling
    from ergocover.core.basis import SpectralBasis
    from ergocover.geometry.obstacles import ObstacleSet
    from ergocover.geometry.shapes import ShapeSet

FloatArray = NDArray[np.float64]


class TeamSteps:
    """The pair-keeping methods of the second-order controller (a base class of it)."""

    if TYPE_CHECKING:  # what they read of the controller
        avoidance: bool
        agent_keepout: float
        basis: SpectralBasis
        dt: float
        f_max: float
        on_unsafe: str
        scaling: SpeedScaling
        stats: SecondOrderStats

        def _obstacle_speeds(self, velocities: FloatArray) -> FloatArray: ...

        def _shapes_clear(
            self,
            start: FloatArray,
            vel: FloatArray,
            shapes: ShapeSet,
            offsets: FloatArray | None,
            shape_velocities: FloatArray | None,
        ) -> NDArray[np.bool_]: ...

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
        ) -> FloatArray: ...

    def _evade(
        self,
        x: FloatArray,
        v: FloatArray,
        u: FloatArray,
        team: TeamFilterResult,
        centers: FloatArray,
        obs: ObstacleSet,
        ovel: FloatArray | None,
        parked: FloatArray | None,
        parked_velocities: FloatArray | None = None,
        locked: NDArray[np.bool_] | None = None,
        slide_ok: SlideCheck | None = None,
    ) -> TeamFilterResult:
        """Agents the pair filter would stop try full force away from their neighbours first.

        Braking alone lets two agents that the ergodic law pushes together stop and restart
        against each other indefinitely (a livelock). The evasive control is kept only where it
        keeps the obstacle braking invariant and the speed cap; the pair filter then checks it
        like any proposal (with the same failed agents' velocities, locked agents and slides)
        and brakes whoever is still unsafe, so safety is unchanged.
        """
        idx = np.flatnonzero(team.held)
        dt, f_max = self.dt, self.f_max
        v_cap = float(self.scaling.v_max)
        # neighbours within reach of a step and a braking path each; without obstacles the cap
        # is infinite, and the fastest agent after this step bounds the speed instead
        top = min(v_cap, float(np.sqrt(np.einsum("ni,ni->n", v, v).max())) + f_max * dt)
        reach = 2.0 * (top * dt + braking_distance(top, f_max, dt)) + self.agent_keepout
        away = away_directions(x, idx, float(reach), parked)
        v_next = v[idx] + f_max * (1.0 - 1e-12) * away * dt
        speed = np.sqrt(np.einsum("ni,ni->n", v_next, v_next))
        over = speed > v_cap
        v_next[over] *= (v_cap / speed[over])[:, None]
        keep = obs.keepout if self.avoidance else obs.keepout[:0]
        ok = np.any(away != 0.0, axis=1) & segment_safe(
            x[idx] + v[idx] * dt,
            v_next,
            f_max,
            dt,
            self.basis.domain,
            centers if self.avoidance else centers[:0],
            keep,
            None if (ovel is None or not self.avoidance) else self._obstacle_speeds(ovel),
        )
        if not ok.any():
            return team
        proposal = u.copy()
        proposal[idx[ok]] = clip_to_bound((v_next[ok] - v[idx[ok]]) / dt, f_max)
        self.stats.evasions += int(ok.sum())
        again = second_order_team_filter(
            x,
            v,
            proposal,
            f_max,
            dt,
            self.agent_keepout,
            self.basis.domain.upper,
            parked,
            parked_velocities,
            locked=locked,
            slide_ok=slide_ok,
        )
        changed = np.any(again.controls != u, axis=1)
        return TeamFilterResult(again.controls, changed, again.held, again.conflicts)

    def _check_pairs(self, x: FloatArray, parked: FloatArray | None, kernel: Any) -> None:
        """Warn about measured pairs closer than the keep-out (and count their agents).

        The pair filter lets such a pair part but not come closer (before, both braked for
        good); a state like that is outside the guarantee, so it is reported
        (:class:`~ergocover.core.errors.UnsafeStateWarning`, ``stats.recoveries``).
        """
        keep = self.agent_keepout
        floor = keep * (1.0 - 1e-9)  # the filter keeps PAIR_INFLATE * D; rounding loses a bit
        n_parked = 0 if parked is None else parked.shape[0]
        if x.shape[0] + n_parked < 2:
            return
        if n_parked == 0:
            if kernel is not None:
                if kernel.measured_apart(x, floor):
                    return
            elif pairs_are_apart(x, x * 0.0, self.dt, floor):
                return
        a, b, d = close_pairs(x, floor, self.basis.domain.upper, parked)
        if a.size == 0:
            return
        if self.on_unsafe != "recover":
            shown = describe_close_pairs(a, b, d, x.shape[0])
            warnings.warn(
                f"measured agents {shown} are closer than their keep-out distance "
                f"{keep:g} (agent_keepout): the pair filter lets them part but not come closer "
                "(counted in stats.recoveries); check the measurements",
                UnsafeStateWarning,
                stacklevel=user_stacklevel(),
            )
        self.stats.recoveries += int(np.unique(np.concatenate([a, b[b < x.shape[0]]])).size)

    def _team_step(
        self,
        ob: Observation,
        x: FloatArray,
        v: FloatArray,
        u: FloatArray,
        w: _World,
        res_cornered: NDArray[np.bool_] | None,
    ) -> FloatArray:
        """The pair filter of the team (failed agents included) on the filtered controls."""
        obs, centers, ovel, keep_centers = w.obs, w.centers, w.ovel, w.keep_centers
        shapes, s_off, s_vel, parked, kernel = w.shapes, w.s_off, w.s_vel, w.parked, w.kernel
        self._check_pairs(x, parked, kernel)
        keepout = obs.keepout if self.avoidance else obs.keepout[:0]
        speeds = None if (ovel is None or not self.avoidance) else self._obstacle_speeds(ovel)
        v_cap = float(self.scaling.v_max)

        def slide_ok(idx: NDArray[np.intp], v_next: FloatArray) -> NDArray[np.bool_]:
            """A slide keeps the obstacle braking invariant and the speed cap."""
            start = x[idx] + v[idx] * self.dt
            ok = segment_safe(
                start,
                v_next,
                self.f_max,
                self.dt,
                self.basis.domain,
                keep_centers,
                keepout,
                speeds,
            )
            # a proposal the braking filter scaled onto the cap is there to rounding: a
            # last-bit test would decide differently for equal proposals in the two kernels
            ok &= np.einsum("ni,ni->n", v_next, v_next) <= v_cap * v_cap * (1.0 + 1e-12)
            if shapes is not None:  # and the shapes' (a slide is never undone by them)
                ok &= self._shapes_clear(start, v_next, shapes, s_off, s_vel)
            return ok

        # among moving obstacles braking is not always safe: a cornered agent escapes
        locked = None
        if ovel is not None and res_cornered is not None and res_cornered.any():
            locked = res_cornered
        if kernel is not None and (parked is None or not parked.size):
            # the compiled tests that the pair filter has nothing to do: no pair within
            # reach of the measured state, or no candidate pair unsafe with these controls
            keep = self.agent_keepout * PAIR_INFLATE
            if kernel.team_is_apart(x, v, self.f_max, self.dt, keep):
                return u
            if kernel.pairs_are_safe(x, v, np.ascontiguousarray(u), self.f_max, self.dt, keep):
                return u
        team = second_order_team_filter(
            x,
            v,
            u,
            self.f_max,
            self.dt,
            self.agent_keepout,
            self.basis.domain.upper,
            ob.parked_agents,
            ob.parked_velocities,
            locked=locked,
            slide_ok=slide_ok,
        )
        if team.held.any():
            team = self._evade(
                x,
                v,
                u,
                team,
                centers,
                obs,
                ovel,
                parked,
                ob.parked_velocities,
                locked,
                slide_ok,
            )
        if team.acted.any():
            self.stats.pair_acted += int(team.acted.sum())
            self.stats.pair_held += int(team.held.sum())
        self.stats.pair_conflicts += team.conflicts
        u = team.controls
        if shapes is not None and team.acted.any():
            # an evasion checked against the circles only must keep the shapes' invariant
            u = self._shape_braking(x, v, u, u, shapes, s_off, s_vel, centers, obs.keepout, ovel)
        return u
