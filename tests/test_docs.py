"""The API documentation builds with no warnings, and every module has a page."""

import pkgutil
import subprocess
import sys
from pathlib import Path

import capjax

DOCS = Path(__file__).parents[1] / "docs"


def test_every_module_has_a_page():
    pages = {p.stem for p in (DOCS / "api").glob("*.rst")}
    mods = {m.name.removeprefix("capjax.") for m in
            pkgutil.walk_packages(capjax.__path__, "capjax.")
            if not m.ispkg and not m.name.split(".")[-1].startswith("_")}
    assert mods - pages == set(), f"modules without an API page: {sorted(mods - pages)}"


def test_docs_build_without_warnings(tmp_path):
    r = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", "-q",
                        str(DOCS), str(tmp_path / "html")], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert (tmp_path / "html" / "api" / "tune.html").exists()
