# Parameters of the OSF controller node (eely_osf_controller/controller_node, eely_controller).
/**/eely_controller:
  ros__parameters:
    scenario: III              # tasks and priorities come from the scenario
    duration: 0.0              # s; 0: the scenario's
    overrides: "{}"            # last resort: JSON of dotted keys (gains.* for gains)
    controller: gsta           # pid | sta | gsta
    gains_file: ""             # gains YAML merged over the shipped defaults
    lockstep: true             # false for a real driver on wall time
    state_timeout: 0.2         # wall s without a state before commanding zero (lockstep false)
    use_sim_time: true
