"""``random-walk``: agents at full speed with a randomly turning heading, reflecting.

The naive baseline: every agent keeps a unit heading ``d_j`` that diffuses on the sphere,
``d_j <- normalise(d_j + turn sqrt(dt) xi_j)`` with standard normal ``xi_j``, and moves at
``u_max`` along it. A step that would leave the box has its outward components reversed, and a
step that would end inside a keep-out ball is reflected specularly about that ball's normal;
the common safety filter then makes the step safe, and the heading becomes the direction of the
velocity actually returned (so a reflection persists). The noise of step ``i`` is drawn from a
generator seeded with ``(seed, i)``: the walk is reproducible and its state is just the headings
and the step counter.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from ergocover.control.peers._base import FloatArray, PeerController, StepContext
from ergocover.core.errors import ConfigurationError


def _unit(v: FloatArray) -> FloatArray:
    norm = np.sqrt(np.einsum("ji,ji->j", v, v))
    return np.asarray(v / np.maximum(norm, 1e-300)[:, None])


@dataclass
class RandomWalkController(PeerController):
    """A reflecting random walk at the speed bound (see the module docstring).

    Parameters
    ----------
    seed
        Seed of the noise (and of the initial headings).
    turn
        Angular diffusion of the heading, in radians per square root of time.
    """

    method: ClassVar[str] = "random-walk"

    seed: int = 0
    turn: float = 3.0
    _heading: FloatArray | None = field(default=None, init=False, repr=False)
    _draws: int = field(default=0, init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        if int(self.seed) != self.seed or self.seed < 0:
            raise ConfigurationError(f"random-walk: seed must be an integer >= 0, got {self.seed}")
        if not (np.isfinite(self.turn) and self.turn >= 0):
            raise ConfigurationError(f"random-walk: turn must be finite and >= 0, got {self.turn}")

    def _rng(self, *tag: int) -> np.random.Generator:
        return np.random.default_rng([int(self.seed), self._draws, *tag])

    def _headings(self, n_agents: int, n: int) -> FloatArray:
        h = self._heading
        if h is None or h.shape != (n_agents, n):
            h = _unit(self._rng(1).standard_normal((n_agents, n)))
        return h

    def propose(self, ctx: StepContext) -> FloatArray:
        """The turned heading at full speed, reflected at walls and keep-out balls.

        Parameters
        ----------
        ctx
            Positions, obstacle centres and basis tables of this step.

        Returns
        -------
        numpy.ndarray
            Velocities ``(N, n)`` of norm ``u_max``.
        """
        x, centers = ctx.positions, ctx.centers
        n_agents, n = x.shape
        h = self._headings(n_agents, n)
        if self.turn > 0:
            xi = self._rng().standard_normal((n_agents, n))
            h = _unit(h + self.turn * np.sqrt(self.dt) * xi)
        self._draws += 1
        step = self.step_length
        end = x + h * step
        h = np.where((end < 0.0) | (end > self.basis.domain.upper), -h, h)
        obs = self.obstacles
        assert obs is not None
        if len(obs):
            end = x + h * step
            r = end[:, None, :] - centers[None, :, :]
            depth = obs.keepout[None, :] - np.sqrt(np.einsum("jmi,jmi->jm", r, r))
            hit = depth.max(axis=1) > 0
            if hit.any():
                worst = np.argmax(depth, axis=1)
                normal = _unit(x - centers[worst])
                dn = np.einsum("ji,ji->j", h, normal)
                bounce = hit & (dn < 0)
                h = np.where(bounce[:, None], h - 2.0 * dn[:, None] * normal, h)
        return np.asarray(self.u_max * h)

    def after_step(self, x: FloatArray, u: FloatArray) -> None:
        speed = np.sqrt(np.einsum("ji,ji->j", u, u))
        h = self._headings(x.shape[0], x.shape[1]).copy()
        moving = speed > 0
        h[moving] = u[moving] / speed[moving, None]
        self._heading = h

    def own_state(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {"draws": np.asarray(self._draws)}
        if self._heading is not None:
            out["heading"] = self._heading
        return out

    def load_own_state(self, state: dict[str, NDArray[Any]]) -> None:
        self._heading = state.get("heading")
        self._draws = int(state.get("draws", np.asarray(0)))

    def agents_added(self, count: int) -> None:
        if self._heading is not None:
            extra = _unit(self._rng(2).standard_normal((count, self._heading.shape[1])))
            self._heading = np.concatenate([self._heading, extra])

    def agents_removed(self, indices: NDArray[np.int_]) -> None:
        if self._heading is not None:
            self._heading = np.delete(self._heading, indices, axis=0)

    def summary_figures(self) -> dict[str, Any]:
        return {"method": self.method, "random_walk_seed": int(self.seed)}
