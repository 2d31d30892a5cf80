"""A plain ASE script: the paper's bed fluidized at u_inf = 0.3, St = 10.

    python examples/plain_ase.py [--steps 40] [--out runs/plain_ase]

Everything is ordinary ASE: an Atoms object, a Calculator, a MolecularDynamics with
``attach``; only the units are reduced (a, U0, a/U0).  The calculator's preset
(``"fast"`` by default, :mod:`ase_fluidbed.presets`) brings the time step.  Open the result with
``ase gui runs/plain_ase/bed.extxyz``.
"""
import argparse
from pathlib import Path

import ase.io

from ase_fluidbed import EffectiveStokesDynamics, StokesianCalculator
from ase_fluidbed.io import H5MDWriter
from ase_fluidbed.scenes import paper_bed

ap = argparse.ArgumentParser()
ap.add_argument("--steps", type=int, default=40)
ap.add_argument("--out", default="runs/plain_ase")
args = ap.parse_args()
out = Path(args.out)
out.mkdir(parents=True, exist_ok=True)

atoms = paper_bed()                                    # 256 mobile + 10 fixed, settled at u = 0
atoms.calc = StokesianCalculator(flow=0.3)             # u_inf along +z [U0]
dyn = EffectiveStokesDynamics(atoms, stokes=10.0, logfile="-", loginterval=4)  # preset's dt

xyz = out / "bed.extxyz"
xyz.unlink(missing_ok=True)
dyn.attach(lambda: ase.io.write(xyz, atoms, append=True), interval=4)
with H5MDWriter(out / "bed.h5md", atoms) as h5:          # MDAnalysis.Universe(out / "bed.h5md")
    dyn.attach(h5.write, interval=1)
    dyn.run(args.steps)
print(f"t = {dyn.get_time():g} a/U0; frames in {xyz} and {out / 'bed.h5md'}")
