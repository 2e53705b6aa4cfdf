"""Shared by the bench scripts: where every benchmark writes its figures (bench/results/<name>.json), and the
options of the benchmarks that run fixed parameter vectors."""

from __future__ import annotations

import argparse
import json
import re
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"


def write_results(name: str, figures: dict) -> Path:
    """Write ``figures`` to bench/results/<name>.json and say so; returns the path."""
    from handover_tutorial.arithmetic import describe

    figures = {**figures, "arithmetic": describe()}
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(figures, indent=2) + "\n")
    print(f"  written to bench/results/{path.name}")
    return path


def add_name_option(parser: argparse.ArgumentParser, default: str) -> None:
    """``--name NAME``: the benchmark writes bench/results/NAME.json, so that another run's figures do not replace
    the default ones. NAME must be letters, digits, _ or - (argparse refuses anything else with one line)."""

    def results_name(text: str) -> str:
        if not re.fullmatch(r"[A-Za-z0-9_-]+", text):
            raise argparse.ArgumentTypeError(f"{text!r} must be letters, digits, _ or - (it names a file in "
                                             "bench/results)")
        return text

    parser.add_argument("--name", type=results_name, default=default,
                        help=f"write the figures to bench/results/NAME.json (default {default})")


def vector_benchmark_options(doc: str, default_seeds: int = 12) -> argparse.Namespace:
    """Parse ``--seeds`` (episodes per speed and vector) and ``--workers`` (processes), both at least 1.

    doc: the script's docstring (its first line describes the script in ``--help``).
    """
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=default_seeds,
                        help=f"episodes per speed and vector (default {default_seeds})")
    parser.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    args = parser.parse_args()
    if args.seeds < 1 or args.workers < 1:
        parser.error(f"--seeds = {args.seeds} and --workers = {args.workers} must be >= 1")
    return args
