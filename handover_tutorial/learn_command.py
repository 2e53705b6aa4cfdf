"""``python -m handover_tutorial learn``: the paper's experiment from the command line (``make run``).

It checks the output folder and the kept trials before anything runs, runs the trials in worker processes with a
progress bar (:func:`handover_tutorial.experiment.run_experiment` does the work), writes ``summary.json`` and the
figures, and prints the table beside the paper's numbers. A Ctrl-C, or a worker that dies, ends it with one line;
what was finished stays kept in the folder for ``--resume``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import pathlib
import queue as queue_module
import signal
import sys
import threading
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.managers import SyncManager

from handover_tutorial.experiment import (
    FEEDBACK_FILE,
    INITIAL_EVALUATION_FILE,
    RUNNING_SUFFIX,
    TRIAL_FILE,
    example_handovers,
    finished_results,
    format_table,
    made_with,
    run_experiment,
    trials_beside_another_log,
    trials_without_log,
)
from handover_tutorial.files import (
    HELD_SIGNALS,
    FolderInUse,
    cannot_write_in,
    file_in_the_way,
    only_writer,
    os_error_text,
    start_queue_manager,
    start_worker,
    write_whole,
)
from handover_tutorial.learn.loop import LoopSettings


def _unusable_folder(out: pathlib.Path, seeds: list[int]) -> str | None:
    """Why the command line cannot write the results of trials ``seeds`` to ``out`` (created if missing), or None
    if it can."""
    try:
        return _folder_problem(out, seeds)
    except OSError as error:  # a name too long for the file system, say
        return f"cannot use {out} as the output folder: {error.strerror or error}"


def _folder_problem(out: pathlib.Path, seeds: list[int]) -> str | None:
    blocking = file_in_the_way(out)
    if blocking is not None:
        return f"cannot write to {out}: {blocking} is a file, not a folder"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        return f"cannot create the output folder {out}: {error.strerror or error}"
    error = cannot_write_in(out)
    if error is not None:
        return f"cannot write to the output folder {out}: {error.strerror or error}"
    from handover_tutorial.plots import FIGURE_FILES

    outputs = {"summary.json": "its summary", INITIAL_EVALUATION_FILE: "the initial policy's evaluation"}
    outputs.update({name: "a figure" for name in FIGURE_FILES})
    for seed in seeds:
        outputs[TRIAL_FILE.format(seed=seed)] = f"trial {seed}"
        outputs[FEEDBACK_FILE.format(seed=seed)] = f"trial {seed}'s feedback log"
        outputs[FEEDBACK_FILE.format(seed=seed) + RUNNING_SUFFIX] = f"trial {seed}'s feedback log as it grows"
    for name, what in outputs.items():
        if (out / name).is_dir():  # found before the trials run, not when their results are written
            return (f"{out / name} is a folder; the run writes {what} there (move that folder away, or choose "
                    "another --out)")
    return None


def _summary_seeds(path: pathlib.Path) -> list[int] | None:
    """The trial seeds of the summary an earlier run left at ``path``, or None when there is none to read."""
    try:
        return [int(t["seed"]) for t in json.loads(path.read_text(encoding="utf-8"))["trials"]]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _seed_list(seeds: list[int]) -> str:
    if len(seeds) > 3 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


class Terminated(KeyboardInterrupt):
    """A SIGTERM (``kill``) stopped the run: it takes the same way out as a Ctrl-C, with its own word and the
    shells' status for it (128 + 15)."""

    message = "terminated"
    exit_status = 143


class _InterruptFlag:
    """While entered (in the main thread), notes whether a Ctrl-C came, and still raises KeyboardInterrupt; a
    SIGTERM raises :class:`Terminated` the same way (left at its default, it would end this process alone and
    leave the workers to finish their trials)."""

    def __init__(self):
        self.raised = False
        self.terminated = False
        self._previous: dict[int, object] = {}

    def _note(self, signum, frame):
        self.raised = True
        self.terminated = self.terminated or signum == signal.SIGTERM
        raise Terminated if signum == signal.SIGTERM else KeyboardInterrupt

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for signum, default in ((signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, signal.SIG_DFL)):
                if signal.getsignal(signum) is default:
                    self._previous[signum] = signal.signal(signum, self._note)
        return self

    def __exit__(self, *exc):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}
        return False


def main(args: argparse.Namespace) -> int:
    """``python -m handover_tutorial learn``: run, write summary.json, logs and figures, print the table."""
    from handover_tutorial.cli import EPISODES_MAX

    try:  # settings that do not go together (an --epsilon the --samples cannot reach): one line, nothing written
        settings = LoopSettings(n_updates=args.updates, first_batch=args.first_batch, batch=args.batch,
                                n_artificial=args.samples, epsilon=args.epsilon,
                                implied_preferences=args.implied_preferences,
                                artificial_rewards=args.artificial_rewards)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    if settings.total_episodes > EPISODES_MAX:
        print(f"error: --first-batch {settings.first_batch}, --batch {settings.batch} and --updates "
              f"{settings.n_updates} make E = {settings.total_episodes} episodes per trial; the command line takes "
              f"at most {EPISODES_MAX} (the GP's matrices grow as E², its fits as E³)", file=sys.stderr)
        return 2
    out = pathlib.Path(args.out)
    problem = _unusable_folder(out, [args.seed + k for k in range(args.trials)])
    if problem:
        print(f"error: {problem}", file=sys.stderr)
        return 2
    try:
        with only_writer(out):  # held until the summary and the figures are written
            return _run(args, out, settings)
    except FolderInUse as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # a full disk, a folder taken away: one line, and what is kept stays kept
        notes = "".join(f"; {note}" for note in getattr(error, "__notes__", ()))
        print(f"error: {os_error_text(error)}{notes}; every file kept in {out}/ is whole, and the same command "
              "with --resume goes on from the trials finished there", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace, out: pathlib.Path, settings: LoopSettings) -> int:
    # A SIGTERM from here to the end, the summary and the figures included, stops the run as a Ctrl-C does.
    with _InterruptFlag() as interrupted:
        return _run_held(args, out, settings, interrupted)


def _run_held(args: argparse.Namespace, out: pathlib.Path, settings: LoopSettings, interrupted) -> int:
    from tqdm import tqdm

    from handover_tutorial.sim import bullet

    # PyBullet's banner would come before every line this command prints on stderr, an error's included.
    bullet.import_pybullet_quietly()
    bullet.check_joint_reaction_forces()  # here, before a pool starts whose every trial would fail with it

    n_eval = args.eval_episodes
    seeds = [args.seed + k for k in range(args.trials)]
    reused = []
    earlier = [] if args.resume else [s for s in seeds if (out / TRIAL_FILE.format(seed=s)).exists()]
    if earlier:
        print(f"note: {out}/ keeps finished trials of an earlier run for seed(s) {', '.join(map(str, earlier))}; "
              "this run replaces each when its new trial is done (stop now and add --resume to reuse them)",
              file=sys.stderr)
    earlier_seeds = _summary_seeds(out / "summary.json")
    if earlier_seeds is not None and earlier_seeds != seeds:
        print(f"note: {out}/summary.json and the figures are those of an earlier run of seed(s) "
              f"{_seed_list(earlier_seeds)}; this run of seed(s) {_seed_list(seeds)} replaces them when it is done "
              "(the earlier run's kept trials stay; stop now and choose another --out to keep its summary too)",
              file=sys.stderr)
    if args.resume:
        try:  # before anything runs: kept results made with other settings stop the run here
            record = made_with(settings, args.rater, args.person, n_eval, args.initial_std)
            reused = sorted(finished_results(out, seeds, record)[0])
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
        without_log = trials_without_log(out, seeds)
        if without_log:
            print(f"note: {out}/ keeps the trial(s) of seed(s) {_seed_list(without_log)} without their feedback "
                  "log; they run again, which writes the log and the same result (a seed gives the same trial)",
                  file=sys.stderr)
        beside_another_log = trials_beside_another_log(out, seeds)
        for seed, why in beside_another_log.items():
            print(f"note: {out}/{FEEDBACK_FILE.format(seed=seed)} is not the feedback log that trial {seed} wrote "
                  f"({why}: cut short, edited, or another run's); the trial runs again, which writes its log and "
                  "the same result", file=sys.stderr)
        if not (reused or without_log or beside_another_log):
            print(f"note: --resume found no finished trial of seed(s) {_seed_list(seeds)} in {out}/ to reuse; "
                  "all of them run (stop now if the folder's name is mistyped)", file=sys.stderr)
    per_trial = settings.total_episodes + n_eval
    context = multiprocessing.get_context("spawn")
    # A terminal's Ctrl-C reaches the workers too. SIGINT's default action ends a worker at once, without the
    # traceback of a KeyboardInterrupt; what it had finished is kept (each kept file is written whole, and a
    # trial's log grows under a temporary name). The pool's initializer (files.start_worker, in a module that
    # imports neither numpy nor PyBullet) sets it before the worker imports the rest of the package; where this
    # process ignores SIGINT (a job started in the background), the workers ignore it too. The workers and the
    # manager of the progress queue end themselves when this process is killed outright (kill -9), which
    # releases the folder's lock but cannot stop them (files.end_with_parent).
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    manager = SyncManager(ctx=context)
    # A Ctrl-C or SIGTERM half-way through the start left a manager that nothing shut down (the run then hung
    # at its exit): they wait until it has started, and then stop the run as usual.
    hold = getattr(signal, "pthread_sigmask", None)
    if hold is not None:
        hold(signal.SIG_BLOCK, HELD_SIGNALS)
    try:
        manager.start(start_queue_manager, (os.getpid(),))
    finally:
        if hold is not None:
            hold(signal.SIG_UNBLOCK, HELD_SIGNALS)
    try:
        with (manager,
              ProcessPoolExecutor(args.workers, mp_context=context, initializer=start_worker,
                                  initargs=(signal.SIG_IGN if ignored else signal.SIG_DFL, os.getpid())) as executor,
              ThreadPoolExecutor(1) as background):
            try:
                queue = manager.Queue()
                # The experiment runs in the background; this thread draws the progress bar from the workers' reports.
                job = background.submit(run_experiment, args.trials, args.updates, args.seed, settings=settings,
                                        executor=executor, out_dir=str(out), progress_queue=queue, rater=args.rater,
                                        evaluation_episodes=n_eval, person=args.person, resume=args.resume,
                                        initial_std=args.initial_std)
                done: dict[int | str, int] = {}
                with tqdm(total=per_trial * args.trials + n_eval, unit="episode", desc="learning",
                          disable=args.no_progress, file=sys.stderr) as bar:
                    while not job.done() or not queue.empty():
                        try:
                            key, n, _ = queue.get(timeout=0.2)
                        except queue_module.Empty:
                            continue
                        bar.update(n - done.get(key, 0))
                        done[key] = n
                summary = job.result()
            except KeyboardInterrupt:
                # A Ctrl-C from a terminal has reached the workers too; a SIGINT or a SIGTERM sent to this process
                # alone (by a supervisor, `kill -INT` or `kill`) has not, and leaving the pool would wait for their
                # trials.
                children = multiprocessing.active_children()
                for child in children:
                    child.terminate()
                for child in children:  # gone before this process is: none is left to finish its trial
                    child.join(timeout=10)
                raise
    except BrokenProcessPool:
        if interrupted.raised:  # the workers' end came from the signal that stopped the run
            raise (Terminated if interrupted.terminated else KeyboardInterrupt) from None
        print(f"error: a worker process ended before its trial was done (it was killed, for example for lack of "
              f"memory); the trials finished before are kept in {out}/, and the same command with --resume goes "
              "on from them", file=sys.stderr)
        return 1
    text = json.dumps(summary, indent=1)
    write_whole(out / "summary.json", lambda part: part.write_text(text, encoding="utf-8"))
    from handover_tutorial import plots

    plots.save_experiment_figures(summary, out, examples=example_handovers(summary))
    print(format_table(summary))
    if args.resume:
        print(f"reused {len(reused)} finished trial(s) from {out}/" + (f" (seeds {', '.join(map(str, reused))})"
                                                                       if reused else ""))
    print(f"wrote {out / 'summary.json'}, the feedback logs and the figures to {out}/")
    return 0
