"""DART simulation backend: the TRUE Micro-IGES geometry as a dartpy ``Skeleton``.

The robot
    7 revolute joints on a fixed base (the root joint is a revolute joint to the world),
    each with the fixed transform of the true modified-DH chain (``kinematics.py``):
    parent → joint i is RotX(α_i)·TransX(a_i)·RotZ(δ_i)·TransZ(d_i), the joint turns about
    its z axis, and body i's frame is the DH frame after joint i. Body i is the link that
    leaves joint i: a solid cylinder of radius ``link_radius`` and mass ``link_masses[i]``
    with its centre of mass in the middle of the segment it spans, i.e. from the base to
    the first joint frame along −z for body 0 (the shaft end), and from joint i to joint
    i+1 (to the tip for body 6) along +x for bodies 1..6. The tip point is at
    (ℓ_6, 0, 0) in body 6's frame. Gravity ``robot.cfg.gravity``; viscous joint damping
    ``robot.cfg.joint_damping``; no collision shapes (a serial chain of thin links).

The servo
    Each motor is position-servoed through the tendon map. Over a control period of
    N = period / time_step internal steps, the joint reference moves LINEARLY IN JOINT SPACE
    from q(θ_prev) to q(θ_cmd) (θ_prev: the previous command), with the constant velocity
    feedforward q̇_ref = (q(θ_cmd) − q(θ_prev)) / period. (q(θ) is so close to linear over
    one period that this differs from q(θ_ref(t)) of the linear motor reference by
    < 1e-9 rad; computing q once per period keeps the per-step work to two DART calls.)
    The joint servo torque is the PD law

        τ_j = K_p (q_ref − q) + K_d (q̇_ref − q̇),   per joint, [N·m],

    evaluated IMPLICITLY, at the end-of-step state (q_{k+1}, q̇_{k+1}) and q_ref(t_{k+1}):
    the feedforward part K_p q_ref + K_d q̇_ref is applied as joint forces, the feedback
    part −K_p q − K_d q̇ through DART's joint spring (stiffness K_p, rest position 0) and
    joint damping (coefficient K_d + the physical damping), which DART integrates
    semi-implicitly. With the semi-implicit Euler update q_{k+1} = q_k + dt q̇_{k+1} this is
    exactly the PD law above at step k+1, stable for any gains (an explicit PD of the
    needed stiffness on these millimetre links would need ω·dt ≪ 2, i.e. dt ~ 10 µs).

What is reported (``Observation``), at the end of the period
    θ = θ(q) (``Transmission.motor_positions``, least squares), θ̇ = L⁺ q̇
    (``motor_velocities``), tau_true = L(θ)ᵀ τ_j of the servo torques applied in the LAST
    internal step (the sampled value, like a drive's current reading), tip_true = world
    position of the tip point of body 6, and tau / tip = truth + zero-mean Gaussian noise
    with the configured standard deviations, from a ``numpy.random.Generator`` seeded once
    by ``seed`` (its stream continues across resets). Torques are not saturated: they can
    exceed the motor torque bounds, which the controller's constraints must prevent.

The real robot's defects (``backend=dart_real``, ``DartRealBackendConfig.defects``)
    Backlash, hysteresis, the drives' inexact position loop, the homing offset and the
    tracker's rate (``defects.py``): the joint reference is then q(θ_t) of the tendon-side
    angle θ_t at every internal step (q̇_ref by finite differences), θ and θ̇ are the
    motor (encoder) side, τ = L(θ_t)ᵀ τ_j, and the tip reading is held between tracker
    frames (``tip_frames`` counts the readings taken). Without active defects the path
    above runs unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass

import dartpy as dart
import numpy as np

from himpc_cli.backends.base import CommandRejected, Observation, check_command
from himpc_cli.backends.config import DartBackendConfig, NoiseConfig
from himpc_cli.backends.defects import DefectsConfig, MotorDefects
from himpc_cli.robot.kinematics import DHRow
from himpc_cli.robot.model import RobotModel

__all__ = ["CommandRejected", "DartBackend", "LinkBody", "build_skeleton", "link_bodies"]

N_JOINTS = 7


@dataclass(frozen=True)
class LinkBody:
    """Mass properties of one link in its body (DH) frame."""

    mass: float
    """Mass [kg]."""
    com: np.ndarray
    """Centre of mass in the body frame [m], shape (3,)."""
    inertia: np.ndarray
    """Moment of inertia about the centre of mass, body axes [kg·m²], shape (3, 3)."""


def _cylinder_inertia(mass: float, radius: float, length: float, axis: int) -> np.ndarray:
    """Solid cylinder about its centre [kg·m²]: ½ m r² about its axis, m (3r² + l²)/12 across."""
    across = mass * (3.0 * radius**2 + length**2) / 12.0
    moment = np.diag([across, across, across])
    moment[axis, axis] = 0.5 * mass * radius**2
    return moment


def link_bodies(lengths: np.ndarray, masses: list[float], radius: float) -> list[LinkBody]:
    """The 7 link bodies from the link lengths ℓ_0..ℓ_6 [m], masses [kg] and radius [m]:
    body 0 spans (0, 0, −ℓ_0)..0 of its frame, body i ≥ 1 spans 0..(ℓ_i, 0, 0)."""
    if len(masses) != N_JOINTS or len(lengths) != N_JOINTS:
        raise ValueError("robot.link_masses and link_lengths need 7 entries each")
    if min(masses) <= 0.0 or radius <= 0.0:
        raise ValueError("robot.link_masses and robot.link_radius must be positive")
    bodies = []
    for i, (length, mass) in enumerate(zip(lengths, masses, strict=True)):
        if i == 0:
            com, axis = np.array([0.0, 0.0, -0.5 * length]), 2
        else:
            com, axis = np.array([0.5 * length, 0.0, 0.0]), 0
        bodies.append(LinkBody(float(mass), com, _cylinder_inertia(mass, radius, length, axis)))
    return bodies


def _joint_transform(row: DHRow) -> dart.math.Isometry3:
    """Parent body frame → joint frame: RotX(α)·TransX(a)·RotZ(δ)·TransZ(d)."""
    ca, sa = np.cos(row.alpha), np.sin(row.alpha)
    cd, sd = np.cos(row.theta_offset), np.sin(row.theta_offset)
    rot = np.array([[1.0, 0.0, 0.0], [0.0, ca, -sa], [0.0, sa, ca]]) @ np.array(
        [[cd, -sd, 0.0], [sd, cd, 0.0], [0.0, 0.0, 1.0]]
    )
    matrix = np.eye(4)
    matrix[:3, :3] = rot
    matrix[:3, 3] = np.array([row.a, 0.0, 0.0]) + rot[:, 2] * row.d
    transform = dart.math.Isometry3()
    transform.set_matrix(matrix)
    return transform


def build_skeleton(
    robot: RobotModel, joint_names: list[str] | None = None
) -> tuple[dart.dynamics.Skeleton, list[dart.dynamics.BodyNode]]:
    """The true robot as a fixed-base Skeleton (no springs, no damping yet) and its 7
    bodies, base to tip. See the module docstring for the geometry."""
    cfg = robot.cfg
    rows = robot.true.chain.rows
    names = joint_names or list(cfg.joint_names)
    bodies_spec = link_bodies(robot.true_lengths, list(cfg.link_masses), float(cfg.link_radius))
    skel = dart.dynamics.Skeleton(cfg.name)
    parent = None
    bodies: list[dart.dynamics.BodyNode] = []
    for i, (row, spec) in enumerate(zip(rows, bodies_spec, strict=True)):
        props = dart.dynamics.RevoluteJointProperties()
        props.mName = names[i]
        props.mAxis = np.array([0.0, 0.0, 1.0])
        props.mT_ParentBodyToJoint = _joint_transform(row)
        joint, body = skel.createRevoluteJointAndBodyNodePair(
            parent, props, dart.dynamics.BodyNodeProperties()
        )
        body.setName(f"link{i}_{names[i]}")
        body.setInertia(dart.dynamics.Inertia(spec.mass, spec.com, spec.inertia))
        parent = body
        bodies.append(body)
    skel.setGravity(np.asarray(cfg.gravity, dtype=float))
    return skel, bodies


class DartBackend:
    """The simulated robot behind the ``Backend`` interface (see the module docstring).

    Parameters: ``robot`` (its true geometry is simulated, its transmission maps the
    motors), ``cfg`` (time step and servo gains), ``noise`` (measurement noise stds),
    ``seed`` (noise generator seed). ``world`` and ``skeleton`` are exposed for tests.
    """

    def __init__(
        self, robot: RobotModel, cfg: DartBackendConfig, noise: NoiseConfig, seed: int
    ) -> None:
        if not 0.0 < cfg.time_step <= 1.0e-3:
            raise ValueError(f"backend.time_step must be in (0, 1e-3] s, got {cfg.time_step}")
        kp = np.asarray(cfg.servo_stiffness, dtype=float)
        kd = np.asarray(cfg.servo_damping, dtype=float)
        damping = np.asarray(robot.cfg.joint_damping, dtype=float)
        for name, values in (
            ("backend.servo_stiffness", kp),
            ("backend.servo_damping", kd),
            ("robot.joint_damping", damping),
        ):
            if (
                values.shape != (N_JOINTS,)
                or np.any(values < 0.0)
                or not np.all(np.isfinite(values))
            ):
                raise ValueError(f"{name} needs {N_JOINTS} finite non-negative entries")
        if noise.tip_position_std < 0.0 or noise.motor_torque_std < 0.0:
            raise ValueError("noise standard deviations must be non-negative")
        self.robot = robot
        self.transmission = robot.transmission
        self.dt = float(cfg.time_step)
        self.kp, self.kd, self.joint_damping = kp, kd, damping
        self.tip_std = float(noise.tip_position_std)
        self.tau_std = float(noise.motor_torque_std)
        self._rng = np.random.default_rng(seed)
        self._names = robot.motor_names
        self._pos_bounds = robot.position_bounds
        self._vel_bounds = robot.velocity_bounds

        self.skeleton, self.bodies = build_skeleton(robot)
        for i in range(N_JOINTS):
            joint = self.skeleton.getJoint(i)
            joint.setSpringStiffness(0, kp[i])
            joint.setRestPosition(0, 0.0)
            joint.setDampingCoefficient(0, damping[i] + kd[i])
        self.world = dart.simulation.World()
        self.world.setTimeStep(self.dt)
        self.world.setGravity(np.asarray(robot.cfg.gravity, dtype=float))
        self.world.addSkeleton(self.skeleton)
        self._tip_offset = np.array([robot.true_lengths[6], 0.0, 0.0])
        self._forces = np.zeros(N_JOINTS)
        self._closed = False
        self.tip_frames = 0
        """Tip readings (tracker frames) taken since construction: a new one per
        observation, or per tracker frame with ``defects.tracker_rate`` (the emulator's
        tracker numbers its frames by it)."""
        self.tip_frame_time = 0.0
        """Backend time [s] of the newest tip reading."""
        defects: DefectsConfig | None = getattr(cfg, "defects", None)
        self.defects = (
            MotorDefects(defects, list(robot.cfg.active_motors), seed)
            if defects is not None and defects.active()
            else None
        )
        self.reset()

    # ------------------------------------------------------------------ interface
    @property
    def n_motors(self) -> int:
        """Number of active motors n."""
        return self.robot.n_motors

    @property
    def time(self) -> float:
        """Time since the last reset [s]."""
        return self._steps * self.dt

    @property
    def command(self) -> np.ndarray:
        """The last accepted motor command θ_prev [rad], shape (n,) (0 after a reset)."""
        return self._theta_ref.copy()

    def reset(self) -> Observation:
        """Straight home θ = 0 (q = 0) at rest, time 0, reference θ = 0."""
        self._check_open()
        self._steps = 0
        self.world.setTime(0.0)
        self._theta_ref = np.zeros(self.n_motors)
        if self.defects is not None:
            self.defects.reset()
            self._q_ref = self._joint_positions(self.defects.tendon())
            self._next_frame = 0.0
        else:
            self._q_ref = self._joint_positions(self._theta_ref)
        self.skeleton.setPositions(self._q_ref)
        self.skeleton.setVelocities(np.zeros(N_JOINTS))
        self.skeleton.resetAccelerations()
        self.skeleton.setForces(np.zeros(N_JOINTS))
        self._q_dot_ref = np.zeros(N_JOINTS)
        self._last = self._measure()
        return self._last

    def step(self, theta_cmd: np.ndarray, period: float) -> Observation:
        """Run one control period toward ``theta_cmd`` [rad] (n,); see the module docstring.
        ``period`` must be a whole number of internal time steps."""
        self._check_open()
        theta = check_command(
            theta_cmd, self._theta_ref, period, self._pos_bounds, self._vel_bounds, self._names
        )
        n_steps = int(round(period / self.dt))
        if n_steps < 1 or abs(n_steps * self.dt - period) > 1e-9 * max(1.0, period):
            raise ValueError(
                f"control period {period} s is not a whole number of time steps of {self.dt} s"
            )
        if self.defects is not None:
            return self._step_with_defects(theta, n_steps)
        q_start = self._q_ref
        q_end = self._joint_positions(theta)
        q_dot_ref = (q_end - q_start) / period
        forces = self._forces
        # force after k steps: K_p q_ref(t_k) + K_d q̇_ref, q_ref(t_k) = q_start + k Δq / N
        np.multiply(self.kp, q_start, out=forces)
        forces += self.kd * q_dot_ref
        increment = self.kp * (q_end - q_start) / n_steps
        set_forces, world_step = self.skeleton.setForces, self.world.step
        for _ in range(n_steps):
            forces += increment
            set_forces(forces)
            world_step()
        self._steps += n_steps
        self._theta_ref, self._q_ref, self._q_dot_ref = theta, q_end, q_dot_ref
        self._last = self._measure()
        return self._last

    def _step_with_defects(self, theta: np.ndarray, n_steps: int) -> Observation:
        """One period through the defect chain (``defects.py``): q_ref = q(θ_t) at every
        internal step, the implicit PD as in ``step``."""
        assert self.defects is not None
        fractions = np.arange(1, n_steps + 1)[:, None] / n_steps
        reference = self._theta_ref + fractions * (theta - self._theta_ref)
        tendon = self.defects.advance(reference, self.dt)
        q_refs = self._joint_path(tendon)
        q_dots = np.diff(np.vstack([self._q_ref, q_refs]), axis=0) / self.dt
        forces = self.kp * q_refs + self.kd * q_dots
        set_forces, world_step = self.skeleton.setForces, self.world.step
        for k in range(n_steps):
            set_forces(forces[k])
            world_step()
        self._steps += n_steps
        self._theta_ref, self._q_ref, self._q_dot_ref = theta, q_refs[-1], q_dots[-1]
        self._last = self._measure()
        return self._last

    def _joint_path(self, theta: np.ndarray) -> np.ndarray:
        """q(θ) [rad] (N, 7) of motor angles θ (N, n), batched."""
        tr = self.transmission
        q = np.zeros((theta.shape[0], N_JOINTS))
        if tr.roll_column is not None:
            q[:, 0] = theta[:, tr.roll_column] / tr.gear_roll
        q[:, 1:] = 2.0 * np.arcsin(theta @ tr.sine_map.T)
        return q

    def observe(self) -> Observation:
        """The observation at the current time (the last one ``reset``/``step`` returned)."""
        self._check_open()
        return self._last

    def close(self) -> None:
        """Remove the skeleton from the world; the backend is unusable afterwards."""
        if not self._closed:
            self.world.removeAllSkeletons()
            self._closed = True

    # ------------------------------------------------------------------ helpers
    def joint_servo_torques(self) -> np.ndarray:
        """τ_j [N·m] (7,) the servo applied in the last internal step: the PD law at the
        current state and the current reference."""
        q = self.skeleton.getPositions()
        q_dot = self.skeleton.getVelocities()
        return self.kp * (self._q_ref - q) + self.kd * (self._q_dot_ref - q_dot)

    def tip_position(self) -> np.ndarray:
        """World position of the tip point [m], shape (3,), from DART's body transform."""
        transform = self.bodies[-1].getWorldTransform()
        return transform.rotation() @ self._tip_offset + transform.translation()

    def _joint_positions(self, theta: np.ndarray) -> np.ndarray:
        return self.transmission.joint_positions(theta.reshape(-1, 1)).reshape(N_JOINTS)

    def _measure(self) -> Observation:
        q = self.skeleton.getPositions()
        q_dot = self.skeleton.getVelocities()
        theta = self.transmission.motor_positions(q.reshape(-1, 1))
        lmat = self.transmission.jacobian(theta)  # L(θ) (7, n), shared by θ̇ and τ
        # θ̇ = L⁺ q̇, as Transmission.motor_velocities computes it (one L evaluation less)
        theta_dot = np.linalg.lstsq(lmat, q_dot, rcond=None)[0]
        tau_j = self.kp * (self._q_ref - q) + self.kd * (self._q_dot_ref - q_dot)
        tau_true = lmat.T @ tau_j
        tip_true = self.tip_position()
        if self.defects is None:
            tip = tip_true + self._rng.normal(0.0, self.tip_std, 3)
            self._new_frame()
        else:  # the encoders read the motor side; the tracker updates at its own rate
            theta = self.defects.motor.reshape(-1, 1).copy()
            theta_dot = self.defects.motor_velocity.copy()
            tip = self._tracker_reading(tip_true)
        tau = tau_true + self._rng.normal(0.0, self.tau_std, tau_true.size)
        arrays = [theta.reshape(-1), theta_dot, tau, tau_true, tip, tip_true]
        for array in arrays:
            array.flags.writeable = False  # observe() hands out this same sample again
        return Observation(self.time, *arrays)

    def _tracker_reading(self, tip_true: np.ndarray) -> np.ndarray:
        """A new noisy tip frame once a tracker frame time has passed, else the held one."""
        assert self.defects is not None
        period = self.defects.tracker_period
        if period == 0.0 or self.time >= self._next_frame - 1e-9:
            self._held_tip = tip_true + self._rng.normal(0.0, self.tip_std, 3)
            self._new_frame()
            if period > 0.0:
                self._next_frame = (np.floor(self.time / period + 1e-9) + 1.0) * period
        return self._held_tip.copy()

    def _new_frame(self) -> None:
        """Count a new tip reading (a tracker frame) taken now."""
        self.tip_frames += 1
        self.tip_frame_time = self.time

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the DART backend is closed")
