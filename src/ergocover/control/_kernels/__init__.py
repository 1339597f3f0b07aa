"""The compiled step kernels (numba): the only package of ergocover that imports numba.

Modules
-------
first_order
    The compiled first-order step (eq. 16-18, 24-29 and the safety filters), its block loop,
    the compiled ``phi`` (eq. 2) and the closest-pair search on a cell grid.
second_order
    The compiled second-order step (eq. 19-21, 30-32 and the braking invariant) and its block
    loop.

The numpy modules of :mod:`ergocover.control`, :mod:`ergocover.geometry` and
:mod:`ergocover.core` hold the primitives; these modules compile the same functions
(``register_jitable``), so each primitive is written once. Everything outside this package
loads them through :func:`load` (one error message when numba is missing) or asks
:func:`unavailable` first; an import-linter contract keeps numba out of every other module.
"""

from __future__ import annotations

from types import ModuleType

from ergocover.core.errors import ConfigurationError

#: The one message for a compiled kernel asked for without numba.
NUMBA_MISSING = (
    "the 'numba' step kernel needs numba, a dependency of ergocover that is not importable "
    "here; install it with `pip install numba`, or use the 'numpy' kernel "
    "(simulation.engine: numpy)"
)

_KINDS = ("first_order", "second_order")


def _import(kind: str) -> ModuleType:
    if kind == "first_order":
        from ergocover.control._kernels import first_order

        return first_order
    if kind == "second_order":
        from ergocover.control._kernels import second_order

        return second_order
    raise ValueError(f"unknown kernel module {kind!r}; one of {', '.join(_KINDS)}")


def _numba_missing(err: ImportError) -> bool:
    # numba absent, or a numba that refuses this numpy ("Numba needs NumPy x.y or less")
    return err.name is not None and err.name.split(".")[0] in ("numba", "llvmlite")


def load(kind: str = "first_order") -> ModuleType:
    """The compiled kernel module ``kind``, imported on first use.

    Parameters
    ----------
    kind
        ``"first_order"`` or ``"second_order"``.

    Returns
    -------
    module
        :mod:`ergocover.control._kernels.first_order` or ``.second_order``.

    Raises
    ------
    ConfigurationError
        :data:`NUMBA_MISSING`, when numba cannot be imported.
    """
    try:
        return _import(kind)
    except ImportError as err:
        if _numba_missing(err):
            raise ConfigurationError(NUMBA_MISSING) from None
        raise


def unavailable() -> str | None:
    """Why the compiled kernels cannot be used here, or ``None`` when they can.

    Returns
    -------
    str or None
        The import error's text (numba absent, or incompatible with this numpy).
    """
    try:
        _import("first_order")
    except ImportError as err:
        return str(err)
    return None
