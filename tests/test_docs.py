"""The documentation builds with no warnings, every module has a page, and the user guide
(getting started, the results.nc variable table, the notebooks) is generated."""

import html
import json
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import capjax
from capjax import records, results

ROOT = Path(__file__).parents[1]
DOCS = ROOT / "docs"


def test_every_module_has_a_page():
    pages = {p.stem for p in (DOCS / "api").glob("*.rst")}
    mods = {m.name.removeprefix("capjax.") for m in
            pkgutil.walk_packages(capjax.__path__, "capjax.")
            if not m.ispkg and not m.name.split(".")[-1].startswith("_")}
    assert mods - pages == set(), f"modules without an API page: {sorted(mods - pages)}"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("docs") / "html"
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
                        str(DOCS), str(out)], capture_output=True, text=True, timeout=600)
    return r, out


def _text(path: Path) -> str:
    """The page's body as text (tags dropped, entities decoded, Sphinx's curly quotes
    straight)."""
    t = path.read_text()
    t = html.unescape(re.sub(r"<[^>]+>", "", t[t.index('<div class="body"'):]))
    return t.translate({0x2019: "'", 0x2018: "'", 0x201c: '"', 0x201d: '"'})


def test_docs_build_without_warnings(site):
    r, out = site
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert (out / "api" / "tune.html").exists()


def test_getting_started_page(site):
    _, out = site
    text = _text(out / "getting_started.html")
    # (the README's showcase render command, whatever push it shows)
    show = re.search(r"capjax render --impulse \S+ --direction \S+ --out push\.gif",
                     (ROOT / "README.md").read_text()).group(0)
    for s in ("pip install -e . && capjax sweep", "python -m pytest -q -n 2 --dist loadfile",
              "capjax spec --plant lipm > my_study.toml", "results.load_results(", show,
              "capjax tune studies/tune_stride.toml"):
        assert s in text, s
    # the README's two commands, as the README writes them
    readme = (ROOT / "README.md").read_text()
    for cmd in re.findall(r"```\n(python3 -m venv[^\n]+)\n```", readme):
        assert cmd in text, cmd


def test_results_variable_table_is_generated_from_the_records(site):
    _, out = site
    page = (out / "results_variables.html").read_text()
    table = page[page.index("<table"):page.index("</table>")]
    rows = re.findall(r"<tr[^>]*>(.*?)</tr>", table, re.S)
    names = [re.sub(r"<[^>]+>", "", re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)[0]).strip()
             for r in rows[1:]]
    want = [*records.record_fields("lipm"), *records.MJX_RECORD_FIELDS, *results._INPUTS]
    assert names == want
    def cells(name):
        row = html.unescape(re.sub(r"<[^>]+>", " ", rows[1 + names.index(name)]))
        return " ".join(row.replace("\u2019", "'").split())

    assert cells("t_fall") == "t_fall s both time of the fall (NaN: no fall)"
    assert cells("slip") == f"slip m full body {records.MJX_RECORD_FIELDS['slip'][1]}"
    assert cells("push_impulse").startswith("push_impulse N s both push impulse")


@pytest.mark.parametrize("name", ["01_tour", "02_paper_forward_pushes"])
def test_notebooks_are_pages(site, name):
    _, out = site
    text = _text(out / "notebooks" / f"{name}.html")
    nb = json.loads((ROOT / "notebooks" / f"{name}.ipynb").read_text())
    title = "".join(nb["cells"][0]["source"]).splitlines()[0].lstrip("# ")
    assert title in text
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    for c in code:  # every code cell, as code
        line = next(s for s in "".join(c["source"]).splitlines() if s.strip())
        assert line.strip() in text, line
    assert (out / "notebooks" / f"{name}.html").read_text().count("highlight-python") \
        == len(code)
