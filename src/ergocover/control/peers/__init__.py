"""Peer methods and baselines behind the controller contract.

Modules
-------
_base
    :class:`~ergocover.control.peers._base.PeerController`: the contract plumbing, the metric
    and the safety layer every peer shares; a peer only proposes velocities.
hedac
    Heat Equation Driven Area Coverage (Ivić, Crnković & Mezić, IEEE T-Cybernetics 2017).
lawnmower
    Boustrophedon sweeps of the free space, split between the agents (2-D).
mezic2011
    The Mathew & Mezić (2011) law with the target zeroed in the obstacles.
random_walk
    Agents at full speed with a randomly turning heading, reflecting at the walls."""
