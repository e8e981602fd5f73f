"""capjax.paper: the paper's pushes read off a sweep's records, its cells found in a spec's
grid, and the Fig. 9-style time series drawn (host-side; no rollout here: the full-body
numbers are notebook 02's and studies/paper_pushes.py's)."""

import numpy as np
import pytest
import xarray as xr

import capjax as cj
from capjax import paper, results
from capjax.errors import ArgumentError

DIRS, MAGS, IMPS = [0.0, -90.0], [43.0, 68.0, 105.0, 116.0], [0.0, 15.6, 17.7, 20.4, 26.5, 36.0]


def _records():
    shape = (len(DIRS), len(MAGS), len(IMPS))
    z = lambda: np.zeros(shape)  # noqa: E731
    f = {k: z() for k in ("step_shift", "time_shortened", "time_extended", "am_request",
                          "shift_step1", "shift_step2", "time_change_step1",
                          "time_change_step2")}
    b = {k: np.zeros(shape, bool) for k in ("fell", "detected", "diverged",
                                            "fall_motion_completed")}
    f["am_request"][:] = 0.002  # (the unpushed loop's own request: below it nothing counts)
    at = lambda d, m, i: (DIRS.index(d), MAGS.index(m), IMPS.index(i))  # noqa: E731
    # 105 N / 20.4 N s forward: the landing moved 11 cm, nothing else
    f["step_shift"][at(0.0, 105.0, 20.4)] = f["shift_step1"][at(0.0, 105.0, 20.4)] = 0.11
    # 68 N / 26.5 N s: moved, shortened by 0.1 s and 3 cm of AM requested
    c = at(0.0, 68.0, 26.5)
    f["step_shift"][c] = f["shift_step1"][c] = 0.10
    f["time_shortened"][c], f["time_change_step1"][c] = 0.1, -0.1
    f["am_request"][c] = 0.03
    # 116 N / 36 N s: detected, fell, crouched
    c = at(0.0, 116.0, 36.0)
    b["fell"][c] = b["detected"][c] = b["fall_motion_completed"][c] = True
    # right 43 N: step 1 extended by 0.3 s, step 2 shortened by 0.2 s
    c = at(-90.0, 43.0, 15.6)
    f["time_extended"][c], f["time_change_step1"][c] = 0.3, 0.3
    f["time_shortened"][c], f["time_change_step2"][c] = 0.2, -0.2
    dims = ("direction", "magnitude", "impulse")
    return xr.Dataset({k: (dims, v) for k, v in {**f, **b}.items()},
                      coords=dict(direction=DIRS, magnitude=MAGS, impulse=IMPS),
                      attrs={"dt_s": 0.002})


def test_push_table_reads_each_paper_push_off_its_cell():
    rows = {r["label"]: r for r in paper.push_table(_records())}
    assert list(rows) == [p.label for p in paper.PAPER_PUSHES]
    assert rows["forward 68 N / 17.7 N s"]["strategies"] == "ZMP only"
    assert rows["forward 68 N / 17.7 N s"]["outcome"] == "recovered"
    assert rows["forward 105 N / 20.4 N s"]["strategies"] == "position"
    assert rows["forward 105 N / 20.4 N s"]["shift_step1"] == pytest.approx(0.11)
    assert rows["forward 68 N / 26.5 N s"]["strategies"] == "position + timing + AM"
    assert rows["forward 116 N / 36.0 N s"]["outcome"] == "fall motion completed"
    side = rows["right 43 N / 15.6 N s"]
    assert (side["time_change_step1"], side["time_change_step2"]) == pytest.approx((0.3, -0.2))
    assert side["strategies"] == "timing"
    text = paper.push_table_markdown(_records())
    assert "| right 43 N / 15.6 N s | step 1 time extended, step 2 shortened | timing | " \
           "0.0 cm / +300 ms | 0.0 cm / -200 ms |" in text
    # the thresholds above the unpushed cells (2 mm of request there), as the map's
    th = results.engagement_thresholds(_records())
    assert th["am_request"] == pytest.approx(0.007)
    assert "am_request > 7.0 mm" in text


def test_pushes_outside_the_grid_are_left_out_and_a_grid_without_the_axes_is_an_error():
    ds = _records().sel(direction=[0.0], magnitude=[68.0])
    assert [r["label"] for r in paper.push_table(ds)] == ["forward 68 N / 17.7 N s",
                                                           "forward 68 N / 26.5 N s"]
    with pytest.raises(ArgumentError, match=r"without the axes \['magnitude'\]"):
        paper.push_table(ds.isel(magnitude=0, drop=True))
    # another axis: one of its values at a time (a length-1 axis is fine)
    two = xr.concat([_records(), _records()], dim=xr.DataArray([0.3, 0.7], dims="phase",
                                                               name="phase"))
    with pytest.raises(ArgumentError, match=r"more axes than .*\['phase'\]"):
        paper.push_table(two)
    assert len(paper.push_table(two.isel(phase=[1]))) == len(paper.PAPER_PUSHES)


def _spec(impulses):
    return cj.load_spec({
        "name": "pp", "robot": "chidori", "plant": "lipm",
        "push": {"shape": "half_sine", "support": "right", "phase": 0.2, "step": 0},
        "axes": {"direction": {"values": DIRS}, "magnitude": {"values": MAGS},
                 "impulse": {"values": impulses}}})


def test_cell_of_is_the_flat_grid_index_of_the_push():
    spec = _spec(IMPS)
    params, push = spec.grid().inputs(np.asarray([paper.cell_of(spec, p)
                                                  for p in paper.PAPER_PUSHES]))
    got = np.stack([np.asarray(push.magnitude), np.asarray(push.impulse)], axis=1)
    want = [(p.peak, p.impulse) for p in paper.PAPER_PUSHES]
    np.testing.assert_allclose(got.reshape(len(want), -1)[:, :2], want, rtol=1e-6)
    with pytest.raises(ArgumentError, match=r"axes.impulse has no value 36.0"):
        paper.cell_of(_spec(IMPS[:-1]), paper.PAPER_PUSHES[3])


def test_plot_push_series_draws_a_recorded_rollout(tmp_path):
    n = 50
    t = np.linspace(0.0, 1.0, n)
    traj = dict(time=t, push_force=np.zeros((n, 3)), cp=np.zeros((n, 2)),
                zmp=np.zeros((n, 2)), zmp_meas=np.zeros((n, 2)), target=np.zeros((n, 2)),
                landed=np.zeros(n, bool), t_land=np.ones(n), t_step=t,
                tau_cmd=np.zeros((n, 2)), tau_meas_f=np.zeros((n, 2)))
    paths = paper.plot_push_series(traj, tmp_path / "a" / "push", title="x", axis=1)
    assert paths == [tmp_path / "a" / "push.png"] and paths[0].stat().st_size > 10_000
    del traj["tau_meas_f"]
    with pytest.raises(ArgumentError, match="tau_meas_f"):
        paper.plot_push_series(traj, tmp_path / "b", title="x")
