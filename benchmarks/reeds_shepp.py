"""Reeds-Shepp shortest-path lengths: mobipulator against OMPL 2.0.1 and rsplan, same queries.

Usage:
    .venv/bin/python benchmarks/reeds_shepp.py [--n 10000] [--repeats 7] [--seed 1]

Queries: start at the origin frame of a random pose, goal offset uniform in a square of
+-5 turning radii, both headings uniform; r = 1 m (every implementation scales exactly with r).
Per-query time is the median over repeats of (wall time of the whole run) / (queries), each
implementation timed on the same queries in the same process, interleaved. OMPL is given its
best case: its states are allocated and set before timing, only ``distance()`` is timed. rsplan
is pure Python and about 100x slower, so it runs on the first ``--n-rsplan`` queries only, with
``length_tolerance=0`` (its default 2.0 m prefers fewer segments over the shortest path).

Prints a markdown table (per-query median, ratio to OMPL, throughput) and the largest length
differences between the implementations.
"""

from __future__ import annotations

import argparse
import math
import platform
import statistics
import sys
import time
from collections.abc import Callable

import numpy as np

from mobipulator.planning import reeds_shepp as rs


def queries(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    q0 = np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    q1 = q0 + np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
    q1[:, 2] = np.remainder(q1[:, 2] + math.pi, 2 * math.pi) - math.pi
    return q0, q1


def timed(fn: Callable[[], object], repeats: int, n: int) -> tuple[float, object]:
    """Median seconds per query over repeats, and the last result."""
    times = []
    out: object = None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) / n)
    return statistics.median(times), out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of queries")
    parser.add_argument("--n-rsplan", type=int, default=1_000, help="queries given to rsplan")
    parser.add_argument("--repeats", type=int, default=7, help="repeats; the median is kept")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if args.n < 1 or args.repeats < 1 or not 0 < args.n_rsplan <= args.n:
        parser.error("need --n >= 1, --repeats >= 1 and 0 < --n-rsplan <= --n")

    import ompl.base as ob
    import rsplan

    r = 1.0
    n = args.n
    q0, q1 = queries(n, args.seed)
    l0, l1 = q0.tolist(), q1.tolist()

    space = ob.ReedsSheppStateSpace(r)
    sa, sb = [], []
    for a, b in zip(l0, l1, strict=True):
        s = space.allocState()
        s.setXY(a[0], a[1])
        s.setYaw(a[2])
        sa.append(s)
        s = space.allocState()
        s.setXY(b[0], b[1])
        s.setYaw(b[2])
        sb.append(s)
    dist = space.distance

    runs: dict[str, Callable[[], object]] = {
        "OMPL 2.0.1 distance() (Python binding)": lambda: [
            dist(a, b) for a, b in zip(sa, sb, strict=True)
        ],
        "mobipulator shortest_path (scalar)": lambda: [
            rs.shortest_path(a, b, r).length for a, b in zip(l0, l1, strict=True)
        ],
        "mobipulator distance (scalar)": lambda: [
            rs.distance(a, b, r) for a, b in zip(l0, l1, strict=True)
        ],
        "mobipulator path_lengths (batch)": lambda: rs.path_lengths(q0, q1, r),
        "mobipulator path_costs (batch, weighted)": lambda: rs.path_costs(
            q0, q1, r, reverse_cost_per_m=1.0, cusp_cost=0.5
        ),
    }
    nr = args.n_rsplan

    def run_rsplan() -> list[float]:
        out = []
        for a, b in zip(l0[:nr], l1[:nr], strict=True):
            p = rsplan.path(tuple(a), tuple(b), r, 0.0, 10.0 * r, length_tolerance=0.0)
            out.append(sum(abs(s.length) for s in p.segments))
        return out

    per_query: dict[str, list[float]] = {k: [] for k in runs}
    results: dict[str, object] = {}
    # Interleave the implementations so that machine load hits them alike.
    for _ in range(args.repeats):
        for name, fn in runs.items():
            t, results[name] = timed(fn, 1, n)
            per_query[name].append(t)
    t_rsplan, res_rsplan = timed(run_rsplan, max(1, args.repeats // 3), nr)
    med = {k: statistics.median(v) for k, v in per_query.items()}
    med["rsplan 1.0.10 path(length_tolerance=0)"] = t_rsplan

    ompl_t = med["OMPL 2.0.1 distance() (Python binding)"]
    print(
        f"{n} queries (rsplan: first {nr}), r = {r} m, seed {args.seed}, median of "
        f"{args.repeats} interleaved repeats; Python {platform.python_version()}, "
        f"numpy {np.__version__}, {platform.machine()}"
    )
    print()
    print("| implementation | per query (us) | time vs OMPL | throughput vs OMPL |")
    print("|---|---:|---:|---:|")
    for name, t in med.items():
        print(f"| {name} | {t * 1e6:.3f} | {t / ompl_t:.2f}x | {ompl_t / t:.2f}x |")

    ompl_len = np.array(results["OMPL 2.0.1 distance() (Python binding)"])
    ours = np.array(results["mobipulator shortest_path (scalar)"])
    batch = np.asarray(results["mobipulator path_lengths (batch)"])
    theirs_rsplan = np.array(res_rsplan)
    print()
    shorter = ours < ompl_len - 1e-9 * (1 + ompl_len)
    longer = ours > ompl_len + 1e-9 * (1 + ompl_len)
    print(
        f"ours shorter than OMPL on {shorter.sum()} queries, longer on {longer.sum()}; "
        f"largest OMPL/ours ratio {np.max(ompl_len / np.maximum(ours, 1e-300)):.4f}"
    )
    print(f"batch vs scalar: max |difference| {np.max(np.abs(batch - ours)):.3g} m")
    d = theirs_rsplan - ours[:nr]
    print(
        f"rsplan longer than ours on {(d > 1e-9).sum()} of {nr} queries "
        f"(max {d.max():.3g} m), shorter on {(d < -1e-9).sum()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
