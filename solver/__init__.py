"""A compact weakly compressible SPH solver that writes CF-compliant particle histories.

Public API::

    import solver
    scene = solver.load_scene("dam_break_2d", spacing=0.05, end_time=0.2)
    summary = solver.run(scene, out="dam_break_2d.nc")

Scenes are TOML files (``python -m solver scenes`` lists the bundled ones); the physics is
docs/method.md §1 (density summation, Tait EOS, artificial and laminar viscosity, XSPH,
predictor-corrector); the history format is ``data_schema.md``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("flowstruct")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.1.0+unknown"

# The public names load on first use (PEP 562), so that importing a light submodule such
# as ``solver.core.schema`` (flowstruct's reader does) does not import the whole solver.
_LAZY = {
    "load_scene": "scene", "list_scenes": "scene", "Scene": "scene", "SceneError": "scene",
    "scene_from_toml": "scene", "parse_override": "scene", "inlet_close_time": "inlet",
    "run": "runner", "RunSummary": "runner", "SimulationError": "integrator",
    "main": "cli", "exit_process": "cli",
    # The output guard of every command (solver.core.output_guard; flowstruct imports it
    # from there).
    "check_outputs": "core.output_guard", "atomic_output": "core.output_guard",
    "OutputBusyError": "core.output_guard", "OutputExistsError": "core.output_guard",
    "DiskFullError": "core.output_guard",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'solver' has no attribute {name!r}")


__all__ = [
    "DiskFullError",
    "OutputBusyError",
    "OutputExistsError",
    "RunSummary",
    "Scene",
    "SceneError",
    "SimulationError",
    "__version__",
    "atomic_output",
    "check_outputs",
    "exit_process",
    "inlet_close_time",
    "list_scenes",
    "load_scene",
    "main",
    "parse_override",
    "run",
    "scene_from_toml",
]
