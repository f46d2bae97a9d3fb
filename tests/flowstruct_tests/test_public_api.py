"""The public API, pinned: ``flowstruct.__all__``, the ``ds.flowstruct`` accessor's
methods, the figure functions of ``flowstruct.plot``, the derived fields of
``export-vtk`` and the CLI's commands, as they were before the package was grouped into
subpackages (issue 28). Adding a name means adding it here; losing one fails."""

import inspect

import flowstruct
import flowstruct.plot
from flowstruct.cli import build_parser
from flowstruct.export.vtk import DERIVED_FIELDS

ALL = ['HistoryFormatError', 'IncompleteOutputError', 'advect', 'analyse_sweep', 'classify_flow',
       'classify_topology', 'delta_zero_curve', 'double_gyre', 'export_vtk', 'from_arrays',
       'ftle_field', 'ftle_from_flow_map', 'group_invariants', 'group_vgt', 'invariants',
       'label_structures', 'lambda2', 'lavd', 'lavd_eddies', 'linear_flow', 'make_pairs',
       'normalise_vgt', 'okubo_weiss', 'open_dualsphysics', 'open_history', 'open_pysph',
       'open_vtk_xml', 'pair_ftle', 'pair_separation', 'pick_core', 'q_criterion',
       'qr_moments', 'qr_pdf', 'reduce_histories', 'relative_dispersion', 'run_sweep',
       'smooth_vgt', 'structure_properties', 'swirling_strength', 'track_structures',
       'trapping_region', 'variance_trend', 'velocity_gradient', 'velocity_gradient_at',
       'vorticity', 'write_history', 'write_structures', 'write_xdmf']

ACCESSOR = ['classify_flow', 'classify_topology', 'export_vtk', 'ftle_field',
            'group_invariants', 'invariants', 'label_structures', 'lambda2', 'lavd',
            'make_pairs', 'okubo_weiss', 'pair_ftle', 'pick_core', 'q_criterion', 'qr_moments',
            'qr_pdf', 'relative_dispersion', 'smooth_vgt', 'structure_properties',
            'swirling_strength', 'track_structures', 'trapping_region', 'velocity_gradient',
            'velocity_gradient_at', 'vorticity']

PLOT = ['CLASS_COLOURS', 'decade_colorbar', 'delta_zero_curve', 'fitted_limits',
        'plot_flow_classes', 'plot_pdf_grid', 'plot_qr_pdf', 'plot_structure_tracks',
        'plot_variance', 'view_plane']

#: The package's modules that were attributes of ``flowstruct`` by name.
MODULE_ATTRIBUTES = ['accessor', 'analytic_flows', 'ftle', 'lagrangian', 'plot_lagrangian']


def test_all_is_unchanged_and_every_name_resolves():
    assert sorted(flowstruct.__all__) == ALL
    assert len(flowstruct.__all__) == len(set(flowstruct.__all__))
    for name in ALL:
        obj = getattr(flowstruct, name)
        assert callable(obj), name


def test_accessor_methods_are_unchanged():
    import xarray as xr

    ds = xr.Dataset()
    methods = sorted(n for n in dir(ds.flowstruct) if not n.startswith("_"))
    assert methods == ACCESSOR


def test_accessor_methods_call_the_public_function_of_their_name():
    """Each method's docstring names the function it calls, and that function is public."""
    import xarray as xr

    for name in ACCESSOR:
        doc = inspect.getdoc(getattr(xr.Dataset().flowstruct, name))
        assert f"flowstruct.{name}" in doc, name
        assert name in flowstruct.__all__


def test_plot_keeps_its_names():
    for name in PLOT:
        assert hasattr(flowstruct.plot, name), name
    assert callable(flowstruct.plot_lagrangian.plot_dispersion)


def test_module_attributes_are_kept():
    for name in MODULE_ATTRIBUTES:
        assert inspect.ismodule(getattr(flowstruct, name)), name
    assert flowstruct.ftle.ftle_field is flowstruct.ftle_field


def test_export_vtk_fields_are_unchanged():
    assert sorted(DERIVED_FIELDS) == sorted(["P", "Q", "R", "Delta", "class", "vorticity",
                                             "vgt_valid", "structure", "track"])
    assert len(DERIVED_FIELDS) == len(set(DERIVED_FIELDS))


def test_cli_commands_are_unchanged():
    parser = build_parser()
    commands = next(a for a in parser._actions if a.dest == "command").choices
    assert sorted(commands) == sorted(["run", "scenes", "analyse", "pdf", "sweep",
                                       "export-vtk", "structures", "convert"])
