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


def whole_number(low: int, high: int | None = None):
    """An argparse ``type``: a whole number in [low, high] (no upper end for None); argparse names the option
    and prints the message in one line when the text is not one."""

    def parse(text: str) -> int:
        allowed = f"[{low}, {high}]" if high is not None else f">= {low}"
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number (allowed: {allowed})") from None
        if value < low or (high is not None and value > high):
            raise argparse.ArgumentTypeError(f"{value} is outside the allowed range {allowed}")
        return value

    return parse


def parser_for(doc: str) -> argparse.ArgumentParser:
    """An argument parser whose ``--help`` shows the script's docstring (the first line as its description)."""
    return argparse.ArgumentParser(description=doc.splitlines()[0])


def no_options(doc: str) -> None:
    """For a benchmark without options: ``--help`` describes it, and anything else is refused before it runs
    (rather than ignored while the benchmark overwrites its results)."""
    parser_for(doc).parse_args()


def vector_benchmark_options(doc: str, default_seeds: int = 12, min_seeds: int = 1) -> argparse.Namespace:
    """Parse ``--seeds`` (episodes per speed and vector, min_seeds-1000) and ``--workers`` (processes, 1-64).

    doc: the script's docstring (its first line describes the script in ``--help``).
    """
    parser = parser_for(doc)
    parser.add_argument("--seeds", type=whole_number(min_seeds, 1000), default=default_seeds,
                        help=f"episodes per speed and vector (default {default_seeds})")
    parser.add_argument("--workers", type=whole_number(1, 64), default=2, help="processes (default 2)")
    return parser.parse_args()
