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
