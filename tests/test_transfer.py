# SPDX-License-Identifier: BSD-3-Clause
"""TransferFunction: validation, evaluation, presets, JSON, window/level and native tables."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from shearcast import ParameterError, TransferFunction, Volume
from shearcast.transfer import JSON_SCHEMA

TF = TransferFunction(
    opacity=[(0.0, 0.0), (100.0, 0.5), (200.0, 1.0)],
    color=[(0.0, (1.0, 0.0, 0.0)), (200.0, (0.0, 0.0, 1.0))],
)


def test_evaluate_is_piecewise_linear_and_constant_outside() -> None:
    rgba = TF.evaluate([-50.0, 0.0, 50.0, 100.0, 150.0, 200.0, 500.0])
    assert rgba.shape == (7, 4)
    np.testing.assert_allclose(rgba[:, 3], [0.0, 0.0, 0.25, 0.5, 0.75, 1.0, 1.0])
    np.testing.assert_allclose(rgba[:, 0], [1.0, 1.0, 0.75, 0.5, 0.25, 0.0, 0.0])
    np.testing.assert_allclose(rgba[:, 2], 1.0 - rgba[:, 0])
    assert TF.evaluate(np.zeros((2, 3))).shape == (2, 3, 4)


def test_default_color_is_white_and_single_point_is_constant() -> None:
    tf = TransferFunction(opacity=[(10.0, 0.3)])
    np.testing.assert_allclose(tf.evaluate([-1e6, 1e6]), [[1, 1, 1, 0.3], [1, 1, 1, 0.3]])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"opacity": []},
        {"opacity": [(0.0, math.nan)]},
        {"opacity": [(math.nan, 0.5)]},
        {"opacity": [(math.inf, 0.5)]},
        {"opacity": [(10.0, 0.1), (5.0, 0.2)]},
        {"opacity": [(10.0, 0.1), (10.0, 0.2)]},
        {"opacity": [(0.0, 1.5)]},
        {"opacity": [(0.0, -0.1)]},
        {"opacity": [(0.0, 0.1, 0.2)]},
        {"opacity": "ramp"},
        {"opacity": [(0.0, 0.5)], "color": [(0.0, (1.0, 0.0))]},
        {"opacity": [(0.0, 0.5)], "color": [(0.0, (1.0, 0.0, 2.0))]},
        {"opacity": [(0.0, 0.5)], "color": []},
        {"opacity": [(0.0, 0.5)], "gradient_opacity": [(-1.0, 1.0)]},
        {"opacity": [(0.0, 0.5)], "gradient_opacity": [(0.0, 2.0)]},
    ],
)
def test_invalid_curves_raise_parameter_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(ParameterError):
        TransferFunction(**kwargs)  # type: ignore[arg-type]


def test_parameter_error_is_a_value_error() -> None:
    with pytest.raises(ValueError, match="at least one control point"):
        TransferFunction(opacity=[])


def test_is_hashable_and_comparable() -> None:
    same = TransferFunction(opacity=list(TF.opacity), color=list(TF.color))
    assert same == TF and hash(same) == hash(TF)
    assert not TF.is_transparent()
    assert TransferFunction(opacity=[(0.0, 0.0)]).is_transparent()


@pytest.mark.parametrize("name", TransferFunction.presets())
def test_presets_are_valid_and_json_round_trips(name: str) -> None:
    tf = TransferFunction.preset(name)
    assert not tf.is_transparent()
    doc = json.loads(tf.to_json())
    assert doc["schema"] == JSON_SCHEMA and doc["version"] == 1
    assert TransferFunction.from_json(tf.to_json()) == tf
    assert TransferFunction.from_dict(tf.to_dict()) == tf


def test_required_presets_exist() -> None:
    for name in ("ct-bone", "ct-soft-tissue", "ct-lung", "ct-angio", "mr-default", "mip"):
        assert name in TransferFunction.presets()


def test_unknown_preset_lists_the_valid_ones() -> None:
    with pytest.raises(ParameterError, match=r"ct-bone.*mip"):
        TransferFunction.preset("ct-boen")


def test_relative_presets_fit_the_volume_and_ct_presets_do_not() -> None:
    arr = np.linspace(0.0, 4000.0, 20 * 20 * 20).reshape(20, 20, 20)
    vol = Volume.from_array(arr)
    fitted = TransferFunction.preset("mip", volume=vol)
    lo, hi = np.percentile(arr, [1.0, 99.5])
    np.testing.assert_allclose(fitted.value_range, (lo, hi), rtol=1e-6)
    assert TransferFunction.preset("ct-bone", volume=vol) == TransferFunction.preset("ct-bone")


def test_default_preset_per_modality() -> None:
    assert TransferFunction.default_preset("CT") == "ct-bone"
    assert TransferFunction.default_preset("mr") == "mr-default"
    assert TransferFunction.default_preset("PT") == "mip"


def test_save_and_load(tmp_path) -> None:  # type: ignore[no-untyped-def]
    path = tmp_path / "tf.json"
    tf = TransferFunction(opacity=[(0.0, 0.1)], gradient_opacity=[(0.0, 0.0), (50.0, 1.0)])
    tf.save(path)
    assert TransferFunction.load(path) == tf
    with pytest.raises(ParameterError, match="cannot read"):
        TransferFunction.load(tmp_path / "missing.json")


@pytest.mark.parametrize(
    "text",
    [
        "not json",
        "[1, 2]",
        '{"opacity": [[0, 0.5]], "colour": []}',
        '{"schema": "other", "opacity": [[0, 0.5]]}',
        '{"version": 2, "opacity": [[0, 0.5]]}',
        '{"color": [[0, [1, 1, 1]]]}',
        '{"opacity": [[0, "high"]]}',
    ],
)
def test_bad_json_raises_parameter_error(text: str) -> None:
    with pytest.raises(ParameterError):
        TransferFunction.from_json(text)


def test_with_window_moves_and_stretches_every_point() -> None:
    assert TF.window == (100.0, 200.0)
    moved = TF.with_window(1000.0, 400.0)
    assert moved.value_range == (800.0, 1200.0)
    np.testing.assert_allclose(moved.evaluate([1000.0])[0], TF.evaluate([100.0])[0])
    np.testing.assert_allclose(moved.with_window(*TF.window).evaluate([50.0]), TF.evaluate([50.0]))
    single = TransferFunction(opacity=[(5.0, 0.2)], color=[(5.0, (1.0, 1.0, 1.0))])
    assert single.with_window(20.0, 10.0).value_range == (20.0, 20.0)
    with pytest.raises(ParameterError):
        TF.with_window(0.0, 0.0)
    with pytest.raises(ParameterError):
        TF.with_window(math.nan, 10.0)


def test_tables_are_exact_for_integer_levels() -> None:
    # q in 0..300 stands for values -100..200: one entry per level.
    t = TF.tables(-100.0, 1.0, 300.0)
    assert t.rgba.shape == (301, 4) and t.rgba.dtype == np.float32 and t.rgba.flags.c_contiguous
    np.testing.assert_allclose(t.rgba, TF.evaluate(np.arange(-100.0, 201.0)), atol=1e-7)
    assert t.gradient_factors is None


def test_tables_sample_wide_ranges_uniformly() -> None:
    t = TF.tables(0.0, 0.5, 65535.0, entries=1024)
    assert t.rgba.shape == (1024, 4)
    q = np.linspace(0.0, 65535.0, 1024)
    np.testing.assert_allclose(t.rgba, TF.evaluate(0.5 * q), atol=1e-7)
    with pytest.raises(ParameterError):
        TF.tables(0.0, 0.0, 10.0)
    with pytest.raises(ParameterError):
        TF.tables(0.0, 1.0, 10.0, entries=1)


def test_gradient_opacity_table() -> None:
    tf = TransferFunction(opacity=[(0.0, 1.0)], gradient_opacity=[(10.0, 0.0), (30.0, 1.0)])
    t = tf.tables(0.0, 1.0, 10.0)
    assert t.gradient_factors is not None and t.gradient_max == 30.0
    m = np.linspace(0.0, 30.0, t.gradient_factors.size)
    np.testing.assert_allclose(t.gradient_factors, np.clip((m - 10.0) / 20.0, 0, 1), atol=1e-6)
    np.testing.assert_allclose(tf.gradient_factor([0.0, 20.0, 100.0]), [0.0, 0.5, 1.0])
    np.testing.assert_allclose(TF.gradient_factor([3.0]), [1.0])
