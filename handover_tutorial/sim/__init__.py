"""Part I: the simulated robot-to-human handover in PyBullet.

``run_episode`` (chapter 4) is imported on first use, so that ``import handover_tutorial.sim`` does not load
PyBullet.
"""


def __getattr__(name):
    if name == "run_episode":
        from .episode import run_episode

        return run_episode
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["run_episode"]
