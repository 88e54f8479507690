"""Type stub of the optional C kernel (src/mobipulator/planning/_motion_kernel.c)."""

WORLD_LEN: int
NCOL: int

def clearances(world: object, obstacles: object, T: object, S: object, out: object, /) -> None:
    """Rows of constraints.clearance_matrix (NCOL columns) at n states into out.

    world: WORLD_LEN float64 parameters; obstacles: [count, then per obstacle K, centre x,
    centre y, bounding radius, K vertices]; T, S: n poses each; out: writable n * NCOL float64.
    """

def check(
    world: object,
    obstacles: object,
    owner: object,
    T0: object,
    S0: object,
    W: object,
    dur: object,
    modes: object,
    resolution: float,
    certify: bool,
    coarse: float,
    levels: int,
    eps: float,
    ok: object,
    exact: bool = False,
    /,
) -> int:
    """Certified validity of candidate motions: clears ok[i] for refused candidates and returns
    the number of states evaluated (see the C source). ``exact``: every obstacle clearance
    computed exactly (the same answers and counts, slower; for tests)."""

def analytic(
    world: object,
    obstacles: object,
    T0: object,
    S0: object,
    hn: object,
    hW: object,
    hdur: object,
    hmodes: object,
    Tf: object,
    Qg: object,
    pn: object,
    pk: object,
    pl: object,
    radius: float,
    wheel: float,
    resolution: float,
    coarse: float,
    levels: int,
    eps: float,
    exact: bool,
    out: object,
    /,
) -> int:
    """The search's analytic-expansion motions (regrasp heads, then Reeds-Shepp carries made in
    the kernel): out[:n] 1 where the carry ends on its goal, out[n:] 1 where the kept motion is
    valid; returns the number of states evaluated (see the C source)."""

def compose(T: object, B: object, out: object, /) -> None:
    """out[i] = se2.compose(T, B[i]): T 3 float64, B and out 3 * n float64."""

def cells(T: object, xy: float, n_heading: int, out: object, /) -> None:
    """Closed-set cells of the search (search._HybridAStar.key's x, y and heading indices) of
    n poses T (3 * n float64) into out (3 * n int64): cells of xy m, n_heading per turn."""
