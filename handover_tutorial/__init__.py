"""handover_tutorial: learning dynamic robot-to-human object handover from human feedback, in PyBullet.

A teaching rebuild of Kupcsik, Hsu and Lee, "Learning Dynamic Robot-to-Human Object Handover from Human
Feedback" (ISRR 2015). Parts:

- :mod:`handover_tutorial.sim`: the simulated handover (PyBullet), one episode at a time;
- :mod:`handover_tutorial.feedback`: feedback records, the simulated rater, the feedback log, the rating widget;
- :mod:`handover_tutorial.learn`: GP latent reward, the contextual policy, C-REPS, the learning loop (arrays only);
- :mod:`handover_tutorial.experiment`: the paper's experiment, wiring the three together.
"""

# First, before anything imports numpy: the same arithmetic on every x86-64 CPU (see the module).
from handover_tutorial import arithmetic  # noqa: F401, I001

__version__ = "0.1.0"

#: True when the test runner asks for short settings (``HANDOVER_TUTORIAL_TEST=1``). Notebooks use it as
#: ``n_updates = 10 if not TEST_MODE else 2`` so that every chapter executes quickly under test.
TEST_MODE = arithmetic.env_flag("HANDOVER_TUTORIAL_TEST")


def require_version(minimum: str) -> None:
    """Raise RuntimeError if the installed package is older than ``minimum`` ("major.minor[.patch]").

    Each chapter's first cell calls it: a chapter is written against a version of the package, and an older
    install would not match its text. Versions compare as numbers, part by part ("0.10" is newer than "0.9").
    """

    def parts(version: str) -> tuple[int, ...]:
        try:
            return tuple(int(part) for part in version.split("."))
        except (AttributeError, ValueError):
            raise ValueError(f"version {version!r} must be numbers separated by dots, such as '0.1'") from None

    if parts(__version__) < parts(minimum):
        raise RuntimeError(
            f"this chapter needs handover_tutorial >= {minimum}, but {__version__} is installed; run "
            "`pip install -e .` in the repository (or `make`)"
        )


__all__ = ["TEST_MODE", "__version__", "require_version"]
