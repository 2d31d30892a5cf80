"""Voids of a planar bed (ase_fluidbed.analysis.voids) on configurations of known answer."""
import numpy as np
import pytest

from ase_fluidbed.analysis.voids import (bed_solid_fraction, bubbles_and_channels, find_voids,
                                         solid_fraction, track_bubbles, void_statistics)

LX = 34.0


def hex_bed(height=30.0, hole=None, strip=None, spacing=2.05):
    """Discs on a triangular lattice in [0, LX) x [1, height], minus a round hole
    ``(x, z, r)`` and a vertical strip ``(x0, x1)``."""
    pts = []
    nx = int(LX // spacing)
    dx = LX / nx
    dz = spacing * np.sqrt(3) / 2
    for row in range(int((height - 1) / dz) + 1):
        for col in range(nx):
            x, z = (col + 0.5 * (row % 2)) * dx, 1.0 + row * dz
            if hole is not None:
                ddx = (x - hole[0] + LX / 2) % LX - LX / 2
                if np.hypot(ddx, z - hole[1]) < hole[2]:
                    continue
            if strip is not None and strip[0] <= x % LX <= strip[1]:
                continue
            pts.append((x, 0.0, z))
    return np.array(pts)


def test_solid_fraction_of_a_dense_packing_and_its_mode():
    p = hex_bed()
    f = solid_fraction(p, LX, z_max=40.0, spacing=1.0, kernel=1.5)
    inner = f.phi[8:25]                      # away from the bottom and the surface
    dense = np.pi / (2 * np.sqrt(3)) / (2.05 / 2) ** 2   # hexagonal packing at this spacing
    assert inner.mean() == pytest.approx(dense, rel=0.03)
    assert bed_solid_fraction(f.phi) == pytest.approx(dense, abs=0.05)   # bins of 0.02
    # the disc area is conserved by the coarse-graining (periodic in x, inside in z)
    assert f.phi.sum() * f.dx * f.dz == pytest.approx(len(p) * np.pi, rel=0.02)


@pytest.mark.parametrize("x0", [17.0, 0.5])     # a hole across the periodic boundary too
def test_a_hole_is_one_bubble_of_its_area(x0):
    r = 4.0
    p = hex_bed(hole=(x0, 15.0, r))
    f = solid_fraction(p, LX, z_max=40.0)
    thr = 0.5 * bed_solid_fraction(f.phi)
    bubbles, channels = bubbles_and_channels(find_voids(f, thr))
    assert len(bubbles) == 1 and not channels
    b = bubbles[0]
    assert abs((b.x - x0 + LX / 2) % LX - LX / 2) < 0.7 and b.z == pytest.approx(15.0, abs=0.7)
    # the removed discs (centres within r) leave a hole of radius ~ r + a at its rim; at
    # half the bed's solid fraction the void lies about between r and r + a
    assert np.pi * (r - 0.5) ** 2 < b.area < np.pi * (r + 1.0) ** 2  # lattice-dependent rim


def test_a_strip_from_distributor_to_surface_is_a_channel():
    p = hex_bed(strip=(15.0, 19.5))
    f = solid_fraction(p, LX, z_max=40.0)
    bubbles, channels = bubbles_and_channels(find_voids(f, 0.5 * bed_solid_fraction(f.phi)))
    assert len(channels) == 1 and not bubbles
    assert channels[0].z_min < 3.0 and channels[0].open_top


def test_tracks_recover_a_rising_bubble():
    times = np.arange(0.0, 20.0, 1.0)
    per_frame = []
    for t in times:
        p = hex_bed(hole=(10.0 + 0.1 * t, 8.0 + 0.5 * t, 3.5))
        f = solid_fraction(p, LX, z_max=40.0)
        per_frame.append(bubbles_and_channels(find_voids(f, 0.3))[0])
    tracks = track_bubbles(times, per_frame, LX)
    long = [k for k in tracks if k.lifetime > 5]
    assert len(long) == 1
    assert long[0].rise_velocity == pytest.approx(0.5, rel=0.1)


def rising_bubble_file(tmp_path):
    """A trajectory of a bed with a bubble rising at 0.5 U0 (16 frames, 1 a/U0 apart)."""
    from ase_fluidbed.io import H5MDWriter
    from ase_fluidbed.spheres import make_spheres

    frames = [hex_bed(hole=(17.0, 8.0 + 0.5 * t, 3.5)) for t in range(16)]
    n = min(len(f) for f in frames)
    fixed = np.array([(x, 0.0, -20.0) for x in np.linspace(0, LX, 10, endpoint=False)])
    atoms = make_spheres(np.vstack([fixed, frames[0][:n]]), cell=(LX, 2.0, 100.0),
                         fixed=np.r_[np.ones(10, bool), np.zeros(n, bool)])
    path = tmp_path / "b.h5md"
    with H5MDWriter(path, atoms) as w:
        for t, f in enumerate(frames):
            atoms.positions[10:] = f[:n]
            w.write(time=float(t))
    return path


def test_void_statistics_of_a_stored_run(tmp_path):
    s = void_statistics(rising_bubble_file(tmp_path), every=1, threshold=0.3)
    assert s["bubble_rate"] == pytest.approx(1 / 15, rel=1e-9)   # one bubble in 15 a/U0
    assert s["rise_velocity"] == pytest.approx(0.5, rel=0.15)
    assert s["channel_fraction"] == 0.0


def test_void_statistics_through_mdanalysis(tmp_path):
    # the same rising bubble read by MDAnalysis: VoidStatistics gives the same answer
    import MDAnalysis as mda

    from ase_fluidbed.analysis import VoidStatistics

    path = rising_bubble_file(tmp_path)
    ours = void_statistics(path, every=1, threshold=0.3)
    res = VoidStatistics(mda.Universe(str(path)), threshold=0.3).run().results
    assert res.bubble_rate == pytest.approx(ours["bubble_rate"])
    assert res.rise_velocity == pytest.approx(ours["rise_velocity"], rel=1e-3)
