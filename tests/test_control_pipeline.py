"""End to end: GMM -> LQRImpedance as a Pipeline, and DS-GMR.

Oracles: the same gains computed by hand from ``GMM.predict`` rows and from
scipy's ARE, the report's minimal-intervention behaviour (stiff where the
demonstrations agree), and reproductions measured against the GMR distribution.
"""

import numpy as np
import pytest
from scipy import linalg
from sklearn.compose import ColumnTransformer
from sklearn.pipeline import make_pipeline

from skpbd.control import (
    AttractorTransformer,
    LQRImpedance,
    double_integrator,
    simulate,
)
from skpbd.datasets import make_demonstrations
from skpbd.mixture import GMM

N_STEPS = 200


@pytest.fixture(scope="module")
def demos():
    t, y, demos = make_demonstrations(
        n_demos=6, n_steps=N_STEPS, duration=2.0, random_state=0
    )
    return t, y, demos


def _pipeline(horizon, dt, **kwargs):
    return make_pipeline(
        GMM(n_components=6, init_params="time", random_state=0),
        LQRImpedance(horizon=horizon, dt=dt, control_cost=1e-4, **kwargs),
    )


@pytest.mark.parametrize("horizon", ["infinite", "finite"])
def test_pipeline_transform_returns_gains(demos, horizon):
    t, y, _ = demos
    dt = t[1] - t[0]
    pipe = _pipeline(horizon, dt, feedforward=True).fit(t[:, None], y)
    tq = t[:N_STEPS, None]
    out = pipe.transform(tq)
    assert out.shape == (N_STEPS, 2 * 4 + 2)
    assert np.isfinite(out).all()
    # the same as feeding GMR's mean and covariance by hand
    mean, cov = pipe[0].predict(tq, return_cov=True)
    rows = np.hstack([mean, cov.reshape(N_STEPS, -1)])
    np.testing.assert_array_equal(
        out,
        LQRImpedance(horizon=horizon, dt=dt, control_cost=1e-4, feedforward=True)
        .fit(rows)
        .transform(rows),
    )
    assert list(pipe.get_feature_names_out()[:2]) == [
        "stiffness_y0_y0",
        "stiffness_y0_y1",
    ]
    if horizon == "infinite":  # against scipy's ARE on a few rows
        a, b = double_integrator(2)
        for i in (0, 57, 120):
            q = linalg.block_diag(np.linalg.inv(cov[i]), np.zeros((2, 2)))
            k = b.T @ linalg.solve_continuous_are(a, b, q, 1e-4 * np.eye(2)) / 1e-4
            np.testing.assert_allclose(
                out[i, :8], np.r_[k[:, :2].ravel(), k[:, 2:].ravel()], rtol=1e-9
            )


def test_pipeline_pandas_output(demos):
    pd = pytest.importorskip("pandas")
    t, y, _ = demos
    pipe = _pipeline("infinite", 0.01).set_output(transform="pandas")
    out = pipe.fit(t[:, None], y).transform(t[:N_STEPS, None])
    assert isinstance(out, pd.DataFrame)
    assert out.shape == (N_STEPS, 8)
    assert out.columns[-1] == "damping_y1_y1"


def test_minimal_intervention_stiff_at_via_points(demos):
    """The demonstrations agree at s = 0, 1/2, 1 and spread at 1/4, 3/4: the
    stiffness follows the precision."""
    t, y, _ = demos
    pipe = _pipeline("infinite", 0.01).fit(t[:, None], y)
    kp = pipe[-1].gains(pipe[0].transform(t[:N_STEPS, None])).stiffness
    trace = np.trace(kp, axis1=1, axis2=2)
    via, spread = trace[[0, 100, 199]], trace[[50, 150]]
    assert via.min() > 1.5 * spread.max()


@pytest.mark.parametrize("horizon", ["infinite", "finite"])
def test_perturbed_reproduction_stays_in_demonstrated_variability(demos, horizon):
    t, y, _ = demos
    dt = t[1] - t[0]
    pipe = _pipeline(horizon, dt, feedforward=True).fit(t[:, None], y)
    tq = t[:N_STEPS, None]
    mean, cov = pipe[0].predict(tq, return_cov=True)
    kp, kv, ff = pipe[-1].gains(pipe[0].transform(tq))
    push = np.zeros((N_STEPS, 2))
    push[60:70] = [30.0, 0.0]  # 0.1 s push of 30 m/s^2
    free = simulate(mean, kp, kv, dt=dt, feedforward=ff)
    pushed = simulate(mean, kp, kv, dt=dt, feedforward=ff, perturbation=push)
    err = pushed.position - mean
    maha = np.sqrt(np.einsum("ti,tij,tj->t", err, np.linalg.inv(cov), err))
    assert maha.max() < 2.0
    assert np.abs(pushed.position - free.position)[60:90].max() > 0.02  # it moved
    # and it recovers: the push is forgotten by the end
    assert np.abs(pushed.position - free.position)[-20:].max() < 1e-3


def test_ds_gmr_reproduces_the_demonstrations(demos):
    """Section 4: attractor rows from [x, x', x''], GMM/GMR on (t, x_hat), the
    spring-damper driven by the regressed attractor."""
    t, _, demo_list = make_demonstrations(
        n_demos=6, n_steps=N_STEPS, duration=2.0, noise=0.0, random_state=0
    )
    dt = t[1] - t[0]
    rows = []
    for d in demo_list:
        vel = np.gradient(d, dt, axis=0)
        rows.append(np.hstack([d, vel, np.gradient(vel, dt, axis=0)]))
    rows = np.vstack(rows)
    attractor = AttractorTransformer(stiffness=100.0).fit(rows)
    x_hat = attractor.transform(rows)
    gmm = GMM(n_components=12, init_params="time", random_state=0)
    ref = gmm.fit(t[:, None], x_hat).predict(t[:N_STEPS, None])
    avg = np.mean(demo_list, axis=0)
    repro = simulate(
        ref,
        attractor.stiffness_,
        attractor.damping_,
        dt=dt,
        x0=avg[0],
        dx0=np.gradient(avg, dt, axis=0)[0],
    )
    spread = np.std(demo_list, axis=0).max()
    assert np.abs(repro.position - avg).max() < 0.2 * spread
    # The same flow as one Pipeline: time passed through, attractor computed.
    pipe = make_pipeline(
        ColumnTransformer(
            [
                ("t", "passthrough", [0]),
                ("attractor", AttractorTransformer(stiffness=100.0), slice(1, 7)),
            ]
        ),
        GMM(n_components=12, init_params="time", random_state=0),
    )
    pipe.fit(np.column_stack([t, rows]))
    cond = pipe[-1].condition(t[:N_STEPS, None], [0])
    np.testing.assert_allclose(cond.mean, ref, rtol=0, atol=1e-10)
