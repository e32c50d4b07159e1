rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    eely_run: '{"scenario": "IV", "title": "online singularity avoidance in an imperfect
      world", "controller": "gsta", "duration_s": 3.0, "step_s": 0.002, "steps": 1500,
      "record_every": 1, "tasks": ["sigma (set-based)", "head"], "sigma_min": 0.1,
      "activation": {"law": "switch"}, "allocation": {"method": "dls", "damping":
      "fixed", "lambda": null, "threshold": 0.05, "failed": []}, "joint_names": ["joint1",
      "joint2", "joint3", "joint4", "joint5", "joint6", "joint7", "joint8"], "thruster_names":
      ["thruster1", "thruster2", "thruster3", "thruster4", "thruster5", "thruster6",
      "thruster7"], "components": ["sigma", "x", "y", "z", "ex", "ey", "ez"], "world":
      {"seed": 1, "drawn": {"added_mass": [1.0763098274674583, 1.0789040398336167,
      0.9406199284376506, 0.977983192085707, 1.0925084796138131, 0.9888699299283702,
      0.9620770097842135, 1.0994178671704604, 0.9709779852669413], "added_mass_ratio":
      [0.9887947322537423, 1.016831262206462, 1.096123674912899, 1.0528822931829984,
      1.0675164067449565, 0.9998318052038939, 0.9255839992257591, 0.9512904063713051,
      0.9044027443128195], "drag": {"C_dx": [0.8970605417408125, 0.8808093315225192,
      1.06916563960384, 0.8751929821971327, 0.9935778145870873, 0.991260684274679,
      1.1002959497998517, 1.1435837339198431, 0.8557859261235712], "C_dc": [0.9761694975303483,
      1.0741107729891886, 1.0572090116092365, 1.0803202486894645, 0.867958040470124,
      1.1746768284386326, 1.1854717078680195, 0.9461870053153505, 0.9508793662056851],
      "C_dphi": [0.9242663221548951, 0.9421553386918302, 1.1774012496281925, 0.9267414692800917,
      1.1055756220074704, 1.1925686680761896, 0.874689019669066, 0.8098100195090239,
      1.030577877227439], "C_dl": [0.8269944658066031, 1.1499717576366715, 0.9809607976019893,
      1.1039699928150744, 1.1733610441077953, 0.868260114529484, 0.8991242194536204,
      0.949026882334712, 1.0518086347444067], "beta": [1.1761688908815073, 1.0213470668483444,
      0.9506915934160001, 1.0991093378625134, 1.0625635163976137, 1.1357315467120501,
      0.8067379173907888, 0.9149485698413196, 1.1161253748160451], "gamma": [1.133780365645723,
      1.059451618254633, 0.8991493850428103, 0.9003290093407925, 0.8283444135131441,
      1.0538436263385536, 1.073642967562833, 1.0004140495219476, 0.9285461776464714]},
      "thruster_gain": [1.0134455260130812, 0.9661284042150773, 1.0001555652586696,
      1.0457674690912253, 0.9693568892060223, 0.9805013709483209, 1.0238102198952839],
      "thruster_misalignment_deg": [[0.895213833815253, -1.404152666162783], [-0.17836024171999101,
      -0.7921690566473177], [1.316267218501197, -1.5980775579487758], [0.07068282391733807,
      0.12998005798353665], [1.2975289469544244, 0.6985969917512891], [0.028334056892574993,
      -0.11830786124057567], [1.3439573297370297, -0.1799535303653253]]}, "actuators":
      {"saturation": true, "lag": true, "rate_limit": false, "thrust_n": [-30.0, 40.0],
      "torque_max_nm": 50.0, "time_constant_s": 0.1, "rate_limit_n_s": 400.0, "faults":
      [{"kind": "thruster", "index": 4, "t": 1.5, "efficiency": 0.0}]}, "effects":
      ["uncertainty", "current", "actuators", "sensors"]}, "status": "completed",
      "reason": "", "wall_s": 1.879}'
  duration:
    nanoseconds: 3000000000
  files:
  - duration:
      nanoseconds: 3000000000
    message_count: 18002
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 18002
  relative_file_paths:
  - bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1500
    topic_metadata:
      name: /clock
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 1500
    topic_metadata:
      name: /eely/state/odometry
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1500
    topic_metadata:
      name: /eely/state/joints
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/state/head
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: geometry_msgs/msg/PoseStamped
      type_description_hash: 
        RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8
  - message_count: 1500
    topic_metadata:
      name: /eely/cmd/actuators
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/reference/head
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: trajectory_msgs/msg/JointTrajectory
      type_description_hash: 
        RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e
  - message_count: 1500
    topic_metadata:
      name: /eely/supervisor/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/controller/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/controller/allocation
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2
    topic_metadata:
      name: /eely/sim/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/ground_truth/odometry
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 1500
    topic_metadata:
      name: /eely/ground_truth/joints
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 1500
    topic_metadata:
      name: /eely/sim/actuators
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1000
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  version: 9
