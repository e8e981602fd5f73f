"""Sphinx configuration of the capjax API documentation (built in CI with -W)."""

import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent / "_ext"))  # capjax_docs: generated pages
os.environ.setdefault("MUJOCO_GL", "egl")

project = "capjax"
author = "capjax developers"
copyright = "2026, capjax developers"
extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon", "sphinx.ext.viewcode", "capjax_docs"]
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "undoc-members": False, "show-inheritance": False}
autodoc_typehints = "none"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
html_theme = "alabaster"
exclude_patterns = ["_build"]
suppress_warnings = ["autodoc.import_object"]
napoleon_use_ivar = True  # dataclass fields: one description each (no duplicate attributes)
