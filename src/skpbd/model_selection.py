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

    Examples
    --------
    >>> from sklearn.model_selection import GridSearchCV
    >>> from skpbd import GMM, bic_scorer
    >>> from skpbd.datasets import make_demonstrations
    >>> t, y, _ = make_demonstrations(n_demos=4, n_steps=100, random_state=0)
    >>> search = GridSearchCV(GMM(init_params="time", random_state=0),
    ...                       {"n_components": [2, 4, 6]}, scoring=bic_scorer, cv=2)
    >>> search.fit(t[:, None], y).best_params_["n_components"] in (2, 4, 6)
    True
    >>> gmm = GMM(4, random_state=0).fit(t[:, None], y)
    >>> bool(bic_scorer(gmm, t[:, None], y) == -gmm.bic(t[:, None], y))
    True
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

    Examples
    --------
    >>> from skpbd import GMM, aic_scorer
    >>> from skpbd.datasets import make_demonstrations
    >>> t, y, _ = make_demonstrations(n_demos=4, n_steps=100, random_state=0)
    >>> gmm = GMM(4, random_state=0).fit(t[:, None], y)
    >>> bool(aic_scorer(gmm, t[:, None], y) == -gmm.aic(t[:, None], y))
    True
    """
    return _negated(estimator, X, y, "aic")
