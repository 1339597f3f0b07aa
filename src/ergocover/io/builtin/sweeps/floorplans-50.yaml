name: floorplans-50
description: 50 generated floor plans x {ergodic, hedac, lawnmower, random-walk} x {cosine, free-space basis}, 6 first-order agents, 0.5 m footprint, T = 120 s
base: bases/floorplan.yaml
sensor:
  radius: 0.5
metrics:
  phi_times: [30.0, 60.0, 120.0]
  curve_points: 121
world:
  kind: floor-plan
  seed: 0
  count: 50
  plan: {size: [20.0, 15.0], room_min: 3.0, door: [1.0, 1.4], desks: [0, 2], pillars: [0, 1]}
axes:
  method: [ergodic, hedac, lawnmower, random-walk]
  basis:
    - {kind: cosine, modes: 50}
    - {kind: free-space, modes: 200, cell: 0.1}
