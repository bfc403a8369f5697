# Device profile for a 3Dconnexion SpaceMouse through pyspacemouse (HID, z-up
# convention: +x right, +y away from the user, +z up). Only the three translations are
# used. Raw axis names: x, y, z, roll, pitch, yaw. See docs/devices.md.
format: csa.device/1
name: spacemouse
description: >-
  3Dconnexion SpaceMouse through pyspacemouse (HID z-up convention): translations
  x, y, z -> ax, ay, az; rotations unused. Left button = clutch, right button = dead-man.
kind: spacemouse
axes:
  ax: {raw: x, invert: false}
  ay: {raw: y, invert: false}
  az: {raw: z, invert: false}
buttons: {clutch: 0, deadman: 1}
dead_zone: 0.05
gain: [1.0, 1.0, 1.0]
neutral: false                  # the puck springs back to a hardware zero
