"""Kernel properties: normalisation, compact support, gradient antisymmetry and consistency."""
from __future__ import annotations

import numpy as np
import pytest

from vidfluid_cli.sph.kernels import (KERNEL_IDS, density_kernel_array, gradient_array,
                                      laplacian_array, lattice_mass)

H = 0.02


def _radial_integral(f, h, n=20000):
    r = (np.arange(n) + 0.5) * h / n
    return float(np.sum(4 * np.pi * r ** 2 * f(r)) * h / n)


@pytest.mark.parametrize("name", list(KERNEL_IDS))
def test_normalised_to_one(name):
    k = KERNEL_IDS[name]
    total = _radial_integral(lambda r: density_kernel_array(r, H, k), H)
    assert total == pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", list(KERNEL_IDS))
def test_compact_support_and_positive(name):
    k = KERNEL_IDS[name]
    r = np.linspace(0, 2 * H, 401)
    w = density_kernel_array(r, H, k)
    assert np.all(w[r >= H] == 0.0)
    assert np.all(w[r < H] > 0.0)
    assert np.all(laplacian_array(r, H, k)[r >= H] == 0.0)
    x = np.column_stack([r, np.zeros_like(r), np.zeros_like(r)])
    assert np.all(gradient_array(x, H, k)[r >= H] == 0.0)


@pytest.mark.parametrize("name", list(KERNEL_IDS))
def test_gradient_antisymmetric_and_inward(name):
    k = KERNEL_IDS[name]
    x = np.random.default_rng(1).uniform(-H, H, size=(500, 3))
    g = gradient_array(x, H, k)
    np.testing.assert_array_equal(gradient_array(-x, H, k), -g)
    # the gradient points back toward the centre (W decreases outward)
    assert np.all(np.einsum("ij,ij->i", g, x) <= 0.0)


@pytest.mark.parametrize("name", ["cubic", "wendland"])
def test_gradient_is_derivative_of_w(name):
    # muller2003 pairs Poly6 with the Spiky gradient on purpose, so only single-kernel sets
    k = KERNEL_IDS[name]
    r = np.linspace(0.05 * H, 0.95 * H, 50)
    e = 1e-7 * H
    dw = (density_kernel_array(r + e, H, k) - density_kernel_array(r - e, H, k)) / (2 * e)
    x = np.column_stack([r, np.zeros_like(r), np.zeros_like(r)])
    np.testing.assert_allclose(gradient_array(x, H, k)[:, 0], dw, rtol=1e-5, atol=1e-3)


def test_spiky_gradient_is_derivative_of_spiky():
    # grad W_spiky = -45/(pi h^6) (h - r)^2 r_hat is the derivative of 15/(pi h^6) (h - r)^3
    r = np.linspace(0.05 * H, 0.95 * H, 50)
    x = np.column_stack([r, np.zeros_like(r), np.zeros_like(r)])
    expected = -45.0 / (np.pi * H ** 6) * (H - r) ** 2
    np.testing.assert_allclose(gradient_array(x, H, 0)[:, 0], expected, rtol=1e-12)
    # the Spiky kernel itself integrates to one (checks the constant)
    assert _radial_integral(lambda s: 15 / (np.pi * H ** 6) * (H - s) ** 3, H) == \
        pytest.approx(1.0, abs=1e-6)


@pytest.mark.parametrize("name", list(KERNEL_IDS))
def test_lattice_mass_gives_rest_density(name):
    k = KERNEL_IDS[name]
    dx = H / 2
    m = lattice_mass(dx, H, k, 1000.0)
    ax = np.arange(-4, 5) * dx
    g = np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)
    rho = m * density_kernel_array(np.sqrt((g ** 2).sum(1)), H, k).sum()
    assert rho == pytest.approx(1000.0, rel=1e-12)
    assert m == pytest.approx(1000.0 * dx ** 3, rel=0.1)  # close to rho0 dx^3
