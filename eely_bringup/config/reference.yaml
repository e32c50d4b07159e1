# Parameters of the reference generator node (eely_reference/reference_node, eely_reference).
/**/eely_reference:
  ros__parameters:
    scenario: III
    duration: 0.0              # s; 0: the scenario's
    overrides: "{}"
    lead: 1                    # steps ahead (references depend on time alone)
    use_sim_time: true         # false: wall-clock timer of the scenario step (real driver)
