"""capjax.configure: one settings entry for the API and the command (issue 20)."""

import os
import subprocess
import sys

import jax
import pytest

import capjax
from capjax import cli, settings
from capjax.errors import ConfigError


@pytest.fixture
def restore_cache():
    before = jax.config.jax_compilation_cache_dir
    yield
    jax.config.update("jax_compilation_cache_dir", before)


def test_configure_sets_and_clears_the_compile_cache(tmp_path, restore_cache):
    d = tmp_path / "xla"
    s = capjax.configure(compile_cache=d)
    assert jax.config.jax_compilation_cache_dir == str(d) == s["compile_cache"]
    assert d.is_dir()
    assert capjax.configure(compile_cache=False)["compile_cache"] is None
    assert jax.config.jax_compilation_cache_dir is None
    assert settings.current()["compile_cache"] is None


def test_configure_names_a_cache_that_cannot_be_made(tmp_path, restore_cache):
    (tmp_path / "f").write_text("")
    with pytest.raises(ConfigError, match="^compile_cache .*writable directory or 'off'"):
        capjax.configure(compile_cache=tmp_path / "f" / "x")


@pytest.mark.parametrize("bad", [0, -2, "many", 1.5, True])
def test_configure_refuses_a_bad_device_count(bad):
    with pytest.raises(ConfigError, match=r"cpu_devices = .*allowed 'all' or an integer >= 1"):
        capjax.configure(cpu_devices=bad)


def test_late_device_count_is_an_error_not_silence():
    have = len(jax.devices("cpu"))  # the backends are running in this process
    assert capjax.configure(cpu_devices=have)["cpu_devices"] == have  # the same: fine
    with pytest.raises(ConfigError, match="already initialised with .* CPU device") as e:
        capjax.configure(cpu_devices=have + 3)
    assert "before the first JAX computation" in str(e.value)
    assert f"CAPJAX_CPU_DEVICES={have + 3}" in str(e.value)


def _python(code, **env):
    e = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "CAPJAX_CPU_DEVICES")}
    r = subprocess.run([sys.executable, "-W", "always", "-c", code], capture_output=True,
                       text=True, env={**e, **env}, timeout=120)
    assert r.returncode == 0, r.stderr
    return r


def test_import_and_configure_set_the_device_count_before_jax_starts():
    """Import: one device per core; configure(cpu_devices=3) before any JAX computation
    takes effect; JAX started before the import gives a warning naming the fix."""
    r = _python("import capjax, jax, os; a = len(jax.devices()); print(a, os.cpu_count())")
    a, cores = map(int, r.stdout.split())
    assert a == cores
    r = _python("import capjax, jax; capjax.configure(cpu_devices=3); print(len(jax.devices()))")
    assert r.stdout.split() == ["3"]
    if (os.cpu_count() or 1) > 1:
        r = _python("import jax; jax.devices(); import capjax")
        assert "ConfigWarning" in r.stderr and "before the first JAX computation" in r.stderr


def test_the_command_goes_through_configure(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(settings, "configure_defaults", lambda *a, **k: calls.append(("d", k)))
    monkeypatch.setattr(settings, "configure", lambda **k: calls.append(("c", k)))
    cache = str(tmp_path / "c")
    assert cli.main(["sweep", str(tmp_path / "absent.toml"), "--compile-cache", cache]) == 2
    assert calls[0] == ("d", {})
    assert calls[1][0] == "c" and calls[1][1]["compile_cache"] == cache


def test_deterministic_ops_are_set_before_jax_starts_and_refused_after():
    """configure(deterministic=True) before the first computation puts XLA's flag in
    XLA_FLAGS (a CPU runs with it); CAPJAX_DETERMINISTIC=1 does the same on import; a late
    request other than what the backends read names the fix."""
    code = ("import capjax, os, jax.numpy as jnp; s = capjax.configure(deterministic=True); "
            "float(jnp.ones(3).sum()); print(s['deterministic'], os.environ['XLA_FLAGS'])")
    r = _python(code)
    assert r.stdout.split()[0] == "True" and "--xla_gpu_deterministic_ops=true" in r.stdout
    r = _python("import capjax, os; print(capjax.configure()['deterministic'], "
                "os.environ.get('XLA_FLAGS', ''))", CAPJAX_DETERMINISTIC="1")
    assert r.stdout.split()[0] == "True" and "deterministic_ops=true" in r.stdout
    r = _python("import capjax; print(capjax.configure()['deterministic'])",
                CAPJAX_DETERMINISTIC="maybe")
    assert r.stdout.split() == ["False"]
    assert "CAPJAX_DETERMINISTIC = 'maybe': allowed true or false" in r.stderr
    jax.devices()  # this process's backends run without the flag
    assert capjax.configure(deterministic=False)["deterministic"] is False
    with pytest.raises(ConfigError, match="already initialised without deterministic") as e:
        capjax.configure(deterministic=True)
    assert "CAPJAX_DETERMINISTIC=1" in str(e.value)
    with pytest.raises(ConfigError, match="deterministic = 'x': allowed true or false"):
        capjax.configure(deterministic="x")


def test_the_command_asks_for_deterministic_ops(monkeypatch, tmp_path):
    calls = []
    monkeypatch.setattr(settings, "configure_defaults", lambda *a, **k: calls.append(("d", k)))
    monkeypatch.setattr(settings, "configure", lambda **k: calls.append(("c", k)))
    assert cli.main(["sweep", str(tmp_path / "absent.toml"), "--deterministic"]) == 2
    assert ("c", {"deterministic": True}) in calls
    calls.clear()
    assert cli.main(["sweep", str(tmp_path / "absent.toml")]) == 2
    assert not any("deterministic" in k for _, k in calls)
    assert cli.build_parser().parse_args(["bench", "--deterministic"]).deterministic
