"""Information-criterion scorers for choosing K with ``GridSearchCV``.

``GridSearchCV(GMM(), {"n_components": [...]}, scoring=bic_scorer)`` keeps the K
with the lowest BIC on the held-out folds. The scorers also accept a ``Pipeline``:
they find its last step that has a ``bic`` method (the mixture), push ``X`` through
the steps before it, and score there, so the mixture need not be the last step
(``make_pipeline(StandardScaler(), GMM(), LQRImpedance())``).
"""

from __future__ import annotations

from sklearn.pipeline import Pipeline

__all__ = ["aic_scorer", "bic_scorer"]


def _mixture_and_data(estimator, X):
    """The mixture inside ``estimator`` and ``X`` as that mixture sees it."""
    if not isinstance(estimator, Pipeline):
        if not hasattr(estimator, "bic"):
            raise ValueError(
                f"estimator must have a bic method (a mixture); got "
                f"{type(estimator).__name__}."
            )
        return estimator, X
    for i in range(len(estimator.steps) - 1, -1, -1):
        step = estimator.steps[i][1]
        if hasattr(step, "bic") and hasattr(step, "aic"):
            return step, (estimator[:i].transform(X) if i else X)
    raise ValueError("the Pipeline has no step with a bic method (a mixture).")


def _negated(estimator, X, y, criterion: str) -> float:
    mixture, Xt = _mixture_and_data(estimator, X)
    return -getattr(mixture, criterion)(Xt, y)


def bic_scorer(estimator, X, y=None) -> float:
    """Negative BIC of the fitted mixture on ``(X, y)``: greater is better.

    Parameters
    ----------
    estimator : fitted mixture or Pipeline containing one
    X : array-like of shape (N, n_features)
    y : array-like of shape (N,) or (N, n_outputs), default=None

    Returns
    -------
    float
    """
    return _negated(estimator, X, y, "bic")


def aic_scorer(estimator, X, y=None) -> float:
    """Negative AIC of the fitted mixture on ``(X, y)``: greater is better.

    Parameters
    ----------
    estimator : fitted mixture or Pipeline containing one
    X : array-like of shape (N, n_features)
    y : array-like of shape (N,) or (N, n_outputs), default=None

    Returns
    -------
    float
    """
    return _negated(estimator, X, y, "aic")
