# Scenario III, online singularity avoidance [ch. 12] (SPEC 7): set-based sigma > end-effector.
id: III
title: online singularity avoidance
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
