# SPDX-License-Identifier: BSD-3-Clause
"""Image quality metrics for comparing renderings: PSNR and SSIM.

Both accept ``(h, w)`` or ``(h, w, c)`` arrays. Integer images are taken at their dtype's
range (uint8: 0..255); float images at 0..1 unless ``data_range`` says otherwise. RGBA images
are compared on all channels given; pass ``image[..., :3]`` to ignore alpha.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from shearcast.errors import ParameterError

__all__ = ["psnr", "ssim"]


def _as_pair(
    a: npt.ArrayLike, b: npt.ArrayLike, data_range: float | None
) -> tuple[np.ndarray, np.ndarray, float]:
    x = np.asarray(a)
    y = np.asarray(b)
    if x.shape != y.shape:
        raise ParameterError(f"images must have the same shape, got {x.shape} and {y.shape}")
    if x.ndim not in (2, 3) or x.size == 0:
        raise ParameterError(f"images must be (h, w) or (h, w, c), got shape {x.shape}")
    if data_range is None:
        if x.dtype.kind in "ui":
            info = np.iinfo(x.dtype)
            data_range = float(info.max) - float(min(info.min, 0))
        else:
            data_range = 1.0
    if not (math.isfinite(data_range) and data_range > 0):
        raise ParameterError(f"data_range must be finite and positive, got {data_range!r}")
    return x.astype(np.float64), y.astype(np.float64), float(data_range)


def psnr(a: npt.ArrayLike, b: npt.ArrayLike, *, data_range: float | None = None) -> float:
    """Peak signal-to-noise ratio in decibels, ``10 log10(R^2 / MSE)``.

    Parameters
    ----------
    a, b : array_like
        Images of the same shape.
    data_range : float, optional
        The peak value ``R``; by default from the dtype (255 for uint8, 1.0 for floats).

    Returns
    -------
    float
        PSNR in dB; ``inf`` for identical images.
    """
    x, y, r = _as_pair(a, b, data_range)
    mse = float(np.mean((x - y) ** 2))
    if mse == 0.0:
        return math.inf
    return 10.0 * math.log10(r * r / mse)


def _gaussian_filter(img: np.ndarray, sigma: float) -> np.ndarray:
    """Separable Gaussian blur of a 2D image with edge replication (truncated at 3.5 sigma)."""
    radius = max(1, int(3.5 * sigma + 0.5))
    t = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (t / sigma) ** 2)
    k /= k.sum()
    pad = np.pad(img, radius, mode="edge")
    # Rows, then columns: each pass is a sum of shifted copies weighted by the kernel.
    rows = sum(w * pad[:, i : i + img.shape[1]] for i, w in enumerate(k))
    out = sum(w * rows[i : i + img.shape[0], :] for i, w in enumerate(k))
    return np.asarray(out)


def ssim(
    a: npt.ArrayLike, b: npt.ArrayLike, *, data_range: float | None = None, sigma: float = 1.5
) -> float:
    """Mean structural similarity (Wang et al. 2004) with a Gaussian window.

    Uses the paper's constants ``K1 = 0.01``, ``K2 = 0.03`` and a Gaussian window of
    ``sigma`` pixels (1.5 as in the paper). Multi-channel images average the per-channel
    SSIM.

    Parameters
    ----------
    a, b : array_like
        Images of the same shape.
    data_range : float, optional
        Dynamic range ``L``; by default from the dtype (255 for uint8, 1.0 for floats).
    sigma : float, optional
        Standard deviation of the Gaussian window in pixels.

    Returns
    -------
    float
        Mean SSIM in [-1, 1]; 1.0 for identical images.
    """
    x, y, r = _as_pair(a, b, data_range)
    if not (math.isfinite(sigma) and sigma > 0):
        raise ParameterError(f"sigma must be finite and positive, got {sigma!r}")
    if x.ndim == 2:
        x = x[..., None]
        y = y[..., None]
    c1 = (0.01 * r) ** 2
    c2 = (0.03 * r) ** 2
    scores = []
    for c in range(x.shape[2]):
        xc, yc = x[..., c], y[..., c]
        mx, my = _gaussian_filter(xc, sigma), _gaussian_filter(yc, sigma)
        sxx = _gaussian_filter(xc * xc, sigma) - mx * mx
        syy = _gaussian_filter(yc * yc, sigma) - my * my
        sxy = _gaussian_filter(xc * yc, sigma) - mx * my
        num = (2 * mx * my + c1) * (2 * sxy + c2)
        den = (mx * mx + my * my + c1) * (sxx + syy + c2)
        scores.append(float(np.mean(num / den)))
    return float(np.mean(scores))
