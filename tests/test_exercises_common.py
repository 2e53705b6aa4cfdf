"""The shared helpers of the exercise checks: looking functions up, seeding, comparing, reporting."""

import numpy as np
import pytest

from handover_tutorial.exercises import common


def square(x):
    return x * x


def _check_square(student=None):
    """A check written the way chapter checks are: look up, call, compare."""
    function = common.lookup(student, "square")
    common.assert_close(common.call_student(function, 3.0), 9.0, what="square(3)")


def test_lookup_takes_the_function_itself():
    assert common.lookup(square, "anything") is square


def test_lookup_by_name_in_a_namespace():
    assert common.lookup({"square": square}, "square") is square


def test_lookup_from_the_calling_namespace():
    # None means "the globals of whoever called the check": here, this test module.
    _check_square()


def test_lookup_of_a_missing_function_is_a_failed_check():
    with pytest.raises(AssertionError, match="No function named `cube`"):
        common.lookup({}, "cube")
    with pytest.raises(AssertionError, match="not a function"):
        common.lookup({"cube": 3}, "cube")


def test_lookup_rejects_bad_arguments():
    with pytest.raises(ValueError, match="non-empty string"):
        common.lookup(square, "")
    with pytest.raises(ValueError, match="expected a function"):
        common.lookup(42, "square")


def test_check_rng_is_seeded_and_offsets_differ():
    a = common.check_rng(3, 1).normal(size=5)
    b = common.check_rng(3, 1).normal(size=5)
    c = common.check_rng(3, 2).normal(size=5)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    np.testing.assert_array_equal(common.check_rng().normal(size=3), common.check_rng(common.CHECK_SEED).normal(size=3))


@pytest.mark.parametrize("seed, offset", [(-1, 0), (1.5, 0), (True, 0), (0, -2)])
def test_check_rng_rejects_bad_seeds(seed, offset):
    with pytest.raises(ValueError, match="non-negative integer"):
        common.check_rng(seed, offset)


def test_assert_close_passes_within_tolerance():
    common.assert_close([1.0, 2.0 + 1e-9], [1.0, 2.0], rtol=1e-6)


def test_assert_close_names_the_worst_entry():
    with pytest.raises(AssertionError, match=r"the wrench at index \(1,\): got 2\.5, expected 2"):
        common.assert_close([1.0, 2.5, 3.0], [1.0, 2.0, 3.1], rtol=1e-3, what="the wrench")


def test_assert_close_checks_shapes_none_and_nan():
    with pytest.raises(AssertionError, match=r"expected shape \(3,\), got shape \(3, 1\)"):
        common.assert_close(np.zeros((3, 1)), np.zeros(3))
    with pytest.raises(AssertionError, match="returned None"):
        common.assert_close(None, 1.0)
    with pytest.raises(AssertionError, match="NaN or inf"):
        common.assert_close([np.nan, 1.0], [0.0, 1.0])
    with pytest.raises(ValueError, match="rtol and atol"):
        common.assert_close(1.0, 1.0, rtol=-1)


def test_call_student_turns_crashes_into_failed_checks():
    def unfinished(x):
        raise NotImplementedError

    def broken(x):
        return x[10]

    with pytest.raises(AssertionError, match="not implemented yet"):
        common.call_student(unfinished, 1)
    with pytest.raises(AssertionError, match="raised IndexError"):
        common.call_student(broken, np.zeros(2))


def test_an_unfinished_earlier_exercise_is_named():
    """Chapter 6's newton_step calls the student's probit_grad_hess: if that one is unfinished, say so."""

    def probit_grad_hess(f):
        raise NotImplementedError

    def newton_step(f):
        return probit_grad_hess(f)

    with pytest.raises(AssertionError, match=r"newton_step could not run: `probit_grad_hess`, which it calls, "
                                             r"is not implemented yet .* Finish `probit_grad_hess` first"):
        common.call_student(newton_step, 1.0)


def test_call_student_protects_the_inputs():
    data = np.ones(3)

    def vandal(x):
        x[:] = 0
        return x.sum()

    assert common.call_student(vandal, data) == 0
    np.testing.assert_array_equal(data, np.ones(3))


def test_call_student_protects_arrays_inside_tuples():
    ratings = (np.array([0, 1]), np.array([7.0, 3.0]))

    def vandal(pair):
        pair[1][:] = 0
        return pair[1].sum()

    assert common.call_student(vandal, ratings) == 0
    np.testing.assert_array_equal(ratings[1], [7.0, 3.0])


def test_call_student_prints_warnings_on_stdout(capsys):
    # nbgrader gives a graded cell that writes to stderr zero points, whatever its checks found.
    def warns(x):
        return np.log(x)

    assert common.call_student(warns, np.zeros(2), what="log_of")[0] == -np.inf
    out, err = capsys.readouterr()
    assert err == "" and out == "note: log_of warned: RuntimeWarning: divide by zero encountered in log\n"


def test_unpack_and_shape():
    assert common.unpack((1, 2), 2) == (1, 2)
    assert common.unpack(np.array([1.0, 2.0]), 2) == (1.0, 2.0)
    with pytest.raises(AssertionError, match=r"expected an array of shape \(3,\)"):
        common.assert_shape((1.0, np.zeros(2)), (3,))
    with pytest.raises(AssertionError, match="should return 2 values, got a tuple of length 3"):
        common.unpack((1, 2, 3), 2)
    with pytest.raises(AssertionError, match="got a float"):
        common.unpack(1.0, 2)
    with pytest.raises(AssertionError, match=r"expected shape \(2, 2\)"):
        common.assert_shape(np.zeros(4), (2, 2))


def test_passed_prints_to_stdout(capsys):
    common.passed("well done")
    out, err = capsys.readouterr()
    assert out == "OK: well done\n" and err == ""


# --- nothing a check does reaches stderr, where nbgrader would zero the graded cell --------------------------


@common.check
def _decorated_check_square(student=None):
    function = common.lookup(student, "square")
    common.assert_close(common.call_student(function, 3.0), 9.0, what="square(3)")
    common.passed("square squares")


def test_a_decorated_check_still_finds_the_function_in_the_callers_namespace(capsys):
    _decorated_check_square()
    assert "OK: square squares" in capsys.readouterr().out


def test_comparing_inf_with_inf_inside_a_check_writes_nothing_on_stderr(capsys):
    @common.check
    def compare():
        common.assert_close(np.array([np.inf, 1.0]), np.array([np.inf, 1.0]))

    compare()
    assert capsys.readouterr().err == ""


def test_what_a_students_function_prints_on_stderr_goes_to_stdout(capsys):
    import sys

    def noisy(x):
        print("debugging", x, file=sys.stderr)
        return x * x

    @common.check
    def run():
        return common.call_student(noisy, 2.0)

    assert run() == 4.0
    out, err = capsys.readouterr()
    assert "debugging 2.0" in out and err == ""


def test_a_students_numpy_warnings_are_still_noted_inside_a_check(capsys):
    def logs(x):
        return np.log(np.asarray(x))

    common.check(lambda: common.call_student(logs, 0.0, what="logs"))()
    out, err = capsys.readouterr()
    assert "note: logs warned: RuntimeWarning: divide by zero" in out and err == ""


def test_a_complex_answer_is_read_as_real_only_when_its_imaginary_part_is_rounding(capsys):
    value = common.as_floats(np.array([2.0 + 1e-9j, 1.0]), "D")
    assert value.dtype == float and value.tolist() == [2.0, 1.0]
    assert "D is complex" in capsys.readouterr().out
    with pytest.raises(AssertionError, match="D: is complex, with imaginary parts up to 0.5"):
        common.as_floats(np.array([2.0 + 0.5j]), "D")
    with pytest.raises(AssertionError, match="is complex"):
        common.assert_close(np.array([1.0 + 0.1j]), np.array([1.0]), what="x")


# --- an answer that calls the package's own function is refused ----------------------------------------------


def _reference(x):
    return x * x


def test_the_package_answer_is_found_however_a_one_line_answer_reaches_it():
    import functools

    answers = (np.linalg.norm,)
    from numpy.linalg import norm as renamed

    def by_attribute(x):
        return np.linalg.norm(x)

    def by_renamed_global(x):
        return renamed(x)

    def by_local_import(x):
        from numpy.linalg import norm

        return norm(x)

    def helper(x):
        return np.linalg.norm(x)

    def through_a_helper(x):
        return helper(x)

    def nested(x):
        return (lambda y: np.linalg.norm(y))(x)

    for function in (np.linalg.norm, functools.partial(np.linalg.norm, ord=2), by_attribute, by_renamed_global,
                     by_local_import, nested):
        assert common.package_answer_used(function, answers) == "numpy.linalg.norm", function
    # A helper found through the globals of its notebook: here, this module, where `helper` is not defined.
    globals()["helper"] = helper
    try:
        assert common.package_answer_used(through_a_helper, answers) == "numpy.linalg.norm"
    finally:
        del globals()["helper"]


def test_an_answer_of_ones_own_is_not_refused():
    def own(x):
        return float(np.sqrt(np.sum(np.asarray(x) ** 2)))

    assert common.package_answer_used(own, (np.linalg.norm,)) is None
    assert common.package_answer_used(own, ()) is None
    assert common.lookup(own, "norm", (np.linalg.norm,)) is own
    with pytest.raises(AssertionError, match=r"`norm` is or calls the package's own `numpy.linalg.norm`"):
        common.lookup(np.linalg.norm, "norm", (np.linalg.norm,))


def test_a_function_of_another_library_spelled_like_the_answer_is_not_refused():
    # scipy.signal.resample is not the package's metrics.resample; `from scipy.signal import resample` neither.
    import scipy.signal

    from handover_tutorial.sim import metrics

    def by_scipy(time, values):
        return scipy.signal.resample(values, 10)

    def imported_from_scipy(time, values):
        from scipy.signal import resample

        return resample(values, 10)

    def by_the_package(time, values):
        return metrics.resample(time, values)

    answers = (metrics.resample,)
    assert common.package_answer_used(by_scipy, answers) is None
    assert common.package_answer_used(imported_from_scipy, answers) is None
    assert common.package_answer_used(by_the_package, answers) == "sim.metrics.resample"


def _in_a_notebook(source: str) -> dict:
    """Run ``source`` as a notebook cell would: in a fresh namespace of its own, which is its functions'
    globals."""
    namespace = {"__name__": "__main__"}
    exec(source, namespace)  # noqa: S102 - the test's own code
    return namespace


def test_a_students_own_method_spelled_like_the_answer_is_not_refused():
    from handover_tutorial.exercises import ch03

    cell = _in_a_notebook(
        "import numpy as np\n"
        "from handover_tutorial.sim import grip\n"
        "class Law:\n"
        "    def __init__(self, slope, f_min):\n"
        "        self.slope, self.f_min = slope, f_min\n"
        "    def finger_position(self, load):\n"
        "        return np.clip(self.f_min + self.slope * np.asarray(load, dtype=float), grip.F_OPEN, grip.F_CLOSED)\n"
        "def finger_position(load, slope, f_min):\n"
        "    law = Law(slope, f_min)\n"
        "    return law.finger_position(load)\n"
    )
    ch03.check_finger_position(cell["finger_position"])


@pytest.mark.parametrize("body", [
    "def finger_position(load, slope, f_min, _impl=grip.finger_position):\n    return _impl(load, slope, f_min)\n",
    "IMPL = {'law': grip.finger_position}\n"
    "def finger_position(load, slope, f_min):\n    return IMPL['law'](load, slope, f_min)\n",
    "finger_position = np.vectorize(grip.finger_position)\n",
    "class Law:\n    law = staticmethod(grip.finger_position)\n"
    "def finger_position(load, slope, f_min):\n    return Law.law(load, slope, f_min)\n",
    "class Law:\n    def __call__(self, load, slope, f_min):\n        return grip.finger_position(load, slope, f_min)\n"
    "finger_position = Law()\n",
    "import handover_tutorial\n"
    "def finger_position(load, slope, f_min):\n"
    "    return handover_tutorial.sim.grip.finger_position(load, slope, f_min)\n",
    "def finger_position(load, slope, f_min):\n"
    "    import handover_tutorial.sim.grip as g\n    return g.finger_position(load, slope, f_min)\n",
], ids=["default argument", "dict", "np.vectorize", "staticmethod", "callable object", "full path", "local import"])
def test_plain_ways_to_call_the_packages_answer_are_refused(body):
    from handover_tutorial.exercises import ch03

    cell = _in_a_notebook("import numpy as np\nfrom handover_tutorial.sim import grip\n" + body)
    with pytest.raises(AssertionError, match="calls the package's own `sim.grip.finger_position`"):
        ch03.check_finger_position(cell["finger_position"])


def test_the_policys_own_sampler_called_through_its_class_is_refused():
    from handover_tutorial.exercises import ch08

    cell = _in_a_notebook(
        "from handover_tutorial.learn.policy import LinearGaussianPolicy\n"
        "def artificial_samples(policy, observed_contexts, n, rng):\n"
        "    contexts = observed_contexts[rng.integers(len(observed_contexts), size=n)]\n"
        "    return contexts, LinearGaussianPolicy.sample(policy, contexts, rng)\n"
    )
    with pytest.raises(AssertionError, match="learn.policy.LinearGaussianPolicy.sample"):
        ch08.check_artificial_samples(cell["artificial_samples"])


def test_a_check_tells_each_note_once(capsys):
    def logs(x):
        return np.log(np.asarray(x))

    @common.check
    def many_calls():
        for _ in range(30):
            common.call_student(logs, 0.0, what="logs")

    many_calls()
    many_calls()  # another check: told again
    out = capsys.readouterr().out
    assert out.count("note: logs warned: RuntimeWarning: divide by zero") == 2
