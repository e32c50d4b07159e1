"""The scenario file's keys as data: type, unit, allowed range, default and meaning.

:data:`SCENARIO_KEYS` is the reference a user reads (the documentation's "Scenario keys"
page is written from it by ``tools/gen_docs.py``). The validators of
:mod:`eely_model.scenario` and :mod:`eely_model.world` are what a file is checked against;
``tests/eely_model/test_schema.py`` holds this table against them: every key they accept
is here, every key here is accepted, and every numeric range here is the one they enforce.

Paths are dotted as in ``--set``; ``tasks[]`` stands for any task, ``<channel>`` for a
sensor channel (:data:`eely_model.world.SENSOR_CHANNELS`), ``<quantity>`` for a
``world.uncertainty`` or ``world.current`` quantity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

INF = math.inf


@dataclass(frozen=True)
class Key:
    """One key of a scenario file.

    Attributes
    ----------
    path : dotted path (``tasks[].set_based.margin``).
    kind : ``number``, ``integer``, ``string``, ``boolean``, ``choice``, ``list``,
        ``mapping``, ``quantity`` (a number or a law ``{dist: ...}``) or ``process`` (a
        number or a Gauss-Markov mapping).
    unit : the file's unit (``m``, ``deg``, ``s``, ``1/s``; ``-`` for none).
    low, high : the allowed range of a number (or of every element of a list of numbers;
        NaN where the range is not a pair of numbers).
    low_open, high_open : whether the bound itself is excluded.
    default : what applies when the key is left out (``required`` if it must be given).
    text : what the key means, in one or two sentences.
    choices : the allowed values of a ``choice``.
    range_note : the range in words where it depends on another key (``(0, 1/step]``).
    """

    path: str
    kind: str
    unit: str
    text: str
    default: str = "-"
    low: float = math.nan
    high: float = math.nan
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    range_note: str = ""

    @property
    def bounded(self) -> bool:
        """Whether :attr:`low` and :attr:`high` give the key's numeric range."""
        return not (math.isnan(self.low) or math.isnan(self.high))

    def range_text(self) -> str:
        """The range as the validators print it (``(0, 1e+06]``), or the choices."""
        if self.range_note:
            return self.range_note
        if self.choices:
            return ", ".join(self.choices)
        if not self.bounded:
            return "-"
        lo = "(" if self.low_open else "["
        hi = ")" if self.high_open else "]"
        return f"{lo}{self.low:g}, {self.high:g}{hi}"


_U = "quantity"
_SENSOR = (
    ("noise_std", "number", "channel", 0.0, 1e3, False, "0",
     "standard deviation of the white noise added to every sample"),
    ("bias_std", "number", "channel", 0.0, 1e3, False, "0",
     "stationary standard deviation of the channel's Gauss-Markov bias"),
    ("bias_time_constant_s", "number", "s", 0.0, 1e6, True, "100",
     "time constant of that bias"),
)

SCENARIO_KEYS: tuple[Key, ...] = (
    # top level
    Key("id", "string", "-", "the scenario's name (run directories and reports use it)",
        "required"),
    Key("title", "string", "-", "one line describing the scenario", "''"),
    Key("duration", "number", "s", "simulated length of the run", "required", 0.0, 1e6,
        low_open=True),
    Key("step", "number", "s", "plant and control step h (a whole number of nanoseconds)",
        "0.002", 0.0, 0.1, low_open=True),
    Key("record_every", "integer", "-", "record every N-th step's messages", "1", 1.0, INF,
        high_open=True),
    Key("current", "list", "m/s", "a constant ocean current [v_x, v_y, v_z] in world_ned, "
        "felt by the plant only (or world.current)", "[0, 0, 0]", -5.0, 5.0),
    # initial
    Key("initial", "mapping", "-", "the initial configuration", "required"),
    Key("initial.shape", "choice", "-", "a named initial shape (SPEC 1); give this or "
        "initial.q_deg", "-", choices=("U", "I")),
    Key("initial.q_deg", "list", "deg", "the 8 initial joint angles", "-", -180.0, 180.0),
    Key("initial.head_position", "list", "m", "initial head position in world_ned; the base "
        "pose is derived", "[0, 0, 0]", -1e6, 1e6),
    Key("initial.head_rpy_deg", "list", "deg", "initial head roll, pitch, yaw (ZYX)",
        "[0, 0, 0]", -180.0, 180.0),
    # tasks
    Key("tasks", "list", "-", "the task hierarchy, highest priority first", "required"),
    Key("tasks[].kind", "choice", "-", "the task kind: a built-in or an installed plugin's "
        "(`eely tasks`)", "required", choices=("head", "joints", "sigma", "a plugin's")),
    Key("tasks[].setpoints", "list", "-", "the set-points of a scheduled task, each held "
        "from its time t on", "[] (the initial value held)"),
    Key("tasks[].setpoints[].t", "number", "s", "when the set-point takes over (times "
        "increase)", "required", 0.0, 1e6),
    Key("tasks[].setpoints[].value", "list", "m, deg", "head: [x y z roll pitch yaw] "
        "(angles in [-180, 180]); joints: 8 angles in deg; sigma: a number in [0, 1000]",
        "required (or shape)", -1e6, 1e6),
    Key("tasks[].setpoints[].shape", "choice", "-", "joint set-points only: a named shape "
        "instead of a value", "-", choices=("U", "I")),
    Key("tasks[].set_based", "mapping", "-", "makes a scalar task (sigma, or a plugin's) an "
        "inequality task driven by the set-based supervisor", "- (an equality task)"),
    Key("tasks[].set_based.sigma_min", "number", "-", "the actuation index's lower bound",
        "required", 0.0, 1e3),
    Key("tasks[].set_based.sigma_max", "number", "-", "the actuation index's upper bound "
        "(above sigma_min)", "inf", 0.0, 1e6, low_open=True),
    Key("tasks[].set_based.activation", "choice", "-", "the hard switch of the study or the "
        "smooth activation (SPEC 13)", "switch", choices=("switch", "smooth")),
    Key("tasks[].set_based.band", "number", "-", "smooth activation only: the width of the "
        "band over which the activation falls from 1 to 0", "0.05", 0.0, 1e3, low_open=True),
    Key("tasks[].set_based.release_rate", "number", "1/s", "smooth activation only: rho of "
        "the bell in sigma_dot (0: none)", "0", 0.0, 1e3),
    Key("tasks[].set_based.margin", "number", "-", "tightens the set the supervisor keeps to "
        "[sigma_min + m, sigma_max - m]; the metrics keep sigma_min", "0", 0.0, 1e3),
    Key("tasks[].set_based.hysteresis", "number", "-", "the switch: an active task's "
        "set-point lies b inside the bound and the task is released b/2 back inside; the "
        "smooth activation: an active task is released b beyond its band", "0", 0.0, 1e3),
    Key("tasks[].set_based.lower", "number", "task unit", "a plugin task's lower bound",
        "-inf (none)", range_note="[-1e+06, 1e+06]"),
    Key("tasks[].set_based.upper", "number", "task unit", "a plugin task's upper bound",
        "inf (none)", range_note="[-1e+06, 1e+06]"),
    Key("tasks[].set_based.lower_deg", "number", "deg", "a plugin task's lower bound, for an "
        "angle", "-inf (none)", range_note="[-1e+06, 1e+06]"),
    Key("tasks[].set_based.upper_deg", "number", "deg", "a plugin task's upper bound, for an "
        "angle", "inf (none)", range_note="[-1e+06, 1e+06]"),
    Key("tasks[].options", "mapping", "-", "a plugin task kind's own options (it checks them)",
        "{}"),
    Key("tasks[].reference", "choice", "-", "a scheduled plugin task: the reference channel "
        "its set-points are filtered as", "required for a scheduled plugin task",
        choices=("head", "joints", "sigma")),
    # reference filter
    Key("reference", "mapping", "-", "the third-order reference filter's constants (SPEC 5)",
        "{}"),
    Key("reference.omega_position", "number", "rad/s", "natural frequency of the head "
        "position filter", "0.4", 0.0, INF, low_open=True, high_open=True),
    Key("reference.omega_orientation", "number", "rad/s", "natural frequency of the head "
        "roll-pitch-yaw filter", "0.15", 0.0, INF, low_open=True, high_open=True),
    Key("reference.omega_joints", "number", "rad/s", "natural frequency of the joint filters",
        "0.5", 0.0, INF, low_open=True, high_open=True),
    Key("reference.omega_sigma", "number", "rad/s", "natural frequency of the actuation "
        "index's filter", "0.75", 0.0, INF, low_open=True, high_open=True),
    Key("reference.lam", "number", "-", "relative damping lambda", "1.0", 0.0, INF,
        low_open=True, high_open=True),
    Key("reference.delta", "number", "-", "quadratic damping delta", "1.0", 0.0, INF,
        high_open=True),
    # allocation
    Key("allocation", "mapping", "-", "how task torques become actuator commands (SPEC 12)",
        "{}"),
    Key("allocation.method", "choice", "-", "damped least squares (the study) or within the "
        "actuator limits with priorities", "dls", choices=("dls", "constrained")),
    Key("allocation.damping", "choice", "-", "lambda everywhere, or only near B's "
        "singularities", "fixed with dls, adaptive with constrained",
        choices=("fixed", "adaptive")),
    Key("allocation.lambda", "number", "-", "the damping lambda", "the parameter file's "
        "(0.0071)", 0.0, 10.0),
    Key("allocation.threshold", "number", "-", "eps of the adaptive damping (B's smallest "
        "singular value below which it damps)", "0.05", 0.0, 100.0, low_open=True),
    Key("allocation.failed", "list", "-", "thrusters the controller knows are dead "
        "(constrained only)", "[]"),
    # estimation
    Key("estimation", "mapping", "-", "a state estimate between the sensors and the "
        "controller (SPEC 15)", "{}"),
    Key("estimation.filter", "choice", "-", "the sensors as they are (the study) or the "
        "Kalman filter's estimate", "none", choices=("none", "kalman")),
    Key("estimation.linear_acceleration", "number", "m s^-2 / sqrt(Hz)", "spectral density "
        "of the base's unpredicted linear acceleration", "0.05", 0.0, 100.0),
    Key("estimation.angular_acceleration_deg", "number", "deg s^-2 / sqrt(Hz)", "the same "
        "for its angular acceleration", "3", 0.0, 1e4),
    Key("estimation.joint_acceleration_deg", "number", "deg s^-2 / sqrt(Hz)", "the same for "
        "each joint's", "10", 0.0, 1e4),
    # world
    Key("world", "mapping", "-", "the imperfect world the plant and its sensors feel "
        "(SPEC 11); the controller keeps its nominal model", "- (the perfect world)"),
    Key("world.seed", "integer", "-", "picks every random draw of the world", "0", 0.0,
        2.0 ** 63, high_open=True),
    Key("world.uncertainty", "mapping", "-", "the vehicle's parameters as they really are",
        "- (nominal)"),
    Key("world.uncertainty.mass", _U, "-", "factor on each link's mass (its weight follows)",
        "1 (nominal)", 0.1, 10.0),
    Key("world.uncertainty.inertia", _U, "-", "factor on each link's rotational inertia",
        "1 (nominal)",
        0.1, 10.0),
    Key("world.uncertainty.added_mass", _U, "-", "factor on each link's added-mass "
        "coefficient C_a", "1 (nominal)", 0.0, 10.0),
    Key("world.uncertainty.added_mass_ratio", _U, "-", "factor on each link's added-mass "
        "ratio alpha", "1 (nominal)", 0.0, 10.0),
    Key("world.uncertainty.drag", _U, "-", "factor per link on each drag coefficient (C_dx, "
        "C_dc, C_dphi, C_dl, beta, gamma, drawn apart)", "1 (nominal)", 0.0, 10.0),
    Key("world.uncertainty.buoyancy_ratio", _U, "-", "buoyancy over weight of every link",
        "the parameter file's", 0.5, 1.5),
    Key("world.uncertainty.center_of_gravity_m", _U, "m", "offset of each link's centre of "
        "gravity, per axis", "0 (nominal)", -0.1, 0.1),
    Key("world.uncertainty.center_of_buoyancy_m", _U, "m", "offset of each link's centre of "
        "buoyancy, per axis", "0 (nominal)", -0.1, 0.1),
    Key("world.uncertainty.thruster_gain", _U, "-", "factor on each thruster's force",
        "1 (nominal)",
        0.0, 2.0),
    Key("world.uncertainty.thruster_misalignment_deg", _U, "deg", "two tilt angles per "
        "thruster axis", "0 (nominal)", -10.0, 10.0),
    Key("<quantity>.dist", "choice", "-", "a quantity's law instead of a number (each element "
        "drawn apart; normal only where the range is unbounded)", "- (a number: fixed)",
        choices=("uniform", "normal", "truncated_normal")),
    Key("<quantity>.low", "number", "quantity", "uniform, truncated_normal: lowest draw",
        "required"),
    Key("<quantity>.high", "number", "quantity", "uniform, truncated_normal: highest draw",
        "required"),
    Key("<quantity>.mean", "number", "quantity", "normal, truncated_normal: the mean",
        "required"),
    Key("<quantity>.std", "number", "quantity", "normal, truncated_normal: the standard "
        "deviation, at most the quantity's range", "required"),
    Key("world.current", "mapping", "-", "a current of Gauss-Markov speed and direction "
        "(or the constant top-level current)", "- (none)"),
    Key("world.current.speed", "process", "m/s", "V in v_c = V [cos a cos b, cos a sin b, "
        "sin a] (world_ned)", "required", 0.0, 5.0),
    Key("world.current.direction_deg", "process", "deg", "b, from north to east", "0",
        -360.0, 360.0),
    Key("world.current.elevation_deg", "process", "deg", "a, positive down", "0", -90.0,
        90.0),
    Key("world.current.depth_gradient_per_m", "number", "1/m", "g in V(z) = V max(0, 1 + g "
        "(z - z_ref))", "0", -10.0, 10.0),
    Key("world.current.reference_depth_m", "number", "m", "z_ref of that profile", "0",
        -1e4, 1e4),
    Key("world.current.<quantity>.mean", "number", "quantity", "the process's mean",
        "required"),
    Key("world.current.<quantity>.std", "number", "quantity", "its stationary standard "
        "deviation", "0"),
    Key("world.current.<quantity>.time_constant_s", "number", "s", "its time constant",
        "60", 0.0, 1e6, low_open=True),
    Key("world.current.<quantity>.min", "number", "quantity", "the process is clipped to "
        "[min, max]", "the quantity's lowest"),
    Key("world.current.<quantity>.max", "number", "quantity", "see min",
        "the quantity's highest"),
    Key("world.actuators", "mapping", "-", "the actuators as they really are", "- (ideal)"),
    Key("world.actuators.saturation", "boolean", "-", "thrusters clipped to [f_min, f_max], "
        "joints to +-tau_max", "true"),
    Key("world.actuators.lag", "boolean", "-", "first-order thruster lag T_T f_dot = f_sat - "
        "f", "true"),
    Key("world.actuators.rate_limit", "boolean", "-", "thrust rate limited to |f_dot| <= r",
        "false"),
    Key("world.actuators.thrust_min_n", "number", "N", "lowest thrust f_min",
        "the parameter file's (-30)", -1e4, 0.0),
    Key("world.actuators.thrust_max_n", "number", "N", "highest thrust f_max",
        "the parameter file's (40)", 0.0, 1e4, low_open=True),
    Key("world.actuators.torque_max_nm", "number", "N m", "largest joint torque",
        "the parameter file's (50)", 0.0, 1e4, low_open=True),
    Key("world.actuators.time_constant_s", "number", "s", "thruster lag T_T",
        "the parameter file's (0.1)", 0.0, 10.0),
    Key("world.actuators.rate_limit_n_s", "number", "N/s", "thrust rate limit r",
        "the parameter file's (400)", 0.0, 1e6, low_open=True),
    Key("world.actuators.faults", "list", "-", "faults, each from its time t on", "[]"),
    Key("world.actuators.faults[].thruster", "string", "-", "a thruster's name or 1-based "
        "number (give this or joint)", "-"),
    Key("world.actuators.faults[].joint", "string", "-", "a joint's name or 1-based number: "
        "the joint is stuck (held by a brake)", "-"),
    Key("world.actuators.faults[].t", "number", "s", "when the fault starts", "required",
        0.0, 1e6),
    Key("world.actuators.faults[].efficiency", "number", "-", "a thruster's remaining "
        "efficiency (0: dead)", "0", 0.0, 1.0),
    Key("world.actuators.faults[].stuck", "boolean", "-", "a joint fault: must be true",
        "true (the only joint fault)"),
    Key("world.sensors", "mapping", "-", "what the controller and supervisor receive, per "
        "channel; channels not listed are exact", "- (exact)"),
    Key("world.sensors.<channel>", "mapping", "-", "one of position [m], attitude_deg [deg], "
        "linear_velocity [m/s], angular_velocity_deg_s [deg/s], joint_angle_deg [deg], "
        "joint_rate_deg_s [deg/s]", "- (exact)"),
    *(Key(f"world.sensors.<channel>.{k}", t, u, text, d, lo, hi, low_open=lop)
      for k, t, u, lo, hi, lop, d, text in _SENSOR),
    Key("world.sensors.<channel>.rate_hz", "number", "Hz", "sample rate; sample and hold "
        "between (must divide the control rate 1/step into whole steps)", "1/step",
        range_note="(0, 1/step]"),
    Key("world.sensors.<channel>.latency_steps", "integer", "steps", "the value given at "
        "step k is the held one of step k - latency_steps", "0", 0.0, 1e4),
)
"""Every key of a scenario file, in the order of the reference."""
