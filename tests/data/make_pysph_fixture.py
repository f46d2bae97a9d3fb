"""Regenerate the PySPH fixtures in tests/data/pysph_* by running PySPH itself.

Run with a Python that has PySPH 1.0b2 (not the project's venv), from the project root:

    bash benchmarks/baselines/pysph_setup.sh            # once: .baselines/pysph-venv
    .baselines/pysph-venv/bin/python tests/data/make_pysph_fixture.py

It runs, very coarse and short, PySPH's own dam-break examples through
``pysph.solver.application.Application`` (so the files are exactly what ``pysph.solver``
writes, ``<name>_NNNNN.hdf5`` or ``.npz`` one per output time, with the ``.info`` and
``.log`` files beside them):

* ``pysph_dam_break_2d/``: ``pysph.examples.dam_break_2d`` (WCSPH, WendlandQuintic,
  arrays ``fluid`` and ``boundary``) at dx = 0.1 m, HDF5, outputs at t = 0, 0.1, 0.2 s.
  The example as shipped keeps h = 1.3 * 0.03 m and m = 0.03**2 rho0 whatever ``--dx``
  is, and lets h vary (``update_h=True``); the subclass below uses h = 1.3 dx,
  m = dx**2 rho0 and a fixed h, as the example does at its default dx.
* ``pysph_dam_break_2d_npz/``: the same run written as ``.npz`` (PySPH writes npz when
  h5py is unavailable; here ``pysph.solver.output.has_h5py`` is patched to say so).
* ``pysph_dam_break_3d/``: ``pysph.examples.dam_break_3d`` (SPHERIC test 2: arrays
  ``fluid``, ``boundary`` and ``obstacle``; WendlandQuintic, h = 1.3 dx) at dx = 0.1 m,
  gzip-compressed HDF5 (``--compress-output``), outputs at t = 0, 0.15, 0.3 s.
* ``pysph_taylor_green/`` (``tg``): ``pysph.examples.taylor_green`` (periodic in x and y on
  [0, 1]^2, TVF scheme) with ``--kernel QuinticSpline`` (support 3h), nx = 20, h = dx, to
  t = 0.1 s, gzip HDF5, every 44 steps (t = 0, 0.05, 0.1 s). PySPH writes its periodic box
  into no file (solver_data holds t, dt, count); ``open_pysph(domain=...)`` is given it.
* ``pysph_dam_break_2d_c4/`` (``c4``): the ``2d`` run with ``--kernel WendlandQuinticC4``
  (PySPH's option replaces the configured kernel), gzip HDF5.
* ``pysph_kernels.json`` (``kernels``): every kernel PySPH ships for 2D and 3D, as PySPH
  evaluates it: W, dW/dq and the gradient at many q, h = 1 and 0.25, with its
  radius_scale and ``fac`` (tests/solver_tests/test_kernels.py compares ours to 1e-12).

The line of the ``.log`` that names the host and its address is dropped, and absolute paths
become relative to the project root.
"""

import glob
import json
import os
import shutil
import sys
import tempfile

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def _run(app_class, name, args):
    """Run a PySPH application in a fresh directory; return that directory."""
    work = tempfile.mkdtemp(prefix=f"pysph_{name}_")
    app = app_class(fname=name)
    app.run(["-d", work, "-q", "--pfreq", "1000000"] + args)
    return work


def _keep(work, name, target):
    """Copy the output files, .info and .log of a run into tests/data/<target>."""
    dest = os.path.join(HERE, target)
    shutil.rmtree(dest, ignore_errors=True)
    os.makedirs(dest)
    outputs = sorted(glob.glob(os.path.join(work, f"{name}_[0-9]*.*")))
    for path in outputs:
        shutil.copy(path, dest)
    with open(os.path.join(work, f"{name}.info")) as f:
        info = json.load(f)
    info["output_dir"] = "."  # not the temporary directory
    with open(os.path.join(dest, f"{name}.info"), "w") as f:
        json.dump(info, f)
    with open(os.path.join(work, f"{name}.log")) as src, \
            open(os.path.join(dest, f"{name}.log"), "w") as out:
        for line in src:
            if "Running on" not in line:
                # No absolute path of the machine that made them.
                out.write(line.replace(work, ".").replace(os.getcwd() + os.sep, ""))
    print(target, [os.path.basename(p) for p in outputs])


def dam_break_2d(npz=False, kernel=None):
    from pysph.base.kernels import WendlandQuintic
    from pysph.base.utils import get_particle_array
    from pysph.examples import dam_break_2d as db
    from pysph.sph.integrator import PECIntegrator
    from pysph.tools.geometry import get_2d_block, get_2d_tank

    class CoarseDamBreak2D(db.DamBreak2D):
        def configure_scheme(self):
            dt = 0.125 * self.h / self.co
            self.scheme.configure(h0=self.h, hdx=self.hdx, update_h=False)
            self.scheme.configure_solver(
                integrator_cls=PECIntegrator, kernel=WendlandQuintic(dim=2),
                adaptive_timestep=True, n_damp=50, fixed_h=True, dt=dt, tf=0.2,
                output_at_times=[0.1, 0.2])

        def create_particles(self):
            xt, yt = get_2d_tank(dx=self.dx, length=db.container_width,
                                 height=db.container_height, base_center=[2, 0],
                                 num_layers=4)
            xf, yf = get_2d_block(dx=self.dx, length=db.fluid_column_width,
                                  height=db.fluid_column_height, center=[0.5, 1])
            xf += self.dx
            yf += self.dx
            m = self.dx**2 * db.ro
            fluid = get_particle_array(name="fluid", x=xf, y=yf, h=self.h, m=m, rho=db.ro)
            boundary = get_particle_array(name="boundary", x=xt, y=yt, h=self.h, m=m,
                                          rho=db.ro)
            self.scheme.setup_properties([fluid, boundary])
            return [fluid, boundary]

        def post_process(self, info_fname):
            pass

    if npz:
        from pysph.solver import output

        output.has_h5py = lambda: False
    if kernel is not None:  # PySPH's --kernel replaces the configured kernel
        work = _run(CoarseDamBreak2D, "dam_break_2d",
                    ["--dx", "0.1", "--kernel", kernel, "--compress-output"])
        _keep(work, "dam_break_2d", "pysph_dam_break_2d_c4")
        return
    work = _run(CoarseDamBreak2D, "dam_break_2d", ["--dx", "0.1"])
    _keep(work, "dam_break_2d", "pysph_dam_break_2d_npz" if npz else "pysph_dam_break_2d")
    if npz:
        from pysph import has_h5py
        from pysph.solver import output

        output.has_h5py = has_h5py


def dam_break_3d():
    from pysph.examples import dam_break_3d as db

    class ShortDamBreak3D(db.DamBreak3D):
        def configure_scheme(self):
            from pysph.base.kernels import WendlandQuintic
            from pysph.sph.integrator import EPECIntegrator

            h0 = self.dx * self.hdx
            self.scheme.configure(h0=h0, hdx=self.hdx)
            self.scheme.configure_solver(
                kernel=WendlandQuintic(dim=3), integrator_cls=EPECIntegrator, tf=0.3,
                dt=0.25 * h0 / (1.1 * self.co), adaptive_timestep=True, n_damp=50,
                output_at_times=[0.15, 0.3])

        def post_process(self, info_fname):
            pass

    work = _run(ShortDamBreak3D, "dam_break_3d", ["--dx", "0.1", "--compress-output"])
    _keep(work, "dam_break_3d", "pysph_dam_break_3d")


def taylor_green():
    """PySPH's periodic 2D Taylor-Green vortex (its default TVF scheme) with QuinticSpline,
    nx = 20 (400 particles, h = dx = 0.05 m), to t = 0.1 s, gzip HDF5, every 44 steps."""
    from pysph.examples import taylor_green as tg

    class TaylorGreen(tg.TaylorGreen):
        def post_process(self, info_fname):
            pass

    work = _run(TaylorGreen, "taylor_green",
                ["--nx", "20", "--kernel", "QuinticSpline", "--tf", "0.1", "--pfreq", "44",
                 "--compress-output"])
    _keep(work, "taylor_green", "pysph_taylor_green")


#: Every kernel PySPH 1.0b2 ships for 2D and 3D (pysph.base.kernels), the table's keys.
PYSPH_KERNEL_CLASSES = ("CubicSpline", "WendlandQuintic", "WendlandQuinticC4",
                        "WendlandQuinticC6", "QuinticSpline", "Gaussian", "SuperGaussian")

#: The smoothing lengths of the table: 1, and 0.25 (a power of two, so q = r/h and PySPH's
#: r * (1/h) are the same number and a kernel cut at q = 3 is cut at the same points).
TABLE_H = (1.0, 0.25)


def _kernel_rows(k, q, h):
    """PySPH's W, dW/dq (``dwdq``) and gradient vector (``gradient`` at ``x_ij = r e``)."""
    e = np.array([0.48, 0.6, 0.64]) if k.dim == 3 else np.array([0.6, 0.8, 0.0])
    rows = {"W": [], "dWdq": [], "grad": []}
    for r in q * h:
        xij = [float(c) for c in r * e]
        grad = [0.0, 0.0, 0.0]
        k.gradient(xij, float(r), h, grad)
        rows["W"].append(k.kernel(xij, float(r), h))
        rows["dWdq"].append(k.dwdq(float(r), h))
        rows["grad"].append([float(g) for g in grad])
    return rows, e.tolist()


def kernel_table():
    """pysph_kernels.json: every kernel's W, dW/dq and gradient at q = 0, 0.02, ..., 3.3
    (past every support: 2 h, or 3 h for QuinticSpline, Gaussian, SuperGaussian), 2D and
    3D, h = 1 and 0.25, with PySPH's radius_scale and normalisation ``fac``."""
    from pysph.base import kernels

    q = np.round(np.arange(166) * 0.02, 12)
    table = {"pysph": __import__("pysph").__version__, "q": q.tolist(), "h": list(TABLE_H),
             "kernels": {}}
    for name in PYSPH_KERNEL_CLASSES:
        for dim in (2, 3):
            k = getattr(kernels, name)(dim=dim)
            entry = {"radius_scale": k.radius_scale, "fac": k.fac}
            for h in TABLE_H:
                entry[f"h={h:g}"], entry["direction"] = _kernel_rows(k, q, h)
            table["kernels"][f"{name}_{dim}d"] = entry
    with open(os.path.join(HERE, "pysph_kernels.json"), "w") as out:
        json.dump(table, out, separators=(",", ":"))


if __name__ == "__main__":
    which = sys.argv[1:] or ["2d", "npz", "3d", "kernels", "tg", "c4"]
    if "2d" in which:
        dam_break_2d()
    if "c4" in which:
        dam_break_2d(kernel="WendlandQuinticC4")
    if "tg" in which:
        taylor_green()
    if "npz" in which:
        dam_break_2d(npz=True)
    if "3d" in which:
        dam_break_3d()
    if "kernels" in which:
        kernel_table()
