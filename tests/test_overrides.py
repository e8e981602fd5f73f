"""--set PATH=VALUE and --params TUNED.toml (issue 20): applied to the raw spec before it is
parsed (every check applies), recorded in spec.toml, compared on resume."""

import tomllib

import pytest

from capjax import cli, render, sweep, tune
from capjax.errors import ConfigError

# the LipmConfig and chunk of tests/test_cli.py: one compilation per session
SPEC = """
name = "tiny_set"
robot = "chidori"
[simulation]
dt = 0.01
duration = 3.0
[push]
duration = 0.1
phase = 0.5
[axes]
direction = {values = [0.0, 90.0]}
impulse = {values = [5.0, 40.0]}
"""
RUN = ["--chunk", "32", "--no-progress", "--no-plots"]


@pytest.fixture
def spec_file(tmp_path):
    p = tmp_path / "tiny_set.toml"
    p.write_text(SPEC)
    return p


def test_apply_overrides_sets_paths_parses_literals_and_keeps_the_source():
    raw = sweep.read_spec(SPEC)
    out = sweep.apply_overrides(raw, ["simulation.duration=6", "push.support=left",
                                      "params.stride_limits.forward=0.35",
                                      "axes.impulse.values=[1, 2.5]", 'name="x y"',
                                      "params.strategies.fall_mode=1.0"])
    assert out["simulation"]["duration"] == 6 and out["push"]["support"] == "left"
    assert out["params"]["stride_limits"] == {"forward": 0.35}
    assert out["axes"]["impulse"] == {"values": [1, 2.5]} and out["name"] == "x y"
    assert raw["simulation"]["duration"] == 3.0 and "params" not in raw  # not changed
    spec = sweep.load_spec(out)
    assert spec.params.stride_limits.forward == pytest.approx(0.35)
    assert spec.config.duration == 6.0


def test_params_file_merges_under_set(tmp_path):
    p = tmp_path / "tuned.toml"
    p.write_text(tune.params_toml({"stride_limits.forward": 0.3, "stride_limits.outward": 0.4,
                                   "t_min": 0.5}))
    params = sweep.read_params_file(p)
    raw = sweep.read_spec(SPEC + "[params.stride_limits]\nbackward = 0.2\n")
    out = sweep.apply_overrides(raw, ["params.t_min=0.55"], params)
    assert out["params"]["stride_limits"] == {"backward": 0.2, "forward": 0.3, "outward": 0.4}
    assert out["params"]["t_min"] == 0.55  # --set after --params
    spec = sweep.load_spec(out)
    assert spec.params.stride_limits.outward == pytest.approx(0.4)


@pytest.mark.parametrize("sets, match", [
    (["params.stride_limits.forwrd=0.3"], r"unknown key params\.stride_limits\.forwrd: allowed "
                                          r"keys are .*'forward'"),
    (["simulaton.duration=6"], r"unknown key spec\.simulaton: allowed keys are .*'simulation'"),
    (["simulation.duration.x=1"], r"--set simulation\.duration\.x: simulation\.duration = 3\.0 "
                                  r"is a value, not a table"),
    (["simulation.duration"], r"--set 'simulation\.duration': write PATH=VALUE"),
    (["simulation.duration=-1"], r"simulation\.duration = -1 s must be > 0"),
    (["a..b=1"], r"not a dotted spec path"),
])
def test_bad_overrides_name_the_path(sets, match):
    with pytest.raises(ConfigError, match=match):
        sweep.load_spec(sweep.apply_overrides(sweep.read_spec(SPEC), sets))


def test_params_file_without_params_table(tmp_path):
    p = tmp_path / "t.toml"
    p.write_text("[tune]\nsteps = 3\n")
    with pytest.raises(ConfigError, match=r"--params .*t\.toml: no \[params\] table"):
        sweep.read_params_file(p)
    with pytest.raises(ConfigError, match="no such file"):
        sweep.read_params_file(tmp_path / "absent.toml")


def test_sweep_records_overrides_and_resume_compares_them(spec_file, tmp_path, capsys):
    out = tmp_path / "out"
    tuned = tmp_path / "tuned.toml"
    tuned.write_text(tune.params_toml({"stride_limits.forward": 0.3}))
    argv = ["sweep", str(spec_file), "--out", str(out), *RUN, "--params", str(tuned),
            "--set", "params.t_min=0.5", "--set", "push.height=0.9"]
    assert cli.main(argv) == 0
    written = tomllib.loads((out / "spec.toml").read_text())
    assert written["params"] == {"stride_limits": {"forward": 0.3}, "t_min": 0.5}
    assert written["push"]["height"] == 0.9
    capsys.readouterr()
    assert cli.main(argv) == 0  # the same overrides: up to date
    assert "up to date" in capsys.readouterr().out
    # without them it is another study: refused, not mixed
    assert cli.main(["sweep", str(spec_file), "--out", str(out), *RUN]) == 2
    assert "holds a different sweep" in capsys.readouterr().err


def test_bad_set_is_a_command_error(spec_file, tmp_path, capsys):
    assert cli.main(["sweep", str(spec_file), "--out", str(tmp_path / "o"), *RUN,
                     "--set", "params.stride_limits.forwrd=0.3"]) == 2
    err = capsys.readouterr().err
    assert "params.stride_limits.forwrd" in err and "'forward'" in err


class _Stop(Exception):
    pass


def test_tune_and_render_take_overrides(tmp_path, monkeypatch, capsys):
    """tune and render build their spec through the overrides (stubbed before running)."""
    seen = {}

    def stop_tune(spec, **k):
        seen["tune"] = spec
        raise _Stop

    monkeypatch.setattr(tune, "run_tune", stop_tune)
    p = tmp_path / "t.toml"
    p.write_text(SPEC + "[tune]\nsteps = 3\n[tune.params]\n"
                 '"stride_limits.forward" = {low = 0.15, high = 0.5}\n')
    with pytest.raises(_Stop):
        cli.main(["tune", str(p), "--out", str(tmp_path / "t"), "--set", "tune.steps=7",
                  "--set", "params.t_min=0.45"])
    assert seen["tune"].steps == 7 and seen["tune"].sweep.params.t_min == pytest.approx(0.45)

    def stop_render(config, params, gait, push, **k):
        seen["render"] = (config, params, push)
        raise _Stop

    monkeypatch.setattr(render, "trajectory", stop_render)
    with pytest.raises(_Stop):
        cli.main(["render", "--plant", "lipm", "--no-video", "--set", "simulation.duration=2.5",
                  "--set", "params.stride_limits.forward=0.31"])
    config, params, _ = seen["render"]
    assert config.duration == 2.5 and float(params.stride_limits.forward) == pytest.approx(0.31)
    assert "2.5 s" in capsys.readouterr().out


# ---- capjax spec: comments kept, --set applied (issue 20) ------------------------------------

COMMENTED = """# my study: the left side is the weak one
name = "commented"
robot = "chidori"   # the default robot
[simulation]
dt = 0.01
duration = 3.0   # s: long enough to settle after the push
[push]
duration = 0.1
phase = 0.5      # mid single support
[axes]
direction = {values = [0.0, 90.0]}
impulse = {values = [5.0, 40.0]}   # N s
"""


def test_spec_command_keeps_comments_and_applies_set(tmp_path, capsys):
    p = tmp_path / "commented.toml"
    p.write_text(COMMENTED)
    sets = ["simulation.duration=6", "params.stride_limits.forward=0.35", "push.support=left"]
    assert cli.main(["spec", str(p), *[a for s in sets for a in ("--set", s)]]) == 0
    out = capsys.readouterr().out
    for line in ("# my study: the left side is the weak one",
                 'robot = "chidori"   # the default robot', "phase = 0.5      # mid single support",
                 "impulse = {values = [5.0, 40.0]}   # N s",
                 "duration = 6   # s: long enough to settle after the push"):
        assert line in out.splitlines(), line
    # it parses to what `capjax sweep SPEC --set ...` runs
    want = sweep.apply_overrides(sweep.read_spec(COMMENTED), sets)
    assert sweep._canon(tomllib.loads(out)) == sweep._canon(want)
    assert sweep.load_spec(out).params.stride_limits.forward == pytest.approx(0.35)
    # without --set: the file as written (it was normalised, comments lost, before)
    assert cli.main(["spec", str(p)]) == 0
    assert capsys.readouterr().out == COMMENTED


def test_spec_command_sets_the_default_spec_keeping_its_comments(capsys):
    assert cli.main(["spec", "--plant", "lipm", "--set", "simulation.duration=6"]) == 0
    out = capsys.readouterr().out
    default = sweep.default_spec_text("lipm")
    assert out.splitlines()[:4] == default.splitlines()[:4]  # the header comment
    assert out.count("#") == default.count("#")
    assert sweep.load_spec(out).config.duration == 6.0


def test_spec_command_params_file_and_relative_robot(tmp_path, capsys):
    """--params merges as in sweep; a robot path relative to SPEC is printed absolute (the
    printed spec need not stay beside it), its comment kept."""
    from pathlib import Path
    (tmp_path / "bots").mkdir()
    (tmp_path / "bots" / "mybot").symlink_to(Path(__file__).parents[1] / "robots" / "chidori")
    p = tmp_path / "study.toml"
    p.write_text(COMMENTED.replace('robot = "chidori"', 'robot = "bots/mybot"'))
    tuned = tmp_path / "tuned.toml"
    tuned.write_text(tune.params_toml({"stride_limits.forward": 0.3, "t_min": 0.5}))
    assert cli.main(["spec", str(p), "--params", str(tuned), "--set", "params.t_min=0.55"]) == 0
    out = capsys.readouterr().out
    t = tomllib.loads(out)
    assert t["params"] == {"stride_limits": {"forward": 0.3}, "t_min": 0.55}
    assert t["robot"] == str((tmp_path / "bots" / "mybot").resolve())
    assert "# the default robot" in out
    assert sweep.load_spec(out).params.t_min == pytest.approx(0.55)


@pytest.mark.parametrize("item, names", [
    ("simulation.durration=6", ["simulation.durration", "'duration'"]),
    ("push.duration.x=1", ["push.duration = 0.1 is a value, not a table"]),
    ("params.stride_limits.forward=-1", ["StrideLimits.forward = -1"]),
])
def test_spec_command_bad_set_names_the_field(tmp_path, capsys, item, names):
    p = tmp_path / "commented.toml"
    p.write_text(COMMENTED)
    assert cli.main(["spec", str(p), "--set", item]) == 2
    cap = capsys.readouterr()
    assert cap.out == ""  # nothing printed to redirect into a broken spec
    for n in names:
        assert n in cap.err, cap.err


def test_edit_spec_text_through_a_value_and_bad_toml():
    with pytest.raises(ConfigError, match=r"simulation\.duration = 3\.0 is a value"):
        sweep.edit_spec_text(COMMENTED, ["simulation.duration.x=1"])
    with pytest.raises(ConfigError, match="not valid TOML"):
        sweep.edit_spec_text("name = ", [])
