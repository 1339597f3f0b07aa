"""Files: scenario files, their checks, and building a simulation from one.

Modules
-------
schema
    The pydantic models of a scenario file.
messages
    Validation errors as one-line messages that say what is wrong, where and how to fix it.
checks
    Cross-field physical checks (geometry, motion sweeps, events, braking conditions).
loading
    Reading YAML, the built-in scenarios, ``--set`` overrides, writing a resolved scenario.
build
    A validated scenario turned into a :class:`~ergocover.sim.problem.Problem`.
density_files, saved
    Density images and grids; reading back saved results' scenarios.
world, map_files
    The world beyond circles (shaped obstacles, the occupancy map and its frame); reading
    ROS ``map_server`` YAML with a PGM or PNG image, and ``.npy`` grids.
free_space
    A scenario's free-space basis: its free cells and the eigenpairs, cached on disk.
methods
    Which controller runs a problem: ``ergodic`` (ours) or one of the peer methods.
sweep, study
    Sweep files (axes, random worlds) expanded into runs; running them on Dask, resumably.
"""
