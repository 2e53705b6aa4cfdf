"""Shared helpers for the exercise checks of every chapter.

A check looks the student's function up (passed in directly, or by name from the notebook's namespace),
calls it with inputs of its own (random but seeded, so a student cannot tune to the notebook's numbers),
compares the answer to the package's implementation or to PyBullet's (or, for random draws, tests their
distribution) and raises :class:`AssertionError` with a message a
student can act on. These helpers do the looking up, the seeding, the calling and the comparing, so that
each chapter's checks (``chNN.py``) read as "what is compared to what".
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

#: The seed every check starts from unless it is told otherwise: fixed, so a failing check fails the same way
#: on every run and the message can be reproduced.
CHECK_SEED = 20150


def check_rng(seed: int | None = None, offset: int = 0) -> np.random.Generator:
    """A numpy Generator for a check's own inputs.

    seed: the base seed (default :data:`CHECK_SEED`); offset: added to it so that different checks (or the
    several cases of one check) draw different inputs. The same (seed, offset) gives the same inputs.
    """
    base = CHECK_SEED if seed is None else seed
    if not isinstance(base, int | np.integer) or isinstance(base, bool) or base < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    if not isinstance(offset, int | np.integer) or isinstance(offset, bool) or offset < 0:
        raise ValueError(f"offset must be a non-negative integer, got {offset!r}")
    return np.random.default_rng([int(base), int(offset)])


def _caller_namespace() -> Mapping[str, Any]:
    """The globals of the notebook (or module) that called the check: two frames above the lookup."""
    frame = inspect.currentframe()
    try:
        # Skip this helper, lookup() and the chNN.check_xxx that called lookup().
        for _ in range(3):
            if frame is None or frame.f_back is None:
                break
            frame = frame.f_back
        return frame.f_globals if frame is not None else {}
    finally:
        del frame


def lookup(namespace_or_function: Callable | Mapping[str, Any] | None, name: str) -> Callable:
    """The student's function ``name``.

    namespace_or_function: the function itself; or a mapping to look ``name`` up in (``globals()`` of the
    notebook); or None, in which case the caller's caller's globals are searched (the notebook that called the
    check). Raises AssertionError (a grading failure, not a crash) when the function is missing or not
    callable.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if callable(namespace_or_function) and not isinstance(namespace_or_function, Mapping):
        return namespace_or_function
    if namespace_or_function is None:
        namespace = _caller_namespace()
    elif isinstance(namespace_or_function, Mapping):
        namespace = namespace_or_function
    else:
        raise ValueError(
            f"expected a function, a namespace mapping or None, got {type(namespace_or_function).__name__}"
        )
    if name not in namespace:
        raise AssertionError(
            f"No function named `{name}` was found. Define `def {name}(...)` in the exercise cell and run it "
            "before this check."
        )
    function = namespace[name]
    if not callable(function):
        raise AssertionError(f"`{name}` exists but is a {type(function).__name__}, not a function.")
    return function


@contextmanager
def in_place_of(student: Callable, name: str, replacement: Callable) -> Iterator[None]:
    """While the block runs, the function ``name`` that ``student`` calls by name from its notebook is
    ``replacement`` (the package's answer to an earlier exercise), so that one mistake in that exercise does not
    cost the points of this one too. Nothing changes when the student's globals hold no ``name``."""
    namespace = getattr(student, "__globals__", None)
    if not isinstance(namespace, dict) or name not in namespace:
        yield
        return
    own = namespace[name]
    namespace[name] = replacement
    try:
        yield
    finally:
        namespace[name] = own


def call_student(function: Callable, *args: Any, what: str | None = None, **kwargs: Any) -> Any:
    """Call the student's function; turn NotImplementedError and crashes into a readable AssertionError.

    Array arguments are copied first (also inside tuples and lists) so that a function that modifies its inputs
    cannot spoil the reference computation that follows. Warnings the function raises (numpy's "divide by
    zero encountered in log", say) are printed on stdout as a note: on stderr they would make nbgrader give the
    graded cell zero points, whatever the checks found.
    """
    label = what or getattr(function, "__name__", "your function")
    args = tuple(_copied(a) for a in args)
    kwargs = {k: _copied(v) for k, v in kwargs.items()}
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            result = function(*args, **kwargs)
        for message in dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught):
            print(f"note: {label} warned: {message}")
        return result
    except NotImplementedError as error:
        inner = _innermost_function(error)
        if inner is not None and inner != getattr(function, "__name__", None):
            raise AssertionError(f"{label} could not run: `{inner}`, which it calls, is not implemented yet (it "
                                 f"raised NotImplementedError). Finish `{inner}` first.") from error
        raise AssertionError(f"{label} is not implemented yet (it raised NotImplementedError).") from error
    except AssertionError:
        raise
    except Exception as error:  # noqa: BLE001 - any crash of student code is a failed check, with its reason
        raise AssertionError(f"{label} raised {type(error).__name__}: {error}") from error


def _copied(value: Any) -> Any:
    """``value`` with every numpy array in it copied (arrays inside tuples and lists too)."""
    if isinstance(value, np.ndarray):
        return np.array(value, copy=True)
    if isinstance(value, tuple | list):
        return type(value)(_copied(v) for v in value)
    return value


def _innermost_function(error: BaseException) -> str | None:
    """The name of the function in which ``error`` was raised (the last frame of its traceback), or None."""
    tb = error.__traceback__
    if tb is None:
        return None
    while tb.tb_next is not None:
        tb = tb.tb_next
    name = tb.tb_frame.f_code.co_name
    return None if name.startswith("<") else name


def _describe(value: np.ndarray) -> str:
    with np.printoptions(precision=6, suppress=False, threshold=20, edgeitems=3):
        return np.array2string(value)


def assert_close(
    actual: Any, expected: Any, rtol: float = 1e-6, atol: float = 1e-9, what: str = "the result"
) -> None:
    """Assert that ``actual`` matches ``expected`` elementwise within |a − e| ≤ atol + rtol |e|.

    actual, expected: scalars or arrays (the shapes must agree exactly; a (3,) is not a (3, 1));
    what: how the message names the quantity ("the impedance wrench F in N"). Raises AssertionError naming the
    worst entry, its value and the expected one; ValueError for negative tolerances.
    """
    if not (rtol >= 0 and atol >= 0):
        raise ValueError(f"rtol and atol must be >= 0, got rtol={rtol!r}, atol={atol!r}")
    if actual is None:
        raise AssertionError(f"{what}: your function returned None (did you forget `return`?)")
    try:
        a = np.asarray(actual, dtype=float)
    except (TypeError, ValueError) as error:
        kind = type(actual).__name__
        raise AssertionError(f"{what}: could not read {kind} as numbers ({error})") from error
    e = np.asarray(expected, dtype=float)
    if a.shape != e.shape:
        raise AssertionError(f"{what}: expected shape {e.shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)) and not np.array_equal(np.isfinite(a), np.isfinite(e)):
        raise AssertionError(f"{what}: contains NaN or inf where the answer is finite: {_describe(a)}")
    error = np.abs(a - e)
    bound = atol + rtol * np.abs(e)
    bad = ~(error <= bound) & np.isfinite(e)
    if np.any(bad):
        excess = np.where(bad, error - bound, -np.inf)
        worst = np.unravel_index(int(np.argmax(excess)), a.shape) if a.ndim else ()
        where = f" at index {tuple(int(i) for i in worst)}" if a.ndim else ""
        raise AssertionError(
            f"{what}{where}: got {float(a[worst]):.8g}, expected {float(e[worst]):.8g} "
            f"(|difference| {float(error[worst]):.3g} > tolerance {float(bound[worst]):.3g}; "
            f"{int(bad.sum())} of {a.size} entries off)"
        )


def assert_shape(actual: Any, shape: tuple[int, ...], what: str = "the result") -> np.ndarray:
    """Assert that ``actual`` reads as a float array of exactly ``shape``; return it as that array."""
    if actual is None:
        raise AssertionError(f"{what}: your function returned None (did you forget `return`?)")
    try:
        a = np.asarray(actual, dtype=float)
    except (TypeError, ValueError) as error:
        kind = type(actual).__name__
        raise AssertionError(f"{what}: expected an array of shape {tuple(shape)}; could not read the {kind} "
                             f"{actual!r:.80} as one ({error})") from error
    if a.shape != tuple(shape):
        raise AssertionError(f"{what}: expected shape {tuple(shape)}, got shape {a.shape}")
    return a


def unpack(result: Any, n: int, what: str = "your function") -> tuple:
    """Assert that a function returned a tuple (or list, or 1-D array) of exactly ``n`` values and return it as
    a tuple."""
    if isinstance(result, np.ndarray) and result.ndim == 1:
        result = tuple(result)
    if not isinstance(result, tuple | list) or len(result) != n:
        got = f"a {type(result).__name__}"
        if isinstance(result, tuple | list):
            got += f" of length {len(result)}"
        raise AssertionError(f"{what} should return {n} values, got {got}")
    return tuple(result)


def passed(message: str) -> None:
    """Print the line a student sees when a check passes (stdout: nbgrader zeroes cells that write stderr)."""
    print(f"OK: {message}")
