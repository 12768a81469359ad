"""Domains, Lees-Edwards images, cell-list neighbour search and random placement.

Truth here is independent of the code under test: the O(N^2) search over all pairs, the
affine deformation of a sheared lattice, and brute-force gap checks of placed spheres.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fcmfem.particles import (
    CouetteSlab,
    Particles,
    PeriodicBox,
    brute_force_pairs,
    make_domain,
    neighbour_pairs,
    overlaps,
    pair_cutoff_pairs,
    wall_violations,
)
from fcmfem.placement import PlacementError, random_positions, species_radii

# Displacements of both searches use the same floating-point formula, so they agree to
# rounding of O(box size) numbers; 1e-12 is a few hundred ulps of a box side of 10.
D_ATOL = 1e-12


def _all_gaps(domain, pos, radii):
    """Gap |d| - a_i - a_j of every pair i<j by brute force, (N(N-1)/2,)."""
    i, j = np.triu_indices(pos.shape[0], k=1)
    d = domain.displacement(pos[i], pos[j])
    return np.linalg.norm(d, axis=1) - radii[i] - radii[j]


def _stressing_positions(domain, n, rng):
    """Random centres crowding the cell faces (where images matter), some outside the cell."""
    size = domain.size
    x = rng.random((n, 3)) * size
    k = n // 3
    # a third in thin layers at y = 0 and y = Ly, where the Lees-Edwards shift applies
    x[:k, 1] = np.where(rng.random(k) < 0.5, 0.0, size[1]) + (rng.random(k) - 0.5) * 0.04 * size[1]
    # a few exactly on the faces and a few outside the primary cell
    x[k : k + 4, 0] = 0.0
    x[k + 4 : k + 8, 2] = size[2]
    x[k + 8 : k + 12] += size * np.array([1.3, 0.0, -0.7])
    if not domain.walls:
        x[k + 12 : k + 16, 1] += np.array([-1.0, 1.0, 2.0, -2.0]) * size[1]
    return x


def _assert_same_pairs(a, b):
    ia, ja, da = a
    ib, jb, db = b
    np.testing.assert_array_equal(ia, ib)
    np.testing.assert_array_equal(ja, jb)
    np.testing.assert_allclose(da, db, rtol=0, atol=D_ATOL)


DOMAINS = [
    # (label, domain, cutoff): small boxes have 2 cells along an axis, so neighbour cells repeat
    ("periodic-no-shift", PeriodicBox(size=[10.0, 10.0, 10.0]), 1.7),
    ("periodic-LE-generic", PeriodicBox(size=[13.0, 9.5, 11.0], shear_rate=2.0, offset=4.1234567), 2.3),
    ("periodic-LE-irrational", PeriodicBox(size=[10.0, 10.0, 10.0], offset=10.0 * (math.sqrt(2) - 1)), 1.9),
    ("periodic-LE-cell-multiple", PeriodicBox(size=[12.0, 8.0, 9.0], offset=4.0), 1.9),  # 6 cells, shift 2
    ("periodic-3cells-LE", PeriodicBox(size=[7.0, 7.0, 7.0], offset=3.1), 2.2),
    ("periodic-LE-near-Lx", PeriodicBox(size=[10.0, 10.0, 10.0], offset=10.0 - 1e-9), 2.0),
    ("periodic-small-2cells", PeriodicBox(size=[4.1, 4.3, 4.05], offset=1.37), 2.0),
    ("periodic-small-LE-half", PeriodicBox(size=[5.0, 4.5, 6.0], offset=2.5), 2.2),
    ("couette", CouetteSlab(size=[11.0, 7.0, 9.0], shear_rate=1.0), 1.8),
    ("couette-cutoff-above-half-Ly", CouetteSlab(size=[9.0, 3.0, 9.0]), 2.5),
    ("couette-small", CouetteSlab(size=[4.2, 2.0, 4.4]), 2.0),
]


@pytest.mark.parametrize("label,domain,cutoff", DOMAINS, ids=[d[0] for d in DOMAINS])
@pytest.mark.parametrize("seed", [0, 1])
def test_neighbour_pairs_equal_brute_force(label, domain, cutoff, seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(150, 300))
    pos = _stressing_positions(domain, n, rng)
    found = neighbour_pairs(domain, pos, cutoff)
    assert found[0].size > 50  # enough pairs to make the comparison meaningful
    _assert_same_pairs(found, brute_force_pairs(domain, pos, cutoff))
    # sorted by (i, j), each pair once
    key = found[0] * n + found[1]
    assert np.all(np.diff(key) > 0)


def test_neighbour_pairs_larger_box_many_offsets():
    """Thousands of particles, offsets sweeping the whole range, including the trivial ones."""
    rng = np.random.default_rng(7)
    size = np.array([24.0, 20.0, 16.0])
    pos = rng.random((2500, 3)) * size
    for offset in (0.0, 0.5, 3.3, 12.0, 17.77, 23.999):
        box = PeriodicBox(size=size, shear_rate=0.5, offset=offset)
        _assert_same_pairs(neighbour_pairs(box, pos, 1.6), brute_force_pairs(box, pos, 1.6))


def test_coarse_cells_for_tiny_cutoff_stay_exact():
    """Few particles in a big box: the cell count is capped, cells are much larger than the cutoff."""
    rng = np.random.default_rng(3)
    box = PeriodicBox(size=[100.0, 90.0, 80.0], offset=37.0)
    centres = rng.random((4, 3)) * box.size
    pos = (centres[:, None, :] + rng.normal(scale=0.6, size=(4, 5, 3))).reshape(-1, 3)
    pos[:5, 1] = 89.9 + rng.random(5) * 0.2  # a cluster straddling y = Ly
    found = neighbour_pairs(box, pos, 1.0)
    assert found[0].size > 5
    _assert_same_pairs(found, brute_force_pairs(box, pos, 1.0))


def test_bidisperse_pair_cutoff_equals_brute_force():
    rng = np.random.default_rng(11)
    box = PeriodicBox(size=[15.0, 14.0, 13.0], shear_rate=1.0, offset=6.6)
    pos = _stressing_positions(box, 400, rng)
    radii = np.where(rng.random(400) < 0.5, 0.5, 1.0)
    factor = 2.2
    i, j, d = pair_cutoff_pairs(box, pos, radii, factor)
    bi, bj, bd = brute_force_pairs(box, pos, factor * radii.max())
    keep = np.linalg.norm(bd, axis=1) < 0.5 * factor * (radii[bi] + radii[bj])
    assert i.size > 50 and i.size < bi.size  # the filter removes small-small and small-large pairs
    _assert_same_pairs((i, j, d), (bi[keep], bj[keep], bd[keep]))


def test_cutoff_must_be_below_half_the_periodic_box():
    box = PeriodicBox(size=[10.0, 6.0, 10.0])
    pos = np.random.default_rng(0).random((10, 3)) * box.size
    with pytest.raises(ValueError, match="half the box"):
        neighbour_pairs(box, pos, 3.0)  # = Ly/2
    with pytest.raises(ValueError, match="half the box"):
        neighbour_pairs(CouetteSlab(size=[10.0, 50.0, 4.0]), pos, 2.0)  # = Lz/2
    with pytest.raises(ValueError):
        neighbour_pairs(box, pos, -1.0)
    i, j, d = neighbour_pairs(box, pos[:1], 2.0)
    assert i.shape == (0,) and j.shape == (0,) and d.shape == (0, 3)


# ----------------------------------------------------------------------------------------
# Lees-Edwards geometry
# ----------------------------------------------------------------------------------------
def test_displacement_is_invariant_under_wrap():
    """Wrapping moves a particle by a lattice vector of the sheared lattice, so every
    minimum-image displacement to the others is unchanged."""
    rng = np.random.default_rng(5)
    box = PeriodicBox(size=[10.0, 8.0, 6.0], shear_rate=1.0, offset=3.7)
    pos = (rng.random((200, 3)) * 3.0 - 1.0) * box.size  # up to one cell beyond each face
    wrapped, _ = box.wrap(pos)
    assert np.all((wrapped >= 0.0) & (wrapped < box.size))
    i, j = np.triu_indices(200, k=1)
    # the y image depends only on dy, which wrap leaves unchanged modulo Ly: same image chosen,
    # so agreement is to rounding of numbers of size 3 L (1e-12)
    np.testing.assert_allclose(
        box.displacement(wrapped[i], wrapped[j]), box.displacement(pos[i], pos[j]), rtol=0, atol=1e-12
    )


def test_wrap_of_a_point_just_below_y0_stays_in_the_cell():
    """y = -1e-18 wraps to y = Ly in floating point; that point is y = 0 of the cell above."""
    box = PeriodicBox(size=[10.0, 8.0, 6.0], shear_rate=1.0, offset=2.5)
    x = np.array([[5.0, -1e-18, 3.0], [5.0, 8.0, 3.0]])
    v0 = np.zeros((2, 3))
    w, v = box.wrap(x, v0)
    assert np.all((w >= 0.0) & (w < box.size))
    ref = np.array([[1.0, 1.0, 1.0]])
    np.testing.assert_allclose(box.displacement(w, ref), box.displacement(x, ref), atol=1e-12)
    # the velocity relative to the local shear flow is unchanged by the crossing
    np.testing.assert_allclose(v - box.background_velocity(w), v0 - box.background_velocity(x), atol=1e-12)


def test_particle_crossing_the_sheared_boundary():
    box = PeriodicBox(size=[10.0, 8.0, 6.0], shear_rate=0.7, offset=2.9)
    ly = box.size[1]
    others = np.array([[5.0, 7.5, 3.0], [1.0, 0.5, 3.0], [9.5, 4.0, 0.2]])
    leaving = np.array([[4.0, ly + 0.1, 3.0]])
    v = box.background_velocity(leaving) + np.array([0.3, 0.2, -0.1])
    x, v_new = box.wrap(leaving, v)
    # re-enters at the bottom, shifted back by the offset (mod Lx)
    np.testing.assert_allclose(x, [[4.0 - 2.9, 0.1, 3.0]], atol=1e-12)
    # velocity jump gamma Ly, so the velocity relative to the local shear flow is unchanged
    np.testing.assert_allclose(v_new[0, 0] - v[0, 0], -box.shear_rate * ly, atol=1e-12)
    np.testing.assert_allclose(v_new - box.background_velocity(x), v - box.background_velocity(leaving), atol=1e-12)
    np.testing.assert_allclose(box.displacement(x, others), box.displacement(leaving, others), atol=1e-12)
    # and back through y = 0
    back, v_back = box.wrap(x - [0.0, 0.2, 0.0], v_new)
    np.testing.assert_allclose(back, leaving - [0.0, 0.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(v_back, v, atol=1e-12)


def test_displacement_follows_affine_shear():
    """Particles carried by u = gamma (y - Ly/2) e_x while the images advance: every pair
    separation deforms affinely, d_x -> d_x + gamma dt d_y (the sign test of the offset)."""
    rng = np.random.default_rng(2)
    box = PeriodicBox(size=[10.0, 10.0, 10.0], shear_rate=1.3, offset=8.5)
    pos = rng.random((100, 3)) * box.size
    i, j = np.triu_indices(100, k=1)
    d0 = box.displacement(pos[i], pos[j])
    dt = 0.01
    pos1 = pos + box.background_velocity(pos) * dt
    box.advance(dt)
    d1 = box.displacement(pos1[i], pos1[j])
    expected = d0.copy()
    expected[:, 0] += box.shear_rate * dt * d0[:, 1]
    # pairs whose x separation crosses +-Lx/2 during the step change image: exclude them
    stable = np.abs(np.abs(expected[:, 0]) - 5.0) > 0.2
    assert stable.mean() > 0.9
    np.testing.assert_allclose(d1[stable], expected[stable], atol=1e-12)


def test_advance_wraps_the_offset():
    box = PeriodicBox(size=[10.0, 4.0, 10.0], shear_rate=1.0, offset=9.0)
    box.advance(0.5)  # + gamma Ly dt = 2
    assert box.offset == pytest.approx(1.0, abs=1e-12)
    box.shear_rate = -1.0
    box.advance(0.5)
    assert box.offset == pytest.approx(9.0, abs=1e-12)
    assert 0.0 <= PeriodicBox(size=[1.0, 1.0, 1.0], offset=-1e-18).offset < 1.0


def test_couette_geometry():
    slab = make_domain("couette", [10.0, 4.0, 8.0], shear_rate=2.0)
    assert isinstance(slab, CouetteSlab) and slab.walls and slab.offset == 0.0
    assert slab.wall_velocity() == (-4.0, 4.0)
    # the background flow matches the walls
    u = slab.background_velocity(np.array([[0.0, 0.0, 0.0], [0.0, 4.0, 0.0]]))
    np.testing.assert_allclose(u[:, 0], slab.wall_velocity())
    d = slab.displacement(np.array([[9.5, 3.9, 7.9]]), np.array([[0.5, 0.1, 0.1]]))
    np.testing.assert_allclose(d, [[-1.0, 3.8, -0.2]], atol=1e-12)  # no image in y
    x, v = slab.wrap(np.array([[10.5, 5.0, -0.5]]), np.array([[1.0, 2.0, 3.0]]))
    np.testing.assert_allclose(x, [[0.5, 5.0, 7.5]], atol=1e-12)
    np.testing.assert_allclose(v, [[1.0, 2.0, 3.0]])
    slab.advance(1.0)
    assert slab.offset == 0.0
    assert slab.volume() == pytest.approx(320.0)


# ----------------------------------------------------------------------------------------
# Overlaps, walls, species
# ----------------------------------------------------------------------------------------
def test_overlaps_and_wall_violations():
    slab = CouetteSlab(size=[10.0, 5.0, 10.0])
    pos = np.array([[1.0, 2.5, 1.0], [2.9, 2.5, 1.0], [9.8, 2.5, 1.2], [5.0, 0.5, 5.0], [5.0, 4.2, 8.0]])
    radii = np.array([1.0, 1.0, 0.5, 0.8, 1.0])
    found = overlaps(slab, pos, radii)
    # 0-1: centres 1.9 apart, gap -0.1; 0-2: across x = 0, centres |(1.2, 0, 0.2)|, gap -0.283
    assert [(i, j) for i, j, _ in found] == [(0, 1), (0, 2)]
    assert found[0][2] == pytest.approx(-0.1, abs=1e-12)
    assert found[1][2] == pytest.approx(math.hypot(1.2, 0.2) - 1.5, abs=1e-12)
    assert overlaps(slab, pos, radii, tol=0.2) == [found[1]]
    viol = wall_violations(slab, pos, radii)
    assert [k for k, _ in viol] == [3, 4]
    assert viol[0][1] == pytest.approx(0.3) and viol[1][1] == pytest.approx(0.2)
    assert wall_violations(PeriodicBox(size=[10.0, 5.0, 10.0]), pos, radii) == []


def test_overlaps_in_a_box_too_small_for_the_cell_list():
    box = PeriodicBox(size=[3.0, 3.0, 3.0], offset=1.0)
    pos = np.array([[0.2, 0.2, 0.2], [1.6, 0.2, 0.2]])
    found = overlaps(box, pos, np.array([1.0, 1.0]))
    assert len(found) == 1 and found[0][2] == pytest.approx(1.4 - 2.0)


def test_species_radii_counts_and_volume_fraction():
    box = PeriodicBox(size=[20.0, 20.0, 20.0])
    spec = [{"radius": 1.0, "volume_fraction": 0.1}, {"radius": 2.0, "volume_fraction": 0.2}]
    radii, species = species_radii(box, spec)
    n1 = round(0.1 * 8000 / (4 / 3 * math.pi))
    n2 = round(0.2 * 8000 / (4 / 3 * math.pi * 8))
    assert np.sum(species == 0) == n1 and np.sum(species == 1) == n2
    assert np.all(radii[species == 0] == 1.0) and np.all(radii[species == 1] == 2.0)
    state = Particles(positions=np.zeros((radii.size, 3)), radii=radii, species=species)
    # rounding each count moves phi by at most half a sphere per species
    assert state.volume_fraction(box) == pytest.approx(0.3, abs=0.5 * (4 / 3 * math.pi * 9) / 8000)
    assert state.n == n1 + n2
    r2, s2 = species_radii(box, [(1.5, 0.05), {"radius": 0.5, "count": 7}])
    assert np.sum(s2 == 1) == 7 and r2[-1] == 0.5


# ----------------------------------------------------------------------------------------
# Random placement
# ----------------------------------------------------------------------------------------
def _dense_radii(domain, phi, spec):
    """Radii reaching at least phi: per species (radius, share), counts rounded up."""
    radii = []
    for a, share in spec:
        radii.append(np.full(math.ceil(share * phi * domain.volume() / (4 / 3 * math.pi * a**3)), a))
    return np.concatenate(radii)


@pytest.mark.parametrize(
    "domain",
    [PeriodicBox(size=[16.0, 16.0, 16.0], shear_rate=1.0, offset=5.3), CouetteSlab(size=[16.0, 16.0, 16.0])],
    ids=["periodic-LE", "couette"],
)
@pytest.mark.parametrize("spec", [[(1.0, 1.0)], [(1.0, 0.5), (2.0, 0.5)]], ids=["mono", "bidisperse-2"])
def test_random_positions_reach_phi_040(domain, spec):
    radii = _dense_radii(domain, 0.40, spec)
    pos = random_positions(domain, radii, seed=4)
    assert Particles(pos, radii).volume_fraction(domain) >= 0.40
    assert radii.size > 200
    # brute force over all pairs: exact inequality, no tolerance
    assert _all_gaps(domain, pos, radii).min() >= 0.0
    assert np.all(domain.wrap(pos)[0] == pos)  # returned inside the primary cell
    if domain.walls:
        assert np.all(pos[:, 1] - radii >= 0.0) and np.all(pos[:, 1] + radii <= domain.size[1])


def test_random_placement_has_hard_sphere_contact_statistics():
    """Overlap relaxation alone leaves about one near-contact per sphere; the Monte Carlo stage
    must bring the pairs in a thin shell near contact to the equilibrium hard-sphere count
    N/2 * n * g0 * 4 pi (2a)^2 h, with the Carnahan-Starling contact value g0 = (1 - phi/2)/(1 - phi)^3."""
    box = PeriodicBox(size=[16.0, 16.0, 16.0], offset=3.0)
    radii = _dense_radii(box, 0.40, [(1.0, 1.0)])
    pos = random_positions(box, radii, seed=2)
    gaps = _all_gaps(box, pos, radii)
    n, phi = radii.size, Particles(pos, radii).volume_fraction(box)
    g0 = (1 - phi / 2) / (1 - phi) ** 3
    density = n / box.volume()
    shell = 0.1
    expected = 0.5 * n * density * g0 * 4 * math.pi * 2.0**2 * shell
    # ~350 pairs: Poisson noise 5 %, and g(r) falls by ~10 % across the shell, so +-25 %
    # separates equilibrium from the relaxation's contact peak (about 600 pairs here)
    assert 0.75 * expected < np.sum(gaps < shell) < 1.25 * expected
    # equilibrium expects ~35 pairs within 0.01 a, relaxation alone gives ~470
    assert np.sum(gaps < 0.01) < 3 * 0.1 * expected


def test_random_positions_deterministic_per_seed():
    box = PeriodicBox(size=[12.0, 12.0, 12.0], offset=2.0)
    radii = _dense_radii(box, 0.3, [(1.0, 0.5), (0.5, 0.5)])
    a = random_positions(box, radii, seed=9)
    b = random_positions(box, radii, seed=9)
    c = random_positions(box, radii, seed=10)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1.0


def test_random_positions_respect_min_gap_and_wall_gap():
    slab = CouetteSlab(size=[14.0, 9.0, 14.0])
    radii = _dense_radii(slab, 0.30, [(1.0, 1.0)])
    pos = random_positions(slab, radii, seed=1, min_gap=0.1, wall_gap=0.25)
    assert _all_gaps(slab, pos, radii).min() >= 0.1
    assert np.min(pos[:, 1] - radii) >= 0.25 and np.min(slab.size[1] - pos[:, 1] - radii) >= 0.25
    assert wall_violations(slab, pos, radii) == []


def test_placement_errors():
    box = PeriodicBox(size=[10.0, 10.0, 10.0])
    with pytest.raises(PlacementError, match="volume fraction"):
        random_positions(box, _dense_radii(box, 0.8, [(1.0, 1.0)]), seed=0)
    with pytest.raises(ValueError):  # PlacementError is a ValueError for callers that catch those
        random_positions(box, _dense_radii(box, 0.8, [(1.0, 1.0)]), seed=0)
    with pytest.raises(PlacementError, match="walls"):
        random_positions(CouetteSlab(size=[10.0, 1.5, 10.0]), np.ones(3), seed=0)
    with pytest.raises(PlacementError, match="too small"):
        random_positions(PeriodicBox(size=[3.0, 10.0, 10.0]), np.ones(2), seed=0)
    one = random_positions(PeriodicBox(size=[3.0, 3.0, 3.0]), np.ones(1), seed=0)
    assert one.shape == (1, 3)
