format: csa.task/2
name: rivets
description: Pick three 6.35 mm rivets from a holder and insert each into its hole on the cowling's top
  ridge. Two of the three holes are 3 mm off where the model believes (registration error). (Varied per
  trial, for learned corrections.)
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
  name: gripper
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
segments:
- name: to_holder_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.35
    - -0.15
    - 0.35
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  - t: 2.0
    position:
    - 0.45
    - -0.3
    - 0.27
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    start:
    - gripper_open
- name: pick_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.3
    - 0.27
  - t: 1.5
    position:
    - 0.45
    - -0.3
    - 0.158
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    end:
    - gripper_close
- name: lift_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.3
    - 0.158
  - t: 1.0
    position:
    - 0.45
    - -0.3
    - 0.27
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
- name: transfer_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.3
    - 0.27
  - t: 2.5
    position:
    - 0.5
    - -0.09
    - 0.359303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
- name: insert_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - -0.09
    - 0.359303
  - t: 3.0
    position:
    - 0.5
    - -0.09
    - 0.277303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
  events:
    end:
    - gripper_open
- name: retreat_1
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - -0.09
    - 0.277303
  - t: 1.0
    position:
    - 0.5
    - -0.09
    - 0.359303
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
- name: to_holder_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - -0.09
    - 0.359303
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  - t: 2.0
    position:
    - 0.45
    - -0.34
    - 0.27
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    start:
    - gripper_open
- name: pick_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.34
    - 0.27
  - t: 1.5
    position:
    - 0.45
    - -0.34
    - 0.158
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    end:
    - gripper_close
- name: lift_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.34
    - 0.158
  - t: 1.0
    position:
    - 0.45
    - -0.34
    - 0.27
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
- name: transfer_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.34
    - 0.27
  - t: 2.5
    position:
    - 0.5
    - 0.0
    - 0.359303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
- name: insert_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - 0.0
    - 0.359303
  - t: 3.0
    position:
    - 0.5
    - 0.0
    - 0.277303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
  events:
    end:
    - gripper_open
- name: retreat_2
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - 0.0
    - 0.277303
  - t: 1.0
    position:
    - 0.5
    - 0.0
    - 0.359303
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
- name: to_holder_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - 0.0
    - 0.359303
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  - t: 2.0
    position:
    - 0.45
    - -0.38
    - 0.27
    orientation:
    - 1.0
    - 0.0
    - 0.0
    - 0.0
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    start:
    - gripper_open
- name: pick_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.38
    - 0.27
  - t: 1.5
    position:
    - 0.45
    - -0.38
    - 0.158
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
  events:
    end:
    - gripper_close
- name: lift_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.38
    - 0.158
  - t: 1.0
    position:
    - 0.45
    - -0.38
    - 0.27
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
- name: transfer_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.45
    - -0.38
    - 0.27
  - t: 2.5
    position:
    - 0.5
    - 0.09
    - 0.359303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
- name: insert_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - 0.09
    - 0.359303
  - t: 3.0
    position:
    - 0.5
    - 0.09
    - 0.277303
  corrections:
    scale:
      x: 0.01
      y: 0.01
      z: 0.01
    gamma: 0.9
    learned:
      variables:
      - x
      - y
      - z
  events:
    end:
    - gripper_open
- name: retreat_3
  mode: free
  waypoints:
  - t: 0.0
    position:
    - 0.5
    - 0.09
    - 0.277303
  - t: 1.0
    position:
    - 0.5
    - 0.09
    - 0.359303
  corrections:
    scale:
      x: 0.0
      y: 0.0
      z: 0.0
    gamma: 0.0
variability:
- name: hole_1
  kind: target_offset
  target:
  - 0.5
  - -0.09
  - 0.259303
  offset:
    uniform:
      low:
      - -0.003
      - -0.003
      - 0.0
      high:
      - 0.003
      - 0.003
      - 0.0
  segments:
  - insert_1
- name: hole_2
  kind: target_offset
  target:
  - 0.5
  - 0.0
  - 0.259303
  offset:
    uniform:
      low:
      - -0.003
      - -0.003
      - 0.0
      high:
      - 0.003
      - 0.003
      - 0.0
  segments:
  - insert_2
- name: hole_3
  kind: target_offset
  target:
  - 0.5
  - 0.09
  - 0.259303
  offset:
    uniform:
      low:
      - -0.003
      - -0.003
      - 0.0
      high:
      - 0.003
      - 0.003
      - 0.0
  segments:
  - insert_3
fixtures:
- kind: part_holder
  positions:
  - - 0.45
    - -0.3
    - 0.17
  - - 0.45
    - -0.34
    - 0.17
  - - 0.45
    - -0.38
    - 0.17
quality:
- name: inserted
  kind: targets_reached
  targets:
  - hole_1
  - hole_2
  - hole_3
  event: gripper_open
  tolerance: 0.001
  of_key: of
  list_key: rivets
  index_key: hole
  pass:
    all: true
