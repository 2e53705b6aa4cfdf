"""The contextual Gaussian policy π(ω | s) = N(ω | a + A s, Σ) over the controller parameters.

Chapter 7 (C-REPS) derives it; chapter 8 samples the handover's 7 parameters from it. The policy works in
the numbers the paper prints (Nm/rad, N/m, counts/N, mm; the context s is the hand speed in m/s), because
those are the units of its initial values and of the safe bounds in :mod:`handover_tutorial.params`; the
simulator converts to SI at its own edge.

Samples can be clipped to box bounds. A policy whose bounds are the handover's safe bounds clips with
:func:`handover_tutorial.params.clip_to_bounds`, which also keeps d_min below d_max; any other policy clips
to its box only. :meth:`LinearGaussianPolicy.log_prob` is the density of the Gaussian itself, before clipping.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from handover_tutorial import params

_SYMMETRY_RTOL = 1e-8


def _as_vector(value: Any, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise ValueError(f"{name} must be a non-empty vector (d_ω,); got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {arr.tolist()}")
    return arr.copy()


def _cholesky_or_raise(sigma: np.ndarray) -> np.ndarray:
    scale = max(float(np.max(np.abs(sigma))), np.finfo(float).tiny)
    if not np.allclose(sigma, sigma.T, rtol=0.0, atol=_SYMMETRY_RTOL * scale):
        raise ValueError(f"Sigma must be symmetric; got Sigma - Sigma^T with max |.| = "
                         f"{float(np.max(np.abs(sigma - sigma.T))):g}")
    try:
        return np.linalg.cholesky(sigma)
    except np.linalg.LinAlgError:
        eig = np.linalg.eigvalsh(sigma)
        raise ValueError(f"Sigma must be positive definite; its smallest eigenvalue is {eig[0]:g}") from None


class LinearGaussianPolicy:
    """π(ω | s) = N(ω | a + A s, Σ), with optional box bounds for the samples.

    a: (d_ω,) offset of the mean; A: (d_ω, d_s) gain on the context; Sigma: (d_ω, d_ω) symmetric positive
    definite covariance; lower, upper: (d_ω,) bounds that samples are clipped to (both or neither).
    """

    def __init__(self, a, A, Sigma, lower=None, upper=None):
        self.a = _as_vector(a, "a")
        d_omega = self.a.size
        A = np.asarray(A, dtype=float)
        if A.ndim == 1 and A.size == d_omega:  # a single context: accept (d_ω,) for (d_ω, 1)
            A = A.reshape(d_omega, 1)
        if A.ndim != 2 or A.shape[0] != d_omega or A.shape[1] == 0:
            raise ValueError(f"A must have shape (d_ω, d_s) = ({d_omega}, d_s); got shape {A.shape}")
        if not np.all(np.isfinite(A)):
            raise ValueError("A must be finite")
        self.A = A.copy()
        Sigma = np.asarray(Sigma, dtype=float)
        if Sigma.shape != (d_omega, d_omega):
            raise ValueError(f"Sigma must have shape ({d_omega}, {d_omega}); got shape {Sigma.shape}")
        if not np.all(np.isfinite(Sigma)):
            raise ValueError("Sigma must be finite")
        self._chol = _cholesky_or_raise(Sigma)
        # Store the exactly symmetric matrix so that copies and round trips do not drift.
        self.Sigma = 0.5 * (Sigma + Sigma.T)
        if (lower is None) != (upper is None):
            raise ValueError("give both lower and upper bounds, or neither")
        if lower is None:
            self.lower = self.upper = None
        else:
            self.lower = _as_vector(lower, "lower")
            self.upper = _as_vector(upper, "upper")
            for name, bound in (("lower", self.lower), ("upper", self.upper)):
                if bound.size != d_omega:
                    raise ValueError(f"{name} must have {d_omega} values; got {bound.size}")
            bad = np.flatnonzero(self.lower >= self.upper)
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"lower[{i}] = {self.lower[i]:g} must be below "
                                 f"upper[{i}] = {self.upper[i]:g}")

    # -- shapes ------------------------------------------------------------------------------------------
    @property
    def dim_omega(self) -> int:
        """d_ω, the number of controller parameters."""
        return self.a.size

    @property
    def dim_context(self) -> int:
        """d_s, the number of context variables."""
        return self.A.shape[1]

    def as_contexts(self, contexts) -> np.ndarray:
        """contexts (N, d_s), (N,) when d_s = 1, or one scalar -> (N, d_s); ValueError on a wrong shape."""
        s = np.asarray(contexts, dtype=float)
        d_s = self.dim_context
        if s.ndim == 0 and d_s == 1:
            s = s.reshape(1, 1)
        elif s.ndim == 1 and d_s == 1:
            s = s.reshape(-1, 1)
        if s.ndim != 2 or s.shape[1] != d_s or s.shape[0] == 0:
            raise ValueError(f"contexts must have shape (N, {d_s})" + (" or (N,)" if d_s == 1 else "")
                             + f" with N >= 1; got shape {np.shape(contexts)}")
        if not np.all(np.isfinite(s)):
            raise ValueError("contexts must be finite")
        return s

    # -- the distribution --------------------------------------------------------------------------------
    def mean(self, contexts) -> np.ndarray:
        """The mean a + A s for each context. contexts: (N, d_s) or (N,); returns (N, d_ω)."""
        s = self.as_contexts(contexts)
        return self.a + s @ self.A.T

    def clip(self, omegas) -> np.ndarray:
        """Clip parameter vectors (..., d_ω) to the bounds (unchanged without bounds)."""
        omegas = np.asarray(omegas, dtype=float)
        if omegas.ndim == 0 or omegas.shape[-1] != self.dim_omega:
            raise ValueError(f"omegas must have {self.dim_omega} values per vector (d_ω); got shape {omegas.shape}")
        if self.lower is None:
            return omegas.copy()
        if self._has_handover_bounds():
            return params.clip_to_bounds(omegas)
        return np.clip(omegas, self.lower, self.upper)

    def _has_handover_bounds(self) -> bool:
        return (self.dim_omega == params.DIM and np.array_equal(self.lower, params.LOWER)
                and np.array_equal(self.upper, params.UPPER))

    def sample(self, contexts, rng: np.random.Generator | int) -> np.ndarray:
        """Draw one ω per context, clipped to the bounds when the policy has them.

        contexts: (N, d_s) or (N,); rng: a numpy Generator (or an int seed). Returns (N, d_ω).
        """
        if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
            rng = np.random.default_rng(params.validate_seed(rng, "rng"))
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator or an int seed >= 0; got {type(rng).__name__}")
        mu = self.mean(contexts)
        noise = rng.standard_normal(mu.shape)
        return self.clip(mu + noise @ self._chol.T)

    def log_prob(self, omegas, contexts) -> np.ndarray:
        """log N(ω | a + A s, Σ) of the unclipped Gaussian. omegas: (N, d_ω); contexts: (N, d_s) or (N,).

        Returns (N,) log densities (in the log of 1 / the product of the parameters' units).
        """
        mu = self.mean(contexts)
        omegas = np.asarray(omegas, dtype=float)
        if omegas.ndim == 1 and omegas.size == self.dim_omega:
            omegas = omegas.reshape(1, -1)
        if omegas.shape != mu.shape:
            raise ValueError(f"omegas must have shape {mu.shape} (one per context); got shape {omegas.shape}")
        # Solve with the Cholesky factor instead of inverting Σ: stable and half the work.
        z = np.linalg.solve(self._chol, (omegas - mu).T)
        log_det = 2.0 * np.sum(np.log(np.diag(self._chol)))
        return -0.5 * (np.sum(z * z, axis=0) + log_det + self.dim_omega * np.log(2.0 * np.pi))

    # -- copies and storage ------------------------------------------------------------------------------
    def copy(self) -> LinearGaussianPolicy:
        """An independent copy (no arrays shared)."""
        return LinearGaussianPolicy(self.a, self.A, self.Sigma, self.lower, self.upper)

    def to_dict(self) -> dict[str, Any]:
        """The policy as plain lists and floats, ready for ``json.dump``."""
        return {
            "a": self.a.tolist(),
            "A": self.A.tolist(),
            "Sigma": self.Sigma.tolist(),
            "lower": None if self.lower is None else self.lower.tolist(),
            "upper": None if self.upper is None else self.upper.tolist(),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LinearGaussianPolicy:
        """Rebuild a policy written by :meth:`to_dict` (validated like the constructor)."""
        missing = [key for key in ("a", "A", "Sigma") if key not in data]
        if missing:
            raise ValueError(f"a policy needs the keys a, A, Sigma (and optionally lower, upper); missing: "
                             f"{', '.join(missing)}")
        return cls(data["a"], data["A"], data["Sigma"], data.get("lower"), data.get("upper"))

    @classmethod
    def initial(cls, std: str = "paper") -> LinearGaussianPolicy:
        """The paper's initial handover policy (Sec. 4.1), in the paper's units (mm for d_min, d_max).

        a = (2.75, 275, 450, 275, 2.5, 200, 600), A = 0 (7x1), Σ = diag(0.5², 50², 75², 50², 0.5², 50², 150²),
        with the safe bounds of :mod:`handover_tutorial.params`. The context is the hand speed s in m/s.
        std: ``"paper"``, or ``"authors"`` for the wider Σ of the authors' code around the same mean
        (:data:`handover_tutorial.params.INITIAL_STDS`).
        """
        if std not in params.INITIAL_STDS:
            raise ValueError(f"initial std = {std!r} is not one of {', '.join(params.INITIAL_STD_KINDS)}")
        return cls(params.INITIAL_MEAN, np.zeros((params.DIM, 1)), np.diag(params.INITIAL_STDS[std] ** 2),
                   params.LOWER, params.UPPER)

    def __repr__(self) -> str:
        return (f"LinearGaussianPolicy(d_ω={self.dim_omega}, d_s={self.dim_context}, "
                f"bounds={'yes' if self.lower is not None else 'no'})")
