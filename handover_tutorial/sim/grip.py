"""The grip-release law: how far the robot's fingers close while the person takes the bottle.

Chapter 3 ("The grip-release law") derives this module. The Robotiq hand is position controlled, so the paper
(Sec. 3.2) commands finger positions in counts (0 open ... 255 closed), linear in the load F_l that the robot
still carries (in N; negative when the person pulls harder than the weight):

    f_pos = f_min + m F_l,        saturated to [f_open, f_closed],

with f_min the closure that just holds the bottle and m the learned slope in counts/N. The force-controlled
alternative of Chan et al. (ICRA 2014) commands a grip force F_g = k F_l + F_ovl instead.

What the paper says the slope does (Sec. 4.1 and 4.2, a bottle of weight W ≈ 20 N), with F_h = W − F_l the
force the person carries:

    m = 0      keeps the minimal grip that still holds the bottle;
    m = 2.5    does not move the fingers until F_h = 0.5 W;
    m = 3.63   does not move them until F_h is at least 0.8 W;
    m >= 5     lets go only once the person supports about 1.2 W.

The plain law cannot do all of this. While the command is above f_closed the saturated fingers do not move, so
they start to open where f_min + m F_l = f_closed, at F_h = W − (f_closed − f_min)/m. With one f_min, m = 2.5
and 0.5 W need f_closed − f_min = 25 counts, m = 3.63 and 0.8 W need 14.5 counts, and for m = 5 the fingers
would already move at 0.75 W (or 0.86 W). In fact 1.2 W is out of reach for every f_min: since f_min <=
f_closed, the plain law starts to open the fingers before the person carries the full weight. And even with a
free offset, a threshold of the form c₀ − c/m grows by more between m = 2.5 and 3.63 than between 3.63 and 5,
while the paper's numbers grow by less (0.3 W, then 0.4 W): no two constants meet all three statements
exactly.

The parametrisation used here keeps the law linear with the same slope, and measures the load from a pivot:

    f_pos = f_min + m (F_l − F_pivot);  the fingers start to open at F_h = W − F_pivot − (f_closed − f_min)/m.

Two statements fix the two constants (f_min and F_pivot). Taking the precise ones, m = 2.5 → 0.5 W and
m = 5 → 1.2 W, gives f_closed − f_min = 3.5 counts/N · W and F_pivot = −0.9 W (for W = 20 N: f_min = 185
counts, F_pivot = −18 N). Then m = 3.63 starts to open at 0.94 W (the paper: "at least 0.8 W"), m = 7 (the
largest safe slope) at 1.4 W, and m = 0 holds f_min for ever. The constants scale with W because the
statements do.

Two consequences a chapter can show. First, every slope m > 0 brings the command back to f_min at the same
person's force F_h = W − F_pivot = 1.9 W; the slope decides when the fingers start to move and how fast they
open, the pivot where the grip becomes minimal. Second, the count scale is the law's: the simulator maps
counts to finger closure so that f_min counts is the closure that just holds the bottle (calibrated there),
255 full closure and 0 fully open. This module only computes commands; the bottle is released by contact
friction in the simulator once the opening fingers can no longer hold it.

Forces in N, finger positions in Robotiq counts, slopes in counts/N, frequencies in Hz, times in s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Robotiq position command range: 0 is fully open, 255 fully closed.
F_OPEN = 0.0
F_CLOSED = 255.0

#: The paper's statements about the slope used for the calibration: (slope m in counts/N, the person's force
# at which the fingers start to open, as a fraction of the weight). Sec. 4.1: m = 2.5 holds until half the
# weight; m above 5 releases only once the person supports 1.2 times the weight.
CALIBRATION_STATEMENTS = ((2.5, 0.5), (5.0, 1.2))

#: The paper's rig: "The weight of the bottle was around 20 N" (Sec. 4.2).
PAPER_WEIGHT = 20.0


def finger_position(
    load,
    slope: float,
    f_min: float,
    f_closed: float = F_CLOSED,
    f_open: float = F_OPEN,
    *,
    pivot_load: float = 0.0,
):
    """The finger command f_pos = f_min + m (F_l − F_pivot) in counts, saturated to [f_open, f_closed].

    load: F_l, the load the robot still carries in N (scalar or array; negative when the person pulls more
    than the weight). slope: m in counts/N (>= 0). f_min: the command at the pivot load, in counts.
    pivot_load: F_pivot in N; 0 gives the paper's plain law f_min + m F_l.
    Returns a float for a scalar load, else an array of the load's shape.
    """
    _check_law(slope, f_min, f_closed, f_open, pivot_load)
    if isinstance(load, float | int) or np.ndim(load) == 0:  # (the isinstance first: np.ndim is slow per step)
        load = _finite_load(load)
        value = f_min + slope * (load - pivot_load)
        return min(max(value, f_open), f_closed)
    return np.clip(f_min + slope * (_finite_loads(load) - pivot_load), f_open, f_closed)


def calibrate(
    weight: float = PAPER_WEIGHT, f_closed: float = F_CLOSED, statements=CALIBRATION_STATEMENTS
) -> tuple[float, float]:
    """The law's constants (f_min in counts, F_pivot in N) that make two slopes open at the stated forces.

    weight: W, the object's weight in N. statements: two pairs (slope m in counts/N, fraction r of W at which
    the person's force first moves the fingers). Solves W − F_pivot − (f_closed − f_min)/m_i = r_i W for
    i = 1, 2. The paper's statements need f_closed − f_min = 3.5 counts/N · W, so they fit the 255 counts of
    the Robotiq scale for weights up to about 73 N; heavier objects raise ValueError.
    """
    _check_weight(weight)
    (m1, r1), (m2, r2) = statements
    if not (m1 > 0 and m2 > 0 and m1 != m2):
        raise ValueError(f"calibration slopes must be two different positive values; got {m1} and {m2}")
    span = (r2 - r1) * weight / (1.0 / m1 - 1.0 / m2)  # f_closed − f_min, in counts
    if not 0 < span <= f_closed:
        raise ValueError(
            f"for weight = {weight:g} N the statements {statements} need f_closed − f_min = {span:g} counts, "
            f"outside (0, {f_closed:g}]; the count scale holds them only for lighter objects"
        )
    pivot_load = weight - r1 * weight - span / m1
    return f_closed - span, pivot_load


def release_threshold(
    slope: float,
    weight: float = PAPER_WEIGHT,
    *,
    f_min: float | None = None,
    pivot_load: float | None = None,
    f_closed: float = F_CLOSED,
) -> float:
    """The person's force F_h in N at which the fingers start to open (the command leaves f_closed).

    slope: m in counts/N; weight: W in N; f_min (counts) and pivot_load (N) default to :func:`calibrate`'s.
    Returns W − F_pivot − (f_closed − f_min)/m, 0.0 if the fingers are not saturated even at F_h = 0, and
    ``inf`` for m = 0 (the command never changes).
    """
    _check_weight(weight)
    if f_min is None or pivot_load is None:
        cal_f_min, cal_pivot = calibrate(weight, f_closed)
        f_min = cal_f_min if f_min is None else f_min
        pivot_load = cal_pivot if pivot_load is None else pivot_load
    _check_law(slope, f_min, f_closed, F_OPEN, pivot_load)
    if slope == 0:
        return math.inf
    return max(0.0, weight - pivot_load - (f_closed - f_min) / slope)


@dataclass(frozen=True)
class FingerLaw:
    """The calibrated finger law of one episode: ``command(load)`` is called at every control step.

    slope: m in counts/N (the skill parameter ``finger_slope``); weight: W in N; f_min: counts; pivot_load:
    F_pivot in N; f_closed/f_open: the command range in counts. Build it with :meth:`calibrated`.
    """

    slope: float
    weight: float
    f_min: float
    pivot_load: float
    f_closed: float = F_CLOSED
    f_open: float = F_OPEN

    def __post_init__(self):
        _check_weight(self.weight)
        _check_law(self.slope, self.f_min, self.f_closed, self.f_open, self.pivot_load)

    @classmethod
    def calibrated(cls, slope: float, weight: float = PAPER_WEIGHT, f_closed: float = F_CLOSED) -> FingerLaw:
        """The law with f_min and F_pivot from :func:`calibrate` for this weight (N) and slope (counts/N)."""
        slope, weight = _real("slope", slope, "counts/N"), _real("weight", weight, "N")
        f_min, pivot_load = calibrate(weight, _real("f_closed", f_closed, "counts"))
        return cls(slope, weight, f_min, pivot_load, f_closed)

    def command(self, load: float) -> float:
        """Finger command in counts for the load F_l (N) the robot still carries (:func:`finger_position`)."""
        return finger_position(load, self.slope, self.f_min, self.f_closed, self.f_open, pivot_load=self.pivot_load)

    def command_from_human_force(self, human_force: float) -> float:
        """Finger command in counts when the person carries F_h (N) of the weight (F_l = W − F_h)."""
        return self.command(self.weight - human_force)

    @property
    def release_threshold(self) -> float:
        """The person's force in N at which the fingers start to open (``inf`` for m = 0)."""
        return release_threshold(
            self.slope, self.weight, f_min=self.f_min, pivot_load=self.pivot_load, f_closed=self.f_closed
        )

    @property
    def minimal_grip_force(self) -> float:
        """The person's force in N at which the command is back at f_min (W − F_pivot, the same for all m)."""
        return self.weight - self.pivot_load


def grip_force_chan(load, k: float, f_overload: float):
    """Chan et al.'s grip force F_g = k F_l + F_ovl in N, never negative (0 means released).

    load: F_l in N (scalar or array); k: the dimensionless slope (>= 0); f_overload: F_ovl in N (>= 0), the
    extra grip kept when the load is zero. Returns a float for a scalar load, else an array.
    """
    k, f_overload = _real("k", k, "dimensionless"), _real("f_overload", f_overload, "N")
    if not k >= 0:
        raise ValueError(f"k = {k} must be finite and >= 0")
    if not f_overload >= 0:
        raise ValueError(f"f_overload = {f_overload} N must be finite and >= 0")
    if np.ndim(load) == 0:
        return max(0.0, k * _finite_load(load) + f_overload)
    return np.maximum(0.0, k * _finite_loads(load) + f_overload)


def chan_release_load(k: float, f_overload: float) -> float:
    """The load F_l in N at which Chan's grip force reaches zero: −F_ovl / k (−inf for k = 0: never)."""
    if not (math.isfinite(k) and k >= 0):
        raise ValueError(f"k = {k} must be finite and >= 0")
    if not (math.isfinite(f_overload) and f_overload >= 0):
        raise ValueError(f"f_overload = {f_overload} N must be finite and >= 0")
    return -math.inf if k == 0 else -f_overload / k


class LowPass:
    """First-order low-pass filter, discretised exactly: y ← y + α (x − y), α = 1 − exp(−2π f_c dt).

    cutoff_hz: f_c in Hz (> 0); dt: sample period in s (> 0); initial: the starting output (scalar or array).
    A step reaches 1 − e⁻¹ ≈ 63 % after one time constant τ = 1/(2π f_c), at every sampling rate. Used on the
    wrist force (10–20 Hz), where the arm's own swing after a load change would otherwise move the fingers.
    """

    def __init__(self, cutoff_hz: float, dt: float, initial=0.0):
        if not (math.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise ValueError(f"cutoff_hz = {cutoff_hz} Hz must be finite and > 0")
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt = {dt} s must be finite and > 0")
        self.cutoff_hz = float(cutoff_hz)
        self.dt = float(dt)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt)
        self.reset(initial)

    @property
    def time_constant(self) -> float:
        """τ = 1/(2π f_c) in s."""
        return 1.0 / (2.0 * math.pi * self.cutoff_hz)

    @property
    def value(self):
        """The current output (a float or a copy of the array)."""
        return self._y if isinstance(self._y, float) else self._y.copy()

    def reset(self, value=0.0) -> None:
        """Set the output to ``value`` (scalar or array) without filtering."""
        self._y = float(value) if np.ndim(value) == 0 else np.array(value, dtype=float)

    def __call__(self, x):
        """Filter one sample x (scalar or array of the state's shape); returns the new output."""
        if isinstance(self._y, float) and np.ndim(x) == 0:
            self._y += self.alpha * (float(x) - self._y)
            return self._y
        x = np.asarray(x, dtype=float)
        if not isinstance(self._y, float) and x.shape != self._y.shape:
            raise ValueError(f"LowPass holds shape {self._y.shape}; got a sample of shape {x.shape}")
        self._y = self._y + self.alpha * (x - self._y)
        return self._y.copy()


def _real(name: str, value, unit: str) -> float:
    """A finite real number as a float, else ValueError naming it (True, a text, None and NaN are refused)."""
    if isinstance(value, bool | str | bytes) or value is None:
        raise ValueError(f"{name} = {value!r} must be a finite number ({unit})")
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} = {value!r} must be a finite number ({unit})") from None
    if not math.isfinite(number):
        raise ValueError(f"{name} = {value!r} must be a finite number ({unit})")
    return number


def _finite_load(load) -> float:
    """One load F_l in N as a float; a text, a switch or a non-finite load raises ValueError."""
    if isinstance(load, float) and math.isfinite(load):  # every control step comes here
        return float(load)
    return _real("load", load, "N, the load the robot still carries")


def _finite_loads(load) -> np.ndarray:
    try:
        loads = np.asarray(load, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"load = {load!r} must be numbers in N") from None
    if not np.all(np.isfinite(loads)):
        raise ValueError(f"load = {load!r} must be finite numbers in N")
    return loads


def _check_weight(weight: float) -> None:
    if not (math.isfinite(weight) and weight > 0):
        raise ValueError(f"weight = {weight} N must be finite and > 0")


def _check_law(slope: float, f_min: float, f_closed: float, f_open: float, pivot_load: float = 0.0) -> None:
    isfinite = math.isfinite
    try:  # the usual case first, in one expression: every control step of an episode comes here
        if (slope.__class__ is not bool and isfinite(slope) and slope >= 0 and isfinite(f_open)
                and isfinite(f_closed) and f_open < f_closed and isfinite(f_min) and f_open <= f_min <= f_closed
                and isfinite(pivot_load)):
            return
    except TypeError:
        pass
    values = (slope, f_min, f_closed, f_open, pivot_load)
    try:
        if isinstance(slope, bool):  # True would count as 1 count/N
            raise TypeError
        finite = [math.isfinite(v) for v in values]
    except TypeError:  # a text, None or a switch where a number goes
        raise ValueError(f"slope = {slope!r}, f_min = {f_min!r}, f_closed = {f_closed!r}, f_open = {f_open!r} and "
                         f"pivot_load = {pivot_load!r} must be numbers (counts/N for the slope, N for the pivot "
                         "load, counts for the others)") from None
    if not finite[4]:
        raise ValueError(f"pivot_load = {pivot_load} N must be finite")
    if not (finite[0] and slope >= 0):
        raise ValueError(f"slope = {slope} counts/N must be finite and >= 0")
    if not (finite[3] and finite[2] and f_open < f_closed):
        raise ValueError(f"need f_open < f_closed (counts); got f_open = {f_open}, f_closed = {f_closed}")
    if not (finite[1] and f_open <= f_min <= f_closed):
        raise ValueError(f"f_min = {f_min} counts is outside [f_open, f_closed] = [{f_open:g}, {f_closed:g}]")
