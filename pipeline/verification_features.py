"""What the verification stage measures on each candidate: one feature vector per line, vectorised.

Every feature is computed from what the earlier stages already hold (the
candidate's border pairs and fits, 3.2.3; the feature extraction's maps,
3.2.2; the image; and after 3D filtering its measurements, 3.2.5) and is made
to mean the same on any camera: lengths are divided by the image diagonal,
widths by the line's own width, intensities by the image's contrast and
gradients by Canny's high threshold (eq. 31). All pairs of all candidates
are processed as one array; a candidate's value is a median (or fraction)
over its pairs.

Profiles across a line are sampled along the direction from B1 to B2 at the
pair's centre: inside (the centre), beside (``w/2 + 2 s`` px out on each
side) and around (``w/2 + 3 s .. w/2 + 10 s`` px out, for clutter), where
``s`` is the image diagonal over a 960x540 image's (at least 1): the same
neighbourhood of the scene at any resolution of the same camera.
"""

from __future__ import annotations

import cv2
import numpy as np

from .feature_extraction import remap_points

FEATURES_VERSION = 6
"""Changes whenever a feature's definition changes: a model trained on other features is refused."""

FEATURES_2D: tuple[tuple[str, str], ...] = (
    ("length", "centre-curve length / image diagonal"),
    (
        "length_share",
        "length / the longest 2D candidate's length on the image (an image's wires are its longest "
        "lines: scale-free, what clutter is short against)",
    ),
    ("elongation", "length / median width (px / px)"),
    ("width", "median distance between matching border pixels / image diagonal"),
    ("width_spread", "interquartile range / median of that distance along the line"),
    ("sag", "bend of the B1 parabola: |a2| * length / 4 (sag over length, eq. 39)"),
    ("fit_error", "root of the mean B1 and B2 fit MSE / median width (3.2.3.1)"),
    ("parallel_fraction", "matched pairs / B1 pixels (|B2|/|B1|, 3.2.3.2)"),
    ("border_balance", "smaller / larger of |B1| and |B2|"),
    ("direction_diff", "median |sin| of the angle between the two borders' tangents (eq. 48)"),
    (
        "ridge",
        "median contrast of the inside against the nearer of its two sides, in the "
        "line's polarity / image contrast (a wire on sky > 0, a step edge ~ 0)",
    ),
    ("step", "median |left side - right side| / image contrast (an object's edge)"),
    (
        "same_sign",
        "fraction of pairs whose inside is darker (or lighter) than both sides, best polarity",
    ),
    ("ridge_snr", "ridge / median change of the side intensities between neighbouring pairs"),
    ("inside_spread", "interquartile range of the inside intensity / image contrast"),
    (
        "side_spread",
        "interquartile range of the side intensities / image contrast (sky smooth, leaves not)",
    ),
    ("chroma_inside", "median Lab chroma at the centre / 100 (wires are grey)"),
    ("colour_diff", "median Lab a*b* distance inside to the sides / 100"),
    (
        "border_gradient",
        "median gradient magnitude on both borders / Canny's high threshold (eq. 31)",
    ),
    ("gradient_balance", "smaller / larger median gradient magnitude of the two borders"),
    ("gradient_spread", "interquartile range / median of the border gradient magnitude"),
    ("clutter", "fraction of Canny edge pixels 3s-10s px beside the borders (other edges around)"),
    (
        "clutter_gradient",
        ("median gradient magnitude 3s-10s px beside the borders / Canny's high threshold"),
    ),
    ("centre_edges", "fraction of centre pixels that are Canny edge pixels (3.2.3.3)"),
)
"""2D features, in order: (name, one-line definition)."""

FEATURES_3D: tuple[tuple[str, str], ...] = (
    (
        "depth_agreement",
        "fraction of pairs whose stereo depth lies in [Zlower, Zupper] (eq. 54-61)",
    ),
    (
        "thickness_agreement",
        "fraction of pairs whose 3D thickness lies in [Wmin, Thd_upper] (eq. 62-65)",
    ),
    (
        "depth_margin",
        "median position of the stereo depth in [Zlower, Zupper], 0..1 (outside: <0 or >1)",
    ),
    ("thickness_3d", "median 3D thickness / Wmax"),
    ("thickness_3d_spread", "interquartile range / median of the 3D thickness"),
    ("disparity_valid", "fraction of centre pixels with a stereo disparity"),
    ("disparity_spread", "median absolute deviation / median of the raw centre disparity"),
    (
        "disparity_roughness",
        "median |change| of the filtered centre disparity between pairs / its median",
    ),
    (
        "disparity_beside",
        "median (disparity beside - at the centre) / centre disparity (wire before background)",
    ),
    (
        "disparity_fit",
        "median |centre disparity - its quadratic fit along the line| px (a wire's disparity is "
        "smooth in image position)",
    ),
    (
        "collinear",
        "share of points 5s-60s px beyond both ends, along the end tangents, within 2s px of "
        "another 2D candidate's centre curve running the same way (|sin| < 0.25): the other "
        "pieces of a wire that a branch cut (stereo pairs only: single images score without it)",
    ),
)
"""Stereo features added after 3D filtering, in order."""

NAMES_2D = tuple(name for name, _ in FEATURES_2D)
NAMES_3D = NAMES_2D + tuple(name for name, _ in FEATURES_3D)
_CLUTTER_OFFSETS = np.arange(3.0, 11.0, 1.0)
_COLLINEAR_OFFSETS = np.arange(5.0, 61.0, 5.0)
_SIDE_GAP = 2.0
_REFERENCE_DIAGONAL = float(np.hypot(960, 540))


def _grouped(values: np.ndarray, owner: np.ndarray, n: int, q: tuple[float, ...]) -> np.ndarray:
    """Per-candidate quantiles ``q`` of ``values`` (``owner`` ascending); NaNs ignored; (n,
    len(q))."""
    out = np.full((n, len(q)), np.nan)
    ok = np.isfinite(values)
    v, o = values[ok], owner[ok]
    if not len(v):
        return out
    lo, hi = v.min(), v.max()
    key = o + (v - lo) / ((hi - lo) * 1.0001 + 1e-300)  # sorts by owner, then value, in one sort
    order = np.argsort(key)
    v = v[order]
    count = np.bincount(o, minlength=n)
    start = np.r_[0, np.cumsum(count)[:-1]]
    has = count > 0
    for j, quantile in enumerate(q):
        pos = start[has] + quantile * (count[has] - 1)
        low = np.floor(pos).astype(np.int64)
        high = np.minimum(low + 1, start[has] + count[has] - 1)
        frac = pos - low
        out[has, j] = v[low] * (1 - frac) + v[high] * frac
    return out


def _median(values, owner, n):
    return _grouped(np.asarray(values, np.float64), owner, n, (0.5,))[:, 0]


def _iqr_ratio(values, owner, n):
    q = _grouped(np.asarray(values, np.float64), owner, n, (0.25, 0.5, 0.75))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (q[:, 2] - q[:, 0]) / np.abs(q[:, 1])


def _mean(values, owner, n):
    return np.bincount(owner, np.asarray(values, np.float64), minlength=n) / np.maximum(
        np.bincount(owner, minlength=n), 1
    )


class ImageCues:
    """The per-image maps the features sample (colour, gradient, edges), the image's contrast, and
    the length of its longest 2D candidate and their centre curves (of ``candidates``; without
    them, of the lines :func:`features_2d` or :func:`features_3d` scores)."""

    def __init__(self, rgb: np.ndarray, features, candidates=()):
        rgb = np.asarray(rgb)
        self.rgb = rgb if rgb.dtype == np.uint8 else np.clip(rgb, 0, 255).astype(np.uint8)
        lo, hi = np.percentile(_lab(self.rgb[::4, ::4].reshape(-1, 3))[:, 0], (5, 95))
        self.contrast = max(float(hi - lo), 1.0)
        self.magnitude = np.asarray(features.gradient_magnitude, np.float32)
        self.threshold = max(float(features.threshold_high), 1e-9)
        self.edges = np.asarray(features.edge_map_initial, np.uint8)
        height, width = self.rgb.shape[:2]
        self.shape = (height, width)
        self.diagonal = float(np.hypot(width, height))
        self.scale = max(1.0, self.diagonal / _REFERENCE_DIAGONAL)  # profile offsets are times this
        self.longest = max((c.length_px for c in candidates), default=None)
        self.candidates = tuple(candidates)
        self._curves: tuple | None = None

    def curves(self, lines):
        """A k-d tree of the centre-curve points of the image's 2D candidates (without them, of
        ``lines``), each point's unit direction along its curve and its candidate's id; built
        once per image."""
        if self._curves is not None and self.candidates:
            return self._curves
        from scipy.spatial import cKDTree

        reference = self.candidates or tuple(lines)
        centres, owner, start, end, *_ = _end_tangents(reference)
        ahead = np.minimum(np.arange(len(centres)) + 2, end[owner])
        behind = np.maximum(np.arange(len(centres)) - 2, start[owner])
        local = centres[ahead] - centres[behind]
        local /= np.maximum(np.hypot(local[:, 0], local[:, 1]), 1e-9)[:, None]
        ids = np.array([line.id for line in reference])[owner]
        curves = (cKDTree(centres), local, ids)
        if self.candidates:
            self._curves = curves
        return curves

    def lab(self, xy: np.ndarray) -> np.ndarray:
        """CIE Lab (L 0..100) at ``(x, y)`` points, (N, 3)."""
        return _lab(remap_points(self.rgb, xy))

    def edge(self, xy: np.ndarray) -> np.ndarray:
        """1 where the nearest pixel is a Canny edge pixel (E, 3.2.2), else 0."""
        xy = np.rint(np.asarray(xy)).astype(np.int64)
        x = xy[:, 0].clip(0, self.shape[1] - 1)
        y = xy[:, 1].clip(0, self.shape[0] - 1)
        return self.edges[y, x].astype(np.float64)


def _lab(rgb: np.ndarray) -> np.ndarray:
    """CIE Lab of (N, 3) RGB values 0..255 (L 0..100, a* and b* about -128..127)."""
    values = np.asarray(rgb, np.float32).reshape(1, -1, 3) / 255.0
    if values.shape[1] == 0:
        return np.zeros((0, 3), np.float32)
    return cv2.cvtColor(values, cv2.COLOR_RGB2LAB).reshape(-1, 3)


def features_2d(lines, cues: ImageCues) -> np.ndarray:
    """The 2D feature matrix (len(lines), len(FEATURES_2D)) of candidates on one image."""
    lines = tuple(lines)
    n = len(lines)
    out = np.zeros((n, len(FEATURES_2D)))
    if n == 0:
        return out
    counts = np.array([len(line.pairs) for line in lines])
    owner = np.repeat(np.arange(n), counts)
    pairs = np.concatenate([line.pairs for line in lines]).reshape(-1, 4)
    p1, p2 = pairs[:, 0:2], pairs[:, 2:4]
    centre = (p1 + p2) / 2
    delta = p2 - p1
    w = np.maximum(np.hypot(delta[:, 0], delta[:, 1]), 1e-6)
    normal = delta / w[:, None]
    centres = np.concatenate([line.centre for line in lines]).reshape(-1, 2)
    step = np.r_[0.0, np.hypot(*np.diff(centres, axis=0).T)]
    step[np.r_[0, np.cumsum([len(line.centre) for line in lines])[:-1]]] = (
        0.0  # no step between lines
    )
    length = np.bincount(
        np.repeat(np.arange(n), [len(line.centre) for line in lines]), step, minlength=n
    )
    w_med = _median(w, owner, n)
    f: dict[str, float | np.ndarray] = dict.fromkeys(NAMES_2D, 0.0)
    f["length"] = length / cues.diagonal
    longest = cues.longest if cues.longest is not None else length.max()
    f["length_share"] = np.minimum(length / max(longest, 1e-9), 1.0)
    f["elongation"] = length / np.maximum(w_med, 1e-6)
    f["width"] = w_med / cues.diagonal
    f["width_spread"] = _iqr_ratio(w, owner, n)
    f["sag"] = np.array([abs(line.fit1.coefficients[2]) for line in lines]) * length / 4
    mse = np.array([(line.fit1.mse + line.fit2.mse) / 2 for line in lines])
    f["fit_error"] = np.sqrt(np.maximum(mse, 0)) / np.maximum(w_med, 1e-6)
    b1 = np.array([len(line.border1) for line in lines], np.float64)
    b2 = np.array([len(line.border2) for line in lines], np.float64)
    f["parallel_fraction"] = counts / np.maximum(b1, 1)
    f["border_balance"] = np.minimum(b1, b2) / np.maximum(np.maximum(b1, b2), 1)
    f["direction_diff"] = _median(np.abs(_tangent_sin(lines, pairs, counts)), owner, n)

    # profiles across the line: inside, beside (both sides), around (clutter)
    side = (w / 2 + _SIDE_GAP * cues.scale)[:, None] * normal
    lab_in, lab_a, lab_b = cues.lab(centre), cues.lab(centre - side), cues.lab(centre + side)
    inside, a, b = lab_in[:, 0], lab_a[:, 0], lab_b[:, 0]
    ca, cb = a - inside, b - inside
    dark, bright = np.minimum(ca, cb), np.minimum(-ca, -cb)
    dark_m, bright_m = _median(dark, owner, n), _median(bright, owner, n)
    polarity = np.where(dark_m >= bright_m, 1.0, -1.0)
    ridge = np.maximum(dark_m, bright_m)
    f["ridge"] = ridge / cues.contrast
    f["step"] = _median(np.abs(ca - cb), owner, n) / cues.contrast
    pol = polarity[owner]
    f["same_sign"] = _mean((np.minimum(pol * ca, pol * cb) > 0).astype(np.float64), owner, n)
    first = np.r_[True, owner[1:] != owner[:-1]]
    change = np.abs(np.r_[0.0, np.diff(a)]) + np.abs(np.r_[0.0, np.diff(b)])
    change[first] = np.nan
    noise = _median(change / 2, owner, n)
    f["ridge_snr"] = ridge / np.maximum(np.nan_to_num(noise, nan=0.0), 0.25)
    f["inside_spread"] = _iqr(inside, owner, n) / cues.contrast
    f["side_spread"] = (_iqr(a, owner, n) + _iqr(b, owner, n)) / 2 / cues.contrast
    ab_in = lab_in[:, 1:]
    ab_side = (lab_a[:, 1:] + lab_b[:, 1:]) / 2
    f["chroma_inside"] = _median(np.hypot(ab_in[:, 0], ab_in[:, 1]), owner, n) / 100
    f["colour_diff"] = _median(np.hypot(*(ab_in - ab_side).T), owner, n) / 100

    m1, m2 = remap_points(cues.magnitude, p1), remap_points(cues.magnitude, p2)
    g1, g2 = _median(m1, owner, n), _median(m2, owner, n)
    f["border_gradient"] = (g1 + g2) / 2 / cues.threshold
    f["gradient_balance"] = np.minimum(g1, g2) / np.maximum(np.maximum(g1, g2), 1e-9)
    f["gradient_spread"] = _iqr_ratio(np.r_[m1, m2], np.r_[owner, owner], n)

    offsets = (w / 2)[:, None] + cues.scale * _CLUTTER_OFFSETS[None, :]
    around = np.concatenate(
        [
            centre[:, None, :] - offsets[..., None] * normal[:, None, :],
            centre[:, None, :] + offsets[..., None] * normal[:, None, :],
        ],
        axis=1,
    )
    flat = around.reshape(-1, 2)
    k = around.shape[1]
    f["clutter"] = _mean(cues.edge(flat).reshape(-1, k).mean(1), owner, n)
    f["clutter_gradient"] = (
        _median(remap_points(cues.magnitude, flat).reshape(-1, k).mean(1), owner, n)
        / cues.threshold
    )
    f["centre_edges"] = _mean(cues.edge(centre), owner, n)
    for j, name in enumerate(NAMES_2D):
        out[:, j] = f[name]
    return np.nan_to_num(out, nan=0.0, posinf=1e3, neginf=-1e3)


def _end_tangents(lines):
    """The centre curves concatenated, their owners, and each line's two ends with the unit
    tangents pointing out of the line (end minus the centre point a fifth of the way in)."""
    counts = np.array([len(line.centre) for line in lines])
    centres = np.concatenate([line.centre for line in lines]).reshape(-1, 2).astype(np.float64)
    start = np.r_[0, np.cumsum(counts)[:-1]]
    end = start + counts - 1
    m = np.minimum(np.maximum(counts // 5, 1), counts - 1)
    tips = np.concatenate([centres[start], centres[end]])
    tangent = np.concatenate([centres[start] - centres[start + m], centres[end] - centres[end - m]])
    norm = np.hypot(tangent[:, 0], tangent[:, 1])
    owner = np.repeat(np.arange(len(lines)), counts)
    return centres, owner, start, end, tips, tangent / np.maximum(norm, 1e-9)[:, None], norm > 0


def _collinear(lines, cues: ImageCues) -> np.ndarray:
    """Per line, the share of the points beyond its two ends that lie within 2s px of another 2D
    candidate's centre curve whose direction there is within |sin| < 0.25 of the end tangent."""
    n = len(lines)
    *_, tips, tangent, ok = _end_tangents(lines)
    tree, local, ids = cues.curves(lines)
    me = np.repeat(np.tile([line.id for line in lines], 2), len(_COLLINEAR_OFFSETS))
    k = len(_COLLINEAR_OFFSETS)
    points = tips[:, None, :] + (cues.scale * _COLLINEAR_OFFSETS)[None, :, None] * tangent[:, None]
    direction = np.repeat(tangent, k, axis=0)
    distance, index = tree.query(points.reshape(-1, 2), k=8, distance_upper_bound=2 * cues.scale)
    found = np.isfinite(distance)
    index = np.where(found, index, 0)
    sin = np.abs(local[index, 0] * direction[:, None, 1] - local[index, 1] * direction[:, None, 0])
    hit = (found & (sin < 0.25) & (ids[index] != me[:, None])).any(1) & np.repeat(ok, k)
    per_end = hit.reshape(-1, k).mean(1)
    return (per_end[:n] + per_end[n:]) / 2


def _iqr(values, owner, n):
    q = _grouped(np.asarray(values, np.float64), owner, n, (0.25, 0.75))
    return q[:, 1] - q[:, 0]


def _tangent_sin(lines, pairs, counts) -> np.ndarray:
    """Per pair, sin of the angle between B1's and B2's fitted tangents there (eq. 46, 48)."""
    fits = [(line.fit1, line.fit2) for line in lines]
    angles = []
    for (fit1, fit2), k in zip(fits, counts.tolist(), strict=True):
        angles.append(
            np.array([[fit1.angle, *fit1.coefficients, fit2.angle, *fit2.coefficients]]).repeat(
                k, 0
            )
        )
    params = np.concatenate(angles)
    phis = []
    for col, xy in ((0, pairs[:, 0:2]), (4, pairs[:, 2:4])):
        alpha, a1, a2 = params[:, col], params[:, col + 2], params[:, col + 3]
        u = xy[:, 0] * np.cos(alpha) + xy[:, 1] * np.sin(alpha)
        phis.append(alpha + np.arctan(a1 + 2 * a2 * u))
    return np.sin(phis[0] - phis[1])


BESIDE_GAP_PX = 3.0
"""``disparity_beside`` reads the disparity this many px (times the image's scale) beyond each
border of a pair."""


def beside_points(lines, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per border pair of ``lines``: its middle and the points :data:`BESIDE_GAP_PX` ``scale`` px
    beyond either border along the pair (``disparity_beside``: the background beside a line).

    The depth stage matches the tiles around them with the candidates' own (one plan of blocks).
    """
    pairs = np.concatenate([line.pairs for line in lines]).reshape(-1, 4)
    delta = pairs[:, 2:4] - pairs[:, 0:2]
    w = np.maximum(np.hypot(delta[:, 0], delta[:, 1]), 1e-6)
    mid = (pairs[:, 0:2] + pairs[:, 2:4]) / 2
    side = (w / 2 + BESIDE_GAP_PX * scale)[:, None] * delta / w[:, None]
    return mid, mid - side, mid + side


def features_3d(
    lines, measurements, depth, cues: ImageCues, params, base: np.ndarray | None = None
) -> np.ndarray:
    """2D features followed by the stereo ones (len(lines), len(NAMES_3D)) for candidates after 3D
    filtering.

    ``measurements`` are 3D filtering's :class:`~pipeline.filtering_3d.LineMeasurement3D` of the
    same lines, in the same order; ``base`` their 2D features when already computed.
    """
    lines = tuple(lines)
    n = len(lines)
    base = features_2d(lines, cues) if base is None else base
    extra = np.zeros((n, len(FEATURES_3D)))
    if n == 0:
        return np.concatenate([base, extra], axis=1)
    counts = np.array([len(m.centre_px) for m in measurements])
    owner = np.repeat(np.arange(n), counts)
    cat = {
        name: np.concatenate([np.asarray(getattr(m, name), np.float64) for m in measurements])
        for name in ("z_stereo_cm", "z_lower_cm", "z_upper_cm", "thickness_cm", "centre_disparity")
    }
    centre = np.concatenate([m.centre_px for m in measurements]).astype(np.int64)
    disparity = depth.disparity_map  # computed where read (pipeline.depth.LazyMap)
    raw = disparity[centre[:, 1], centre[:, 0]].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = (cat["z_stereo_cm"] - cat["z_lower_cm"]) / (cat["z_upper_cm"] - cat["z_lower_cm"])
    margin = np.where(np.isfinite(margin), np.clip(margin, -2, 3), np.nan)
    e = {}
    e["depth_agreement"] = np.array([m.depth_agreement for m in measurements])
    e["thickness_agreement"] = np.array([m.thickness_agreement for m in measurements])
    e["depth_margin"] = np.nan_to_num(_median(margin, owner, n), nan=-2.0)
    e["thickness_3d"] = _median(cat["thickness_cm"], owner, n) / params.w_max
    e["thickness_3d_spread"] = _iqr_ratio(cat["thickness_cm"], owner, n)
    e["disparity_valid"] = _mean(np.isfinite(raw), owner, n)
    d_med = _median(raw, owner, n)
    e["disparity_spread"] = _median(np.abs(raw - d_med[owner]), owner, n) / np.maximum(d_med, 0.5)
    dc = cat["centre_disparity"]
    first = np.r_[True, owner[1:] != owner[:-1]]
    rough = np.abs(np.r_[0.0, np.diff(dc)])
    rough[first] = np.nan
    e["disparity_roughness"] = _median(rough, owner, n) / np.maximum(d_med, 0.5)
    mid, left_of, right_of = beside_points(lines, cues.scale)
    beside = (
        remap_points(disparity.around(left_of), left_of)
        + remap_points(disparity.around(right_of), right_of)
    ) / 2
    e["disparity_beside"] = _median(beside - raw, owner, n) / np.maximum(d_med, 0.5)
    e["disparity_fit"] = _median(np.abs(raw - _quadratic_fit(mid, raw, owner, n)), owner, n)
    e["collinear"] = _collinear(lines, cues)
    extra = np.stack([e[name] for name, _ in FEATURES_3D], axis=1)
    return np.nan_to_num(np.concatenate([base, extra], axis=1), nan=0.0, posinf=1e3, neginf=-1e3)


def _quadratic_fit(xy: np.ndarray, values: np.ndarray, owner: np.ndarray, n: int) -> np.ndarray:
    """Per point, its candidate's least-squares quadratic in the position along the candidate's
    principal direction, fitted to the finite ``values`` (NaN where a candidate has under 3)."""
    ok = np.isfinite(values)
    count = np.bincount(owner, ok, minlength=n)
    mean = (
        np.stack([np.bincount(owner, xy[:, k], minlength=n) for k in (0, 1)], 1)
        / np.maximum(np.bincount(owner, minlength=n), 1)[:, None]
    )
    dx, dy = (xy - mean[owner]).T
    angle = 0.5 * np.arctan2(
        2 * np.bincount(owner, dx * dy, minlength=n),
        np.bincount(owner, dx * dx - dy * dy, minlength=n),
    )
    t = dx * np.cos(angle[owner]) + dy * np.sin(angle[owner])
    reach = np.zeros(n)
    np.maximum.at(reach, owner, np.abs(t))
    t = t / np.maximum(reach[owner], 1e-9)  # -1..1 along each candidate, for conditioning
    v = np.where(ok, values, 0.0)
    w = ok.astype(np.float64)
    moments = [np.bincount(owner, w * t**k, minlength=n) for k in range(5)]
    a = np.stack([np.stack(moments[i : i + 3], 1) for i in range(3)], 1) + 1e-9 * np.eye(3)
    b = np.stack([np.bincount(owner, v * t**k, minlength=n) for k in range(3)], 1)
    coef = np.linalg.solve(a, b[..., None])[..., 0]
    fit = coef[owner, 0] + coef[owner, 1] * t + coef[owner, 2] * t**2
    return np.where(count[owner] >= 3, fit, np.nan)
