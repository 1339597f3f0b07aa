"""The compiled step kernels (numba): the only package of ergocover that imports numba.

Modules
-------
first_order
    The compiled first-order step (eq. 16-18, 24-29 and the safety filters), its block loop
    and the compiled ``phi`` (eq. 2).
checks
    The compiled tests that the safety layer has nothing to do, the engine's safety
    bookkeeping between blocks, and the cell grid of close pairs.
second_order
    The compiled second-order step (eq. 19-21, 30-32 and the braking invariant) and its block
    loop.
state
    The structured state the kernels take: one named tuple per concept (the harmonic sums'
    tables, the metric, the law's constants, the records, the obstacles' motion).

The numpy modules of :mod:`ergocover.control`, :mod:`ergocover.geometry` and
:mod:`ergocover.core` hold the primitives; these modules compile the same functions
(``register_jitable``), so each primitive is written once. Everything outside this package
loads them through :func:`load` (one error message when numba is missing) or asks
:func:`unavailable` first; an import-linter contract keeps numba out of every other module.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from types import ModuleType
from typing import Any

from ergocover.core.errors import ConfigurationError

#: The one message for a compiled kernel asked for without numba.
NUMBA_MISSING = (
    "the 'numba' step kernel needs numba, a dependency of ergocover that is not importable "
    "here; install it with `pip install numba`, or use the 'numpy' kernel "
    "(simulation.engine: numpy)"
)

_KINDS = ("first_order", "second_order")

#: LLVM optimisation level of the command line's compiles (``NUMBA_OPT``; numba's default is
#: 3). Level 1 compiles paper-fig3's kernels 3-4 times faster (tools/compile_profile.py) and
#: gives the same positions bit for bit (tools/reference_positions.py --check) at the same
#: speed per step (benchmarks case 1).
COMMAND_OPT = "1"


def prefer_fast_compile() -> None:
    """Compile at :data:`COMMAND_OPT` unless ``NUMBA_OPT`` is set: for processes the command
    line owns (``ergocover``, its compile child, the test suite), before numba compiles.

    Library code does not call this: a program that imports ergocover keeps numba's level for
    its own functions unless it sets ``NUMBA_OPT`` itself.
    """
    if "NUMBA_OPT" in os.environ:
        return
    os.environ["NUMBA_OPT"] = COMMAND_OPT
    if sys.modules.get("numba") is not None:  # numba read its settings at import: again
        try:
            from numba.core import config
        except ImportError:  # a numba that does not import: nothing will compile
            return
        config.reload_config()  # type: ignore[no-untyped-call]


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


def compiled_on_disk(kind: str = "first_order") -> bool:
    """Whether numba's cache holds this machine's build of the block loop of ``kind``.

    A cheap look at the cache index (no compile, no load), used to decide whether a run has to
    compile first (:mod:`ergocover.cli._warm` then compiles in a child process, so that Ctrl-C
    acts at once and progress can be shown). ``False`` when in doubt: the caller then compiles,
    which is right, only slower to interrupt.

    Parameters
    ----------
    kind
        ``"first_order"`` or ``"second_order"``.

    Returns
    -------
    bool
        ``True`` if an index entry for this machine and these sources exists.
    """
    try:
        block = load(kind)._block
        cache = block._cache
        codegen = block.targetctx.codegen()
        index = cache._cache_file._load_index()
        return any(cache._index_key(key[0], codegen) == key for key in index)
    except Exception:  # numba's private cache API moved, or no cache: say "not compiled"
        return False


def watch_compiles(
    on_start: Callable[[str], None], on_end: Callable[[str, float], None]
) -> Callable[[], None]:
    """Call ``on_start(name)`` and ``on_end(name, seconds)`` around every numba compile.

    Parameters
    ----------
    on_start, on_end
        Called with the compiled function's qualified name (and, at the end, its seconds,
        nested compiles included).

    Returns
    -------
    callable
        Stops watching.
    """
    import time

    from numba.core import event

    started: dict[int, float] = {}

    def name(ev: Any) -> str:
        return str(ev.data["dispatcher"].py_func.__qualname__).replace(".<locals>", "")

    class _Listener(event.Listener):
        def on_start(self, ev: Any) -> None:
            started[id(ev.data["dispatcher"])] = time.perf_counter()
            on_start(name(ev))

        def on_end(self, ev: Any) -> None:
            t0 = started.pop(id(ev.data["dispatcher"]), time.perf_counter())
            on_end(name(ev), time.perf_counter() - t0)

    listener = _Listener()
    event.register("numba:compile", listener)  # type: ignore[no-untyped-call]
    return lambda: event.unregister("numba:compile", listener)  # type: ignore[no-untyped-call]
