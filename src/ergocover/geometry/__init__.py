"""Obstacles and the geometry the controllers steer by.

Modules
-------
obstacles
    Circular (spherical) obstacles with keep-out margins and influence bands.
motion
    How obstacles move: static, constant velocity, the authors' sinusoids, waypoints, random walks.
fields
    Panagou's navigation vector fields, the head-on tangent and their Jacobians (eq. 22-23, 26).
bumps
    The bump functions that blend the fields with the ergodic direction (eq. 24-25).
masking
    A target density zeroed inside obstacles (eq. 33) and its ``mu_k``.
shapes
    Obstacles of any shape (polygons, ellipses, rectangles, boxes, spheres): signed distance,
    outward normal, curvature and segment contact.
maps
    Occupancy-grid maps as obstacles: ROS ``map_server`` semantics and a signed distance field.
floor_plans
    Random floor plans (rooms by recursive division, doors, desks, pillars) as occupancy grids.
shape_fields
    Panagou's field (eq. 22-23) around an obstacle of any shape, on its outward normal.

Imports only :mod:`ergocover.core`, numpy and scipy.
"""
