# Parameters of the set-based supervisor node (eely_osf_controller/supervisor_node).
/**/eely_supervisor:
  ros__parameters:
    scenario: III              # sigma_min and the filter constants come from the scenario
    duration: 0.0
    overrides: "{}"
    use_sim_time: true
