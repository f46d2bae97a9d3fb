"""Checks shared by the reader and the analysis commands: values, parameters, paths.

- Input files (:func:`check_input_file`): a regular file, refused before it is opened
  otherwise (a FIFO would block, ``/dev/zero`` never ends; ``solver.core.limits``).
- History values (:func:`check_times`, :func:`check_particles`, :func:`check_run_attrs`,
  :class:`FrameBounds`, :func:`check_sizes`): :func:`flowstruct.open_history` calls
  them on every file, and ``flowstruct analyse``, ``pdf``, ``export-vtk`` and
  ``structures`` through it; :func:`check_dataset` repeats them for a Dataset from
  elsewhere (a reader's, :func:`flowstruct.from_arrays`'), as ``export_vtk`` does.
- Analysis parameters (:func:`check_analysis`): eps_A, smoothing passes, VGT method.
- Output paths (:func:`refuse_overwrite`, :func:`atomic_file`, :func:`save_figure`,
  :func:`safe_name`, :func:`contained`): no output over an input or another output, none
  over an existing file without ``overwrite``, every file written atomically, no name that
  leaves its folder (:mod:`solver.core.output_guard`).

Every history problem is a :class:`flowstruct.io.errors.HistoryFormatError` (a ValueError) that
names the file, the variable or attribute and what was expected.
"""

from __future__ import annotations

import contextlib
import os
import re
from pathlib import Path

import numpy as np

from solver.core import limits, schema
from solver.core.output_guard import atomic_output, check_outputs

from .errors import HistoryFormatError

#: The start of the ``source`` attribute of the solver's own histories
#: (``solver.core.history``): only those promise that particles stay inside the domain.
SOLVER_SOURCE = "flowstruct weakly compressible SPH solver"
#: Kernels the analysis knows (``solver.core.kernels.KERNEL_IDS``).
KERNELS = ("cubic_spline", "gaussian", "quintic_spline", "super_gaussian", "wendland_c2",
           "wendland_c4", "wendland_c6")
#: A smoothing length below this fraction of the domain's extent is refused as absurd.
MIN_H_FRACTION = 1e-12
#: Positions may lie this fraction of the domain's extent outside it (walls, inlet
#: nozzles); beyond that a coordinate is corrupt (one flipped exponent bit: 1e308).
DOMAIN_TOLERANCE = 0.5
#: Velocity, density and pressure beyond this magnitude are refused as corrupt.
MAX_MAGNITUDE = 1e30
#: Without a declared domain, positions may span at most this many smoothing lengths.
MAX_SPAN_IN_H = 1e12
#: Every kernel's support radius in smoothing lengths (solver.core.kernels): the edge of
#: the analysis' neighbour-grid cells.
SUPPORT_IN_H = 2.0
#: deflate's largest compression ratio: a compressed file holds at most this much data
#: per byte, which bounds what a header may claim.
DEFLATE_MAX_RATIO = 1032


def _error(message):

    return HistoryFormatError(message)


# -- the input file, before it is opened -----------------------------------------------------


def check_input_file(path, what="particle-history"):
    """FileNotFoundError if ``path`` is missing; a HistoryFormatError, before anything
    opens it, unless it is a regular file (a FIFO, a device, a folder, a socket are
    refused by ``os.stat``: :func:`solver.core.limits.regular_file`)."""
    return limits.regular_file(path, what, error=_error)


# -- sizes before anything is read ----------------------------------------------------------


def check_sizes(nc, path, eager):
    """Refuse empty dimensions, and sizes the file cannot hold, before any allocation.

    ``nc`` is the open ``netCDF4.Dataset`` (only its header is used). Each variable's
    nominal size (its dimensions times its item size) must fit in the file (times
    deflate's largest ratio if compressed); when everything is to be loaded
    (``eager``), so must their sum.
    """
    sizes = {name: len(dim) for name, dim in nc.dimensions.items()}
    empty = [f"{dim!r} (no {what})" for dim, what in
             ((schema.OBS_DIM, "frames"), (schema.TRAJECTORY_DIM, "particles"))
             if sizes.get(dim, 1) == 0]
    if empty:
        raise _error(f"{path}: empty dimension {' and '.join(empty)}; a history needs at "
                     "least one frame and one particle")
    file_bytes = os.path.getsize(path)
    compressed = any((v.filters() or {}).get("zlib") for v in nc.variables.values())
    budget = file_bytes * (DEFLATE_MAX_RATIO if compressed else 1)
    total = 0
    for name, var in nc.variables.items():
        itemsize = getattr(var.dtype, "itemsize", 8)  # str variables: a pointer each
        nominal = int(np.prod([sizes[d] for d in var.dimensions], dtype=np.float64)) * itemsize
        total += nominal
        if nominal > budget:
            dims = ", ".join(f"{d} = {sizes[d]}" for d in var.dimensions)
            raise _error(f"{path}: variable {name!r} ({dims}) claims {nominal:.3g} bytes but "
                         f"the file has {file_bytes} bytes (a corrupted or truncated header?)")
    if eager and total > budget:
        raise _error(f"{path}: the variables claim {total:.3g} bytes but the file has "
                     f"{file_bytes} bytes (a corrupted or truncated header?)")


# -- per-particle values, times, attributes --------------------------------------------------


def check_times(times, path):
    """Frame times: finite and strictly increasing (checked fully: one per frame)."""
    bad = np.flatnonzero(~np.isfinite(times))
    if bad.size:
        raise _error(f"{path}: variable 'time': frame {bad[0]} has no finite time "
                     f"({float(times[bad[0]])!r}); expected finite frame times")
    back = np.flatnonzero(np.diff(times) <= 0)
    if back.size:
        k = back[0]
        raise _error(f"{path}: variable 'time': frame {k + 1} (t = {float(times[k + 1])!r}) "
                     f"does not follow frame {k} (t = {float(times[k])!r}); expected strictly "
                     "increasing times")


def check_particles(ids, kind, mass, path):
    """Unique ids, known kind codes, finite masses: > 0, or >= 0 for tracers."""
    unique, counts = np.unique(ids, return_counts=True)
    if unique.size != ids.size:
        raise _error(f"{path}: variable 'trajectory': particle id(s) "
                     f"{unique[counts > 1][:10].tolist()} repeated; expected unique ids")
    unknown = np.setdiff1d(np.unique(kind), schema.KIND_VALUES)
    if unknown.size:
        raise _error(f"{path}: variable 'kind': unknown code(s) {unknown[:10].tolist()}; "
                     f"expected {list(schema.KIND_VALUES)} ({' '.join(schema.KIND_NAMES)})")
    # Tracers carry no mass (data_schema.md); every other particle has some.
    tracer = kind == schema.KIND_TRACER
    bad = ~np.isfinite(mass) | (mass < 0) | ((mass == 0) & ~tracer)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise _error(f"{path}: variable 'mass': particle {ids[k]} has mass {float(mass[k])!r}; "
                     "expected a finite mass > 0 (>= 0 for tracers)")
    check_movers(kind, path)


def check_movers(kind, path):
    """At least one fluid or tracer particle: a history of walls alone has nothing any
    analysis can use (a tracer-only one still has trajectories for the Lagrangian tools)."""
    kind = np.asarray(kind)
    if not np.isin(kind, (schema.KIND_FLUID, schema.KIND_TRACER)).any():
        found = sorted({schema.KIND_NAMES[k] for k in np.unique(kind) if k in
                        schema.KIND_VALUES})
        raise _error(f"{path}: variable 'kind': no fluid (0) or tracer (2) particle (only "
                     f"{', '.join(found) or 'none'}); expected particles that move: no "
                     "usable data for any analysis")

def _attr_number(attrs, name, path):
    value = np.asarray(attrs[name])
    if value.ndim != 0 or value.dtype.kind not in "iuf":
        raise _error(f"{path}: attribute {name!r} is {attrs[name]!r}; expected one number")
    return float(value)


def check_dimension(attrs, path):
    """The ``dimension`` attribute: one integer, 2 or 3."""
    value = np.asarray(attrs["dimension"])
    if value.ndim != 0 or value.dtype.kind not in "iuf" or float(value) not in (2.0, 3.0):
        raise _error(f"{path}: attribute 'dimension' is {attrs['dimension']!r}; "
                     "expected 2 or 3")
    return int(value)


def domain_of(attrs, dimension, path):
    """``(lower, upper)`` from ``domain_lower``/``domain_upper``, or None without them."""
    if "domain_lower" not in attrs or "domain_upper" not in attrs:
        return None
    corners = []
    for name in ("domain_lower", "domain_upper"):
        value = np.atleast_1d(np.asarray(attrs[name]))
        if value.shape != (dimension,) or value.dtype.kind not in "iuf" \
                or not np.all(np.isfinite(value)):
            raise _error(f"{path}: attribute {name!r} is {attrs[name]!r}; expected "
                         f"{dimension} finite numbers")
        corners.append(value.astype(np.float64))
    lower, upper = corners
    if not np.all(upper > lower):
        raise _error(f"{path}: attributes 'domain_lower' {lower.tolist()} and 'domain_upper' "
                     f"{upper.tolist()}: expected upper > lower on every axis")
    return lower, upper


def check_run_attrs(attrs, path, dimension):
    """``kernel`` known, ``smoothing_length`` finite, positive and not absurd against
    the domain (larger than its extent, or below ``MIN_H_FRACTION`` of it)."""
    for name in ("kernel", "smoothing_length"):
        if name not in attrs:
            raise _error(f"{path}: missing attribute {name!r} (see data_schema.md)")
    if str(attrs["kernel"]) not in KERNELS:
        raise _error(f"{path}: attribute 'kernel' is {attrs['kernel']!r}; expected one of "
                     f"{', '.join(KERNELS)}")
    h = _attr_number(attrs, "smoothing_length", path)
    if not (np.isfinite(h) and h > 0):
        raise _error(f"{path}: attribute 'smoothing_length' is {h!r}; expected a finite "
                     "length > 0 [m]")
    domain = domain_of(attrs, dimension, path)
    if domain is not None:
        extent = float(np.max(domain[1] - domain[0]))
        if not MIN_H_FRACTION * extent <= h <= extent:
            raise _error(f"{path}: attribute 'smoothing_length' is {h!r} m against a domain "
                         f"{extent!r} m wide; expected {MIN_H_FRACTION:g} x the domain's "
                         "extent <= h <= its extent")
        check_grid(domain[1] - domain[0], h, path, "the domain")
    check_periodic(attrs, path, dimension)
    return h


def grid_cells(extent, h):
    """Cells of the analysis' neighbour grid (edge ``SUPPORT_IN_H h``) over a box of
    ``extent`` per axis, as a float (no overflow): ``flowstruct.gradients.search.grid_bounds``."""
    per_axis = np.maximum(1.0, np.ceil(np.asarray(extent, dtype=np.float64) /
                                       (SUPPORT_IN_H * h)))
    return float(np.prod(per_axis))


def check_grid(extent, h, path, over, frame=None):
    """Refuse a smoothing length that would make the neighbour grid over ``extent`` (the
    domain, or a frame's particles) larger than ``solver.core.limits.MAX_GRID_CELLS``."""
    cells = grid_cells(extent, h)
    if not cells <= limits.MAX_GRID_CELLS:
        where = "" if frame is None else f", frame {frame}"
        extent_text = ", ".join(f"{e:.3g}" for e in np.asarray(extent, dtype=float))
        raise _error(f"{path}{where}: attribute 'smoothing_length' is {h!r} m against "
                     f"{over} [{extent_text}] m: the analysis' neighbour grid would have "
                     f"{cells:.3g} cells, over its bound {limits.MAX_GRID_CELLS:.0e} "
                     "(solver.core.limits.MAX_GRID_CELLS)")


def check_periodic(attrs, path, dimension):
    """The ``periodic`` attribute, as the analysis reads it
    (:func:`flowstruct.gradients.periodic.periodic_box`): one flag per axis, and a domain if any."""
    from ..gradients.periodic import periodic_box

    try:
        periodic_box(attrs, dimension)
    except (ValueError, TypeError) as error:
        raise _error(f"{path}: {error}") from None


def check_dataset(ds, source=None):
    """:func:`flowstruct.open_history`'s checks on any presented Dataset (a reader's,
    :func:`flowstruct.from_arrays`'): the attributes (:func:`check_run_attrs`), some
    fluid or tracer, and the values of the first and last frames (:class:`FrameBounds`:
    only those two are read from a lazy Dataset, as a lazy ``open_history`` does)."""
    source = source or ds.encoding.get("source") or "the Dataset"
    if "dimension" not in ds.attrs:
        raise _error(f"{source}: missing attribute 'dimension' (see data_schema.md)")
    dimension = check_dimension(ds.attrs, source)
    h = check_run_attrs(ds.attrs, source, dimension)
    for dim in (schema.TIME_DIM, schema.PARTICLE_DIM):
        if ds.sizes.get(dim, 0) == 0:
            raise _error(f"{source}: dimension {dim!r} is empty")
    if "kind" in ds:
        check_movers(ds["kind"].values, source)
    if "position" not in ds or schema.TIME_DIM not in ds["position"].dims:
        return
    bounds = FrameBounds(source, h, None, domain_of(ds.attrs, dimension, source))
    n_time = ds.sizes[schema.TIME_DIM]
    for k in sorted({0, n_time - 1}):
        frame = ds.isel({schema.TIME_DIM: slice(k, k + 1)})
        bounds.check_positions(frame["position"].transpose(
            schema.TIME_DIM, schema.PARTICLE_DIM, schema.SPACE_DIM).values, k)
        if "density" in frame:
            bounds.check("density", frame["density"].values, k)


# -- per-frame values -----------------------------------------------------------------------


class FrameBounds:
    """What a frame's values must satisfy: each position component inside the domain
    (solver histories) or spanning at most ``MAX_SPAN_IN_H`` smoothing lengths; a
    density > 0 where given (the volume m / rho of eq. 27); and, over a frame's whole
    positions (:meth:`check_positions`), some particle, not all at one point, and a
    neighbour grid within ``MAX_GRID_CELLS``. ``grid_domain``: the declared domain of any
    history (the grid covers it), where ``domain`` is the solver's promise."""

    def __init__(self, path, h, domain, grid_domain=None):
        self.path, self.h, self.domain = path, h, domain
        self.grid_domain = domain if grid_domain is None else grid_domain

    def check(self, name, values, first_frame):
        """Raise if ``values`` of variable ``name`` (frames from ``first_frame``) are bad."""
        values = np.asarray(values)
        finite = np.isfinite(values)
        if np.isinf(values).any():
            self._refuse(name, values, np.isinf(values), first_frame, "NaN or finite values")
        if name in schema.COMPONENTS:
            self._check_position(name, values, finite, first_frame)
        elif name == "density" and np.any(values[finite] <= 0):
            self._refuse(name, values, finite & (np.where(finite, values, 1.0) <= 0),
                         first_frame, "a density > 0 (NaN where a particle does not exist)")
        elif np.any(np.abs(values[finite]) > MAX_MAGNITUDE):
            bad = finite & (np.abs(np.where(finite, values, 0)) > MAX_MAGNITUDE)
            self._refuse(name, values, bad, first_frame, f"magnitudes <= {MAX_MAGNITUDE:g}")

    def _check_position(self, name, values, finite, first_frame):
        axis = schema.COMPONENTS.index(name)
        if self.domain is not None:
            lower, upper = self.domain[0][axis], self.domain[1][axis]
            slack = DOMAIN_TOLERANCE * float(np.max(self.domain[1] - self.domain[0]))
            inside = (values >= lower - slack) & (values <= upper + slack)
            if not np.all(inside | ~finite):
                self._refuse(name, values, finite & ~inside, first_frame,
                             f"inside the domain [{lower:g}, {upper:g}] (+- {slack:g} m)")
        elif finite.any():
            span = float(np.max(values[finite])) - float(np.min(values[finite]))
            if not span <= MAX_SPAN_IN_H * self.h:
                self._refuse(name, values, finite, first_frame,
                             f"a span of at most {MAX_SPAN_IN_H:g} smoothing lengths, "
                             f"found {span:.3g} m")

    def check_positions(self, position, first_frame):
        """Raise unless every frame of ``position`` (frames, particles, space) has a
        particle with a finite position, does not hold them all (two or more) at one
        point, and spans a neighbour grid within ``MAX_GRID_CELLS``."""
        position = np.asarray(position)
        # A particle absent from a frame is NaN in every component (data_schema.md, *Fill
        # conventions*): fmin/fmax skip NaN, and x tells which particles exist.
        # One component at a time: numpy reduces a strided (frames, particles) view over
        # particles 5x faster than the (frames, particles, space) array over its middle axis.
        lowers, uppers = (np.stack([f.reduce(position[..., c], axis=1)
                                    for c in range(position.shape[-1])], axis=-1)
                          .astype(np.float64) for f in (np.fmin, np.fmax))
        present = np.isfinite(position[..., 0]).sum(axis=1)
        for k, (lower, upper, count) in enumerate(zip(lowers, uppers, present)):
            where = f"{self.path}: variable 'position', frame {first_frame + k}"
            if count == 0 or not np.all(np.isfinite(lower)):
                raise _error(f"{where}: no particle has a finite position; expected at "
                             "least one particle in every frame")
            if count > 1 and np.all(upper == lower):
                raise _error(f"{where}: all {count} particles at one point "
                             f"{lower.tolist()}; expected particles spread in space")
            if self.grid_domain is not None:
                lower = np.minimum(lower, self.grid_domain[0])
                upper = np.maximum(upper, self.grid_domain[1])
            check_grid(upper - lower, self.h, self.path, "the particles' extent",
                       first_frame + k)

    def _refuse(self, name, values, bad, first_frame, expected):
        values, bad = np.atleast_2d(values), np.atleast_2d(bad)  # (frames, particles)
        row, col = np.argwhere(bad)[0]
        raise _error(f"{self.path}: variable {name!r}, frame {first_frame + int(row)}: value "
                     f"{float(values[row, col])!r}; expected {expected}")


# -- analysis parameters --------------------------------------------------------------------


def check_analysis(eps_A=(), iterations=1, method="corrected", names=("eps_A", "iterations")):
    """eps_A finite and >= 0 (no repeats, at most ``MAX_EPS_VALUES``), ``iterations`` an
    integer from 0 to ``MAX_ITERATIONS`` (solver.core.limits), a known method. ``names``:
    how the errors call the two (the options, ``--eps-A`` and ``--iterations``, on a
    command line)."""
    eps = tuple(float(e) for e in np.atleast_1d(np.asarray(eps_A, dtype=float)))
    check_eps_count(len(eps), names[0])
    for e in eps:
        if not (np.isfinite(e) and e >= 0):
            raise ValueError(f"eps_A must be finite and >= 0, got {e}")
    if len(set(eps)) != len(eps):
        raise ValueError(f"eps_A has repeated values: {eps}")
    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 0:
        raise ValueError(f"iterations must be an integer >= 0 (0: no smoothing), "
                         f"got {iterations!r}")
    check_iterations(int(iterations), names[1])
    if method not in ("corrected", "sph"):
        raise ValueError(f"method must be 'corrected' or 'sph', got {method!r}")
    return eps


def check_eps_count(count, name="eps_A"):
    """At most ``solver.core.limits.MAX_EPS_VALUES`` smoothing coefficients (each one is a
    whole chain per frame)."""
    if count > limits.MAX_EPS_VALUES:
        raise ValueError(f"{name}: {count} values, over the bound of "
                         f"{limits.MAX_EPS_VALUES} (solver.core.limits.MAX_EPS_VALUES)")


def check_iterations(iterations, name="iterations"):
    """Smoothing passes (eq. 28) within ``solver.core.limits.MAX_ITERATIONS``."""
    return limits.check_count(name, iterations, limits.MAX_ITERATIONS)


def check_bins(bins, name="bins"):
    """Q-R histogram bins (one count for both axes, a pair of counts or of edge arrays)
    within ``solver.core.limits.MAX_BINS`` per axis (edges: at most MAX_BINS + 1)."""
    axes = (bins, bins) if isinstance(bins, (int, np.integer)) else tuple(bins)
    for part in axes:
        if isinstance(part, (bool, int, np.integer)):
            limits.check_count(name, part, limits.MAX_BINS, 1)
        elif np.size(part) > limits.MAX_BINS + 1:
            raise ValueError(f"{name}: {np.size(part)} edges, over the bound of "
                             f"{limits.MAX_BINS + 1} (solver.core.limits.MAX_BINS bins)")


def no_usable_data(source):
    """The error for a history without one fluid particle with a valid VGT."""
    return _error(f"{source}: no usable data: no fluid particle has a valid velocity "
                  "gradient in any frame (no fluid, or too few neighbours)")


# -- output paths ---------------------------------------------------------------------------
# One implementation for every command: solver.core.output_guard (module docstring there).


def refuse_overwrite(outputs, inputs, *, overwrite=True):
    """Refuse outputs that are, or resolve to, one of the inputs or one another (aliases,
    symlinks, hard links: :class:`~solver.core.output_guard.OutputAliasError`, a
    ValueError), that a live run is writing, or (without ``overwrite``) that exist.

    :func:`solver.core.output_guard.check_outputs`; returns the outputs as Paths.
    """
    return check_outputs(outputs, inputs, overwrite=overwrite)


_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]+")


def safe_name(name, default="frame"):
    """``name`` as one plain file name: no separators, no ``..``, no leading dot."""
    cleaned = _UNSAFE.sub("_", str(name)).replace("..", "_").lstrip(".")
    return cleaned or default


def contained(folder, name):
    """``folder / name``, refused (ValueError) unless it lies inside ``folder``."""
    folder = Path(folder).resolve()
    target = (folder / name).resolve()
    if target.parent != folder:
        raise ValueError(f"{name!r}: output name leaves the folder {folder}")
    return target


@contextlib.contextmanager
def atomic_file(path, mode="wb", *, overwrite=True):
    """Write ``path`` through a temporary file beside it, renamed into place only when the
    writing finished: an interrupted or failed write leaves no partial file, and an
    existing ``path`` stays whole until then (:func:`solver.core.output_guard.atomic_output`:
    the folder is created, a full disk is a DiskFullError naming the device and file)."""
    with atomic_output(path, overwrite=overwrite) as temporary, open(temporary, mode) as f:
        yield f


def save_figure(fig, path, *, overwrite=True, **savefig_kwargs):
    """``fig.savefig`` to ``path`` atomically (:func:`atomic_file`'s guarantees); the
    format from ``path``'s suffix. Returns ``path``."""
    fmt = savefig_kwargs.pop("format", None) or Path(path).suffix.lstrip(".") or None
    with atomic_output(path, overwrite=overwrite) as temporary:
        fig.savefig(temporary, format=fmt, **savefig_kwargs)
    return path
