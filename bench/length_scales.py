"""Which inputs the GP switched off in each trial of a `learn` run, beside how well the trial's policy learned.

Reads the ``summary.json`` that ``python -m handover_tutorial learn`` writes (``trials[k]["gp_hyperparameters"]``,
the length scales that the evidence chose at each update) and prints, per trial, at how many of its updates each
input's length scale sat at the fit's ceiling (the GP saw no effect of that input, so C-REPS had no reason to
move it), beside the trial's learned policy on the unrated episodes. Sorted from the weakest trial to the best,
with the mean learned policy of the trials that switched the finger slope off at most once and of the others.
``gp_length_scales.png`` in the same folder draws the same numbers.

Writes bench/results/length_scales.json (``--name NAME``: bench/results/NAME.json, so that another run's figures
do not replace these). Run: ``.venv/bin/python bench/length_scales.py runs/paper/summary.json`` (after ``make run``,
or on any other run's summary).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import handover_tutorial  # noqa: F401  (first: the same arithmetic on every CPU)

# isort: split
import numpy as np
from results_file import add_name_option, write_results

from handover_tutorial.experiment import length_scales_per_update
from handover_tutorial.learn.gp import DEFAULT_BOUNDS

#: A length scale this close to the ceiling (as a fraction of it) counts as switched off.
AT_CEILING = 0.95


def switched_off(summary: dict) -> tuple[list[str], list[dict]]:
    """(input names, one row per trial: seed, learned policy or None, updates at the ceiling per input)."""
    names, per_trial = length_scales_per_update(summary)
    ceiling = DEFAULT_BOUNDS["lengthscales"][1]
    rows = []
    for trial, scales in zip(summary["trials"], per_trial, strict=True):
        evaluation = trial.get("learned_policy_evaluation")
        rows.append({
            "seed": trial["seed"],
            "updates": len(scales),
            "learned_policy": None if evaluation is None else evaluation["mean"],
            "updates_switched_off": dict(zip(names, (scales >= AT_CEILING * ceiling).sum(axis=0).tolist(),
                                             strict=True)),
        })
    return names, rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("summary", type=Path, help="a summary.json written by `learn`")
    add_name_option(parser, "length_scales")
    args = parser.parse_args()
    try:
        summary = json.loads(args.summary.read_text())
        names, rows = switched_off(summary)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        print(f"error: cannot read {args.summary}: {error}", file=sys.stderr)
        return 2
    rows.sort(key=lambda r: (r["learned_policy"] is None, r["learned_policy"] or 0.0))
    width = max(len(n) for n in names)
    print(f"updates at which the GP switched an input off (length scale at its ceiling), of {rows[0]['updates']}")
    print(f"{'trial':>5}  {'learned policy':>14}  " + "  ".join(f"{n:>{width}}" for n in names))
    for r in rows:
        learned = "-" if r["learned_policy"] is None else f"{r['learned_policy']:.2f}"
        print(f"{r['seed']:>5}  {learned:>14}  "
              + "  ".join(f"{r['updates_switched_off'][n]:>{width}}" for n in names))
    groups = {}
    evaluated = [r for r in rows if r["learned_policy"] is not None]
    for label, keep in (("finger slope switched off at most once", lambda r: r <= 1),
                        ("finger slope switched off twice or more", lambda r: r >= 2)):
        values = [r["learned_policy"] for r in evaluated if keep(r["updates_switched_off"]["finger_slope"])]
        groups[label] = {"trials": len(values), "learned_policy_mean": float(np.mean(values)) if values else None}
        mean = "-" if not values else f"{np.mean(values):.2f}"
        print(f"{label}: {len(values)} trials, learned policies {mean} on average")
    write_results(args.name, {"summary": str(args.summary), "settings": summary.get("settings"),
                              "at_ceiling_fraction": AT_CEILING, "trials": rows, "groups": groups})
    return 0


if __name__ == "__main__":
    sys.exit(main())
