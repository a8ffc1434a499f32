"""Feature extraction (3.2.2): the filtered edge map E_filtered of smooth edge components.

Steps (FIGURE 73): Canny with p-tile thresholds on the enhanced intensity G
(eq. 31-32); 8-connected components; drop components under MinCCSize; cut
components where their direction changes sharply, using a discovery tree
per component grown breadth-first and walked in depth-first pre-order
(Figures 75-79); drop small components again.

Canny and its thresholds (how x keeps its meaning)
---------------------------------------------------
As MATLAB's ``edge(G, 'canny')`` that the author used, G is first smoothed by
a Gaussian (``canny_gaussian_sigma``, MATLAB's default sqrt(2)); the
gradient is the 3x3 Sobel derivative of the smoothed G and its magnitude
``|grad G| = sqrt(dx^2 + dy^2)`` is ``gradient_magnitude``. The p-tile
threshold (eq. 31) is taken on a histogram of that magnitude with ``k`` equal
bins over ``[0, max]``: ``threshold_high`` is the upper edge of the first bin
where the cumulative count reaches ``x`` of the pixels, so at most ``1 - x``
of the pixels have a larger magnitude; ``threshold_low = w * threshold_high``
(eq. 32). The same derivatives, scaled to int16, go to
``cv2.Canny(dx, dy, low, high, L2gradient=True)`` with the thresholds scaled
alike: OpenCV then compares exactly this L2 magnitude with them, so "above
the high threshold" means the same pixels in the histogram and in Canny
(non-maximum suppression and hysteresis then thin them to edges).

Direction cut (Figures 75-79)
-----------------------------
Figure 75 grows a tree over each component in which every pixel's father is
the pixel that discovered it (it is marked when pushed). All components are
grown at once with ``scipy.sparse.csgraph.breadth_first_order`` from a
virtual super-root joined to one root per component (an end pixel where
there is one): a discovery tree too, so along a thin edge it is the edge's
path with the odd staircase pixel as a leaf, exactly what the pruning
expects. (The predecessor tree of a true depth-first search,
``depth_first_order``, instead walks into staircase side pixels and leaves
two-pixel spurs that survive the single pruning, cutting smooth arcs.) A
depth-first pass over the tree gives its pre-order.
Leaves are removed (pruned tree). In the pruned tree's pre-order a chain of
single-child vertices is a contiguous run, so the discretised tree (every
k-th vertex from a chain's start) and the angle between the segments to the
discrete father and to the son are computed for all chains at once. The
first vertex per chain whose change of direction exceeds MaxDirectionChange
is refined by shifting it up to k-1 vertices either way to the largest change
(Figure 78); that pixel is the cut point and the chain restarts after it.
At a bifurcation (a vertex with two or more children) the directions to
every vertex k steps down each branch, and to the vertex k steps up, are
compared; the two branches closest to 180 degrees are kept and the pixels
joining the others to the vertex are cut (Figure 79). If even that pair
bends more than MaxDirectionChange, every neighbour of the vertex is cut.
The components after cutting are the pieces of the tree (so a cut always
separates, even where two pieces still touch diagonally); pieces smaller
than MinCCSize are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, depth_first_order

from .errors import InputError
from .parameters import Parameters

#: Neighbour offsets (dy, dx): diagonals first, then the 4-neighbours.
_NEIGHBOURS = ((-1, -1), (-1, 1), (1, -1), (1, 1), (-1, 0), (0, -1), (0, 1), (1, 0))
#: Largest magnitude of an int16 derivative handed to Canny (dx^2 + dy^2 must fit an int32).
_CANNY_SCALE_TARGET = 16000.0


@dataclass(frozen=True)
class FeatureExtraction:
    """Result of 3.2.2, with every intermediate kept for review.

    ``gradient_magnitude`` (float32) is the Sobel magnitude of the smoothed G,
    in the units of ``threshold_high`` / ``threshold_low``.
    ``edge_map_initial`` is Canny's edge map; ``labels_initial`` its
    components of at least MinCCSize pixels (1..n, int32), and
    ``removed_small_initial`` the others' pixels (red in Fig. 74c).
    ``cut_points`` (N, 2) ``(x, y)`` are the pixels removed by the direction
    cut, ``cut_changes`` the direction change that caused each (rad; at a
    bifurcation the kept pair's deviation from 180 degrees, NaN when no pair
    of branches reached k vertices) and ``cut_at_bifurcation`` which rule cut
    it. ``removed_small_cut`` are pixels of pieces under MinCCSize after the
    cut; ``labels`` the final components (int32) and ``edge_map`` E_filtered.
    The two masks that follow from the labels are made when read, not kept.
    """

    gradient_magnitude: np.ndarray
    threshold_high: float
    threshold_low: float
    smoothing_sigma: float
    edge_map_initial: np.ndarray
    labels_initial: np.ndarray
    cut_points: np.ndarray
    cut_changes: np.ndarray
    cut_at_bifurcation: np.ndarray
    removed_small_cut: np.ndarray
    labels: np.ndarray
    ridge_labels: np.ndarray | None = None

    @property
    def edge_map(self) -> np.ndarray:
        """E_filtered: the pixels of the final components."""
        return _frozen(self.labels > 0)

    @property
    def removed_small_initial(self) -> np.ndarray:
        """Canny's pixels in components under MinCCSize (Fig. 74c)."""
        return _frozen(self.edge_map_initial & (self.labels_initial == 0))

    @property
    def shape(self) -> tuple[int, int]:
        return self.labels.shape

    @property
    def n_components(self) -> int:
        return int(self.labels.max(initial=0))


def p_tile_thresholds(
    magnitude: np.ndarray, nonedge_fraction: float, low_ratio: float, bins: int
) -> tuple[float, float]:
    """Canny thresholds by p-tile (eq. 31-32) on a gradient magnitude image."""
    top = float(magnitude.max(initial=0.0))
    if not top > 0:
        return 0.0, 0.0
    counts = cv2.calcHist(
        [np.ascontiguousarray(magnitude, np.float32)], [0], None, [bins], [0.0, top]
    ).ravel()
    counts[-1] += np.count_nonzero(
        magnitude >= top
    )  # calcHist leaves out the upper end of the range
    needed = nonedge_fraction * magnitude.size
    t = int(np.searchsorted(np.cumsum(counts), needed, side="left")) + 1
    high = min(t, bins) / bins * top
    return high, low_ratio * high


def canny_edges(enhanced: np.ndarray, params: Parameters):
    """Gradient magnitude, p-tile thresholds and Canny's edge map of G (3.2.2)."""
    g: np.ndarray = np.asarray(enhanced, np.float32)
    sigma = params.canny_gaussian_sigma
    if sigma > 0:
        g = cv2.GaussianBlur(g, (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    dx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    # numpy, not cv2.magnitude: its vector path rounds by the buffers' alignment (1 ulp)
    magnitude = np.sqrt(dx * dx + dy * dy)
    top = max(max(abs(v) for v in cv2.minMaxLoc(d)[:2]) for d in (dx, dy))
    level = max(abs(v) for v in cv2.minMaxLoc(g)[:2])
    if not top > 1e-5 * max(level, 1.0):  # flat: what is left is rounding in the smoothing
        magnitude[:] = 0
        return magnitude, 0.0, 0.0, np.zeros(g.shape, bool)
    high, low = p_tile_thresholds(
        magnitude,
        params.canny_nonedge_fraction,
        params.canny_low_ratio,
        params.canny_histogram_bins,
    )
    scale = _CANNY_SCALE_TARGET / top
    dxi = np.rint(np.multiply(dx, scale, out=dx), out=dx).astype(np.int16)
    dyi = np.rint(np.multiply(dy, scale, out=dy), out=dy).astype(np.int16)
    edges = cv2.Canny(dxi, dyi, low * scale, high * scale, L2gradient=True) > 0
    return magnitude, high, low, edges


def size_filtered_components(edge_map: np.ndarray, min_size: int) -> np.ndarray:
    """8-connected components of ``edge_map`` with at least ``min_size`` pixels, relabelled 1..n
    (the pixels of smaller components are ``edge_map & (labels == 0)``)."""
    edge_map = np.asarray(edge_map, bool)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(
        edge_map.view(np.uint8), connectivity=8, ltype=cv2.CV_32S
    )
    big = stats[:, cv2.CC_STAT_AREA] >= min_size
    big[0] = False
    relabel = np.zeros(n, np.int32)
    relabel[big] = np.arange(1, int(big.sum()) + 1, dtype=np.int32)
    return relabel[labels]  # background (label 0) and small components to 0


def _frozen(array: np.ndarray) -> np.ndarray:
    """Mark an array this module just made (no other reference) read-only, without a copy."""
    array.flags.writeable = False
    return array


def _turn(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unsigned angle (0..pi) between direction vectors ``a`` and ``b`` (..., 2)."""
    cross = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    dot = (a * b).sum(-1)
    return np.abs(np.arctan2(cross, dot))


@dataclass(frozen=True)
class _Forest:
    xy: np.ndarray  # (N, 2) float
    parent: np.ndarray  # (N,) -1 at roots
    pruned: np.ndarray  # (N,) bool: vertex of the pruned tree (has a child)
    pruned_children: np.ndarray  # (N,) children in the pruned tree
    preorder: np.ndarray  # pruned vertices in depth-first pre-order


def _grow_forest(ys: np.ndarray, xs: np.ndarray, component: np.ndarray, shape) -> _Forest:
    """Discovery trees of all components at once (Figure 75), then their leaves removed (Figure
    76b)."""
    n = len(ys)
    w = shape[1] + 2
    index = np.full((shape[0] + 2) * w, -1, np.int32)
    lin = (ys.astype(np.int64) + 1) * w + xs + 1
    index[lin] = np.arange(n, dtype=np.int32)
    neighbours = np.empty((n, len(_NEIGHBOURS)), np.int32)
    at = np.empty_like(lin)  # one buffer for the eight neighbour positions
    for k, (dy, dx) in enumerate(_NEIGHBOURS):
        neighbours[:, k] = index[np.add(lin, dy * w + dx, out=at)]
    present = neighbours >= 0
    degree = np.count_nonzero(present, axis=1)
    # one root per component: its first end pixel (one neighbour) if it has one, else its first
    # pixel
    n_comp = int(component.max()) + 1
    pixel = np.arange(n, dtype=np.int64)
    first_pixel = np.full(n_comp, n, np.int64)
    np.minimum.at(first_pixel, component, pixel)
    ends = np.nonzero(degree == 1)[0]
    first_end = np.full(n_comp, n, np.int64)
    np.minimum.at(first_end, component[ends], ends)
    roots = np.where(first_end < n, first_end, first_pixel)
    roots = roots[roots < n]
    indices = np.concatenate([neighbours[present], roots.astype(np.int32)])
    indptr = np.concatenate([[0], np.cumsum(degree), [degree.sum() + len(roots)]]).astype(np.int32)
    graph = csr_matrix((np.ones(len(indices), np.float64), indices, indptr), shape=(n + 1, n + 1))
    _, predecessors = breadth_first_order(graph, n, directed=True, return_predecessors=True)
    parent = predecessors[:n].astype(np.int64)
    parent[parent == n] = -1
    # pre-order of the discovery tree: depth-first over its parent -> child edges
    up = np.where(parent >= 0, parent, n)
    up[roots] = n
    kids = np.argsort(up, kind="stable")
    tree_ptr = np.concatenate([[0], np.cumsum(np.bincount(up, minlength=n + 1))]).astype(np.int32)
    tree = csr_matrix((np.ones(len(kids)), kids.astype(np.int32), tree_ptr), shape=(n + 1, n + 1))
    preorder = depth_first_order(tree, n, directed=True, return_predecessors=False)
    has_parent = parent >= 0
    children = np.bincount(parent[has_parent], minlength=n)
    pruned = children > 0
    pruned_children = np.bincount(parent[pruned & has_parent], minlength=n)
    preorder = preorder[1:]
    preorder = preorder[pruned[preorder]]
    return _Forest(
        np.stack([xs, ys], 1).astype(np.float64), parent, pruned, pruned_children, preorder
    )


def _chain_cuts(forest: _Forest, k: int, max_change: float):
    """Direction cuts along chains of the discretised tree (Figures 76c-78)."""
    p = forest.preorder
    xy = forest.xy[p]
    link = (forest.parent[p[1:]] == p[:-1]) & (forest.pruned_children[p[:-1]] == 1)
    starts = np.nonzero(np.r_[True, ~link])[0]
    ends = np.r_[starts[1:], len(p)]
    cuts, changes = [], []
    start = starts.copy()
    active = np.nonzero(ends - start > 2 * k)[0]
    offsets = np.array([0] + [s * d for d in range(1, k) for s in (-1, 1)])
    while active.size:
        s, e = start[active], ends[active]
        n_disc = (e - 1 - s) // k + 1
        first_row = np.cumsum(n_disc) - n_disc
        row = np.repeat(np.arange(len(active)), n_disc)
        j = np.arange(int(n_disc.sum())) - first_row[row]
        vertex = s[row] + k * j
        # vertex t joins segments (t-1 -> t) and (t -> t+1): needs j >= 1 and a successor
        inner = np.nonzero((j >= 1) & (j <= n_disc[row] - 2))[0]
        change = _turn(
            xy[vertex[inner]] - xy[vertex[inner - 1]], xy[vertex[inner + 1]] - xy[vertex[inner]]
        )
        over = inner[change > max_change]
        if not over.size:
            break
        hit_row, first_hit = np.unique(row[over], return_index=True)
        centre = vertex[over[first_hit]]
        chains = active[hit_row]
        lo, hi = start[chains] + k, ends[chains] - 1 - k
        candidate = centre[:, None] + offsets[None, :]
        ok = (candidate >= lo[:, None]) & (candidate <= hi[:, None])
        candidate = np.clip(candidate, lo[:, None], hi[:, None])
        refined = _turn(xy[candidate] - xy[candidate - k], xy[candidate + k] - xy[candidate])
        refined[~ok] = -1.0
        best = np.argmax(refined, axis=1)
        rows = np.arange(len(chains))
        cut = candidate[rows, best]
        cuts.append(p[cut])
        changes.append(refined[rows, best])
        start[chains] = cut + 1
        active = chains[ends[chains] - start[chains] > 2 * k]
    if not cuts:
        return np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(cuts), np.concatenate(changes)


def _bifurcation_cuts(forest: _Forest, k: int, max_change: float):
    """At each bifurcation keep the pair of branches closest to 180 degrees (Figure 79)."""
    parent, npc = forest.parent, forest.pruned_children
    n = len(parent)
    bifurcation = npc >= 2
    if not bifurcation.any():
        return np.zeros(0, np.int64), np.zeros(0)
    # ancestors 1..k in the pruned tree (the parent of a pruned vertex is pruned), of the pruned
    # vertices only; a root's parent, -1, reads the -1 appended at the end, so -1 stays -1
    up_one = np.append(parent, -1)
    down = np.nonzero(forest.pruned)[0]
    ancestor = down
    branch_child = down  # the vertex k - 1 above (itself for k = 1)
    for step in range(1, k + 1):
        ancestor = up_one[ancestor]
        if step == k - 1:
            branch_child = ancestor
    # downward candidates: pruned vertices exactly k below a bifurcation, labelled by the branch's
    # first child
    below = np.nonzero(ancestor >= 0)[0]
    below = below[bifurcation[ancestor[below]]]
    down, source, branch = down[below], ancestor[below], branch_child[below]
    # upward candidate: the vertex k above (or the root), labelled by the parent
    bif = np.nonzero(bifurcation)[0]
    up = bif[parent[bif] >= 0]
    farthest, above = up, up
    for _ in range(k):
        above = up_one[above]
        farthest = np.where(above >= 0, above, farthest)
    source = np.concatenate([source, up])
    branch = np.concatenate([branch, parent[up]])
    target = np.concatenate([down, farthest])
    order = np.lexsort((branch, source))
    source, branch, target = source[order], branch[order], target[order]
    bif_of, first, count = np.unique(source, return_index=True, return_counts=True)
    row = np.repeat(np.arange(len(bif_of)), count)
    # every pair of candidates of the same bifurcation on different branches
    reps = count[row]
    i = np.repeat(np.arange(len(source)), reps)
    j = first[row[i]] + (np.arange(len(i)) - np.repeat(np.cumsum(reps) - reps, reps))
    pair = (i < j) & (branch[i] != branch[j])
    i, j = i[pair], j[pair]
    vec = forest.xy[target] - forest.xy[source]
    dev = np.pi - _turn(vec[i], vec[j])
    best_dev = np.full(len(bif_of), np.nan)
    keep_w = np.full(len(bif_of), -1, np.int64)
    keep_z = np.full(len(bif_of), -1, np.int64)
    if len(i):
        o = np.lexsort((dev, row[i]))
        pr = row[i][o]
        first_pair = o[np.r_[True, pr[1:] != pr[:-1]]]
        r = row[i][first_pair]
        best_dev[r] = dev[first_pair]
        keep_w[r], keep_z[r] = branch[i][first_pair], branch[j][first_pair]
    has_pair = keep_w >= 0
    bent = has_pair & (best_dev > max_change)
    # neighbours of each bifurcation in the pruned tree: its pruned children and its parent
    child = np.nonzero(forest.pruned & (parent >= 0))[0]
    child = child[bifurcation[parent[child]]]
    nb_source = np.concatenate([parent[child], up])
    nb = np.concatenate([child, parent[up]])
    r = np.searchsorted(bif_of, nb_source)
    known = r < len(bif_of)
    known[known] = bif_of[r[known]] == nb_source[known]
    # a root whose branches are all shorter than k has nothing to compare: it stays as it is
    nb_source, nb, r = nb_source[known], nb[known], r[known]
    off_pair = (nb != keep_w[r]) & (nb != keep_z[r])
    # without a pair, keep the branches that reached k vertices (and the way up)
    unreached = ~np.isin(nb_source * n + nb, source * n + branch)
    cut = np.where(has_pair[r], bent[r] | off_pair, unreached)
    return nb[cut], best_dev[r[cut]]


def direction_cut(labels_initial: np.ndarray, params: Parameters):
    """Cut components at sharp changes of direction (Figures 75-79); returns labels and cut
    records."""
    ys, xs = np.nonzero(labels_initial)
    shape = labels_initial.shape
    if len(ys) == 0:
        return (
            np.zeros(shape, np.int32),
            np.zeros((0, 2), np.int32),
            np.zeros(0),
            np.zeros(0, bool),
            np.zeros(shape, bool),
        )
    component = labels_initial[ys, xs]
    forest = _grow_forest(ys, xs, component, shape)
    k, limit = params.tree_step, params.max_direction_change
    chain_cut, chain_change = _chain_cuts(forest, k, limit)
    bif_cut, bif_change = _bifurcation_cuts(forest, k, limit)
    cut = np.concatenate([chain_cut, bif_cut])
    change = np.concatenate([chain_change, bif_change])
    at_bifurcation = np.r_[np.zeros(len(chain_cut), bool), np.ones(len(bif_cut), bool)]
    cut, first = np.unique(cut, return_index=True)
    change, at_bifurcation = change[first], at_bifurcation[first]
    n = len(ys)
    removed = np.zeros(n, bool)
    removed[cut] = True
    # the pieces: tree edges whose two ends both survive
    child = np.nonzero((forest.parent >= 0) & ~removed)[0]
    child = child[~removed[forest.parent[child]]]
    # one entry per child row (rows ascending): the CSR arrays directly, no COO sort
    indptr = np.zeros(n + 1, np.int32)
    indptr[child + 1] = 1
    np.cumsum(indptr, out=indptr)
    graph = csr_matrix(
        (np.ones(len(child)), forest.parent[child].astype(np.int32), indptr), shape=(n, n)
    )
    _, piece = connected_components(graph, directed=False)
    size = np.bincount(piece[~removed], minlength=piece.max() + 1)
    keep = ~removed & (size[piece] >= params.min_cc_size)
    # relabel kept pieces 1..m in raster order of their first pixel
    kept_pieces, first_pixel = np.unique(piece[keep], return_index=True)
    rank = np.zeros(piece.max() + 1, np.int32)
    rank[kept_pieces[np.argsort(first_pixel)]] = np.arange(1, len(kept_pieces) + 1, dtype=np.int32)
    labels = np.zeros(shape, np.int32)
    labels[ys[keep], xs[keep]] = rank[piece[keep]]
    removed_small = np.zeros(shape, bool)
    small = ~removed & ~keep
    removed_small[ys[small], xs[small]] = True
    cut_points = np.stack([xs[cut], ys[cut]], 1).astype(np.int32)
    return labels, cut_points, change, at_bifurcation, removed_small


def features_from_edge_map(
    edge_map: np.ndarray,
    params: Parameters,
    gradient_magnitude: np.ndarray | None = None,
    threshold_high: float = 0.0,
    threshold_low: float = 0.0,
) -> FeatureExtraction:
    """The steps of 3.2.2 after Canny on a given edge map: components, size filter, direction cut,
    size filter."""
    edges = np.array(edge_map, dtype=bool)
    if edges.ndim != 2:
        raise InputError(f"feature extraction needs a 2D edge map, got shape {edges.shape}")
    if gradient_magnitude is None:
        gradient_magnitude = np.zeros(edges.shape, np.float32)
    labels_initial = size_filtered_components(edges, params.min_cc_size)
    labels, cut_points, cut_changes, cut_at_bifurcation, removed_cut = direction_cut(
        labels_initial, params
    )
    return FeatureExtraction(
        gradient_magnitude=_frozen(np.asarray(gradient_magnitude, np.float32)),
        threshold_high=float(threshold_high),
        threshold_low=float(threshold_low),
        smoothing_sigma=float(params.canny_gaussian_sigma),
        edge_map_initial=_frozen(edges),
        labels_initial=_frozen(labels_initial),
        cut_points=_frozen(cut_points.reshape(-1, 2)),
        cut_changes=_frozen(np.asarray(cut_changes, np.float64)),
        cut_at_bifurcation=_frozen(np.asarray(cut_at_bifurcation, bool)),
        removed_small_cut=_frozen(removed_cut),
        labels=_frozen(labels),
    )


_REMAP_WIDTH = 4096


def remap_points(image: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples (cv2.remap, border replicated) of an image (H, W) or (H, W, C) at
    ``(x, y)`` points, laid out in rows of :data:`_REMAP_WIDTH` (remap's maps must stay under
    32767 px a side)."""
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    n = len(xy)
    if n == 0:
        return np.zeros((0,) + image.shape[2:], image.dtype)
    rows = -(-n // _REMAP_WIDTH)
    maps = np.zeros((rows * _REMAP_WIDTH, 2), np.float32)
    maps[:n] = xy
    out = cv2.remap(
        image,
        maps.reshape(rows, _REMAP_WIDTH, 2),
        None,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    return out.reshape((-1,) + image.shape[2:])[:n]


def _ridge_strength(g: np.ndarray, sigma: float):
    """Line strength |l1| - |l2| of the Hessian of G smoothed at ``sigma`` (|l1| >= |l2|), the
    polarity (l1 < 0: a bright line) and a function giving the unit normal (the eigenvector of
    l1: across a thin bright or dark line) at some pixels.

    The normal is only needed where the strength passes the low threshold (a few per cent of
    the pixels), so it is finished there; the whole-image maps it needs replace the second
    derivatives in place.
    """
    # in place where it can be (a 1080p image's temporaries are 8 MiB each)
    g = cv2.GaussianBlur(np.asarray(g, np.float32), (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
    dxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    half: np.ndarray = dxx + dyy
    half /= 2
    root: np.ndarray = dxx - dyy
    root /= 2
    root *= root
    root += np.multiply(dxy, dxy, out=g)  # G smoothed is done with: its array serves twice more
    np.sqrt(root, out=root)
    # the eigenvalue of larger magnitude: half -+ root
    first = np.subtract(half, root, out=g)
    del g
    np.add(half, root, out=first, where=half >= 0)
    half *= 2
    half -= first  # the other eigenvalue
    strength = np.abs(first, out=root)
    del root
    strength -= np.abs(half, out=half)
    del half
    ny_map = np.subtract(first, dxx, out=dxx)  # the normal (dxy, l1 - dxx), unless that is 0 ...
    nx_flat = np.subtract(first, dyy, out=dyy)  # ... then (l1 - dyy, dxy)
    bright = first < 0
    del first

    def normal_at(at):
        """``(nx, ny)`` at pixels ``at`` (an index tuple)."""
        nx, ny = dxy[at], ny_map[at]
        flat = np.abs(nx)
        flat += np.abs(ny)
        flat = flat < 1e-12
        ny[flat] = nx[flat]
        nx[flat] = nx_flat[at][flat]
        # one sign for all (down, or right when horizontal), so the suppression's ">=" side is the
        # same
        norm = np.maximum(np.hypot(nx, ny), 1e-12)
        np.negative(norm, out=norm, where=(ny < 0) | ((ny == 0) & (nx < 0)))
        np.divide(nx, norm, out=nx)
        np.divide(ny, norm, out=ny)
        return nx, ny

    return strength, bright, normal_at


def ridge_centres(enhanced: np.ndarray, params: Parameters) -> np.ndarray:
    """Centre lines of thin bright or dark lines, as pieces like E_filtered's (int32 labels).

    Not in the dissertation: a wire one or two pixels wide gives Canny one
    edge, or two that foliage edges join and the direction cut breaks up, so
    it never forms a border pair (3.2.3). Its ridge does: the Hessian line
    strength at ``ridge_sigma`` (:func:`_ridge_strength`), kept where it is a
    maximum across the line, thresholded with hysteresis by p-tile as Canny
    (eq. 31-32: ``ridge_nonridge_fraction`` and ``w``), then the same
    components, size filter and direction cut as Canny's edges (Figures 75-79).
    """
    shape = np.asarray(enhanced).shape
    if params.ridge_sigma <= 0:
        return np.zeros(shape, np.int32)
    strength, bright, normal_at = _ridge_strength(enhanced, params.ridge_sigma)
    high, low = p_tile_thresholds(
        np.maximum(strength, 0),
        params.ridge_nonridge_fraction,
        params.canny_low_ratio,
        params.canny_histogram_bins,
    )
    level = max(abs(v) for v in cv2.minMaxLoc(np.asarray(enhanced, np.float32))[:2])
    if not high > 1e-5 * max(level, 1.0):  # flat: what is left is rounding in the smoothing
        return np.zeros(shape, np.int32)
    # the tests below, at the pixels at least as strong as the low threshold only
    at = np.nonzero(strength >= low)
    x, y = at[1].astype(np.float32), at[0].astype(np.float32)
    (ux, uy), value = normal_at(at), strength[at]
    del normal_at  # and the maps it reads
    signed = np.negative(strength)  # positive on bright lines
    np.copyto(signed, strength, where=bright)
    sign = signed[at]

    def across(image, d):
        return remap_points(image, np.stack([x + d * ux, y + d * uy], 1))

    kept = (value >= across(strength, 1)) & (value > across(strength, -1))
    # a thin line's second derivative changes sign sqrt(3) sigma beside it (a weaker ridge of the
    # other polarity, parallel): a ridge beside a stronger one of the other polarity is not a line
    lobe = float(np.sqrt(3.0) * params.ridge_sigma)
    for d in (lobe, -lobe):
        beside = across(signed, d)
        kept &= ~((beside * sign < 0) & (np.abs(beside) > value))
    ridge = np.zeros(shape, bool)
    ridge[at[0][kept], at[1][kept]] = True
    n, pieces = cv2.connectedComponents(ridge.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    strong = np.bincount(pieces[strength >= high], minlength=n) > 0
    strong[0] = False
    labels_initial = size_filtered_components(strong[pieces], params.min_cc_size)
    return direction_cut(labels_initial, params)[0]


def extract_features(enhanced: np.ndarray, params: Parameters) -> FeatureExtraction:
    """Feature extraction of 3.2.2 on the enhanced intensity G (float, H x W)."""
    g = np.asarray(enhanced)
    if g.ndim != 2 or g.shape[0] < 3 or g.shape[1] < 3:
        raise InputError(
            "feature extraction needs a 2D intensity image "
            f"of at least 3x3 pixels, got shape {g.shape}"
        )
    if not np.all(np.isfinite(g)):
        raise InputError(
            "feature extraction: the enhanced intensity image contains NaN or infinite values"
        )
    magnitude, high, low, edges = canny_edges(g, params)
    features = features_from_edge_map(edges, params, magnitude, high, low)
    return replace(features, ridge_labels=_frozen(ridge_centres(g, params)))
