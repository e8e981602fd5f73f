"""A replay of a sweep cell (``capjax render RESULTS.nc --cell ...``) is the sweep's rollout."""

import numpy as np
import pytest

from capjax import cli, render, results, sweep

SPEC = """
name = "replay"
robot = "chidori"
plant = "lipm"
[simulation]
dt = 0.004
duration = 4.5
standing_time = 1.5
[params]
t_min = 0.4
theta_lim = 0.2
[gait]
step_time = 1.0
[push]
duration = 0.1
phase = 0.4
[axes]
direction = {values = [0.0, 90.0]}
impulse = {values = [12.0, 80.0]}
"""


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    d = tmp_path_factory.mktemp("replay")
    (d / "s.toml").write_text(SPEC)
    assert cli.main(["sweep", str(d / "s.toml"), "--out", str(d / "res"), "--no-plots",
                     "--no-progress"]) == 0
    return d / "res" / "results.nc"


def test_replay_record_equals_the_sweep_record(swept):
    """Every record field of every cell's replay equals results.nc's value for the cell:
    the spec's [simulation] (dt, standing_time), [params] and [gait] are all honoured."""
    ds = results.load_results(swept)
    fell = []
    for d in ds["direction"].values:
        for m in ds["impulse"].values:
            spec, params, push = render.cell_inputs(swept, {"direction": f"{d:g}",
                                                            "impulse": f"{m:g}"})
            rec = render.trajectory(spec.config, params, spec.gait, push)["record"]
            want = ds.sel(direction=d, impulse=m)
            for k in sweep.record_fields("lipm"):
                got, exp, msg = rec[k], want[k].values, f"{k} at {d}, {m}"
                if exp.dtype.kind == "f":  # (the sweep's rollouts are vmapped: float round-off)
                    np.testing.assert_allclose(got, exp, rtol=1e-5, atol=1e-6, err_msg=msg)
                else:
                    np.testing.assert_array_equal(got, exp, err_msg=msg)
            fell.append(bool(rec["fell"]))
    assert True in fell and False in fell  # both outcomes are replayed


def test_render_cli_replays_the_cell(swept, capsys):
    ds = results.load_results(swept).sel(direction=90.0, impulse=80.0)
    assert cli.main(["render", str(swept), "--cell", "direction=90", "impulse=80",
                     "--no-video"]) == 0
    out = capsys.readouterr().out
    assert f"{int(ds['n_steps'])} steps" in out
    assert ("outcome: fell" if bool(ds["fell"]) else "outcome: recovered") in out
    assert "wrote" not in out
