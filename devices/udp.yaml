# Device profile for a csa datagram stream (csa device send, or any sender of the
# layout in docs/devices.md). The sender calibrates; this profile is the identity.
# Without a `buttons` mapping the sender's bitmask is passed through.
format: csa.device/1
name: udp
description: >-
  A csa datagram stream (csa device send, or any sender of the documented layout):
  axes and buttons are used as sent.
kind: udp
axes:
  ax: {raw: 0, invert: false}
  ay: {raw: 1, invert: false}
  az: {raw: 2, invert: false}
dead_zone: 0.0
gain: [1.0, 1.0, 1.0]
neutral: false
