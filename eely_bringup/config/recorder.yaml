# Parameters of the recorder node (eely_bringup/recorder, eely_recorder).
/**/eely_recorder:
  ros__parameters:
    scenario: III              # what to record and when the run is complete come from it
    duration: 0.0              # s; 0: the scenario's
    overrides: "{}"
    controller: gsta           # for the run description (eely report reads it from the bag)
    out: bags/run/bag          # must not exist
    ready_delay: 0.3
