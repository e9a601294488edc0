"""Typed schema of the robot description (Hydra group ``robot``).

Every length is in metres, every angle in radians, masses in kilograms, torques in N·m.
The defaults describe the simulated Micro-IGES tool (paper II-A, IV-A); see
``conf/robot/micro_iges.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from himpc_cli.config.constraints import checked


@dataclass
class TransmissionConfig:
    """Tendon transmission from the 5 motors to the 7 joints (see ``transmission.py``)."""

    roll_gear_ratio: float = checked(30.0, gt=0.0)
    """Motor turns per shaft turn of the roll drive [-]: q_roll = θ_roll / ratio."""
    capstan_radius: list[float] = checked(factory=lambda: [0.0, 2e-3, 2e-3, 2e-3, 2e-3], ge=0.0)
    """Capstan radius per motor [m] (entry 0, the roll, is unused: the roll is geared)."""
    gear_ratio: list[float] = checked(factory=lambda: [1.0, 110.0, 110.0, 140.0, 160.0], gt=0.0)
    """Gearbox reduction between each motor and its capstan [-] (entry 0 unused)."""
    tendon_motor: list[int] = checked(factory=lambda: [1, 1, 2, 2, 3, 4], ge=1)
    """Motor index driving each tendon joint (joints 1..6, i.e. all but the roll)."""
    capstan_coupling: list[float] = checked(factory=lambda: [1.0, 2.0, 1.0, 2.0, 1.0, 1.0], gt=0.0)
    """Capstan angle per unit motor-capstan angle for each tendon joint [-]: the gears
    coupling the two capstans of an elbow turn the distal one twice as far (1:2)."""
    tendon_offsets: list[list[float]] = checked(
        ge=0.0,
        factory=lambda: [
            [0.70e-3, 0.0, 0.0, 0.0, 0.0, 0.0],
            [0.64e-3, 0.70e-3, 0.0, 0.0, 0.0, 0.0],
            [0.08e-3, 0.08e-3, 0.70e-3, 0.0, 0.0, 0.0],
            [0.08e-3, 0.08e-3, 0.64e-3, 0.70e-3, 0.0, 0.0],
            [0.03e-3, 0.03e-3, 0.02e-3, 0.02e-3, 0.60e-3, 0.0],
            [0.02e-3, 0.02e-3, 0.03e-3, 0.03e-3, 0.02e-3, 0.60e-3],
        ],
    )
    """Lower-triangular D [m]: D[k][i] is the in-plane offset from the pivot of joint i at
    which the tendon of joint k crosses it (diagonal: the tendon's own joint). Non-zero
    off-diagonal entries are the coupling of distal tendons through proximal joints."""


@dataclass
class RobotConfig:
    """A tendon-driven serial robot described by a modified Denavit-Hartenberg chain."""

    name: str = "micro_iges"
    """Identifier recorded in every artifact; models refuse data of another robot."""
    motor_names: list[str] = checked(
        min_length=1, factory=lambda: ["roll", "elbow1", "elbow2", "pitch", "yaw"]
    )
    """Names of the motors θ = [θ_R, θ_e1, θ_e2, θ_W, θ_j1] (tables use them)."""
    joint_names: list[str] = field(
        default_factory=lambda: [
            "roll",
            "elbow1_a",
            "elbow1_b",
            "elbow2_a",
            "elbow2_b",
            "wrist_pitch",
            "jaw_yaw",
        ]
    )
    """Names of the 7 revolute joints q, base to tip."""
    active_motors: list[int] = checked(factory=lambda: [0, 1, 2, 3, 4], min_length=1, ge=0)
    """Indices of the motors the controller and the data use; the others are held at 0
    (the real-robot variant of paper IV-B fixes the roll: [1, 2, 3, 4])."""
    motor_position_bounds: list[float] = checked(
        factory=lambda: [280.0, 55.0, 47.0, 74.0, 74.0], gt=0.0, same_length_as="motor_names"
    )
    """Symmetric motor position bounds ±θ_M [rad] (paper IV-A-2)."""
    motor_velocity_bounds: list[float] = checked(
        factory=lambda: [100.0] * 5, gt=0.0, same_length_as="motor_names"
    )
    """Symmetric motor velocity bounds ±θ̇_M [rad/s]."""
    motor_torque_bounds: list[float] = checked(
        factory=lambda: [10.0] * 5, gt=0.0, same_length_as="motor_names"
    )
    """Symmetric motor torque bounds ±τ_M [N·m]."""
    dh_alpha: list[float] = checked(
        same_length_as="joint_names",
        factory=lambda: [
            0.0,
            -1.5707963267948966,
            0.0,
            1.5707963267948966,
            0.0,
            -1.5707963267948966,
            1.5707963267948966,
        ],
    )
    """Modified-DH twist α_{i-1} before joint i [rad]."""
    dh_theta_offset: list[float] = checked(
        same_length_as="joint_names",
        factory=lambda: [0.0, -1.5707963267948966, 0.0, 0.0, 0.0, 0.0, 0.0],
    )
    """Constant offset added to each joint angle [rad] (straight tool at q = 0)."""
    link_lengths: list[float] = checked(
        gt=0.0,
        same_length_as="joint_names",
        factory=lambda: [0.009, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005],
    )
    """True link lengths [m]: shaft end to elbow 1, the elbow-1 link, elbow 1 to elbow 2,
    the elbow-2 link, elbow 2 to wrist, wrist to jaw pivot, jaw pivot to the tip."""
    link_length_errors: list[float] = checked(
        same_length_as="joint_names",
        factory=lambda: [2.0e-3, -2.0e-3, 3.0e-3, -3.0e-3, 4.0e-3, -3.0e-3, 2.3e-3],
    )
    """Approximate-model link length minus true length [m]: the paper's magnitudes
    [2, 2, 3, 3, 4, 3, 2.3] mm (IV-A; it gives no signs) with alternating signs (the
    approximate tool 53.3 mm against the true 50 mm). ``robot=micro_iges_positive`` takes
    them all positive (69.3 mm): then the true tips of the paper's training circles lie
    ~10 mm from the circle the paper tracks, whose MPC 1 error of 0.3 mm (Table II) needs
    data along it."""
    link_masses: list[float] = checked(
        gt=0.0,
        same_length_as="joint_names",
        factory=lambda: [40.0, 30.0, 30.0, 30.0, 30.0, 20.0, 20.0],
    )
    """Mass of each link [kg]: scaled up, as the paper's simulation did, for stability."""
    link_radius: float = checked(2.0e-3, gt=0.0)
    """Radius of the solid cylinders whose inertia each link is given [m]."""
    joint_damping: list[float] = checked(
        ge=0.0,
        same_length_as="joint_names",
        factory=lambda: [100.0, 120.0, 120.0, 120.0, 120.0, 250.0, 250.0],
    )
    """Viscous friction at each joint [N·m·s/rad] (tendon sheath and pivot friction).
    Scaled with the masses: at 5 rad/s motor speed it gives ~1 N·m motor torques, at
    ~50-100 rad/s it pushes the motors beyond the ±10 N·m bounds."""
    gravity: list[float] = checked(factory=lambda: [0.0, 0.0, 9.81], lengths=(3,))
    """Gravity in the base frame [m/s²]: the shaft (+z) hangs downwards by default."""
    transmission: TransmissionConfig = field(default_factory=TransmissionConfig)
    """Tendon transmission parameters."""


@dataclass
class IKSettings:
    """Solver settings of the posture-optimal inverse kinematics."""

    posture_weights: list[float] = checked(factory=lambda: [0.1, 1.0, 1.0, 1.0, 1.0], gt=0.0)
    """w_i of the posture cost, per motor of the full robot (inactive ones are ignored) [-]."""
    tolerance: float = checked(1e-9, gt=0.0)
    """Tip position residual accepted as solved [m]."""
    position_weight: float = checked(1e5, gt=0.0)
    """Weight of the tip residual against the posture cost in the LM phase [1/m]."""
    posture_tolerance: float = checked(1e-9, gt=0.0)
    """Largest relative motor change of an accepted iteration that counts as converged."""
    max_iterations: int = checked(30, ge=1)
    """Newton iterations on the KKT conditions per target."""
    lm_iterations: int = checked(3000, ge=0)
    """Levenberg-Marquardt iterations of the fallback phase (slow along the cheap roll)."""
    max_step: float = checked(0.2, gt=0.0)
    """Largest step per iteration, as a fraction of each motor's bound [-]."""
    barrier_start: float = checked(0.85, ge=0.0, le=1.0)
    """Share of each motor's bound beyond which a cubic barrier joins the posture cost
    [-]: solutions further out are pushed back in (inside it the cost is unchanged)."""
    barrier_weight: float = checked(1.0e3, ge=0.0)
    """Weight b of the barrier b Σ max(0, |θ_i|/θ_M,i − barrier_start)³ [-]."""
