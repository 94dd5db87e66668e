"""Tracklet clustering (TNT stage 3): tracklets are vertices, TrackletNet connectivity the edges.

Each tracklet is a time interval ``[start, end]``.  A candidate edge joins A and B when B
starts after A ends, within ``max_gap`` frames, and B's first box lies within a motion gate of
A's last box (stabilised coordinates).  An edge's cost is ``c_AB = -(logit p_AB - logit p0)``:
negative where TrackletNet believes the pair (p > p0), positive where it does not.

A cluster (one object's track) is a set of tracklets that pairwise do not overlap in time;
sorted by start, every two consecutive members must be joined by a candidate edge.  Its cost
is

    C(cluster) = sum_consecutive c_AB + lam * sum_other-candidate-pairs c_AB,

the second sum rewarding a chain whose non-adjacent members also agree (TNT's cluster cost
looks at all tracklets of a cluster within the window; ``lam`` weighs those weaker,
longer-range checks).  A singleton costs 0.  We minimise the total cost over partitions:

1. start from the minimum-cost chain cover on consecutive edges alone — exact, a linear
   assignment of each tracklet to at most one successor (Hungarian, scipy);
2. local search with TNT's moves until none improves: *break* (split a cluster in two at a
   link), *merge* (join two clusters, interleaving allowed when no two members overlap in
   time), *assign* (move one tracklet into another cluster), *switch* (exchange the tails of
   two clusters at a time).  Each move is tried only where a candidate edge joins the two
   clusters; a move is taken when it lowers the total cost.

Two tracklets that overlap in time are never in one cluster: such a cluster costs +inf.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from eyesky.records import Array, IntArray
from eyesky.tracking.config import ClusterConfig
from eyesky.tracking.tracklets import TrackletView

INF = float("inf")

logger = logging.getLogger(__name__)


def candidate_pairs(views: Sequence[TrackletView], config: ClusterConfig | None = None) -> IntArray:
    """Candidate edges (E, 2) ``[i, j]``: j starts after i ends, within gap and gate."""
    cfg = config or ClusterConfig()
    if not views:
        return np.zeros((0, 2), np.int64)
    starts = np.array([v.start for v in views])
    ends = np.array([v.end for v in views])
    first = np.array([v.boxes[0] for v in views])
    last = np.array([v.boxes[-1] for v in views])
    c_first = first[:, :2] + first[:, 2:] / 2
    c_last = last[:, :2] + last[:, 2:] / 2
    v_first, v_last = _end_velocities(views)
    order = np.argsort(starts, kind="stable")
    s_sorted = starts[order]
    n_dets = sum(len(v.frames) for v in views)
    budget = max(MAX_PAIRS_PER_DETECTION * n_dets, MIN_PAIR_BUDGET)
    los = np.searchsorted(s_sorted, ends + 1, side="left")
    his = np.searchsorted(s_sorted, ends + cfg.max_gap, side="right")
    # a flood of candidates (see below): each A keeps at most twice its share of the budget
    # as it goes, so the edges held never grow with the square of the detections
    per_a = max(2 * budget // len(views), 8) if int(np.sum(his - los)) > budget else None
    out = []
    for i in range(len(views)):
        lo, hi = los[i], his[i]
        if hi <= lo:
            continue
        js = order[lo:hi]
        gap = (starts[js] - ends[i])[:, None]
        S = 0.5 * (last[i, 3] + first[js, 3])
        # the least of: the plain distance, and the misses of A's end and B's start
        # velocities carried across the gap (fast objects travel far in a gap)
        d = np.minimum.reduce(
            [
                np.linalg.norm(c_first[js] - c_last[i], axis=1),
                np.linalg.norm(c_first[js] - (c_last[i] + v_last[i] * gap), axis=1),
                np.linalg.norm(c_first[js] - v_first[js] * gap - c_last[i], axis=1),
            ]
        )
        r = d / (S * (cfg.gate_base + cfg.gate_rate * gap[:, 0]))
        ok = r <= 1.0
        if per_a is not None and int(ok.sum()) > per_a:
            ok &= r <= np.partition(r, per_a - 1)[per_a - 1]
        out.append(np.c_[np.full(int(ok.sum()), i), js[ok], r[ok]])
    if not out:
        return np.zeros((0, 2), np.int64)
    cand = np.concatenate(out)
    pairs, r = cand[:, :2].astype(np.int64), cand[:, 2]
    if cfg.max_per_tracklet > 0 and len(pairs):
        # dense scenes: only the best-gated few successors of each A and predecessors of each
        # B (the network's time is spent where a link is plausible)
        keep = _rank_per_tracklet(pairs, r) < cfg.max_per_tracklet
        pairs, r = pairs[keep], r[keep]
    if len(pairs) > budget:
        # Boxes overlapping their neighbours (a detector without NMS, rows repeated) make
        # every link ambiguous: each detection is its own tracklet and the edges grow with
        # the square of the detections, beyond what the network and the search can take.
        # Keep the best-gated k of each tracklet, k as large as the budget allows.
        rank = _rank_per_tracklet(pairs, r)
        counts = np.bincount(rank)
        k = max(int(np.searchsorted(np.cumsum(counts), budget, side="right")), 1)
        logger.warning(
            "%d candidate edges for %d detections (boxes duplicated or overlapping?): kept "
            "the %d best-gated of each tracklet",
            len(pairs),
            n_dets,
            k,
        )
        pairs = pairs[rank < k]
    return pairs


#: Cluster-cost steps (a member or a pair looked at) the local search may take: this many
#: per tracklet frame (a dense clean MDMT flight takes ~400, a simulated 150-frame flight with
#: false positives ~1500; 1 s per million steps), at least the minimum.
SEARCH_STEPS_PER_FRAME = 5000
MIN_SEARCH_STEPS = 2_000_000

#: More candidate edges than this per detection (clean MDMT: 2-10; simulated flights with
#: false positives and crowds: up to ~15) is a flood of ambiguous
#: one-box tracklets: :func:`candidate_pairs` keeps the best-gated ones.
MAX_PAIRS_PER_DETECTION = 40
MIN_PAIR_BUDGET = 20_000


def _rank_per_tracklet(pairs: IntArray, r: Array) -> IntArray:
    """(E,) the better of each edge's rank by ``r`` among its A's successors and among its
    B's predecessors (0: the best-gated)."""
    best = np.full(len(pairs), np.iinfo(np.int64).max)
    for col in (0, 1):
        order = np.lexsort((r, pairs[:, col]))
        grp = pairs[order, col]
        first_of = np.r_[0, np.flatnonzero(np.diff(grp)) + 1]
        rank = np.arange(len(order)) - np.repeat(first_of, np.diff(np.r_[first_of, len(order)]))
        np.minimum.at(best, order, rank)
    return best


def _end_velocities(views: Sequence[TrackletView], k: int = 10) -> tuple[Array, Array]:
    """Centre velocities [px/frame] over the first and the last ``k`` frames of each view
    (zero for a single box)."""
    vf = np.zeros((len(views), 2))
    vl = np.zeros((len(views), 2))
    for t, v in enumerate(views):
        n = len(v.frames)
        if n < 2:
            continue
        c = v.boxes[:, :2] + v.boxes[:, 2:] / 2
        m = min(n, k)
        vf[t] = (c[m - 1] - c[0]) / max(v.frames[m - 1] - v.frames[0], 1)
        vl[t] = (c[-1] - c[-m]) / max(v.frames[-1] - v.frames[-m], 1)
    return vf, vl


def edge_costs(prob: Array, p0: float = 0.5) -> Array:
    """``c = -(logit p - logit p0)``; probabilities clipped to [1e-4, 1 - 1e-4]."""
    p = np.clip(np.asarray(prob, dtype=float), 1e-4, 1 - 1e-4)
    return -(np.log(p / (1 - p)) - np.log(p0 / (1 - p0)))


class _Problem:
    def __init__(
        self,
        starts: IntArray,
        ends: IntArray,
        pairs: IntArray,
        costs: Array,
        lam: float,
    ) -> None:
        self.starts, self.ends, self.lam = starts, ends, lam
        gaps = starts[pairs[:, 1]] - ends[pairs[:, 0]] if len(pairs) else np.zeros(1)
        self.max_gap = int(gaps.max(initial=0))
        self.cost: dict[tuple[int, int], float] = {
            (int(i), int(j)): float(c) for (i, j), c in zip(pairs, costs, strict=True)
        }
        #: cluster-cost steps taken (the local search stops at a budget of them)
        self.steps = 0
        self.nbrs: list[set[int]] = [set() for _ in range(len(starts))]
        for i, j in self.cost:
            self.nbrs[i].add(j)
            self.nbrs[j].add(i)

    def sort(self, members: list[int]) -> list[int]:
        return sorted(members, key=lambda t: (self.starts[t], t))

    def cluster_cost(self, members: list[int]) -> float:
        """Cost of a cluster given sorted by start (inf if infeasible)."""
        total = 0.0
        self.steps += len(members)
        for k in range(len(members) - 1):
            a, b = members[k], members[k + 1]
            if self.ends[a] >= self.starts[b]:
                return INF
            c = self.cost.get((a, b))
            if c is None:
                return INF
            total += c
            for m in members[k + 2 :]:
                if self.starts[m] > self.ends[a] + self.max_gap:
                    break  # sorted by start: no later member is a candidate of a
                self.steps += 1
                c2 = self.cost.get((a, m))
                if c2 is not None:
                    total += self.lam * c2
        return total


#: Above this many entries (8 bytes each) the chain cover is solved on the sparse edges.
MAX_DENSE_ASSIGNMENT = 4_000_000


def _min_cost_links(gi: IntArray, gj: IntArray, c: Array) -> list[tuple[int, int]]:
    """The links (a, b) of least total cost, each tracklet at most one successor and one
    predecessor, from the edges ``gi -> gj`` of cost ``c < 0`` (not linking costs 0)."""
    rows, ri = np.unique(gi, return_inverse=True)
    cols, ci = np.unique(gj, return_inverse=True)
    R, C = len(rows), len(cols)
    if R * C <= MAX_DENSE_ASSIGNMENT:
        M = np.zeros((R, C))
        np.minimum.at(M, (ri, ci), c)
        r, k = linear_sum_assignment(M)
        return [(int(rows[a]), int(cols[b])) for a, b in zip(r, k, strict=True) if M[a, b] < 0]
    # A long flight's dense matrix would take GBs: the same problem as a full matching on
    # the sparse edges, each real row also free to take its own dummy column (no successor),
    # each real column its dummy row (no predecessor), the dummies pairing where a real edge
    # is taken; all weights shifted by one constant (every full matching has R + C edges)
    # so that none is 0 (a sparse matrix's zeros are missing edges).
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    order = np.lexsort((c, ci, ri))  # one edge per (row, column): its least cost
    ri, ci, c = ri[order], ci[order], c[order]
    first = np.r_[True, (np.diff(ri) != 0) | (np.diff(ci) != 0)]
    ri, ci, c = ri[first], ci[first], c[first]
    shift = 1.0 - float(c.min())
    e = np.arange(R)
    f = np.arange(C)
    row = np.r_[ri, e, R + f, R + ci]
    col = np.r_[ci, C + e, f, C + ri]
    w = np.r_[c, np.zeros(R + C + len(c))] + shift
    A = coo_matrix((w, (row, col)), shape=(R + C, C + R)).tocsr()
    r, k = min_weight_full_bipartite_matching(A)
    real = (r < R) & (k < C)
    return [(int(rows[a]), int(cols[b])) for a, b in zip(r[real], k[real], strict=True)]


def cluster_tracklets(
    starts: IntArray,
    ends: IntArray,
    pairs: IntArray,
    costs: Array,
    config: ClusterConfig | None = None,
) -> IntArray:
    """Cluster label (T,) of each tracklet, 0..K-1, minimising the total cost (module doc).

    ``starts``/``ends``: (T,) first and last frame of each tracklet.  ``pairs``: (E, 2)
    candidate edges i before j.  ``costs``: (E,) edge costs.
    """
    cfg = config or ClusterConfig()
    starts = np.asarray(starts, dtype=np.int64)
    ends = np.asarray(ends, dtype=np.int64)
    n = len(starts)
    if n == 0:
        return np.zeros(0, np.int64)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    costs = np.asarray(costs, dtype=float).reshape(-1)
    valid = ends[pairs[:, 0]] < starts[pairs[:, 1]]  # never across a time overlap
    pairs, costs = pairs[valid], costs[valid]
    prob = _Problem(starts, ends, pairs, costs, cfg.lam)

    # 1. exact min-cost chain cover on consecutive links (only the beneficial ones).
    succ = np.full(n, -1, np.int64)
    good = costs < 0
    if good.any():
        gi, gj = pairs[good, 0], pairs[good, 1]
        for a, b in _min_cost_links(gi, gj, costs[good]):
            succ[a] = b
    has_pred = np.zeros(n, bool)
    has_pred[succ[succ >= 0]] = True
    clusters: dict[int, list[int]] = {}
    label = np.full(n, -1, np.int64)
    for t in range(n):
        if has_pred[t]:
            continue
        chain = [t]
        while succ[chain[-1]] >= 0:
            chain.append(int(succ[chain[-1]]))
        cid = len(clusters)
        clusters[cid] = chain
        label[chain] = cid
    cost_of = {cid: prob.cluster_cost(m) for cid, m in clusters.items()}
    next_id = len(clusters)

    # 2. local search with break / merge / assign / switch.
    def apply(old: list[int], new: list[list[int]]) -> None:
        nonlocal next_id
        for cid in old:
            del clusters[cid]
            del cost_of[cid]
        for m in new:
            if not m:
                continue
            clusters[next_id] = m
            cost_of[next_id] = prob.cluster_cost(m)
            label[m] = next_id
            next_id += 1

    def try_moves(x: int, y: int, i: int, j: int) -> bool:
        """Moves between clusters x (holds i) and y (holds j), i before j an edge."""
        X, Y = clusters[x], clusters[y]
        base = cost_of[x] + cost_of[y]
        best: tuple[float, list[list[int]]] | None = None

        def consider(parts: list[list[int]]) -> None:
            nonlocal best
            parts = [prob.sort(p) for p in parts if p]
            c = sum(prob.cluster_cost(p) for p in parts)
            if c < base - 1e-9 and (best is None or c < best[0]):
                best = (c, parts)

        consider([X + Y])  # merge
        xi, yj = X.index(i), Y.index(j)
        consider([X[: xi + 1] + Y[yj:], Y[:yj] + X[xi + 1 :]])  # switch tails at i -> j
        consider([[t for t in X if t != i], Y + [i]])  # assign i to y
        consider([X + [j], [t for t in Y if t != j]])  # assign j to x
        if best is None:
            return False
        apply([x, y], best[1])
        return True

    def try_break(x: int) -> bool:
        X = clusters[x]
        best: tuple[float, int] | None = None
        for k in range(1, len(X)):
            c = prob.cluster_cost(X[:k]) + prob.cluster_cost(X[k:])
            if c < cost_of[x] - 1e-9 and (best is None or c < best[0]):
                best = (c, k)
        if best is None:
            return False
        apply([x], [X[: best[1]], X[best[1] :]])
        return True

    # moves are tried along the edges the network believes (c < 0), strongest first
    # Bounded: on boxes that overlap their neighbours (every detection its own tracklet, long
    # chains, 10^5+ edges) the search would run for minutes; it stops at a step budget
    # linear in the detections, keeping the moves made so far (each lowered the cost).
    edges = sorted(((e, c) for e, c in prob.cost.items() if c < 0), key=lambda kv: kv[1])
    budget = max(MIN_SEARCH_STEPS, SEARCH_STEPS_PER_FRAME * int(np.sum(ends - starts + 1)))
    for _ in range(cfg.max_passes):
        changed = False
        for (i, j), _ in edges:
            if prob.steps > budget:
                break
            x, y = int(label[i]), int(label[j])
            if x != y and try_moves(x, y, i, j):
                changed = True
        for x in list(clusters):
            if prob.steps > budget:
                break
            if x in clusters and len(clusters[x]) > 1 and try_break(x):
                changed = True
        if prob.steps > budget:
            logger.warning(
                "tracklet clustering stopped at its step budget (%d tracklets, %d edges: "
                "boxes duplicated or overlapping?); the result is the best found so far",
                n,
                len(prob.cost),
            )
            break
        if not changed:
            break
    _, out = np.unique(label, return_inverse=True)
    return out.astype(np.int64)


def total_cost(
    labels: IntArray, starts: IntArray, ends: IntArray, pairs: IntArray, costs: Array, lam: float
) -> float:
    """The objective of a labelling (for tests and diagnostics)."""
    prob = _Problem(np.asarray(starts), np.asarray(ends), pairs, costs, lam)
    total = 0.0
    for c in np.unique(labels):
        total += prob.cluster_cost(prob.sort([int(t) for t in np.flatnonzero(labels == c)]))
    return total
