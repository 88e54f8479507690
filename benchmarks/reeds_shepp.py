"""Reeds-Shepp shortest-path lengths: mobipulator against OMPL 2.0.1 and rsplan, same queries.

Usage:
    .venv/bin/python benchmarks/reeds_shepp.py [--n 10000] [--repeats 9] [--seed 1]

Queries: start at the origin frame of a random pose, goal offset uniform in a square of
+-5 turning radii, both headings uniform; r = 1 m (every implementation scales exactly with r).
OMPL is given its best case: its states are allocated and set before timing, only
``distance()`` is timed. rsplan is pure Python and about 100x slower, so it runs on the first
``--n-rsplan`` queries only (against OMPL on the same queries), with ``length_tolerance=0``
(its default 2.0 m prefers fewer segments over the shortest path).

Robust to machine load: every repeat times each implementation back to back with OMPL (the
order of the pair alternates between repeats), and the ratio reported is the median over the
repeats of the per-repeat ratios, so load that changes between repeats hits both sides of a
ratio alike. Ratios are given for wall time and for CPU time of the process (which excludes
time the scheduler gave to other processes). Prints a markdown table and the largest length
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


def timed(fn: Callable[[], object]) -> tuple[float, float, object]:
    """Wall and CPU seconds of one call, and its result."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - w, time.process_time() - c, out


def paired(
    ours: Callable[[], object], ompl: Callable[[], object], flip: bool
) -> tuple[float, float, float, float, object]:
    """Time ``ours`` and ``ompl`` back to back (ompl first unless flip): wall and CPU seconds
    of ours, wall and CPU ratios ompl / ours, and ours' result."""
    if flip:
        w, c, out = timed(ours)
        wo, co, _ = timed(ompl)
    else:
        wo, co, _ = timed(ompl)
        w, c, out = timed(ours)
    return w, c, wo / w, co / c, out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=10_000, help="number of queries")
    parser.add_argument("--n-rsplan", type=int, default=1_000, help="queries given to rsplan")
    parser.add_argument("--repeats", type=int, default=9, help="repeats; medians are reported")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if args.n < 1 or args.repeats < 1 or not 0 < args.n_rsplan <= args.n:
        parser.error("need --n >= 1, --repeats >= 1 and 0 < --n-rsplan <= --n")

    import ompl.base as ob
    import rsplan

    r = 1.0
    n = args.n
    nr = args.n_rsplan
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

    def ompl_all() -> list[float]:
        return [dist(a, b) for a, b in zip(sa, sb, strict=True)]

    def ompl_rsplan_share() -> list[float]:
        return [dist(a, b) for a, b in zip(sa[:nr], sb[:nr], strict=True)]

    def run_rsplan() -> list[float]:
        out = []
        for a, b in zip(l0[:nr], l1[:nr], strict=True):
            p = rsplan.path(tuple(a), tuple(b), r, 0.0, 10.0 * r, length_tolerance=0.0)
            out.append(sum(abs(s.length) for s in p.segments))
        return out

    ompl_name = "OMPL 2.0.1 distance() (Python binding)"
    rsplan_name = "rsplan 1.0.10 path(length_tolerance=0)"
    runs: dict[str, tuple[Callable[[], object], Callable[[], object], int]] = {
        "mobipulator path_lengths (batch, C kernel)": (
            lambda: rs.path_lengths(q0, q1, r, backend="c"),
            ompl_all,
            n,
        ),
        "mobipulator path_lengths (batch, numpy kernel)": (
            lambda: rs.path_lengths(q0, q1, r, backend="numpy"),
            ompl_all,
            n,
        ),
        "mobipulator path_costs (batch, weighted)": (
            lambda: rs.path_costs(q0, q1, r, reverse_cost_per_m=1.0, cusp_cost=0.5),
            ompl_all,
            n,
        ),
        "mobipulator distance (scalar)": (
            lambda: [rs.distance(a, b, r) for a, b in zip(l0, l1, strict=True)],
            ompl_all,
            n,
        ),
        "mobipulator shortest_path (scalar)": (
            lambda: [rs.shortest_path(a, b, r).length for a, b in zip(l0, l1, strict=True)],
            ompl_all,
            n,
        ),
        rsplan_name: (run_rsplan, ompl_rsplan_share, nr),
    }
    if "c" not in rs.BATCH_BACKENDS:
        print("the C kernel is not built (pip install -e . with gcc); its row is left out")
        del runs["mobipulator path_lengths (batch, C kernel)"]
    rsplan_repeats = max(1, args.repeats // 3)

    ompl_wall: list[float] = []
    per_query: dict[str, list[float]] = {k: [] for k in runs}
    ratio_wall: dict[str, list[float]] = {k: [] for k in runs}
    ratio_cpu: dict[str, list[float]] = {k: [] for k in runs}
    results: dict[str, object] = {}
    ompl_all()  # warm up both sides once
    for backend in rs.BATCH_BACKENDS:
        rs.path_lengths(q0, q1, r, backend=backend)
    for rep in range(args.repeats):
        wo, _, res = timed(ompl_all)
        ompl_wall.append(wo / n)
        results[ompl_name] = res
        for name, (fn, peer, m) in runs.items():
            if name == rsplan_name and rep >= rsplan_repeats:
                continue
            w, _c, rw, rc, results[name] = paired(fn, peer, flip=rep % 2 == 1)
            per_query[name].append(w / m)
            ratio_wall[name].append(rw)
            ratio_cpu[name].append(rc)

    print(
        f"{n} queries (rsplan: first {nr}, {rsplan_repeats} repeats), r = {r} m, seed "
        f"{args.seed}, {args.repeats} repeats, each implementation paired with OMPL; "
        f"Python {platform.python_version()}, numpy {np.__version__}, {platform.machine()}; "
        f"default batch backend: {rs.BATCH_BACKEND}"
    )
    print()
    print(
        "| implementation | per query (us, median) | throughput vs OMPL, wall "
        "(median of per-repeat ratios) | same, CPU time | per-repeat wall ratios |"
    )
    print("|---|---:|---:|---:|---|")
    print(f"| {ompl_name} | {statistics.median(ompl_wall) * 1e6:.3f} | 1 | 1 | |")
    for name in runs:
        spread = " ".join(f"{x:.2f}" for x in ratio_wall[name])
        print(
            f"| {name} | {statistics.median(per_query[name]) * 1e6:.3f} "
            f"| {statistics.median(ratio_wall[name]):.2f}x "
            f"| {statistics.median(ratio_cpu[name]):.2f}x | {spread} |"
        )

    ompl_len = np.array(results[ompl_name])
    ours = np.array(results["mobipulator shortest_path (scalar)"])
    batches = {k: np.asarray(v) for k, v in results.items() if "path_lengths" in k}
    theirs_rsplan = np.array(results[rsplan_name])
    print()
    shorter = ours < ompl_len - 1e-9 * (1 + ompl_len)
    longer = ours > ompl_len + 1e-9 * (1 + ompl_len)
    print(
        f"ours shorter than OMPL on {shorter.sum()} queries, longer on {longer.sum()}; "
        f"largest OMPL/ours ratio {np.max(ompl_len / np.maximum(ours, 1e-300)):.4f}"
    )
    for name, batch in batches.items():
        print(f"{name} vs scalar: max |difference| {np.max(np.abs(batch - ours)):.3g} m")
    d = theirs_rsplan - ours[:nr]
    print(
        f"rsplan longer than ours on {(d > 1e-9).sum()} of {nr} queries "
        f"(max {d.max():.3g} m), shorter on {(d < -1e-9).sum()}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
