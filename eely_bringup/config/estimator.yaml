# Parameters of the state estimator node (eely_osf_controller/estimator_node), for a
# scenario with estimation.filter: kalman (its process noise comes from the scenario).
/**/eely_estimator:
  ros__parameters:
    scenario: IV
    duration: 0.0
    overrides: '{"estimation.filter": "kalman"}'
    use_sim_time: true
    timeout_policy: hold       # as the simulator's: what a refused command's step applied
