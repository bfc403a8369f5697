"""Pure math of corrective shared autonomy: numpy and scipy only.

Nothing in this package reads files, talks to a simulator or logs. A test imports it
with pybullet, trimesh, rerun and mcap hidden to prove it.
"""
