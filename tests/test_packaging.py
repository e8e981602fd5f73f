"""``pip install capjax`` from a built wheel: the wheel carries the robots and sweeps run.

The wheel is built from a copy of the package's sources (so no build/ or egg-info lands in
the checkout) and installed with ``--no-deps`` into a fresh venv that sees the running
environment's packages (jax, mujoco, ...) but not the checkout. From a directory outside
the checkout the tests check that ``capjax`` is the wheel's, that the packaged robots are
found and pass ``capjax.robots.check_robot``, build the full-body plant of chidori from
the wheel's MJCF (``MjxPlant``: MJX model and contact layout), and run a tiny LIPM sweep
through the installed ``capjax`` command (about 30 s in all on a 2-core CPU).

A one-cell full-body sweep from the wheel runs only with ``CAPJAX_TEST_WHEEL_MJX=1``: it
costs one more MJX rollout compilation (about a minute on an idle 2-core CPU, 4 minutes on
a shared one) and exercises nothing wheel-specific beyond what building the plant from the
wheel's files already does.

The build uses the running environment's setuptools when it is new enough (offline),
else pip's build isolation (fetches setuptools; CI has network).
"""

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

LIPM = """
name = "wheel_lipm"
robot = "chidori"
plant = "lipm"
[simulation]
dt = 0.01
duration = 2.0
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0]}
impulse = {values = [5.0, 60.0]}
"""

MJX = """
name = "wheel_mjx"
robot = "chidori"
plant = "mjx"
[simulation]
duration = 0.3
[push]
duration = 0.1
onset = 0.1
[axes]
impulse = {values = [5.0]}
"""

# Runs in the venv, cwd outside the checkout: which capjax is imported, where its robots
# are, whether they pass the check, and the full-body plant built from the wheel's MJCF.
PROBE = r"""
import contextlib, io, json
import capjax
from capjax import robots
from capjax.plants.mjx import MjxPlant
with contextlib.redirect_stdout(io.StringIO()):  # mujoco.mjx's "Failed to import warp"
    plant = MjxPlant("chidori")
print(json.dumps({"file": capjax.__file__, "robots_dir": str(robots.ROBOTS_DIR),
                  "available": list(robots.available_robots()),
                  "mjcf": str(plant.robot.mjcf_path),
                  "checks": {n: [i.item for i in robots.check_robot(n) if not i.ok]
                             for n in ("chidori", "jaxon")}}))
"""


def _setuptools_ok() -> bool:
    try:
        import setuptools
    except ImportError:
        return False
    major = int(setuptools.__version__.split(".")[0])
    return major >= 77


def _build_wheel(tmp: Path) -> Path:
    src = tmp / "src"
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for d in ("capjax", "robots"):
        shutil.copytree(ROOT / d, src / d, ignore=ignore)
    for f in ("pyproject.toml", "README.md"):
        shutil.copy2(ROOT / f, src / f)
    cmd = [sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q", "-w",
           str(tmp / "dist")]
    if _setuptools_ok():
        cmd.append("--no-build-isolation")
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    (whl,) = (tmp / "dist").glob("capjax-*.whl")
    return whl


def _venv(tmp: Path, whl: Path) -> Path:
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", "--system-site-packages",
                    str(venv)], check=True)
    py = venv / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    # --system-site-packages reaches the base interpreter's packages; when the tests run in
    # a venv themselves, jax & co. live in that venv's site-packages: add them (a plain
    # path line, so the checkout's editable-install hook there is not run).
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True, check=True)
    site = site.stdout.strip()
    here = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (Path(site) / "_running_env.pth").write_text("\n".join(sorted(here)) + "\n")
    res = subprocess.run([str(py), "-m", "pip", "install", "--no-deps", "--ignore-installed",
                          "-q", str(whl)], capture_output=True, text=True)
    assert res.returncode == 0, res.stdout + res.stderr
    return py


@pytest.fixture(scope="module")
def wheel_env(tmp_path_factory):
    """(wheel, venv python, work dir outside the checkout, env without PYTHONPATH)."""
    tmp = tmp_path_factory.mktemp("wheel")
    whl = _build_wheel(tmp)
    py = _venv(tmp, whl)
    work = tmp / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "CAPJAX_ROBOT_PATH")}
    env["CAPJAX_COMPILE_CACHE"] = "off"
    return whl, py, work, env


def _sweep(py: Path, work: Path, env: dict, name: str, text: str, cells: int) -> None:
    (work / f"{name}.toml").write_text(text)
    exe = py.parent / ("capjax.exe" if os.name == "nt" else "capjax")  # the console script
    res = subprocess.run([str(exe), "sweep", f"{name}.toml", "--out", name, "--no-plots",
                          "--no-progress"], cwd=work, env=env, capture_output=True, text=True)
    assert res.returncode == 0, (res.stdout[-2000:], res.stderr[-3000:])
    assert f"{cells} cells" in res.stdout
    assert (work / name / "results.nc").is_file()


def test_wheel_ships_the_robots_and_sweeps_from_outside_the_checkout(wheel_env):
    whl, py, work, env = wheel_env
    names = set(zipfile.ZipFile(whl).namelist())
    for r in ("chidori", "jaxon"):
        assert f"capjax/_robots/{r}/spec.toml" in names
        assert f"capjax/_robots/{r}/{r}.xml" in names
    # every module of the package made it in (pyproject lists the packages explicitly)
    mods = {p.relative_to(ROOT).as_posix() for p in (ROOT / "capjax").rglob("*.py")}
    assert mods <= names, sorted(mods - names)
    assert "capjax/data/default.toml" in names

    res = subprocess.run([str(py), "-c", PROBE], cwd=work, env=env, capture_output=True,
                         text=True)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(res.stdout.strip().splitlines()[-1])
    venv = py.parent.parent.resolve()
    assert Path(info["file"]).resolve().is_relative_to(venv), info  # the wheel's capjax
    assert not Path(info["file"]).resolve().is_relative_to(ROOT)
    assert Path(info["robots_dir"]).resolve().is_relative_to(venv)
    assert Path(info["mjcf"]).resolve().is_relative_to(venv)
    assert {"chidori", "jaxon"} <= set(info["available"])
    assert info["checks"] == {"chidori": [], "jaxon": []}
    _sweep(py, work, env, "wheel_lipm", LIPM, 4)


@pytest.mark.skipif(not os.environ.get("CAPJAX_TEST_WHEEL_MJX"),
                    reason="one more MJX compilation (~1 min); set CAPJAX_TEST_WHEEL_MJX=1")
def test_wheel_full_body_sweep(wheel_env):
    _, py, work, env = wheel_env
    _sweep(py, work, env, "wheel_mjx", MJX, 1)


def test_setuptools_bound_reads_the_license_expression():
    # license = "MIT" (an SPDX string, PEP 639) needs setuptools >= 77; older ones reject it
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert isinstance(data["project"]["license"], str)
    (req,) = [r for r in data["build-system"]["requires"] if r.startswith("setuptools")]
    assert int(req.split(">=")[1].split(".")[0]) >= 77
