"""The paper's published values, stored once, keyed by table and cell.

Units as printed in the paper (mm for positions, N·m for torques, rad/s for velocities,
s for times). The simulation here is not the authors' V-REP model, so these are for
comparing trends (who wins, which bounds hold, ratios), not identical numbers.
"""

from __future__ import annotations

MOTORS = ("Roll", "Elbow 1", "Elbow 2", "Pitch", "Yaw")
AXES = ("x", "y", "z")

TABLE_I = {
    "kinematic": {  # RMSE (mm) of the BNN kinematic model, simulation
        "Train set": dict(zip(AXES, (0.108, 0.148, 0.108), strict=True)),
        "Test set": dict(zip(AXES, (0.109, 0.145, 0.108), strict=True)),
    },
    "dynamic": {  # RMSE (N·m) of the BNN dynamic model, simulation
        "Train set": dict(zip(MOTORS, (0.037, 0.046, 0.050, 0.023, 0.022), strict=True)),
        "Test set": dict(zip(MOTORS, (0.037, 0.050, 0.050, 0.024, 0.025), strict=True)),
    },
}
"""Table I: RMSE between the simulated robot and the BNN models."""

TABLE_II = {
    # (shape, controller): T [s], T_act [s], mean s, mean |e| (mm) x y z, max |e| (mm) x y z,
    # max |θ̇| (rad/s) per motor, max |τ| (N·m) per motor. Bounds: ±100 rad/s, ±10 N·m.
    ("circle", "primary"): {
        "T": 60.0,
        "T_act": 63.7,
        "s_mean": 0.94,
        "err_mean": dict(zip(AXES, (0.29, 0.31, 0.78), strict=True)),
        "err_max": dict(zip(AXES, (3.20, 4.01, 5.10), strict=True)),
        "vel_max": dict(zip(MOTORS, (42.70, 48.40, 25.20, 45.90, 52.50), strict=True)),
        "tau_max": dict(zip(MOTORS, (1.17, 76.60, 33.90, 17.70, 0.50), strict=True)),
    },
    ("circle", "himpc"): {
        "T": 60.0,
        "T_act": 64.1,
        "s_mean": 0.93,
        "err_mean": dict(zip(AXES, (0.36, 0.34, 0.89), strict=True)),
        "err_max": dict(zip(AXES, (3.20, 1.50, 2.70), strict=True)),
        "vel_max": dict(zip(MOTORS, (3.70, 5.30, 7.90, 7.02, 11.29), strict=True)),
        "tau_max": dict(zip(MOTORS, (0.52, 4.14, 3.63, 3.31, 0.07), strict=True)),
    },
    ("square", "primary"): {
        # T_act printed as 13.2 in the paper's text extraction (the tracking failed)
        "T": 75.0,
        "T_act": 13.2,
        "s_mean": 0.98,
        "err_mean": dict(zip(AXES, (1.20, 7.00, 1.50), strict=True)),
        "err_max": dict(zip(AXES, (14.50, 9.20, 4.20), strict=True)),
        "vel_max": dict(zip(MOTORS, (36.50, 72.45, 100.0, 100.0, 100.0), strict=True)),
        "tau_max": dict(zip(MOTORS, (5.96, 63.9, 94.20, 55.60, 5.60), strict=True)),
    },
    ("square", "himpc"): {
        "T": 75.0,
        "T_act": 78.0,
        "s_mean": 0.96,
        "err_mean": dict(zip(AXES, (0.70, 0.40, 2.10), strict=True)),
        "err_max": dict(zip(AXES, (1.80, 1.50, 4.20), strict=True)),
        "vel_max": dict(zip(MOTORS, (1.94, 1.55, 1.60, 1.43, 2.61), strict=True)),
        "tau_max": dict(zip(MOTORS, (0.22, 1.17, 0.09, 0.22, 0.01), strict=True)),
    },
}
"""Table II: simulated tracking with the primary MPC alone (MPC 1) and with Hi-MPC."""

FIG4_SIGMA_TAU_MEAN_NORM = {"primary": 18.76, "himpc": 0.61}
"""Section IV-A-2, Fig. 4 text: mean norm of the torque standard deviation σ_τ [N·m] on
the 10 mm circle started from home."""

FIG4_SIGMA_P_LOWER_WITH_HIMPC = True
"""Section IV-A-2 on Fig. 4 (qualitative, no number published): with the primary MPC
alone "the BNN prediction becomes inaccurate, due to the controller driving the robot to
highly uncertain state-space regions"; "With Hi-MPC, instead, the variance is kept low"."""

TABLE_II_BOUNDS = {"velocity": 100.0, "torque": 10.0}
"""Table II's bounds, equal for every motor: ±100 rad/s and ±10 N·m."""

CIRCLE_WEIGHTS = {
    "position": 1e7,
    "scaling": 1e1,
    "torque": 1e1,
    "velocity": 1e-1,
    "slack": 1e8,
    "variance": 1e10,
}
"""Section IV-A-2: the MPC weights of the circle (every one a multiple of the identity),
the only test whose weights are published ("the weights in the cost function of the MPCs
have been heuristically tuned for each test and they are kept the same in both
controllers ... For the other tests, the weights have not been reported for conciseness
since they are in the same order of magnitude")."""

TABLE_V = {
    # real robot: mean and max absolute tip error (mm), initial positioning excluded
    "pinv": {
        "err_mean": dict(zip(AXES, (1.91, 1.21, 0.77), strict=True)),
        "err_max": dict(zip(AXES, (6.28, 4.66, 3.29), strict=True)),
    },
    "himpc": {
        "err_mean": dict(zip(AXES, (0.82, 0.55, 1.21), strict=True)),
        "err_max": dict(zip(AXES, (3.13, 1.67, 3.57), strict=True)),
    },
}
"""Table V: Hi-MPC vs the classical pseudo-inverse controller on the REAL robot (Sec.
IV-B-3; the path is not named, the paper never ran the pseudo-inverse in simulation)."""

TABLE_V_NA = "n/a (real robot, Table V)"
"""The paper cell of a simulated pseudo-inverse comparison: the paper has none."""
