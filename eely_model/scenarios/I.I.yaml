# Scenario I.I, singularity avoidance [ch. 10] (SPEC 7): actuation index above the end-effector.
id: I.I
title: singularity avoidance
duration: 100.0          # s (SPEC 7 decision)
step: 0.002              # s
initial:
  shape: U               # q0 = [pi/6 0 pi/6 0 pi/6 0 pi/6 0]
  head_position: [0.0, 0.0, 0.0]    # m, world_ned
  head_rpy_deg: [0.0, 0.0, 0.0]
tasks:                   # highest priority first
  - kind: sigma
    setpoints:
      - {t: 10.0, value: 0.10}      # sigma_0 before
  - kind: head
    setpoints:           # [x y z] m, [roll pitch yaw] deg
      - {t: 10.0, value: [2.5, -1.5, -1.0, 20.0, 30.0, 50.0]}
