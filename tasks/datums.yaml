format: csa.task/2
name: datums
description: Trace a sealant seam across the plate 15 mm above it (within 4.2 mm), then touch two datum
  points with the probe. The plate's real seam and datums are a few millimetres off
  the model, by a different amount in every trial.
surface: ../surfaces/plate.surface.yaml
workpiece:
  mesh: ../surfaces/plate.stl
  position: [0.5, 0.0, 0.15]
  orientation: [0.0, 0.0, 0.0, 1.0]
tool:
  name: pad
control_rate: 1000
segments:
- name: approach
  mode: free
  waypoints:
  - {t: 0.0, position: [0.42, -0.14, 0.30], orientation: [1.0, 0.0, 0.0, 0.0]}
  - {t: 2.0, position: [0.5, -0.1, 0.175]}
  - {t: 2.6, position: [0.5, -0.1, 0.175]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
- name: seam
  mode: free
  waypoints:
  - {t: 0.0, position: [0.5, -0.1, 0.175]}
  - {t: 6.0, position: [0.5, 0.1, 0.175]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
- name: to_datum_1
  mode: free
  waypoints:
  - {t: 0.0, position: [0.5, 0.1, 0.175]}
  - {t: 0.5, position: [0.5, 0.1, 0.175]}
  - {t: 2.0, position: [0.56, 0.08, 0.18]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
- name: touch_1
  mode: free
  waypoints:
  - {t: 0.0, position: [0.56, 0.08, 0.18]}
  - {t: 1.5, position: [0.56, 0.08, 0.165]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
  events: {end: [tool_on]}
- name: to_datum_2
  mode: free
  waypoints:
  - {t: 0.0, position: [0.56, 0.08, 0.165]}
  - {t: 2.0, position: [0.44, 0.08, 0.18]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
  events: {start: [tool_off]}
- name: touch_2
  mode: free
  waypoints:
  - {t: 0.0, position: [0.44, 0.08, 0.18]}
  - {t: 1.5, position: [0.44, 0.08, 0.165]}
  corrections: {scale: {x: 0.01, y: 0.01, z: 0.01}}
  events: {end: [tool_on]}
- name: retreat
  mode: free
  waypoints:
  - {t: 0.0, position: [0.44, 0.08, 0.165]}
  - {t: 1.5, position: [0.42, 0.0, 0.30]}
  events: {start: [tool_off]}
variability:
- name: seam_line
  kind: path_offset
  segments: [seam]
  offset: {uniform: {low: [0.005, 0.0, 0.0], high: [0.007, 0.0, 0.0]}}
- name: datum_1
  kind: target_offset
  target: [0.56, 0.08, 0.165]
  offset: {uniform: {low: [0.002, -0.004, 0.0], high: [0.004, -0.002, 0.0]}}
  segments: [touch_1]
- name: datum_2
  kind: target_offset
  target: [0.44, 0.08, 0.165]
  offset: {uniform: {low: [-0.004, 0.002, 0.0], high: [-0.002, 0.004, 0.0]}}
  segments: [touch_2]
quality:
- name: seam_deviation_mm
  kind: path_deviation
  segments: [seam]
  pass: {max: 4.2}
- name: datums_touched
  kind: targets_reached
  targets: [datum_1, datum_2]
  event: tool_on
  tolerance: 0.001
  pass: {all: true}
