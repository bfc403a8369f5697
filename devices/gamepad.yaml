# Device profile for an Xbox-style gamepad through SDL2 (pygame). See docs/devices.md.
# Raw indices are SDL joystick axis/button numbers; `csa device check gamepad` shows
# what your pad reports. Linux xpad/evdev order: axes 0 left-x, 1 left-y, 2 LT,
# 3 right-x, 4 right-y, 5 RT; buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB.
format: csa.device/1
name: gamepad
description: >-
  Xbox-style gamepad through SDL (pygame): left stick x/y -> ax/ay, right stick y -> az;
  stick up is positive. LB = clutch, RB = dead-man.
kind: gamepad
axes:
  ax: {raw: 0, invert: false}
  ay: {raw: 1, invert: true}    # SDL reports stick-up as negative
  az: {raw: 4, invert: true}
buttons: {clutch: 4, deadman: 5}
dead_zone: 0.1                  # sticks rest a little off centre
gain: [1.0, 1.0, 1.0]
neutral: true                   # average the first readings (hands off at start)
neutral_samples: 20
