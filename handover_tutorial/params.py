"""The 7 controller parameters ω of the handover skill, in one place.

The paper (Sec. 3.2 and 4.1) tunes, in this order: one rotational stiffness for all three axes, the three
translational stiffnesses in the hand frame, the slope of the finger-position law, and the minimal and maximal
tracking distances of the trajectory generator. The policy, the GP and C-REPS work in the paper's units (the
numbers printed in the paper); the simulator converts to SI at its edge with :func:`to_si`.

The chapters on the handover (1-4), the experiment (8) and the rating session (9) use these tables; chapter 7
learns a toy problem and does without them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Parameter:
    name: str
    unit: str  # the paper's unit
    si_unit: str
    to_si: float  # multiply a value in the paper's unit by this to get SI
    initial_mean: float  # paper, Sec. 4.1
    initial_std: float  # paper, Sec. 4.1 (the square root of the diagonal of Σ)
    low: float  # safe bounds: policy samples are clipped to [low, high]
    high: float
    hard_low: float  # physically meaningful range accepted by the simulator (outside it: ValueError)
    hard_high: float
    hard_low_inclusive: bool
    description: str


PARAMETERS: tuple[Parameter, ...] = (
    Parameter("stiffness_rot", "Nm/rad", "Nm/rad", 1.0, 2.75, 0.5, 0.5, 5.0, 0.0, 50.0, False,
              "rotational stiffness of the impedance controller, the same for all three axes"),
    Parameter("stiffness_x", "N/m", "N/m", 1.0, 275.0, 50.0, 50.0, 500.0, 0.0, 5000.0, False,
              "translational stiffness along x of the hand frame (the direction the person comes from)"),
    Parameter("stiffness_y", "N/m", "N/m", 1.0, 450.0, 75.0, 100.0, 800.0, 0.0, 5000.0, False,
              "translational stiffness along y of the hand frame (the axis that carries the weight)"),
    Parameter("stiffness_z", "N/m", "N/m", 1.0, 275.0, 50.0, 50.0, 500.0, 0.0, 5000.0, False,
              "translational stiffness along z of the hand frame"),
    Parameter("finger_slope", "counts/N", "counts/N", 1.0, 2.5, 0.5, 0.0, 7.0, 0.0, 50.0, True,
              "slope m of the finger-position law f_pos = f_min + m·F_l (Robotiq counts per newton; the paper "
              "writes 1/N, its finger positions being counts without a unit)"),
    Parameter("d_min", "mm", "m", 1e-3, 200.0, 50.0, 100.0, 300.0, 0.0, 1500.0, False,
              "below this hand distance vision is ignored and the hand's motion is extrapolated"),
    Parameter("d_max", "mm", "m", 1e-3, 600.0, 150.0, 300.0, 800.0, 0.0, 1500.0, False,
              "within this hand distance the robot moves the bottle towards the person's hand"),
)

NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
DIM = len(PARAMETERS)
_BY_NAME = {p.name: p for p in PARAMETERS}

#: The paper's initial policy mean a (paper's units), A = 0 and Σ = diag(std²).
INITIAL_MEAN = np.array([p.initial_mean for p in PARAMETERS])
INITIAL_STD = np.array([p.initial_std for p in PARAMETERS])
INITIAL_COV = np.diag(INITIAL_STD**2)
#: The initial standard deviations in the authors' public code (repository karkuspeter/Handover), in the same units
#: and order: more than twice the paper's for the rotational, x and z stiffness (a quarter of their safe ranges)
#: and the finger slope, wider for y, the same for d_min, narrower for d_max. The paper's text gives INITIAL_STD.
AUTHORS_INITIAL_STD = np.array([1.12, 112.0, 125.0, 112.0, 1.12, 50.0, 125.0])
#: The initial exploration the experiment offers (``learn --initial-std``), by name, with what each is.
INITIAL_STDS = {"paper": INITIAL_STD, "authors": AUTHORS_INITIAL_STD}
INITIAL_STD_DESCRIPTIONS = {
    "paper": "the paper's initial standard deviations (Sec. 4.1: 0.5, 50, 75, 50, 0.5, 50, 150)",
    "authors": "the initial standard deviations of the authors' public code (1.12, 112, 125, 112, 1.12, 50, 125), "
               "around the paper's initial mean: not the paper's text",
}
INITIAL_STD_KINDS = tuple(INITIAL_STDS)
LOWER = np.array([p.low for p in PARAMETERS])
UPPER = np.array([p.high for p in PARAMETERS])

#: The context: the person's hand speed s in m/s (paper, Sec. 4.2).
SPEED_MIN = 0.1
SPEED_MAX = 1.0

#: The paper's expected latent reward of the initial policy and after learning (Sec. 4.2, 1-10 scale).
PAPER_INITIAL_REWARD = 6.8
PAPER_FINAL_REWARD = 8.0
#: The paper's learned policies reach "the region of 8"; a trial counts as getting there when its figure after
#: learning is at least this (the summary's ``goal`` and the last line of ``learn``'s table).
ABOUT_PAPER_FINAL_REWARD = 7.8

#: After learning, the experiment runs the initial and each learned policy on this many episodes that nobody
#: rates, to measure their true quality (``learn --eval-episodes``; 0 skips it). With the seed below every
#: policy meets the same people at the same speeds with the same exploration draws.
EVALUATION_EPISODES = 50
EVALUATION_SEED = 271828

#: Who takes the bottle in the experiment's episodes (``learn --person``; ``sim.human.Person``), with what each
#: means (printed beside the results): the paper's situation, and one person in every episode, which shows how
#: much of the learner's trouble comes from the difference between people.
PERSON_DESCRIPTIONS = {
    "varied": "a different person in every episode, with their own aim error, timing, grip and arm (the "
              "episode's seed draws them): the paper's situation",
    "average": "the same average person in every episode (no aim error; the mean timing, grip and arm), so the "
               "learner meets no difference between people: not the paper's situation",
}
PERSON_KINDS = tuple(PERSON_DESCRIPTIONS)

#: The paper's learned policy mean (Sec. 4.2, "The learned policy"), paper's units. x and z are "almost 100 N/m
#: lower" than the initial 275 N/m; the paper gives no exact number for them.
PAPER_LEARNED_MEAN = {
    "stiffness_rot": 1.29,
    "stiffness_x": 175.0,
    "stiffness_y": 474.0,
    "stiffness_z": 175.0,
    "finger_slope": 3.63,
    "d_min": 269.0,
    "d_max": 541.0,
}
#: The entries of PAPER_LEARNED_MEAN that stand for the paper's words, not for a number it gives.
PAPER_LEARNED_APPROXIMATE = frozenset({"stiffness_x", "stiffness_z"})
#: Change of the learned mean from s = 0 to s = 1 m/s, i.e. A·1 m/s (paper, Sec. 4.2).
PAPER_LEARNED_SLOPE = {
    "stiffness_rot": -0.31,
    "stiffness_x": 56.0,
    "stiffness_y": -281.0,
    "stiffness_z": -10.0,
    "finger_slope": 0.6,
    "d_min": 46.0,
    "d_max": 9.0,
}


def parameter(name: str) -> Parameter:
    """Look a parameter up by name; unknown names raise ValueError listing the known ones."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise ValueError(f"unknown parameter {name!r}; the parameters are: {', '.join(NAMES)}") from None


def as_array(params: Mapping[str, float] | np.ndarray | None = None, **overrides: float) -> np.ndarray:
    """The parameter vector ω (7,) in the paper's units, in the paper's order.

    ``params`` is a mapping by name (missing names take the paper's initial mean), an array of 7 values, or
    None for the initial mean; ``overrides`` replace single values by name.
    """
    if params is None:
        omega = INITIAL_MEAN.copy()
    elif isinstance(params, Mapping):
        omega = INITIAL_MEAN.copy()
        for name, value in params.items():
            p = parameter(name)
            omega[NAMES.index(p.name)] = _number(p, value)
    else:
        try:
            omega = np.asarray(params, dtype=float).copy()
        except (TypeError, ValueError):
            raise ValueError(f"a parameter vector has {DIM} numbers ({', '.join(NAMES)}); got {params!r}") from None
        if omega.shape != (DIM,):
            raise ValueError(f"a parameter vector has {DIM} values ({', '.join(NAMES)}); got shape {omega.shape}")
    for name, value in overrides.items():
        p = parameter(name)
        omega[NAMES.index(p.name)] = _number(p, value)
    return omega


def _allowed(p) -> str:
    lo = "[" if p.hard_low_inclusive else "("
    return f"{lo}{p.hard_low:g}, {p.hard_high:g}] {p.unit}"


def _number(p, value) -> float:
    try:
        if isinstance(value, bool):
            raise TypeError
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{p.name} = {value!r} is not a number; the allowed range is {_allowed(p)} "
                         f"({p.description})") from None


def as_dict(omega: np.ndarray) -> dict[str, float]:
    """Name each of the 7 values of ω (paper's units)."""
    omega = as_array(omega)
    return {name: float(v) for name, v in zip(NAMES, omega, strict=True)}


def validate(omega: Mapping[str, float] | np.ndarray) -> np.ndarray:
    """Check that ω can be simulated; return it as an array. Raises ValueError naming the value and the range.

    This checks the physically meaningful range (a stiffness must be positive, d_min < d_max, ...), not the
    safe bounds: a chapter may run a deliberately bad setting to show how a handover fails.
    """
    omega = as_array(omega)
    for p, value in zip(PARAMETERS, omega, strict=True):
        if not np.isfinite(value):
            raise ValueError(f"{p.name} = {value} is not a finite number; the allowed range is {_allowed(p)} "
                             f"({p.description})")
        below = value < p.hard_low if p.hard_low_inclusive else value <= p.hard_low
        if below or value > p.hard_high:
            raise ValueError(
                f"{p.name} = {value:g} {p.unit} is outside the allowed range {_allowed(p)} ({p.description})"
            )
    d_min, d_max = omega[NAMES.index("d_min")], omega[NAMES.index("d_max")]
    if d_min >= d_max:
        raise ValueError(f"d_min = {d_min:g} mm must be smaller than d_max = {d_max:g} mm")
    return omega


def as_real(value) -> float | None:
    """``value`` as a float when it is a real number (an int, a float, a numpy scalar), else None.

    A bool, a text or None is not one, so that the input checks of the package can name it in their message.
    """
    if value is None or isinstance(value, bool | str | bytes):
        return None
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def validate_speed(speed: float) -> float:
    """Check the context: the person's hand speed in m/s must lie in [0.1, 1.0] (the paper's range)."""
    number = as_real(speed)
    if number is None:
        raise ValueError(f"speed = {speed!r} is not a number; the allowed range is [{SPEED_MIN}, {SPEED_MAX}] "
                         "m/s")
    speed = number
    if not np.isfinite(speed) or not SPEED_MIN <= speed <= SPEED_MAX:
        raise ValueError(f"speed = {speed} m/s is outside the allowed range [{SPEED_MIN}, {SPEED_MAX}] m/s")
    return speed


def validate_seed(seed, name: str = "seed") -> int:
    """Check a random seed: an integer >= 0 (what numpy's generators accept); returns it as an int."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"{name} = {seed!r} must be an integer >= 0")
    return int(seed)


def clip_to_bounds(omega: np.ndarray) -> np.ndarray:
    """Clip samples (..., 7) to the safe bounds, and keep d_min below d_max by at least 50 mm."""
    omega = np.clip(_vectors(omega, "omega"), LOWER, UPPER)
    i_min, i_max = NAMES.index("d_min"), NAMES.index("d_max")
    gap = 50.0
    d_min = np.minimum(omega[..., i_min], omega[..., i_max] - gap)
    omega[..., i_min] = np.maximum(d_min, LOWER[i_min])
    omega[..., i_max] = np.maximum(omega[..., i_max], omega[..., i_min] + gap)
    return omega


def to_si(omega: np.ndarray) -> dict[str, float]:
    """ω in SI units by name (stiffnesses in N/m and Nm/rad, distances in m, slope in counts/N)."""
    omega = as_array(omega)
    return {p.name: float(v * p.to_si) for p, v in zip(PARAMETERS, omega, strict=True)}


def unit_box(omega: np.ndarray) -> np.ndarray:
    """Scale ω (..., 7) to the unit box of the safe bounds (the GP's input scaling)."""
    return (_vectors(omega, "omega") - LOWER) / (UPPER - LOWER)


def _vectors(omega, name: str) -> np.ndarray:
    """``omega`` as a float array (..., 7) of numbers (NaN refused), else ValueError naming what it is."""
    try:
        arr = np.asarray(omega, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {omega!r} must be parameter vectors of {DIM} numbers "
                         f"({', '.join(NAMES)})") from None
    if arr.ndim == 0 or arr.shape[-1] != DIM:
        raise ValueError(f"{name} must have {DIM} values per vector ({', '.join(NAMES)}); got shape {arr.shape}")
    if np.isnan(arr).any():
        raise ValueError(f"{name} contains NaN; a parameter vector needs {DIM} numbers")
    return arr


def parse_assignment(text: str) -> tuple[str, float]:
    """Parse ``NAME=VALUE`` (the CLI's ``--param``); ValueError on a malformed text or an unknown name."""
    name, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"--param expects NAME=VALUE, got {text!r}")
    p = parameter(name.strip())
    try:
        number = float(value)
    except ValueError:
        raise ValueError(f"--param {p.name}: {value!r} is not a number; the allowed range is {_allowed(p)}") from None
    return p.name, number
