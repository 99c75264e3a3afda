"""Box-wise Pearson correlation (g_I) kernels.

Arrays in, arrays out; the wrapper :mod:`dwspipe.correlate` validates inputs
and allocates every output. All kernels stream along whole image rows: for one
box row (``box`` consecutive image rows) they accumulate per-column partial
sums over the rows (four rows per sweep, a loop over columns that vectorises
without reassociating any floating-point sum), then reduce the columns of each
box. Only the columns of *active* boxes are touched: inactive boxes cost
nothing.

Work is split across ``nthreads`` threads in contiguous blocks of the box rows
that contain at least one active box, cut so that every thread gets about the
same number of active boxes (an annulus or a quadrant is balanced) and streams
through consecutive memory. Each thread owns its column buffers and writes
only the output rows of its own box rows.

Integer frames (uint8, uint16) use raw sums ``S1 = sum I``, ``S2 = sum I^2``
and ``S12 = sum I*J``, accumulated exactly in int64 (every partial sum is at
most ``box^2 * 65535^2``, below 2^63 for any box under 46341 px; the wrapper
checks). int64 was also measured faster than float64 accumulators here:
LLVM widens uint16 to int64 and multiplies with 52-bit integer multiply-adds,
avoiding int-to-float conversions. The centred moments are then finished in exact integer
arithmetic around the nearest-integer mean ``q = round(S1 / n)``,
``r = S1 - n q`` (|r| <= n/2)::

    M2  = (S2  - n q^2    - 2 q r          ) - r^2 / n
    C12 = (S12 - n qa qb  - qa rb - qb ra  ) - ra rb / n

The bracketed terms are exact int64 integers; the last term is one rounded
float64 quotient whose magnitude is at most ``sqrt(M2a M2b)`` (``|r|/n <= 1/2``
forces ``M2 >= r^2 / n`` for integer data), so g_I carries an error of a few
ulp whatever the offset, and a constant box gives ``M2 == 0`` exactly.

:func:`pair_int_fused` computes the sums of the later frame ``b`` in the same
pass as the cross sums (used by the wrapper when ``b``'s statistics are still
pending): each frame is then read once per pair instead of 1.5 times.

Float frames (float32, float64) use a per-box two-pass form: pass 1 gives the
box mean ``m`` and the box min/max (constant boxes are detected exactly);
pass 2 gives ``R = sum (I - m)`` and ``Q = sum (I - m)^2``, so that
``M2 = Q - R^2 / n``; the pair kernel accumulates ``sum (I - ma)(J - mb)`` and
subtracts ``Ra Rb / n``. Both passes run on the same box row while it sits in
cache. Any NaN pixel makes its box NaN.
"""

from __future__ import annotations

import numba
import numpy as np

from ._jit import jit

__all__ = [
    "frame_stats_int",
    "frame_stats_float",
    "pair_int",
    "pair_int_fused",
    "pair_float",
    "sum_two_frames",
]


# --------------------------------------------------------------------------- helpers


@jit
def _active_rows(active):
    """Indices of the box rows holding at least one active box."""
    ny, nx = active.shape
    rows = np.empty(ny, dtype=np.int64)
    k = 0
    for i in range(ny):
        for j in range(nx):
            if active[i, j]:
                rows[k] = i
                k += 1
                break
    return rows[:k]


@jit
def _split(rows, active, nthreads):
    """Contiguous blocks of ``rows`` with about equal numbers of active boxes, one per thread.

    Returns ``bounds`` (nthreads + 1,): thread t takes ``rows[bounds[t]:bounds[t + 1]]``.
    Contiguous blocks keep each thread streaming through consecutive memory.
    """
    nrows = rows.shape[0]
    work = np.zeros(nrows + 1, dtype=np.int64)
    for k in range(nrows):
        cnt = 0
        for j in range(active.shape[1]):
            if active[rows[k], j]:
                cnt += 1
        work[k + 1] = work[k] + cnt + 1
    bounds = np.zeros(nthreads + 1, dtype=np.int64)
    k = 0
    for t in range(1, nthreads):
        target = work[nrows] * t // nthreads
        while k < nrows and work[k] < target:
            k += 1
        bounds[t] = k
    bounds[nthreads] = nrows
    return bounds


@jit
def _runs(active_row, box, starts, stops):
    """Fill pixel-column runs ``[start, stop)`` of consecutive active boxes; return their count."""
    nx = active_row.shape[0]
    k = 0
    j = 0
    while j < nx:
        if active_row[j]:
            j0 = j
            while j < nx and active_row[j]:
                j += 1
            starts[k] = j0 * box
            stops[k] = j * box
            k += 1
        else:
            j += 1
    return k


@jit
def _zero(buf, starts, stops, nruns):
    for u in range(nruns):
        for c in range(starts[u], stops[u]):
            buf[c] = 0


@jit
def _box_sums(col, box, j0, j1, out):
    """``out[j] = sum(col[j*box:(j+1)*box])`` for ``j0 <= j < j1``."""
    ub = np.uint64(box)
    for j in range(j0, j1):
        base = np.uint64(j) * ub
        acc = col[base]
        for c in range(1, box):
            acc += col[base + np.uint64(c)]
        out[j] = acc


# Row sweeps. They take the 2-D frames, the first row ``y`` and the column run
# ``[p, e)`` and index with unsigned integers: no array views are created per
# call (each would cost reference counting) and no negative-index wraparound
# is emitted, so the column loops vectorise even for short runs.


@jit
def _sq4(f, y, p, e, s1, s2, init):
    """Column sums of I and I^2 over rows y..y+3 (exact int64); ``init`` overwrites."""
    u0 = np.uint64(y)
    u1, u2, u3 = u0 + np.uint64(1), u0 + np.uint64(2), u0 + np.uint64(3)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            v0, v1, v2, v3 = np.int64(f[u0, c]), np.int64(f[u1, c]), np.int64(f[u2, c]), np.int64(f[u3, c])
            s1[c] = (v0 + v1) + (v2 + v3)
            s2[c] = (v0 * v0 + v1 * v1) + (v2 * v2 + v3 * v3)
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            v0, v1, v2, v3 = np.int64(f[u0, c]), np.int64(f[u1, c]), np.int64(f[u2, c]), np.int64(f[u3, c])
            s1[c] += (v0 + v1) + (v2 + v3)
            s2[c] += (v0 * v0 + v1 * v1) + (v2 * v2 + v3 * v3)


@jit
def _sq1(f, y, p, e, s1, s2, init):
    u0 = np.uint64(y)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            v0 = np.int64(f[u0, c])
            s1[c] = v0
            s2[c] = v0 * v0
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            v0 = np.int64(f[u0, c])
            s1[c] += v0
            s2[c] += v0 * v0


@jit
def _dot4(a, b, y, p, e, s, init):
    """Column sums of I*J over rows y..y+3 (exact int64); ``init`` overwrites."""
    u0 = np.uint64(y)
    u1, u2, u3 = u0 + np.uint64(1), u0 + np.uint64(2), u0 + np.uint64(3)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            s[c] = (np.int64(a[u0, c]) * np.int64(b[u0, c]) + np.int64(a[u1, c]) * np.int64(b[u1, c])) + (
                np.int64(a[u2, c]) * np.int64(b[u2, c]) + np.int64(a[u3, c]) * np.int64(b[u3, c])
            )
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            s[c] += (np.int64(a[u0, c]) * np.int64(b[u0, c]) + np.int64(a[u1, c]) * np.int64(b[u1, c])) + (
                np.int64(a[u2, c]) * np.int64(b[u2, c]) + np.int64(a[u3, c]) * np.int64(b[u3, c])
            )


@jit
def _dot1(a, b, y, p, e, s, init):
    u0 = np.uint64(y)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            s[c] = np.int64(a[u0, c]) * np.int64(b[u0, c])
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            s[c] += np.int64(a[u0, c]) * np.int64(b[u0, c])


@jit
def _fused4(a, b, y, p, e, s, t1, t2, init):
    """Column sums of I*J, J and J^2 over rows y..y+3 (exact int64); ``init`` overwrites."""
    u0 = np.uint64(y)
    u1, u2, u3 = u0 + np.uint64(1), u0 + np.uint64(2), u0 + np.uint64(3)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            x0, x1, x2, x3 = np.int64(a[u0, c]), np.int64(a[u1, c]), np.int64(a[u2, c]), np.int64(a[u3, c])
            y0, y1, y2, y3 = np.int64(b[u0, c]), np.int64(b[u1, c]), np.int64(b[u2, c]), np.int64(b[u3, c])
            s[c] = (x0 * y0 + x1 * y1) + (x2 * y2 + x3 * y3)
            t1[c] = (y0 + y1) + (y2 + y3)
            t2[c] = (y0 * y0 + y1 * y1) + (y2 * y2 + y3 * y3)
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            x0, x1, x2, x3 = np.int64(a[u0, c]), np.int64(a[u1, c]), np.int64(a[u2, c]), np.int64(a[u3, c])
            y0, y1, y2, y3 = np.int64(b[u0, c]), np.int64(b[u1, c]), np.int64(b[u2, c]), np.int64(b[u3, c])
            s[c] += (x0 * y0 + x1 * y1) + (x2 * y2 + x3 * y3)
            t1[c] += (y0 + y1) + (y2 + y3)
            t2[c] += (y0 * y0 + y1 * y1) + (y2 * y2 + y3 * y3)


@jit
def _fused1(a, b, y, p, e, s, t1, t2, init):
    u0 = np.uint64(y)
    up = np.uint64(p)
    if init:
        for k in range(np.uint64(e - p)):
            c = up + k
            x0, y0 = np.int64(a[u0, c]), np.int64(b[u0, c])
            s[c] = x0 * y0
            t1[c] = y0
            t2[c] = y0 * y0
    else:
        for k in range(np.uint64(e - p)):
            c = up + k
            x0, y0 = np.int64(a[u0, c]), np.int64(b[u0, c])
            s[c] += x0 * y0
            t1[c] += y0
            t2[c] += y0 * y0


@jit
def _sum_minmax(f, y, p, e, s, mn, mx):
    u0 = np.uint64(y)
    up = np.uint64(p)
    for k in range(np.uint64(e - p)):
        c = up + k
        v = np.float64(f[u0, c])
        s[c] += v
        mn[c] = min(mn[c], v)
        mx[c] = max(mx[c], v)


@jit
def _dev2(f, y, p, e, m, s1, s2):
    u0 = np.uint64(y)
    up = np.uint64(p)
    for k in range(np.uint64(e - p)):
        c = up + k
        d = f[u0, c] - m[c]
        s1[c] += d
        s2[c] += d * d


@jit
def _devdot(a, b, y, p, e, ma, mb, s):
    u0 = np.uint64(y)
    up = np.uint64(p)
    for k in range(np.uint64(e - p)):
        c = up + k
        s[c] += (a[u0, c] - ma[c]) * (b[u0, c] - mb[c])


# --------------------------------------------------------------------------- integer frames


@jit(parallel=True)
def frame_stats_int(frame, box, active, nthreads, q, r, m2, isd):
    """Per-box statistics of an integer frame, only where ``active``.

    Parameters
    ----------
    frame : (H, W) uint8 or uint16 array
    box : box side in pixels
    active : (ny, nx) bool array of boxes to compute
    nthreads : number of threads to split the box rows over
    q : (ny, nx) int64 output, nearest-integer box mean ``round(S1 / n)``
    r : (ny, nx) int64 output, ``S1 - n q``
    m2 : (ny, nx) float64 output, ``sum (I - mean)^2`` (exactly 0 for a constant box)
    isd : (ny, nx) float64 output, ``1 / sqrt(m2)``, NaN where ``m2 == 0``

    Entries of inactive boxes are left untouched.
    """
    n = box * box
    inv_n = 1.0 / n
    ny, nx = active.shape
    width = nx * box
    rows = _active_rows(active)
    bounds = _split(rows, active, nthreads)
    for t in numba.prange(nthreads):
        c1 = np.zeros(width, dtype=np.int64)
        c2 = np.zeros(width, dtype=np.int64)
        b1 = np.zeros(nx, dtype=np.int64)
        b2 = np.zeros(nx, dtype=np.int64)
        starts = np.empty(nx, dtype=np.int64)
        stops = np.empty(nx, dtype=np.int64)
        for k in range(bounds[t], bounds[t + 1]):
            i = rows[k]
            nruns = _runs(active[i], box, starts, stops)
            y = i * box
            yend = y + box
            init = True
            while y + 4 <= yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _sq4(frame, y, p, e, c1, c2, init)
                init = False
                y += 4
            while y < yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _sq1(frame, y, p, e, c1, c2, init)
                init = False
                y += 1
            for u in range(nruns):
                j0, j1 = starts[u] // box, stops[u] // box
                _box_sums(c1, box, j0, j1, b1)
                _box_sums(c2, box, j0, j1, b2)
                _finish_stats_int(b1, b2, n, inv_n, i, j0, j1, q, r, m2, isd)


@jit
def _finish_stats_int(S1, S2, n, inv_n, i, j0, j1, q, r, m2, isd):
    """Exact centred second moment of boxes (i, j0..j1-1) around the nearest-integer mean."""
    ui = np.uint64(i)
    for jj in range(np.uint64(j0), np.uint64(j1)):
        # any integer within 1/2 (+ rounding) of the mean will do: the rest is exact
        qq = np.int64(S1[jj] * inv_n + 0.5)
        rr = S1[jj] - n * qq
        v = np.float64(S2[jj] - n * qq * qq - 2 * qq * rr) - np.float64(rr * rr) * inv_n
        q[ui, jj] = qq
        r[ui, jj] = rr
        m2[ui, jj] = v
        isd[ui, jj] = 1.0 / np.sqrt(v) if v > 0.0 else np.nan


@jit(parallel=True)
def pair_int(a, b, box, active, nthreads, qa, ra, isa, qb, rb, isb, g):
    """g_I of two integer frames from their :func:`frame_stats_int` statistics.

    Writes ``g[i, j]`` for every active box (NaN where either variance is
    zero); entries of inactive boxes are left untouched.
    """
    n = box * box
    inv_n = 1.0 / n
    ny, nx = active.shape
    width = nx * box
    rows = _active_rows(active)
    bounds = _split(rows, active, nthreads)
    for t in numba.prange(nthreads):
        s = np.zeros(width, dtype=np.int64)
        bs = np.zeros(nx, dtype=np.int64)
        starts = np.empty(nx, dtype=np.int64)
        stops = np.empty(nx, dtype=np.int64)
        for k in range(bounds[t], bounds[t + 1]):
            i = rows[k]
            nruns = _runs(active[i], box, starts, stops)
            y = i * box
            yend = y + box
            init = True
            while y + 4 <= yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _dot4(a, b, y, p, e, s, init)
                init = False
                y += 4
            while y < yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _dot1(a, b, y, p, e, s, init)
                init = False
                y += 1
            for u in range(nruns):
                j0, j1 = starts[u] // box, stops[u] // box
                _box_sums(s, box, j0, j1, bs)
                _finish_pair_int(bs, n, inv_n, i, j0, j1, qa, ra, isa, qb, rb, isb, g)


@jit
def _finish_pair_int(S12, n, inv_n, i, j0, j1, qa, ra, isa, qb, rb, isb, g):
    """Exact centred cross moment of boxes (i, j0..j1-1), scaled by both inverse deviations."""
    ui = np.uint64(i)
    for jj in range(np.uint64(j0), np.uint64(j1)):
        x, p = qa[ui, jj], ra[ui, jj]
        z, w = qb[ui, jj], rb[ui, jj]
        cov = np.float64(S12[jj] - n * x * z - x * w - z * p) - np.float64(p * w) * inv_n
        g[ui, jj] = cov * isa[ui, jj] * isb[ui, jj]


@jit(parallel=True)
def pair_int_fused(a, b, box, active, nthreads, qa, ra, isa, qb, rb, m2b, isb, g):
    """:func:`pair_int` fused with :func:`frame_stats_int` of ``b``: one pass over both frames.

    Fills ``qb, rb, m2b, isb`` (b's statistics, as :func:`frame_stats_int`
    would) and ``g`` for every active box; entries of inactive boxes are left
    untouched. Reading each frame once per pair instead of 1.5 times.
    """
    n = box * box
    inv_n = 1.0 / n
    ny, nx = active.shape
    width = nx * box
    rows = _active_rows(active)
    bounds = _split(rows, active, nthreads)
    for t in numba.prange(nthreads):
        s = np.zeros(width, dtype=np.int64)
        t1 = np.zeros(width, dtype=np.int64)
        t2 = np.zeros(width, dtype=np.int64)
        bs = np.zeros(nx, dtype=np.int64)
        b1 = np.zeros(nx, dtype=np.int64)
        b2 = np.zeros(nx, dtype=np.int64)
        starts = np.empty(nx, dtype=np.int64)
        stops = np.empty(nx, dtype=np.int64)
        for k in range(bounds[t], bounds[t + 1]):
            i = rows[k]
            nruns = _runs(active[i], box, starts, stops)
            y = i * box
            yend = y + box
            init = True
            while y + 4 <= yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _fused4(a, b, y, p, e, s, t1, t2, init)
                init = False
                y += 4
            while y < yend:
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _fused1(a, b, y, p, e, s, t1, t2, init)
                init = False
                y += 1
            for u in range(nruns):
                j0, j1 = starts[u] // box, stops[u] // box
                _box_sums(s, box, j0, j1, bs)
                _box_sums(t1, box, j0, j1, b1)
                _box_sums(t2, box, j0, j1, b2)
                _finish_stats_int(b1, b2, n, inv_n, i, j0, j1, qb, rb, m2b, isb)
                _finish_pair_int(bs, n, inv_n, i, j0, j1, qa, ra, isa, qb, rb, isb, g)


# --------------------------------------------------------------------------- float frames


@jit(parallel=True)
def frame_stats_float(frame, box, active, nthreads, mean, resid, m2, isd):
    """Per-box two-pass statistics of a float frame, only where ``active``.

    Outputs (ny, nx) float64: ``mean`` (the shift), ``resid = sum (I - mean)``,
    ``m2 = sum (I - mean)^2 - resid^2 / n`` (exactly 0 for a constant box, NaN
    for a box holding a NaN) and ``isd = 1 / sqrt(m2)`` (NaN unless m2 > 0).
    Entries of inactive boxes are left untouched.
    """
    n = box * box
    inv_n = 1.0 / n
    ny, nx = active.shape
    width = nx * box
    rows = _active_rows(active)
    bounds = _split(rows, active, nthreads)
    for t in numba.prange(nthreads):
        s1 = np.zeros(width, dtype=np.float64)
        s2 = np.zeros(width, dtype=np.float64)
        mn = np.zeros(width, dtype=np.float64)
        mx = np.zeros(width, dtype=np.float64)
        m = np.zeros(width, dtype=np.float64)
        starts = np.empty(nx, dtype=np.int64)
        stops = np.empty(nx, dtype=np.int64)
        for k in range(bounds[t], bounds[t + 1]):
            i = rows[k]
            nruns = _runs(active[i], box, starts, stops)
            _zero(s1, starts, stops, nruns)
            y0 = i * box
            for u in range(nruns):
                for c in range(starts[u], stops[u]):
                    mn[c] = np.inf
                    mx[c] = -np.inf
            # pass 1: box means and min/max (constant boxes get their exact value)
            for y in range(y0, y0 + box):
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _sum_minmax(frame, y, p, e, s1, mn, mx)
            for u in range(nruns):
                for j in range(starts[u] // box, stops[u] // box):
                    a1 = 0.0
                    lo = np.inf
                    hi = -np.inf
                    nan = False
                    for c in range(j * box, (j + 1) * box):
                        a1 += s1[c]
                        lo = min(lo, mn[c])
                        hi = max(hi, mx[c])
                        nan = nan or (s1[c] != s1[c])
                    mu = a1 * inv_n
                    if nan:
                        mu = np.nan
                    elif lo == hi:
                        mu = lo  # constant box: the mean is exact, deviations are 0
                    mean[i, j] = mu
                    for c in range(j * box, (j + 1) * box):
                        m[c] = mu
            # pass 2 on the same (cached) rows: deviations from the box mean
            _zero(s1, starts, stops, nruns)
            _zero(s2, starts, stops, nruns)
            for y in range(y0, y0 + box):
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _dev2(frame, y, p, e, m, s1, s2)
            for u in range(nruns):
                for j in range(starts[u] // box, stops[u] // box):
                    a1 = 0.0
                    a2 = 0.0
                    for c in range(j * box, (j + 1) * box):
                        a1 += s1[c]
                        a2 += s2[c]
                    v = a2 - a1 * a1 * inv_n
                    resid[i, j] = a1
                    m2[i, j] = v
                    isd[i, j] = 1.0 / np.sqrt(v) if v > 0.0 else np.nan


@jit(parallel=True)
def pair_float(a, b, box, active, nthreads, mean_a, resid_a, isa, mean_b, resid_b, isb, g):
    """g_I of two float frames from their :func:`frame_stats_float` statistics.

    Writes ``g[i, j]`` for every active box (NaN where either variance is not
    positive or a pixel is NaN); entries of inactive boxes are left untouched.
    """
    n = box * box
    inv_n = 1.0 / n
    ny, nx = active.shape
    width = nx * box
    rows = _active_rows(active)
    bounds = _split(rows, active, nthreads)
    for t in numba.prange(nthreads):
        s = np.zeros(width, dtype=np.float64)
        ma = np.zeros(width, dtype=np.float64)
        mb = np.zeros(width, dtype=np.float64)
        starts = np.empty(nx, dtype=np.int64)
        stops = np.empty(nx, dtype=np.int64)
        for k in range(bounds[t], bounds[t + 1]):
            i = rows[k]
            nruns = _runs(active[i], box, starts, stops)
            _zero(s, starts, stops, nruns)
            for u in range(nruns):
                for j in range(starts[u] // box, stops[u] // box):
                    xa = mean_a[i, j]
                    xb = mean_b[i, j]
                    for c in range(j * box, (j + 1) * box):
                        ma[c] = xa
                        mb[c] = xb
            for y in range(i * box, (i + 1) * box):
                for u in range(nruns):
                    p, e = starts[u], stops[u]
                    _devdot(a, b, y, p, e, ma, mb, s)
            for u in range(nruns):
                for j in range(starts[u] // box, stops[u] // box):
                    a12 = 0.0
                    for c in range(j * box, (j + 1) * box):
                        a12 += s[c]
                    cov = a12 - resid_a[i, j] * resid_b[i, j] * inv_n
                    g[i, j] = cov * isa[i, j] * isb[i, j]


# --------------------------------------------------------------------------- roofline


@jit
def _add_rows(a, b, y, acc):
    u0 = np.uint64(y)
    for k in range(np.uint64(acc.shape[0])):
        acc[k] += np.uint32(a[u0, k]) + np.uint32(b[u0, k])


@jit(parallel=True)
def sum_two_frames(a, b, nthreads, out):
    """Memory roofline: one parallel pass that only sums both frames.

    Each thread streams a contiguous block of rows, adding both frames into
    per-column (wrapping uint32) sums, the cheapest loop that reads every
    pixel of both frames; ``out[t]`` receives thread t's total. Used by the
    benchmark as the lower bound on any kernel that must read both frames.
    """
    H, W = a.shape
    for t in numba.prange(nthreads):
        acc = np.zeros(W, dtype=np.uint32)
        for y in range(t * H // nthreads, (t + 1) * H // nthreads):
            _add_rows(a, b, y, acc)
        total = np.uint64(0)
        for c in range(W):
            total += acc[c]
        out[t] = total
