"""Controllers: the contract, both feedback laws, dynamics and the safety layer.

Modules
-------
contract
    :class:`~ergocover.control.contract.Controller` (one call shape for every controller),
    :class:`~ergocover.control.contract.Observation` and the conformance checker
    :func:`~ergocover.control.contract.check_controller`.
blocks
    The optional block-stepping protocol (:class:`~ergocover.control.blocks.BlockStepper`) and
    the typed record an engine hands to it (:class:`~ergocover.control.blocks.BlockRecord`).
first_order, second_order
    The ergodic laws for velocity- and force-bounded agents (eq. 16-18, 21, 24-25, 29-32).
_first_order_team, _second_order_team
    Each controller's pair keeping (a base class of it): measured pairs too close, and the
    pair filter after the obstacle filters.
_first_order_compiled, _second_order_compiled
    Each controller's compiled steps and blocks (a base class of it): the kernel's state for
    the team, one compiled step, the compiled engine loop.
_first_order_filters, _second_order_shapes
    The obstacle side beyond the static circles (a base class of each controller): steering
    out of margins, the shape and moving-obstacle filters and the escape (first order); the
    braking invariant among shapes, parked agents and moving obstacles (second order).
avoidance
    Blending the ergodic direction with the obstacles' fields, pairs of nearby agents.
speed_scaling
    The speed scaling of second-order field tracking (eq. 31-32).
dynamics
    Single and double integrators (eq. 7, 19-20).
safety
    Discrete-time guarantees: obstacles (static, moving, braking), pairs of agents (team) and
    the online guard for measured states.
peers
    The peer methods (``hedac``, ``lawnmower``, ``mezic2011``, ``random-walk``) behind the same
    contract and the same safety layer.
_kernels
    The compiled (numba) step kernels, a private backend and the only package that imports
    numba; loaded lazily (``_kernels.load``).
_arguments
    The checks of the controllers' arguments (obstacles, the target, a saved state): one
    :class:`~ergocover.core.errors.ArgumentError` naming the argument.

Imports only :mod:`ergocover.core` and :mod:`ergocover.geometry`; never pydantic, YAML,
matplotlib or the CLI.
"""
