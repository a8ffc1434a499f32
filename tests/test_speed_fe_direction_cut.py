"""The direction cut's bifurcation rule (Figure 79) walking only the pruned vertices' ancestors
equals the walk over every vertex.

:func:`pipeline.feature_extraction._bifurcation_cuts` walks k ancestors of the pruned vertices
only, one read per step (a root's parent reads -1), and the way up from the bifurcations alone;
the reference below is the form before it (every vertex, ``np.where`` per step). Both must cut the
same pixels with the same changes for k = 1, 2 and 7 on forests of many bifurcations, and the
whole direction cut must give the same pieces.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.feature_extraction import (
    _bifurcation_cuts,
    _grow_forest,
    _turn,
    direction_cut,
    size_filtered_components,
)
from pipeline.parameters import Parameters


def _reference_bifurcation_cuts(forest, k: int, max_change: float):
    parent, npc = forest.parent, forest.pruned_children
    n = len(parent)
    bifurcation = npc >= 2
    if not bifurcation.any():
        return np.zeros(0, np.int64), np.zeros(0)
    # ancestors 1..k in the pruned tree (the parent of a pruned vertex is pruned)
    ancestor = np.arange(n)
    farthest = np.arange(n)
    branch_child = ancestor  # the vertex k - 1 above (itself for k = 1); set in the loop for k >= 2
    for step in range(1, k + 1):
        ancestor = np.where(ancestor >= 0, parent[np.maximum(ancestor, 0)], -1)
        farthest = np.where(ancestor >= 0, ancestor, farthest)
        if step == k - 1:
            branch_child = ancestor.copy()
    # downward candidates: pruned vertices exactly k below a bifurcation, labelled by the branch's
    # first child
    down = np.nonzero(forest.pruned & (ancestor >= 0))[0]
    down = down[bifurcation[ancestor[down]]]
    source = ancestor[down]
    branch = branch_child[down]
    # upward candidate: the vertex k above (or the root), labelled by the parent
    bif = np.nonzero(bifurcation)[0]
    up = bif[parent[bif] >= 0]
    source = np.concatenate([source, up])
    branch = np.concatenate([branch, parent[up]])
    target = np.concatenate([down, farthest[up]])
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


def _edge_labels(seed: int, shape=(180, 240)):
    """Components of random polylines, circles and branching strokes, at least 20 pixels each."""
    rng = np.random.default_rng(seed)
    canvas = np.zeros(shape, np.uint8)
    for _ in range(25):
        points = rng.integers(0, shape[::-1], (int(rng.integers(2, 6)), 2)).astype(np.int32)
        cv2.polylines(canvas, [points], False, 1, 1)
    for _ in range(6):
        centre = tuple(int(v) for v in rng.integers(0, shape[::-1]))
        cv2.circle(canvas, centre, int(rng.integers(5, 60)), 1, 1)
    labels = size_filtered_components(canvas > 0, 20)
    return labels


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("k", [1, 2, 7])
def test_bifurcation_cuts_equal_the_walk_over_every_vertex(seed, k):
    labels = _edge_labels(seed)
    ys, xs = np.nonzero(labels)
    forest = _grow_forest(ys, xs, labels[ys, xs], labels.shape)
    limit = Parameters().max_direction_change
    cut, change = _bifurcation_cuts(forest, k, limit)
    ref_cut, ref_change = _reference_bifurcation_cuts(forest, k, limit)
    assert len(ref_cut) > 10  # the scenes have many bifurcations
    np.testing.assert_array_equal(cut, ref_cut)
    np.testing.assert_array_equal(change, ref_change)


def test_direction_cut_unchanged(monkeypatch):
    from pipeline import feature_extraction

    labels = _edge_labels(5)
    params = Parameters()
    result = direction_cut(labels, params)
    monkeypatch.setattr(feature_extraction, "_bifurcation_cuts", _reference_bifurcation_cuts)
    ref = direction_cut(labels, params)
    for got, want in zip(result, ref, strict=True):
        np.testing.assert_array_equal(got, want)
    assert result[0].max() > labels.max()  # the cut split components
