"""DS-GMR as a transformer: observed motion to attractor path (report section 4)."""

from __future__ import annotations

import numpy as np
from scipy import linalg
from sklearn.base import BaseEstimator, TransformerMixin
from sklearn.utils.validation import check_is_fitted, validate_data

from .._doc_link import DocLinkMixin
from .._validation import fast_rows
from ._checks import as_real_array, cost_matrix, leading_feature_names, spd_cholesky

__all__ = ["AttractorTransformer"]


class AttractorTransformer(DocLinkMixin, TransformerMixin, BaseEstimator):
    """Map rows ``[x, x', x'']`` to the virtual attractor ``x_hat`` (eq. 4.0.3).

    ``x_hat = [I, Kp^{-1} Kv, Kp^{-1}] [x; x'; x'']``: the path that a
    spring-damper ``x'' = Kp (x_hat - x) - Kv x'`` (eq. 4.0.1) must follow to
    reproduce the observed motion. Fit a mixture on ``(t, x_hat)``, regress the
    attractor with GMR and drive the same spring-damper with it
    (``skpbd.control.simulate``): the DS-GMR of report section 4.

    Parameters
    ----------
    stiffness : float or array-like of shape (D, D), default=100.0
        ``Kp``, symmetric positive definite (a scalar means ``kp I``).
    damping : float, array-like of shape (D, D) or None, default=None
        ``Kv``; None uses ``(2 Kp)^{1/2}``, the ratio an LQR chooses for the
        double integrator (eq. 5.2.10, damping ratio ``1/sqrt(2)``).

    Attributes
    ----------
    n_features_in_ : int
        ``3 D``.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Only when fitted on a DataFrame with string column names.
    n_dims_ : int
        ``D``.
    stiffness_ : ndarray of shape (D, D)
    damping_ : ndarray of shape (D, D)
    coef_ : ndarray of shape (D, 3 D)
        ``[I, Kp^{-1} Kv, Kp^{-1}]``, so ``transform(X) = X @ coef_.T``.

    Examples
    --------
    >>> import numpy as np
    >>> from skpbd.control import AttractorTransformer
    >>> rows = np.array([[1.0, 0.5, -2.0]])  # D = 1: x, x', x''
    >>> AttractorTransformer(stiffness=4.0, damping=2.0).fit_transform(rows)
    array([[0.75]])
    """

    def __init__(self, stiffness: float | np.ndarray = 100.0, damping=None):
        self.stiffness = stiffness
        self.damping = damping

    def fit(self, X, y=None):
        """Check the width of ``X`` (a multiple of 3) and the gains.

        Parameters
        ----------
        X : array-like of shape (N, 3 D)
        y : ignored

        Returns
        -------
        self
        """
        X = validate_data(self, X, dtype=np.float64)
        if X.shape[1] % 3:
            raise ValueError(
                "X must have 3 D columns (rows [x, x', x'']); got "
                f"n_features = {X.shape[1]}."
            )
        d = X.shape[1] // 3
        kp = cost_matrix(
            as_real_array(self.stiffness, "stiffness"), d, "stiffness", definite=True
        )
        if self.damping is None:
            eigval, eigvec = np.linalg.eigh(kp)
            kv = (eigvec * np.sqrt(2.0 * eigval)) @ eigvec.T
        else:
            kv = as_real_array(self.damping, "damping")
            kv = kv * np.eye(d) if kv.ndim == 0 else kv
            if kv.shape != (d, d):
                raise ValueError(
                    f"damping must be a scalar or have shape ({d}, {d}); got "
                    f"shape {kv.shape}."
                )
        chol = spd_cholesky(kp, "stiffness")
        # Kp^{-1} [Kv, I] from the Cholesky factor of Kp.
        inv_part = linalg.cho_solve((chol, True), np.hstack([kv, np.eye(d)]))
        self.stiffness_ = kp
        self.damping_ = kv
        self.coef_ = np.hstack([np.eye(d), inv_part])
        self.n_dims_ = d
        return self

    def transform(self, X) -> np.ndarray:
        """Attractor rows ``x_hat`` (eq. 4.0.3).

        Parameters
        ----------
        X : array-like of shape (N, 3 D)
            Rows ``[x, x', x'']``.

        Returns
        -------
        ndarray of shape (N, D)
        """
        check_is_fitted(self)
        X = fast_rows(self, X, self.n_features_in_)
        return X @ self.coef_.T

    def get_feature_names_out(self, input_features=None) -> np.ndarray:
        """``attractor_<name>`` for each position column (``x0``, ... if unnamed).

        Parameters
        ----------
        input_features : array-like of str or None, default=None
            Names of the input columns; defaults to ``feature_names_in_`` when
            fitted on a DataFrame, else ``x0``, ``x1``, ...

        Returns
        -------
        ndarray of str objects of shape (D,)
        """
        check_is_fitted(self)
        names = leading_feature_names(self, input_features, self.n_dims_)
        return np.asarray([f"attractor_{n}" for n in names], dtype=object)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags
