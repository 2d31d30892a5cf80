"""``ase gui`` on a real (virtual) screen shows the planar bed at the spheres' size.

Opens a run through the ASE I/O plugin with the rotation ``ase-fluidbed view`` chooses,
on an Xvfb display (Debian's ``xvfb``; ``.ci/run`` installs it), and reads the drawn
sphere outlines back from ASE's Tk canvas.  Skips, saying why, where no X server or Tk
can start.
"""
import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from ase_fluidbed.cli import view_command

_PROBE = r"""
import json, sys
import numpy as np
import ase.io
from ase.gui.gui import GUI
from ase.gui.images import Images

argv = json.loads(sys.argv[1])
rot = argv[argv.index("-R") + 1] if "-R" in argv else ""
images = Images()
images.initialize(ase.io.read(argv[-1], index=":"))   # through the ASE I/O plugin
gui = GUI(images, rotations=rot)
gui.window.win.update()
c = gui.window.canvas
items = [i for i in c.find_all() if c.type(i) == "oval"]
ov = np.array([c.coords(i) for i in items])
fills = np.array([c.itemcget(i, "fill") for i in items])
# the fixed spheres are the colour drawn 10 times (the distributor), the rest mobile
colours, counts = np.unique(fills, return_counts=True)
fixed_colour = colours[np.argmin(np.abs(counts - 10))]
ymid = 0.5 * (ov[:, 1] + ov[:, 3])
print(json.dumps(dict(n=len(ov), scale=gui.scale, diam=float(np.median(ov[:, 2] - ov[:, 0])),
                      width=float(ov[:, 2].max() - ov[:, 0].min()),
                      height=float(ov[:, 3].max() - ov[:, 1].min()),
                      fixed_y=float(ymid[fills == fixed_colour].mean()),
                      mobile_y=float(ymid[fills != fixed_colour].mean()))))
gui.exit()
"""


def _stale(n):
    """Display ``n``'s lock names a process that no longer runs (an X server killed
    before it could remove its lock and socket)."""
    try:
        pid = int(open(f"/tmp/.X{n}-lock").read().strip())
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except (OSError, ValueError):
        return False
    return False


def _free_display():
    for n in range(90, 120):
        lock, sock = f"/tmp/.X{n}-lock", f"/tmp/.X11-unix/X{n}"
        if os.path.exists(lock) and _stale(n):
            for path in (lock, sock):
                try:
                    os.remove(path)
                except OSError:
                    pass
        if not os.path.exists(sock) and not os.path.exists(lock):
            return n
    return None


@pytest.fixture(scope="module")
def display():
    if shutil.which("Xvfb") is None:
        pytest.skip("no Xvfb on this machine (Debian package xvfb; .ci/run installs it)")
    try:
        import tkinter  # noqa: F401
    except ImportError:
        pytest.skip("Python has no tkinter: ase gui cannot start")
    n = _free_display()
    if n is None:
        pytest.skip("no free X display number")
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    for _ in range(50):
        if os.path.exists(f"/tmp/.X11-unix/X{n}"):
            break
        if proc.poll() is not None:
            pytest.skip("Xvfb exited at start")
        time.sleep(0.1)
    else:
        proc.kill()
        pytest.skip("Xvfb did not come up in 5 s")
    yield f":{n}"
    proc.terminate()  # SIGTERM: the server removes its lock and socket (SIGKILL left them)
    try:
        proc.wait(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def test_ase_gui_shows_the_planar_bed_at_sphere_size(tmp_path, display):
    from ase_fluidbed.runner import simulate_point
    from ase_fluidbed.scenes import PAPER_CELL

    simulate_point(0.3, 10.0, total_time=2.0, out_dir=tmp_path, sample_interval=1.0)
    argv = view_command(tmp_path)
    assert argv[-1].endswith("trajectory.h5md") and argv[argv.index("-R") + 1] == "-90x"
    res = subprocess.run([sys.executable, "-c", _PROBE, json.dumps(argv)], capture_output=True,
                         text=True, env=dict(os.environ, DISPLAY=display), timeout=120)
    assert res.returncode == 0, res.stderr
    d = json.loads(res.stdout.strip().splitlines()[-1])
    assert d["n"] == 266                                      # every sphere drawn
    radius = d["diam"] / 2 / d["scale"]                       # [Å] = [a]
    assert abs(radius - 1.0) <= 0.1 + 1 / d["scale"], radius  # within 10 % (+ a pixel)
    # the x-z plane faces the viewer: the bed spans the cell's width and many sphere
    # diameters in height (looking down z it would be one row, height ~ 1 diameter)
    width = d["width"] / d["scale"]
    assert PAPER_CELL[0] - 4 <= width <= PAPER_CELL[0] + 4, width  # centres + radii
    assert d["height"] > 8 * d["diam"], d
    # z points up: the distributor is drawn below the bed (screen y grows downwards)
    assert d["fixed_y"] > d["mobile_y"] + 5 * d["diam"], d
