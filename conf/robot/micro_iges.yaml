# The simulated Micro-IGES tool (paper II-A, IV-A). Validated against RobotConfig
# (himpc_cli/robot/config.py, where every field is documented). SI units.
defaults:
  - robot_schema
  - _self_

name: micro_iges                 # recorded in every artifact
motor_names: [roll, elbow1, elbow2, pitch, yaw]   # θ = [θ_R, θ_e1, θ_e2, θ_W, θ_j1]
joint_names: [roll, elbow1_a, elbow1_b, elbow2_a, elbow2_b, wrist_pitch, jaw_yaw]
active_motors: [0, 1, 2, 3, 4]   # indices of the motors used (others held at 0)
motor_position_bounds: [280.0, 55.0, 47.0, 74.0, 74.0]   # ±θ_M [rad] (paper IV-A-2)
motor_velocity_bounds: [100.0, 100.0, 100.0, 100.0, 100.0]  # ±θ̇_M [rad/s]
motor_torque_bounds: [10.0, 10.0, 10.0, 10.0, 10.0]      # ±τ_M [N·m]
# Modified-DH twist α_{i-1} before joint i [rad]
dh_alpha: [0.0, -1.5707963267948966, 0.0, 1.5707963267948966, 0.0, -1.5707963267948966,
           1.5707963267948966]
# Constant joint-angle offset [rad] (straight tool at q = 0)
dh_theta_offset: [0.0, -1.5707963267948966, 0.0, 0.0, 0.0, 0.0, 0.0]
# True link lengths [m]: shaft end->elbow 1, elbow-1 link, elbow 1->elbow 2,
# elbow-2 link, elbow 2->wrist, wrist->jaw pivot, jaw pivot->tip. The base frame sits on
# the shaft 9 mm before elbow 1 (tip at 56 mm straight): the paper gives no lengths, and
# with a 3 mm segment (tip at 50 mm) no point of its square at z = 50 mm is within the
# true tool's reach (highest z on the square 47.7-48.9 mm; `track` reports the true
# tool's reach on the simulation as true_reach_*).
link_lengths: [0.009, 0.008, 0.010, 0.008, 0.010, 0.006, 0.005]
# Approximate-model minus true link length [m]: the paper's magnitudes [2,2,3,3,4,3,2.3] mm
# (IV-A) with alternating signs (all positive: robot=micro_iges_positive)
link_length_errors: [0.002, -0.002, 0.003, -0.003, 0.004, -0.003, 0.0023]
link_masses: [40.0, 30.0, 30.0, 30.0, 30.0, 20.0, 20.0]  # [kg], scaled up for stability
link_radius: 0.002               # radius of the cylinders giving each link's inertia [m]
joint_damping: [100.0, 120.0, 120.0, 120.0, 120.0, 250.0, 250.0]  # viscous friction [N·m·s/rad]
gravity: [0.0, 0.0, 9.81]        # in the base frame [m/s²]

transmission:
  roll_gear_ratio: 30.0          # motor turns per shaft turn of the roll [-]
  capstan_radius: [0.0, 0.002, 0.002, 0.002, 0.002]   # per motor [m] (entry 0 unused)
  gear_ratio: [1.0, 110.0, 110.0, 140.0, 160.0]       # gearbox reduction per motor [-]
  tendon_motor: [1, 1, 2, 2, 3, 4]                     # motor driving tendon joints 1..6
  capstan_coupling: [1.0, 2.0, 1.0, 2.0, 1.0, 1.0]     # 1:2 coupling within each elbow [-]
  # Lower-triangular tendon offsets D[k][i] [m]: tendon of joint k at joint i's pivot
  tendon_offsets:
    - [0.00070, 0.0, 0.0, 0.0, 0.0, 0.0]
    - [0.00064, 0.00070, 0.0, 0.0, 0.0, 0.0]
    - [0.00008, 0.00008, 0.00070, 0.0, 0.0, 0.0]
    - [0.00008, 0.00008, 0.00064, 0.00070, 0.0, 0.0]
    - [0.00003, 0.00003, 0.00002, 0.00002, 0.00060, 0.0]
    - [0.00002, 0.00002, 0.00003, 0.00003, 0.00002, 0.00060]
