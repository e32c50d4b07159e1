# The study's laws and the laws for the imperfect world (pid_aw, sta_aw, gsta_aw) in
# IV-robustness's 50 worlds, with the sensors as they are and with the state estimate
# (estimation.filter: kalman), over the same first 60 s and criteria. Every run activates
# the set-based task smoothly (SPEC 13), with a hysteresis: on the estimate, the activation
# no longer flickers.
# pid_aw compensates the thrusters' first-order lag on the head task.
# IV-robustness itself is the study's switch on the sensors.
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
  tasks.0.set_based.activation: smooth
  # the task, once active, is released 0.005 beyond its band: sigma's small excursions
  # past the band's edge, where the laws hold it, do not toggle the mode
  tasks.0.set_based.hysteresis: 0.005
  # pid_aw for IV: its lead cancels the thrusters' lag (the parameter file's
  # time_constant_s) on the head task, and leaves a 0.01 s lag in its place; the error
  # rates are filtered at 0.01 s (the loop has little phase to spare)
  gains.pid_aw.head.t_act: 0.1
  gains.pid_aw.head.tau_c: 0.01
  gains.pid_aw.head.tau_d: 0.01
  gains.pid_aw.sigma.tau_d: 0.01
parameters:
  # the current's mean speed for the whole run [m/s], as in IV-robustness
  world.current.speed.mean: {dist: uniform, low: 0.1, high: 0.5}
record: metrics
criteria:
  # the head within 5 cm of its set-point over the last 10 s, on each axis
  ame.settled.position: {max: 0.05}
  # sigma kept above sigma_min, allowing 0.005 for the supervisor's one-step switching
  sigma.min: {min: sigma.sigma_min, offset: -0.005}
