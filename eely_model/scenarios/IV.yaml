# Scenario IV, robustness (beyond the study; SPEC 11): scenario III in an imperfect world.
# The controller keeps its nominal model and gains; only the plant and its sensors change.
# Draws come from world.seed (`--set world.seed=N` picks another vehicle, water and noise).
id: IV
title: online singularity avoidance in an imperfect world
duration: 250.0
step: 0.002
initial:
  shape: U
  head_position: [0.0, 0.0, 0.0]
  head_rpy_deg: [0.0, 0.0, 0.0]
tasks:
  - kind: sigma
    set_based:
      sigma_min: 0.10
  - kind: head
    setpoints:
      - {t: 10.0, value: [1.0, 2.0, 2.0, 0.0, 0.0, 0.0]}
      - {t: 60.0, value: [3.0, 3.0, 3.0, 20.0, 10.0, 40.0]}
      - {t: 150.0, value: [5.0, 5.0, 5.0, 40.0, 30.0, 50.0]}
world:
  seed: 1
  uncertainty:
    # every drag coefficient of every link (C_dx, C_dc, C_dphi, C_dl, beta, gamma), each
    # drawn on its own: off by up to 20 %
    drag: {dist: uniform, low: 0.8, high: 1.2}
    # added mass (C_a, and the surge ratio alpha) off by up to 10 %
    added_mass: {dist: uniform, low: 0.9, high: 1.1}
    added_mass_ratio: {dist: uniform, low: 0.9, high: 1.1}
    # thrusters deliver 95-105 % of their force, axes up to 2 deg off
    thruster_gain: {dist: uniform, low: 0.95, high: 1.05}
    thruster_misalignment_deg: {dist: truncated_normal, mean: 0.0, std: 1.0, low: -2.0, high: 2.0}
  current:
    # Gauss-Markov speed around 0.3 m/s and heading around north-east (SPEC 11)
    speed: {mean: 0.3, std: 0.05, time_constant_s: 60.0, min: 0.1, max: 0.5}
    direction_deg: {mean: 45.0, std: 15.0, time_constant_s: 120.0}
    elevation_deg: {mean: 0.0, std: 2.0, time_constant_s: 120.0, min: -10.0, max: 10.0}
  actuators:
    # limits and lag from the parameter file's actuator_limits (assumptions, stated there)
    saturation: true
    lag: true
    faults:
      - {thruster: thruster4, t: 120.0, efficiency: 0.0}     # a surge thruster dies
  sensors:
    # a DVL/USBL-aided inertial navigation system and joint encoders (assumed figures)
    position: {noise_std: 0.01, bias_std: 0.02, bias_time_constant_s: 300.0, rate_hz: 10.0,
               latency_steps: 10}
    attitude_deg: {noise_std: 0.05, bias_std: 0.1, bias_time_constant_s: 300.0, rate_hz: 100.0}
    linear_velocity: {noise_std: 0.005, bias_std: 0.002, bias_time_constant_s: 100.0,
                      rate_hz: 50.0, latency_steps: 5}
    angular_velocity_deg_s: {noise_std: 0.05, bias_std: 0.01, bias_time_constant_s: 100.0}
    joint_angle_deg: {noise_std: 0.01}
    joint_rate_deg_s: {noise_std: 0.1}
