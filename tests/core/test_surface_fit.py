"""The 3-D surface fit (point-to-plane nonrigid ICP in a kernel basis): motion along a surface is
recovered where the surface is curved, and not invented where it is flat and sampled unevenly."""

import numpy as np
import pytest
from helpers import grid

from facerecon.core.deformation import surface_fit
from facerecon.core.geometry.surface import Surface

HILL = (45.0, 45.0)  # centre of the hill, mm


def height(x, y):
    return 12.0 * np.exp(-((x - HILL[0]) ** 2 + (y - HILL[1]) ** 2) / (2 * 10.0**2))


def heightfield(n, step, warp=0.0, offset=0.0):
    """A grid over 0..90 mm lifted by ``height``; ``warp`` bunches the x samples (uneven density)."""
    V, F = grid(n, step)
    x = V[:, 0] + offset
    V[:, 0] = x + warp * np.sin(2 * np.pi * x / 90.0)
    V[:, 1] += offset
    V[:, 2] = height(V[:, 0], V[:, 1])
    return V, F


def tangential_shift(V):
    """2 mm along +x where the hill is (Gaussian, 15 mm), about zero on the flat border region."""
    g = np.exp(-((V[:, 0] - HILL[0]) ** 2 + (V[:, 1] - HILL[1]) ** 2) / (2 * 15.0**2))
    return 2.0 * g[:, None] * np.array([1.0, 0.0, 0.0])


def fit(V, F, X, Fx):
    basis = surface_fit.KernelBasis.on(V, beta=0.3, centres=600)
    return surface_fit.fit_surface_field(V, Surface(X, Fx), basis, lam=1e-4, eps=1e-3, iterations=60)


@pytest.fixture(scope="module")
def hill_shift():
    """The hill moved 2 mm sideways, scanned on another grid: reference, scan, truth and the fit."""
    V, F = heightfield(46, 2.0)
    truth = tangential_shift(V)
    X, Fx = heightfield(52, 1.73, offset=0.4)  # another sampling, lifted onto the moved surface
    X[:, 2] = _moved_height(X, V + truth)
    return (V, F), (X, Fx), truth, fit(V, F, X, Fx)


def test_a_shift_along_a_curved_surface_is_recovered(hill_shift):
    """The hill moves 2 mm sideways (mostly along the surface on its slopes); the scan is the moved
    surface sampled on another grid: the fitted field finds the hill's motion."""
    (V, _), _, truth, res = hill_shift
    hill = np.linalg.norm(V[:, :2] - HILL, axis=1) < 15.0
    err = np.linalg.norm(res.displacement[hill] - truth[hill], axis=1)
    assert res.converged
    assert np.sqrt(np.mean(err**2)) < 0.5  # of a 1.2-2 mm motion there
    # the part along x (what no normal-only field can give) is found
    assert np.mean(res.displacement[hill, 0]) > 0.7 * np.mean(truth[hill, 0])


def _moved_height(X, moved):
    """The moved surface's height under each (x, y) of ``X`` (a vertical ray through the mesh)."""
    from scipy.interpolate import LinearNDInterpolator

    return LinearNDInterpolator(moved[:, :2], moved[:, 2])(X[:, :2])


def test_a_flat_region_sampled_unevenly_gains_no_sliding():
    """No motion at all, but the scan's samples crowd to one side on the flat region: the field
    stays put (a density-driven fit would slide towards the crowded side)."""
    V, F = heightfield(46, 2.0)
    X, Fx = heightfield(52, 1.73, warp=6.0, offset=0.4)
    res = fit(V, F, X, Fx)
    flat = np.linalg.norm(V[:, :2] - HILL, axis=1) > 35.0
    inside = (V[:, :2] > 8).all(axis=1) & (V[:, :2] < 82).all(axis=1)  # away from the open border
    assert np.sqrt(np.mean(np.sum(res.displacement[flat & inside] ** 2, axis=1))) < 0.05
    assert np.sqrt(np.mean(np.sum(res.displacement[inside] ** 2, axis=1))) < 0.05


def test_the_basis_reproduces_a_smooth_field_between_its_centres():
    V, _ = heightfield(30, 3.0)
    basis = surface_fit.KernelBasis.on(V, beta=0.3, centres=300)
    field = np.sin(V[:, :1] / 20.0)
    c, *_ = np.linalg.lstsq(basis.at(V), field, rcond=None)
    assert np.abs(basis.at(V) @ c - field).max() < 0.01  # of an amplitude of 1


def test_bad_start_shape_is_refused():
    V, F = heightfield(10, 10.0)
    with pytest.raises(ValueError, match="start"):
        surface_fit.fit_surface_field(V, Surface(V, F), surface_fit.KernelBasis.on(V, 0.3), start=np.zeros((3, 3)))


def test_any_vertex_order_gives_the_same_field(hill_shift):
    (V, F), (X, Fx), _, res = hill_shift
    perm = np.random.default_rng(3).permutation(len(V))
    b = fit(V[perm], np.argsort(perm)[F], X, Fx).displacement
    np.testing.assert_allclose(b, res.displacement[perm], atol=0.01)
