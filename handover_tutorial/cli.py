"""The command line: ``python -m handover_tutorial {episode,learn} ...``.

A user's mistake (a speed outside 0.1-1.0 m/s, a negative stiffness, an unknown parameter) prints one line on
stderr and exits with status 2; it never shows a traceback.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
from collections.abc import Sequence

from handover_tutorial import __version__
from handover_tutorial import params as P
from handover_tutorial.arithmetic import describe as describe_arithmetic
from handover_tutorial.feedback.rater import RATER_DESCRIPTIONS, RATER_KINDS
from handover_tutorial.feedback.records import IMPLIED_PREFERENCES_DESCRIPTION
from handover_tutorial.files import cannot_write_in, file_in_the_way, os_error_text
from handover_tutorial.learn.loop import ARTIFICIAL_REWARDS, LoopSettings, fewest_artificial_samples
from handover_tutorial.sim.bullet import FaultyPyBullet  # no PyBullet import: that waits for a command

EXIT_USAGE = 2


class UserError(Exception):
    """A mistake in the user's input: shown as one line, without a traceback."""


def _speed(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number; the hand speed must lie in "
                                         f"[{P.SPEED_MIN}, {P.SPEED_MAX}] m/s") from None
    try:
        return P.validate_speed(value)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


#: The largest seed the command line takes (numpy's generators take any integer >= 0; a file name of a trial's
#: seed stays short).
SEED_MAX = 2**63 - 1
#: The command line's upper bounds of learn's counts (the Python API takes any). They keep a typo (an extra
#: digit or three) from asking for more memory than the machine has, or more time than anyone would wait.
TRIALS_MAX, UPDATES_MAX, BATCH_MAX, SAMPLES_MAX, EVALUATION_MAX = 10_000, 1_000, 5_000, 100_000, 10_000
#: Worker processes: Windows' process pools take at most 61.
WORKERS_MAX = 61 if sys.platform == "win32" else 256
#: The most episodes one trial may rate, E = first batch + batch × (updates − 1): the GP's matrices grow as E²
#: (200 MB each at 5000) and its fits as E³.
EPISODES_MAX = 5_000


def _integer_in(text: str, minimum: int, maximum: int) -> int:
    allowed = f"an integer from {minimum} to {maximum}"
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer; give {allowed}") from None
    if not minimum <= value <= maximum:
        raise argparse.ArgumentTypeError(f"{value} is outside the allowed range: give {allowed}")
    return value


def integers_up_to(maximum: int, minimum: int = 1):
    """An argparse type for an integer in [minimum, maximum], whose errors name that range."""
    return lambda text: _integer_in(text, minimum, maximum)


def _seed(text: str) -> int:
    return _integer_in(text, 0, SEED_MAX)


def _samples(text: str) -> int:
    # The policy over the 7 parameters and the hand speed (LearningLoop refuses fewer).
    return _integer_in(text, fewest_artificial_samples(P.DIM, 1), SAMPLES_MAX)



def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{value} must be a finite number > 0")
    return value


def _folder(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty name; give the folder to write to, e.g. runs/paper")
    return text


def _gif_file(text: str) -> str:
    # Checked before the episode runs: a bad name must not cost the simulation.
    path = pathlib.Path(text)
    if not text.strip() or path.suffix.lower() != ".gif":
        raise argparse.ArgumentTypeError(f"{text!r} is not a .gif file name, e.g. --gif handover.gif")
    try:
        if path.is_dir() or text.endswith(("/", os.sep)):
            raise argparse.ArgumentTypeError(f"{text!r} is a folder; give a file name, e.g. "
                                             f"{path / 'handover.gif'}")
        parent = path.parent
        blocking = file_in_the_way(parent)
        if blocking is not None:
            raise argparse.ArgumentTypeError(f"cannot write {text!r}: {str(blocking)!r} is a file, not a folder")
        if not parent.is_dir():
            raise argparse.ArgumentTypeError(f"the folder {str(parent)!r} of {text!r} does not exist")
        error = cannot_write_in(parent)  # a folder that exists but takes no new file is found out now too
    except OSError as error:  # a name too long for the file system, say
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {error.strerror or error}") from None
    if error is not None:
        raise argparse.ArgumentTypeError(f"cannot write {text!r}: {error.strerror or error}")
    return text


def _param(text: str) -> tuple[str, float]:
    try:
        return P.parse_assignment(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse, with a mistake on the command line shown as one line (argparse's own prints its usage first)."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")

    def parse_args(self, args=None, namespace=None):
        args = list(sys.argv[1:] if args is None else args)
        commands = [action for action in self._actions if isinstance(action, argparse._SubParsersAction)]
        known = [option for action in self._actions for option in action.option_strings]
        first = args[0].split("=")[0] if args else ""
        if commands and first.startswith("-") and not any(option.startswith(first) for option in known):
            # argparse would only say that the command is missing (abbreviations of known options pass)
            self.error(f"unrecognized arguments: {args[0]} (a command comes first: "
                       f"{' or '.join(commands[0].choices)})")
        # Options the subcommand does not know are found by the top parser: name the subcommand's help there.
        parsed, extra = self.parse_known_args(args, namespace)
        if extra:
            command = getattr(parsed, "command", None)
            prog = f"{self.prog} {command}" if command else self.prog
            self.exit(EXIT_USAGE, f"{prog}: error: unrecognized arguments: {' '.join(extra)} (see {prog} --help)\n")
        return parsed


#: The console script that installing the package puts on PATH (pyproject.toml).
SCRIPT = "handover-tutorial"


def _program() -> str:
    """How the command was called, for its usage lines: the console script, or ``python -m``."""
    return SCRIPT if pathlib.Path(sys.argv[0]).name == SCRIPT else "python -m handover_tutorial"


def build_parser() -> argparse.ArgumentParser:
    paper = LoopSettings()  # the paper's settings are the defaults of learn
    parser = OneLineErrorParser(
        prog=_program(),
        description="Learning dynamic robot-to-human object handover from human feedback, in PyBullet.",
    )
    parser.add_argument("--version", action="version", version=f"handover_tutorial {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    names = ", ".join(f"{p.name} [{p.unit}]" for p in P.PARAMETERS)
    episode = sub.add_parser(
        "episode",
        help="run one simulated handover and print its metrics",
        description="Run one simulated handover with the paper's initial policy mean (or overrides) and print "
        "its metrics.",
        epilog=f"Parameters (paper's units): {names}.",
    )
    episode.add_argument("--speed", type=_speed, default=0.5,
                         help="the person's hand speed in m/s (0.1-1.0; default 0.5)")
    episode.add_argument("--seed", type=_seed, default=0,
                         help=f"random seed of the episode, an integer from 0 to {SEED_MAX} (default 0)")
    episode.add_argument(
        "--param", type=_param, action="append", default=[], metavar="NAME=VALUE",
        help="override one parameter in the paper's units, e.g. --param stiffness_y=600 (repeatable)",
    )
    episode.add_argument("--json", action="store_true", help="print the metrics as one JSON object on one line")
    episode.add_argument("--gui", action="store_true", help="show the episode in a PyBullet window")
    episode.add_argument("--gif", metavar="FILE", type=_gif_file,
                         help="write a replay of the episode as an animated GIF (a name ending in .gif)")

    learn = sub.add_parser(
        "learn",
        help="run the paper's learning experiment (GP latent reward + C-REPS with a simulated rater)",
        description="Run learning trials of the paper's experiment with the simulated rater and write "
        "summary.json, the feedback logs and the figures to --out.",
    )
    learn.add_argument("--trials", type=integers_up_to(TRIALS_MAX), default=5,
                       help=f"independent learning trials, 1 to {TRIALS_MAX} (5)")
    learn.add_argument("--updates", type=integers_up_to(UPDATES_MAX), default=paper.n_updates,
                       help=f"policy updates H per trial, 1 to {UPDATES_MAX} ({paper.n_updates})")
    learn.add_argument("--out", type=_folder, default="runs/paper", help="output folder (default runs/paper)")
    learn.add_argument("--workers", type=integers_up_to(WORKERS_MAX), default=1,
                       help=f"trials run in parallel processes, 1 to {WORKERS_MAX} (1)")
    learn.add_argument("--seed", type=_seed, default=0,
                       help=f"base seed, an integer from 0 to {SEED_MAX}; trial k uses seed + k (default 0)")
    learn.add_argument("--first-batch", type=integers_up_to(BATCH_MAX), default=paper.first_batch,
                       help=f"episodes L before the first update, 1 to {BATCH_MAX} (the paper's "
                            f"{paper.first_batch})")
    learn.add_argument("--batch", type=integers_up_to(BATCH_MAX), default=paper.batch,
                       help=f"episodes L before each later update, 1 to {BATCH_MAX} ({paper.batch})")
    learn.add_argument("--samples", type=_samples, default=paper.n_artificial,
                       help=f"artificial samples Q per C-REPS update, {fewest_artificial_samples(P.DIM, 1)} to "
                            f"{SAMPLES_MAX} (the paper's {paper.n_artificial})")
    learn.add_argument("--epsilon", type=_positive_float, default=paper.epsilon,
                       help=f"the KL bound of each C-REPS update in nats, > 0 and below ln Q (the paper's "
                            f"{paper.epsilon:g})")
    learn.add_argument("--rater", choices=RATER_KINDS, default="noisy",
                       help="; ".join(f"{kind}: {text}" for kind, text in RATER_DESCRIPTIONS.items())
                       + " (default noisy)")
    learn.add_argument("--person", choices=P.PERSON_KINDS, default="varied",
                       help="; ".join(f"{kind}: {text}" for kind, text in P.PERSON_DESCRIPTIONS.items())
                       + " (default varied)")
    learn.add_argument("--initial-std", choices=P.INITIAL_STD_KINDS, default="paper",
                       help="; ".join(f"{kind}: {text}" for kind, text in P.INITIAL_STD_DESCRIPTIONS.items())
                       + " (default paper)")
    learn.add_argument("--implied-preferences", action="store_true",
                       help=f"{IMPLIED_PREFERENCES_DESCRIPTION} (default: off, the ratings count once)")
    learn.add_argument("--artificial-rewards", choices=tuple(ARTIFICIAL_REWARDS), default="mean",
                       help="; ".join(f"{kind}: {text}" for kind, text in ARTIFICIAL_REWARDS.items())
                       + " (default mean)")
    learn.add_argument("--eval-episodes", type=integers_up_to(EVALUATION_MAX, minimum=0), default=P.EVALUATION_EPISODES,
                       help="unrated episodes that measure the initial and each learned policy's true quality "
                            f"after learning, 0 to {EVALUATION_MAX} ({P.EVALUATION_EPISODES}; 0 skips it)")
    learn.add_argument("--resume", action="store_true",
                       help="reuse the trials (and the initial policy's evaluation) that an earlier run with the same "
                            "settings finished in --out, for example one that was interrupted, and run only the rest")
    learn.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    return parser


def _episode(args: argparse.Namespace) -> int:
    overrides = dict(args.param)
    try:
        omega = P.validate(P.as_array(overrides))
    except ValueError as error:
        raise UserError(str(error)) from None
    # PyBullet's banner would come before every line this command prints on stderr, an error's included.
    from handover_tutorial.sim import bullet

    bullet.import_pybullet_quietly()
    if args.gui:
        from handover_tutorial.sim.world import check_display

        try:
            check_display()
        except RuntimeError:
            display = os.environ.get("DISPLAY")
            why = (f"DISPLAY={display} takes no window (no X server answers there)" if display
                   else "DISPLAY is not set")
            raise UserError(f"--gui needs a display, and {why}: run without --gui, or write a replay with "
                            "--gif FILE") from None
    from handover_tutorial.sim.episode import run_episode  # after validation: a mistake costs no PyBullet start

    episode = run_episode(omega, args.speed, seed=args.seed, gui=args.gui)
    metrics = episode.metrics.to_dict()
    if args.gif:
        from handover_tutorial.sim.render import render_frames, save_gif

        try:
            save_gif(render_frames(episode), args.gif)
        except OSError as error:
            raise UserError(f"cannot write {args.gif}: {error.strerror or error}") from None
    if args.json:
        print(json.dumps({"speed": args.speed, "seed": args.seed, "params": P.as_dict(omega), **metrics,
                          "arithmetic": describe_arithmetic()}))
    else:
        print(f"speed {args.speed} m/s, seed {args.seed}")
        for p, value in zip(P.PARAMETERS, omega, strict=True):
            print(f"  {p.name:<14} {value:>8g} {p.unit}")
        from handover_tutorial.sim.record import METRIC_UNITS

        for key, value in metrics.items():
            digits = 4 if key == "premature_slip" else 3  # metres: a slip of a few tenths of a millimetre shows
            shown = "-" if value is None else (f"{value:.{digits}f}" if isinstance(value, float) else value)
            print(f"{key:<20} {shown} {METRIC_UNITS.get(key, '')}".rstrip())
        if args.gif:
            print(f"replay written to {args.gif}")
    return 0


def _learn(args: argparse.Namespace) -> int:
    from handover_tutorial.learn_command import main as learn

    return learn(args)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "episode":
            return _episode(args)
        return _learn(args)
    except UserError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except FaultyPyBullet as error:  # an installed PyBullet that would simulate wrong: what to install, in one line
        print(f"error: {error}", file=sys.stderr)
        return 1
    except OSError as error:  # the machine's part (a full disk, a file taken away), not the user's: one line too
        print(f"error: {os_error_text(error)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as stop:  # a Ctrl-C, or learn's SIGTERM (learn_command.Terminated)
        print(getattr(stop, "message", "interrupted"), file=sys.stderr)
        return getattr(stop, "exit_status", 130)


if __name__ == "__main__":
    raise SystemExit(main())
