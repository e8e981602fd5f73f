"""What results.nc says about how it was computed (issue 21.7): versions, flags, machine,
the robot model's hash."""

import shutil

import pytest

from capjax import results, sweep
from capjax.robots import ROBOTS_DIR


@pytest.mark.parametrize("plant", ["lipm", "mjx"])
def test_provenance_names_versions_flags_machine_and_model(plant, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", "--xla_force_host_platform_device_count=2")
    a = results.provenance(sweep.default_spec(plant), {"compile_time_s": 1.0})
    for k in ("capjax_version", "jax_version", "jaxlib_version", "mujoco_version",
              "mujoco_mjx_version", "h5netcdf_version", "xarray_version", "python_version",
              "host_cpu", "git_revision", "study", "capjax_code", "created"):
        assert a[k] and a[k] != "unknown", k
    assert a["xla_flags"] == "--xla_force_host_platform_device_count=2"
    assert ("robot_model_sha256" in a) == (plant == "mjx")


def test_robot_model_hash_changes_with_the_model(tmp_path, monkeypatch):
    shutil.copytree(ROBOTS_DIR / "chidori", tmp_path / "bot")
    h0 = results._robot_hash(str(tmp_path / "bot"))
    assert h0 == results._robot_hash(str(tmp_path / "bot")) != "unknown"
    xml = next((tmp_path / "bot").glob("*.xml"))
    xml.write_text(xml.read_text().replace('friction="1.0', 'friction="0.9', 1))
    assert results._robot_hash(str(tmp_path / "bot")) != h0
