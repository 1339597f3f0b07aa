"""Simulation: the engine, what it runs, and what it returns.

Modules
-------
problem
    :class:`~ergocover.sim.problem.SimConfig` (frozen settings) and
    :class:`~ergocover.sim.problem.Problem` (the objects of one run). The engine never sees a
    scenario file.
engine
    Explicit Euler steps of any contract controller with its dynamics, safety bookkeeping at
    every step, agent events, checkpoints and resume.
_events
    A run's agent events (failures, joins, the failed agents that stay put), a base class of
    the simulation.
_checks
    The safety bookkeeping of every step, checked a block at a time, and the closest pair
    (a base class of the simulation).
_saving
    The record window, checkpoints, the result and the summary of a run (a base class of the
    simulation).
_state
    The simulation's state, declared once for the base classes it is made of.
results
    :class:`~ergocover.sim.results.Result` and its files (written atomically).
summary
    :class:`~ergocover.sim.summary.Summary`, the typed figures of ``summary.json``.
records
    Recorded arrays that stream: a window of records in memory, the rest in a store.
coverage
    Sensor-footprint coverage of a run: the share of the free area seen so far, ``t_cov``.
memory
    How much memory a run needs, and how much the machine has, checked before it starts.
"""
