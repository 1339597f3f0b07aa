"""The mathematical core: the workspace, the spectral ergodic metric and target densities.

Modules
-------
domain
    The box ``[0, L1] x ... x [0, Ln]`` (2-D or 3-D).
basis
    The cosine basis ``f_k``, ``h_k`` and the weights ``Lambda_k`` (eq. 3-5), with the separable
    per-axis tables that make a step cost ``O(N n m)`` instead of ``O(N m^n)``.
free_space
    The Neumann eigenfunctions of the Laplacian on the free cells of a plan, a basis whose
    gradient never points through a wall (``basis: {kind: free-space}``).
metric
    The running sums ``S_k`` and ``phi(t)`` (eq. 2, 4, 8).
densities
    Target densities and their coefficients ``mu_k`` by a DCT-II (eq. 5, 33).
errors
    The package's exception types (every user-caused error is an ``ErgocoverError``).
_linalg, _tolerances
    Small array helpers and the named numerical tolerances, shared by the numpy primitives
    and the compiled kernels (private).

This layer imports only numpy and scipy.
"""
