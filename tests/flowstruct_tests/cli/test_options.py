"""The options every analysis command shares (flowstruct.cli.options): one definition each,
the same names, defaults and checks in every command that takes them."""

import pytest

from flowstruct.cli import build_parser


def subparser(name):
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return action.choices[name]


def options(name):
    return {o: a for a in subparser(name)._actions for o in a.option_strings}


@pytest.mark.parametrize("command,flag", [("analyse", "--out-dir"), ("pdf", "--out"),
                                          ("convert", "--out"), ("structures", "--out"),
                                          ("export-vtk", "--out")])
def test_every_command_has_a_required_output_overwrite_and_no_progress(command, flag):
    opts = options(command)
    assert opts[flag].required
    assert opts["--overwrite"].default is False
    assert opts["--no-progress"].default is False


@pytest.mark.parametrize("command", ["analyse", "structures", "export-vtk"])
def test_one_history_commands_share_eps_a_and_method(command):
    opts = options(command)
    assert opts["--eps-A"].default == 0.5 and opts["--eps-A"].dest == "eps_A"
    assert opts["--method"].choices == ["corrected", "sph"]
    assert opts["--method"].default == "corrected"


@pytest.mark.parametrize("command", ["pdf", "sweep"])
def test_reductions_take_several_eps_a(command):
    opts = options(command)
    assert opts["--eps-A"].default == [0.0, 0.25, 0.5]
    assert opts["--method"].choices == ["corrected", "sph"]


def test_descriptions_come_from_the_command_modules():
    from flowstruct.cli import convert, pdf, sweep

    for name, module in (("convert", convert), ("pdf", pdf), ("sweep", sweep)):
        assert subparser(name).description == module.DESCRIPTION


def test_parsed_values_reach_the_command():
    args = build_parser().parse_args(["structures", "h.nc", "--out", "s.nc", "--eps-A", "0.25",
                                      "--method", "sph", "--overwrite", "--no-progress"])
    assert (args.eps_A, args.method, args.overwrite, args.no_progress) == (0.25, "sph", True,
                                                                           True)
