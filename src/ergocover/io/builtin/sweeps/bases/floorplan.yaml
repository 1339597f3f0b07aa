name: floorplan
description: |
  The base of the floorplans-50 sweep: six first-order agents cover a generated 20 m x 15 m floor
  plan (rooms by recursive division, one door of 1.0-1.4 m per dividing wall, desks and
  pillars; the sweep gives each world its own plan) with a uniform target, at 1 m/s.
map:
  floor_plan: {seed: 0, size: [20.0, 15.0]}
  margin: 0.1
  band: 0.25
basis: {kind: free-space, modes: 200, cell: 0.1}
target: {resolution: 200}
agents: {dynamics: first-order, count: 6, u_max: 1.0}
avoidance:
  agent_radius: 0.1
  agent_margin: 0.12  # keep-out 0.22 >= two radii: the study counts contact below 0.2
  agent_band: 0.25
sensor: {radius: 0.5}
simulation:
  dt: 0.02
  duration: 120.0
  record_every: 5
  stuck_radius: 0.05
