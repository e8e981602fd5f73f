"""What built a result: package versions, the git revision, a hash of capjax's sources
(:func:`build_info`), and the identity of a study (:func:`study_hash`). Sweeps compare them
before reusing an out directory's chunks; results record them as attributes."""

from __future__ import annotations

import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

from capjax._version import __version__

#: build_info per plant, computed once per process.
_BUILD_INFO: dict[str, dict] = {}

#: Other distributions that provide a package (MuJoCo's core wheel installs ``mujoco``).
_ALSO_DISTRIBUTED_AS = {"mujoco": ("mujoco-core",)}


def _version(pkg: str) -> str:
    for dist in (pkg, *_ALSO_DISTRIBUTED_AS.get(pkg, ())):
        try:
            return metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return "not installed"


def _git_revision() -> str:
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5)
        if rev.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=5)
        return rev.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def study_hash(spec) -> str:
    """The identity of a study: a hash of its canonical spec (key order and layout of the
    file do not matter, every value does). A full-body spec resolved to a physics backend
    other than ``"jax"`` (a GPU's ``"auto"``: :func:`capjax.physics.resolve`) is a study of
    its own, so that its chunks are not resumed by the other backend (float32 results of
    the two differ at boundary cells)."""
    text = spec.to_json()
    physics = getattr(spec.config, "physics", "jax")
    if physics != "jax":
        text += f"|physics={physics}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _code_hash() -> str:
    # the sources as imported, so that an edited (dirty) tree is not taken for its commit
    root = Path(__file__).resolve().parent  # the capjax package
    h = hashlib.sha256()
    for f in sorted(root.rglob("*")):
        if f.suffix in (".py", ".toml") and "__pycache__" not in f.parts and f.is_file():
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def build_info(plant: str = "lipm") -> dict[str, str]:
    """What produced a chunk: capjax version, ``code`` (hash of the package's sources), JAX
    (and for ``plant = "mjx"`` MuJoCo) versions, and the git ``revision`` (recorded only)."""
    if plant not in _BUILD_INFO:
        info = {"capjax": __version__, "code": _code_hash(),
                "jax": _version("jax"), "jaxlib": _version("jaxlib")}
        if plant == "mjx":
            info.update(mujoco=_version("mujoco"), mujoco_mjx=_version("mujoco-mjx"))
        info["revision"] = _git_revision()
        _BUILD_INFO[plant] = info
    return dict(_BUILD_INFO[plant])
