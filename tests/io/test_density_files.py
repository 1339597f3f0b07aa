"""Density files: orientation, grey levels and inversion of images and .npy arrays."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest
from PIL import Image

from ergocover.core.errors import DensityError
from ergocover.io.density_files import read_density_file

# grey levels of a 2 x 3 picture, as displayed (row 0 on top); multiples of 1/255 survive 8 bits
GREY = np.array([[0, 51, 102], [153, 204, 255]]) / 255.0


def _png(tmp_path: Path, grey: np.ndarray) -> Path:
    path = tmp_path / "map.png"
    mpimg.imsave(path, np.repeat(grey[..., None], 3, axis=2))
    return path


def test_image_is_read_as_displayed(tmp_path: Path) -> None:
    values = read_density_file(_png(tmp_path, GREY), ndim=2)
    assert values.shape == (3, 2)  # [ix, iy]: 3 columns along x, 2 rows along y
    # the top-left pixel is x = 0 at the top (iy = 1), the bottom-right x = L1 at y = 0
    assert values[0, 1] == pytest.approx(0.0, abs=1e-6)
    assert values[2, 0] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(values, np.flipud(GREY).T, atol=1e-6)


def test_colours_become_their_luma(tmp_path: Path) -> None:
    rgb = np.zeros((1, 3, 3))
    rgb[0, 0, 0] = rgb[0, 1, 1] = rgb[0, 2, 2] = 1.0  # red, green, blue
    path = tmp_path / "rgb.png"
    mpimg.imsave(path, rgb)
    np.testing.assert_allclose(read_density_file(path, 2)[:, 0], [0.299, 0.587, 0.114], atol=1e-6)


def test_inverted_image_is_one_minus_grey(tmp_path: Path) -> None:
    # the picture's brightest pixel is 0.4: '1 - grey' (documented) and 'max - grey' differ
    grey = np.array([[0, 17, 34], [51, 68, 102]]) / 255.0
    values = read_density_file(_png(tmp_path, grey), ndim=2, invert=True)
    np.testing.assert_allclose(values, 1.0 - np.flipud(grey).T, atol=1e-6)


def test_integer_pixels_are_divided_by_their_type_maximum(tmp_path: Path) -> None:
    # an 8-bit picture that is nearly black (values 0 and 1 of 255) stays nearly black
    path = tmp_path / "dark.bmp"
    Image.fromarray(np.array([[0, 1]], dtype=np.uint8), mode="L").save(path)
    np.testing.assert_allclose(read_density_file(path, 2)[:, 0], [0.0, 1.0 / 255.0])


def test_npy_is_taken_as_is_and_inverted_from_its_maximum(tmp_path: Path) -> None:
    arr = np.arange(6.0).reshape(3, 2) * 10.0
    path = tmp_path / "map.npy"
    np.save(path, arr)
    np.testing.assert_array_equal(read_density_file(path, 2), arr)
    np.testing.assert_array_equal(read_density_file(path, 2, invert=True), 50.0 - arr)


def test_wrong_number_of_axes_and_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DensityError, match="has 2 axes, the domain has 3"):
        read_density_file(_png(tmp_path, GREY), ndim=3)
    with pytest.raises(DensityError, match="does not exist"):
        read_density_file(tmp_path / "none.png", ndim=2)
