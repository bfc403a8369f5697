# Device profile for the simulator window's keyboard (csa run --gui). Raw axes 0..2
# are the key pairs of the default key map (docs/devices.md); raw button 0 is space,
# 1 is C. Lower the gains for finer corrections.
format: csa.device/1
name: keyboard
description: >-
  Keys of the simulator window (right/left or D/A: ax, up/down or W/S: ay, E/Q: az;
  space: dead-man, C: clutch); each held key is full deflection.
kind: keyboard
axes:
  ax: {raw: 0, invert: false}
  ay: {raw: 1, invert: false}
  az: {raw: 2, invert: false}
buttons: {clutch: 1, deadman: 0}
dead_zone: 0.0
gain: [1.0, 1.0, 1.0]
neutral: false
