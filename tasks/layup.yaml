format: csa.task/2
name: layup
description: Ten unidirectional roller passes along the span of a wing-like surface at 20 N. Pass 6 is
  misaligned in the nominal model, so a strip is missed without a correction.
surface: ../surfaces/wing.surface.yaml
workpiece:
  mesh: ../surfaces/wing.stl
  position: [0.5, 0.0, 0.15]
  orientation: [0.0, 0.0, 0.0, 1.0]
robot: panda
tool:
  name: roller
input:
  rotation:
  - [-1.0, 0.0, 0.0]
  - [0.0, -1.0, 0.0]
  - [0.0, 0.0, 1.0]
control_rate: 1000
dmp:
  n_basis: 60
segments:
- name: approach_1
  mode: free
  waypoints:
  - t: 0.0
    position: [0.45, 0.0, 0.35]
    orientation: [1.0, 0.0, 0.0, 0.0]
  - t: 1.5
    position: [0.339233, -0.219652, 0.264466]
    orientation: [0.69924, 0.709992, -0.017421, 0.081679]
  - t: 2.3
    position: [0.339233, -0.219652, 0.224466]
    orientation: [0.69924, 0.709992, -0.017421, 0.081679]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_1
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.1, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.1, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_1
  mode: free
  waypoints:
  - t: 0.0
    position: [0.3396, 0.220208, 0.220522]
    orientation: [-0.694317, -0.714806, -0.082046, 0.015606]
  - t: 1.0
    position: [0.3396, 0.220208, 0.270522]
    orientation: [-0.694317, -0.714806, -0.082046, 0.015606]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_2
  mode: free
  waypoints:
  - t: 0.0
    position: [0.3396, 0.220208, 0.270522]
  - t: 1.5
    position: [0.37526, -0.21965, 0.266621]
    orientation: [0.701437, 0.709126, -0.038885, 0.060119]
  - t: 2.3
    position: [0.37526, -0.21965, 0.226621]
    orientation: [0.701437, 0.709126, -0.038885, 0.060119]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_2
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.188889, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.188889, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_2
  mode: free
  waypoints:
  - t: 0.0
    position: [0.375383, 0.220208, 0.222662]
    orientation: [-0.699705, -0.710835, -0.060633, 0.038079]
  - t: 1.0
    position: [0.375383, 0.220208, 0.272662]
    orientation: [-0.699705, -0.710835, -0.060633, 0.038079]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_3
  mode: free
  waypoints:
  - t: 0.0
    position: [0.375383, 0.220208, 0.272662]
  - t: 1.5
    position: [0.411283, -0.219649, 0.266919]
    orientation: [0.702578, 0.708135, -0.053921, 0.044961]
  - t: 2.3
    position: [0.411283, -0.219649, 0.226919]
    orientation: [0.702578, 0.708135, -0.053921, 0.044961]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_3
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.277778, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.277778, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_3
  mode: free
  waypoints:
  - t: 0.0
    position: [0.411235, 0.220208, 0.222958]
    orientation: [-0.703084, -0.707633, -0.045346, 0.053597]
  - t: 1.0
    position: [0.411235, 0.220208, 0.272958]
    orientation: [-0.703084, -0.707633, -0.045346, 0.053597]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_4
  mode: free
  waypoints:
  - t: 0.0
    position: [0.411235, 0.220208, 0.272958]
  - t: 1.5
    position: [0.447251, -0.21965, 0.265876]
    orientation: [0.703215, 0.707192, -0.065062, 0.033701]
  - t: 2.3
    position: [0.447251, -0.21965, 0.225876]
    orientation: [0.703215, 0.707192, -0.065062, 0.033701]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_4
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.366667, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.366667, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_4
  mode: free
  waypoints:
  - t: 0.0
    position: [0.447075, 0.220208, 0.221919]
    orientation: [-0.705369, -0.705043, -0.033869, 0.064974]
  - t: 1.0
    position: [0.447075, 0.220208, 0.271919]
    orientation: [-0.705369, -0.705043, -0.033869, 0.064974]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_5
  mode: free
  waypoints:
  - t: 0.0
    position: [0.447075, 0.220208, 0.271919]
  - t: 1.5
    position: [0.483146, -0.219651, 0.263824]
    orientation: [0.703581, 0.70635, -0.073599, 0.025055]
  - t: 2.3
    position: [0.483146, -0.219651, 0.223824]
    orientation: [0.703581, 0.70635, -0.073599, 0.025055]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_5
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.455556, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.455556, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_5
  mode: free
  waypoints:
  - t: 0.0
    position: [0.482874, 0.220208, 0.219873]
    orientation: [-0.706991, -0.702936, -0.024987, 0.073622]
  - t: 1.0
    position: [0.482874, 0.220208, 0.269873]
    orientation: [-0.706991, -0.702936, -0.024987, 0.073622]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_6
  mode: free
  waypoints:
  - t: 0.0
    position: [0.482874, 0.220208, 0.269873]
  - t: 1.5
    position: [0.54914, -0.219652, 0.258108]
    orientation: [0.703904, 0.705062, -0.085001, 0.013485]
  - t: 2.3
    position: [0.54914, -0.219652, 0.218108]
    orientation: [0.703904, 0.705062, -0.085001, 0.013485]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_6
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.619444, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.619444, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_6
  mode: free
  waypoints:
  - t: 0.0
    position: [0.548737, 0.220208, 0.214168]
    orientation: [-0.708974, -0.699963, -0.013011, 0.085074]
  - t: 1.0
    position: [0.548737, 0.220208, 0.264168]
    orientation: [-0.708974, -0.699963, -0.013011, 0.085074]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_7
  mode: free
  waypoints:
  - t: 0.0
    position: [0.548737, 0.220208, 0.264168]
  - t: 1.5
    position: [0.554722, -0.219652, 0.257532]
    orientation: [0.703919, 0.704966, -0.085789, 0.012683]
  - t: 2.3
    position: [0.554722, -0.219652, 0.217532]
    orientation: [0.703919, 0.704966, -0.085789, 0.012683]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_7
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.633333, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.633333, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_7
  mode: free
  waypoints:
  - t: 0.0
    position: [0.55431, 0.220208, 0.213592]
    orientation: [-0.709104, -0.699751, -0.012177, 0.085863]
  - t: 1.0
    position: [0.55431, 0.220208, 0.263592]
    orientation: [-0.709104, -0.699751, -0.012177, 0.085863]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_8
  mode: free
  waypoints:
  - t: 0.0
    position: [0.55431, 0.220208, 0.263592]
  - t: 1.5
    position: [0.590412, -0.219653, 0.253555]
    orientation: [0.703991, 0.704383, -0.090432, 0.007964]
  - t: 2.3
    position: [0.590412, -0.219653, 0.213555]
    orientation: [0.703991, 0.704383, -0.090432, 0.007964]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_8
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.722222, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.722222, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_8
  mode: free
  waypoints:
  - t: 0.0
    position: [0.589947, 0.220208, 0.209621]
    orientation: [-0.709844, -0.698484, -0.007259, 0.090491]
  - t: 1.0
    position: [0.589947, 0.220208, 0.259621]
    orientation: [-0.709844, -0.698484, -0.007259, 0.090491]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_9
  mode: free
  waypoints:
  - t: 0.0
    position: [0.589947, 0.220208, 0.259621]
  - t: 1.5
    position: [0.626044, -0.219654, 0.249128]
    orientation: [0.704028, 0.703833, -0.094605, 0.003718]
  - t: 2.3
    position: [0.626044, -0.219654, 0.209128]
    orientation: [0.704028, 0.703833, -0.094605, 0.003718]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_9
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.811111, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.811111, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_9
  mode: free
  waypoints:
  - t: 0.0
    position: [0.625532, 0.220208, 0.2052]
    orientation: [-0.710479, -0.69732, -0.00282, 0.094636]
  - t: 1.0
    position: [0.625532, 0.220208, 0.2552]
    orientation: [-0.710479, -0.69732, -0.00282, 0.094636]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: approach_10
  mode: free
  waypoints:
  - t: 0.0
    position: [0.625532, 0.220208, 0.2552]
  - t: 1.5
    position: [0.661619, -0.219655, 0.244282]
    orientation: [-0.70404, -0.703279, 0.098619, 0.000371]
  - t: 2.3
    position: [0.661619, -0.219655, 0.204282]
    orientation: [-0.70404, -0.703279, 0.098619, 0.000371]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
- name: roll_10
  mode: surface
  orientation:
    mode: motion
  waypoints:
  - t: 0.0
    uv: [0.9, 0.06]
    force: 20.0
  - t: 6.0
    uv: [0.9, 0.94]
    force: 20.0
  corrections:
    scale:
      u: 0.1
      v: 0.1
      force: 10.0
    gamma: 1.9
  force_cap: 40.0
- name: lift_10
  mode: free
  waypoints:
  - t: 0.0
    position: [0.661061, 0.220208, 0.20036]
    orientation: [-0.711063, -0.696178, 0.001467, 0.098609]
  - t: 1.0
    position: [0.661061, 0.220208, 0.25036]
    orientation: [-0.711063, -0.696178, 0.001467, 0.098609]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
variability:
- name: misaligned
  kind: path_offset
  segments:
  - roll_6
  offset_uv: [-0.075, 0.0]
quality:
- name: coverage
  kind: coverage
  area_uv:
  - [0.06, 0.06]
  - [0.94, 0.94]
  min_force: 10.0
  footprint: [0.05, 0.004]
  pass:
    min_fraction: 0.98
- name: largest_gap_mm
  kind: largest_gap
  of: coverage
  along: u
  pass:
    max: 5.0
- name: peak_force_n
  kind: peak_force
