# Robustness of GSTA, STA and PID in scenario IV's imperfect world (SPEC 11): 50 draws of
# the vehicle (drag, added mass, thrusters), the water (current speed drawn per draw on top
# of the Gauss-Markov process) and the sensors. Every controller meets the same 50 worlds.
# The runs are the scenario's first 60 s (the head's first set-point at 10 s and its
# settling; `--set duration=250` runs the whole scenario, the thruster fault at 120 s
# included) so that the campaign takes about an hour on 2 cores.
id: IV-robustness
title: GSTA, STA and PID across 50 draws of the imperfect world
scenarios: [IV]
controllers: [pid, sta, gsta]
draws: 50
seed: 2026
set:
  duration: 60.0
parameters:
  # the current's mean speed for the whole run [m/s] (the scenario's Gauss-Markov process
  # varies around it)
  world.current.speed.mean: {dist: uniform, low: 0.1, high: 0.5}
record: metrics
criteria:
  # the head within 5 cm of its set-point over the last 10 s, on each axis
  ame.settled.position: {max: 0.05}
  # sigma kept above sigma_min, allowing 0.005 for the supervisor's one-step switching
  sigma.min: {min: sigma.sigma_min, offset: -0.005}
