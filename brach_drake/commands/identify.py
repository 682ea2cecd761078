"""Identify the swing model from an excitation log, or hold identification to a hidden robot in simulation.

    brach-drake identify --log DIR/session.jsonl --out robot.json [--nominal FILE] [--cutoff HZ]
        [--decimate N] [--actuator-delay S] [--json]

    brach-drake identify --true-robot FILE | --seed S  [--cycles N] [--spacing M] [--write-log FILE]
        [--encoder-offsets Q1,Q2,Q3] [--out FILE] --json

    brach-drake identify --design [--excitation FILE]   (re-design the stored excitation)

The first fits theta from the log's telemetry (angles, commanded torques), writes the identified robot file
and prints nominal vs identified. The second runs the stored excitation on the robot in FILE (or on a hidden
robot drawn from seed S: masses and inertias +-20 %, friction 0.02-0.05 N m s/rad) in a Drake simulation with
encoder quantization (and the true robot's encoder offsets: the file's or ``--encoder-offsets``), fits
(the offsets estimated: ``identify.offsets``), and prints the summary (``identified``, ``relative_error``
per base parameter).
Then a swing over ``--spacing`` planned on the identified robot and one planned on the nominal robot are each
tracked on the true robot by PID + IOL with the robot's sensing (``catch_identified``, ``catch_nominal``:
the hand's distance from the bar at T, caught or not; ``improvement``: their ratio).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

from brach_drake import cli
from brach_drake.identify import FilterOptions, design_excitation, fit, load_robot, save_robot
from brach_drake.identify.catch import catch_comparison
from brach_drake.identify.hidden import (
    DEFAULT_EXCITATION,
    DEFAULT_SPACING_M,
    hidden_robot,
    identify_hidden,
    load_excitation,
)
from brach_drake.identify.offsets import MAX_ENCODER_OFFSET_RAD, NO_OFFSETS, EncoderOffsets
from brach_drake.identify.regressor import base_parameters, nominal_theta
from brach_drake.identify.robot_file import load_encoder_offsets
from brach_drake.identify.telemetry import read_session_log, write_session_log
from brach_drake.kinematics import swing_configurations
from brach_drake.params import PAPER_ROBOT

MAX_CYCLES = 100
MAX_DELAY_S = 0.1
MAX_DECIMATE = 100


def _offsets(text: str) -> EncoderOffsets:
    """``type=`` for --encoder-offsets: three comma-separated angles (rad)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: expected three angles Q1,Q2,Q3 in rad")
    try:
        return EncoderOffsets(*(float(p) for p in parts))
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"{text!r}: {e}") from None


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--log", type=cli.existing_file, help="session.jsonl with the excitation's telemetry")
    mode.add_argument("--true-robot", type=cli.existing_file, help="robot file of the robot to simulate")
    mode.add_argument("--seed", type=cli.integer(0), help="simulate a hidden robot drawn from this seed")
    mode.add_argument("--design", action="store_true", help="re-design the excitation and store it")
    ap.add_argument(
        "--nominal",
        type=cli.existing_file,
        default=None,
        help="robot file of the prior / geometry (default: the paper's robot)",
    )
    ap.add_argument("--excitation", type=Path, default=DEFAULT_EXCITATION, help="excitation file")
    ap.add_argument(
        "--cycles",
        type=cli.integer(1, MAX_CYCLES),
        default=3,
        help=f"periods of the excitation to run in simulation, 1..{MAX_CYCLES} (default 3)",
    )
    ap.add_argument(
        "--cutoff",
        type=cli.real(0.0, None, lo_open=True),
        default=FilterOptions().cutoff_hz,
        help=f"zero-phase low-pass cutoff [Hz] (default {FilterOptions().cutoff_hz:g})",
    )
    ap.add_argument(
        "--decimate",
        type=cli.integer(1, MAX_DECIMATE),
        default=FilterOptions().decimate,
        help=f"keep every N-th filtered sample, 1..{MAX_DECIMATE} (default {FilterOptions().decimate}, for "
        "1 kHz logs; 1 for the firmware's 100 Hz telemetry)",
    )
    ap.add_argument(
        "--actuator-delay",
        type=cli.real(0.0, MAX_DELAY_S),
        default=0.0,
        help=f"with --log: the torque command's transport delay [s] in [0, {MAX_DELAY_S:g}] (default 0)",
    )
    ap.add_argument(
        "--spacing",
        type=cli.real(0.0, None, lo_open=True),
        default=DEFAULT_SPACING_M,
        help=f"with --true-robot/--seed: catch comparison bar spacing [m] (default {DEFAULT_SPACING_M:g})",
    )
    ap.add_argument(
        "--wrist-output-error",
        action="store_true",
        help="fit the holding arm's combination with the output error on the wrist's angle (for logs of "
        "three periods or more; worse on one period: docs/identification.md)",
    )
    ap.add_argument(
        "--encoder-offsets",
        type=_offsets,
        default=None,
        metavar="Q1,Q2,Q3",
        help="with --true-robot/--seed: the true robot's encoder offsets [rad] (measured = true + offset; "
        f"each within +-{MAX_ENCODER_OFFSET_RAD:g}); default: the --true-robot file's, else 0",
    )
    ap.add_argument(
        "--write-log", type=cli.out_file, default=None, help="also write the simulated session.jsonl"
    )
    ap.add_argument("--out", type=cli.out_file, default=None, help="write the identified robot file here")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    if args.log is not None and args.out is None:
        ap.error("argument --out: required with --log (where to write the identified robot)")
    if args.encoder_offsets is not None and args.true_robot is None and args.seed is None:
        ap.error("argument --encoder-offsets: only with --true-robot or --seed (a log's are estimated)")
    return args


def _table(nominal, result) -> str:
    base = base_parameters(nominal)
    nominal_values = list(base.of(nominal_theta(nominal))) + [nominal.motor.torque_scale[1]]
    lines = [f"{'nominal':>12} {'identified':>12} {'std':>10}  base parameter"]
    for name, n, x, s in zip(result.base_names, nominal_values, result.base, result.base_std, strict=True):
        lines.append(f"{n:12.5g} {x:12.5g} {s:10.2g}  {name}")
    lines.append(
        f"residual RMS {result.residual_rms_nm:.3g} N m over {result.rows} rows; "
        f"condition number {result.condition_number:.3g}"
    )
    bias = "" if result.gyro_bias_radps is None else f" (gyro bias {result.gyro_bias_radps:.4g} rad/s)"
    lines.append(f"wrist rate from: {result.wrist_rate_source}{bias}")
    offsets = ", ".join(f"{k} {v:+.4f}" for k, v in result.encoder_offsets.to_dict().items())
    how = "given" if result.encoder_offsets_std_rad is None else "estimated"
    lines.append(f"encoder offsets ({how}, rad): {offsets}")
    return "\n".join(lines)


def main(argv=None) -> int:
    args = parse_args(argv)
    nominal = load_robot(args.nominal) if args.nominal else PAPER_ROBOT
    options = FilterOptions(cutoff_hz=args.cutoff, decimate=args.decimate)
    if args.design:
        exc, check = design_excitation(nominal, DEFAULT_SPACING_M)
        args.excitation.write_text(json.dumps(exc.to_dict(), indent=2) + "\n")
        print(json.dumps({"excitation": str(args.excitation), **check.__dict__}))
        return 0
    if args.log is not None:
        log = read_session_log(args.log)
        result = fit(
            nominal, log.t, log.q, log.u, options, actuator_delay_s=args.actuator_delay, gyro=log.gyro,
            wrist_output_error=args.wrist_output_error,
        )
        save_robot(args.out, result.robot, result)
        if args.json:
            print(
                json.dumps(
                    {
                        "out": str(args.out),
                        "residual_rms_nm": result.residual_rms_nm,
                        "condition_number": result.condition_number,
                        "rows": result.rows,
                        "wrist_rate_source": result.wrist_rate_source,
                        "gyro_bias_radps": result.gyro_bias_radps,
                        "encoder_offsets_rad": result.encoder_offsets.to_dict(),
                    }
                )
            )
        else:
            print(_table(nominal, result))
            print(f"identified robot written to {args.out}")
        return 0
    true_robot = load_robot(args.true_robot) if args.true_robot else hidden_robot(nominal, args.seed)
    if args.encoder_offsets is not None:
        offsets = args.encoder_offsets
    else:
        offsets = load_encoder_offsets(args.true_robot) if args.true_robot else NO_OFFSETS
    try:  # a bar out of reach, before any work
        swing_configurations(nominal, args.spacing)
    except ValueError as err:
        raise ValueError(f"argument --spacing: {err}") from None
    excitation = replace(load_excitation(args.excitation), cycles=args.cycles)
    summary, log, result = identify_hidden(
        true_robot, nominal, excitation, filter_options=options, encoder_offsets=offsets,
        wrist_output_error=args.wrist_output_error,
    )
    summary.update(catch_comparison(true_robot, result.robot, nominal, args.spacing))
    if args.write_log:
        write_session_log(args.write_log, log)
        summary["session_log"] = str(args.write_log)
    if args.out:
        save_robot(args.out, result.robot, result)
        summary["out"] = str(args.out)
    if args.json:
        print(json.dumps(summary))
    else:
        print(_table(nominal, result))
        for name, e in summary["relative_error"].items():
            print(f"{100 * e:7.2f} %  {name}")
        for key in ("catch_identified", "catch_nominal"):
            c = summary[key]
            print(f"{key}: hand {1e3 * c['hand_error_m']:.2f} mm from the bar at T, caught: {c['caught']}")
    return 0

