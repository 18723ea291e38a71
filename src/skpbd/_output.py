"""A ``transform`` that skips scikit-learn's ``set_output`` wrapper when idle.

scikit-learn wraps every transformer's ``transform`` so that ``set_output``
can turn its ndarray into a DataFrame. The wrapper looks the configuration up
on every call, about 3 microseconds, which is a twentieth of a control tick
(``TPGMM.transform`` of one query, then ``LQRImpedance.gains``).
:func:`lean_transform` puts a dispatcher in front of the wrapped method: when
neither the estimator nor the global configuration asks for a container, it
calls the undecorated method and returns its ndarray; otherwise it calls the
wrapped method, so containers behave exactly as scikit-learn makes them.

The per-estimator setting is read from where ``set_output`` stores it, an
attribute that is not public API. :data:`_READABLE` records, once at import,
whether ``set_output`` still stores it there; if not (a future scikit-learn),
every call takes the wrapped path: slower, never wrong.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

from sklearn import get_config
from sklearn.base import BaseEstimator, TransformerMixin

_CONFIG_ATTRIBUTE = "_sklearn_output_config"


class _Probe(TransformerMixin, BaseEstimator):
    def transform(self, X):
        return X

    def get_feature_names_out(self, input_features=None):
        return input_features


def _config_is_readable() -> bool:
    """Whether ``set_output`` stores the container in :data:`_CONFIG_ATTRIBUTE`."""
    probe = _Probe().set_output(transform="pandas")
    return vars(probe).get(_CONFIG_ATTRIBUTE, {}).get("transform") == "pandas"


_READABLE = _config_is_readable()


def plain_output(estimator) -> bool:
    """True when ``estimator.transform`` must return its plain ndarray.

    The estimator's own ``set_output`` setting wins over the global
    ``transform_output``, as in scikit-learn.
    """
    if not _READABLE:
        return False
    config = vars(estimator).get(_CONFIG_ATTRIBUTE)
    if config and "transform" in config:
        return config["transform"] == "default"
    return get_config()["transform_output"] == "default"


def lean_transform(wrapped: Callable) -> Callable:
    """The dispatcher described in the module notes, for a wrapped ``transform``.

    Parameters
    ----------
    wrapped : callable
        A class's ``transform`` as scikit-learn's ``set_output`` machinery left
        it (its ``__wrapped__`` is the undecorated method). Without
        ``__wrapped__`` it is returned unchanged.

    Returns
    -------
    callable
        To assign back to the class; its signature is the undecorated method's,
        so metadata routing (``set_transform_request``) sees the same arguments.
    """
    raw = getattr(wrapped, "__wrapped__", None)
    if raw is None:
        return wrapped

    @functools.wraps(raw)
    def transform(self, X, *args, **kwargs):
        if plain_output(self):
            return raw(self, X, *args, **kwargs)
        return wrapped(self, X, *args, **kwargs)

    return transform
