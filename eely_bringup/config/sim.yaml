# Parameters of the plant simulator node (eely_sim_node/sim_node, node name eely_sim).
# With the other four files of this folder, `ros2 run` of the five executables one by one
# runs scenario III to the end with a complete bag (see the README).
/**/eely_sim:
  ros__parameters:
    scenario: III              # shipped id or a scenario YAML path
    duration: 0.0              # s; 0: the scenario's (250 s for III)
    overrides: "{}"            # last resort: JSON of dotted scenario keys
    command_timeout: 2.0       # wall s to wait for the command of a step
    timeout_policy: hold       # hold (last valid command) | zero
    wait_for_subscribers: 2    # start once odometry and joints have this many subscribers
    wait_for_nodes: "eely_recorder,eely_reference,eely_controller,eely_supervisor"
    start_delay: 0.3           # wall s after the graph is ready
    steps: -1                  # -1: the scenario's duration
    max_thrust: 1000.0         # N, larger commands are rejected
    max_torque: 1000.0         # N m
    max_record_lag: 1.0        # s the run may be ahead of the recorder (0: do not wait)
    realtime: false            # true: the vehicle's driver, on the wall clock (README)
    use_sim_time: false        # the simulator owns simulated time
