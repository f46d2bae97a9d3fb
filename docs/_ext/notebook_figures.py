"""The ``notebook-figure`` directive: a figure a notebook writes, shown where it exists.

The notebooks save their figures under ``notebooks/out_<notebook>/`` when they run (CI runs
them in the test suite, or the documentation build executes them: docs/conf.py). A page
that sets our figure beside the paper's (docs/paper.md) names the file; when the notebooks
have not run (``FLOWSTRUCT_DOCS_EXECUTE=0``), the page says so in a line instead of failing
the build on a missing image::

    ```{notebook-figure} out_test_case_1/fig4_qr_pdf.png
    Fig. 4, ours: ...
    ```
"""

from __future__ import annotations

from pathlib import Path
from typing import ClassVar

from docutils import nodes
from docutils.parsers.rst import Directive, directives

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"


class NotebookFigure(Directive):
    """A figure from ``notebooks/<path>``, with its caption; a note when it is absent."""

    required_arguments = 1
    has_content = True
    option_spec: ClassVar[dict] = {"width": directives.unchanged}

    def run(self):
        path = NOTEBOOKS / self.arguments[0]
        caption = " ".join(self.content) or self.arguments[0]
        if not path.is_file():
            note = nodes.paragraph(text=f"({caption}: drawn by the notebook when it runs; "
                                        f"not built here: notebooks/{self.arguments[0]}.)")
            return [note]
        env = self.state.document.settings.env
        source_dir = Path(env.srcdir)
        # Sphinx resolves an image from the source directory; docs/notebooks links to
        # notebooks/, so the figure is reachable inside it.
        uri = "/" + str(Path("notebooks") / self.arguments[0])
        image = nodes.image(uri=uri, alt=caption, width=self.options.get("width", "90%"))
        figure = nodes.figure("", image, nodes.caption(text=caption))
        if not (source_dir / "notebooks").exists():
            return [nodes.paragraph(text=f"({caption}: docs/notebooks is missing.)")]
        return [figure]


def setup(app):
    """Sphinx entry point."""
    app.add_directive("notebook-figure", NotebookFigure)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
