# The study's laws and the laws for the imperfect world (pid_aw, sta_aw, gsta_aw) in
# IV-robustness's 50 worlds, with the sensors as they are and with the state estimate
# (estimation.filter: kalman), over the same first 60 s and criteria. Every run keeps
# sigma inside a margin above sigma_min with a hysteresis on the switch (the calm
# supervisor): IV-robustness itself is the study's supervisor.
id: IV-robust-laws
title: The study's laws and the robust ones, with and without the state estimate, in IV
scenarios: [IV]
controllers: [pid, sta, gsta, pid_aw, sta_aw, gsta_aw]
variants:
  sensors: {}
  kalman: {estimation.filter: kalman}
draws: 50
seed: 2026
set:
  duration: 60.0
  # sigma kept 0.015 above sigma_min (the estimate's noise and the switch's overshoot),
  # and a switch that releases only 0.01 back inside (no toggling at the bound)
  tasks.0.set_based.margin: 0.015
  tasks.0.set_based.hysteresis: 0.02
parameters:
  # the current's mean speed for the whole run [m/s], as in IV-robustness
  world.current.speed.mean: {dist: uniform, low: 0.1, high: 0.5}
record: metrics
criteria:
  # the head within 5 cm of its set-point over the last 10 s, on each axis
  ame.settled.position: {max: 0.05}
  # sigma kept above sigma_min, allowing 0.005 for the supervisor's one-step switching
  sigma.min: {min: sigma.sigma_min, offset: -0.005}
