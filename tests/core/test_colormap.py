"""Colour maps: the right end colours, perceptual order, NaN handling, clear errors."""

import numpy as np
import pytest

from facerecon.core.geometry import colormap


def _luminance(rgba):
    return rgba[:, :3] @ np.array([0.2126, 0.7152, 0.0722])


def _linear(hex_color):
    return colormap.srgb_to_linear([int(hex_color[i:i + 2], 16) / 255 for i in (0, 2, 4)])


def test_srgb_transfer_function_known_values():
    np.testing.assert_allclose(colormap.srgb_to_linear([0.0, 0.5, 1.0, 0.04]), [0.0, 0.214041, 1.0, 0.04 / 12.92],
                               atol=1e-6)


def test_sequential_runs_from_viridis_purple_to_yellow_with_rising_lightness():
    values = np.linspace(-3.0, 7.0, 200)
    rgba = colormap.sequential(values)
    assert rgba.shape == (200, 4) and rgba.dtype == np.float32
    assert np.all(rgba[:, 3] == 1.0) and rgba.min() >= 0.0 and rgba.max() <= 1.0
    np.testing.assert_allclose(rgba[0, :3], _linear("440154"), atol=1e-6)
    np.testing.assert_allclose(rgba[-1, :3], _linear("FDE725"), atol=1e-6)
    assert np.all(np.diff(_luminance(rgba)) > 0)
    # Order only matters, not the scale.
    np.testing.assert_allclose(colormap.sequential(values * 10 + 5), rgba, atol=1e-6)


def test_sequential_range_clamps_and_nan_is_grey():
    rgba = colormap.sequential([np.nan, -1.0, 0.0, 0.5, 1.0, 9.0, np.inf], vmin=0.0, vmax=1.0)
    np.testing.assert_allclose(rgba[0, :3], colormap.NAN_COLOR)
    np.testing.assert_array_equal(rgba[1], rgba[2])
    np.testing.assert_array_equal(rgba[4], rgba[5])
    np.testing.assert_array_equal(rgba[5], rgba[6])
    assert _luminance(rgba[2:5]).tolist() == sorted(_luminance(rgba[2:5]).tolist())
    const = colormap.sequential(np.full(4, 3.0))
    np.testing.assert_array_equal(const, colormap.sequential([0.5], 0.0, 1.0).repeat(4, axis=0))


def test_diverging_is_white_at_zero_blue_below_red_above_and_symmetric():
    values = np.array([-4.0, -1.0, 0.0, 1.0, 4.0, np.nan])
    rgba = colormap.diverging(values)
    np.testing.assert_allclose(rgba[2, :3], _linear("F7F7F7"), atol=1e-6)
    assert rgba[0, 2] > rgba[0, 0] and rgba[1, 2] > rgba[1, 0]
    assert rgba[4, 0] > rgba[4, 2] and rgba[3, 0] > rgba[3, 2]
    np.testing.assert_allclose(rgba[0, :3], _linear("053061"), atol=1e-6)
    np.testing.assert_allclose(rgba[4, :3], _linear("67001F"), atol=1e-6)
    np.testing.assert_allclose(rgba[5, :3], colormap.NAN_COLOR)
    lum = _luminance(rgba[:5])
    assert lum[2] > lum[1] > lum[0] and lum[2] > lum[3] > lum[4]
    clamped = colormap.diverging([-10.0, 10.0], limit=2.0)
    np.testing.assert_array_equal(clamped, colormap.diverging([-2.0, 2.0]))
    np.testing.assert_array_equal(colormap.diverging(np.zeros(3))[:, :3], np.tile(rgba[2, :3], (3, 1)))


def test_mask_colors():
    rgba = colormap.mask_colors(np.array([True, False, True]))
    np.testing.assert_allclose(rgba[:, :3], [[0.8, 0.8, 0.8], [0.9, 0.1, 0.1], [0.8, 0.8, 0.8]])
    assert rgba.dtype == np.float32 and np.all(rgba[:, 3] == 1)


@pytest.mark.parametrize("call", [
    lambda: colormap.sequential(np.zeros((3, 3))),
    lambda: colormap.sequential([1.0, 2.0], vmin=3.0, vmax=1.0),
    lambda: colormap.diverging([1.0], limit=-1.0),
    lambda: colormap.mask_colors(np.ones((2, 2), bool)),
    lambda: colormap.mask_colors([True], kept=(2.0, 0.0, 0.0)),
])
def test_bad_input_raises_value_error(call):
    with pytest.raises(ValueError):
        call()
