# Scenario III (online singularity avoidance, SPEC 7) with every joint kept inside +-90 deg
# by a set-based joint-limit task (the example's `joint_limit`), above the actuation index
# and the head. In III the joints range to -138 deg (joint 1) and 108 deg (joint 8): here the
# supervisor holds them at the limits, and the head task gives way where it must.
id: III-joint-limits
title: online singularity avoidance within joint limits
duration: 250.0
step: 0.002
initial:
  shape: U
  head_position: [0.0, 0.0, 0.0]
  head_rpy_deg: [0.0, 0.0, 0.0]
tasks:
  - {kind: joint_limit, options: {joint: 1}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 2}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 3}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 4}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 5}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 6}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 7}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - {kind: joint_limit, options: {joint: 8}, set_based: {lower_deg: -90.0, upper_deg: 90.0}}
  - kind: sigma
    set_based:
      sigma_min: 0.10
  - kind: head
    setpoints:
      - {t: 10.0, value: [1.0, 2.0, 2.0, 0.0, 0.0, 0.0]}
      - {t: 60.0, value: [3.0, 3.0, 3.0, 20.0, 10.0, 40.0]}
      - {t: 150.0, value: [5.0, 5.0, 5.0, 40.0, 30.0, 50.0]}
