"""Tolerances and physical limits, named, in one place.

Units: metres, seconds, radians, newtons unless a name says otherwise.
"""

from __future__ import annotations

import numpy as np

# --- numerical tolerances -------------------------------------------------------------
#: Newton iterations on the closest-point problem stop once a step in (u, v) (L1, in
#: parameter units) is below this; convergence is quadratic, so the parameter error left
#: is of order step^2 (~1e-12; the tests check round trips to 1e-9).
CLOSEST_POINT_TOL = 1e-6
#: Maximum Newton iterations for the closest-point problem.
CLOSEST_POINT_MAX_ITER = 30
#: Grid resolution (per parameter direction) used to seed closest-point queries.
CLOSEST_POINT_SEED_GRID = 64
#: Cells per side of the plane look-up table that seeds cold closest-point queries on
#: height-field surfaces (see Surface._plane_seed).
CLOSEST_POINT_SEED_TABLE = 96
#: Unit-norm tolerance on quaternions read from files.
QUATERNION_NORM_TOL = 1e-6

# --- Franka Emika Panda (FCI specification, METHOD.md Sec. V-A) -----------------------
PANDA_Q_MIN = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
PANDA_Q_MAX = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
PANDA_DQ_MAX = np.array([2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100])
PANDA_DDQ_MAX = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
PANDA_DDDQ_MAX = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])
PANDA_TAU_MAX = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
PANDA_DTAU_MAX = 1000.0  # Nm/s, every joint
PANDA_CART_V_MAX = 1.7  # m/s
PANDA_CART_A_MAX = 13.0  # m/s^2
PANDA_CART_W_MAX = 2.5  # rad/s
PANDA_CONTROL_PERIOD = 1e-3  # s

# --- process limits -------------------------------------------------------------------
#: Default cap on the commanded normal force (N) when a task sets none.
DEFAULT_FORCE_CAP = 40.0
#: Default margin kept from the (u, v) domain edge by surface corrections (paper: 2 %).
DEFAULT_EDGE_MARGIN = 0.02

# --- live input -----------------------------------------------------------------------
#: s, the longest stale-input timeout of a live device (``csa run --watchdog``, ``csa
#: device check --timeout``).
MAX_WATCHDOG_S = 60.0
