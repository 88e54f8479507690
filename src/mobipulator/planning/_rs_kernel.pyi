"""Type stub of the optional C kernel (src/mobipulator/planning/_rs_kernel.c)."""

TOL: float

def path_lengths(q0: object, q1: object, radius: float, out: object, /) -> None:
    """Shortest Reeds-Shepp lengths in m from the poses in q0 to those in q1 into out.

    q0, q1: C-contiguous float64 buffers of n or 1 poses (x, y, theta) in m, m, rad; out: a
    writable float64 buffer of n; radius in m, > 0. Poses must be finite.
    """

def shortest_and_cheapest(
    x: float, y: float, phi: float, reverse_weight: float, cusp_weight: float, gear_tol: float, /
) -> tuple[int, tuple[float, ...], int, tuple[float, ...]]:
    """(index, parameters) of the first shortest and the first cheapest candidate word for the
    goal (x, y, phi) in the start frame, all in units of r."""

def words(
    x0: float,
    y0: float,
    th0: float,
    x1: float,
    y1: float,
    th1: float,
    radius: float,
    cusp_cost: float,
    gear_tol: float,
    /,
) -> tuple[int, tuple[float, ...], int, tuple[float, ...]]:
    """reeds_shepp.shortest_and_cheapest_words from pose 0 to pose 1 (m, m, rad): (index,
    signed lengths in m) of the first shortest and the first cheapest candidate word, the
    cheapest under cusp_cost m per cusp (no reversing weight)."""

def heuristic(
    T: object,
    ks: object,
    a: float,
    goal_q: object,
    hcost: object,
    radius: float,
    cost_per_m: float,
    hmin: object,
    order: object,
    /,
) -> None:
    """The search planner's cost-to-go (search._Run.heuristic) of n robot poses.

    T: 3 * n float64 robot poses; ks: n int64 shape nodes; a: [m] rear-axle offset; goal_q:
    3 * m float64 goal rear-axle poses; hcost: m float64 per shape node (regrasp costs);
    H = hcost[ks] + cost_per_m * Reeds-Shepp lengths; its row minima into hmin (n float64),
    each row's stable argsort into order (n * m int64).
    """
