"""A simulated person who rates handovers: a hidden "true" quality plus the noise of human feedback.

Chapter 5 ("Feedback") derives it from what the paper reports about its human raters (Sec. 4.2):

- failures are very bad (the paper counts a robot that does not let go as one; it gives them no number): here
  a dropped bottle scores 1 and one never released (a time-out) 1.5, and no successful handover scores below
  that 1.5;
- in static handovers a quick, smooth release with low jerk and limited forces is preferred; good
  handovers took 0.4-0.6 s, within 0.6 s the duration hardly mattered, and 1-2 s releases were disliked;
- in dynamic handovers (a fast hand) lower forces and jerk are preferred, contact lasted 0.3-0.6 s, and
  there was a strong preference for faster handovers;
- absolute ratings were given mostly for very good or very bad handovers, otherwise the person compared the
  handover with the previous one. Ours rates every handover at 8 or more or at 3 or less, and 15% of the others;
  the initial policy's handovers are seldom very good and almost never very bad, so at first about half of the
  ratings are of middling ones, and over the whole of a trial of ``make run`` about a third.

The quality of a successful handover is q = 1 + 9·exp(−κP), but at least 1.5, with P ≥ 0 a sum of smooth
hinge penalties (softplus) on the handover time, the peak force, the peak force rate ("jerk") and the peak
torque beyond comfortable levels. The weights and the preferred time window move linearly with the hand speed
from the static (s = 0.1 m/s) to the dynamic (s = 1 m/s) case. All constants live in :class:`RaterTaste`. The
comfortable levels and the relative weights follow the paper's observations and the authors' 44 real trials;
one scale constant (``RaterTaste.sensitivity``) is set so that the paper's initial policy, run in our
simulator, averages about 6.8, the expected latent reward that the paper's GP gave it from its person's
feedback. With it, the authors' median real trial (0.56 s, 39.4 N, ~250 N/s, ~5.5 Nm) scores about 6.9 at a
middle speed (0.55 m/s), 7.4 at 0.4 m/s, and an excellent one (0.5 s, 25 N, 150 N/s, 4 Nm) about 8.9. The time
to the force peak is not used: in those trials it follows the handover time.

Not in the paper: the "firm" rater (:data:`FIRM_TASTE`) also minds the premature slip, a bottle that slides
through the robot's loosened fingers before the person's grip has built (``sim.metrics.premature_slip``), which
the paper's metrics cannot show (README, "What a gentle finger law does to the bottle").
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from handover_tutorial import params
from handover_tutorial.feedback.records import Preference, Rating, Record, Same, check_episode_id
from handover_tutorial.sim.record import OUTCOMES, Metrics

#: The metrics the quality of a successful episode depends on (SI units).
QUALITY_METRICS = ("handover_time", "peak_force", "peak_force_rate", "peak_torque")


@dataclass(frozen=True)
class RaterTaste:
    """The constants of :func:`true_quality`. ``*_static`` applies at s = 0.1 m/s, ``*_dynamic`` at 1 m/s.

    A penalty w·softplus((x − x0)/width)·width grows like w·(x − x0) above the comfortable level x0 and fades
    smoothly to ~0 below it; its weight w has the inverse unit of x (1/s, 1/N, s/N, 1/(Nm)).
    """

    # Handover time (s): inside the preferred window it hardly matters in static handovers; beyond, it costs.
    time_ok_static: float = 0.6  # s, "a high quality solution happens within 0.6 s"
    time_ok_dynamic: float = 0.35  # s, dynamic contact lasted 0.3-0.6 s, and faster was strongly preferred
    time_weight_static: float = 1.5  # 1/s
    time_weight_dynamic: float = 2.0  # 1/s
    time_width: float = 0.04  # s
    # Faster than 0.4 s was not seen among good static handovers: a snatch-like release costs a little, and
    # nothing in dynamic handovers (the weight fades linearly to 0 at 1 m/s). So q falls with the handover
    # time everywhere at 1 m/s, and from 0.5 s on at every speed.
    time_fast_static: float = 0.4  # s
    time_fast_weight_static: float = 1.5  # 1/s
    # Peak interaction force (N); the bottle weighs about 20 N, so forces near the weight are comfortable.
    force_ok: float = 24.0  # N
    force_weight_static: float = 0.006  # 1/N
    force_weight_dynamic: float = 0.011  # 1/N
    force_width: float = 4.0  # N
    # Peak force rate, the paper's "jerk" (N/s).
    rate_ok: float = 130.0  # N/s
    rate_weight_static: float = 0.0007  # s/N
    rate_weight_dynamic: float = 0.0011  # s/N
    rate_width: float = 30.0  # N/s
    # Peak torque at the wrist (Nm): a twisted wrist is felt, but the paper says little about it.
    torque_ok: float = 5.0  # Nm
    torque_weight: float = 0.05  # 1/(Nm)
    torque_width: float = 0.5  # Nm
    # How strongly the penalties count, q = 1 + 9·exp(−sensitivity·P). The one number known about the authors'
    # rater is that the paper's GP put the hand-tuned initial policy's expected latent reward at about 6.8; with
    # the penalties above, the initial policy's episodes in our simulator average that at 0.98
    # (bench/rater_calibration.py measures it). The weights above keep the relative importance the paper
    # describes; this one constant sets the scale.
    sensitivity: float = 0.98
    # Premature slip (m): how far the bottle slid through the robot's fingers before the person's own grip had
    # built (sim.metrics.premature_slip). The paper's metrics do not contain it, and the paper's person is
    # modelled without it (weight 0). A person who minds it (RATER_KINDS "firm", FIRM_TASTE) counts a bottle
    # that slid 7 cm through loosened fingers while they were still closing their hand as nearly a drop.
    slip_ok: float = 0.005  # m: a few millimetres are the grip settling
    slip_weight: float = 0.0  # 1/m
    slip_width: float = 0.002  # m
    # Failures, on the 1-10 scale.
    quality_drop: float = 1.0
    quality_no_release: float = 1.5
    quality_unstable: float = 1.0  # the physics blew up: scored as the worst, so learning avoids it

    def __post_init__(self):
        for name, value in vars(self).items():
            number = params.as_real(value)
            if number is None or not math.isfinite(number):
                raise ValueError(f"RaterTaste.{name} = {value!r} must be a finite number")
            if name.endswith("width") and value <= 0:
                raise ValueError(f"RaterTaste.{name} = {value!r} must be > 0: it is the width of a smooth hinge")
            if name.endswith(("weight", "_static", "_dynamic", "sensitivity")) and value < 0:
                raise ValueError(f"RaterTaste.{name} = {value!r} must be non-negative")
            if name.startswith("quality_") and not 1.0 <= value <= 10.0:
                raise ValueError(f"RaterTaste.{name} = {value!r} is outside the rating scale [1, 10]")


def _softplus_hinge(x: float, x0: float, width: float) -> float:
    """width·softplus((x − x0)/width): ≈ x − x0 above x0, ≈ 0 below, smooth in between."""
    z = (x - x0) / width
    return width * (z + math.log1p(math.exp(-z)) if z > 0 else math.log1p(math.exp(z)))


def dynamic_fraction(speed: float) -> float:
    """λ(s) in [0, 1]: 0 for the slowest hand (0.1 m/s, static), 1 for the fastest (1 m/s, dynamic)."""
    speed = params.validate_speed(speed)
    return (speed - params.SPEED_MIN) / (params.SPEED_MAX - params.SPEED_MIN)


def _metrics_mapping(metrics: Mapping | Metrics) -> Mapping:
    if isinstance(metrics, Metrics):
        return metrics.to_dict()
    if not isinstance(metrics, Mapping):
        raise ValueError(f"metrics = {metrics!r} must be a mapping (or a Metrics record)")
    return metrics


def _metric(metrics: Mapping, key: str) -> float:
    value = metrics.get(key)
    if value is None or isinstance(value, bool) or not isinstance(value, int | float | np.number):
        raise ValueError(f"metric {key} = {value!r} of a successful episode must be a finite number")
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"metric {key} = {value!r} of a successful episode must be a finite number >= 0")
    return value


def worst_failure(taste: RaterTaste = RaterTaste()) -> float:
    """The highest quality any failure gets (drop, no release, unstable), below which no success falls."""
    return max(taste.quality_drop, taste.quality_no_release, taste.quality_unstable)


def true_quality(metrics: Mapping | Metrics, speed: float, taste: RaterTaste = RaterTaste()) -> float:
    """The hidden quality of one episode on the paper's 1-10 scale.

    metrics: the episode's metrics (SI): handover_time (s), peak_force (N), peak_torque (Nm), peak_force_rate
        (N/s), outcome in OUTCOMES; for a failure the numbers are ignored (they may be None or NaN).
    speed: the person's hand speed s in m/s, in [0.1, 1.0].
    Returns q in [1, 10]; 10 only for a handover with no penalty at all. A successful handover scores at least
    :func:`worst_failure`, what the best-scored failure scores (1.5, a robot that never lets go).
    """
    metrics = _metrics_mapping(metrics)
    fraction = dynamic_fraction(speed)  # 0 static, 1 dynamic
    outcome = metrics.get("outcome")
    if outcome not in OUTCOMES:
        raise ValueError(f"outcome {outcome!r} is not one of {OUTCOMES}")
    if outcome == "drop":
        return taste.quality_drop
    if outcome == "no_release":
        return taste.quality_no_release
    if outcome == "unstable":
        return taste.quality_unstable

    t, force, rate, torque = (_metric(metrics, key) for key in QUALITY_METRICS)

    def blend(static: float, dynamic: float) -> float:
        return static + fraction * (dynamic - static)

    penalty = (
        blend(taste.time_weight_static, taste.time_weight_dynamic)
        * _softplus_hinge(t, blend(taste.time_ok_static, taste.time_ok_dynamic), taste.time_width)
        + (1.0 - fraction)
        * taste.time_fast_weight_static
        * _softplus_hinge(-t, -taste.time_fast_static, taste.time_width)
        + blend(taste.force_weight_static, taste.force_weight_dynamic)
        * _softplus_hinge(force, taste.force_ok, taste.force_width)
        + blend(taste.rate_weight_static, taste.rate_weight_dynamic)
        * _softplus_hinge(rate, taste.rate_ok, taste.rate_width)
        + taste.torque_weight * _softplus_hinge(torque, taste.torque_ok, taste.torque_width)
    )
    if taste.slip_weight > 0:
        slip = _metric(metrics, "premature_slip")
        penalty += taste.slip_weight * _softplus_hinge(slip, taste.slip_ok, taste.slip_width)
    # A bottle handed over, however slowly, is never worse than a failure: without this floor a release after
    # about 2 s (at 0.55 m/s, with the median real trial's forces) would score below a time-out, and the learner
    # would be taught to hold on.
    return max(float(1.0 + 9.0 * math.exp(-taste.sensitivity * penalty)), worst_failure(taste))


#: The kinds of simulated rater the experiment offers, each with what it does (printed beside the results): the
#: paper's kind of feedback ("noisy", the defaults of :class:`SimulatedRater`) and a rater who rates every
#: episode with its true quality ("exact", not in the paper).
RATER_DESCRIPTIONS = {
    "noisy": "absolute ratings mostly for very good or very bad handovers, otherwise a noisy preference against "
             "the previous one: the paper's kind of feedback",
    "exact": "every episode rated with its true quality, rounded to the 1-10 scale: not the paper's feedback",
    "firm": "the paper's kind of feedback from a person who also minds a bottle that slides through the robot's "
            "loosened fingers before their own grip has built (premature slip beyond 5 mm): not the paper's rater",
}
RATER_KINDS = tuple(RATER_DESCRIPTIONS)

#: The taste of the "firm" rater: the paper's person's, plus a penalty on premature slip beyond 5 mm (a slip of
#: 7 cm alone brings a handover down to about 2.6, nearly a drop), with its own scale constant so that the paper's
#: initial policy still averages about 6.8 (bench/rater_calibration.py prints both).
FIRM_TASTE = RaterTaste(slip_weight=30.0, sensitivity=0.88)


class SimulatedRater:
    """A simulated person: gives an absolute rating or a preference after each episode.

    seed: an int or a numpy Generator; the same seed gives the same answers to the same episodes.
    taste: the constants of the hidden quality.
    sigma_rating: noise (rating points) added to q before an absolute rating is rounded and clipped to 1-10.
    sigma_preference: σ of the probit preference, P(this better) = Φ((q − q_prev)/(√2 σ)).
    absolute_low, absolute_high: at or below / at or above these qualities the person gives an absolute rating;
    p_absolute_mid: the probability of an absolute rating in between.
    same_threshold: when the perceived difference (q − q_prev plus noise) is smaller than this, the answer is
        "about the same"; 0 (the default) never says so, which keeps the paper's two kinds of answers.
    """

    def __init__(
        self,
        seed: int | np.random.Generator,
        taste: RaterTaste = RaterTaste(),
        sigma_rating: float = 0.7,
        sigma_preference: float = 0.5,
        absolute_low: float = 3.0,
        absolute_high: float = 8.0,
        p_absolute_mid: float = 0.15,
        same_threshold: float = 0.0,
    ):
        for name, value in (
            ("sigma_rating", sigma_rating),
            ("sigma_preference", sigma_preference),
            ("same_threshold", same_threshold),
            ("absolute_low", absolute_low),
            ("absolute_high", absolute_high),
            ("p_absolute_mid", p_absolute_mid),
        ):
            number = params.as_real(value)
            if number is None or not math.isfinite(number) or number < 0:
                raise ValueError(f"{name} = {value!r} must be a finite number >= 0")
        if not isinstance(taste, RaterTaste):
            raise ValueError(f"taste = {taste!r} must be a RaterTaste")
        if sigma_preference == 0:
            raise ValueError("sigma_preference = 0 is not allowed: the probit needs a positive σ")
        if not 1.0 <= absolute_low <= absolute_high <= 10.0:
            raise ValueError(
                f"need 1 <= absolute_low <= absolute_high <= 10, got absolute_low = {absolute_low!r}, "
                f"absolute_high = {absolute_high!r}"
            )
        if not 0.0 <= p_absolute_mid <= 1.0:
            raise ValueError(f"p_absolute_mid = {p_absolute_mid!r} is a probability in [0, 1]")
        self.rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(params.validate_seed(seed))
        self.taste = taste
        self.sigma_rating = float(sigma_rating)
        self.sigma_preference = float(sigma_preference)
        self.absolute_low = float(absolute_low)
        self.absolute_high = float(absolute_high)
        self.p_absolute_mid = float(p_absolute_mid)
        self.same_threshold = float(same_threshold)

    @classmethod
    def of_kind(cls, kind: str, seed: int | np.random.Generator, taste: RaterTaste | None = None) -> SimulatedRater:
        """A rater of one of :data:`RATER_KINDS`: ``"noisy"`` has the defaults; ``"exact"`` gives every episode an
        absolute rating, its true quality rounded to the 1-10 scale (every quality is "extreme" for it);
        ``"firm"`` answers like ``"noisy"`` with :data:`FIRM_TASTE`. taste: instead of the kind's own."""
        if kind == "noisy":
            return cls(seed, RaterTaste() if taste is None else taste)
        if kind == "exact":
            return cls(seed, RaterTaste() if taste is None else taste, sigma_rating=0.0, absolute_low=10.0,
                       absolute_high=10.0)
        if kind == "firm":
            return cls(seed, FIRM_TASTE if taste is None else taste)
        raise ValueError(f"rater = {kind!r} is not one of {', '.join(RATER_KINDS)}")

    def true_quality(self, metrics: Mapping | Metrics, speed: float) -> float:
        """The hidden quality in [1, 10] under this rater's taste (see :func:`true_quality`)."""
        return true_quality(metrics, speed, self.taste)

    def _rating(self, episode_id: int, quality: float, eps: float) -> Rating:
        # An absolute rating: q plus noise, rounded and clipped to the 1-10 scale.
        return Rating(episode_id, int(np.clip(np.rint(quality + self.sigma_rating * eps), 1, 10)))

    def feedback(
        self,
        episode_id: int,
        metrics: Mapping | Metrics,
        speed: float,
        previous: tuple[int, Mapping | Metrics, float] | None = None,
    ) -> list[Record]:
        """The person's answer to one episode, as a list of records (one record here).

        episode_id: the episode just seen; metrics (SI) and speed (m/s) describe it.
        previous: (episode_id, metrics, speed) of the previous episode, or None (the first: always rated).
        """
        if previous is not None and (not isinstance(previous, tuple | list) or len(previous) != 3):
            raise ValueError(f"previous = {previous!r} must be (episode_id, metrics, speed) of the previous episode, "
                             "or None")
        # Both ids are checked whichever answer the draws then choose: a wrong id fails for every seed.
        episode_id = check_episode_id("episode_id", episode_id)
        if previous is not None:
            previous = (check_episode_id("previous episode_id", previous[0]), previous[1], previous[2])
            if previous[0] == episode_id:
                raise ValueError(f"previous episode_id = {episode_id} is the episode itself; the previous episode "
                                 "is another one")
        q = self.true_quality(metrics, speed)
        q_prev = None if previous is None else self.true_quality(previous[1], previous[2])
        # Both draws happen on every call so that the random stream does not depend on which branch is taken.
        u_absolute = self.rng.random()
        eps_rating, eps = self.rng.standard_normal(2)
        extreme = q <= self.absolute_low or q >= self.absolute_high
        if q_prev is None or extreme or u_absolute < self.p_absolute_mid:
            return [self._rating(episode_id, q, eps_rating)]
        # The perceived difference: probit noise on each of the two impressions, hence the √2.
        perceived = q - q_prev + math.sqrt(2.0) * self.sigma_preference * eps
        if abs(perceived) < self.same_threshold:
            return [Same(episode_id, previous[0])]
        if perceived > 0:
            return [Preference(episode_id, previous[0])]
        return [Preference(previous[0], episode_id)]
