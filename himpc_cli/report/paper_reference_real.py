"""The paper's published values of its real-robot experiments (Section IV-B), keyed by
table and cell. Units as printed: mm, 10⁻³ N·m for torques, rad/s, s."""

from __future__ import annotations

REAL_MOTORS = ("Elbow 1", "Elbow 2", "Pitch", "Yaw")
AXES = ("x", "y", "z")

TABLE_III = {
    "kinematic": {  # RMSE (mm) of the BNN kinematic model vs the EM tracker
        "Train set": dict(zip(AXES, (1.127, 1.010, 0.458), strict=True)),
        "Test set": dict(zip(AXES, (1.114, 1.034, 0.469), strict=True)),
    },
    "dynamic": {  # RMSE (10⁻³ N·m) of the BNN dynamic model vs the motor torques
        "Train set": dict(zip(REAL_MOTORS, (0.077, 0.045, 0.055, 1.414), strict=True)),
        "Test set": dict(zip(REAL_MOTORS, (0.264, 0.198, 0.122, 0.200), strict=True)),
    },
}
"""Table III: RMSE of the BNN models on the real robot (2700 samples, 70/30 split)."""

TABLE_IV = {
    # shape: T [s], T_act [s], mean s, mean / max |e| (mm) per axis, max |θ̇| (rad/s) and
    # max |τ| (10⁻³ N·m) per motor. Bounds ±100 rad/s, ±4.3e-3 N·m. Hi-MPC only.
    "circle": {
        "T": 60.0,
        "T_act": 89.7,
        "s_mean": 0.85,
        "err_mean": dict(zip(AXES, (0.82, 0.55, 1.21), strict=True)),
        "err_max": dict(zip(AXES, (5.28, 3.87, 3.57), strict=True)),
        "vel_max": dict(zip(REAL_MOTORS, (3.20, 4.81, 3.17, 6.81), strict=True)),
        "tau_max": dict(zip(REAL_MOTORS, (0.44, 0.45, 0.53, 0.30), strict=True)),
    },
    "square": {
        "T": 75.0,
        "T_act": 101.2,
        "s_mean": 0.89,
        "err_mean": dict(zip(AXES, (1.14, 1.07, 1.40), strict=True)),
        "err_max": dict(zip(AXES, (5.07, 5.07, 3.22), strict=True)),
        "vel_max": dict(zip(REAL_MOTORS, (4.14, 5.70, 3.40, 4.98), strict=True)),
        "tau_max": dict(zip(REAL_MOTORS, (0.47, 0.46, 0.52, 0.34), strict=True)),
    },
}
"""Table IV: real-robot tracking with Hi-MPC (z fixed at 52 mm)."""

TABLE_IV_BOUNDS = {"velocity": 100.0, "torque": 4.3e-3}
"""Table IV's bounds, equal for every motor: ±100 rad/s and ±4.3·10⁻³ N·m."""

REAL_WEIGHTS = {
    "position": 1e7,
    "scaling": 1e1,
    "torque": 1e0,
    "velocity": 1e0,
    "slack": 1e8,
    "variance": 1e10,
}
"""Section IV-B-2: the MPC weights of both real-robot paths (multiples of the identity)."""

REAL_ROBOT_NAMES = ("micro_iges_real",)
"""Robot names whose runs ``compare`` lays out as Section IV-B (Tables III-V, Figs. 6-7)."""
