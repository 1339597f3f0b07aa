"""The numerical tolerances of ergocover, in one place.

Every tolerance a numerical primitive uses is named here, with the reason for its value. The
primitives of both backends (numpy, and the compiled one of :mod:`ergocover.control._kernels`) read
these names, so the two can never disagree on a threshold. Changing a value changes results:
each one is part of the numbers the paper scenarios reproduce bit for bit.
"""

from __future__ import annotations

import numpy as np

#: Relative slack of every prefilter on squared distances (candidate (agent, obstacle) pairs of
#: the blend, "within reach of a keep-out ball" of the safety filter). ``|r|^2 < R^2`` and
#: ``|r| < R`` can disagree by rounding; with the slack the prefilter never drops a case the
#: exact test that follows would keep (the bump, or the filter, then decides exactly).
PREFILTER_SLACK = 1.0 + 1e-9

#: The pair filters keep this much more than the agents' keep-out ``D``, so that rounding never
#: leaves a pair below ``D`` (:mod:`ergocover.control.safety.team`).
PAIR_INFLATE = 1.0 + 1e-9

#: A blended direction ``|V*|`` at or below this is treated as vanishing (the fields cancel)
#: and replaced by the deterministic fallback tangent. Unit-length terms cancel to about
#: ``1e-16``; anything this small has no usable direction left.
VANISH_TOL = 1e-12

#: The Panagou field ``|F|`` below this fraction of ``|r|^2`` counts as a head-on approach
#: (``p`` parallel to ``r``), where the deterministic tangent is used instead of ``F / |F|``.
HEAD_ON_TOL = 1e-9

#: Below this ``|F| / |r|^2`` (but above :data:`HEAD_ON_TOL`) the radial part of
#: ``(p^T r) r - p |r|^2`` is lost to cancellation, so the direction is recomputed from the
#: tangential part of ``p``. About ``sqrt`` of the double precision, where half the digits
#: of ``F`` are cancellation noise.
CANCEL_TOL = 1e-6

#: A step segment whose closest point lies less than this fraction of the keep-out radius
#: inside a ball only touches it (the rounding of a step that slides along the surface); the
#: safety filter does not act on it.
GRAZE_TOL = 1e-13

#: ``bound * direction`` can exceed ``bound`` by an ulp; scaling by ``1 - 4 eps`` keeps every
#: norm at or below the bound however it is rounded (eq. 24).
BOUND_SHRINK = 1.0 - 4.0 * float(np.finfo(float).eps)

#: Floor of a norm before dividing by it: a zero vector stays zero instead of becoming NaN.
TINY_NORM = 1e-300

#: Candidate speeds just under a bound (escape fans, boundary following), so that the
#: candidate still satisfies the bound after rounding.
SPEED_MARGIN = 1.0 - 1e-12

#: Rounding allowance of a braking segment that runs towards a wall or an obstacle.
BRAKE_TOL = 1e-12

#: Allowance, as a fraction of the domain's longest side, of the guard's braking test of a
#: *measured* second-order state: a state the filter made is clear by ``BRAKE_TOL``, but its
#: velocity is ``v + u dt`` re-rounded, so the test must not read that rounding as danger.
MEASURED_BRAKE_SLACK = 1e-9

#: A cross product shorter than this fraction of its factor counts as zero (the factors are
#: parallel), e.g. the rotation axis of 3-D boundary following.
PARALLEL_TOL = 1e-12
