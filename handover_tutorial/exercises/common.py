"""Shared helpers for the exercise checks of every chapter.

A check looks the student's function up (passed in directly, or by name from the notebook's namespace),
calls it with inputs of its own (random but seeded, so a student cannot tune to the notebook's numbers),
compares the answer to the package's implementation or to PyBullet's (or, for random draws, tests their
distribution) and raises :class:`AssertionError` with a message a
student can act on. These helpers do the looking up, the seeding, the calling and the comparing, so that
each chapter's checks (``chNN.py``) read as "what is compared to what".
"""

from __future__ import annotations

import contextlib
import contextvars
import dis
import functools
import inspect
import sys
import types
import warnings
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from typing import Any

import numpy as np

#: The seed every check starts from unless it is told otherwise: fixed, so a failing check fails the same way
#: on every run and the message can be reproduced.
CHECK_SEED = 20150

#: An answer's imaginary parts up to this share of its largest entry are rounding: ``scipy.linalg.sqrtm`` of a
#: real matrix with positive eigenvalues can return a complex matrix whose imaginary parts are about 1e-7 of it.
IMAGINARY_ROUNDING = 1e-6

#: The notes printed so far by the check that is running (each is printed once per check), or None outside one.
_NOTES: contextvars.ContextVar[set | None] = contextvars.ContextVar("notes", default=None)


def note(text: str) -> None:
    """Print ``note: text`` on stdout, once per check: a check that calls the student's function 30 times
    tells a warning once."""
    printed = _NOTES.get()
    if printed is not None:
        if text in printed:
            return
        printed.add(text)
    print(f"note: {text}")


def check(function: Callable) -> Callable:
    """Decorate a chapter's check so that nothing it does reaches stderr, where nbgrader would give the graded
    cell zero points whatever the check found.

    Warnings raised while it runs are printed on stdout as notes (the student's own, from :func:`call_student`,
    name the student's function), and what is printed on ``sys.stderr`` goes to stdout. numpy's floating-point
    warnings of the check's own arithmetic are not shown: comparing an answer of inf with an expected inf
    computes inf − inf, which is no fault of the answer.
    """

    @functools.wraps(function)
    def checked(*args: Any, **kwargs: Any) -> Any:
        token = _NOTES.set(set()) if _NOTES.get() is None else None
        try:
            with (warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"),
                  contextlib.redirect_stderr(sys.stdout)):
                warnings.simplefilter("always")
                try:
                    return function(*args, **kwargs)
                finally:
                    for message in dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught):
                        note(f"while checking, {message}")
        finally:
            if token is not None:
                _NOTES.reset(token)

    return checked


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
    """The globals of the notebook (or module) that called the check: the first frame up the stack that is not
    in this package's checks (this helper, lookup(), the chNN.check_xxx and its :func:`check` wrapper)."""
    frame = inspect.currentframe()
    try:
        while frame is not None and str(frame.f_globals.get("__name__", "")).startswith(__package__ + "."):
            frame = frame.f_back
        return frame.f_globals if frame is not None else {}
    finally:
        del frame


def lookup(namespace_or_function: Callable | Mapping[str, Any] | None, name: str,
           answers: tuple[Callable, ...] = ()) -> Callable:
    """The student's function ``name``.

    namespace_or_function: the function itself; or a mapping to look ``name`` up in (``globals()`` of the
    notebook); or None, in which case the globals of the notebook that called the check are searched (the
    first frame up the stack outside these checks). answers: the package's functions that answer the exercise
    (the one the check compares with, and any other that does the whole job); a student's function that is one
    of them, or calls one, is refused (:func:`package_answer_used`). Raises AssertionError (a grading failure,
    not a crash) when the function is missing, not callable or one of ``answers``.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name must be a non-empty string, got {name!r}")
    if callable(namespace_or_function) and not isinstance(namespace_or_function, Mapping):
        function = namespace_or_function
    else:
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
    used = package_answer_used(function, answers)
    if used is not None:
        raise AssertionError(
            f"`{name}` is or calls the package's own `{used}`, which does the whole of this exercise: the "
            f"exercise is to write `{name}` yourself (numpy, scipy and what the exercise's text names are yours "
            "to use)."
        )
    return function


def _code_objects(code: types.CodeType) -> Iterator[types.CodeType]:
    yield code
    for constant in code.co_consts:
        if isinstance(constant, types.CodeType):
            yield from _code_objects(constant)


_UNKNOWN = object()


def _raw(value: Any) -> Any:
    """A function behind a staticmethod, classmethod or bound method; else the value itself."""
    return getattr(value, "__func__", value)


def _attribute(owner: Any, name: str) -> Any:
    # Without running a property's code: the checks only look.
    if owner is _UNKNOWN:
        return _UNKNOWN
    try:
        return _raw(inspect.getattr_static(owner, name))
    except AttributeError:
        return _UNKNOWN


def _read_from(instructions: list, k: int, namespace: dict, closure: dict, imported: list) -> Any:
    """The object that the attribute load ``instructions[k]`` reads from, where the code says it plainly: a
    global or closure variable, followed by attribute loads (``handover_tutorial.sim.grip``); a local variable
    counts when the same code imports a module that holds the attribute (``import … as g`` inside the function).
    _UNKNOWN otherwise."""
    j, chain = k - 1, []
    while j >= 0 and instructions[j].opname in ("LOAD_ATTR", "LOAD_METHOD"):
        chain.append(str(instructions[j].argval))
        j -= 1
    if j < 0:
        return _UNKNOWN
    base = instructions[j]
    if base.opname in ("LOAD_GLOBAL", "LOAD_NAME"):
        owner = namespace.get(base.argval, _UNKNOWN)
    elif base.opname in ("LOAD_DEREF", "LOAD_CLASSDEREF"):
        owner = closure.get(base.argval, _UNKNOWN)
    elif base.opname == "LOAD_FAST" and not chain:
        name = str(instructions[k].argval)
        return next((m for m in imported if _attribute(m, name) is not _UNKNOWN), _UNKNOWN)
    else:
        return _UNKNOWN
    for name in reversed(chain):
        owner = _attribute(owner, name)
    return owner


def package_answer_used(function: Callable, answers: tuple[Callable, ...]) -> str | None:
    """The name (``module.function``) of the package function among ``answers`` that ``function`` is or calls,
    or None.

    It is found when ``function`` is one of them (``finger_position = grip.finger_position``), wraps one
    (``functools.partial``, a bound method, ``np.vectorize``, a default argument, a callable object), or its
    code, nested functions, lambdas and the helpers it calls from the same notebook included, reads one: as an
    attribute of a module or class it names (``grip.finger_position(...)``, ``LinearGaussianPolicy.sample``), as
    a global or closure variable that holds it (or a dict, list or tuple that holds it), or by importing it from
    its module. A name that is only spelled like an answer is not one: the student's own method
    ``law.finger_position`` and scipy's ``signal.resample`` are their own. A student who takes pains to hide
    the call (``getattr`` with a string, ``sys.modules``) can still get past this; it catches the plain call.
    """
    if not answers:
        return None

    def named(answer: Callable) -> str:
        module = str(getattr(answer, "__module__", "")).removeprefix("handover_tutorial.")
        return f"{module}.{getattr(answer, '__qualname__', getattr(answer, '__name__', '?'))}"

    def is_answer(value: Any) -> Callable | None:
        value = _raw(value)
        return next((a for a in answers if value is a), None)

    def held(value: Any) -> list:
        # What a global holds, one level down, when it is a plain container.
        if isinstance(value, dict):
            return list(value.values())
        if isinstance(value, list | tuple | set | frozenset):
            return list(value)
        return []

    seen: set[int] = set()
    stack: list[Any] = [function]
    while stack:
        candidate = stack.pop()
        if id(candidate) in seen:
            continue
        seen.add(id(candidate))
        found = is_answer(candidate)
        if found is not None:
            return named(found)
        if isinstance(candidate, types.ModuleType | type):
            continue
        code = getattr(candidate, "__code__", None)
        if not isinstance(code, types.CodeType):
            # A wrapper or a callable object: what it holds, and its class's __call__.
            stack.extend(v for v in (getattr(candidate, "func", None), getattr(candidate, "__func__", None),
                                     getattr(candidate, "__wrapped__", None), getattr(candidate, "pyfunc", None))
                         if v is not None)
            stack.extend(getattr(candidate, "args", None) or ())
            stack.extend((getattr(candidate, "keywords", None) or {}).values())
            call = inspect.getattr_static(type(candidate), "__call__", None)
            if isinstance(call, types.FunctionType):
                stack.append(call)
            continue
        namespace = getattr(candidate, "__globals__", None)
        if not isinstance(namespace, dict):
            namespace = {}
        stack.extend(getattr(candidate, "__defaults__", None) or ())
        stack.extend((getattr(candidate, "__kwdefaults__", None) or {}).values())
        closure = {}
        for name, cell in zip(code.co_freevars, getattr(candidate, "__closure__", None) or (), strict=False):
            try:
                closure[name] = cell.cell_contents
            except ValueError:  # an empty cell
                continue
            stack.append(closure[name])
        for inner in _code_objects(code):
            instructions = list(dis.get_instructions(inner))
            imported: list = []
            module_name = None
            for k, instruction in enumerate(instructions):
                op, argument = instruction.opname, instruction.argval
                if op == "IMPORT_NAME":
                    module_name = str(argument)
                    imported.append(sys.modules.get(module_name, _UNKNOWN))
                elif op == "IMPORT_FROM":
                    source = sys.modules.get(module_name, _UNKNOWN) if module_name else _UNKNOWN
                    value = _attribute(source, str(argument))
                    found = is_answer(value)
                    if found is not None:
                        return named(found)
                    imported.append(value)
                elif op in ("LOAD_ATTR", "LOAD_METHOD"):
                    owner = _read_from(instructions, k, namespace, closure, imported)
                    found = is_answer(_attribute(owner, str(argument)))
                    if found is not None:
                        return named(found)
                elif op in ("LOAD_GLOBAL", "LOAD_NAME"):
                    value = namespace.get(argument, _UNKNOWN)
                    found = is_answer(value) or next(filter(None, map(is_answer, held(value))), None)
                    if found is not None:
                        return named(found)
                    # A helper of the student's own (or a class of theirs), defined in the same notebook.
                    if isinstance(value, types.FunctionType) and value.__globals__ is namespace:
                        stack.append(value)
                    elif isinstance(value, type) and value.__module__ == namespace.get("__name__"):
                        stack.extend(v for v in vars(value).values() if isinstance(_raw(v), types.FunctionType))
    return None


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
    zero encountered in log", say) are printed on stdout as a note, and what it prints on ``sys.stderr`` goes
    to stdout: on stderr either would make nbgrader give the graded cell zero points, whatever the checks
    found.
    """
    label = what or getattr(function, "__name__", "your function")
    args = tuple(_copied(a) for a in args)
    kwargs = {k: _copied(v) for k, v in kwargs.items()}
    try:
        # numpy's default floating-point warnings, even inside a check (which silences its own); what the
        # function prints on sys.stderr goes to stdout.
        with (warnings.catch_warnings(record=True) as caught,
              np.errstate(divide="warn", over="warn", invalid="warn", under="ignore"),
              contextlib.redirect_stderr(sys.stdout)):
            warnings.simplefilter("always")
            result = function(*args, **kwargs)
        for message in dict.fromkeys(f"{w.category.__name__}: {w.message}" for w in caught):
            note(f"{label} warned: {message}")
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
        hint = ""
        if isinstance(error, ValueError) and "truth value of an array" in str(error):
            hint = (" The check passes numpy arrays: `if`, `and`, `or` and Python's min and max need one number, "
                    "where np.where, np.clip, np.minimum and np.maximum work elementwise.")
        text = str(error).rstrip()
        if hint and not text.endswith("."):
            text += "."
        raise AssertionError(f"{label} raised {type(error).__name__}: {text}{hint}") from error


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


def as_floats(value: Any, what: str = "the result") -> np.ndarray:
    """``value`` (a student's answer) as a float array.

    A complex answer whose imaginary parts are rounding (at most :data:`IMAGINARY_ROUNDING` of its largest
    entry, or of 1) is read as its real part, with a note on stdout; one with larger imaginary parts raises
    AssertionError naming ``what``. Values that are not numbers raise TypeError or ValueError, for the caller
    to word.
    """
    array = np.asarray(value)
    if np.iscomplexobj(array):
        # A complex NaN (nan + nan j, what arithmetic on a complex NaN gives) is read as NaN.
        imaginary_parts = np.where(np.isnan(array.real) & np.isnan(array.imag), 0.0, array.imag)
        imaginary = float(np.max(np.abs(imaginary_parts), initial=0.0))
        largest = float(np.max(np.abs(np.where(np.isfinite(array.real), array.real, 0.0)), initial=0.0))
        if not imaginary <= IMAGINARY_ROUNDING * max(largest, 1.0):
            raise AssertionError(f"{what}: is complex, with imaginary parts up to {imaginary:.3g}; the answer is "
                                 "real")
        note(f"{what} is complex, with imaginary parts of at most {imaginary:.1e} (rounding); the check reads its "
             "real part (np.real(...) drops them)")
        array = array.real
    return np.asarray(array, dtype=float)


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
        a = as_floats(actual, what)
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
        a = as_floats(actual, what)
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
