"""Peak memory of a GMM fit against scikit-learn's GaussianMixture (issue 2).

Run from the repository root::

    python benchmarks/bench_gmm_memory.py

Each fit (K=10, full covariance, k-means initialization, 3 EM iterations) runs in
its own subprocess under ``tracemalloc`` (numpy reports its buffers to it). The
data are made before tracing starts, so the peak is the working memory of the
fit beyond the input. A peak that grows as O(N K) shows as a constant number of
bytes per sample per component across N; the D sweep shows how that constant
depends on D (one array of per-sample, per-component D x D matrices alone would
cost 8 D^2 bytes per sample per component).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tracemalloc
import warnings

import numpy as np

K = 10
SIZES = [(100_000, 3), (300_000, 3), (1_000_000, 3), (100_000, 6), (100_000, 12)]


def child(n: int, d: int, impl: str) -> None:
    """Fit once under tracemalloc and print the peak as JSON."""
    from bench_gmm import mixture_data
    from sklearn.mixture import GaussianMixture

    from skpbd.mixture import GMM

    warnings.simplefilter("ignore")  # 3 iterations with tol=0 never converge
    X = mixture_data(n, d, np.random.default_rng(0))
    cls = GMM if impl == "ours" else GaussianMixture
    est = cls(n_components=K, max_iter=3, tol=0.0, random_state=0)
    tracemalloc.start()
    est.fit(X)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    print(json.dumps({"peak": peak}))


def peak_bytes(n: int, d: int, impl: str) -> int:
    out = subprocess.run(
        [sys.executable, __file__, "--child", str(n), str(d), impl],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    return json.loads(out.strip().splitlines()[-1])["peak"]


def main() -> None:
    print(f"Peak traced memory of fit, K={K}, 3 EM iterations, beyond the input data")
    print(
        f"{'N':>9} {'D':>3} {'input MB':>9} | {'ours MB':>8} {'B/(N K)':>8} "
        f"{'B/(N K D)':>9} | {'sklearn MB':>10} {'B/(N K)':>8}"
    )
    for n, d in SIZES:
        ours, theirs = peak_bytes(n, d, "ours"), peak_bytes(n, d, "sklearn")
        print(
            f"{n:>9} {d:>3} {8 * n * d / 1e6:>9.1f} | {ours / 1e6:>8.1f} "
            f"{ours / (n * K):>8.1f} {ours / (n * K * d):>9.1f} | "
            f"{theirs / 1e6:>10.1f} {theirs / (n * K):>8.1f}"
        )


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        child(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
    else:
        main()
