"""Block stepping: the second, optional protocol between an engine and a controller.

A controller that can take many steps in one compiled call (the compiled kernels among static
or moving circles) implements :class:`BlockStepper` besides
:class:`~ergocover.control.contract.Controller`. The engine hands it a :class:`BlockRecord`,
the buffers where the steps of a block are recorded, and the controller writes each step
exactly as :meth:`~ergocover.control.contract.Controller.step` followed by the engine's own
Euler step and bookkeeping would (``tests/sim/test_engine_blocks.py`` checks it bit for bit).
A controller without the protocol is stepped one step at a time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass
class BlockRecord:
    """Where the steps of a block go, and where the block starts.

    Parameters
    ----------
    every
        Steps between recorded samples.
    n_steps
        Steps of the whole run (the last one is always recorded).
    cap
        Records the window ``r_*`` holds.
    u_sum
        ``(N, n)``: the controls summed since the last record (the recorded control is their
        mean over the interval).
    r_t, r_pos, r_ctl, r_phi, r_vel, r_cen
        The record window: times, positions, controls, phi, velocities (second order; the
        positions' array otherwise) and obstacle centres.
    bx, bu, bv, bc
        Every step of the block: positions, controls, velocities (second order) and obstacle
        centres (moving obstacles), ``(block, ., n)``; empty where unused.
    brec
        ``(block,)``: the record index of each step, or -1 where it is not recorded.
    done, k, base, j0
        Steps done before the block, the next record's index, the window's first index and the
        first free row of ``bx``/``bu``/``bv``/``bc`` (set by :meth:`start`).
    v
        Second order: the velocities ``(N, n)``, advanced in place.
    c_now, c_next, c_vel, c_speeds
        Moving obstacles: their centres at each step of the block and one period later, their
        velocities and their speeds; ``None`` among static obstacles.
    """

    every: int
    n_steps: int
    cap: int
    u_sum: FloatArray
    r_t: FloatArray
    r_pos: FloatArray
    r_ctl: FloatArray
    r_phi: FloatArray
    r_vel: FloatArray
    r_cen: FloatArray
    bx: FloatArray
    bu: FloatArray
    bv: FloatArray
    bc: FloatArray
    brec: IntArray
    done: int = 0
    k: int = 0
    base: int = 0
    j0: int = 0
    v: FloatArray | None = None
    c_now: FloatArray | None = None
    c_next: FloatArray | None = None
    c_vel: FloatArray | None = None
    c_speeds: FloatArray | None = None

    def start(self, done: int, k: int, base: int, j0: int) -> None:
        """Set where the next block starts.

        Parameters
        ----------
        done
            Steps done so far.
        k
            Index of the next record.
        base
            Index of the window's first record.
        j0
            First free row of the block buffers.
        """
        self.done, self.k, self.base, self.j0 = done, k, base, j0

    @property
    def moving(self) -> bool:
        """Whether the obstacles' centres over the block are given (moving obstacles)."""
        return self.c_now is not None


@runtime_checkable
class BlockStepper(Protocol):
    """What a controller provides to be stepped a block at a time.

    Attributes
    ----------
    kernel
        The step kernel that runs (``"numpy"`` or ``"numba"``).
    runs_blocks
        Whether the next call of :meth:`run_block` can take steps at all (the compiled kernel,
        circles only, no agent escaping).
    """

    @property
    def kernel(self) -> str:
        """The step kernel (``"numpy"`` or ``"numba"``)."""
        ...

    @property
    def runs_blocks(self) -> bool:
        """Whether :meth:`run_block` can take steps now."""
        ...

    def run_block(self, x: FloatArray, steps: int, rec: BlockRecord) -> tuple[int, int]:
        """Take up to ``steps`` steps from the positions ``x`` (advanced in place).

        Parameters
        ----------
        x
            ``(N, n)`` positions, C-contiguous; the block advances them.
        steps
            The most steps to take.
        rec
            The engine's buffers.

        Returns
        -------
        tuple
            ``(taken, k)``: the steps taken (0 when the next step needs the per-step path) and
            the index of the next record.
        """
        ...


def write_record(
    r_t: FloatArray,
    r_pos: FloatArray,
    r_ctl: FloatArray,
    r: int,
    done: int,
    dt: float,
    x: FloatArray,
    u: FloatArray,
    u_sum: FloatArray,
    every: int,
    k: int,
    n_steps: int,
) -> None:
    """Write record ``r`` after step ``done``: its time, the positions and the controls.

    A primitive of both engines: the engine's per-step path calls it, and the compiled block
    loops of both orders (:mod:`ergocover.control._kernels`) compile this same function. With
    ``every > 1`` the control recorded is the mean of the steps since the record before
    (``u_sum`` over their number), and ``u_sum`` starts again from zero.

    Parameters
    ----------
    r_t, r_pos, r_ctl
        The records' times ``(R,)``, positions and controls ``(R, N, n)``.
    r
        The record's row.
    done
        Steps done, this one included.
    dt
        The step.
    x, u
        ``(N, n)`` positions after the step and its control.
    u_sum
        ``(N, n)`` sum of the controls since the last record (``every > 1``); reset here.
    every, k, n_steps
        Steps between records, the record's number and the steps of the run.
    """
    r_t[r] = done * dt
    r_pos[r] = x
    if every == 1:
        r_ctl[r] = u
    else:
        span = done - min((k - 1) * every, n_steps)
        r_ctl[r] = u_sum / span
        u_sum[:] = 0.0


def kernel_of(ctrl: object) -> str:
    """The step kernel a controller runs: its ``kernel``, or ``"numpy"`` (the peers).

    Parameters
    ----------
    ctrl
        Any controller.

    Returns
    -------
    str
        ``"numpy"`` or ``"numba"``.
    """
    return str(ctrl.kernel) if isinstance(ctrl, BlockStepper) else "numpy"


def check_block_stepper(ctrl: object) -> list[str]:
    """The block-stepping protocol's problems of a controller that claims it (none: ``[]``).

    Parameters
    ----------
    ctrl
        A controller; one without ``run_block`` has nothing to check.

    Returns
    -------
    list of str
        One line per problem.
    """
    if not hasattr(ctrl, "run_block"):
        return []
    if not isinstance(ctrl, BlockStepper):
        return ["has run_block() but not the kernel and runs_blocks of BlockStepper"]
    problems = []
    if ctrl.kernel not in ("numpy", "numba"):
        problems.append(f"kernel must be 'numpy' or 'numba', got {ctrl.kernel!r}")
    runs: object = ctrl.runs_blocks  # a property of the implementation: check what it gives
    if not isinstance(runs, bool):
        problems.append(f"runs_blocks must be a bool, got {runs!r}")
    return problems
