"""``limbctl track``'s command line: the flags (:func:`add_parser`) and the command (:func:`main`).

Kept apart from :mod:`limbctl.experiments.mocap_track` so that building the CLI's parser imports
nothing heavy; the command body lives there.
"""

from __future__ import annotations

import math
from dataclasses import replace

from limbctl.errors import LimbctlError


HTML = "motion.html"
"""``--html``'s replay page (:func:`limbctl.serve.replay.track_replay_html`), a member of the output set."""


def add_clip_window(parser, used: str, prefix: str = "") -> None:
    """The motion's ``--skeleton`` (a BVH clip's), ``--start`` [s], ``--duration`` [s] and ``--lowpass`` [Hz]
    flags, as ``limbctl track`` and ``limbctl serve --bvh/--mot`` take them (``used``: what is done with the
    window; ``prefix``: put before each help). ``--lowpass`` is None unless given (:func:`lowpass_hz`)."""
    from limbctl.cli.flags import nonnegative, positive

    parser.add_argument("--skeleton", default=None, metavar="NAME|MAP.toml",
                        help="--bvh only: the clip's skeleton map: limbctl, cmu, mixamo, rigify or a map TOML file "
                             "(default: detected from the clip's joint names)")
    parser.add_argument("--start", type=nonnegative, default=0.0, metavar="S",
                        help=f"{prefix}time to start at [s] from the clip's (or --mot file's) first frame (default 0)")
    parser.add_argument("--duration", type=positive, default=None, metavar="S",
                        help=f"{prefix}{used} time [s] from --start, rounded to whole control periods (default: to "
                             "the motion's end)")
    parser.add_argument("--lowpass", type=nonnegative, default=None, metavar="HZ",
                        help=f"{prefix}cutoff [Hz] of the zero-phase low-pass of the retargeted angles (--mot: of "
                             "the file's coordinates) (a 2nd-order Butterworth run forward and backward: -3 dB at "
                             "HZ, 4th order in attenuation), below the motion's Nyquist frequency (half its frame "
                             "rate); 0: off (default 6, the gait convention)")


WALK_LAW_HELP = {"contact_constraint": "soft", "stance_from": "reference"}
"""``--contact-constraint`` / ``--stance``'s defaults with ``--mot`` and ``--residuals off`` as the help states them
(:data:`limbctl.experiments.track_setup.WALK_LAW_DEFAULT`, written here: the parser is built without importing
MuJoCo; a test holds them equal)."""


FOOT_LOCK_CHOICES = ("off", "height", "on")
"""``--foot-lock``'s choices: :class:`limbctl.reference.stance_ik.FootLock`'s values (the parser is built without
importing MuJoCo; a test holds them equal)."""
ANALYSIS_NOTE = " with --mot and residuals on (the analysis configuration, README)"
"""Appended to the help of each ground flag the analysis configuration sets (:data:`limbctl.experiments.
track_setup.ANALYSIS`), in ``track`` and ``serve`` alike."""


ANALYSIS_FLAGS = {"contacts": "--contacts", "actuators": "--actuators", "lookahead_s": "--lookahead",
                  "residual_bound_bw": "--residual-bound", "residual_bound_shape": "--residual-peak",
                  "contact_capacity_bw": "--contact-capacity",
                  "contact_smoothing": "--contact-smoothing", "residual_force_vertical_n": "--residual-vertical",
                  "omega_n": "--wn", "start_settle_periods": "--start-settle", "reserves_nm": "--reserves",
                  "body_mass_kg": "--mass"}
"""Each field of :class:`~limbctl.experiments.track_setup.AnalysisDefaults` and the flag that sets it."""

GROUND_FLAGS = {"--contacts": ("contacts", "mujoco"), "--actuators": ("actuators", "none"),
                "--lookahead": ("lookahead", 0.0), "--residual-bound": ("residual_bound", "off"),
                "--contact-capacity": ("contact_capacity", "off"),
                "--contact-smoothing": ("contact_smoothing", "default"),
                "--residual-vertical": ("residual_vertical", "default"), "--start-settle": ("start_settle", 0),
                "--reserves": ("reserves", "off"), "--residual-peak": ("residual_peak", "axis")}
"""The body on the ground's flags, as ``limbctl track --model`` and ``limbctl serve --model --mot/--bvh`` take them
(:func:`add_ground_flags`): each one's attribute and its own default, as typed (the one place it is written). They
are registered with default None, so that one not given can take the analysis configuration's value
(:func:`analysis_flags`); :func:`ground_value` reads a value."""

WN_DEFAULT_RAD_S = 20.0
"""``--wn``'s default [rad/s] but where the analysis configuration applies (its 40)."""


def own_default(flag: str):
    """The flag's own default, as typed (:data:`GROUND_FLAGS`; ``--wn``: :data:`WN_DEFAULT_RAD_S`; ``--mass``:
    :attr:`~limbctl.experiments.track_setup.BodyMass.MODEL`, the model's own)."""
    from limbctl.experiments.track_setup import BodyMass

    return {"--wn": WN_DEFAULT_RAD_S, "--mass": BodyMass.MODEL}.get(flag) or GROUND_FLAGS[flag][1]


def ground_value(flag: str, value):
    """A ground flag's value as typed (given, or :func:`own_default`) as its
    :class:`~limbctl.experiments.model_track.ModelTrackConfig` field's (one-line :class:`LimbctlError` on a bad
    keyword or number; ranges checked by the config). ``--lookahead``, ``--wn`` and ``--start-settle`` come
    parsed by their argparse types."""
    from limbctl.control.contact_points import ContactModel
    from limbctl.control.ground import ActuatorSet, ResidualBound
    from limbctl.experiments.track_setup import BodyMass

    parse = {"--contacts": ContactModel, "--actuators": ActuatorSet, "--residual-peak": ResidualBound,
             "--mass": lambda t: None if t is BodyMass.MODEL else t,
             "--residual-bound": lambda t: _off_or_float(flag, t, "body weights"),
             "--contact-capacity": lambda t: _off_or_float(flag, t, "body weights"),
             "--contact-smoothing": _smoothing, "--residual-vertical": _residual_vertical,
             "--reserves": lambda t: _off_or_float(flag, t, "N m")}
    return parse[flag](value) if flag in parse else value


def analysis_text() -> str:
    """The analysis configuration as ``track`` flags (``--contacts points --actuators cmc ...``), from
    :data:`limbctl.experiments.track_setup.ANALYSIS`, then each model's own
    (:data:`~limbctl.experiments.track_setup.ANALYSIS_MODELS`: ``; on myo:fullbody --contact-smoothing 0 --reserves 1
    --mass plates``), so the help cannot drift from them. A field at None (the flag's own default) is not listed."""
    from limbctl.experiments.track_setup import ANALYSIS, ANALYSIS_MODELS

    value = lambda v: v.value if hasattr(v, "value") else f"{v:g}"  # noqa: E731
    text = " ".join(f"{flag} {value(getattr(ANALYSIS, k))}" for k, flag in ANALYSIS_FLAGS.items()
                    if getattr(ANALYSIS, k) is not None)
    for model, a in ANALYSIS_MODELS.items():
        own = [f"{flag} {value(getattr(a, k))}" for k, flag in ANALYSIS_FLAGS.items()
               if getattr(a, k) != getattr(ANALYSIS, k) and getattr(a, k) is not None]
        text += f"; on {model} {' '.join(own)}" if own else ""
    return text


def add_ground_flags(parser, prefix: str) -> None:
    """Every flag of :data:`GROUND_FLAGS`, as ``limbctl track`` and ``limbctl serve --model --mot/--bvh`` take them
    (``prefix``: put before each help): :func:`add_ground_actuators`, :func:`add_ground_contacts` and
    :func:`add_ground_start`."""
    add_ground_actuators(parser, prefix)
    add_ground_contacts(parser, prefix)
    add_ground_start(parser, prefix)


def _default_text(flag: str, analysis: str | None = None) -> str:
    """``default X`` of a ground flag's help (:func:`own_default`), with the analysis configuration's ``analysis``
    and :data:`ANALYSIS_NOTE` when given."""
    v = own_default(flag)
    own = f"{v:g}" if isinstance(v, float) else str(v)
    return f"default {own}" + ("" if analysis is None else f"; {analysis}{ANALYSIS_NOTE}")


def add_ground_actuators(parser, prefix: str) -> None:
    """The body on the ground's ``--actuators`` (:class:`~limbctl.control.ground.ActuatorSet`), ``--reserves`` [N m],
    ``--residual-vertical`` [N] and ``--lookahead`` [s] flags (``prefix``: put before each help), default None
    (:data:`GROUND_FLAGS`); checked by :class:`~limbctl.experiments.model_track.ModelTrackConfig`."""
    parser.add_argument("--actuators", choices=["none", "cmc"], default=None,
                        help=f"{prefix}the residual and reserve actuators' optimal forces ("
                             f"{_default_text('--actuators', 'cmc')}). none: residual 1 N / 1 N m on each "
                             "root axis, no reserves; cmc "
                             "(OpenSim CMC's gait2392 set, gait2392_CMC_Actuators.xml): residual FX/FZ 100 N "
                             "horizontal, FY 200 N vertical, MX/MY/MZ 80 N m, and a reserve torque on each "
                             "hip/knee/ankle/subtalar coordinate of 1 N m optimal torque and on each mtp of 100 N m, "
                             "mapped onto the model's joints by name; summary.json 'actuators' gives each reserve's "
                             "peak and RMS [N m]")
    parser.add_argument("--reserves", default=None, metavar="NM|off",
                        help=f"{prefix}a reserve torque actuator of this optimal torque [N m] on each "
                             "controlled joint --actuators gives none (with cmc: the trunk, arms and hands of "
                             "myo:fullbody; with none: every joint), at the cost of a muscle at full activation per NM "
                             "(OpenSim CMC's reserves have 1); summary.json 'actuators' gives each reserve's peak and "
                             f"RMS [N m]; off: none ({_default_text('--reserves')}, as earlier runs)")
    parser.add_argument("--residual-vertical", default=None, metavar="N|default",
                        help=f"{prefix}with residuals on: optimal force of the residual's vertical force [N] "
                             "(its cost is (F/N)^2, as a muscle's activation squared), in (0, 1e4]; default: the "
                             "--actuators set's (cmc 200 N, none 1 N); 100" + ANALYSIS_NOTE + ": with the law's own "
                             "contacts CMC's 200 N let the residual carry a mean 17 N of the body's weight")
    parser.add_argument("--lookahead", type=float, default=None, metavar="S",
                        help=f"{prefix}look-ahead T [s] of the joints' feedforward acceleration, in [0, 0.1]: "
                             "the law's target is qdd_ref(t+T) + the PD on the error at t (CMC's time window; its "
                             f"setup on this walk has 0.01 s). {_default_text('--lookahead', '0.01')} (0: at t, as "
                             "earlier runs)")


def add_ground_contacts(parser, prefix: str) -> None:
    """The body on the ground's contact flags ``--contacts`` (:class:`~limbctl.control.contact_points.ContactModel`),
    ``--residual-bound``, ``--contact-capacity`` [body weights] and ``--contact-smoothing`` [body weights^-2]
    (``prefix``: put before each help; the defaults quoted from :class:`~limbctl.control.contact_points.PointContacts`
    and :class:`~limbctl.control.ground.GroundParams`), default None (:data:`GROUND_FLAGS`)."""
    from limbctl.control.contact_points import ContactModel, PointContacts
    from limbctl.control.ground import GroundParams, ResidualBound

    pc, gp = PointContacts(), GroundParams()
    parser.add_argument("--contacts", choices=[c.value for c in ContactModel], default=None,
                        help=f"{prefix}where the feet's contact forces come from ("
                             f"{_default_text('--contacts', 'points')}). mujoco: MuJoCo's soft contacts, "
                             "physically honest, the only mode with --residuals off, and what earlier runs "
                             "used; points (analysis mode, residuals on: contacts computed by the law, as Fluit et "
                             "al. 2014's GRF prediction: points on each foot (the ends of its collision capsules; 8 "
                             f"per foot on myo:legs), each active within {pc.height:g} m of the floor and slower than "
                             f"{pc.speed:g} m/s relative to it (a treadmill's belt: the reference's stance foot's "
                             f"median velocity, reported), a {pc.edges}-edge friction pyramid of mu {pc.friction:g}, "
                             "its forces [N] planned with the muscles and the residual and applied by the law; "
                             "MuJoCo's contacts off)")
    parser.add_argument("--residual-bound", default=None, metavar="BW|off",
                        help=f"{prefix}with residuals on: bound on each of the residual's three forces [body "
                             "weights] (with --residual-peak vector, on their vector's magnitude) (e.g. 0.05, "
                             "issue 19's peak target): what the residual may not give, the contacts, muscles and "
                             "reserves must; off: unbounded ("
                             f"{_default_text('--residual-bound', '0.05')})")
    parser.add_argument("--residual-peak", choices=[c.value for c in ResidualBound], default=None,
                        help=f"{prefix}with --residual-bound: what it bounds ("
                             f"{_default_text('--residual-peak', 'vector')}). "
                             "axis: each of the residual's three forces (world axes), as OpenSim reports its residual "
                             "actuators, so the force vector's magnitude may reach sqrt(3) times the bound; vector: "
                             "the vector's magnitude (each axis within the bound / sqrt(3)); summary.json 'residual' "
                             "gives both peaks (peak_force_bw, the vector's; peak_force_axis_bw)")
    parser.add_argument("--contact-capacity", default=None, metavar="BW|off",
                        help=f"{prefix}with --contacts points: each pyramid edge's force capacity [body weights], "
                             "times a C1 step falling to 0 at the height band's top and at the speed threshold, so a "
                             "point's load fades in and out continuously (e.g. 0.5); off: no capacity ("
                             f"{_default_text('--contact-capacity', '0.5')})")
    parser.add_argument("--contact-smoothing", default=None, metavar="W|default",
                        help=f"{prefix}weight of each contact edge force's deviation from last period's [body "
                             f"weights^-2] (0: off); {own_default('--contact-smoothing')}: "
                             f"{gp.contact_track_weight:g} (the flag's own); 3{ANALYSIS_NOTE}; with "
                             "--contact-capacity, 10 lets the load pass between the feet as fast as the plates' "
                             "(README, analysis mode)")


def add_ground_start(parser, prefix: str) -> None:
    """The body on the ground's ``--start-settle`` [control periods] (:func:`~limbctl.experiments.track_setup.
    settle_activations`), default None (:data:`GROUND_FLAGS`)."""
    parser.add_argument("--start-settle", type=_settle_periods, default=None, metavar="PERIODS",
                        help=f"{prefix}control periods of the law run from the start state (each from its "
                             "pose and velocity, its activations kept) to settle the activations to the motion's first "
                             "instant, an integer in [0, 1000]; 0: the activations holding the start pose at rest ("
                             f"{_default_text('--start-settle', '10')})")


def lowpass_hz(args) -> float:
    """``--lowpass`` [Hz], its default (:data:`limbctl.reference.lowpass.LOWPASS_HZ`) if not given."""
    from limbctl.reference.lowpass import LOWPASS_HZ

    return LOWPASS_HZ if args.lowpass is None else args.lowpass


def add_parser(sub) -> None:
    """Register ``limbctl track`` on the CLI's subparsers."""
    from limbctl.cli.flags import WN_RANGE_RAD_S, path, positive, within
    from limbctl.models.avatar import HEIGHT_RANGE_M, MASS_RANGE_KG

    from limbctl.reference.opensim.mapping import AUTO, SHIPPED

    tp = sub.add_parser(
        "track", help="a BVH clip on the avatar, or an OpenSim motion (.mot) or a BVH clip on a MuJoCo muscle model "
                      "with a free root, tracked by its muscles",
        description="With --bvh: read a BVH clip, retarget it onto the avatar's hinges (rest-pose alignment, Euler / "
                    "swing-twist, clipped to the ranges), track it with the muscle controller of `limbctl animate` "
                    "and write summary.json, motion.bvh (on the clip's own skeleton), avatar.bvh, joints.npz, "
                    "tracking.png and motion.mp4 (the reference as a translucent ghost beside the avatar) into --out. "
                    "With --mot: read an OpenSim coordinates file (IK result), map it onto --model's joints and free "
                    "root (Y up to Z up, scaled to the model), low-pass it, track it with the model's muscles on the "
                    "ground and write summary.json, joints.npz, activations.sto and muscle_forces.sto (OpenSim "
                    "Storage), tracking.png, activations.png, with --grf also grf.png and residuals.png, and "
                    "motion.mp4 (the reference as a ghost) into --out. With --bvh and --model (a model with a free "
                    "root, e.g. myo:legs): the clip is retargeted onto the avatar with its root, carried over as "
                    "OpenSim's Rajagopal coordinates (hips, knees, ankles; the clip's root becomes the free root's "
                    "reference) and tracked as --mot is, with the same outputs. A fall ends the run: everything up "
                    "to it is written and the exit status is 2.",
    )
    src = tp.add_mutually_exclusive_group(required=True)
    src.add_argument("--bvh", metavar="FILE", help="the BVH clip (any channel order, 3 or 6 channels "
                     "per joint, any length unit, any frame time [s]); drives the avatar, or --model (the clip's "
                     "root, 6 channels, then drives the model's free root)")
    src.add_argument("--mot", metavar="FILE.mot", help="an OpenSim coordinates file (.mot/.sto: header to endheader, "
                     "inDegrees=yes|no, a time column [s]; angles [deg or rad], translations [m], OpenSim's ground "
                     "Y up); drives --model (a MuJoCo model with a free root, e.g. myo:legs)")
    tp.add_argument("--out", required=True, type=path("directory"), metavar="DIR",
                    help="output directory (created if missing); files an earlier track run left and this one "
                         "does not write are removed")
    add_clip_window(tp, used="tracked")
    tp.add_argument("--root", choices=["fixed", "follow", "physics"], default=None,
                    help="the avatar's pelvis: fixed, it stays in place (default; gestures); follow, it moves "
                         "kinematically along the clip's root [m, scaled to the avatar's size]; physics, on a free "
                         "joint standing on its feet's contacts, holding its start pose through them (residuals off; "
                         "a fall ends the run, exit 2) (with --model the free root is driven through the contacts and "
                         "this flag is refused)")
    tp.add_argument("--perturb", default=None, metavar="SPEC",
                    help="';'-separated: push:BODY:T0:DURATION:FX,FY,FZ (a force [N], world frame, on a body; T0 and "
                         "DURATION [s] from --start), pulse:T0:DURATION:JOINT=TORQUE or step:T0:JOINT=TORQUE [s, N m]; "
                         "summary.json gives the deviation [deg] and recovery [s] per perturbation")
    tp.add_argument("--model", default=None, metavar="NAME|MJCF",
                    help="the model driven: with --bvh, avatar (default), or myo:legs or an MJCF file with a free "
                         "root, muscles and a floor; with --mot (required), the latter")
    tp.add_argument("--grf", default=None, metavar="FILE.mot",
                    help="--mot: the force plates (OpenSim columns [N_|R_|L_]ground_force_vx/vy/vz [N], _px/py/pz "
                         "(centre of pressure) [m], ground_torque_x/y/z [N m], in OpenSim's ground): compared with the "
                         "model's contact forces per foot, and used for the reference's inverse-dynamics residual")
    tp.add_argument("--grf-loads", default=None, metavar="FILE.xml",
                    help="--mot: OpenSim's ExternalLoads XML naming each plate's body (applied_to_body, "
                         "force_identifier, point_identifier, torque_identifier, expressed in ground); without it "
                         "each plate's force goes, frame by frame, to the foot nearest its centre of pressure "
                         "(reported)")
    tp.add_argument("--residuals", choices=["on", "off"], default="on",
                    help="--mot, --bvh with --model: on (default; analysis, as OpenSim's CMC): a heavily weighted "
                         "residual wrench acts on the root, reported [N, N m]; with --mot it takes the analysis "
                         "configuration that meets issue 19 item 7 on OpenSim's example walk for every flag of it not "
                         f"given: {analysis_text()} (summary.json 'analysis_defaults'); off (animation): MuJoCo's contacts, nothing but the "
                         "contacts moves the root, and the wrench they could not give is reported; a fall (the root "
                         "25 cm below or 45 deg from its reference) ends the run")
    add_ground_flags(tp, prefix="--mot/--bvh on a model: ")
    tp.add_argument("--adjust-com", default="off", metavar="BODY|off",
                    help="--mot with --grf: move BODY's mass center (OpenSim RRA's adjust_com_to_reduce_residuals, "
                         "on torso in OpenSim's setups) along its two most horizontal axes so the reference's "
                         "inverse-dynamics residual (the plates on the feet) has no mean moment about the horizontal "
                         "axes; summary.json 'com_adjustment' gives the shift [m] and the mean moments before and "
                         "after [N m]; off (default): the model as loaded")
    tp.add_argument("--map", default=AUTO, metavar="NAME|FILE.toml",
                    help=f"--mot, --bvh with --model: coordinate mapping onto the model (sign and offset [deg or m] "
                         f"per coordinate, the root's six): {', '.join(SHIPPED)} (shipped) or a TOML file; {AUTO} "
                         "(default): with --mot chosen from the file's knee angles (Gait2392 flexes negative, "
                         "Rajagopal and MyoSuite positive), with --bvh rajagopal (the retargeted clip's names)")
    tp.add_argument("--scale", choices=["floor", "height", "none"], default="floor",
                    help="--mot, --bvh with --model: the root translation's scaling to the model: floor (default; "
                         "the smallest scale at which no frame puts a foot below the floor), height (the model's "
                         "pelvis height over the mapping's source_height_m [m]; not with --bvh), none (the file's "
                         "metres)")
    tp.add_argument("--ground-depth", default="off", metavar="M|off",
                    help="--mot, --bvh with --model: per frame, move the root's reference vertically so the lowest "
                         "foot point is M [m] below the floor (MuJoCo's soft contacts carry load at a few mm of "
                         "penetration), low-passed; off (default): the scaled motion as it is")
    tp.add_argument("--foot-lock", choices=FOOT_LOCK_CHOICES, default=None,
                    help="--mot, --bvh with --model: before the run, put the reference's stance feet (the force "
                         "plates' vertical force > 50 N, else the lower foot) on the floor by a damped least-squares "
                         "IK per frame (the root's height; the stance ankle, subtalar and toes, flat in push-off; "
                         "the stance hip's rotation holding the foot's heading; the swing knee its clearance), "
                         "low-passed: height; on: that and no sliding (a treadmill walk made the walk over ground "
                         "from --start: the belt's displacement added to the root); off; default: with --mot on if "
                         "--residuals off, else off; summary.json 'foot_lock' gives the stance feet's height [cm] "
                         "and sliding [m/s] before and after and each coordinate's change [deg, cm]")
    tp.add_argument("--contact-constraint", choices=["none", "soft"], default=None,
                    help="--model with --residuals off: soft puts the stance contacts' acceleration in the "
                         "allocation (each loaded pyramid edge's force MuJoCo's soft contact's, f = D (aref - J qdd) "
                         "[N]; the root's acceleration [m/s^2, rad/s^2] gives first, then the joints'), none the "
                         "joints' accelerations prescribed and the root's alone giving way; default "
                         + WALK_LAW_HELP["contact_constraint"] + " with --mot, none with --bvh; soft refused with "
                         "--residuals on")
    tp.add_argument("--stance", choices=["contacts", "reference"], default=None,
                    help="--model with --residuals off: which contact edges the allocation loads: contacts, every "
                         "one MuJoCo reports; reference, only those of the feet the reference plants (the foot "
                         "lock's stance: the plates' vertical force > 50 N, else the lower foot), a foot lifted from "
                         "0.01 s before the reference's toe-off; default " + WALK_LAW_HELP["stance_from"]
                         + " with --mot, contacts with --bvh; reference refused with --residuals on")
    tp.add_argument("--root-follow", type=within(0.0, 1.0, ""), default=None, metavar="GAIN",
                    help="--model with --residuals off: the root's reference moved toward the body between the "
                         "run's 50 ms chunks, in the floor's plane (horizontal position and heading; the joints, the "
                         "root's height, pitch and roll keep their reference): the fraction [0-1] of the error taken "
                         "out per chunk (0: off, the default)")
    tp.add_argument("--foot-placement", type=within(0.0, 4.0, ""), default=None, metavar="GAIN",  # FOOT_PLACEMENT_MAX
                    help="--model with --residuals off and --stance reference: each swing foot's landing moved by "
                         "the capture point's offset [m] (the centre of mass's velocity error over omega0 = sqrt(g / "
                         "z_com), Pratt et al. 2006) times GAIN [0-4] through the leg's hinges, planned at the swing's "
                         "start (0: off, the default; README, \"The residuals-off walk\")")
    tp.add_argument("--dt", type=positive, default=None, metavar="S",
                    help="control period [s] (default: 0.001 on the avatar; with --model the model's timestep, and a "
                         "period given must be a whole multiple of it)")
    tp.add_argument("--wn", type=within(*WN_RANGE_RAD_S, "rad/s"), default=None, metavar="RAD_S",
                    help="natural frequency of every joint's error dynamics [rad/s] (" + _default_text("--wn", "40")
                         + ")")
    tp.add_argument("--height", type=within(*HEIGHT_RANGE_M, "m"), default=1.75, metavar="M",
                    help=f"the avatar's body height [m] in [{HEIGHT_RANGE_M[0]:g}, {HEIGHT_RANGE_M[1]:g}] "
                         "(default 1.75; --bvh only: --mot scales the motion to --model instead, see --scale)")
    tp.add_argument("--mass", type=_mass, default=None, metavar="KG|model|plates",
                    help=f"body mass [kg]: the avatar's, in [{MASS_RANGE_KG[0]:g}, {MASS_RANGE_KG[1]:g}] (default 73); "
                         "with --model, the model's total mass scaled to it, in [20, 250], every body's mass and "
                         "inertia by one factor as OpenSim's Scale tool with the mass distribution preserved, the "
                         "muscles not scaled; model: the model's own (default; myo:legs 75.0 kg, myo:fullbody "
                         "84.3 kg; OpenSim's gait2392 example subject is 72.6 kg); plates (--mot with --grf): the "
                         "plates' mean vertical force over their record over g (the example walk's: 72.9 kg; "
                         "plates" + ANALYSIS_NOTE + " on myo:fullbody)")
    tp.add_argument("--no-video", action="store_true", help="skip the rendered video, motion.mp4 (on the avatar also the rendered "
                                                            "stills in tracking.png)")
    tp.add_argument("--html", action="store_true",
                    help="also write motion.html: one self-contained three.js page replaying the tracked avatar (with "
                         "--model: the model, each muscle's path coloured by activation) at 30 frames/s with the "
                         "reference as a translucent ghost (opens from disk, no server)")
    tp.add_argument("--quiet", action="store_true", help="print nothing but errors")


def main(args) -> int:
    """``limbctl track`` (errors: :class:`LimbctlError`, printed in one line by the CLI, exit 2)."""
    from limbctl.experiments.mocap_track import OUTPUTS, RootMode, avatar, config, prepare, run, summarize, \
        summary_table, write_outputs
    from limbctl.io import OutputSet, check_out_dir

    check_out_dir(args.out)
    log = (lambda m: None) if args.quiet else print
    if args.mot is not None or args.model not in (None, "avatar"):
        return main_mot(args, log)
    for flag, v in (("--grf", args.grf), ("--grf-loads", args.grf_loads)):
        if v is not None:
            raise LimbctlError(f"{flag} goes with --mot (an OpenSim motion), not --bvh")
    for flag, (attr, default) in GROUND_FLAGS.items():  # the avatar on the ground (--root physics) is the animation
        if getattr(args, attr) not in (None, default):  # law: MuJoCo's contacts, no residual
            raise LimbctlError(f"{flag} goes with --model MODEL (a MuJoCo model tracked on the ground), not the avatar")
    if args.adjust_com != "off":
        raise LimbctlError("--adjust-com goes with --model MODEL and --mot (a MuJoCo model's mass center), "
                           "not the avatar")
    if args.foot_lock is not None:
        raise LimbctlError("--foot-lock goes with --model MODEL (a MuJoCo model's feet on its floor), not the avatar")
    for flag, v in (("--contact-constraint", args.contact_constraint), ("--stance", args.stance)):
        if v is not None:
            raise LimbctlError(f"{flag} goes with --model MODEL (a MuJoCo model on its contacts), not the avatar "
                               "(animate --root physics has --contact-constraint)")
    if args.model is None:
        args.model = "avatar"
    if args.root is None:
        args.root = "fixed"
    if args.dt is None:
        args.dt = 1e-3
    if args.wn is None:
        args.wn = WN_DEFAULT_RAD_S
    duration = args.duration
    if duration is not None:
        n = round(duration / args.dt)
        if n < 1:
            raise LimbctlError(f"--duration ({duration:g} s) must be at least one control period (--dt {args.dt:g} s)")
        if abs(n * args.dt - duration) > 1e-9 * duration:
            log(f"--duration {duration:g} s is not a whole number of --dt {args.dt:g} s periods; running "
                f"{n * args.dt:.12g} s ({n} periods)")
        duration = n * args.dt
    cfg = config(bvh=args.bvh, skeleton=args.skeleton, start=args.start, duration=duration,
                 lowpass_hz=lowpass_hz(args), root=RootMode(args.root), dt=args.dt, wn=args.wn, height=args.height,
                 mass=avatar_mass(args))
    prepared = prepare(cfg)
    if args.perturb:
        from limbctl.perturbations import check_targets, parse, push_bodies

        horizon = prepared[2].t[-1] - prepared[2].t[0]
        perts = parse(args.perturb, horizon)
        params = avatar.AvatarParams(height=args.height, mass=avatar_mass(args))
        m = avatar.build_model(params)  # the joints' names: the welded model's (its hinges, no root)
        bodies, welded = push_bodies(m if cfg.root is not RootMode.PHYSICS else  # a free pelvis can be pushed
                                     avatar.build_model(params, pelvis=avatar.PelvisJoint.FREE))
        check_targets(perts, avatar.joint_names(m), bodies, joint_required=True, welded=welded)
        cfg = replace(cfg, perturbations=perts)
    result, plant, clip, ret, samples = run(cfg, progress=not args.quiet, prepared=prepared)
    summary = summarize(result, cfg, ret)
    with OutputSet(args.out, OUTPUTS | {HTML}) as out:
        write_outputs(result, plant, clip, ret, samples, summary, cfg, out, video=not args.no_video, log=log,
                      progress=not args.quiet)
        if args.html:
            from limbctl.serve import replay

            out.write_text(HTML, replay.track_replay_html(result, plant, cfg, samples, ret))
    _report_written(args, out, summary_table(summary), summary["warnings"], log)
    if summary.get("fell_s") is not None:
        import sys

        print(f"limbctl track: fell at t={summary['fell_s']:.4g} s (the pelvis 25 cm below or 45 deg from its start "
              f"pose); wrote the run up to it to {args.out}/", file=sys.stderr)
        return 2
    return 0


def _report_written(args, out, table: str, warnings: list, log) -> None:
    """After ``track``'s outputs landed in ``out`` (both kinds, the avatar's and ``--model``'s): the directory recorded
    for an interrupt's message, the stale members it removed said, and unless ``--quiet`` the run's ``table``
    (``summary_table``), its ``warnings`` and where it wrote."""
    args.written = str(out.directory)
    if out.removed:
        log(f"removed {', '.join(out.removed)} from {out.directory}/: left by an earlier run, not written by this one")
    if not args.quiet:
        print(table)
        for w in warnings:
            print(f"warning: {w}")
        print(f"wrote {args.out}/")


def main_mot(args, log) -> int:
    """``limbctl track --model MODEL --mot FILE`` or ``--bvh CLIP`` (:mod:`limbctl.experiments.model_track`): 0,
    or 2 after a fall (everything up to it written, the fall's time on stderr in one line)."""
    import sys

    from limbctl.experiments.model_track import ResidualMode, config, prepare, run
    from limbctl.experiments.track_outputs import OUTPUTS, summarize, summary_table, write_outputs
    from limbctl.io import OutputSet
    from limbctl.reference.opensim.trajectory import RootScale

    what = "--mot" if args.mot is not None else "--model with --bvh"
    if args.model is None:
        raise LimbctlError("--mot needs --model (a MuJoCo model with a free root, e.g. myo:legs)")
    if args.skeleton is not None and args.mot is not None:
        raise LimbctlError("--skeleton goes with --bvh; an OpenSim motion's mapping is --map")
    if args.root is not None:
        raise LimbctlError(f"--root is for the avatar; with {what} the model's free root is driven through its "
                           "contacts")
    if args.perturb:
        raise LimbctlError(f"--perturb is not available with {what} yet")
    if args.bvh is not None and (args.grf is not None or args.grf_loads is not None):
        flag = "--grf" if args.grf is not None else "--grf-loads"
        raise LimbctlError(f"{flag} goes with --mot (force plates recorded with an OpenSim motion), not --bvh")

    given, defaults, analysis = analysis_flags(args)
    cfg = config(args.model, args.mot, bvh=args.bvh, skeleton=args.skeleton, grf=args.grf, grf_loads=args.grf_loads,
                 residuals=ResidualMode(args.residuals), map=args.map, lowpass_hz=lowpass_hz(args),
                 scale=RootScale(args.scale), ground_depth_m=_ground_depth(args.ground_depth), start=args.start,
                 duration=args.duration, dt=args.dt,
                 adjust_com_body=None if args.adjust_com == "off" else args.adjust_com, **{**defaults, **given})
    prepared = prepare(cfg)
    tr = run(cfg, prepared, progress=not args.quiet)
    summary = summarize(tr, cfg)
    summary["analysis_defaults"] = {
        "applied": analysis,
        "taken": {k: _json_value(v) for k, v in defaults.items()},
        "given": sorted(given),
        "what": "the ModelTrackConfig fields not given as flags, taken from the analysis configuration when "
                "applied (--mot with --residuals on, unless --contacts mujoco: limbctl.experiments.track_setup."
                "ANALYSIS, README analysis mode), else from the flags' own defaults"}
    with OutputSet(args.out, OUTPUTS | {HTML}) as out:
        write_outputs(tr, summary, cfg, out, video=not args.no_video, log=log, progress=not args.quiet)
        if args.html:
            from limbctl.serve import replay

            out.write_text(HTML, replay.track_model_replay_html(tr, cfg.fps))
    _report_written(args, out, summary_table(summary), summary["warnings"], log)
    if tr.fell is not None:
        print(f"limbctl track: fell at t={tr.fell:.4g} s: {tr.fall_cause}; wrote the run up to it to {args.out}/",
              file=sys.stderr)
        return 2
    return 0


def analysis_flags(args) -> tuple[dict, dict, bool]:
    """The ground flags of ``track --model`` and ``serve --model --mot/--bvh`` as
    :class:`~limbctl.experiments.model_track.ModelTrackConfig` fields (the one resolution of both commands): those
    given (``given``) and, for each not given, its default (``defaults``): with ``--mot`` and residuals on (unless
    ``--contacts mujoco`` is given) the analysis configuration's (:data:`~limbctl.experiments.track_setup.ANALYSIS`,
    :func:`~limbctl.experiments.track_setup.analysis_applies`; ``analysis`` true), else the flag's own
    (:func:`own_default`: MuJoCo's contacts, no actuator set, no look-ahead, bound, capacity or smoothing change,
    ``--wn`` 20, no settling). ``serve`` has no ``--residuals`` (on, the config's default) and no ``--wn``.
    ``--residual-peak vector`` given with no bound (``--residual-bound off``, or MuJoCo's contacts' own default) is
    refused in one line, as it is with ``--residuals off`` (the config's refusal): it would shape nothing.
    ``--foot-lock`` (``foot_lock``; ``serve`` has none) resolves here too, given or
    :func:`~limbctl.experiments.track_setup.foot_lock_default` (with ``--mot``: on with residuals off, else off)."""
    from limbctl.control.ground import ContactConstraint, ResidualBound, ResidualMode
    from limbctl.experiments.track_setup import (analysis_applies, analysis_defaults, foot_lock_default,
                                                 walk_law_default)
    from limbctl.reference.stance_ik import FootLock

    typed = {k: getattr(args, flag[2:].replace("-", "_"), None) for k, flag in ANALYSIS_FLAGS.items()}
    given = {k: ground_value(ANALYSIS_FLAGS[k], v) for k, v in typed.items() if v is not None}
    residuals = ResidualMode(getattr(args, "residuals", ResidualMode.ON.value))
    analysis = analysis_applies(args.mot, residuals, given.get("contacts"))
    model = analysis_defaults(args.model, getattr(args, "grf", None))  # its ANALYSIS_MODELS entry, else ANALYSIS
    defaults = {k: (getattr(model, k) if analysis else ground_value(flag, own_default(flag)))
                for k, flag in ANALYSIS_FLAGS.items() if k not in given}
    if getattr(args, "foot_lock", None) is not None:
        given["foot_lock"] = FootLock(args.foot_lock)
    else:
        defaults["foot_lock"] = foot_lock_default(args.mot, residuals)
    walk = walk_law_default(args.mot, residuals)  # --contact-constraint, --stance (serve has neither), the give weight
    for name, flag in (("contact_constraint", "contact_constraint"), ("stance_from", "stance")):
        v = getattr(args, flag, None)
        if v is not None:
            given[name] = type(walk.pop(name))(v)
    for name in ("root_follow", "foot_placement"):  # off unless given (README, "The residuals-off walk")
        if getattr(args, name, None) is not None:
            given[name] = float(getattr(args, name))
    if given.get("contact_constraint", ContactConstraint.SOFT) is not ContactConstraint.SOFT:
        walk["joint_give_weight"] = None  # the joints' give weight (no flag) is the soft constraint's only
    defaults.update(walk)
    if (given.get("residual_bound_shape", ResidualBound.AXIS) is not ResidualBound.AXIS
            and residuals is ResidualMode.ON and {**defaults, **given}["residual_bound_bw"] is None):
        raise LimbctlError(f"--residual-peak {given['residual_bound_shape'].value} shapes the residual's bound: it "
                           "needs --residual-bound B [body weights] (off here)")
    return given, defaults, analysis


def _json_value(v):
    return v.value if hasattr(v, "value") else v


def avatar_mass(args) -> float:
    """``--mass`` [kg] for the avatar, checked in :data:`limbctl.models.avatar.MASS_RANGE_KG` (default 73 kg)."""
    from limbctl.models.avatar import MASS_RANGE_KG, AvatarParams

    if args.mass is None:
        return AvatarParams().mass
    if not isinstance(args.mass, float):  # --mass model, plates
        raise LimbctlError(f"--mass {args.mass.value} goes with --model (a MuJoCo model), "
                           "not the avatar: give its mass [kg]")
    if not MASS_RANGE_KG[0] <= args.mass <= MASS_RANGE_KG[1]:
        raise LimbctlError(f"--mass must be in [{MASS_RANGE_KG[0]:g}, {MASS_RANGE_KG[1]:g}] kg for the avatar, "
                           f"got {args.mass:g}")
    return args.mass


def _keyword_or_number(text: str, keyword: str, ok, message: str) -> float | None:
    """None for ``keyword``, else ``text`` as a number for which ``ok(v)`` holds; :class:`LimbctlError`
    ``message`` (with ``got {text!r}``) otherwise."""
    if text == keyword:
        return None
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not ok(v):
        raise LimbctlError(f"{message}, got {text!r}")
    return v


def _mass(text: str):
    """``--mass``: ``model`` or ``plates`` (:class:`~limbctl.experiments.track_setup.BodyMass`: the model's own,
    the plates') or a positive mass [kg] (argparse type; its range is checked by the avatar or the config)."""
    import argparse

    from limbctl.experiments.track_setup import BodyMass

    if text in {b.value for b in BodyMass}:
        return BodyMass(text)
    from limbctl.cli.flags import positive

    try:
        return positive(text)
    except (argparse.ArgumentTypeError, ValueError):
        raise argparse.ArgumentTypeError(f"must be model, plates or a positive mass [kg], got {text!r}") from None


def _off_or_float(flag: str, text: str, unit: str) -> float | None:
    """``off`` or a positive finite number [``unit``] (its range is checked by the config)."""
    return _keyword_or_number(text, "off", lambda v: math.isfinite(v) and v > 0,
                              f"{flag} must be off or a positive number [{unit}]")


def _smoothing(text: str) -> float | None:
    """``--contact-smoothing``: ``default`` or a weight >= 0 [body weights^-2]."""
    return _keyword_or_number(text, "default", lambda v: math.isfinite(v) and v >= 0,
                              "--contact-smoothing must be default or a weight >= 0 [body weights^-2]")


def _settle_periods(text: str) -> int:
    """``--start-settle``: an integer in [0, 1000] (argparse type; one line otherwise)."""
    import argparse

    try:
        v = int(text)
    except ValueError:
        v = -1
    if not 0 <= v <= 1000:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, 1000] control periods, got {text!r}")
    return v


def _residual_vertical(text: str) -> float | None:
    """``--residual-vertical``: ``default`` or an optimal force in (0, 1e4] N."""
    return _keyword_or_number(text, "default", lambda v: 0.0 < v <= 1e4,
                              "--residual-vertical must be default or an optimal force in (0, 1e4] N")


def _ground_depth(text: str) -> float | None:
    """``--ground-depth``: ``off`` or a depth in [0, 0.05] m."""
    return _keyword_or_number(text, "off", lambda v: 0.0 <= v <= 0.05,
                              "--ground-depth must be off or a depth in [0, 0.05] m")
