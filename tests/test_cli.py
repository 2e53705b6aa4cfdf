"""The command line as a user meets it: JSON on one line, clear errors without tracebacks, the main job."""

import contextlib
import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from folder_support import needs_folder_lock

from handover_tutorial.sim.record import OUTCOMES


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "handover_tutorial", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=600)


def test_episode_json_is_one_object_on_one_line():
    result = run_cli("episode", "--speed", "0.5", "--seed", "0", "--json")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    for key in ("handover_time", "peak_force", "peak_torque", "peak_force_rate", "time_to_peak_force"):
        assert key in data
    assert 0.0 <= data["premature_slip"] < 0.005  # m: the initial policy holds the bottle until the person does
    assert data["outcome"] in OUTCOMES
    assert data["params"]["stiffness_y"] == 450.0 and data["speed"] == 0.5


def test_the_installed_console_script_names_itself_in_its_usage_and_errors():
    script = pathlib.Path(sys.executable).with_name("handover-tutorial")
    if not script.exists():
        pytest.skip("the package's console script is not installed beside this Python")
    shown = subprocess.run([str(script), "episode", "--bogus"], capture_output=True, text=True, timeout=120)
    assert shown.returncode == 2
    assert "(see handover-tutorial episode --help)" in shown.stderr and "python -m" not in shown.stderr
    usage = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120)
    assert usage.returncode == 0 and usage.stdout.startswith("usage: handover-tutorial ")


def test_param_override_reaches_the_simulation():
    result = run_cli("episode", "--speed", "0.5", "--json", "--param", "stiffness_y=700", "--param", "d_max=650")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["params"]["stiffness_y"] == 700.0 and data["params"]["d_max"] == 650.0


@pytest.mark.parametrize(
    "args, words",
    [
        (["--speed", "1.5"], ["speed = 1.5", "[0.1, 1.0]"]),
        (["--speed", "fast"], ["'fast' is not a number", "[0.1, 1.0] m/s"]),
        (["--param", "stiffness_x=-10"], ["stiffness_x = -10", "(0, 5000]"]),
        (["--param", "stiffness_x=nan"], ["stiffness_x = nan is not a finite number", "(0, 5000] N/m"]),
        (["--param", "stiffness_x=soft"], ["'soft' is not a number", "(0, 5000] N/m"]),
        (["--gif", "replay.txt"], ["'replay.txt' is not a .gif file name"]),
        (["--gif", ""], ["'' is not a .gif file name"]),
        (["--gif", "no/such/folder/x.gif"], ["the folder 'no/such/folder' of 'no/such/folder/x.gif' does not exist"]),
        (["--param", "d_min=500", "--param", "d_max=400"], ["d_min = 500", "d_max = 400"]),
        (["--param", "stiffnes_y=400"], ["unknown parameter 'stiffnes_y'", "stiffness_y"]),
        (["--param", "stiffness_y"], ["NAME=VALUE"]),
        (["--seed", "-5"], ["--seed", "-5 is outside the allowed range: give an integer from 0 to 922337203685477"]),
        (["--seed", "1.5"], ["--seed", "'1.5' is not an integer; give an integer from 0 to"]),
        (["--seed", "9" * 30], ["--seed", "is outside the allowed range"]),
        (["--gif", f"{__file__}/x.gif"], [f"{__file__}' is a file, not a folder"]),
        (["--gif", "a" * 300 + ".gif"], ["File name too long"]),
        (["--bogus"], ["unrecognized arguments: --bogus", "(see python -m handover_tutorial episode --help)"]),
    ],
)
def test_mistakes_give_one_clear_line_and_status_2(args, words):
    result = run_cli("episode", *args)
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr  # one line, no usage block, no traceback
    for word in words:
        assert word in result.stderr
    assert result.stdout == ""


@pytest.mark.parametrize("command", [[], ["episode"], ["learn"]])
def test_help_on_every_subcommand(command):
    result = run_cli(*command, "--help")
    assert result.returncode == 0
    assert "usage:" in result.stdout


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the window needs X on Linux only")
def test_gui_without_a_display_is_one_line_and_status_2():
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    result = subprocess.run([sys.executable, "-m", "handover_tutorial", "episode", "--gui"], capture_output=True,
                            text=True, timeout=600, env=env)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "error: --gui needs a display, and DISPLAY is not set" in result.stderr and result.stdout == ""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the window needs X on Linux only")
def test_gui_on_a_display_that_takes_no_window_is_one_line_and_status_2():
    # A DISPLAY left behind by a closed session: PyBullet's window would end the process (a notebook's kernel)
    # with its own words on stderr.
    from handover_tutorial.sim.world import x_display_opens

    if x_display_opens(":987") is not False:
        pytest.skip("needs Xlib and no X server on display :987")
    result = subprocess.run([sys.executable, "-m", "handover_tutorial", "episode", "--gui"], capture_output=True,
                            text=True, timeout=600, env={**os.environ, "DISPLAY": ":987"})
    assert result.returncode == 2 and result.stdout == "", result.stderr
    assert result.stderr.strip().splitlines() == [
        "error: --gui needs a display, and DISPLAY=:987 takes no window (no X server answers there): run without "
        "--gui, or write a replay with --gif FILE"]


def test_an_unknown_option_before_the_command_is_named():
    result = run_cli("--bogus", "episode")
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.strip().splitlines() == [
        "python -m handover_tutorial: error: unrecognized arguments: --bogus (a command comes first: episode or "
        "learn) (see python -m handover_tutorial --help)"]


def test_gif_replay_is_written(tmp_path):
    target = tmp_path / "replay.gif"
    result = run_cli("episode", "--speed", "0.8", "--gif", str(target))
    assert result.returncode == 0, result.stderr
    assert target.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    unwritable = run_cli("episode", "--speed", "0.8", "--gif", str(tmp_path / "missing" / "x.gif"))
    assert unwritable.returncode == 2 and "Traceback" not in unwritable.stderr


def test_learn_runs_trials_in_parallel_and_writes_its_results(tmp_path):
    out = tmp_path / "run"
    result = run_cli("learn", "--trials", "2", "--updates", "2", "--first-batch", "4", "--batch", "3",
                     "--samples", "100", "--workers", "2", "--eval-episodes", "3", "--no-progress",
                     "--implied-preferences", "--artificial-rewards", "sample", "--out", str(out))
    assert result.returncode == 0, result.stderr
    # PyBullet greets once, from this process; the two workers import it silently.
    assert result.stderr.count("pybullet build time") <= 1, result.stderr
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["settings"]["trials"] == 2 and len(summary["trials"]) == 2
    assert summary["settings"]["implied_preferences"] is True and "implied preferences:" in result.stdout
    assert summary["settings"]["artificial_rewards"] == "sample" and "artificial rewards = sample" in result.stdout
    assert [t["episodes"] for t in summary["trials"]] == [[4, 7], [4, 7]]
    # The initial and both learned policies are measured on 3 unrated episodes of the real simulation.
    assert summary["evaluation"]["initial_policy"]["n_episodes"] == 3
    assert all(1.0 <= t["learned_policy_evaluation"]["mean"] <= 10.0 for t in summary["trials"])
    assert "true quality on 3 unrated episodes" in result.stdout
    for name in ("learning_curve.png", "policy_parameters.png", "gp_length_scales.png", "handover_forces.png",
                 "feedback_seed0.jsonl", "feedback_seed1.jsonl"):
        assert (out / name).stat().st_size > 0, name
    assert "paper" in result.stdout and "stiffness_rot" in result.stdout
    # Run again with --resume: both trials and the initial policy's evaluation are reused, the summary is the same.
    again = run_cli("learn", "--trials", "2", "--updates", "2", "--first-batch", "4", "--batch", "3",
                    "--samples", "100", "--eval-episodes", "3", "--no-progress", "--implied-preferences",
                    "--artificial-rewards", "sample", "--resume", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert f"reused 2 finished trial(s) from {out}/ (seeds 0, 1)" in again.stdout
    assert json.loads((out / "summary.json").read_text(encoding="utf-8")) == summary
    # A kept trial whose feedback log is gone runs again, which brings its log back and gives the same result.
    log_1 = (out / "feedback_seed1.jsonl").read_bytes()
    (out / "feedback_seed1.jsonl").unlink()
    mended = run_cli("learn", "--trials", "2", "--updates", "2", "--first-batch", "4", "--batch", "3",
                     "--samples", "100", "--eval-episodes", "3", "--no-progress", "--implied-preferences",
                     "--artificial-rewards", "sample", "--resume", "--out", str(out))
    assert mended.returncode == 0, mended.stderr
    assert f"note: {out}/ keeps the trial(s) of seed(s) 1 without their feedback log; they run again" in mended.stderr
    assert f"reused 1 finished trial(s) from {out}/ (seeds 0)" in mended.stdout
    assert (out / "feedback_seed1.jsonl").read_bytes() == log_1
    assert json.loads((out / "summary.json").read_text(encoding="utf-8")) == summary
    # With other settings the kept trials are not reused: one line, status 2, and they are still there.
    other = run_cli("learn", "--trials", "2", "--updates", "3", "--first-batch", "4", "--batch", "3",
                    "--samples", "100", "--eval-episodes", "3", "--no-progress", "--implied-preferences",
                    "--resume", "--out", str(out))
    assert other.returncode == 2 and "n_updates 2 there, 3 now" in other.stderr
    assert "Traceback" not in other.stderr and (out / "trial_seed0.json").exists()
    # Without --resume a run says that it replaces kept trials, and replaces only those of its own seeds.
    kept_trial_1 = (out / "trial_seed1.json").read_bytes()
    anew = run_cli("learn", "--trials", "1", "--updates", "1", "--first-batch", "3", "--samples", "20",
                   "--eval-episodes", "0", "--no-progress", "--out", str(out))
    assert anew.returncode == 0, anew.stderr
    assert f"note: {out}/ keeps finished trials of an earlier run for seed(s) 0; this run replaces" in anew.stderr
    assert (f"note: {out}/summary.json and the figures are those of an earlier run of seed(s) 0, 1; this run of "
            "seed(s) 0 replaces them") in anew.stderr
    assert (out / "trial_seed1.json").read_bytes() == kept_trial_1
    assert json.loads((out / "trial_seed0.json").read_text(encoding="utf-8"))["made_with"]["settings"]["n_updates"] == 1


def test_a_gif_name_that_is_a_folder_is_refused_before_the_episode_runs(tmp_path):
    folder = tmp_path / "replay.gif"
    folder.mkdir()
    result = run_cli("episode", "--gif", str(folder))
    assert result.returncode == 2 and "Traceback" not in result.stderr and "is a folder" in result.stderr
    slash = run_cli("episode", "--gif", str(tmp_path / "other.gif") + "/")
    assert slash.returncode == 2 and "is a folder" in slash.stderr and not (tmp_path / "other.gif").exists()


@pytest.mark.skipif(not pathlib.Path("/proc/self").is_dir(), reason="needs a folder that takes no new file")
def test_a_gif_in_a_folder_that_takes_no_file_is_refused_before_the_episode_runs():
    result = run_cli("episode", "--gif", "/proc/self/replay.gif")
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "cannot write '/proc/self/replay.gif'" in result.stderr and result.stdout == ""
    assert len(result.stderr.strip().splitlines()) == 1


def test_resume_on_a_folder_without_kept_trials_says_so_before_it_runs(tmp_path):
    out = tmp_path / "mistyped"
    result = run_cli("learn", "--trials", "1", "--updates", "1", "--first-batch", "3", "--samples", "20",
                     "--eval-episodes", "0", "--no-progress", "--resume", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert (f"note: --resume found no finished trial of seed(s) 0 in {out}/ to reuse; all of them run (stop now if "
            "the folder's name is mistyped)") in result.stderr


def test_learn_refuses_an_output_folder_it_cannot_use(tmp_path):
    (tmp_path / "afile").write_text("kept")
    for out, words in ((tmp_path / "afile", "afile is a file, not a folder"),
                       (tmp_path / "afile" / "run", "afile is a file, not a folder")):
        result = run_cli("learn", "--trials", "1", "--out", str(out))
        assert result.returncode == 2 and "Traceback" not in result.stderr and words in result.stderr
    assert (tmp_path / "afile").read_text(encoding="utf-8") == "kept"
    # a folder where the run would write one of its files, found before any trial runs (not after all of them)
    for name in ("summary.json", "learning_curve.png", "initial_evaluation.json", "trial_seed3.json",
                 "feedback_seed3.jsonl", "feedback_seed3.jsonl.running"):
        run = tmp_path / f"run_{name}"
        (run / name).mkdir(parents=True)
        result = run_cli("learn", "--trials", "2", "--seed", "2", "--out", str(run))
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr
        assert f"{name} is a folder; the run writes" in result.stderr
        assert sorted(p.name for p in run.iterdir()) == [name]  # nothing written, not even a log


@pytest.mark.skipif(sys.platform == "win32", reason="process groups and SIGINT are POSIX")
def test_ctrl_c_in_learn_prints_one_line_from_every_process(tmp_path):
    # A terminal's Ctrl-C reaches the whole process group: the command line and its workers, which are running
    # the trials (their logs exist) and importing the simulator.
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "handover_tutorial", "learn", "--trials", "2", "--updates", "2",
                             "--first-batch", "4", "--batch", "3", "--samples", "50", "--eval-episodes", "2",
                             "--workers", "2", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # as from a terminal, also where the tests run as a background job (SIGINT ignored)
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    with _stopped_at_the_end(proc, group=True):
        deadline = time.monotonic() + 120
        while not (out / "feedback_seed0.jsonl.running").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert (out / "feedback_seed0.jsonl.running").exists(), "the trials did not start"
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "Traceback" not in stderr, stderr
    # Besides PyBullet's greeting from each process that loaded it, the one line of the command line.
    said = [line for line in stderr.strip().splitlines() if not line.startswith("pybullet build time")]
    assert said == ["interrupted"], stderr


@contextlib.contextmanager
def _stopped_at_the_end(proc, group=False):
    """Yield ``proc``; whatever the test found, the process (and with ``group`` its process group, the workers)
    is gone afterwards."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL) if group else proc.kill()
        proc.communicate()


def _learn_in_its_second_trial(out, sigint=None):
    """A two-trial ``learn`` on one worker, returned once its second trial has started (the first is kept).

    sigint: how the command line starts out treating SIGINT (SIG_DFL as from a terminal, SIG_IGN as in a job a
    script starts with ``&``); None leaves it as the test runner has it."""
    proc = subprocess.Popen([sys.executable, "-m", "handover_tutorial", "learn", "--trials", "2", "--updates", "2",
                             "--first-batch", "4", "--batch", "3", "--samples", "50", "--eval-episodes", "0",
                             "--workers", "1", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=None if sigint is None else lambda: signal.signal(signal.SIGINT, sigint))
    deadline = time.monotonic() + 300
    while not (out / "feedback_seed1.jsonl.running").exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert (out / "feedback_seed1.jsonl.running").exists(), "the second trial did not start"
    return proc


@pytest.mark.skipif(sys.platform == "win32", reason="process groups and SIGINT are POSIX")
def test_sigint_to_the_command_line_alone_stops_its_workers_too(tmp_path):
    # `kill -INT <pid>` (a supervisor, a script) reaches the command line but not its workers: the run must stop
    # there all the same, not finish the trials it had started.
    out = tmp_path / "run"
    with _stopped_at_the_end(_learn_in_its_second_trial(out, sigint=signal.SIG_DFL), group=True) as proc:
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130 and stderr.strip().splitlines()[-1] == "interrupted", stderr
    assert (out / "trial_seed0.json").exists() and not (out / "trial_seed1.json").exists()


def _simulating_children(pid):
    """The child processes of ``pid`` that have loaded the simulator (Linux's /proc): the pool's workers."""
    found = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            parent = int(stat.read_text(encoding="utf-8").rsplit(")", 1)[1].split()[1])
            if parent == pid and "pybullet" in (stat.parent / "maps").read_text(encoding="utf-8"):
                found.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):  # a process that ended meanwhile, or one of another user
            continue
    return found


@pytest.mark.skipif(not pathlib.Path("/proc/self/maps").is_file(), reason="finds the workers through Linux's /proc")
def test_sigterm_to_the_command_line_ends_its_workers_with_it(tmp_path):
    # `kill <pid>` (a scheduler's time limit, a script): left to its default, it ended the command line alone, and
    # its workers finished their trials unseen. Here SIGINT is ignored, as in a job a script starts with `&`.
    out = tmp_path / "run"
    with _stopped_at_the_end(_learn_in_its_second_trial(out, sigint=signal.SIG_IGN), group=True) as proc:
        workers = _simulating_children(proc.pid)
        assert len(workers) == 1, workers
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 143 and stderr.strip().splitlines()[-1] == "terminated", stderr
    assert "Traceback" not in stderr
    # The command line waited for the worker it ended: the worker was not left to finish its trial.
    assert not pathlib.Path(f"/proc/{workers[0]}").exists()
    assert (out / "trial_seed0.json").exists() and not (out / "trial_seed1.json").exists()
    assert not (out / "summary.json").exists()


@pytest.mark.skipif(not pathlib.Path("/proc/self/maps").is_file(), reason="finds the worker through Linux's /proc")
def test_a_killed_worker_ends_learn_with_one_line_that_keeps_the_finished_trials(tmp_path):
    # A worker killed from outside (the kernel's out-of-memory killer, say) breaks the pool: one line that says
    # what is kept and how to go on, no traceback, and the trial that had finished stays kept.
    out = tmp_path / "run"
    with _stopped_at_the_end(_learn_in_its_second_trial(out), group=True) as proc:
        workers = _simulating_children(proc.pid)
        assert len(workers) == 1, workers
        os.kill(workers[0], signal.SIGKILL)
        _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1 and "Traceback" not in stderr, stderr
    last = stderr.strip().splitlines()[-1]
    assert "worker process ended" in last and "--resume" in last, stderr
    assert (out / "trial_seed0.json").exists() and not (out / "trial_seed1.json").exists()
    assert not (out / "summary.json").exists()


# Quick settings and a folder of the test's own: were a check to let a mistake through, the run would be short and
# would write nowhere near the repository's runs/.
QUICK = ("--updates", "1", "--first-batch", "3", "--samples", "20", "--eval-episodes", "0", "--no-progress")


def test_learn_refuses_bad_numbers(tmp_path):
    result = run_cli("learn", *QUICK, "--trials", "0", "--out", str(tmp_path / "run"))
    assert result.returncode == 2 and "from 1 to 10000" in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "run").exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--epsilon", "0"], "0.0 must be a finite number > 0"),
    (["--epsilon", "nan"], "nan must be a finite number > 0"),
    (["--epsilon", "big"], "'big' is not a number"),
    (["--rater", "perfect"], "invalid choice: 'perfect'"),
    (["--person", "tall"], "invalid choice: 'tall'"),
    (["--initial-std", "wide"], "invalid choice: 'wide'"),
    (["--artificial-rewards", "median"], "invalid choice: 'median'"),
    (["--eval-episodes", "-1"], "-1 is outside the allowed range: give an integer from 0 to 10000"),
    (["--eval-episodes", "many"], "'many' is not an integer; give an integer from 0 to 10000"),
    (["--seed", "-3"], "argument --seed: -3 is outside the allowed range: give an integer from 0 to"),
    (["--samples", "8"], "argument --samples: 8 is outside the allowed range: give an integer from 9 to 100000"),
    # Upper bounds: a typo's extra digits would ask for more memory than a machine has (it ran out before).
    (["--trials", "100000000"], "argument --trials: 100000000 is outside the allowed range: give an integer from 1 "
                                "to 10000"),
    (["--samples", "1e3"], "argument --samples: '1e3' is not an integer; give an integer from 9 to 100000"),
    (["--updates", "1000", "--batch", "100"], "--first-batch 3, --batch 100 and --updates 1000 make E = 99903 "
                                              "episodes per trial; the command line takes at most 5000"),
    (["--out", "a" * 300], "as the output folder: File name too long"),
    (["--epsilon", "7"], "epsilon = 7.0 must be below ln Q = ln 20 = 2.99573"),  # QUICK's 20 samples
    (["--out", " "], "argument --out: an empty name; give the folder to write to"),
])
def test_learn_refuses_a_bad_epsilon_or_rater(args, message, tmp_path):
    out = () if "--out" in args else ("--out", str(tmp_path / "run"))
    result = run_cli("learn", *QUICK, *out, *args)
    assert result.returncode == 2 and message in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1, result.stderr


@needs_folder_lock
def test_learn_refuses_a_folder_another_run_is_writing_to(tmp_path):
    # Two runs on one folder took each other's feedback logs: the second now stops before it writes anything.
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import sys, time\n"
        "from handover_tutorial.files import only_writer\n"
        f"with only_writer({str(out)!r}):\n"
        "    print('holding', flush=True)\n"
        "    time.sleep(120)\n")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "holding"
        for extra in ((), ("--resume",)):
            result = run_cli("learn", *QUICK, "--trials", "1", "--out", str(out), *extra)
            assert result.returncode == 2, result.stderr
            assert result.stderr.strip() == f"error: another run is writing to {out}: wait until it has finished, " \
                                            "or choose another output folder"
    finally:
        holder.kill()
        holder.communicate(timeout=30)
    assert sorted(p.name for p in out.iterdir()) == [".handover_tutorial.lock"]


@pytest.mark.skipif(not hasattr(signal, "SIGXFSZ"), reason="a file size limit (RLIMIT_FSIZE) is POSIX")
def test_a_disk_that_takes_no_more_is_one_line_and_keeps_the_trials_whole(tmp_path):
    # A file size limit makes each write beyond 60 kB fail as a full disk would: the kept trial, its log and the
    # summary fit, the figures do not.
    import resource

    def limited():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write then raises, as on a full disk
        resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))

    out = tmp_path / "run"
    result = subprocess.run([sys.executable, "-m", "handover_tutorial", "learn", *QUICK, "--trials", "1", "--out",
                             str(out)], capture_output=True, text=True, timeout=600, preexec_fn=limited)
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr
    assert result.stderr.strip().splitlines() == [
        f"error: File too large; every file kept in {out}/ is whole, and the same command with --resume goes on "
        "from the trials finished there"]
    kept = json.loads((out / "trial_seed0.json").read_text(encoding="utf-8"))
    assert kept["feedback_log"]["bytes"] == (out / "feedback_seed0.jsonl").stat().st_size
    assert json.loads((out / "summary.json").read_text(encoding="utf-8"))["trials"][0]["seed"] == 0
    assert not list(out.glob("*.part"))  # the figure that did not fit left no half file


@pytest.mark.skipif(sys.platform == "win32", reason="SIGTERM to itself is POSIX")
def test_sigterm_while_the_figures_are_written_stops_with_terminated(tmp_path):
    # After the trials the command line still writes the summary and the figures; a `kill` then ended it
    # silently (status -15), where a Ctrl-C said "interrupted". The trials are left out here (a stand-in
    # summary), and the figures send the signal.
    script = (
        "import os, signal, sys, time\n"
        "from handover_tutorial import cli, learn_command, plots\n"
        "learn_command.run_experiment = lambda *a, **k: {'trials': []}\n"
        "learn_command.example_handovers = lambda summary: None\n"
        "def killed_half_way(*a, **k):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(30)\n"
        "    print('SIGTERM did not stop the figures')\n"
        "plots.save_experiment_figures = killed_half_way\n"
        f"sys.exit(cli.main(['learn', *{list(QUICK)!r}, '--out', sys.argv[1]]))\n"
    )
    result = subprocess.run([sys.executable, "-c", script, str(tmp_path / "run")], capture_output=True, text=True,
                            timeout=600)
    assert result.returncode == 143 and result.stderr.strip().splitlines() == ["terminated"], result.stderr
    assert result.stdout == ""
    assert json.loads((tmp_path / "run" / "summary.json").read_text(encoding="utf-8")) == {"trials": []}


def _children(pid):
    """Every child process of ``pid`` (Linux's /proc)."""
    found = []
    for stat in pathlib.Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text(encoding="utf-8").rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
        except (OSError, ValueError, IndexError):
            continue
    return found


@pytest.mark.skipif(not pathlib.Path("/proc/self/maps").is_file(), reason="finds the workers through Linux's /proc")
def test_the_workers_of_a_run_killed_outright_end_with_it(tmp_path):
    # kill -9 (or the out-of-memory killer) releases the folder's lock but can stop no worker: they went on with
    # their trials, writing into a folder that the next run could already hold.
    out = tmp_path / "run"
    proc = _learn_in_its_second_trial(out)
    children = []
    try:
        workers = _simulating_children(proc.pid)
        children = _children(proc.pid)
        assert len(workers) == 1 and len(children) >= 3, children  # the worker, the queue's manager, the tracker
        proc.kill()
        proc.wait(timeout=60)  # (not communicate: orphans would hold its pipes open)
        deadline = time.monotonic() + 60
        while any(pathlib.Path(f"/proc/{child}").exists() for child in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [child for child in children if pathlib.Path(f"/proc/{child}").exists()]
    finally:
        for pid in (proc.pid, *children):  # so that a failure leaves nothing running
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        proc.communicate(timeout=60)
    assert left == []
    assert (out / "trial_seed0.json").exists() and not (out / "trial_seed1.json").exists()


def test_resume_runs_a_trial_again_whose_log_was_cut_short(tmp_path):
    out = tmp_path / "run"
    first = run_cli("learn", *QUICK, "--trials", "1", "--out", str(out))
    assert first.returncode == 0, first.stderr
    log = out / "feedback_seed0.jsonl"
    whole = log.read_bytes()
    log.write_bytes(whole[:len(whole) // 2])  # a copy that stopped half-way
    again = run_cli("learn", *QUICK, "--trials", "1", "--resume", "--out", str(out))
    assert again.returncode == 0, again.stderr
    assert again.stderr.strip().splitlines() == [
        f"note: {log} is not the feedback log that trial 0 wrote ({len(whole) // 2} bytes, the trial's log had "
        f"{len(whole)}: cut short, edited, or another run's); the trial runs again, which writes its log and the "
        "same result"]
    assert log.read_bytes() == whole and "reused 0 finished trial(s)" in again.stdout
