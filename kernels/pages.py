"""Touch the memory pages of an array (pre-faulting memory-mapped frames)."""

from ._jit import jit


@jit
def touch_pages(flat, step):
    """Sum every ``step``-th element of the 1-D array ``flat`` (the sum is meaningless:
    the point is that reading one element per page maps every page). Releases the GIL."""
    acc = 0
    for i in range(0, flat.shape[0], step):
        acc += flat[i]
    return acc
