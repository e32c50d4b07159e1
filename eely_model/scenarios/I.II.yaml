# Scenario I.II, configuration control [ch. 10] (SPEC 7): joints above the end-effector.
id: I.II
title: configuration control
duration: 100.0
step: 0.002
initial:
  shape: I
  head_position: [0.0, 0.0, 0.0]
  head_rpy_deg: [0.0, 0.0, 0.0]
tasks:
  - kind: joints
    setpoints:           # deg (or shape: U / I)
      - {t: 10.0, shape: U}
  - kind: head
    setpoints:
      - {t: 10.0, value: [2.5, -1.5, -1.0, 20.0, 30.0, 50.0]}
