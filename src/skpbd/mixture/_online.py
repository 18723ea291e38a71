"""Step sizes and running statistics of stepwise (online) EM.

Stepwise EM (Cappé & Moulines, 2009; Sato & Ishii, 2000; report §2) keeps a
running average ``S`` of per-sample sufficient statistics (:mod:`._stats`) and
moves it, for every chunk of data, towards the chunk's statistics ``s`` computed
in one E-step with the current parameters: ``S <- (1 - rho_t) S + rho_t s``, then
runs the usual M-step on ``S``. With ``rho_t = (t + t0) ** -kappa``,
``0.5 < kappa <= 1``, the iterates converge to a maximum of the likelihood of the
stream (``kappa = 1``, ``t0 = 1`` is the plain running mean of the chunks'
statistics); a floor on ``rho_t`` forgets old chunks geometrically, which lets a
model follow a skill that drifts.
"""

from __future__ import annotations

from .._validation import check_real
from ._stats import scale


def check_schedule(estimator) -> None:
    """Validate ``learning_decay``, ``learning_offset`` and ``forgetting``.

    Raises
    ------
    ValueError
        Naming the parameter: ``learning_decay`` outside (0.5, 1] (the step sizes
        must sum to infinity and their squares must not), ``learning_offset``
        below 1, ``forgetting`` outside [0, 1).
    """
    kappa = check_real(estimator.learning_decay, "learning_decay", low=0.5, strict=True)
    if kappa > 1.0:
        raise ValueError(f"learning_decay must be in (0.5, 1]; got {kappa!r}.")
    check_real(estimator.learning_offset, "learning_offset", low=1.0)
    floor = check_real(estimator.forgetting, "forgetting", low=0.0)
    if floor >= 1.0:
        raise ValueError(
            f"forgetting must be in [0, 1): 1 would discard all but the last chunk; "
            f"got {floor!r}."
        )


def step_size(estimator, t: int) -> float:
    """``rho_t = max((t + learning_offset) ** -learning_decay, forgetting)``.

    Parameters
    ----------
    estimator : BaseMixture
        Holds the schedule parameters.
    t : int
        Chunks seen so far (``t >= 1`` when a step is taken).

    Returns
    -------
    float in (0, 1]
    """
    rho = (t + estimator.learning_offset) ** -estimator.learning_decay
    return min(1.0, max(rho, estimator.forgetting))


def per_sample(stats, n_samples: int):
    """A chunk's statistics as averages over its samples (counts sum to one)."""
    return scale(stats, 1.0 / n_samples)
