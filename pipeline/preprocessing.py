"""Pre-processing (3.2.1.3-3.2.1.6): rectification, common-ROI crop, L*a*b* lightness, enhancement.

Figure 64: the rectification maps are computed once per calibration
(:class:`Rectifier`), every new pair is remapped and cropped to the common ROI,
converted to CIE L*a*b* (D65) and its lightness L enhanced with Yang's filter
(eq. 28-30). :func:`preprocess_pair` returns the frozen :class:`PreprocessedPair`
the later stages take; :func:`preprocess_image` does the monocular part.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .calibration import StereoCalibration
from .errors import InputError, ParameterError
from .lines import frozen_array
from .parameters import Parameters

_NEIGHBOUR_HALF = ((0, 1), (1, -1), (1, 0), (1, 1))
"""Half of the 8-neighbourhood as (di, dj); the other half is its negation."""

STRIP_ROWS = 64
"""Rows per strip of the per-pixel pre-processing: its temporaries stay in the processor's cache
(and small in memory) whatever the image size, so time grows with the pixels alone."""


def check_pair(
    left: np.ndarray,
    right: np.ndarray,
    image_size: tuple[int, int] | None = None,
    left_name: str = "left image",
    right_name: str = "right image",
    expected: str = "the calibration's image size",
) -> None:
    """Raise :class:`InputError` naming the image when the two views differ in size or from
    ``image_size``."""
    for image, name in ((left, left_name), (right, right_name)):
        if not isinstance(image, np.ndarray) or image.ndim not in (2, 3) or image.size == 0:
            raise InputError(
                f"{name}: not an image array (got {type(image).__name__} "
                f"of shape {getattr(image, 'shape', None)})"
            )
    lw, lh = left.shape[1], left.shape[0]
    rw, rh = right.shape[1], right.shape[0]
    if (lw, lh) != (rw, rh):
        raise InputError(
            f"{right_name}: image is {rw}x{rh} but {left_name} is {lw}x{lh}: "
            "the two views of a pair must have the same size"
        )
    if image_size is not None and (lw, lh) != tuple(image_size):
        raise InputError(
            f"{left_name}: image is {lw}x{lh} but {expected} is {image_size[0]}x{image_size[1]}"
        )


def same_rectification(a: StereoCalibration, b: StereoCalibration) -> bool:
    """True when two calibrations give the same maps and crop (same sizes, K, D, R1/R2, P1/P2,
    common ROI)."""
    if a is b:
        return True
    if a.image_size != b.image_size or a.common_roi != b.common_roi:
        return False
    return all(
        np.array_equal(getattr(a, n), getattr(b, n))
        for n in ("K1", "D1", "K2", "D2", "R1", "R2", "P1", "P2")
    )


class Rectifier:
    """Undistortion + rectification maps of one calibration (3.2.1.3), and the common-ROI crop
    (3.2.1.4).

    ``initUndistortRectifyMap`` runs once here (fixed-point CV_16SC2 maps, as the
    stereo_calib sample uses); :meth:`rectify` only calls ``remap`` and slices.
    ``crop_offset`` is the (x, y) of the crop in the rectified image: add it to a
    cropped pixel to get the rectified one. ``Q`` is the calibration's Q adjusted
    for the crop, so reprojected world points of the cropped images are valid.
    """

    def __init__(self, calibration: StereoCalibration, interpolation: int = cv2.INTER_LINEAR):
        self.calibration = calibration
        self.image_size = calibration.image_size
        self.interpolation = interpolation
        c = calibration
        self._maps = [
            cv2.initUndistortRectifyMap(K, D, R, P, c.image_size, cv2.CV_16SC2)
            for K, D, R, P in ((c.K1, c.D1, c.R1, c.P1), (c.K2, c.D2, c.R2, c.P2))
        ]
        self.roi = c.common_roi
        self.crop_offset = c.crop_offset
        self.output_size = c.rectified_size
        self.Q = c.cropped_Q()

    def rectify(
        self,
        left: np.ndarray,
        right: np.ndarray,
        crop: bool = True,
        left_name: str = "left image",
        right_name: str = "right image",
    ) -> tuple[np.ndarray, np.ndarray]:
        """Remap a raw pair (RGB or grey) and crop it to the common ROI (``crop=False``: full
        rectified views)."""
        check_pair(left, right, self.image_size, left_name, right_name)
        x, y, w, h = self.roi
        out = []
        for image, (map1, map2) in zip((left, right), self._maps, strict=True):
            rectified = cv2.remap(
                image, map1, map2, self.interpolation, borderMode=cv2.BORDER_CONSTANT
            )
            out.append(rectified[y : y + h, x : x + w] if crop else rectified)
        return out[0], out[1]


def lab_lightness(rgb: np.ndarray) -> np.ndarray:
    """CIE 1976 L* (D65) of an RGB image, scaled to 0..255 as float32 (3.2.1.5).

    The method uses MATLAB's ``rgb2lab`` (sRGB input, D65 white), whose L* lies in
    0..100. OpenCV's ``COLOR_RGB2Lab`` also assumes sRGB with a D65 white; on float
    input in [0, 1] it returns that same L* in 0..100 (checked against MATLAB's
    values for the primaries to 0.01), while on 8-bit input it returns
    round(L* * 255 / 100), quantised to whole levels. We convert the float image and
    scale L* by 255 / 100, so L keeps its fractions and spans the 0..255 range that
    eq. 28-30 (divisions by 255) expect. a* and b* are not used later.
    ``rgb`` is uint8 (H, W, 3) or a float image in [0, 1]; a grey (H, W) image is
    taken as R = G = B.
    """
    image = np.asarray(rgb)
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    if image.ndim != 3 or image.shape[2] != 3:
        raise InputError(
            f"lab_lightness needs an RGB (H, W, 3) or grey (H, W) image, got shape {image.shape}"
        )
    if image.dtype != np.uint8 and not np.issubdtype(image.dtype, np.floating):
        raise InputError(f"lab_lightness needs uint8 or float RGB, got {image.dtype}")
    out = np.empty(image.shape[:2], np.float32)
    # per pixel: strips give the whole image's values; their buffers serve every strip
    rgb_buffer = np.empty((min(STRIP_ROWS, image.shape[0]),) + image.shape[1:], np.float32)
    lab_buffer = np.empty_like(rgb_buffer)
    for rows in _strips(image.shape[0]):
        part, lab = rgb_buffer[: rows.stop - rows.start], lab_buffer[: rows.stop - rows.start]
        if image.dtype == np.uint8:
            np.divide(image[rows], np.float32(255.0), out=part, dtype=np.float32)
        else:
            part[:] = np.clip(image[rows], 0.0, 1.0)
        cv2.cvtColor(part, cv2.COLOR_RGB2Lab, dst=lab)
        np.multiply(lab[:, :, 0], np.float32(255.0 / 100.0), out=out[rows])
    return out


def _strips(height: int) -> list[slice]:
    """Row strips of :data:`STRIP_ROWS` covering ``height`` rows, in order."""
    return [slice(a, min(a + STRIP_ROWS, height)) for a in range(0, height, STRIP_ROWS)]


def _signed_power(x: np.ndarray, exponent: float, out: np.ndarray) -> np.ndarray:
    """``sign(x) |x|^exponent`` into ``out`` (float32; the sign copied, equal to multiplying by
    ``sign(x)``)."""
    np.abs(x, out=out)
    np.power(out, np.float32(exponent), out=out, dtype=np.float32)
    return np.copysign(out, x, out=out)


def enhance(L: np.ndarray, gain_a: float = 35.0, gain_b: float = 12.0) -> np.ndarray:
    """Yang's (2013) contrast enhancement of the lightness L (3.2.1.6, eq. 28-30), float32.

    Over the 8 neighbours (i, j) != (0, 0) of each pixel (m, n):

    - eq. 28, sharpness mask: ``lap = B * sum s((L(m,n) - L(m+i,n+j)) / 255)`` with
      ``s(x) = sign(x) |x|^(3/5)``. The paper writes ``x^(3/5)``, which is not real for
      negative x; the sign-preserving power is the odd extension its Figure 71 draws
      (a darker neighbour raises the pixel, a brighter one lowers it, by the same amount);
    - eq. 29, brightness mask: ``Lbar = A * sum ((L(m,n) + L(m+i,n+j)) / (2 * 255))^(3/2)``;
    - eq. 30: ``G = 2 L - Lbar + lap``.

    Vectorised: each neighbour pair term is computed once on shifted arrays and
    used for both pixels of the pair (the sharpness term is odd, the brightness
    term symmetric), so 4 power evaluations per pixel per mask, no Python loop
    over pixels; strips of :data:`STRIP_ROWS` rows keep the temporaries small, and they are
    computed into buffers reused for every strip.
    Outside the image L is replicated (edge pixels), so border
    pixels see no step at the border.

    G is not clipped: it spans about [-8B, 2*255 - 8A + 8B] (for A = 35, B = 12 about
    -96..326). The over- and undershoot at edges is what the sharpness mask adds,
    and feature extraction takes gradients of float G, so clipping to 0..255 would
    flatten exactly the edges the method wants; clip or stretch only for display.
    """
    L = np.asarray(L)
    if L.ndim != 2 or L.size == 0:
        raise InputError(f"enhance needs a 2D lightness image, got shape {L.shape}")
    for name, gain in (("gain_a", gain_a), ("gain_b", gain_b)):
        if not np.isfinite(gain) or gain < 0:
            raise ParameterError(f"enhance {name} must be a finite number >= 0, got {gain!r}")
    L = L.astype(np.float32, copy=False)
    if not np.all(np.isfinite(L)):
        raise InputError("enhance: the lightness image holds non-finite values")
    h, w = L.shape
    padded = np.pad(L, 2, mode="edge")
    out = np.empty((h, w), np.float32)
    rows_max = min(STRIP_ROWS, h)
    # one set of strip buffers for the whole image instead of fresh temporaries per operation
    grid_buffers = np.empty((3, rows_max + 1, w + 2), np.float32)
    strip_buffers = np.empty((3, rows_max, w), np.float32)
    for rows in _strips(h):
        a, b = rows.start, rows.stop
        # Positions of the (b-a+1, W+2) grid `inner` are image pixels a-1..b-1, -1..W.
        inner = padded[1 + a : b + 2, 1 : w + 3]
        diff, sharp_term, bright_term = grid_buffers[:, : b - a + 1]
        sharp, bright, part = strip_buffers[:, : b - a]
        sharp[:] = 0
        bright[:] = 0
        for di, dj in _NEIGHBOUR_HALF:
            neighbour = padded[1 + a + di : b + 2 + di, 1 + dj : w + 3 + dj]
            # term[r, c] relates pixel (a+r-1, c-1) to its neighbour (a+r-1+di, c-1+dj).
            np.subtract(inner, neighbour, out=diff)
            diff /= np.float32(255.0)
            _signed_power(diff, 0.6, out=sharp_term)
            np.add(inner, neighbour, out=bright_term)
            bright_term /= np.float32(510.0)
            np.power(bright_term, np.float32(1.5), out=bright_term, dtype=np.float32)
            here = (slice(1, b - a + 1), slice(1, w + 1))  # pairs (m,n)-(m+di,n+dj)
            back = (slice(1 - di, b - a + 1 - di), slice(1 - dj, w + 1 - dj))  # (m-di,n-dj)-(m,n)
            sharp += np.subtract(sharp_term[here], sharp_term[back], out=part)
            bright += np.add(bright_term[here], bright_term[back], out=part)
        G = out[rows]
        np.multiply(L[rows], 2.0, out=G)
        G -= np.multiply(bright, np.float32(gain_a), out=part)
        G += np.multiply(sharp, np.float32(gain_b), out=part)
    return out


@dataclass(frozen=True)
class PreprocessedPair:
    """Result of pre-processing a stereo pair: what depth and detection take (3.2.1).

    Images are rectified and cropped to the common ROI; ``Q`` is valid for them
    (cx, cy shifted by ``crop_offset``), ``focal_px`` and ``baseline`` (in ``unit``)
    are the rectified rig's. ``left_lightness`` is L (0..255) before enhancement,
    kept for review. Only the left view's L is kept and enhanced (eq. 28-30):
    features come from it, depth matches the colour views, and the outputs' twin
    test takes the right view's L on the rows it reads (:func:`lab_lightness`
    is per pixel).
    """

    left_rgb: np.ndarray
    right_rgb: np.ndarray
    left_enhanced: np.ndarray
    Q: np.ndarray
    focal_px: float
    baseline: float
    unit: str
    crop_offset: tuple[int, int]
    left_lightness: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in (
            "left_rgb",
            "right_rgb",
            "left_enhanced",
            "left_lightness",
        ):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _frozen(value))
        object.__setattr__(self, "Q", frozen_array(self.Q, np.float64))
        object.__setattr__(
            self, "crop_offset", (int(self.crop_offset[0]), int(self.crop_offset[1]))
        )


def _frozen(array: np.ndarray) -> np.ndarray:
    """``array`` itself when it is read-only and owns its memory (one this module made), else a
    read-only copy: the images are large, and a copy of each would double them for a moment."""
    if isinstance(array, np.ndarray) and array.base is None and not array.flags.writeable:
        return array
    return frozen_array(array)


def _made(array: np.ndarray) -> np.ndarray:
    """Mark an array just made here (no other reference) read-only, so it is kept without a
    copy."""
    array.flags.writeable = False
    return array


@dataclass(frozen=True)
class PreprocessedImage:
    """Result of the monocular pre-processing: the colour image and its enhanced lightness G."""

    rgb: np.ndarray
    enhanced: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "rgb", _frozen(self.rgb))
        object.__setattr__(self, "enhanced", _frozen(self.enhanced))


def preprocess_image(rgb: np.ndarray, params: Parameters) -> PreprocessedImage:
    """L*a*b* lightness and enhancement (3.2.1.5-3.2.1.6) of one image, no rectification."""
    enhanced = enhance(lab_lightness(rgb), params.enhancement_gain_a, params.enhancement_gain_b)
    return PreprocessedImage(rgb=rgb, enhanced=_made(enhanced))


def preprocess_pair(
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    calibration: StereoCalibration,
    params: Parameters,
    rectifier: Rectifier | None = None,
    rectified: bool = False,
) -> PreprocessedPair:
    """Pre-process a raw pair (3.2.1.3-3.2.1.6), or a project pair already rectified and cropped.

    ``rectified=False``: the images are raw views of size ``calibration.image_size``;
    they are remapped with ``rectifier`` (built from ``calibration`` when None: pass
    one to reuse its maps) and cropped to the common ROI. ``rectified=True``: the
    images are already rectified and cropped to the common ROI (pairs of a
    project), so their size must be the common ROI's; no remap is done. In both
    cases Q is the calibration's adjusted for the crop. For an ideal calibration
    (:meth:`StereoCalibration.ideal`) both paths leave the images unchanged.
    """
    if rectified:
        check_pair(
            left_rgb,
            right_rgb,
            calibration.rectified_size,
            expected="the calibration's common ROI (rectified, cropped size)",
        )
        left, right = left_rgb, right_rgb
        Q = calibration.cropped_Q()
    else:
        if rectifier is None:
            rectifier = Rectifier(calibration)
        elif not same_rectification(rectifier.calibration, calibration):
            raise InputError("preprocess_pair: the rectifier was built for another calibration")
        left, right = rectifier.rectify(left_rgb, right_rgb)
        Q = rectifier.Q
    L_left = _made(lab_lightness(left))
    return PreprocessedPair(
        left_rgb=left,
        right_rgb=right,
        left_enhanced=_made(enhance(L_left, params.enhancement_gain_a, params.enhancement_gain_b)),
        Q=Q,
        focal_px=calibration.focal_px,
        baseline=calibration.baseline,
        unit=calibration.unit,
        crop_offset=calibration.crop_offset,
        left_lightness=L_left,
    )
