"""Run one (u_inf, St) point of a fluidized bed to files — crash-safe and resumable.

This is the unit of work of the CLI's ``run`` and of sweeps: it builds the scene, runs
:class:`~ase_fluidbed.EffectiveStokesDynamics`, writes an H5MD trajectory (readable by
``MDAnalysis.Universe``) every ``sample_interval``, and an atomic checkpoint every
``checkpoint_interval`` (reduced time, ``a/U0``).  SIGINT/SIGTERM flush the trajectory,
write a checkpoint and raise :class:`RunInterrupted`; rerunning with ``resume=True``
continues from the last checkpoint, bitwise identical to an uninterrupted run.  After
SIGKILL the trajectory still opens (frames up to its last flush) and the last checkpoint
still resumes; frames written after that checkpoint are dropped on resume.  A non-finite
state stops the run with the step and spheres involved and leaves
``nan_checkpoint.npz`` (the last finite state) to inspect; it is never written into
the trajectory.
"""
from __future__ import annotations

import json
import math
import signal
import time as _time
from pathlib import Path

import numpy as np

from .aliases import KNOB_ALIASES, normalize_settings, rename_aliases

CALC_KNOBS = ("ewald_tol", "xi", "lubrication", "lub_cutoff", "min_gap", "max_input_overlap",
              "planar", "far_field", "table_spacing", "far_field_refresh", "linear_solver",
              "solve_rtol", "far_field_precision", "pair_skin", "gravity")
# settings that name a run but do not change its numbers: not compared on resume
_LABELS = ("total_time", "version", "preset")


class RunInterrupted(RuntimeError):
    """A run stopped by SIGINT/SIGTERM after writing its checkpoint."""

    def __init__(self, signum, checkpoint):
        super().__init__(f"run interrupted by signal {signum}; checkpoint {checkpoint}")
        self.signum = signum
        self.checkpoint = checkpoint


class _SignalFlag:
    """Turn SIGINT/SIGTERM into a flag checked between steps (only in the main thread)."""

    def __init__(self):
        self.signum = None
        self._old = {}

    def __enter__(self):
        import threading

        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._old[s] = signal.signal(s, self._handler)
        return self

    def _handler(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        for s, h in self._old.items():
            signal.signal(s, h)


def _check_bed(atoms, gravity):
    """A fluidized-bed point needs the periodic (Ewald) cell and a supporting distributor."""
    from .spheres import fixed_mask

    if not np.asarray(atoms.pbc, bool).all():
        raise ValueError("a fluidized-bed point needs a periodic cell (pbc all True): the "
                         "distributor and the flow span the periodic cell of the Ewald far field")
    if gravity != 0.0 and not fixed_mask(atoms).any():
        raise ValueError("no fixed sphere supports the bed: under gravity the spheres would "
                         "sediment forever; add a distributor (fixed spheres)")


def point_settings(flow, stokes, *, seed, total_time, dt, sample_interval, scene, knobs,
                   integrator="frozen", preset=None):
    """The JSON-able settings that define a run (stored in every output, checked on resume).

    ``knobs`` are the resolved calculator knobs (every one a preset sets, so a record
    stays valid when a preset's values change); ``preset`` names where they came from.
    Old knob names (``tol``, ``cg_tol``, ``overlap_tol``) are recorded under their new
    ones (:data:`ase_fluidbed.aliases.KNOB_ALIASES`).
    """
    from . import __version__

    out = dict(flow=float(flow), stokes=float(stokes), seed=int(seed), total_time=float(total_time),
               dt=float(dt), sample_interval=float(sample_interval), scene=str(scene),
               knobs={k: v for k, v in sorted(rename_aliases(knobs, KNOB_ALIASES,
                                                             "point_settings").items())},
               version=__version__)
    if integrator != "frozen":  # runs of the first-order scheme keep their old settings
        out["integrator"] = str(integrator)
    if preset is not None:
        out["preset"] = str(preset)
    return out


def simulate_point(flow, stokes, *, seed=0, total_time=100.0, dt=None, sample_interval=0.5,
                   out_dir, scene="paper_bed", checkpoint_interval=10.0, resume=True,
                   progress=False, atoms=None, preset="fast", integrator=None, **knobs):
    """Simulate one point and write ``out_dir/trajectory.h5md`` (H5MD) and a checkpoint.

    Parameters
    ----------
    flow : float
        ``u_inf`` [U0].
    stokes : float
        ``St`` [a/U0].
    seed : int
        Scene seed.
    total_time : float
        Simulated time [a/U0].
    dt : float, optional
        Time step [a/U0] at every St; default: the preset's at ``stokes``
        (:meth:`~ase_fluidbed.presets.Preset.timestep_at`).
    sample_interval : float
        Time between trajectory frames [a/U0] (rounded to a whole number of steps).
    out_dir : path-like
        Output folder.
    scene : str
        Scene name (:func:`ase_fluidbed.scenes.get_scene`), ignored if ``atoms`` is given.
    checkpoint_interval : float
        Time between checkpoints [a/U0].
    resume : bool
        Continue from ``out_dir/checkpoint.npz`` if it exists (with the same settings).
    progress : bool
        Show a progress bar.
    atoms : ase.Atoms, optional
        Starting configuration instead of the named scene.
    preset : str
        Numerics preset (:mod:`ase_fluidbed.presets`; default ``"fast"``); ``knobs``,
        ``dt`` and ``integrator`` override its values.
    integrator : "frozen" | "linear", optional
        Time integrator (:class:`~ase_fluidbed.EffectiveStokesDynamics`); default: the
        preset's.
    **knobs
        Calculator knobs (:class:`~ase_fluidbed.StokesianCalculator`: ``ewald_tol``,
        ``solve_rtol``, ``max_input_overlap``, ...; the old names ``tol``, ``cg_tol``,
        ``overlap_tol`` are accepted aliases, recorded under the new ones).  A
        checkpoint written with the old names resumes.

    Returns
    -------
    dict
        ``trajectory``, ``checkpoint``, ``steps``, ``seconds`` (wall time of this call),
        ``seconds_per_step``, ``time``, ``settings``, ``resumed_from`` (time or None),
        and of this call's steps ``collisions``, ``capped_steps`` (the collision step hit
        its event cap) and ``projected_steps`` (its overlap projection acted): the last
        two should be 0, the report names the runs where they are not.
    """
    from .calculator import StokesianCalculator
    from .dynamics import EffectiveStokesDynamics
    from .io.checkpoint import read_checkpoint, restore_checkpoint, write_checkpoint
    from .io.h5md import H5MDWriter, _inspect, _open_for_read, truncate_h5md
    from .scenes import get_scene

    from .presets import CALCULATOR_KNOBS, resolve_preset

    knobs = rename_aliases(knobs, KNOB_ALIASES, "simulate_point")
    unknown = set(knobs) - set(CALC_KNOBS)
    if unknown:
        raise ValueError(f"unknown knob(s) {sorted(unknown)}; known: {list(CALC_KNOBS)}")
    resolved = resolve_preset(preset, timestep=dt, integrator=integrator,
                              **{k: knobs.pop(k) for k in CALCULATOR_KNOBS if k in knobs})
    knobs.update(resolved.calculator_knobs())
    fixed_step = dt is not None
    dt, integrator = resolved.timestep_at(stokes), resolved.integrator
    for name, value in (("total_time", total_time), ("dt", dt), ("sample_interval", sample_interval),
                        ("checkpoint_interval", checkpoint_interval)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive time [a/U0], got {value!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    traj_path = out / "trajectory.h5md"
    ckpt_path = out / "checkpoint.npz"
    settings = point_settings(flow, stokes, seed=seed, total_time=total_time, dt=dt,
                              sample_interval=sample_interval,
                              scene=scene if atoms is None else "custom", knobs=knobs,
                              integrator=integrator, preset=resolved.name)
    if atoms is None:
        atoms = get_scene(scene, seed=seed, progress=progress)
    # the calculator records the preset's St rule of the step unless a step was given
    atoms.calc = StokesianCalculator(flow=flow, preset=resolved.name,
                                     **({"timestep": dt} if fixed_step else {}),
                                     integrator=integrator, **knobs)
    dyn = EffectiveStokesDynamics(atoms, timestep=dt, stokes=stokes, integrator=integrator)
    sample_every = max(1, int(round(sample_interval / dt)))
    ckpt_every = max(sample_every, sample_every * int(round(checkpoint_interval / (sample_every * dt))))
    n_total = int(round(total_time / dt))

    resumed_from = None
    mode = "w"
    if resume and ckpt_path.exists() and traj_path.exists():
        ck = read_checkpoint(ckpt_path)
        # checkpoints written before the knobs were renamed hold tol, cg_tol: compare
        # under today's names
        if {k: v for k, v in normalize_settings(ck["settings"]).items() if k not in _LABELS} \
                != {k: v for k, v in settings.items() if k not in _LABELS}:
            raise ValueError(f"{ckpt_path} was written with other settings "
                             f"({ck['settings']}); use another out_dir or resume=False")
        restore_checkpoint(atoms, ck)
        dyn.nsteps = ck["nsteps"]
        dyn.set_integrator_state({k[len("integrator_"):]: v for k, v in ck["extra"].items()
                                  if k.startswith("integrator_")})
        atoms.calc.restore_solver_state({k[len("solver_"):]: v for k, v in ck["extra"].items()
                                         if k.startswith("solver_")})
        resumed_from = ck["time"]
        # frames flushed after the checkpoint would be written again: drop them
        keep = ck["nsteps"] // sample_every + 1
        with _open_for_read(traj_path) as f:
            lay = _inspect(f, traj_path)
        if lay.n_frames < keep:
            raise ValueError(f"{traj_path} holds {lay.n_frames} frames but the checkpoint "
                             f"needs {keep}: trajectory and checkpoint do not belong together")
        truncate_h5md(traj_path, keep)
        mode = "a"
    elif traj_path.exists():
        traj_path.unlink()

    # SIGINT/SIGTERM from here on are turned into a checkpointed stop between steps
    flag = _SignalFlag().__enter__()
    try:
        return _run(atoms, dyn, flag, mode, traj_path, ckpt_path, settings, sample_every,
                    ckpt_every, n_total, out, progress, flow, stokes, resumed_from,
                    knobs.get("gravity", -1.0))
    finally:
        flag.__exit__(None, None, None)


def _checkpoint(path, atoms, dyn, settings):
    """Write a checkpoint with what a resumed run needs to continue bitwise.

    Besides positions and velocities: the integrator's history (the last terminal
    velocities) and the solver's (where the far field and the pair list were built, the
    warm start of the last iterative solve), see
    :meth:`~ase_fluidbed.StokesianCalculator.solver_state`.
    """
    from .io.checkpoint import write_checkpoint

    extra = {f"integrator_{k}": v for k, v in dyn.integrator_state().items()}
    if hasattr(atoms.calc, "solver_state"):
        # the solver's state after the solve at these positions (the next step needs that
        # solve anyway; some ASE versions make it only then): what a resumed run repeats
        atoms.calc.get_property("terminal_velocities", atoms)
        extra.update({f"solver_{k}": v for k, v in atoms.calc.solver_state().items()})
    write_checkpoint(path, atoms, nsteps=dyn.nsteps, time=dyn.get_time(), settings=settings,
                     extra=extra)


def _run(atoms, dyn, flag, mode, traj_path, ckpt_path, settings, sample_every, ckpt_every,
         n_total, out, progress, flow, stokes, resumed_from, gravity):
    from .io.checkpoint import write_checkpoint
    from .io.h5md import H5MDWriter

    if mode == "w":
        # validate the start (positions, overlaps, cell, velocities: the first hydrodynamic
        # solve) before anything is written, so a rejected start leaves nothing to resume;
        # terminal velocities, not forces: every linear solver gives those
        atoms.calc.get_property("terminal_velocities", atoms)
    _check_bed(atoms, gravity)
    t_wall = _time.perf_counter()
    steps_done = 0
    writer = H5MDWriter(traj_path, atoms, mode=mode, flush_every=10, metadata=settings)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n_total, initial=dyn.nsteps, unit="step", mininterval=0.5,
                   desc=f"u={flow:g} St={stokes:g}")
    try:
        if mode == "w":
            writer.write(time=dyn.get_time(), step=dyn.nsteps)
            _checkpoint(ckpt_path, atoms, dyn, settings)
        while dyn.nsteps < n_total:
            try:
                dyn.run(1)
            except FloatingPointError as exc:
                writer.flush()
                nan_ck = write_checkpoint(out / "nan_checkpoint.npz", atoms, nsteps=dyn.nsteps,
                                          time=dyn.get_time(), settings=settings)
                raise FloatingPointError(f"{exc}; last finite state in {nan_ck}") from exc
            steps_done += 1
            if bar is not None:
                bar.update(1)
                if dyn.nsteps % sample_every == 0:
                    bar.set_postfix(t=f"{dyn.get_time():.1f}")
            if dyn.nsteps % sample_every == 0:
                writer.write(time=dyn.get_time(), step=dyn.nsteps)
            if dyn.nsteps % ckpt_every == 0 or dyn.nsteps == n_total:
                writer.flush()
                _checkpoint(ckpt_path, atoms, dyn, settings)
            if flag.signum is not None:
                # only resume points on a sampled step keep frames and checkpoint aligned
                if dyn.nsteps % sample_every:
                    continue
                writer.flush()
                _checkpoint(ckpt_path, atoms, dyn, settings)
                raise RunInterrupted(flag.signum, ckpt_path)
    finally:
        writer.close()
        if bar is not None:
            bar.close()
    seconds = _time.perf_counter() - t_wall
    result = dict(trajectory=str(traj_path), checkpoint=str(ckpt_path), steps=dyn.nsteps,
                  steps_this_call=steps_done, seconds=seconds,
                  seconds_per_step=seconds / steps_done if steps_done else math.nan,
                  time=dyn.get_time(), settings=settings, resumed_from=resumed_from,
                  collisions=dyn.total_collisions, capped_steps=dyn.capped_steps,
                  projected_steps=dyn.projected_steps)
    (out / "run.json").write_text(json.dumps(result, indent=2, default=float))
    return result
