"""The command lines of the ``diagrams/`` experiment scripts: their argument parsers and the checks the parse
makes, shared by each script and its tests (which call these, never load a script by path).

Each ``*_args(argv, description)`` parses ``argv`` (None: ``sys.argv[1:]``) and exits with status 2 and a
message naming the flag on bad input, as argparse does; ``description`` is the script's help text.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from . import cli
from .kinematics import swing_configurations
from .params import DISTURBANCE_ROBOT, DISTURBANCE_SPACING_M, PAPER_ROBOT, RobotParams
from .study.designs import DEFAULT_SPACING_M, PAPER_MASS_CASES
from .study.scale import RANDOM_STARTS

FREE_SWING_ROBOTS = {"paper": PAPER_ROBOT, "disturbance": DISTURBANCE_ROBOT}
"""The robots ``diagrams/free_swing.py --robot`` knows by name (besides a robot file)."""

FREE_SWING_MAX_DURATION_S = 60.0
"""The free swing's longest simulation: the recording holds one sample per 2 ms; a minute is plenty."""

CONTINUOUS_SPACINGS_M = (0.3, 0.3, 0.4, 0.35, 0.3)
"""The default ladder of ``diagrams/continuous.py``: the gaps between its bars (m)."""


def _parser(description: str | None) -> argparse.ArgumentParser:
    return argparse.ArgumentParser(description=description,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)


def robot_file(text: str) -> RobotParams:
    """``type=`` for ``--robot FILE``: the robot of a parameter file (an identified robot,
    :mod:`brach_drake.identify.robot_file`), read and validated at the parse; a bad file is argparse's error
    naming the file, the field, the value and what is allowed."""
    from .identify.robot_file import load_robot  # only when the flag is given: --help stays fast

    path = cli.existing_file(text)
    try:
        return load_robot(path)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


robot_file.__name__ = "robot file"


def add_robot_argument(ap: argparse.ArgumentParser) -> None:
    """The shared ``--robot FILE`` flag: ``args.robot`` is that file's
    :class:`~brach_drake.params.RobotParams` (default the paper's robot), the robot of the plant and of the
    controllers' model."""
    ap.add_argument("--robot", type=robot_file, default=PAPER_ROBOT, metavar="FILE",
                    help="robot parameter file, e.g. an identified robot from `brach-drake identify --out` "
                         "(default: the paper's robot)")


class _OrderedRange(argparse.Action):
    """Stores ``nargs=2`` values (LO, HI), refusing LO > HI as argparse's own error names the flag."""

    def __call__(self, parser, namespace, values, option_string=None):
        lo, hi = values
        if lo > hi:
            raise argparse.ArgumentError(self, f"LO = {lo} must be <= HI = {hi}")
        setattr(namespace, self.dest, tuple(values))


def add_push_arguments(ap: argparse.ArgumentParser) -> None:
    """The campaigns' disturbance flags: ``--force LO HI`` (each push's magnitude range, N, default 2 6) and
    ``--mismatch`` (the plant's relative mass/inertia spread, default 0.1)."""
    ap.add_argument("--force", type=cli.real(0.0, 100.0), nargs=2, default=(2.0, 6.0), metavar=("LO", "HI"),
                    action=_OrderedRange, help="push magnitude range (N, default 2 6)")
    ap.add_argument("--mismatch", type=cli.real(0.0, 0.5, hi_open=True), default=0.10,
                    help="relative mass/inertia spread of the plant (default 0.1)")


def hidden_robot_sweep_args(
    argv: list[str] | None, description: str | None, default_out: Path
) -> argparse.Namespace:
    """The identification benchmarks' flags: ``--seeds A:B`` (hidden robots, default 0:5), ``--cycles``
    (log lengths in excitation periods, default 1,3), ``--out`` (results file, JSON)."""
    ap = _parser(description)
    ap.add_argument("--seeds", type=cli.seed_range, default=range(0, 5),
                    help="hidden robots A:B (default 0:5)")
    ap.add_argument("--cycles", type=cli.integer_list(1, 100), default=(1, 3),
                    help="comma-separated log lengths in excitation periods, each 1..100 (default 1,3)")
    ap.add_argument("--out", type=cli.out_file, default=default_out, help="results file (JSON)")
    return ap.parse_args(argv)


def free_swing_robot(text: str) -> RobotParams:
    """``type=`` for free-swing's ``--robot``: a robot of :data:`FREE_SWING_ROBOTS` by name, or a robot
    file."""
    if text in FREE_SWING_ROBOTS:
        return FREE_SWING_ROBOTS[text]
    try:
        return robot_file(text)
    except argparse.ArgumentTypeError as err:
        names = ", ".join(sorted(FREE_SWING_ROBOTS))
        raise argparse.ArgumentTypeError(f"{err} (or a robot by name: {names})") from None


free_swing_robot.__name__ = "robot"


def free_swing_args(argv: list[str] | None = None, description: str | None = None) -> argparse.Namespace:
    """``diagrams/free_swing.py``: robot (``args.robot``: its RobotParams), spacing (must be in reach),
    duration, output."""
    parser = _parser(description)
    parser.add_argument("--robot", type=free_swing_robot, default="paper", metavar="NAME|FILE",
                        help=f"robot: {' or '.join(sorted(FREE_SWING_ROBOTS))}, or a robot parameter file "
                             "(default paper)")
    parser.add_argument(
        "--spacing", type=cli.real(0.0, None, lo_open=True), default=None,
        help=f"bar spacing in m (default 0.4, or {DISTURBANCE_SPACING_M} for the disturbance robot)",
    )
    parser.add_argument(
        "--duration", type=cli.real(0.0, FREE_SWING_MAX_DURATION_S, lo_open=True), default=None,
        help=f"simulated s in (0, {FREE_SWING_MAX_DURATION_S:g}] (default 2 T_freefall)",
    )
    parser.add_argument("--out", type=cli.out_dir, default=Path("out"), help="output directory (default out)")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = parser.parse_args(argv)
    if args.spacing is None:
        args.spacing = DISTURBANCE_SPACING_M if args.robot is DISTURBANCE_ROBOT else 0.4
    try:
        swing_configurations(args.robot, args.spacing)
    except ValueError as err:
        parser.error(f"argument --spacing: {err}")
    return args


def continuous_args(argv: list[str] | None = None, description: str | None = None) -> argparse.Namespace:
    """``diagrams/continuous.py``: the ladder's gaps, the plant's step, the solver's budget, output."""
    ap = _parser(description)
    ap.add_argument("--spacings", type=cli.real_list(0.06, 0.6196), default=CONTINUOUS_SPACINGS_M,
                    help="gaps between bars (m), comma-separated")
    ap.add_argument("--time-step", type=cli.real(1e-5, 2e-3), default=2.5e-4,
                    help="the ladder plant's step (s), default 2.5e-4")
    ap.add_argument("--max-iterations", type=cli.integer(1, 1000), default=400,
                    help="iLQR iterations of the multi-phase AL-iLQR, default 400")
    ap.add_argument("--no-compare", action="store_true", help="skip the stop-and-go traverse")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/continuous"), help="output directory")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--no-html", action="store_true", help="skip the Meshcat animation")
    return ap.parse_args(argv)


def ricochetal_args(argv: list[str] | None = None, description: str | None = None) -> argparse.Namespace:
    """``diagrams/ricochetal.py``: the far bar, the bar behind, the motor limit, the catch speed, output."""
    ap = _parser(description)
    ap.add_argument("--spacing", type=cli.real(0.3, 1.5), required=True,
                    help="gap from the holding bar to the far bar (m)")
    ap.add_argument("--previous-spacing", type=cli.real(0.06, 0.6196, hi_open=True), default=0.4,
                    help="gap to the bar the robot starts from, behind the holding bar (m), default 0.4")
    ap.add_argument("--torque-limit", type=cli.real(0.1, 20.0),
                    default=PAPER_ROBOT.motor.continuous_torque_nm,
                    help="shoulder motor limit (N m), default the robot's motor (%(default)s, GM6020)")
    ap.add_argument("--max-catch-speed", type=cli.real(0.05, 10.0), default=2.0,
                    help="bound on the hand's speed at the catch (m/s), default 2")
    ap.add_argument("--time-step", type=cli.real(1e-5, 2e-3), default=2.5e-4,
                    help="the ladder plant's step (s), default 2.5e-4")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/ricochetal"), help="output directory")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--no-html", action="store_true", help="skip the Meshcat animation")
    return ap.parse_args(argv)


def design_study_args(argv: list[str] | None = None, description: str | None = None) -> argparse.Namespace:
    """``diagrams/design_study.py``: the paper's study at one scale, or (``--scale``) across arm lengths.

    Checked before any work: the mass cases, the flags that need ``--scale``, and that the summary file can
    be written (``--results`` defaults to OUT/design_study.json or OUT/design_study_scale.json)."""
    ap = _parser(description)
    ap.add_argument("--quick", action="store_true", help="coarse grid (4 body lengths, 3 arm fractions)")
    ap.add_argument("--out", type=cli.out_dir, default=Path("out/design_study"),
                    help="directory for the plots and the result stream")
    ap.add_argument("--results", type=cli.out_file, default=None,
                    help="summary JSON file (default: OUT/design_study.json)")
    ap.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    ap.add_argument("--workers", type=cli.integer(1, 1024), default=None,
                    help="worker processes (default: all cores)")
    ap.add_argument("--spacing", type=cli.real(0.0, 100.0, lo_open=True), default=DEFAULT_SPACING_M,
                    help="bar spacing (m)")
    ap.add_argument("--arm-length", type=cli.real(0.0, 100.0, lo_open=True), default=PAPER_ROBOT.arm_length_m,
                    help="arm length (m)")
    ap.add_argument("--fresh", action="store_true", help="discard earlier results in OUT instead of resuming")
    ap.add_argument("--wait", action="store_true",
                    help="if another run is using OUT, wait for it to finish instead of refusing")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    sc = ap.add_argument_group("scale study (--scale)")
    sc.add_argument("--scale", action="store_true",
                    help="sweep arm length x body length for the three mass cases (bars RATIO * L apart)")
    sc.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="Dask scheduler address (e.g. tcp://host:8786): run the sweep on that cluster")
    sc.add_argument("--arm-lengths", type=cli.real_list(0.05, 10.0), default=None,
                    help="comma-separated arm lengths (m); default the full or --quick grid")
    sc.add_argument("--body-lengths", type=cli.real_list(0.0, 5.0), default=None,
                    help="comma-separated body lengths (m), 0 = no body (1 mm)")
    sc.add_argument("--spacing-ratios", type=cli.real_list(0.1, 1.99), default=None,
                    help="comma-separated bar spacings as multiples of the arm length (< 2: in reach)")
    sc.add_argument("--cases", default=None,
                    help="comma-separated mass cases (default all: case1,case2,case3)")
    sc.add_argument("--random-starts", type=cli.integer(0, 100), default=RANDOM_STARTS,
                    help="seeded random initial torques per design")
    sc.add_argument("--num-steps", type=cli.integer(10, 10_000), default=None,
                    help="iLQR knots N (default the paper's 300; smaller only for smoke tests)")
    sc.add_argument("--fig4-arm-length", type=cli.real(0.05, 10.0), default=None,
                    help="arm length (m, in the grid) of scale_fig4.png; default the smallest at which "
                         "every case has an interior optimum")
    args = ap.parse_args(argv)
    if args.cases is not None:
        known = {c.name: c for c in PAPER_MASS_CASES}
        names = [n.strip() for n in args.cases.split(",")]
        bad = [n for n in names if n not in known]
        if bad or not names:
            ap.error(f"argument --cases: {bad or args.cases!r} not allowed; choose from {sorted(known)}")
        args.cases = [known[n] for n in names]
    scale_only = ("scheduler", "arm_lengths", "body_lengths", "spacing_ratios", "cases", "num_steps",
                  "fig4_arm_length")
    if not args.scale:
        given = [f"--{n.replace('_', '-')}" for n in scale_only if getattr(args, n) is not None]
        if given:
            ap.error(f"argument {given[0]}: only with --scale")
    elif args.spacing != DEFAULT_SPACING_M or args.arm_length != PAPER_ROBOT.arm_length_m:
        ap.error("argument --scale: the scale study sets arm lengths and spacings itself "
                 "(use --arm-lengths and --spacing-ratios, not --arm-length/--spacing)")
    if args.results is None:
        args.results = args.out / ("design_study_scale.json" if args.scale else "design_study.json")
        if args.results.is_dir():
            ap.error(f"argument --out: {args.results} is a directory; the summary file cannot be written "
                     "there (give --results FILE)")
    return args


__all__ = [
    "CONTINUOUS_SPACINGS_M", "FREE_SWING_MAX_DURATION_S", "FREE_SWING_ROBOTS", "add_push_arguments",
    "add_robot_argument",
    "continuous_args", "design_study_args", "free_swing_args", "ricochetal_args", "robot_file",
]
