# Parameters of the live marker node (eely_bringup/viz_node, eely_viz).
/**/eely_viz:
  ros__parameters:
    scenario: III              # sigma_min and which inputs to await come from it
    duration: 0.0
    overrides: "{}"
    every: 25                  # markers of every 25th state (20 Hz of a 500 Hz run)
