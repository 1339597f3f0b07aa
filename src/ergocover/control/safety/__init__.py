"""Safety in discrete time: nothing unsafe is ever reached at any step, recorded or not.

Modules
-------
static
    First-order filter among static obstacles and the walls.
moving
    First-order filter among moving obstacles (and the stuck agents' escape).
braking
    The braking invariant of force-bounded agents.
team
    Pairs of agents: reciprocal shortening (first order), pairwise braking (second order).
guard
    Measured states a controller cannot keep safe raise ``UnsafeStateError`` (or recover).
shapes
    The same guarantees against obstacles of any shape and occupancy maps, both orders.
_fan
    The fan of escape directions among moving obstacles, and how a candidate is chosen from it.
"""
