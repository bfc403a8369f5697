format: csa.task/2
name: sanding
description: Sand a panel tilted by 10 degrees in three overlapping passes at 5 N. The
  real panel sits 5 to 8 mm off its modelled position across the passes, and a rough
  spot in its middle needs about three times the force.
surface: ../surfaces/plate.surface.yaml
workpiece:
  mesh: ../surfaces/plate.stl
  position: [0.55, 0.0, 0.15]
  orientation: [0.0, 0.0871557, 0.0, 0.9961947]
tool:
  name: pad
control_rate: 1000
dmp:
  n_basis: 80
segments:
- name: approach
  mode: free
  waypoints:
  - t: 0.0
    position: [0.45, -0.05, 0.35]
    orientation: [1.0, 0.0, 0.0, 0.0]
  - t: 1.5
    on_surface: {uv: [0.4, 0.25], standoff: 0.05}
    orientation: {along_normal: true, heading: [1.0, 0.0, 0.0]}
  - t: 2.5
    on_surface: {uv: [0.4, 0.25], standoff: 0.003}
    orientation: {along_normal: true, heading: [1.0, 0.0, 0.0]}
  corrections: {scale: {x: 0.02, y: 0.02, z: 0.02}}
- name: sand
  mode: surface
  orientation: {mode: fixed, heading: [1.0, 0.0, 0.0]}
  waypoints:
  - {t: 0.0, uv: [0.4, 0.25], force: 5.0}
  - {t: 5.0, uv: [0.4, 0.75], force: 5.0}
  - {t: 6.0, uv: [0.5, 0.75], force: 5.0}
  - {t: 11.0, uv: [0.5, 0.25], force: 5.0}
  - {t: 12.0, uv: [0.6, 0.25], force: 5.0}
  - {t: 17.0, uv: [0.6, 0.75], force: 5.0}
  corrections:
    scale: {u: 0.05, v: 0.05, force: 12.0}
    gamma: 1.9
  force_cap: 30.0
  events: {start: [tool_on]}
- name: retreat
  mode: free
  waypoints:
  - t: 0.0
    on_surface: {uv: [0.6, 0.75], standoff: 0.003}
    orientation: {along_normal: true, heading: [1.0, 0.0, 0.0]}
  - t: 1.5
    on_surface: {uv: [0.6, 0.75], standoff: 0.08}
    orientation: {along_normal: true, heading: [1.0, 0.0, 0.0]}
  corrections: {scale: {x: 0.02, y: 0.02, z: 0.02}}
  events: {start: [tool_off]}
variability:
- name: panel
  kind: part_pose
  translation: {uniform: {low: [0.005, 0.0, 0.0], high: [0.008, 0.0, 0.0]}}
- name: rough
  kind: region
  center_uv: [0.5, 0.5]
  radius_uv: 0.03
  force: 15.0
quality:
- name: rough_cleared
  kind: region_work
  region: rough
  work: 0.25
  pass: {min_fraction: 0.75}
- name: sanded
  kind: path_work
  work: 0.06
  exclude: [rough]
  pass: {min_fraction: 0.9}
- name: peak_force_n
  kind: peak_force
  pass: {max: 35.0}
