"""The normal search (3.2.3.2, eq. 46-47) reading packed neighbour bits equals the plain search.

:func:`pipeline.detection_2d._normal_search` reads one byte per pixel and offset holding the
pixel's edge flag and its four neighbours' (:func:`edge_neighbourhood`) instead of three reads of
the edge map, and clears a bit where it met B1 itself. The reference below is the plain form: three
reads, three hit arrays. Both must return the same offsets and pixels on edge maps with many
components, B1 pixels next to their own edges, and normals along the axes (a guard equal to the
pixel itself) and the diagonals.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pipeline.detection_2d import _OFFSET_BLOCK, _normal_search, edge_neighbourhood


def _reference_search(x, y, own, theta, side, edge_flat, label_flat, row_length, pad, offsets):
    m = len(x)
    found = np.full(m, -1, np.int64)
    mx = np.zeros(m, np.int64)
    my = np.zeros(m, np.int64)
    dx_all, dy_all = side * np.cos(theta), side * np.sin(theta)
    sx_all, sy_all = np.sign(dx_all).astype(np.int32), np.sign(dy_all).astype(np.int32)
    base_all = ((y + pad) * row_length + x + pad).astype(np.int32)
    row_length = np.int32(row_length)
    remaining = np.arange(m)
    for lo in range(0, offsets.shape[1], _OFFSET_BLOCK):
        if not len(remaining):
            break
        block = offsets[:, lo : lo + _OFFSET_BLOCK]
        r = remaining
        ox = np.floor(dx_all[r, None] * block + 0.5).astype(np.int32)
        oy = np.floor(dy_all[r, None] * block + 0.5).astype(np.int32)
        main = base_all[r, None] + oy * row_length + ox
        guard1 = main - sx_all[r, None]
        guard2 = main - (sy_all[r] * row_length)[:, None]
        hits = (edge_flat[main], edge_flat[guard1], edge_flat[guard2])
        places = (main, guard1, guard2)

        def first_hit(rows, hits=hits, places=places):
            h = hits[0][rows] | hits[1][rows] | hits[2][rows]
            f = np.argmax(h, 1)
            w = np.where(hits[0][rows, f], 0, np.where(hits[1][rows, f], 1, 2))
            return h.any(1), f, w, np.choose(w, [p[rows, f] for p in places])

        rows = np.nonzero((hits[0] | hits[1] | hits[2]).any(1))[0]
        _, first, which, where = first_hit(rows)
        valid = np.ones(len(rows), bool)
        mine = np.nonzero(label_flat[where] == own[r[rows]])[0]
        while len(mine):
            for k in range(3):
                sel = mine[which[mine] == k]
                hits[k][rows[sel], first[sel]] = False
            has, first[mine], which[mine], where[mine] = first_hit(rows[mine])
            valid[mine[~has]] = False
            mine = mine[has & (label_flat[where[mine]] == own[r[rows[mine]]])]
        rows, first, which = rows[valid], first[valid], which[valid]
        rg = r[rows]
        found[rg] = lo + first
        mx[rg] = x[rg] + ox[rows, first] - np.where(which == 1, sx_all[rg], 0)
        my[rg] = y[rg] + oy[rows, first] - np.where(which == 2, sy_all[rg], 0)
        keep = np.ones(len(r), bool)
        keep[rows] = False
        remaining = r[keep]
    return found, mx, my


def _scene(seed: int, shape=(160, 220)):
    """Labelled edge map: random thick and thin line segments and scattered pixels."""
    rng = np.random.default_rng(seed)
    canvas = np.zeros(shape, np.uint8)
    for _ in range(40):
        p, q = rng.integers(0, shape[::-1], 2), rng.integers(0, shape[::-1], 2)
        cv2.line(canvas, tuple(map(int, p)), tuple(map(int, q)), 1, int(rng.integers(1, 3)))
    canvas[rng.random(shape) < 0.01] = 1
    _, labels = cv2.connectedComponents(canvas, connectivity=8, ltype=cv2.CV_32S)
    return labels


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("side", [1.0, -1.0])
def test_normal_search_equals_the_plain_search(seed, side):
    labels = _scene(seed)
    rng = np.random.default_rng(100 + seed)
    ys, xs = np.nonzero(labels)
    own = labels[ys, xs]
    theta = rng.uniform(0, 2 * np.pi, len(xs))
    axis = rng.random(len(xs)) < 0.4  # along the axes and diagonals: sign(cos) or sign(sin) is 0
    theta[axis] = rng.integers(0, 8, int(axis.sum())) * np.pi / 4
    pad = 22
    padded = np.pad(labels, pad)
    label_flat = padded.ravel()
    offsets = np.arange(2, 21, dtype=np.float64)[None, :]
    args = (xs.astype(np.int64), ys.astype(np.int64), own, theta, side)
    tail = (label_flat, padded.shape[1], pad, offsets)
    code = edge_neighbourhood(label_flat > 0, padded.shape[1])
    found, mx, my = _normal_search(*args, code, *tail)
    ref = _reference_search(*args, label_flat > 0, *tail)
    np.testing.assert_array_equal(found, ref[0])
    np.testing.assert_array_equal(mx, ref[1])
    np.testing.assert_array_equal(my, ref[2])
    hit = found >= 0
    assert 0.05 < hit.mean() < 1.0  # some pixels find an edge, some do not
    assert np.all(labels[my[hit], mx[hit]] > 0)
    assert np.all(labels[my[hit], mx[hit]] != own[hit])  # never B1 itself


def test_edge_neighbourhood_bits_are_the_neighbours():
    labels = _scene(7, (40, 50))
    edge = np.pad(labels > 0, 1)
    code = edge_neighbourhood(edge.ravel(), edge.shape[1]).reshape(edge.shape)
    inner = (slice(1, -1), slice(1, -1))
    for bit, (dy, dx) in enumerate(((0, 0), (0, 1), (0, -1), (1, 0), (-1, 0))):
        neighbour = np.roll(edge, (-dy, -dx), axis=(0, 1))
        np.testing.assert_array_equal((code[inner] >> bit) & 1, neighbour[inner])
