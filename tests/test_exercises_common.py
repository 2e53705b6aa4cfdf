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
