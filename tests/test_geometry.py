"""The periodic geometry layer (:mod:`ase_fluidbed.geometry.periodic`) against brute force.

The oracle of every periodic quantity is an explicit search over the 27 images
``n in {-1, 0, 1}^3`` (enough where every side is at least twice the cutoff, which the
strategies below ensure for that test) or, for pair searches in thin cells, over every
image within reach.  Cell sides and positions are non-trivial (no factor can hide behind
1), and separations of exactly half a cell are drawn on purpose: there both images are at
the same distance, the pair searches must return both, and the minimum image follows
numpy's ``rint`` (ties to even).
"""
import ast
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ase_fluidbed.geometry import min_image_pairs as MIP
from ase_fluidbed.geometry import periodic as P

PROPS = settings(max_examples=60, derandomize=True, deadline=None, database=None,
                 suppress_health_check=[HealthCheck.too_slow])

sides = st.tuples(*[st.floats(2.0, 9.0) for _ in range(3)]).map(np.array)


def brute_minimum_image(d, side):
    """The shortest of the 27 images of each row of ``d`` (ties: smallest image index)."""
    best = None
    for n in itertools.product((-1, 0, 1), repeat=3):
        e = d + np.array(n) * side
        r = np.einsum("...i,...i->...", e, e)
        if best is None:
            best, rb = e.copy(), r
        else:
            better = r < rb - 1e-12 * (1 + rb)
            best[better] = e[better]
            rb = np.where(better, r, rb)
    return best


def brute_pairs(pos, cell, cutoff, self_images):
    """Every ``(i, j, image)`` with ``|x_i - x_j + image L| < cutoff``, ``i <= j``."""
    out = set()
    n = len(pos)
    if cell is None:
        rng = [(0, 0, 0)]
    else:
        m = [int(math.ceil((cutoff + np.ptp(pos[:, a]) + 1.0) / cell[a])) + 1 for a in range(3)]
        rng = list(itertools.product(*[range(-q, q + 1) for q in m]))
    for i in range(n):
        for j in range(i, n):
            for img in rng:
                if i == j and (not self_images or img <= (0, 0, 0)):
                    continue
                r = pos[i] - pos[j] + (0 if cell is None else np.array(img) * cell)
                if r @ r < cutoff * cutoff:
                    out.add((i, j, tuple(img)))
    return out


@PROPS
@given(sides, st.integers(0, 2 ** 32 - 1))
def test_displacement_is_the_shortest_of_27_images(side, seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-2, 3, (20, 3)) * side  # unwrapped, several cells away
    b = rng.uniform(-2, 3, (20, 3)) * side
    displacement, shift = P.periodic_space(side)
    d = displacement(a, b)
    ref = brute_minimum_image(P.minimum_image(a - b, side), side)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), np.linalg.norm(ref, axis=1),
                               rtol=0, atol=1e-12)
    assert (np.abs(d) <= side / 2 * (1 + 1e-12)).all()
    # d differs from a - b by a lattice vector
    k = (a - b - d) / side
    np.testing.assert_allclose(k, np.round(k), atol=1e-9)
    w = shift(a, b - a)  # moves a onto b, wrapped into the cell
    assert ((w >= 0) & (w < side)).all()
    np.testing.assert_allclose(displacement(w, b), 0.0, atol=1e-11)


def test_half_cell_separation_rounds_to_even():
    side = np.array([3.4, 2.0, 10.0])
    d = np.array([[1.7, 1.0, 5.0], [-1.7, -1.0, -5.0], [5.1, 3.0, 15.0]])
    displacement, _ = P.periodic_space(side)
    # rint: 0.5 -> 0, -0.5 -> -0 and 1.5 -> 2: the same convention in the numba kernels
    np.testing.assert_array_equal(displacement(d, 0.0), d - side * np.rint(d / side))
    for x, L in zip(d.ravel(), np.tile(side, 3)):
        assert P.minimum_image(x, L) == x - L * np.rint(x / L)
        assert P.nearest_image(x, L) == np.rint(x / L)


@PROPS
@given(st.floats(0.5, 50.0), st.floats(-400.0, 400.0), st.floats(0.1, 20.0))
def test_scalar_kernels_against_brute_force(L, d, cutoff):
    """minimum_image(_scaled) is the shortest image; image_range holds every image within
    the cutoff and nothing further than one period beyond it."""
    ks = np.arange(-int(abs(d) / L) - 3, int(abs(d) / L) + 4)
    images = d + ks * L
    m = P.minimum_image(d, L)
    assert abs(m) == pytest.approx(np.abs(images).min(), abs=1e-12 * (1 + abs(d)))
    assert abs(P.minimum_image_scaled(d, L, 1.0 / L) - m) <= 1e-12 * (1 + abs(d))
    assert m == d - L * P.nearest_image(d, L)
    lo, hi = P.image_range(d, L, cutoff)
    inside = set(ks[np.abs(images) <= cutoff].tolist())
    assert inside <= set(range(lo, hi + 1))
    for n in ((lo, hi) if lo <= hi else ()):  # the ends are images within the cutoff
        assert abs(d + n * L) <= cutoff * (1 + 1e-12) + 1e-12 * abs(d)
    assert lo <= hi or not inside


@PROPS
@given(sides, st.integers(1, 9), st.floats(1.0, 6.0), st.booleans(), st.booleans(),
       st.integers(0, 2 ** 32 - 1))
def test_pair_search_finds_every_image(side, n, cutoff, self_images, periodic, seed):
    """Cell list and all-pairs search: the same set as brute force, thin cells included
    (several images of one neighbour, a sphere's own images), and exact half-cell
    separations."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-0.5, 1.5, (n, 3)) * side
    if n > 1:
        pos[1] = pos[0] + 0.5 * side * rng.integers(-2, 3, 3)  # half-cell ties
    cell = side if periodic else None
    want = brute_pairs(pos, cell, cutoff, self_images and periodic)
    skip = np.zeros(n, bool)
    got_all = P.pairs_all(pos, side if periodic else np.ones(3), periodic, cutoff,
                          self_images and periodic, skip)
    results = [got_all, P.neighbour_pairs_kernel(pos, side if periodic else np.ones(3),
                                                 periodic, cutoff, self_images and periodic,
                                                 skip, 4 * n + 64)]
    if periodic:
        bins = P.cell_list_bins(side * 3.1, cutoff)  # a cell list even in these cells:
        big = side * 3.1                             # stretch the cell to >= 3 bins
        bpos = pos * 3.1
        want_big = brute_pairs(bpos, big, cutoff, self_images)
        if bins.max() >= 3:
            got = P.pairs_cell_list(bpos, big, cutoff, bins, self_images, skip)
            assert _as_set(got) == want_big
            _check_rvec(bpos, big, got)
    for got in results:
        assert _as_set(got) == want
        _check_rvec(pos, cell, got)


@PROPS
@given(sides, st.integers(2, 12), st.floats(0.3, 0.99), st.integers(0, 2 ** 32 - 1))
def test_kdtree_pairs_is_the_brute_force_set(side, n, frac, seed):
    """The k-d tree search: the brute-force set and separations, with unwrapped positions,
    a coordinate a hair below 0 (it wraps to ``L`` in floating point) and a pair at exactly
    the cutoff (left out, as by the other searches)."""
    rng = np.random.default_rng(seed)
    cutoff = frac * 0.5 * side.min()
    pos = rng.uniform(0.0, 1.0, (n, 3)) * side + rng.integers(-1, 2, (n, 3)) * side
    pos[0, 0] = -1e-17
    pos[1] = pos[0] + np.array([cutoff, 0.0, 0.0])
    got = MIP.kdtree_pairs(pos, side, cutoff)
    assert _as_set(got) == brute_pairs(pos, side, cutoff, False)
    assert np.all(got[0] < got[1])
    _check_rvec(pos, side, got)


@PROPS
@given(st.lists(st.floats(2.6, 9.0), min_size=3, max_size=3), st.integers(6, 40),
       st.floats(0.5, 3.0), st.integers(0, 2 ** 32 - 1))
def test_fine_cell_pairs_is_the_brute_force_set(ratios, n, cutoff, seed):
    """The fine-bin search at every refinement that fits: the brute-force set and
    separations, unwrapped positions, a hair below 0, a pair at exactly the cutoff, and
    spheres crowded into one bin (a capacity estimate that is far too small)."""
    from ase_fluidbed.geometry.min_image_pairs import FINE_MAX, fine_cell_pairs

    rng = np.random.default_rng(seed)
    side = np.array(ratios) * cutoff
    pos = rng.uniform(0.0, 1.0, (n, 3)) * side + rng.integers(-1, 2, (n, 3)) * side
    pos[0, 0] = -1e-17
    pos[1] = pos[0] + np.array([cutoff, 0.0, 0.0])
    pos[2:n // 2] = pos[2] + rng.uniform(0, 0.1 * cutoff, (max(n // 2 - 2, 0), 3))
    want = brute_pairs(pos, side, cutoff, False)
    tried = 0
    for m in range(1, FINE_MAX + 1):
        nb = np.floor(m * side / cutoff).astype(np.int64)
        if np.any(nb < 2 * m + 1):
            continue
        got = fine_cell_pairs(pos, side, cutoff, nbins=nb)
        tried += 1
        assert _as_set(got) == want
        assert np.all(got[0] < got[1])
        assert len(got[0]) == len(want)  # each pair once
        _check_rvec(pos, side, got)
    assert tried  # every side >= 2.6 cutoff fits m = 2 at least


def test_minimum_image_pairs_picks_a_search_and_refuses_bad_bins():
    from ase_fluidbed.geometry.min_image_pairs import (fine_bins, fine_cell_pairs,
                                                       minimum_image_pairs)

    rng = np.random.default_rng(3)
    side = np.array([20.0, 21.0, 9.0])
    pos = rng.uniform(0, 1, (200, 3)) * side
    want = brute_pairs(pos, side, 4.2, False)
    assert _as_set(minimum_image_pairs(pos, side, 4.2)) == want
    # 2.02 cutoffs a side: no m <= FINE_MAX fits 2m + 1 bins, so the tree answers
    assert fine_bins([8.1, 8.1, 8.1], 4.0) is None
    tight = rng.uniform(0, 8.1, (30, 3))
    assert _as_set(minimum_image_pairs(tight, [8.1] * 3, 4.0)) == brute_pairs(
        tight, np.full(3, 8.1), 4.0, False)
    with pytest.raises(ValueError, match="refinement"):
        fine_cell_pairs(pos, side, 4.2, nbins=[4, 4, 2])  # bins of 5 a hold m = 1 < 3 bins
    with pytest.raises(ValueError, match="2 cutoff"):
        minimum_image_pairs(pos, side, 4.6)


def test_kdtree_pairs_takes_coordinates_that_wrap_to_a_hair_below_zero():
    # 479.49999999999994 - 13.7 floor(479.49999999999994 / 13.7) < 0 in floating point
    side = np.full(3, 13.7)
    pos = np.array([[479.49999999999994, 1.0, 1.0], [2.0, 1.0, 1.0], [13.0, 1.0, 1.0]])
    got = MIP.kdtree_pairs(pos, side, 5.0)
    assert _as_set(got) == brute_pairs(pos, side, 5.0, False)


def test_kdtree_pairs_refuses_a_cell_where_several_images_reach():
    with pytest.raises(ValueError, match="2 cutoff"):
        MIP.kdtree_pairs(np.zeros((2, 3)), [10.0, 2.0, 10.0], 1.5)


def _as_set(got):
    i, j, r, img = got
    return {(int(a), int(b), tuple(int(x) for x in m)) for a, b, m in zip(i, j, img)}


def _check_rvec(pos, cell, got):
    i, j, r, img = got
    ref = pos[i] - pos[j] + (0 if cell is None else img * cell)
    np.testing.assert_allclose(r, ref, rtol=0, atol=1e-12 * (1 + np.abs(pos).max()))


def test_pair_search_skips_pairs_of_skipped_spheres():
    pos = np.array([[0.0, 0, 0], [1.5, 0, 0], [3.0, 0, 0]])
    skip = np.array([True, True, False])
    i, j, r, img = P.pairs_all(pos, np.ones(3), False, 2.0, False, skip)
    assert sorted(zip(i.tolist(), j.tolist())) == [(1, 2)]


def test_is_planar_tolerances():
    pos = np.zeros((4, 3))
    pos[:, 1] = 37.5
    assert P.is_planar(pos)
    pos[0, 1] += 3e-11  # below 1e-12 * 37.5: relative round-off of the coordinates
    assert P.is_planar(pos)
    pos[0, 1] += 2e-11  # 5e-11, above it
    assert not P.is_planar(pos)
    assert P.is_planar(pos, rtol=2e-12)
    assert P.is_planar(pos, rtol=0.0, atol=1e-6)
    assert P.is_planar(np.zeros((0, 3)))
    assert P.is_planar(np.zeros((5, 4, 3)))  # frames too


def test_geometry_imports_nothing_from_the_package():
    # the bottom layer: kernels <- io <- analysis <- sweep/cli, and geometry under all
    pkg = Path(P.__file__).parent
    for path in pkg.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert node.level <= 1 and not (node.module or "").startswith("ase_fluidbed"), \
                    (path.name, node.module)
            elif isinstance(node, ast.Import):
                assert not any(a.name.startswith("ase_fluidbed") for a in node.names), path


@pytest.mark.parametrize("cell", [None, (34.0, 2.0, 100.0), (4.4, 4.4, 4.4)])
def test_hydro_pairs_and_collisions_use_the_same_search(cell):
    """hydro.pairs_within and collisions.find_overlaps see the same pairs and images."""
    from ase_fluidbed.collisions import find_overlaps
    from ase_fluidbed.hydro.pairs import pairs_within

    rng = np.random.default_rng(3)
    box = np.array(cell) if cell else np.full(3, 10.0)
    pos = rng.uniform(0, 1, (40, 3)) * box
    ii, jj, rv = pairs_within(pos, cell, 2.0, self_images=False)
    pairs, ov, shifts = find_overlaps(pos, cell, return_shifts=True)
    a = {(int(i), int(j), tuple(np.round(-r, 9))) for i, j, r in zip(ii, jj, rv)}
    d = pos[pairs[:, 1]] - pos[pairs[:, 0]] + shifts
    b = {(int(i), int(j), tuple(np.round(x, 9))) for (i, j), x in zip(pairs, d)}
    assert a == b


@settings(max_examples=60, derandomize=True, deadline=None)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=3, max_size=3),
       st.lists(st.floats(-50, 50, allow_nan=False), min_size=3, max_size=3))
def test_wrap_images_inverts_to_the_unwrapped_position(x, lo):
    """``x = wrapped + images * side`` with ``wrapped`` in ``[lo, lo + side)``
    (LAMMPS' image flags); ``wrap`` is the ``lo = 0`` case."""
    side = np.array([34.0, 2.0, 100.0])
    x = np.array(x)
    w, n = P.wrap_images(x, side, np.array(lo))
    assert n.dtype == np.int64
    np.testing.assert_allclose(w + n * side, x, atol=1e-9 * (1 + np.abs(x).max()))
    assert np.all(w >= np.array(lo) - 1e-9) and np.all(w < np.array(lo) + side + 1e-9)
    np.testing.assert_array_equal(P.wrap(x, side), P.wrap_images(x, side)[0])
    # the brute-force image: shift by whole periods until inside
    for c in range(3):
        k, y = 0, x[c]
        while y - k * side[c] >= lo[c] + side[c]:
            k += 1
        while y - k * side[c] < lo[c]:
            k -= 1
        assert abs(n[c] - k) <= 1 and (n[c] == k or abs(w[c] - lo[c]) < 1e-9
                                       or abs(w[c] - lo[c] - side[c]) < 1e-9)
