"""Type stub of the optional C kernel (src/mobipulator/planning/_sheet_kernel.c)."""

ROBOT_LEN: int
PARAMS_LEN: int
MAX_LAMS: int
MAX_KIDS: int
NODE_LEN: int

def steps(
    robot: object,
    T: object,
    S: object,
    V: object,
    lam: object,
    wheel: float,
    W: object,
    dur: object,
    T1: object,
    S1: object,
    /,
) -> int:
    """sheet_track.sheet_steps: the kept rows' wheel speeds, durations and end states into W,
    dur, T1, S1 (writable float64 of 4 n, n, 3 n, 3 n); returns how many rows were kept.
    robot: ROBOT_LEN float64 (sheet_track.kernel_robot)."""

class Tree:
    """The node table, closed set and open list of one sheet-space search."""

    expansions: int
    closest: int
    size: int

    def __init__(
        self, params: object, lams: object, table: object, nx: int, ny: int, nt: int, /
    ) -> None:
        """params: PARAMS_LEN float64 (sheet_search._kernel_params); lams: 1 to MAX_LAMS
        null-space speeds [rad/s]; table: the cost-to-go grid, nx * ny * nt float64."""

    def root(self, T: object, S: object, /) -> float:
        """Add the root state and push it; its cost-to-go [m]."""

    def pop(self) -> int:
        """The next node off the open list; -2 when it is closed, -1 when the list is empty."""

    def motion(self, n: int, out: object, /) -> int:
        """Node n's parent (-1 at the root); out (11 float64): the parent's T, S, then n's
        wheel speeds [rad/s] and duration [s]."""

    def expand(self, n: int, T1: object, S1: object, /) -> int:
        """Close and count node n; -1 when its sheet is at the goal, else the number of
        children made (their end states into T1, S1: MAX_KIDS * 3 float64 each)."""

    def push(self, C: object, /) -> int:
        """Push the last expansion's children with clearance rows C (children x 11); how
        many were pushed."""

    def path(self, end: int, /) -> list[tuple[float, float, float, float, float]]:
        """(w1, w2, w3, w4, duration) of each segment from the root to node end."""

    def state(self, n: int, out: object, /) -> float:
        """Node n's T and S into out (6 float64); its cost-to-go [m]."""

    def nodes(self, out: object, /) -> int:
        """Every node's T, S, P, h, g, parent, W, dur and key into out (size x NODE_LEN
        float64); the number of nodes."""
