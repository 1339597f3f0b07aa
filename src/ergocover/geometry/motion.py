"""Obstacle motion models (paper section 4C): where each obstacle centre is at time ``t``.

Every model gives the centre ``c(t)`` and its velocity ``c'(t)`` and a bound on its speed (used
by validation). Models that are defined by integration (the random walk) are precomputed on the
simulation grid ``t_k = k dt`` and must be queried there.

Models
------
``Static``           ``c(t) = c0``.
``ConstantVelocity`` ``c(t) = c0 + v t``, reflected specularly at the walls.
``Sinusoid``         ``c_i(t) = c0_i + A_i sin(2 pi t / P_i + phi_i)`` per axis (the authors'
                     section-4C obstacles are of this form).
``Waypoints``        Along the polyline ``c0, w_1, ..., w_k`` at constant speed; with
                     ``loop`` it returns to ``c0`` and repeats, otherwise it stops at the end.
``RandomWalk``       Constant speed, heading diffusing with rate ``turn`` (rad/sqrt(s) in 2-D),
                     seeded, reflected at the walls (the paper's "random manner").
``Track``            Positions and velocities precomputed on the grid; what
                     :func:`random_walks_apart` returns (random walks that give way to the other
                     obstacles).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _reflect(x: FloatArray, upper: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Fold unbounded coordinates into ``[0, L]`` (billiard); returns positions and signs."""
    period = 2.0 * upper
    y = np.mod(x, period)
    back = y > upper
    return np.where(back, period - y, y), np.where(back, -1.0, 1.0)


class Motion:
    """Base class: the centre and velocity of one obstacle."""

    def position(self, t: float) -> FloatArray:
        """Centre at a time.

        Parameters
        ----------
        t
            Time since the start of the run.

        Returns
        -------
        FloatArray
            The centre ``c(t)``, shape ``(n,)``.
        """
        raise NotImplementedError

    def velocity(self, t: float) -> FloatArray:
        """Velocity of the centre at a time.

        Parameters
        ----------
        t
            Time since the start of the run.

        Returns
        -------
        FloatArray
            ``c'(t)``, shape ``(n,)``.
        """
        raise NotImplementedError

    @property
    def max_speed(self) -> float:
        """An upper bound on ``|c'(t)|``."""
        raise NotImplementedError

    @property
    def moves(self) -> bool:
        """Whether the centre ever moves."""
        return self.max_speed > 0


@dataclass(frozen=True)
class Static(Motion):
    """An obstacle that never moves.

    Parameters
    ----------
    center
        The centre ``c0``, shape ``(n,)``.
    """

    center: FloatArray

    # ``_t``: the Motion interface passes the time, which a static centre does not need
    def position(self, _t: float) -> FloatArray:
        return np.asarray(self.center, dtype=float)

    def velocity(self, _t: float) -> FloatArray:
        return np.zeros(len(self.center))

    @property
    def max_speed(self) -> float:
        return 0.0


@dataclass(frozen=True)
class ConstantVelocity(Motion):
    """Constant velocity, reflected at the walls of the box ``[lower, upper]``.

    ergocover passes the box in which the obstacle's keep-out ball stays inside the domain.

    Parameters
    ----------
    center
        Centre ``c0`` at ``t = 0``, shape ``(n,)``.
    v
        Velocity, shape ``(n,)``.
    upper
        Upper corner of the box the centre stays in.
    lower
        Lower corner of that box (``None``: the origin).

    Examples
    --------
    >>> import numpy as np
    >>> m = ConstantVelocity(np.array([0.5, 0.5]), np.array([1.0, 0.0]), np.array([1.0, 1.0]))
    >>> m.position(0.75).tolist(), m.velocity(0.75).tolist()  # reflected at x = 1
    ([0.75, 0.5], [-1.0, 0.0])
    """

    center: FloatArray
    v: FloatArray
    upper: FloatArray
    lower: FloatArray | None = None

    def _fold(self, t: float) -> tuple[FloatArray, FloatArray]:
        lo = np.zeros_like(self.upper) if self.lower is None else np.asarray(self.lower)
        x = np.asarray(self.center) + np.asarray(self.v) * t - lo
        pos, sign = _reflect(x, np.asarray(self.upper) - lo)
        return pos + lo, sign

    def position(self, t: float) -> FloatArray:
        return self._fold(t)[0]

    def velocity(self, t: float) -> FloatArray:
        return np.asarray(self.v) * self._fold(t)[1]

    @property
    def max_speed(self) -> float:
        return float(np.linalg.norm(self.v))


@dataclass(frozen=True)
class Sinusoid(Motion):
    """``c_i(t) = c0_i + A_i sin(2 pi t / P_i + phi_i)`` per axis.

    Parameters
    ----------
    center
        Mean centre ``c0``, shape ``(n,)``.
    amplitude
        Amplitudes ``A_i``, shape ``(n,)``.
    period
        Periods ``P_i > 0``, shape ``(n,)``.
    phase
        Phases ``phi_i`` in radians, shape ``(n,)``.
    """

    center: FloatArray
    amplitude: FloatArray
    period: FloatArray
    phase: FloatArray

    def position(self, t: float) -> FloatArray:
        w = 2.0 * np.pi / np.asarray(self.period)
        return np.asarray(self.center) + np.asarray(self.amplitude) * np.sin(w * t + self.phase)

    def velocity(self, t: float) -> FloatArray:
        w = 2.0 * np.pi / np.asarray(self.period)
        return np.asarray(self.amplitude) * w * np.cos(w * t + self.phase)

    @property
    def max_speed(self) -> float:
        return float(np.linalg.norm(np.asarray(self.amplitude) * 2.0 * np.pi / self.period))


@dataclass(frozen=True)
class Waypoints(Motion):
    """Constant-speed travel along ``center -> points[0] -> ...``, looping if ``loop``.

    Parameters
    ----------
    center
        Start ``c0``, shape ``(n,)``.
    points
        The waypoints ``w_1, ..., w_k``, shape ``(k, n)``.
    speed
        Travel speed (constant along the polyline).
    loop
        Return to ``c0`` and repeat (``True``), or stop at the last waypoint.
    """

    center: FloatArray
    points: FloatArray
    speed: float
    loop: bool = True
    _nodes: FloatArray = field(init=False, repr=False)
    _cum: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        nodes = np.vstack([np.asarray(self.center, float), np.asarray(self.points, float)])
        if self.loop:
            nodes = np.vstack([nodes, nodes[:1]])
        seg = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
        object.__setattr__(self, "_nodes", nodes)
        object.__setattr__(self, "_cum", np.concatenate([[0.0], np.cumsum(seg)]))

    def _locate(self, t: float) -> tuple[int, float, bool]:
        total = float(self._cum[-1])
        s = self.speed * t
        if total == 0:
            return 0, 0.0, False
        if self.loop:
            s = s % total
        elif s >= total:
            return len(self._cum) - 2, 1.0, False
        i = int(np.searchsorted(self._cum, s, side="right") - 1)
        i = min(max(i, 0), len(self._cum) - 2)
        length = self._cum[i + 1] - self._cum[i]
        frac = 0.0 if length == 0 else (s - self._cum[i]) / length
        return i, float(frac), True

    def position(self, t: float) -> FloatArray:
        i, frac, _ = self._locate(t)
        return self._nodes[i] + frac * (self._nodes[i + 1] - self._nodes[i])

    def velocity(self, t: float) -> FloatArray:
        i, _, moving = self._locate(t)
        d = self._nodes[i + 1] - self._nodes[i]
        n = np.linalg.norm(d)
        if not moving or n == 0:
            return np.zeros(self._nodes.shape[1])
        return self.speed * d / n

    @property
    def max_speed(self) -> float:
        return float(self.speed)


@dataclass(frozen=True)
class RandomWalk(Motion):
    """A seeded random walk at constant speed, precomputed on the grid ``k dt``.

    The heading is a unit vector perturbed each step by Gaussian noise of size
    ``turn * sqrt(dt)`` and renormalised; the centre reflects at the walls of
    ``[lower, upper]`` (ergocover passes the box that keeps the keep-out ball in the domain).

    Parameters
    ----------
    center
        Start ``c0``, shape ``(n,)``.
    speed
        Constant speed.
    turn
        Heading diffusion rate (rad/sqrt(s) in 2-D).
    seed
        Seed of the walk's random generator.
    dt
        Grid step; the model is queried at ``t = k dt`` (other times round to the nearest).
    steps
        Number of grid steps to precompute (queries past the end return the last point).
    upper
        Upper corner of the box the centre stays in.
    lower
        Lower corner of that box (``None``: the origin).
    """

    center: FloatArray
    speed: float
    turn: float
    seed: int
    dt: float
    steps: int
    upper: FloatArray
    lower: FloatArray | None = None
    _pos: FloatArray = field(init=False, repr=False)
    _vel: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        n = len(self.center)
        heading = rng.normal(size=n)
        heading /= np.linalg.norm(heading)
        pos = np.empty((self.steps + 2, n))
        vel = np.empty((self.steps + 2, n))
        x = np.asarray(self.center, float).copy()
        lo = np.zeros(n) if self.lower is None else np.asarray(self.lower, float)
        noise = rng.normal(size=(self.steps + 2, n)) * (self.turn * np.sqrt(self.dt))
        for k in range(self.steps + 2):
            pos[k] = x
            vel[k] = self.speed * heading
            x = x + vel[k] * self.dt
            out_lo, out_hi = x < lo, x > self.upper
            x = np.where(out_lo, 2 * lo - x, np.where(out_hi, 2 * self.upper - x, x))
            heading = np.where(out_lo | out_hi, -heading, heading)
            heading = heading + noise[k]
            heading /= np.linalg.norm(heading)
        object.__setattr__(self, "_pos", pos)
        object.__setattr__(self, "_vel", vel)

    def _index(self, t: float) -> int:
        return int(min(max(round(t / self.dt), 0), self.steps + 1))

    def position(self, t: float) -> FloatArray:
        return self._pos[self._index(t)]

    def velocity(self, t: float) -> FloatArray:
        return self._vel[self._index(t)]

    @property
    def max_speed(self) -> float:
        return float(self.speed)


@dataclass(frozen=True)
class ObstacleMotion:
    """The motions of all obstacles, queried as arrays ``(M, n)``.

    Parameters
    ----------
    models
        One motion per obstacle, in the obstacles' order.
    ndim
        Dimension ``n`` of the domain (for the empty arrays when there are no obstacles).
    """

    models: tuple[Motion, ...]
    ndim: int

    def centers(self, t: float) -> FloatArray:
        """All centres at a time.

        Parameters
        ----------
        t
            Time since the start of the run.

        Returns
        -------
        FloatArray
            Shape ``(M, n)``.
        """
        if not self.models:
            return np.zeros((0, self.ndim))
        return np.array([m.position(t) for m in self.models], dtype=float)

    def velocities(self, t: float) -> FloatArray:
        """All centre velocities at a time.

        Parameters
        ----------
        t
            Time since the start of the run.

        Returns
        -------
        FloatArray
            Shape ``(M, n)``.
        """
        if not self.models:
            return np.zeros((0, self.ndim))
        return np.array([m.velocity(t) for m in self.models], dtype=float)

    @property
    def moving(self) -> bool:
        """Whether any obstacle moves."""
        return any(m.moves for m in self.models)

    @property
    def max_speeds(self) -> FloatArray:
        """Speed bound per obstacle."""
        return np.array([m.max_speed for m in self.models], dtype=float)

    def path(self, times: Sequence[float]) -> FloatArray:
        """Centres at several times.

        Parameters
        ----------
        times
            The ``T`` times.

        Returns
        -------
        FloatArray
            Shape ``(T, M, n)``.
        """
        return (
            np.stack([self.centers(t) for t in times])
            if len(times)
            else np.zeros((0, len(self.models), self.ndim))
        )


@dataclass(frozen=True)
class Track(Motion):
    """A motion precomputed on the grid ``t_k = k dt`` (other times round to the nearest).

    Parameters
    ----------
    positions, velocities
        ``(K, n)``: the centre and its velocity at ``k dt``.
    dt
        Grid step.
    speed
        Bound on the speed (for validation).
    """

    positions: FloatArray
    velocities: FloatArray
    dt: float
    speed: float

    def _index(self, t: float) -> int:
        return int(min(max(round(t / self.dt), 0), self.positions.shape[0] - 1))

    def position(self, t: float) -> FloatArray:
        return self.positions[self._index(t)]

    def velocity(self, t: float) -> FloatArray:
        return self.velocities[self._index(t)]

    @property
    def max_speed(self) -> float:
        return float(self.speed)


def random_walks_apart(
    models: Sequence[Motion], keepout: FloatArray, gap: float
) -> tuple[Motion, ...]:
    """Let the random walks among ``models`` give way to every other obstacle.

    Independent walks cross each other and sweep over static obstacles, and an agent caught in
    the closing gap between two keep-out balls can be squeezed with no safe step. Here the
    walks are generated together, step by step, in the obstacles' order: a walker whose next
    keep-out ball would come within ``gap`` of another obstacle's (the others at the same
    time: earlier walkers already moved, later ones not yet, the other models where they
    will be), and closer than now, turns its heading away from that obstacle (a specular
    bounce off the line of centres) and, if that is not enough either, waits one step. Each
    walk draws the same random numbers as :class:`RandomWalk` with its seed, so a walker that
    never meets anyone follows the same path.

    Parameters
    ----------
    models
        All obstacles' motions; the :class:`RandomWalk` ones are regenerated.
    keepout
        ``(M,)``: keep-out radius (radius + margin) of each obstacle.
    gap
        Least distance between two keep-out balls (ergocover: an agent's step).

    Returns
    -------
    tuple of Motion
        ``models`` with each random walk replaced by a :class:`Track`.
    """
    walkers = [i for i, m in enumerate(models) if isinstance(m, RandomWalk)]
    if not walkers or len(models) < 2:
        return tuple(models)
    first = models[walkers[0]]
    assert isinstance(first, RandomWalk)
    dt, steps = first.dt, first.steps
    n = len(first.center)
    walks = [models[i] for i in walkers]
    fixed = [i for i in range(len(models)) if i not in walkers]
    pos = np.empty((len(walkers), steps + 2, n))
    vel = np.empty_like(pos)
    x = np.empty((len(walkers), n))
    heading = np.empty((len(walkers), n))
    noise = []
    lows, highs = [], []
    for w, m in enumerate(walks):
        assert isinstance(m, RandomWalk)
        rng = np.random.default_rng(m.seed)
        h = rng.normal(size=n)
        heading[w] = h / np.linalg.norm(h)
        noise.append(rng.normal(size=(m.steps + 2, n)) * (m.turn * np.sqrt(m.dt)))
        x[w] = np.asarray(m.center, float)
        lows.append(np.zeros(n) if m.lower is None else np.asarray(m.lower, float))
        highs.append(np.asarray(m.upper, float))
    k_walk = keepout[walkers]
    k_fixed = keepout[fixed]
    for k in range(steps + 2):
        pos[:, k] = x
        c_fixed = np.array([models[i].position((k + 1) * dt) for i in fixed]).reshape(-1, n)
        for w, m in enumerate(walks):
            assert isinstance(m, RandomWalk)
            others = np.concatenate([c_fixed, np.delete(x, w, axis=0)])
            reach = np.concatenate([k_fixed, np.delete(k_walk, w)]) + k_walk[w] + gap
            step = np.zeros(n)
            for _attempt in range(2):
                v = m.speed * heading[w]
                nxt = x[w] + v * dt
                out_lo, out_hi = nxt < lows[w], nxt > highs[w]
                nxt = np.where(out_lo, 2 * lows[w] - nxt, np.where(out_hi, 2 * highs[w] - nxt, nxt))
                d = nxt - others
                dist = np.sqrt(np.einsum("mi,mi->m", d, d))
                d0 = x[w] - others
                # too close, and closing (a walk that starts too close may still leave)
                close = (dist < reach) & (dist < np.sqrt(np.einsum("mi,mi->m", d0, d0)))
                if not close.any():
                    heading[w] = np.where(out_lo | out_hi, -heading[w], heading[w])
                    step = nxt - x[w]
                    break
                # bounce off the line of centres of the nearest offender
                j = int(np.argmin(np.where(close, dist - reach, np.inf)))
                u = x[w] - others[j]
                u /= max(float(np.linalg.norm(u)), 1e-300)
                inward = float(heading[w] @ u)
                if inward < 0:
                    heading[w] = heading[w] - 2.0 * inward * u
            vel[w, k] = step / dt
            x[w] = x[w] + step
            heading[w] = heading[w] + noise[w][k]
            heading[w] /= np.linalg.norm(heading[w])
    out = list(models)
    for w, i in enumerate(walkers):
        m = models[i]
        out[i] = Track(pos[w], vel[w], dt, m.max_speed)
    return tuple(out)
