format: csa.task/1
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
    position: [0.339232, -0.219652, 0.264466]
    orientation: [0.699217, 0.710014, -0.017422, 0.08168]
  - t: 2.3
    position: [0.339232, -0.219652, 0.224466]
    orientation: [0.699217, 0.710014, -0.017422, 0.08168]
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
    position: [0.339598, 0.220208, 0.220521]
    orientation: [-0.694293, -0.71483, -0.082047, 0.015602]
  - t: 1.0
    position: [0.339598, 0.220208, 0.270521]
    orientation: [-0.694293, -0.71483, -0.082047, 0.015602]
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
    position: [0.339598, 0.220208, 0.270521]
  - t: 1.5
    position: [0.37526, -0.21965, 0.266621]
    orientation: [0.701413, 0.70915, -0.038887, 0.060118]
  - t: 2.3
    position: [0.37526, -0.21965, 0.226621]
    orientation: [0.701413, 0.70915, -0.038887, 0.060118]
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
    orientation: [-0.69968, -0.71086, -0.060634, 0.038077]
  - t: 1.0
    position: [0.375383, 0.220208, 0.272662]
    orientation: [-0.69968, -0.71086, -0.060634, 0.038077]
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
    position: [0.411284, -0.21965, 0.266919]
    orientation: [0.702555, 0.708158, -0.053922, 0.04496]
  - t: 2.3
    position: [0.411284, -0.21965, 0.226919]
    orientation: [0.702555, 0.708158, -0.053922, 0.04496]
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
    orientation: [-0.70306, -0.707657, -0.045348, 0.053596]
  - t: 1.0
    position: [0.411235, 0.220208, 0.272958]
    orientation: [-0.70306, -0.707657, -0.045348, 0.053596]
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
    position: [0.447252, -0.21965, 0.265876]
    orientation: [0.703192, 0.707215, -0.065063, 0.033698]
  - t: 2.3
    position: [0.447252, -0.21965, 0.225876]
    orientation: [0.703192, 0.707215, -0.065063, 0.033698]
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
    position: [0.447076, 0.220208, 0.221919]
    orientation: [-0.705345, -0.705067, -0.033871, 0.064974]
  - t: 1.0
    position: [0.447076, 0.220208, 0.271919]
    orientation: [-0.705345, -0.705067, -0.033871, 0.064974]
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
    position: [0.447076, 0.220208, 0.271919]
  - t: 1.5
    position: [0.483148, -0.219651, 0.263824]
    orientation: [0.703557, 0.706373, -0.0736, 0.025052]
  - t: 2.3
    position: [0.483148, -0.219651, 0.223824]
    orientation: [0.703557, 0.706373, -0.0736, 0.025052]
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
    position: [0.482876, 0.220208, 0.219873]
    orientation: [-0.706967, -0.70296, -0.02499, 0.073622]
  - t: 1.0
    position: [0.482876, 0.220208, 0.269873]
    orientation: [-0.706967, -0.70296, -0.02499, 0.073622]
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
    position: [0.482876, 0.220208, 0.269873]
  - t: 1.5
    position: [0.549143, -0.219652, 0.258108]
    orientation: [0.703881, 0.705085, -0.085002, 0.013481]
  - t: 2.3
    position: [0.549143, -0.219652, 0.218108]
    orientation: [0.703881, 0.705085, -0.085002, 0.013481]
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
    position: [0.548741, 0.220208, 0.214167]
    orientation: [-0.708951, -0.699987, -0.013013, 0.085074]
  - t: 1.0
    position: [0.548741, 0.220208, 0.264167]
    orientation: [-0.708951, -0.699987, -0.013013, 0.085074]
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
    position: [0.548741, 0.220208, 0.264167]
  - t: 1.5
    position: [0.554725, -0.219653, 0.257531]
    orientation: [0.703896, 0.704989, -0.08579, 0.01268]
  - t: 2.3
    position: [0.554725, -0.219653, 0.217531]
    orientation: [0.703896, 0.704989, -0.08579, 0.01268]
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
    position: [0.554314, 0.220208, 0.213591]
    orientation: [-0.70908, -0.699775, -0.01218, 0.085863]
  - t: 1.0
    position: [0.554314, 0.220208, 0.263591]
    orientation: [-0.70908, -0.699775, -0.01218, 0.085863]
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
    position: [0.554314, 0.220208, 0.263591]
  - t: 1.5
    position: [0.590416, -0.219653, 0.253555]
    orientation: [0.703968, 0.704406, -0.090432, 0.00796]
  - t: 2.3
    position: [0.590416, -0.219653, 0.213555]
    orientation: [0.703968, 0.704406, -0.090432, 0.00796]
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
    position: [0.589952, 0.220208, 0.209621]
    orientation: [-0.709821, -0.698508, -0.007262, 0.090491]
  - t: 1.0
    position: [0.589952, 0.220208, 0.259621]
    orientation: [-0.709821, -0.698508, -0.007262, 0.090491]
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
    position: [0.589952, 0.220208, 0.259621]
  - t: 1.5
    position: [0.626049, -0.219654, 0.249128]
    orientation: [0.704005, 0.703856, -0.094605, 0.003714]
  - t: 2.3
    position: [0.626049, -0.219654, 0.209128]
    orientation: [0.704005, 0.703856, -0.094605, 0.003714]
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
    position: [0.625537, 0.220208, 0.205199]
    orientation: [-0.710456, -0.697344, -0.002823, 0.094636]
  - t: 1.0
    position: [0.625537, 0.220208, 0.255199]
    orientation: [-0.710456, -0.697344, -0.002823, 0.094636]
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
    position: [0.625537, 0.220208, 0.255199]
  - t: 1.5
    position: [0.661625, -0.219655, 0.244281]
    orientation: [-0.704017, -0.703302, 0.09862, 0.000374]
  - t: 2.3
    position: [0.661625, -0.219655, 0.204281]
    orientation: [-0.704017, -0.703302, 0.09862, 0.000374]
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
    position: [0.661068, 0.220208, 0.200359]
    orientation: [-0.71104, -0.696202, 0.001464, 0.09861]
  - t: 1.0
    position: [0.661068, 0.220208, 0.250359]
    orientation: [-0.71104, -0.696202, 0.001464, 0.09861]
  corrections:
    scale:
      x: 0.02
      y: 0.02
      z: 0.01
    gamma: 0.0
scenario:
  layup_area_uv:
  - [0.06, 0.06]
  - [0.94, 0.94]
  roller_width: 0.05
  min_pressure: 10.0
  misaligned_segment: roll_6
  misalignment_uv: [0.075, 0.0]
