"""Hot-spot kernel: label the hot boxes of a g_I map and measure each region.

Arrays in, arrays out; the wrapper :mod:`dwspipe.spots` validates inputs,
allocates the label image and the value buffer and builds the spot columns.

One raster pass over the map counts the valid (finite) boxes and the valid
boxes below the threshold, copies the valid values in raster order (what
``gI[np.isfinite(gI)]`` gives, for the pair median), lists the analysed boxes
that are not finite (``np.flatnonzero(active & ~np.isfinite(gI))``), and gives
every hot box (``g_I < threshold``; NaN compares False and is never hot) a
provisional label, merging the provisional labels of touching boxes with a
union-find whose root is always the smallest label of its set. Each row is
first swept without branches (counts, labels zeroed; LLVM vectorises it, which
a per-box branch prevents: 6 against 23 us on 128x128), then copied whole when
all its boxes are valid, searched for undefined boxes only if some are not
valid, and labelled box by box only if it holds a hot box. Provisional labels
are handed out in raster order, so a region's root is the label of its first
box in raster order; numbering the roots in increasing order gives regions
``1..n`` in the order of :func:`scipy.ndimage.label` (the raster order of each
region's first box).

A second pass over the hot boxes only, in raster order, writes the final
labels and accumulates per region the box count, the sums of the box centres
``j + 0.5`` and ``i + 0.5``, the sum of g_I and its minimum. Accumulating in
raster order is what ``np.bincount`` does (one ``+=`` per box, in input
order, from 0.0), so the sums are bit-identical to the bincount form; the
centre sums are exact in any case (multiples of 0.5). The minimum keeps the
later of two equal values, as ``np.minimum.at`` does.

Regions of fewer than ``min_boxes`` boxes are then dropped and the kept ones
renumbered ``1..m`` in the same order (a third pass over the hot boxes, only
when something is dropped).
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

__all__ = ["label_measure"]


@jit
def _find(parent, a):
    """Root of ``a``, halving the path on the way."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@jit
def _union(parent, a, b):
    """Merge the sets of ``a`` and ``b``; the smaller root becomes the root. Returns it."""
    ra = _find(parent, a)
    rb = _find(parent, b)
    if ra < rb:
        parent[rb] = ra
        return ra
    parent[ra] = rb
    return rb


@jit
def label_measure(gI, threshold, diagonal, min_boxes, active, labels, values):
    """Label hot boxes and measure the regions of one g_I map.

    Parameters
    ----------
    gI : float64 (ny, nx)
        The map; NaN is never hot.
    threshold : float
        A box is hot where ``gI < threshold``.
    diagonal : bool
        8-connectivity if True, else 4-connectivity.
    min_boxes : int
        Regions with fewer boxes are dropped (1 keeps all).
    active : bool (ny, nx) or (0, 0)
        The analysed boxes, for ``undefined`` (empty: not wanted).
    labels : int32 (ny, nx), output
        0 for cold or unobserved boxes and dropped regions, 1..m for the kept
        regions.
    values : float64 (ny * nx,) or (0,), output
        If not empty, receives the finite values of ``gI`` in raster order
        (the first ``n_valid`` entries).

    Returns
    -------
    n_regions : int
        Regions before ``min_boxes`` (what ``scipy.ndimage.label`` counts).
    counts : int64 (m,)
    sum_x, sum_y : float64 (m,)
        Sums of ``j + 0.5`` and ``i + 0.5`` over each kept region's boxes.
    sum_g, min_g : float64 (m,)
        Sum and minimum of g_I over each kept region's boxes.
    n_valid : int
        Finite boxes.
    n_hot : int
        Finite boxes below the threshold.
    undefined : int64 (u,)
        Flat indices, increasing, of the ``active`` boxes that are not finite
        (empty if ``active`` is).
    """
    ny, nx = gI.shape
    store = values.shape[0] > 0
    want_undefined = active.shape[0] > 0
    undefined = np.empty(ny * nx if want_undefined else 0, dtype=np.int64)
    n_undefined = 0
    parent = np.empty(ny * nx + 1, dtype=np.int32)
    hot = np.empty(ny * nx, dtype=np.int64)  # flat indices of the hot boxes, raster order
    n_hot_boxes = 0
    n_prov = 0
    n_valid = 0
    n_hot = 0
    for i in range(ny):
        # branch-free sweep of the row (vectorises): counts, and labels zeroed
        row = gI[i]
        row_labels = labels[i]
        row_valid = 0
        row_hot = 0
        for j in range(nx):
            g = row[j]
            fin = np.isfinite(g)
            h = g < threshold
            row_valid += fin
            n_hot += fin & h
            row_hot += h
            row_labels[j] = 0
        if store:
            # through row views: indexing values[n_valid + j] = gI[i, j] directly
            # compiled to a scalar loop (8 us more per 128x128 map, not 0.6)
            dst = values[n_valid : n_valid + nx]
            if row_valid == nx:
                for j in range(nx):
                    dst[j] = row[j]
            else:
                k = 0
                for j in range(nx):  # k <= j: the write stays in the row's slot
                    g = row[j]
                    dst[k] = g
                    k += np.isfinite(g)
        n_valid += row_valid
        if want_undefined and row_valid < nx:
            row_active = active[i]
            u = 0
            for j in range(nx):  # branch-free count first: most rows have none
                u += row_active[j] & ~np.isfinite(row[j])
            if u:
                for j in range(nx):
                    if row_active[j] and not np.isfinite(row[j]):
                        undefined[n_undefined] = i * nx + j
                        n_undefined += 1
        if row_hot == 0:
            continue
        # provisional labels of the row's hot boxes (most rows have none)
        for j in range(nx):
            if not gI[i, j] < threshold:
                continue
            hot[n_hot_boxes] = i * nx + j
            n_hot_boxes += 1
            lab = 0
            if j > 0 and labels[i, j - 1] != 0:
                lab = labels[i, j - 1]
            if i > 0:
                up = labels[i - 1, j]
                if up != 0:
                    lab = up if lab == 0 else _union(parent, lab, up)
                if diagonal:
                    if j > 0:
                        ul = labels[i - 1, j - 1]
                        if ul != 0:
                            lab = ul if lab == 0 else _union(parent, lab, ul)
                    if j + 1 < nx:
                        ur = labels[i - 1, j + 1]
                        if ur != 0:
                            lab = ur if lab == 0 else _union(parent, lab, ur)
            if lab == 0:
                n_prov += 1
                parent[n_prov] = n_prov
                lab = n_prov
            labels[i, j] = lab

    # final ids: roots numbered in increasing order (= raster order of first boxes)
    final = np.empty(n_prov + 1, dtype=np.int32)
    final[0] = 0
    n = 0
    for p in range(1, n_prov + 1):
        r = _find(parent, p)
        if r == p:
            n += 1
            final[p] = n
        else:
            final[p] = final[r]  # r < p: already numbered

    counts = np.zeros(n + 1, dtype=np.int64)
    sum_x = np.zeros(n + 1)
    sum_y = np.zeros(n + 1)
    sum_g = np.zeros(n + 1)
    min_g = np.full(n + 1, np.inf)
    for h in range(n_hot_boxes):
        f = hot[h]
        i = f // nx
        j = f - i * nx
        lab = final[labels[i, j]]
        labels[i, j] = lab
        g = gI[i, j]
        counts[lab] += 1
        sum_x[lab] += j + 0.5
        sum_y[lab] += i + 0.5
        sum_g[lab] += g
        if g <= min_g[lab]:  # noqa: PLR1730 - keeps the later of equal values (-0.0, 0.0), as np.minimum.at
            min_g[lab] = g

    m = 0
    for r in range(1, n + 1):
        if counts[r] >= min_boxes:
            m += 1
    if m < n:
        new_id = np.zeros(n + 1, dtype=np.int32)
        k = 0
        for r in range(1, n + 1):
            if counts[r] >= min_boxes:
                k += 1
                new_id[r] = k
                counts[k] = counts[r]
                sum_x[k] = sum_x[r]
                sum_y[k] = sum_y[r]
                sum_g[k] = sum_g[r]
                min_g[k] = min_g[r]
        for h in range(n_hot_boxes):
            f = hot[h]
            i = f // nx
            j = f - i * nx
            labels[i, j] = new_id[labels[i, j]]
    return (
        n,
        counts[1 : m + 1],
        sum_x[1 : m + 1],
        sum_y[1 : m + 1],
        sum_g[1 : m + 1],
        min_g[1 : m + 1],
        n_valid,
        n_hot,
        undefined[:n_undefined].copy(),
    )
