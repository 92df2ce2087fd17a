"""A sparse symmetric positive-definite solver in numpy alone, for the rotation prior where neither
scipy nor torch is installed (Blender ships numpy only).

The matrix is reordered by reverse Cuthill-McKee, which narrows a 13,718-vertex body mesh's
Laplacian to a band of about 290, and factorised as a band Cholesky in blocks: every block is a few
dense BLAS calls, so the Python loop runs over 13,718 / 64 blocks, not over rows.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def rcm_order(n: int, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Reverse Cuthill-McKee order of the graph with edges (rows[k], cols[k]) (either direction
    suffices). Each connected piece starts from a pseudo-peripheral vertex. Returns a
    permutation."""
    r = np.concatenate([rows, cols]).astype(np.int64)
    c = np.concatenate([cols, rows]).astype(np.int64)
    keep = r != c
    key = np.unique(r[keep] * n + c[keep])
    r, c = key // n, key % n
    indptr = np.searchsorted(r, np.arange(n + 1))
    degree = np.diff(indptr)
    # neighbours in increasing degree, as Cuthill-McKee visits them
    order_in_row = np.lexsort((degree[c], r))
    nbrs = c[order_in_row]
    adjacency = [nbrs[indptr[v] : indptr[v + 1]].tolist() for v in range(n)]

    def bfs(start: int, seen: np.ndarray) -> list[int]:
        out, queue = [start], deque([start])
        seen[start] = True
        while queue:
            for w in adjacency[queue.popleft()]:
                if not seen[w]:
                    seen[w] = True
                    out.append(w)
                    queue.append(w)
        return out

    visited = np.zeros(n, dtype=bool)
    order: list[int] = []
    for v in np.argsort(degree, kind="stable"):
        if visited[v]:
            continue
        piece = bfs(int(v), visited.copy())  # a far vertex of this piece: pseudo-peripheral start
        order.extend(bfs(piece[-1], visited))
    return np.asarray(order[::-1], dtype=np.int64)


class BandedCholesky:
    """A = L Lᵀ for an (n, n) symmetric positive-definite matrix given as COO triplets of all its
    entries, both triangles (duplicates are summed; only the lower triangle after reordering is
    read). Factorising the body mesh's Laplacian takes ~0.1 s and 11 MB; a solve ~5 ms per
    right-hand side."""

    def __init__(
        self, n: int, rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, block: int = 64
    ):
        self.n = n
        self.perm = rcm_order(n, rows, cols)
        inv = np.empty(n, dtype=np.int64)
        inv[self.perm] = np.arange(n)
        r, c = inv[rows], inv[cols]
        lower = r >= c
        r, c, v = r[lower], c[lower], np.asarray(vals, dtype=np.float64)[lower]
        b = int((r - c).max()) if len(r) else 0
        self.band = b
        ab = np.zeros((n, b + 1))  # ab[i, d] = A[i, i - d]
        np.add.at(ab, (r, r - c), v)
        self.blocks: list[
            tuple[int, int, np.ndarray, np.ndarray]
        ] = []  # (start, size, L_kk⁻¹, L_pk)
        m = block + b
        window = self._dense(ab, 0, min(m, n))
        s = 0
        while s < n:
            k = min(block, n - s)
            lkk = np.linalg.cholesky(window[:k, :k])
            lkk_inv = np.linalg.inv(lkk)
            lpk = window[k:, :k] @ lkk_inv.T
            window[k:, k:] -= lpk @ lpk.T
            self.blocks.append((s, k, lkk_inv, lpk))
            nxt = s + k
            if nxt >= n:
                break
            hi = min(nxt + m, n)
            new = self._dense(ab, nxt, hi)
            carried = window[k:, k:]
            new[: len(carried), : len(carried)] = carried  # updated values; the rest is untouched A
            window = new
            s = nxt

    @staticmethod
    def _dense(ab: np.ndarray, lo: int, hi: int) -> np.ndarray:
        """A[lo:hi, lo:hi] as a dense symmetric matrix, from the lower band."""
        i = np.arange(lo, hi)[:, None]
        d = np.arange(ab.shape[1])[None, :]
        j = i - d
        ok = j >= lo
        out = np.zeros((hi - lo, hi - lo))
        out[(i - lo).repeat(ab.shape[1], 1)[ok], (j - lo)[ok]] = ab[lo:hi][ok]
        return out + np.tril(out, -1).T

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """A⁻¹ rhs for rhs (n,) or (n, k)."""
        y = np.array(rhs, dtype=np.float64)[self.perm]
        for s, k, lkk_inv, lpk in self.blocks:
            y[s : s + k] = lkk_inv @ y[s : s + k]
            y[s + k : s + k + len(lpk)] -= lpk @ y[s : s + k]
        for s, k, lkk_inv, lpk in reversed(self.blocks):
            y[s : s + k] = lkk_inv.T @ (y[s : s + k] - lpk.T @ y[s + k : s + k + len(lpk)])
        out = np.empty_like(y)
        out[self.perm] = y
        return out
