# Scenario II, position and configuration control [ch. 11] (SPEC 7).
id: II
title: position and configuration
duration: 200.0
step: 0.002
initial:
  shape: I
  head_position: [0.0, 0.0, 0.0]
  head_rpy_deg: [0.0, 0.0, 0.0]
tasks:
  - kind: joints
    setpoints:
      - {t: 60.0, shape: U}
      - {t: 120.0, value: [30.0, 0.0, 30.0, 0.0, 30.0, 0.0, 0.0, 0.0]}
  - kind: head
    setpoints:
      - {t: 10.0, value: [3.0, 4.0, -2.0, 0.0, 0.0, 0.0]}
      - {t: 120.0, value: [5.0, 4.0, -1.0, 70.0, 10.0, 70.0]}
