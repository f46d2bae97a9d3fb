"""flowstruct.io.errors: the one HistoryFormatError, a ValueError, below every other module
of flowstruct.io (so that the readers, the checks and the layout raise the same class)."""

import ast
from pathlib import Path

import pytest

import flowstruct
from flowstruct.io import errors
from flowstruct.io.readers import IncompleteOutputError, PickleRequiredError

SOURCE = Path(errors.__file__)


def test_the_error_is_a_value_error_caught_as_one():
    # Bad input: the commands map ValueError to exit status 2.
    assert issubclass(errors.HistoryFormatError, ValueError)
    with pytest.raises(ValueError, match="^f.nc: broken$"):
        raise errors.HistoryFormatError("f.nc: broken")


def test_one_class_under_every_public_name():
    assert flowstruct.HistoryFormatError is errors.HistoryFormatError
    assert flowstruct.io.HistoryFormatError is errors.HistoryFormatError
    assert "HistoryFormatError" in flowstruct.__all__


def test_the_readers_errors_are_history_format_errors():
    # ``except HistoryFormatError`` catches an incomplete set or a refused pickle too.
    assert issubclass(IncompleteOutputError, errors.HistoryFormatError)
    assert issubclass(PickleRequiredError, errors.HistoryFormatError)


def test_it_imports_no_other_module_of_flowstruct_io():
    # Below every module that raises it: no import cycle can run through it.
    tree = ast.parse(SOURCE.read_text())
    imported = [node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)]
    imported += [alias.name for node in ast.walk(tree) if isinstance(node, ast.Import)
                 for alias in node.names]
    assert imported == ["api"], imported
