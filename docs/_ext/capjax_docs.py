"""Sphinx extension of the capjax docs: pages generated at build time from the sources.

* ``.. capjax-results-variables::`` -- the table of the data variables of ``results.nc``,
  built from :func:`capjax.records.record_fields` (units and descriptions are written once,
  beside each field; autodoc garbles the commented constants, so they are read here) and
  the resolved push inputs of :mod:`capjax.results`.
* ``.. capjax-notebook:: PATH`` alone on a page -- replaced, when the page is read, by the
  notebook's markdown cells (converted to reST) and its code cells as code blocks. The
  notebooks are not executed: nbsphinx needs pandoc, and the full-body cells take
  minutes; tests/test_notebooks.py runs them.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util.docutils import SphinxDirective

_NOTEBOOK = re.compile(r"^\.\. capjax-notebook:: (\S+)[ \t]*$", re.M)
_UNDERLINE = {1: "=", 2: "-", 3: "~", 4: "^"}  # '#' is the page title


def results_variables_rst() -> list[str]:
    """A list-table: variable, units, plant, description."""
    from capjax import records, results

    rows = []
    lipm = records.record_fields("lipm")
    mjx = records.record_fields("mjx")
    for name, (units, doc) in lipm.items():
        if mjx[name][1] != doc:
            doc = f"{doc}; full body: {mjx[name][1]}"
        rows.append((name, units, "both", doc))
    for name, (units, doc) in records.MJX_RECORD_FIELDS.items():
        rows.append((name, units, "full body", doc))
    for name, (units, doc) in results._INPUTS.items():
        rows.append((name, units, "both", f"{doc} (an input of the cell, resolved from the "
                                          f"push settings)"))
    out = [".. list-table::", "   :header-rows: 1", "   :widths: 18 8 10 64", "",
           "   * - variable", "     - units", "     - plants", "     - meaning"]
    for name, units, plant, doc in rows:
        out += [f"   * - ``{name}``", f"     - {units or '(none)'}", f"     - {plant}",
                f"     - {_inline(doc)}"]
    return out


class ResultsVariables(SphinxDirective):
    has_content = False

    def run(self):
        import capjax.records
        import capjax.results
        for m in (capjax.records, capjax.results):
            self.env.note_dependency(m.__file__)
        node = nodes.section()  # (a container: the table is parsed into it)
        self.state.nested_parse(StringList(results_variables_rst(), "capjax_docs"),
                                self.content_offset, node)
        return node.children


def _inline(text: str) -> str:
    """Markdown inline markup as reST: ``code``, links; escapes reST's stray markup."""
    parts = re.split(r"(`[^`]+`)", text)
    out = []
    for p in parts:
        if p.startswith("`") and p.endswith("`") and len(p) > 1:
            out.append(f"``{p[1:-1]}``")
            continue
        p = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r"`\1 <\2>`__", p)
        p = p.replace("|", r"\|").replace("_ ", r"\_ ")
        out.append(p)
    return "".join(out)


def markdown_to_rst(md: str) -> list[str]:
    """The small markdown of the notebooks' text cells as reST lines: ``#`` headings
    (``##`` a section of the page), paragraphs, ``*``/``-``/``1.`` lists (a blank line made
    before a list, which markdown does not need and reST does), inline code and links."""
    out: list[str] = []
    for line in md.splitlines():
        h = re.match(r"^(#+)\s+(.*)$", line)
        if h:
            level, title = len(h.group(1)), _inline(h.group(2).strip())
            out += ["", title, _UNDERLINE.get(level, "^") * len(title), ""]
            continue
        item = re.match(r"^(\s*)([*-]|\d+\.)\s+", line)
        if item and out and out[-1].strip() and not re.match(r"^\s*([*-]|\d+\.)\s", out[-1]) \
                and not out[-1].startswith("   "):
            out.append("")
        if not item and out and re.match(r"^\s*([*-]|\d+\.)\s", out[-1]) and line.strip() \
                and not line.startswith(" "):
            line = "   " + line  # a list item's continuation line
        out.append(_inline(line))
    return out + [""]


def notebook_rst(path: Path) -> str:
    nb = json.loads(path.read_text())
    lines: list[str] = []
    for cell in nb["cells"]:
        src = "".join(cell["source"])
        if cell["cell_type"] == "markdown":
            lines += markdown_to_rst(src)
        elif cell["cell_type"] == "code" and src.strip():
            lines += ["", ".. code-block:: python", ""]
            lines += [("   " + s) if s.strip() else "" for s in src.splitlines()] + [""]
    return "\n".join(lines)


def _read_source(app, docname, source):
    m = _NOTEBOOK.search(source[0])
    if not m:
        return
    doc = Path(app.env.doc2path(docname))
    nb = (doc.parent / m.group(1)).resolve()
    app.env.note_dependency(str(nb))
    rel = Path(m.group(1)).name
    note = (f"\n.. note::\n\n   Generated from ``notebooks/{rel}`` (not executed here: run it "
            f"with Jupyter from the repository's ``notebooks/`` directory to see the "
            f"figures and the video).\n")
    body = notebook_rst(nb)
    # the note goes after the notebook's title (the first heading and its underline)
    head = re.match(r"\s*\n(.+\n[=]+\n)", body)
    if head:
        body = body[:head.end()] + note + body[head.end():]
    else:
        body = note + body
    source[0] = source[0][:m.start()] + body + source[0][m.end():]


def setup(app):
    app.add_directive("capjax-results-variables", ResultsVariables)
    app.connect("source-read", _read_source)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
