"""What went wrong in the failed episodes of `learn` runs: the person missed the bottle, or the robot held on.

The simulated rater scores every failure as one of the worst handovers: ``no_release`` 1.5 and ``drop`` 1.0. It
sees only the outcome. This script reads the trials that ``python -m handover_tutorial learn --out DIR`` kept
(``DIR/trial_seed<k>.json``) and runs every failed episode again, with the same parameters, hand speed, person
kind and seed, so the episode is the same bit for bit (the script checks that). Then it sorts each failure by
what the person's hand did:

- **missed**: the person's fingers never touched the bottle. Their palm pushed it and slid past, and they walked
  on with an empty hand. The robot still holds the bottle, so the outcome is ``no_release``.
- **knocked out**: nobody had grasped the bottle, and the palm's push knocked it out of the robot's fingers
  (``drop``).
- **held on**: the person gripped and pulled, and the robot did not let go in time (``no_release``). This is
  the failure the paper reports.
- **dropped**: the person gripped it, and the bottle fell all the same (``drop``).
- **unstable**: the physics blew up.

For each kind it prints how many there were, at which hand speeds, with which finger slopes and which lateral aim
offsets of the person (``sim.human.Person``: σ 4 mm, clipped at 8 mm). It writes bench/results/failures.json
(``--name NAME``: bench/results/NAME.json). Run: ``.venv/bin/python bench/failures.py runs/paper`` (after
``make run``), or on several run folders at once.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import handover_tutorial  # noqa: F401  (first: the same arithmetic on every CPU)

# isort: split
import numpy as np
from results_file import add_name_option, write_results

from handover_tutorial import params as P
from handover_tutorial.experiment import TRIAL_FILE, person_of_kind
from handover_tutorial.learn.loop import TrialResult, episode_seeds
from handover_tutorial.sim.human import LATERAL_OFFSET_STD

KINDS = ("missed", "knocked out", "held on", "dropped", "unstable")
#: Where Person.draw clips the person's lateral aim offset (m).
CLIP = 2 * LATERAL_OFFSET_STD


def kind_of(outcome: str, person_gripped: bool) -> str:
    """The kind of a failure from its outcome and whether the person's fingers ever touched the bottle."""
    if outcome == "unstable":
        return "unstable"
    if outcome == "no_release":
        return "held on" if person_gripped else "missed"
    if outcome == "drop":
        return "dropped" if person_gripped else "knocked out"
    raise ValueError(f"outcome = {outcome!r} is not a failure")


def kept_trials(folder: Path) -> list[tuple[dict, TrialResult]]:
    """(the record it was made with, the trial) for every trial kept in a run folder, by seed."""
    pattern = re.compile(re.escape(TRIAL_FILE).replace(r"\{seed\}", r"(\d+)") + "$")
    found = []
    for path in folder.iterdir():
        if pattern.match(path.name):
            try:
                kept = json.loads(path.read_text())
                found.append((kept["made_with"], TrialResult.from_dict(kept["result"])))
            except (ValueError, KeyError, TypeError, AttributeError) as error:
                raise ValueError(f"{path} is not a trial kept by `learn` ({type(error).__name__}: {error})") from None
    return sorted(found, key=lambda item: item[1].seed)


def failures(folder: Path, kept: list[tuple[dict, TrialResult]]) -> list[dict]:
    """One row per failed episode of the trials ``kept`` in ``folder`` (:func:`kept_trials`), run again."""
    from handover_tutorial.sim.episode import run_episode

    rows = []
    for record, trial in kept:
        seeds = episode_seeds(trial.seed, len(trial.episodes))
        person = person_of_kind(record.get("person", "varied"))
        for episode in trial.episodes:
            if episode["outcome"] == "success":
                continue
            omega, speed = np.asarray(episode["omega"]), float(episode["context"][0])
            again = run_episode(omega, speed, seed=int(seeds[episode["episode_id"]]), person=person)
            drawn = again.extra["person"]
            rows.append({
                "run": str(folder),
                "trial": trial.seed,
                "episode_id": episode["episode_id"],
                "speed": speed,
                "finger_slope": float(omega[P.NAMES.index("finger_slope")]),
                "outcome": episode["outcome"],
                "kind": kind_of(episode["outcome"], again.extra["grip_time"] is not None),
                "lateral_offset_m": drawn["lateral_offset"] if isinstance(drawn, dict) else None,
                "same_episode": again.metrics.to_dict() == episode["metrics"],
            })
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folders", type=Path, nargs="+", help="output folders of `learn` runs (--out)")
    add_name_option(parser, "failures")
    args = parser.parse_args()
    try:
        kept = {folder: kept_trials(folder) if folder.is_dir() else [] for folder in args.folders}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for folder, trials in kept.items():
        if not trials:
            print(f"error: {folder} holds no trials kept by `learn` ({TRIAL_FILE.format(seed='<k>')})",
                  file=sys.stderr)
            return 2
    learned = {(str(folder), trial.seed): None if trial.evaluation is None else trial.evaluation["mean"]
               for folder, trials in kept.items() for _, trial in trials}
    scanned = sum(len(trial.episodes) for trials in kept.values() for _, trial in trials)
    rows = [row for folder, trials in kept.items() for row in failures(folder, trials)]
    print(f"{len(rows)} failed episodes of {scanned} in the kept trials of {', '.join(map(str, args.folders))}")
    print(f"run again bit for bit: {sum(r['same_episode'] for r in rows)} of {len(rows)}")
    by_kind = {}
    for kind in KINDS:
        these = [r for r in rows if r["kind"] == kind]
        offsets = [r["lateral_offset_m"] for r in these if r["lateral_offset_m"] is not None]
        by_kind[kind] = {"count": len(these), "speeds": [r["speed"] for r in these],
                         "finger_slopes": [r["finger_slope"] for r in these], "lateral_offsets_m": offsets}
        if not these:
            print(f"  {kind:<12} 0")
            continue
        clipped = sum(abs(o) >= CLIP for o in offsets)
        side = (f", lateral aim offset {min(offsets) * 1e3:+.1f} to {max(offsets) * 1e3:+.1f} mm ({clipped} at the "
                f"{CLIP * 1e3:g} mm clip)" if offsets else "")
        print(f"  {kind:<12} {len(these):>3}: hand speed {min(by_kind[kind]['speeds']):.2f}-"
              f"{max(by_kind[kind]['speeds']):.2f} m/s, finger slope {min(by_kind[kind]['finger_slopes']):.2f}-"
              f"{max(by_kind[kind]['finger_slopes']):.2f} counts/N{side}")
    person_side = sum(by_kind[k]["count"] for k in ("missed", "knocked out"))
    print(f"the person never touched the bottle with their fingers in {person_side} of the {len(rows)} failures; "
          f"the robot held on against a person's grip in {by_kind['held on']['count']}")
    failed = {(r["run"], r["trial"]) for r in rows}
    groups = {"with a failure": [v for k, v in learned.items() if k in failed and v is not None],
              "without": [v for k, v in learned.items() if k not in failed and v is not None]}
    print("trials with a failure: " + "; ".join(f"{run} {', '.join(str(t) for r, t in sorted(failed) if r == run)}"
                                                 for run in dict.fromkeys(r for r, _ in sorted(failed))))
    for label, values in groups.items():
        if values:
            print(f"learned policy on the unrated episodes, trials {label}: {np.mean(values):.2f} "
                  f"({len(values)} trials)")
    write_results(args.name, {"folders": [str(f) for f in args.folders], "episodes": scanned,
                              "failures": len(rows), "by_kind": by_kind, "rows": rows,
                              "learned_policy_mean": {k: (float(np.mean(v)) if v else None)
                                                      for k, v in groups.items()}})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
