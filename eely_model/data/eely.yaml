# Eely articulated intervention AUV: default model parameters.
#
# Units: SI throughout (m, kg, s, rad, N). Frames: each link frame sits at the link's
# proximal joint, x along the link axis; link 1 (the tail) is the base, link 9 the head.
# Sources: SPEC.md section 1 (links, hydrodynamic coefficients, density) and
# model-notes.md (per-link formulas, thruster layout). Every key is required unless the
# loader documents a default; unknown keys are rejected.

environment:
  # Water density [kg/m^3]: 1000 (fresh water, SPEC 1) so that each link's mass
  # rho*pi*r^2*l equals its displaced mass exactly (neutral buoyancy).
  rho: 1000.0
  # Gravitational acceleration [m/s^2] along inertial +z (NED, z down) (SPEC 1).
  gravity: 9.81
  # Buoyancy B = buoyancy_ratio * rho * V * g; 1.0 is the study's neutral vehicle.
  buoyancy_ratio: 1.0
  # Constant ocean current in the inertial (NED) frame [m/s]; the study has none.
  current: [0.0, 0.0, 0.0]

# Slender-cylinder hydrodynamic coefficients, the same for every link (SPEC 1 table).
# A link may override any of them with its own `hydrodynamics:` mapping.
hydrodynamics:
  C_a: 1.0      # added-mass coefficient of the cross-section [-]
  C_dx: 0.2     # nonlinear surge drag [-]
  C_dphi: 0.1   # nonlinear roll drag [-]
  C_dc: 0.5     # nonlinear cross-flow drag [-]
  C_dl: 0.1     # linear cross-sectional drag [-]
  alpha: 0.2    # added-mass ratio surge/heave [-]
  beta: 0.1     # linear surge drag ratio [-]
  gamma: 0.1    # linear roll drag ratio [-]
  # Gauss-Legendre nodes for the cross-flow integral along each link (model-notes.md);
  # tests/eely_model/test_hydrodynamics.py shows the rule converged at this count.
  quadrature_nodes: 8

# Links from tail (base) to head (SPEC 1 table). Masses are rho*pi*r^2*l to 1e-9 kg so
# that weight equals buoyancy (neutral vehicle, model-notes.md). The study's table rounds
# them to 4 decimals and prints 15.771 kg for link 1, where rho*pi*r^2*l = 15.7771 kg: a
# dropped digit that would leave the tail 0.06 N buoyant. The exact value is used here.
# Centre of gravity and buoyancy default to the link centre [l/2, 0, 0].
links:
  - {name: link1, length: 0.62, radius: 0.09, mass: 15.777078306}
  - {name: link2, length: 0.10, radius: 0.09, mass: 2.544690049}
  - {name: link3, length: 0.59, radius: 0.09, mass: 15.013671292}
  - {name: link4, length: 0.10, radius: 0.09, mass: 2.544690049}
  - {name: link5, length: 0.80, radius: 0.09, mass: 20.357520395}
  - {name: link6, length: 0.10, radius: 0.09, mass: 2.544690049}
  - {name: link7, length: 0.59, radius: 0.09, mass: 15.013671292}
  - {name: link8, length: 0.10, radius: 0.09, mass: 2.544690049}
  - {name: link9, length: 0.37, radius: 0.09, mass: 9.415353183}

# Joint i sits at the front end of link i and turns link i+1 relative to link i.
# Odd joints yaw (link z-axis), even joints pitch (link y-axis) (SPEC 1).
# An axis is `x`, `y`, `z` or a 3-vector in link i's frame (normalised on load).
joints:
  - {name: joint1, axis: z}
  - {name: joint2, axis: y}
  - {name: joint3, axis: z}
  - {name: joint4, axis: y}
  - {name: joint5, axis: z}
  - {name: joint6, axis: y}
  - {name: joint7, axis: z}
  - {name: joint8, axis: y}

# Thrusters (model-notes.md table, from the public configuration of this robot).
# `link` is 1-based; position [m] from the link's proximal joint in the link frame;
# direction is the unit thrust direction in the link frame (normalised on load).
# Thrusters 6 and 7: the public file offsets them 0.1 m laterally; the study's robot has
# no roll authority in the I-shape, so the offsets are zero here (model-notes.md).
thrusters:
  - {name: thruster1, link: 3, position: [0.24, 0.0, 0.0], direction: [0.0, 0.0, 1.0]}   # heave tunnel
  - {name: thruster2, link: 3, position: [0.35, 0.0, 0.0], direction: [0.0, 1.0, 0.0]}   # sway tunnel
  - {name: thruster3, link: 5, position: [0.24, 0.0, 0.0], direction: [0.0, 0.0, 1.0]}   # heave tunnel
  - {name: thruster4, link: 5, position: [0.53, 0.15, 0.0], direction: [1.0, 0.0, 0.0]}  # surge
  - {name: thruster5, link: 5, position: [0.53, -0.15, 0.0], direction: [1.0, 0.0, 0.0]} # surge
  - {name: thruster6, link: 7, position: [0.24, 0.0, 0.0], direction: [0.0, 1.0, 0.0]}   # sway tunnel
  - {name: thruster7, link: 7, position: [0.35, 0.0, 0.0], direction: [0.0, 0.0, 1.0]}   # heave tunnel

actuation:
  # Damping factor lambda of the damped least-squares allocation (SPEC 1) [-].
  allocation_damping: 0.0071

# What the actuators can deliver. The plant applies these only when a scenario's `world`
# section asks for it (world.actuators); the study's perfect world has ideal actuators.
# ASSUMPTIONS: the study gives no limits, no thruster dynamics and no joint torque limit.
# The numbers below are assumptions of the order of a small ROV thruster (a T200-class
# thruster delivers about 50 N forward and 40 N reverse at 16 V and reaches its set-point in
# about 0.1-0.2 s) and of an articulated joint module; the study's own runs command at most
# 32 N per thruster and 88 N m per joint in spikes, 99 % of the time under 10 N and 2 N m
# (measured on scenario III with the three controllers).
actuator_limits:
  thrust_n: [-30.0, 40.0]     # [min, max] thruster force [N]: assumption (reverse weaker)
  torque_max_nm: 50.0         # |joint torque| limit [N m]: assumption
  time_constant_s: 0.1        # thruster first-order lag T_T [s]: assumption
  rate_limit_n_s: 400.0       # thruster force rate limit [N/s]: assumption
