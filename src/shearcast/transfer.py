# SPDX-License-Identifier: BSD-3-Clause
"""Transfer functions: what colour and opacity each value of a volume gets.

A :class:`TransferFunction` is piecewise linear in the volume's own value units (Hounsfield
units for CT): an opacity curve of ``(value, alpha)`` control points, a colour curve of
``(value, (r, g, b))`` points and optionally a gradient-opacity curve of
``(gradient magnitude, factor)`` points. Outside the first and last control point each curve
is constant. Colours are floats in 0..1.

Opacity is *per reference length*: ``alpha`` is the opacity of a path through the material
one reference length long, the reference length being the volume's smallest voxel spacing
("one voxel"). Renderers correct it for their sample distance ``s`` as
``1 - (1 - alpha) ** (s / reference)`` (Lacroute & Levoy 1994 §4), so an image does not
change with the sampling rate. The gradient-opacity factor (value units per mm on the
horizontal axis) multiplies alpha, which makes homogeneous regions transparent and keeps
boundaries.

The JSON form is documented in ``docs/transfer_functions.md``.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import numpy.typing as npt

from shearcast._jsondoc import JsonDocument
from shearcast._validate import finite as _finite
from shearcast._validate import unit as _unit
from shearcast.errors import ParameterError

if TYPE_CHECKING:
    from shearcast.volume import Volume

__all__ = ["JSON_SCHEMA", "TransferFunction", "TransferTables"]

#: The ``"schema"`` value of a transfer function's JSON document.
JSON_SCHEMA = "shearcast.transfer_function"
_JSON_VERSION = 1

Color = tuple[float, float, float]


def _check_increasing(xs: Sequence[float], name: str) -> None:
    for a, b in itertools.pairwise(xs):
        if not b > a:
            raise ParameterError(
                f"{name} control points must have strictly increasing values, got {a!r} "
                f"followed by {b!r}"
            )


def _pairs(points: Any, name: str) -> list[tuple[Any, Any]]:
    if points is None or isinstance(points, (str, bytes)):
        raise ParameterError(f"{name} must be a sequence of (value, ...) pairs, got {points!r}")
    try:
        pts = [tuple(p) for p in points]
    except TypeError:
        raise ParameterError(
            f"{name} must be a sequence of (value, ...) pairs, got {points!r}"
        ) from None
    if not pts:
        raise ParameterError(f"{name} must have at least one control point, got none")
    for p in pts:
        if len(p) != 2:
            raise ParameterError(f"{name} control points must be pairs, got {p!r}")
    return pts


def _scalar_curve(points: Any, name: str, what: str) -> tuple[tuple[float, float], ...]:
    curve = tuple(
        (_finite(x, f"{name} value"), _unit(y, f"{name} {what} at {x!r}"))
        for x, y in _pairs(points, name)
    )
    _check_increasing([x for x, _ in curve], name)
    return curve


def _color_curve(points: Any) -> tuple[tuple[float, Color], ...]:
    out: list[tuple[float, Color]] = []
    for x, rgb in _pairs(points, "color"):
        v = _finite(x, "color value")
        try:
            comps = tuple(rgb)
        except TypeError:
            raise ParameterError(f"color at {v!r} must be (r, g, b), got {rgb!r}") from None
        if len(comps) != 3:
            raise ParameterError(f"color at {v!r} must be (r, g, b), got {rgb!r}")
        r, g, b = (_unit(c, f"color component at {v!r}") for c in comps)
        out.append((v, (r, g, b)))
    _check_increasing([x for x, _ in out], "color")
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class TransferTables:
    """A transfer function sampled for the native core (``_native.TransferTable``).

    Attributes
    ----------
    rgba : numpy.ndarray, float32 (N, 4)
        Entry ``e`` is the transfer function at quantized value ``q = e * q_max / (N - 1)``;
        colour 0..1 and alpha per reference length.
    q_max : float
        The quantized value of the last entry.
    gradient_factors : numpy.ndarray, float32 (M,), or None
        Gradient-opacity factors sampled uniformly over ``[0, gradient_max]``.
    gradient_max : float
        Gradient magnitude (value units per mm) of the last factor; 0 without a curve.
    """

    rgba: np.ndarray
    q_max: float
    gradient_factors: np.ndarray | None = None
    gradient_max: float = 0.0


@dataclasses.dataclass(frozen=True)
class TransferFunction(JsonDocument):
    """A piecewise-linear transfer function in the volume's value units.

    Parameters
    ----------
    opacity : sequence of (value, alpha)
        Opacity control points, values strictly increasing, alpha in [0, 1] per reference
        length (the volume's smallest spacing). At least one point.
    color : sequence of (value, (r, g, b)), optional
        Colour control points, values strictly increasing, components in [0, 1]. White by
        default.
    gradient_opacity : sequence of (magnitude, factor), optional
        Multiplies alpha by a factor in [0, 1] that depends on the gradient magnitude in value
        units per mm (e.g. HU/mm). ``None`` (the default) leaves alpha alone.

    Raises
    ------
    ParameterError
        For an empty curve, a NaN or infinite value, unsorted values, or an alpha, colour
        or factor outside [0, 1].

    Examples
    --------
    >>> from shearcast import TransferFunction
    >>> tf = TransferFunction(opacity=[(200, 0.0), (600, 0.8)],
    ...                       color=[(200, (0.9, 0.6, 0.4)), (600, (1.0, 1.0, 1.0))])
    >>> tf.evaluate([100, 400, 1000])[:, 3].round(2).tolist()
    [0.0, 0.4, 0.8]
    """

    DOCUMENT: ClassVar[str] = "transfer function"

    opacity: tuple[tuple[float, float], ...]
    color: tuple[tuple[float, Color], ...] = ((0.0, (1.0, 1.0, 1.0)),)
    gradient_opacity: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "opacity", _scalar_curve(self.opacity, "opacity", "alpha"))
        object.__setattr__(self, "color", _color_curve(self.color))
        if self.gradient_opacity is not None:
            go = _scalar_curve(self.gradient_opacity, "gradient_opacity", "factor")
            if go[0][0] < 0.0:
                raise ParameterError(f"gradient_opacity magnitudes must be >= 0, got {go[0][0]!r}")
            object.__setattr__(self, "gradient_opacity", go)

    # -- evaluation ----------------------------------------------------------------------

    def evaluate(self, values: npt.ArrayLike) -> np.ndarray:
        """Colour and opacity at ``values``.

        Parameters
        ----------
        values : array_like
            Values in the volume's units, any shape.

        Returns
        -------
        numpy.ndarray, float64, shape ``values.shape + (4,)``
            ``(r, g, b, alpha)``; alpha per reference length, without gradient opacity.
        """
        v = np.asarray(values, dtype=np.float64)
        out = np.empty((*v.shape, 4), dtype=np.float64)
        cx = [x for x, _ in self.color]
        for c in range(3):
            out[..., c] = np.interp(v, cx, [rgb[c] for _, rgb in self.color])
        out[..., 3] = np.interp(v, [x for x, _ in self.opacity], [a for _, a in self.opacity])
        return out

    def gradient_factor(self, magnitudes: npt.ArrayLike) -> np.ndarray:
        """Gradient-opacity factors at gradient ``magnitudes`` (value units per mm).

        Ones where there is no gradient-opacity curve.
        """
        m = np.asarray(magnitudes, dtype=np.float64)
        if self.gradient_opacity is None:
            return np.ones_like(m)
        go = self.gradient_opacity
        return np.asarray(np.interp(m, [x for x, _ in go], [f for _, f in go]))

    @property
    def value_range(self) -> tuple[float, float]:
        """The lowest and highest control-point value of the opacity and colour curves."""
        xs = [x for x, _ in self.opacity] + [x for x, _ in self.color]
        return (min(xs), max(xs))

    @property
    def window(self) -> tuple[float, float]:
        """``(center, width)`` of :attr:`value_range`, as :meth:`with_window` takes it."""
        lo, hi = self.value_range
        return ((lo + hi) / 2.0, hi - lo)

    def is_transparent(self) -> bool:
        """True when every opacity control point is zero (nothing would be drawn)."""
        return all(a == 0.0 for _, a in self.opacity)

    # -- editing -------------------------------------------------------------------------

    def with_window(self, center: float, width: float) -> TransferFunction:
        """Move and stretch the curves so that :attr:`value_range` becomes the given window.

        Every opacity and colour control point value ``x`` maps to
        ``center - width / 2 + (x - lo) * width / (hi - lo)`` with ``(lo, hi)`` the current
        :attr:`value_range`; a curve whose points all sit at one value is only moved. This is
        what window/level controls do to a transfer function. The gradient-opacity curve is
        kept as it is.

        Parameters
        ----------
        center : float
            New window centre, value units.
        width : float
            New window width, value units, > 0.
        """
        c = _finite(center, "center")
        w = _finite(width, "width")
        if w <= 0.0:
            raise ParameterError(f"width must be positive, got {w!r}")
        lo, hi = self.value_range
        if hi > lo:
            scale = w / (hi - lo)
            start = c - w / 2.0
        else:
            scale = 1.0
            start = c

        def move(x: float) -> float:
            return start + (x - lo) * scale

        return TransferFunction(
            opacity=tuple((move(x), a) for x, a in self.opacity),
            color=tuple((move(x), rgb) for x, rgb in self.color),
            gradient_opacity=self.gradient_opacity,
        )

    def fitted_to(
        self, volume: Volume, *, percentiles: tuple[float, float] = (1.0, 99.5)
    ) -> TransferFunction:
        """This function with its window set to the volume's robust value range.

        The window becomes the ``percentiles`` of the volume's values (sampled on a sparse
        grid for speed). Used for presets without natural units (MR, MIP).
        """
        lo_p, hi_p = (_finite(p, "percentile") for p in percentiles)
        if not 0.0 <= lo_p < hi_p <= 100.0:
            raise ParameterError(
                f"percentiles must satisfy 0 <= lo < hi <= 100, got {percentiles!r}"
            )
        a = volume.array
        stride = max(1, round((a.size / 2_000_000) ** (1.0 / 3.0)))
        sample = np.asarray(a[::stride, ::stride, ::stride], dtype=np.float64)
        sample = sample[np.isfinite(sample)]
        if sample.size == 0:
            return self
        lo, hi = (float(v) for v in np.percentile(sample, [lo_p, hi_p]))
        if hi <= lo:
            lo, hi = float(sample.min()), float(sample.max())
        if hi <= lo:
            hi = lo + 1.0
        return self.with_window((lo + hi) / 2.0, hi - lo)

    # -- tables for the native core ------------------------------------------------------

    def tables(
        self, value_offset: float, value_scale: float, q_max: float, entries: int = 4096
    ) -> TransferTables:
        """Sample the function for the native core over quantized values ``0..q_max``.

        A quantized value ``q`` stands for ``value_offset + value_scale * q``. When ``q_max``
        is an integer below ``entries``, the table has exactly one entry per quantized level
        (``q_max + 1`` entries), so integer data is classified exactly.

        Parameters
        ----------
        value_offset, value_scale : float
            The quantization of the volume (``value_scale > 0``).
        q_max : float
            Largest quantized value (> 0).
        entries : int, optional
            Most table entries (2..65536); 4096 by default.

        Returns
        -------
        TransferTables
        """
        off = _finite(value_offset, "value_offset")
        scale = _finite(value_scale, "value_scale")
        qm = _finite(q_max, "q_max")
        if scale <= 0.0 or qm <= 0.0:
            raise ParameterError(f"value_scale and q_max must be positive, got {scale!r}, {qm!r}")
        if not isinstance(entries, (int, np.integer)) or not 2 <= int(entries) <= 65536:
            raise ParameterError(f"entries must be an integer in 2..65536, got {entries!r}")
        n = int(entries)
        if qm == int(qm) and int(qm) + 1 <= n:
            n = max(2, int(qm) + 1)
        q = np.linspace(0.0, qm, n)
        rgba = self.evaluate(off + scale * q).astype(np.float32)
        factors: np.ndarray | None = None
        gmax = 0.0
        if self.gradient_opacity is not None:
            gmax = max(self.gradient_opacity[-1][0], 1e-6)
            factors = self.gradient_factor(np.linspace(0.0, gmax, 1024)).astype(np.float32)
        return TransferTables(
            rgba=np.ascontiguousarray(rgba), q_max=qm, gradient_factors=factors, gradient_max=gmax
        )

    # -- presets -------------------------------------------------------------------------

    @staticmethod
    def presets() -> tuple[str, ...]:
        """Names of the bundled presets, for :meth:`preset`."""
        return tuple(_PRESETS)

    @staticmethod
    def preset(name: str, *, volume: Volume | None = None) -> TransferFunction:
        """A bundled transfer function by name.

        CT presets are in Hounsfield units and used as they are. ``mr-default`` and ``mip``
        are defined over a nominal window 0..1000; given ``volume`` they are fitted to its
        1st..99.5th percentile value range (:meth:`fitted_to`). The values are listed in
        ``docs/transfer_functions.md``.

        Parameters
        ----------
        name : str
            One of :meth:`presets`.
        volume : Volume, optional
            Fit relative presets to this volume's values.

        Raises
        ------
        ParameterError
            For an unknown name (the message lists the valid ones).
        """
        try:
            spec = _PRESETS[name]
        except (KeyError, TypeError):
            raise ParameterError(
                f"unknown transfer function preset {name!r}; valid presets are "
                + ", ".join(_PRESETS)
            ) from None
        tf = TransferFunction(
            opacity=spec["opacity"],
            color=spec["color"],
            gradient_opacity=spec.get("gradient_opacity"),
        )
        if volume is not None and spec.get("relative"):
            tf = tf.fitted_to(volume)
        return tf

    @staticmethod
    def default_preset(modality: str) -> str:
        """The preset name that suits a DICOM Modality (``"CT"`` -> ``ct-bone``, ``"MR"`` ->
        ``mr-default``, anything else -> ``mip``)."""
        return {"CT": "ct-bone", "MR": "mr-default"}.get(str(modality).upper(), "mip")

    # -- JSON ------------------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The JSON document as a dict (see ``docs/transfer_functions.md``)."""
        return {
            "schema": JSON_SCHEMA,
            "version": _JSON_VERSION,
            "opacity": [[x, a] for x, a in self.opacity],
            "color": [[x, list(rgb)] for x, rgb in self.color],
            "gradient_opacity": (
                None
                if self.gradient_opacity is None
                else [[m, f] for m, f in self.gradient_opacity]
            ),
        }

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> TransferFunction:
        """Build from the dict form of :meth:`to_dict`; ``schema`` and ``version`` are checked
        when present, unknown keys are rejected."""
        if not isinstance(doc, Mapping):
            raise ParameterError(
                f"a transfer function document must be a JSON object, got {type(doc).__name__}"
            )
        known = {"schema", "version", "name", "description", "opacity", "color", "gradient_opacity"}
        unknown = sorted(set(doc) - known)
        if unknown:
            raise ParameterError(
                f"unknown transfer function key(s) {', '.join(unknown)}; valid keys are "
                + ", ".join(sorted(known))
            )
        if doc.get("schema", JSON_SCHEMA) != JSON_SCHEMA:
            raise ParameterError(f"schema must be {JSON_SCHEMA!r}, got {doc.get('schema')!r}")
        if doc.get("version", _JSON_VERSION) != _JSON_VERSION:
            raise ParameterError(
                f"unsupported transfer function version {doc.get('version')!r}; "
                f"this is version {_JSON_VERSION}"
            )
        if "opacity" not in doc:
            raise ParameterError("a transfer function document needs an 'opacity' list")
        kwargs: dict[str, Any] = {"opacity": doc["opacity"]}
        if doc.get("color") is not None:
            kwargs["color"] = doc["color"]
        kwargs["gradient_opacity"] = doc.get("gradient_opacity")
        return cls(**kwargs)


# The bundled presets. CT values are Hounsfield units; alpha is per reference length (the
# volume's smallest spacing, typically 0.4-1 mm), so 0.5 makes a surface opaque within two
# or three voxels. "relative" presets are written over 0..1000 and fitted to a volume's value
# range by `preset(..., volume=)`.
_PRESETS: dict[str, dict[str, Any]] = {
    # Bone surfaces: transparent below 150 HU, a hard shaded surface from ~300 HU.
    "ct-bone": {
        "opacity": [(150.0, 0.0), (300.0, 0.15), (500.0, 0.6), (1200.0, 0.9)],
        "color": [
            (150.0, (0.62, 0.32, 0.20)),
            (300.0, (0.90, 0.75, 0.58)),
            (600.0, (0.98, 0.94, 0.86)),
            (1200.0, (1.0, 1.0, 1.0)),
        ],
    },
    # Skin and soft tissue as a translucent surface, bone opaque behind it.
    "ct-soft-tissue": {
        "opacity": [(-450.0, 0.0), (-250.0, 0.05), (100.0, 0.07), (250.0, 0.10), (600.0, 0.7)],
        "color": [
            (-450.0, (0.55, 0.30, 0.22)),
            (0.0, (0.92, 0.66, 0.52)),
            (250.0, (0.96, 0.82, 0.72)),
            (600.0, (1.0, 0.98, 0.94)),
        ],
    },
    # Lung parenchyma and airway walls; air, soft tissue and bone transparent.
    "ct-lung": {
        "opacity": [(-1000.0, 0.0), (-900.0, 0.0), (-750.0, 0.03), (-500.0, 0.08), (-250.0, 0.0)],
        "color": [
            (-900.0, (0.80, 0.40, 0.36)),
            (-650.0, (0.95, 0.65, 0.60)),
            (-400.0, (1.0, 0.88, 0.82)),
        ],
    },
    # Contrast-filled vessels (150-400 HU) in red, bone in ivory.
    "ct-angio": {
        "opacity": [(120.0, 0.0), (200.0, 0.25), (400.0, 0.6), (800.0, 0.9)],
        "color": [
            (120.0, (0.55, 0.05, 0.05)),
            (250.0, (0.90, 0.20, 0.15)),
            (450.0, (0.98, 0.80, 0.70)),
            (800.0, (1.0, 1.0, 0.96)),
        ],
    },
    # MR (no absolute units): dim background transparent, brighter tissue increasingly
    # opaque, warm greys. Fitted to the volume's range.
    "mr-default": {
        "opacity": [(0.0, 0.0), (150.0, 0.0), (350.0, 0.04), (650.0, 0.12), (1000.0, 0.35)],
        "color": [
            (0.0, (0.35, 0.22, 0.18)),
            (400.0, (0.80, 0.66, 0.56)),
            (1000.0, (1.0, 1.0, 0.97)),
        ],
        "relative": True,
    },
    # Grey ramp for mip/minip/average: over black, the pixel is the window ramp.
    "mip": {
        "opacity": [(0.0, 0.0), (1000.0, 1.0)],
        "color": [(0.0, (1.0, 1.0, 1.0)), (1000.0, (1.0, 1.0, 1.0))],
        "relative": True,
    },
}
