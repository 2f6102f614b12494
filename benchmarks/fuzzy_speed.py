"""Speed of the full two-layer fuzzy reward: this engine vs scikit-fuzzy, in one process.

Run: `.venv/bin/python benchmarks/fuzzy_speed.py [--phase start] [--n 100000]`. Pins BLAS to
one thread (the targets are per core) and prints a markdown table for benchmarks/RESULTS.md.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402

from cfrs.fuzzy import ScalarEvaluator, evaluate, load_phase  # noqa: E402


def best_time(fn, repeats: int) -> float:
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--phase", default="start")
    parser.add_argument("--n", type=int, default=100_000, help="batch size for this engine")
    parser.add_argument("--n-skfuzzy", type=int, default=2000, help="batch for scikit-fuzzy")
    parser.add_argument("--scalar-calls", type=int, default=20_000)
    parser.add_argument("--skfuzzy-scalar-calls", type=int, default=30)
    args = parser.parse_args()

    system = load_phase(args.phase)
    rng = np.random.default_rng(0)
    x = {n: rng.random(args.n) for n in system.inputs}
    rows = []

    for form in ("centroid", "weighted"):
        evaluate(system, x, form)  # warm up
        t = best_time(lambda f=form: evaluate(system, x, f), 7)
        rows.append((f"cfrs batched, {form}", args.n, args.n / t, 1e6 * t / args.n))
    for form in ("centroid", "weighted"):
        ev = ScalarEvaluator(system, form)
        xs = [tuple(x[n][i] for n in system.inputs) for i in range(args.scalar_calls)]

        def loop(ev=ev, xs=xs):
            for v in xs:
                ev(*v)

        t = best_time(loop, 3)
        rows.append((f"cfrs scalar, {form}", 1, args.scalar_calls / t, 1e6 * t / len(xs)))

    diffs = {}
    try:
        from cfrs.fuzzy.interop import SkfuzzyHierarchy

        warnings.simplefilter("ignore")
        sk = SkfuzzyHierarchy(system, resolution=1001)
        xs = {n: v[: args.n_skfuzzy] for n, v in x.items()}
        t = best_time(lambda: sk(**xs), 2)
        ref = sk(**xs)["reward"]
        rows.append(
            (
                "scikit-fuzzy arrays (1001-pt universe)",
                args.n_skfuzzy,
                len(ref) / t,
                1e6 * t / len(ref),
            )
        )
        ours = evaluate(system, xs).output
        diffs["exact centroid vs scikit-fuzzy (max abs)"] = float(np.abs(ours - ref).max())
        m = args.skfuzzy_scalar_calls
        t0 = time.perf_counter()
        scalar_ref = [sk(**{n: float(v[i]) for n, v in xs.items()})["reward"] for i in range(m)]
        t = time.perf_counter() - t0
        rows.append(("scikit-fuzzy scalar", 1, m / t, 1e6 * t / m))
        diffs["scalar path vs scikit-fuzzy scalar (max abs)"] = float(
            np.abs(np.array(scalar_ref) - ours[:m]).max()
        )
    except ImportError:
        print("scikit-fuzzy not installed: skipping the reference rows")
    ev_c = ScalarEvaluator(system, "centroid")
    batch = evaluate(system, {n: v[:5000] for n, v in x.items()}).output
    loop = [ev_c(*(x[n][i] for n in system.inputs))[-1] for i in range(5000)]
    diffs["scalar vs batched centroid (max abs)"] = float(np.abs(batch - np.array(loop)).max())

    print(
        f"phase {args.phase}; {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, NumPy {np.__version__}"
    )
    print()
    print("| implementation | batch | evaluations/s | us per evaluation |")
    print("|---|---:|---:|---:|")
    for name, batch_size, rate, us in rows:
        print(f"| {name} | {batch_size} | {rate:,.0f} | {us:.3f} |")
    print()
    for name, value in diffs.items():
        print(f"- {name}: {value:.2e}")


if __name__ == "__main__":
    main()
