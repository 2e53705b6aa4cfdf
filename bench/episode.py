"""Speed of whole simulated handovers (chapter 4): real-time factor and the share of time in the physics.

Runs one episode per context s = 0.1, 0.2, ..., 1.0 m/s and seed 0, 1 (the paper's initial mean; every episode
has the full scene in contact: grasp, person, release) and reports, side by side in the same run:

- ``real_time_factor``: simulated seconds per wall-clock second (target >= 10 at the 600 Hz physics rate);
- ``wall_over_physics``: episode wall time / wall time inside ``stepSimulation`` (target <= 2: the Python
  control law, sensing and bookkeeping cost at most as much as the physics);
- the same two figures in CPU time of this process, which other work on a shared machine disturbs less;
- the mean wall time per episode (the learning experiment runs ~700 of them; goal well under 0.5 s);
- a 5 s static hold at the episode's hold command: how far the bottle slid in the hand (the grasp is stable at
  the chosen rate);
- what pinning the arithmetic costs (handover_tutorial/arithmetic.py): the CPU time of the same three episodes
  in fresh processes, with the pinned and with each CPU's own code paths, run in turn (five of each; the
  least CPU time of each kind is compared, as a shared machine's disturbances only ever add time).

One core: BLAS is held to one thread (as in the test suite); the episodes run one after another in one
process.
Writes bench/results/episode.json. Run: ``.venv/bin/python bench/episode.py``.
"""

from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import handover_tutorial  # noqa: E402, F401, I001  (first: the same arithmetic on every CPU)

import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from handover_tutorial import arithmetic  # noqa: E402
from handover_tutorial.sim import world as world_module  # noqa: E402
from handover_tutorial.sim.episode import run_episode  # noqa: E402
from handover_tutorial.sim.grip import FingerLaw  # noqa: E402
from handover_tutorial.sim.hand import HOLD_POSITION, counts_to_position  # noqa: E402
from handover_tutorial.sim.scene import BOTTLE_WEIGHT, ArmControl, Scene, static_hold  # noqa: E402

SPEEDS = tuple(round(0.1 * k, 1) for k in range(1, 11))
SEEDS = (0, 1)
HOLD_SECONDS = 5.0
from results_file import no_options, write_results  # noqa: E402


class _PhysicsClock:
    """Wraps ``stepSimulation`` to add up the wall and CPU time spent inside it."""

    def __init__(self, p):
        self.p = p
        self.original = p.stepSimulation
        self.wall = self.cpu = 0.0
        self.calls = 0

    def __enter__(self):
        original = self.original

        def timed(*args, **kwargs):
            w, c = time.perf_counter(), time.process_time()
            out = original(*args, **kwargs)
            self.wall += time.perf_counter() - w
            self.cpu += time.process_time() - c
            self.calls += 1
            return out

        self.p.stepSimulation = timed
        return self

    def __exit__(self, *exc):
        self.p.stepSimulation = self.original


def static_hold_slip(seconds: float = HOLD_SECONDS) -> dict:
    """Slide of the bottle in the hand (m) over a static hold at the initial policy's hold command."""
    law = FingerLaw.calibrated(2.5, weight=BOTTLE_WEIGHT)
    counts = law.command(BOTTLE_WEIGHT)
    with world_module.World() as world:
        scene = Scene(world, visuals=False)
        control = ArmControl(
            scene, (275.0, 450.0, 275.0), 2.75, law.f_min, counts_to_position(counts, law.f_min)
        )
        scene.robot.reset(scene.q_home, [HOLD_POSITION])
        static_hold(scene, control, 0.2, counts)
        start = scene.bottle_pose()[0] - scene.robot.kinematics()[0]
        static_hold(scene, control, seconds, counts)
        end = scene.bottle_pose()[0] - scene.robot.kinematics()[0]
    return {"seconds": seconds, "hold_counts": counts, "slip_m": float(np.linalg.norm(end - start))}


#: Run in a fresh process: three episodes after a warm-up, and their CPU time in seconds on the last line.
_CPU_PROBE = """
import handover_tutorial, time
from handover_tutorial.sim.episode import run_episode
run_episode(speed=0.5, seed=99)
start = time.process_time()
for speed in (0.2, 0.5, 0.8):
    run_episode(speed=speed, seed=0)
print(handover_tutorial.arithmetic.STATUS)
print(time.process_time() - start)
"""


def arithmetic_cost(rounds: int = 5) -> dict:
    """CPU seconds of :data:`_CPU_PROBE` with the pinned arithmetic and with the CPU's own, alternately."""
    base = dict(os.environ)
    if arithmetic.STATUS == "pinned":  # this process pinned them: let each child decide afresh
        base.pop("OPENBLAS_CORETYPE", None)
        base.pop("NPY_DISABLE_CPU_FEATURES", None)
    base.pop(arithmetic.OPT_OUT, None)
    kinds = {"pinned": base, "native": {**base, arithmetic.OPT_OUT: "1"}}
    seconds = {kind: [] for kind in kinds}
    status = {}
    for _ in range(rounds):
        for kind, env in kinds.items():
            out = subprocess.run([sys.executable, "-c", _CPU_PROBE], env=env, capture_output=True, text=True,
                                 check=True).stdout.split("\n")
            status[kind] = out[-3]
            seconds[kind].append(float(out[-2]))
    pinned, native = (min(seconds[k]) for k in kinds)
    return {"cpu_s": seconds, "status": status, "least_pinned_s": pinned, "least_native_s": native,
            "pinned_over_native": pinned / native}


def main() -> dict:
    no_options(__doc__)
    run_episode(speed=0.5, seed=99)  # warm-up: the joined robot URDF and the home posture are made once
    rows = []
    with _PhysicsClock(world_module.p) as clock:
        for speed in SPEEDS:
            for seed in SEEDS:
                wall0, cpu0, phys_wall0, phys_cpu0 = (
                    time.perf_counter(),
                    time.process_time(),
                    clock.wall,
                    clock.cpu,
                )
                ep = run_episode(speed=speed, seed=seed)
                rows.append(
                    {
                        "speed": speed,
                        "seed": seed,
                        "outcome": ep.outcome,
                        "simulated_s": float(ep.duration + ep.extra["settle_time"]),
                        "wall_s": time.perf_counter() - wall0,
                        "cpu_s": time.process_time() - cpu0,
                        "physics_wall_s": clock.wall - phys_wall0,
                        "physics_cpu_s": clock.cpu - phys_cpu0,
                    }
                )
        physics_steps = clock.calls * world_module.SUBSTEPS
    sim = sum(r["simulated_s"] for r in rows)
    wall = sum(r["wall_s"] for r in rows)
    cpu = sum(r["cpu_s"] for r in rows)
    phys_wall = sum(r["physics_wall_s"] for r in rows)
    phys_cpu = sum(r["physics_cpu_s"] for r in rows)
    hold = static_hold_slip()
    cost = arithmetic_cost()
    figures = {
        "real_time_factor": sim / wall,
        "wall_over_physics": wall / phys_wall,
        "real_time_factor_cpu": sim / cpu,
        "cpu_over_physics_cpu": cpu / phys_cpu,
        "mean_episode_wall_s": wall / len(rows),
        "max_episode_wall_s": max(r["wall_s"] for r in rows),
        "physics_rate_hz": world_module.SUBSTEPS / world_module.TIME_STEP,
        "control_rate_hz": 1.0 / world_module.TIME_STEP,
        "episodes": len(rows),
        "physics_steps": physics_steps,
        "simulated_s": sim,
        "outcomes": {
            o: sum(r["outcome"] == o for r in rows) for o in ("success", "drop", "no_release", "unstable")
        },
        "static_hold": hold,
        "arithmetic_cost": cost,
        "per_episode": rows,
        "blas_threads": os.environ["OPENBLAS_NUM_THREADS"],
        "load_average": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    print(
        f"{len(rows)} episodes (s = {SPEEDS[0]}..{SPEEDS[-1]} m/s, seeds {SEEDS}), "
        f"physics {figures['physics_rate_hz']:.0f} Hz, control {figures['control_rate_hz']:.0f} Hz"
    )
    print(
        f"  real-time factor       {figures['real_time_factor']:6.1f} x   (CPU time: "
        f"{figures['real_time_factor_cpu']:.1f} x; target >= 10)"
    )
    print(
        f"  wall / physics         {figures['wall_over_physics']:6.2f}     (CPU time: "
        f"{figures['cpu_over_physics_cpu']:.2f}; target <= 2)"
    )
    print(
        f"  mean episode wall time {figures['mean_episode_wall_s']:6.3f} s   "
        f"(max {figures['max_episode_wall_s']:.3f} s; {sim / len(rows):.2f} s simulated on average)"
    )
    print(f"  outcomes {figures['outcomes']}")
    print(
        f"  static hold {hold['seconds']:g} s at {hold['hold_counts']:.0f} counts: bottle slid "
        f"{hold['slip_m'] * 1000:.3f} mm in the hand"
    )
    print(
        f"  arithmetic: three episodes take {cost['least_pinned_s']:.2f} s of CPU pinned "
        f"({cost['status']['pinned']}), {cost['least_native_s']:.2f} s with the CPU's own code "
        f"({cost['status']['native']}): ratio {cost['pinned_over_native']:.2f} (least of "
        f"{len(cost['cpu_s']['pinned'])} fresh processes each)"
    )
    write_results("episode", figures)
    return figures


if __name__ == "__main__":
    main()
