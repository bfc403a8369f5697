format: csa.task/2
name: polishing
description: Polish the exterior of the cowling with three overlapping circles at a light, constant 5
  N. A marked region needs about three times that force to clear. (Varied per trial, for learned corrections.)
surface: ../../surfaces/cowling.surface.yaml
workpiece:
  mesh: ../../surfaces/cowling.stl
  position:
  - 0.5
  - 0.0
  - 0.15
  orientation:
  - 0.0
  - 0.0
  - 0.0
  - 1.0
robot: panda
tool:
  name: pad
input:
  rotation:
  - - -1.0
    - 0.0
    - 0.0
  - - 0.0
    - -1.0
    - 0.0
  - - 0.0
    - 0.0
    - 1.0
control_rate: 1000
dmp:
  n_basis: 100
segments:
- name: approach
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.4
    - 0.0
    - 0.35
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  - t: 1.2
    position:
    - 0.491135
    - -0.0
    - 0.313148
    orientation:
    - 0.999848
    - 0.0
    - 0.017442
    - 0.0
  - t: 2.2
    position:
    - 0.491135
    - -0.0
    - 0.263148
    orientation:
    - 0.999848
    - 0.0
    - 0.017442
    - 0.0
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.02
    gamma: 0.0
- name: circle_1
  mode: surface
  orientation:
    mode: fixed
    heading:
    - 1.0
    - 0.0
    - 0.0
  waypoints:
  - t: 0.0
    uv:
    - 0.48
    - 0.5
    force: 5.0
  - t: 0.5
    uv:
    - 0.463923
    - 0.56
    force: 5.0
  - t: 1.0
    uv:
    - 0.42
    - 0.603923
    force: 5.0
  - t: 1.5
    uv:
    - 0.36
    - 0.62
    force: 5.0
  - t: 2.0
    uv:
    - 0.3
    - 0.603923
    force: 5.0
  - t: 2.5
    uv:
    - 0.256077
    - 0.56
    force: 5.0
  - t: 3.0
    uv:
    - 0.24
    - 0.5
    force: 5.0
  - t: 3.5
    uv:
    - 0.256077
    - 0.44
    force: 5.0
  - t: 4.0
    uv:
    - 0.3
    - 0.396077
    force: 5.0
  - t: 4.5
    uv:
    - 0.36
    - 0.38
    force: 5.0
  - t: 5.0
    uv:
    - 0.42
    - 0.396077
    force: 5.0
  - t: 5.5
    uv:
    - 0.463923
    - 0.44
    force: 5.0
  - t: 6.0
    uv:
    - 0.48
    - 0.5
    force: 5.0
  - t: 6.8
    uv:
    - 0.62
    - 0.5
    force: 5.0
  corrections:
    scale:
      u: 0.05
      v: 0.05
      force: 12.0
    gamma: 1.9
    learned:
      variables:
      - u
      - v
      - force
  force_cap: 30.0
  events:
    start:
    - tool_on
- name: circle_2
  mode: surface
  orientation:
    mode: fixed
    heading:
    - 1.0
    - 0.0
    - 0.0
  waypoints:
  - t: 0.0
    uv:
    - 0.62
    - 0.5
    force: 5.0
  - t: 0.5
    uv:
    - 0.603923
    - 0.56
    force: 5.0
  - t: 1.0
    uv:
    - 0.56
    - 0.603923
    force: 5.0
  - t: 1.5
    uv:
    - 0.5
    - 0.62
    force: 5.0
  - t: 2.0
    uv:
    - 0.44
    - 0.603923
    force: 5.0
  - t: 2.5
    uv:
    - 0.396077
    - 0.56
    force: 5.0
  - t: 3.0
    uv:
    - 0.38
    - 0.5
    force: 5.0
  - t: 3.5
    uv:
    - 0.396077
    - 0.44
    force: 5.0
  - t: 4.0
    uv:
    - 0.44
    - 0.396077
    force: 5.0
  - t: 4.5
    uv:
    - 0.5
    - 0.38
    force: 5.0
  - t: 5.0
    uv:
    - 0.56
    - 0.396077
    force: 5.0
  - t: 5.5
    uv:
    - 0.603923
    - 0.44
    force: 5.0
  - t: 6.0
    uv:
    - 0.62
    - 0.5
    force: 5.0
  - t: 6.8
    uv:
    - 0.76
    - 0.5
    force: 5.0
  corrections:
    scale:
      u: 0.05
      v: 0.05
      force: 12.0
    gamma: 1.9
    learned:
      variables:
      - u
      - v
      - force
  force_cap: 30.0
- name: circle_3
  mode: surface
  orientation:
    mode: fixed
    heading:
    - 1.0
    - 0.0
    - 0.0
  waypoints:
  - t: 0.0
    uv:
    - 0.76
    - 0.5
    force: 5.0
  - t: 0.5
    uv:
    - 0.743923
    - 0.56
    force: 5.0
  - t: 1.0
    uv:
    - 0.7
    - 0.603923
    force: 5.0
  - t: 1.5
    uv:
    - 0.64
    - 0.62
    force: 5.0
  - t: 2.0
    uv:
    - 0.58
    - 0.603923
    force: 5.0
  - t: 2.5
    uv:
    - 0.536077
    - 0.56
    force: 5.0
  - t: 3.0
    uv:
    - 0.52
    - 0.5
    force: 5.0
  - t: 3.5
    uv:
    - 0.536077
    - 0.44
    force: 5.0
  - t: 4.0
    uv:
    - 0.58
    - 0.396077
    force: 5.0
  - t: 4.5
    uv:
    - 0.64
    - 0.38
    force: 5.0
  - t: 5.0
    uv:
    - 0.7
    - 0.396077
    force: 5.0
  - t: 5.5
    uv:
    - 0.743923
    - 0.44
    force: 5.0
  - t: 6.0
    uv:
    - 0.76
    - 0.5
    force: 5.0
  corrections:
    scale:
      u: 0.05
      v: 0.05
      force: 12.0
    gamma: 1.9
    learned:
      variables:
      - u
      - v
      - force
  force_cap: 30.0
- name: retreat
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.609593
    - -0.0
    - 0.234002
    orientation:
    - 0.974372
    - -0.0
    - -0.224944
    - 0.0
  - t: 1.5
    position:
    - 0.609593
    - -0.0
    - 0.334002
    orientation:
    - 0.974372
    - -0.0
    - -0.224944
    - 0.0
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.02
    gamma: 0.0
  events:
    start:
    - tool_off
variability:
- name: marked
  kind: region
  center_uv:
    uniform:
      low:
      - 0.46
      - 0.6
      high:
      - 0.54
      - 0.63
  radius_uv: 0.03
  force: 18.0
quality:
- name: marked_cleared
  kind: region_work
  region: marked
  work: 0.3
  tool_radius: 0.015
  pass:
    min_fraction: 0.95
- name: rest_polished
  kind: path_work
  work: 0.08
  tool_radius: 0.015
  core: 0.7
  exclude:
  - marked
  pass:
    min_fraction: 0.9
- name: peak_force_n
  kind: peak_force
