"""The lean ``transform`` dispatcher keeps set_output's behaviour.

It is skpbd._validation.FastTransformMixin, applied one way: to every class
that inherits from it and defines ``transform``.
"""

import inspect
import pickle

import numpy as np
import pandas as pd
import pytest
import sklearn
from sklearn.base import clone

from skpbd import _validation as _output
from skpbd.datasets import make_tp_demonstrations
from skpbd.frames import project
from skpbd.mixture import GMM, TPGMM


@pytest.fixture(scope="module")
def models():
    data = make_tp_demonstrations(n_demos=4, n_steps=60, random_state=0)
    tp = TPGMM(3, random_state=0).fit(data.X, project(data.y, data.frames))
    gmm = GMM(3, init_params="time", random_state=0).fit(data.X, data.y)
    return tp, gmm, data.X[:5], data.situations[0]


def _transform(est, X, frames):
    return est.transform(X, frames) if isinstance(est, TPGMM) else est.transform(X)


def test_scikit_learn_still_stores_the_config_where_we_read_it():
    assert _output._READABLE


@pytest.mark.parametrize("which", [0, 1])
@pytest.mark.parametrize("n_rows", [1, 5])
def test_containers_follow_estimator_and_global_config(models, which, n_rows):
    est = models[which]
    X, frames = models[2][:n_rows], models[3]
    plain = _transform(est, X, frames)
    assert type(plain) is np.ndarray
    names = list(est.get_feature_names_out())
    try:
        est.set_output(transform="pandas")
        frame = _transform(est, X, frames)
        assert isinstance(frame, pd.DataFrame) and list(frame.columns) == names
        np.testing.assert_array_equal(frame.to_numpy(), plain)
        # a pickled copy keeps the estimator's setting
        copy = pickle.loads(pickle.dumps(est))
        assert isinstance(_transform(copy, X, frames), pd.DataFrame)
        est.set_output(transform="default")
        with sklearn.config_context(transform_output="pandas"):
            # the estimator's own "default" wins over the global setting
            assert type(_transform(est, X, frames)) is np.ndarray
    finally:
        vars(est).pop(_output._CONFIG_ATTRIBUTE, None)
    with sklearn.config_context(transform_output="pandas"):
        frame = _transform(est, X, frames)
        assert isinstance(frame, pd.DataFrame)
        np.testing.assert_array_equal(frame.to_numpy(), plain)
    assert type(_transform(est, X, frames)) is np.ndarray


def test_clone_keeps_the_container(models):
    tp = clone(models[0]).set_output(transform="pandas")
    fitted = clone(tp)
    assert vars(fitted)[_output._CONFIG_ATTRIBUTE] == {"transform": "pandas"}


def test_unreadable_config_falls_back_to_the_wrapper(models, monkeypatch):
    """If a future scikit-learn stored the setting elsewhere, every call takes
    scikit-learn's wrapper: containers still appear, only slower."""
    tp, _, X, frames = models
    monkeypatch.setattr(_output, "_READABLE", False)
    assert not _output.plain_output(tp)
    with sklearn.config_context(transform_output="pandas"):
        assert isinstance(tp.transform(X[:1], frames), pd.DataFrame)
    assert type(tp.transform(X[:1], frames)) is np.ndarray


def test_signature_and_routing_see_the_undecorated_method():
    params = list(inspect.signature(TPGMM.transform).parameters)
    assert params == ["self", "X", "frames"]
    assert TPGMM.transform.__doc__.startswith("GMR mean and covariance")
    with sklearn.config_context(enable_metadata_routing=True):
        est = TPGMM().set_transform_request(frames=True)
        assert est.get_metadata_routing().transform.requests == {"frames": True}


def test_every_mixture_transform_has_the_dispatcher_in_front():
    from skpbd.mixture import MFA, WrappedGMM
    from skpbd.mixture._em import BaseMixture

    for cls in (BaseMixture, GMM, MFA, WrappedGMM, TPGMM):
        code = cls.transform.__code__
        assert code.co_filename.endswith("_validation.py"), cls
        assert cls.transform.__wrapped__.__code__.co_name == "transform"


def test_without_wrapped_attribute_the_method_is_kept():
    def method(self, X):
        return X

    assert _output._lean_transform(method) is method
