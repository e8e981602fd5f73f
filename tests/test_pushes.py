"""Several pushes per rollout and the push point (issue 19): closed forms on the LIPM,
the full body's push wrench as a pure function, spec parsing and its errors, a tiny LIPM
sweep over the second push, and ONE compiled full-body rollout (two cells, 0.6 s).
"""

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import capjax as cj
from capjax import sweep
from capjax.errors import ArgumentError, ConfigError
from capjax.plants.lipm import LipmConfig, simulate, simulate_batch
from capjax.params import as_pushes
from capjax.push import push_force

DT = 0.005


_SIM = jax.jit(simulate, static_argnums=3)  # (one compile per push structure and config)


def _lipm(push):
    """Records and trajectory of one float64 3 s LIPM rollout (x64 on for it). Every test
    here gives each push its profile leaves, so the file compiles three programs: one
    Push, a 1-tuple and a 2-tuple."""
    cfg = LipmConfig(duration=3.0, record_trajectory=True, dtype="float64")
    with jax.enable_x64(True):
        push = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), push)
        rec, traj = _SIM(cj.ControllerParams(), cj.GaitParams(), push, cfg)
        return ({k: np.asarray(v) for k, v in vars(rec).items()},
                {k: np.asarray(v) for k, v in traj.items()})


def _p(mag, onset, duration=0.1, direction=0.0, shape=0.0, ramp=0.25, **kw):
    return cj.Push(magnitude=mag, direction=direction, onset=onset, duration=duration,
                   shape=shape, ramp=ramp, **kw)


# ---- pure functions -----------------------------------------------------------------------

def test_two_pushes_give_the_sum_of_their_impulses():
    a = _p(120.0, 0.2123, 0.17, 0.4, shape=1.0)
    b = _p(80.0, 0.3011, 0.25, 2.0, shape=2.0, ramp=0.3)
    t = jnp.arange(0.0, 1.0, DT)
    with jax.enable_x64(True):
        f = np.asarray(jax.vmap(lambda tt: push_force((a, b), tt, DT))(t))
        fa = np.asarray(jax.vmap(lambda tt: push_force(a, tt, DT))(t))
        fb = np.asarray(jax.vmap(lambda tt: push_force(b, tt, DT))(t))
    expect = sum(float(q.impulse) * np.array([np.cos(q.direction), np.sin(q.direction)])
                 for q in (a, b))
    np.testing.assert_allclose(f.sum(axis=0) * DT, expect, atol=1e-10)
    np.testing.assert_array_equal(f, fa + fb)  # the sum, tick by tick
    assert np.abs(fa).sum() > 0 and np.abs(fb).sum() > 0


def test_as_pushes_refuses_what_is_not_pushes():
    assert as_pushes(cj.Push()) == (cj.Push(),)
    for bad in ((), [cj.Push(), 3.0], 5.0):
        with pytest.raises(ArgumentError, match="Push or a non-empty tuple"):
            as_pushes(bad)


# ---- the LIPM -----------------------------------------------------------------------------

def test_one_push_alone_in_a_tuple_or_with_a_zero_push_is_bit_identical():
    p = _p(150.0, 1.05, 0.12, 0.7, shape=1.0)
    rec, traj = _lipm(p)
    for other in ((p,), (p, _p(0.0, 1.5, 0.2, 2.0))):
        r2, t2 = _lipm(other)
        for k in rec:
            np.testing.assert_array_equal(rec[k], r2[k], err_msg=k)
        for k in ("com", "com_vel", "cp", "zmp", "force"):
            np.testing.assert_array_equal(traj[k], t2[k], err_msg=k)
    assert rec["margin"] == rec["margin"] and np.abs(traj["force"]).max() > 100.0


def test_a_push_split_into_two_halves_moves_the_lipm_as_the_whole_push():
    whole = _p(140.0, 1.0, 0.2, 0.5)
    halves = (_p(140.0, 1.0, 0.1, 0.5), _p(140.0, 1.1, 0.1, 0.5))
    _, tw = _lipm(whole)
    _, th = _lipm(halves)
    np.testing.assert_allclose(th["force"], tw["force"], atol=1e-9)
    np.testing.assert_allclose(th["com"], tw["com"], atol=1e-9)
    np.testing.assert_allclose(th["cp"], tw["cp"], atol=1e-9)
    # (not a vacuous match: the push moved the COG, and one half alone moves it less)
    _, t1 = _lipm(halves[0])
    assert np.abs(th["com"] - t1["com"]).max() > 1e-3


def test_records_count_from_the_first_push_of_the_tuple():
    early, late = _p(60.0, 1.0, 0.1, 1.2), _p(60.0, 2.6, 0.1, -1.2)
    r_el, t_el = _lipm((early, late))
    r_le, t_le = _lipm((late, early))
    r_e, _ = _lipm(early)
    r_l, _ = _lipm(late)
    np.testing.assert_array_equal(t_el["com"], t_le["com"])  # the same forces either way
    assert r_el["push_step"] == r_e["push_step"] and r_le["push_step"] == r_l["push_step"]
    assert r_e["push_step"] != r_l["push_step"]


def test_bad_pushes_in_a_tuple_are_errors_naming_the_push():
    p, g = cj.ControllerParams(), cj.GaitParams()
    cfg = LipmConfig(duration=2.0)
    with pytest.raises(ConfigError, match=r"push\[1\] \(push 2 of 2\): Push.magnitude"):
        simulate(p, g, (_p(10.0, 0.5), _p(-5.0, 0.7)), cfg)
    with pytest.raises(ConfigError, match=r"push\[1\]\.onset = 2.5 s must be before the end"):
        simulate(p, g, (_p(10.0, 0.5), _p(5.0, 2.5)), cfg)
    with pytest.raises(ConfigError, match=r"Push.point = 0.5 must be a whole number"):
        simulate(p, g, _p(10.0, 0.5, point=0.5), cfg)
    with pytest.raises(ArgumentError, match="Push or a non-empty tuple"):
        simulate(p, g, (), cfg)
    arr = lambda n, v: cj.Push(*(np.full(n, x) for x in (1.0, 0.0, v, 0.1, 1.0)))
    two = (arr(3, 0.5), arr(2, 0.7))
    with pytest.raises(ArgumentError, match=r"pushes\[1\]\.magnitude has 2"):
        simulate_batch(p, g, two, cfg)


# ---- the full body's push wrench (a pure function: no rollout compiled) -------------------

@pytest.fixture(scope="module")
def chidori():
    with jax.enable_x64(False):
        from capjax.plants import mjx as pm
        plant = pm.MjxPlant("chidori")
    return plant


def _wrench(plant, push, com=(0.0, 0.0, 0.7), time=0.25):
    from capjax.plants import mjx as pm
    c = types.SimpleNamespace(push=push, dt=0.005, push_site=plant.push_site,
                              torso=plant.torso, point_sites=jnp.asarray(plant.point_sites),
                              point_bodies=jnp.asarray(plant.point_bodies))
    e = types.SimpleNamespace(com=jnp.asarray(com, jnp.float32))
    with jax.enable_x64(False):
        w = pm.push_wrench(c, plant.d0, e, jnp.float32(time))
    return jax.tree_util.tree_map(np.asarray, w)


def _f32(**kw):
    return cj.Push(**{k: jnp.float32(v) for k, v in kw.items()})


def test_push_points_of_the_robots(chidori):
    assert chidori.push_points == ("torso", "pelvis")
    r = chidori.robot
    assert chidori.point_bodies.tolist() == [r.body_id["torso"], r.body_id["pelvis"]]
    assert chidori.point_index("pelvis") == 1
    with pytest.raises(ConfigError, match=r"'belly' is not a push point of robot 'chidori': "
                                          r"allowed points are 'torso', 'pelvis'"):
        chidori.point_index("belly")
    from capjax.robots import push_point_names
    assert push_point_names("jaxon") == ("torso", "pelvis")


def test_a_lone_push_at_the_torso_point_is_todays_wrench(chidori):
    base = dict(magnitude=200.0, direction=0.3, onset=0.2, duration=0.1, height=1.0)
    today = _wrench(chidori, _f32(**base))
    for other in ((_f32(**base),), _f32(**base, point=0.0),
                  (_f32(**base), _f32(**{**base, "magnitude": 0.0}))):
        w = _wrench(chidori, other)
        for a, b in zip(today, w):
            np.testing.assert_array_equal(a, b)
    assert np.abs(today.xfrc[chidori.torso, :3]).max() > 100.0


def test_the_point_picks_the_body_and_a_higher_point_a_larger_pitch_torque(chidori):
    com = np.array([0.01, -0.02, 0.7])
    fx = 200.0  # forward: the pitch torque about the COG is fx (z - com_z)
    w_t = _wrench(chidori, _f32(magnitude=fx, direction=0.0, onset=0.2, duration=0.1,
                                height=1.0, point=0.0), com)
    w_p = _wrench(chidori, _f32(magnitude=fx, direction=0.0, onset=0.2, duration=0.1,
                                height=0.8, point=1.0), com)
    pelvis, torso = chidori.point_bodies[1], chidori.point_bodies[0]
    np.testing.assert_allclose(w_p.xfrc[pelvis, :3], [fx, 0.0, 0.0], rtol=1e-6)
    assert not np.any(np.delete(w_p.xfrc, pelvis, axis=0))  # no other body is pushed
    assert not np.any(np.delete(w_t.xfrc, torso, axis=0))
    np.testing.assert_allclose(w_t.tau_push, [0.0, fx * (1.0 - 0.7)], atol=1e-3)
    np.testing.assert_allclose(w_p.tau_push, [0.0, fx * (0.8 - 0.7)], atol=1e-3)
    assert w_t.tau_push[1] > w_p.tau_push[1] > 0
    # the body torque is about the body's own COM, at the site's x, y
    site = np.asarray(chidori.d0.site_xpos)[chidori.point_sites[1]]
    r = np.array([site[0], site[1], 0.8]) - np.asarray(chidori.d0.xipos)[pelvis]
    np.testing.assert_allclose(w_p.xfrc[pelvis, 3:], np.cross(r, [fx, 0, 0]), atol=1e-3)
    # two pushes at two points: the sum of each alone
    both = _wrench(chidori, (_f32(magnitude=fx, direction=0.0, onset=0.2, duration=0.1,
                                  height=1.0, point=0.0),
                             _f32(magnitude=fx, direction=0.0, onset=0.2, duration=0.1,
                                  height=0.8, point=1.0)), com)
    np.testing.assert_allclose(both.xfrc, w_t.xfrc + w_p.xfrc, atol=1e-4)
    np.testing.assert_allclose(both.tau_push, w_t.tau_push + w_p.tau_push, atol=1e-4)


def test_a_batched_point_scatters_into_each_cells_body(chidori):
    push = cj.Push(magnitude=jnp.full(2, 100.0), direction=jnp.zeros(2), onset=jnp.full(2, 0.2),
                   duration=jnp.full(2, 0.1), height=jnp.full(2, 0.9),
                   point=jnp.asarray([1.0, 0.0]))
    w = jax.vmap(lambda q: _wrench_traced(chidori, q))(push)
    xf = np.asarray(w.xfrc)
    pelvis, torso = chidori.point_bodies[1], chidori.point_bodies[0]
    assert xf[0, pelvis, 0] == pytest.approx(100.0) and xf[0, torso, 0] == 0.0
    assert xf[1, torso, 0] == pytest.approx(100.0) and xf[1, pelvis, 0] == 0.0


def _wrench_traced(plant, push):
    from capjax.plants import mjx as pm
    c = types.SimpleNamespace(push=push, dt=0.005, push_site=plant.push_site,
                              torso=plant.torso, point_sites=jnp.asarray(plant.point_sites),
                              point_bodies=jnp.asarray(plant.point_bodies))
    e = types.SimpleNamespace(com=jnp.asarray([0.0, 0.0, 0.7], jnp.float32))
    return pm.push_wrench(c, plant.d0, e, jnp.float32(0.25))


# ---- specs ----------------------------------------------------------------------------------

SPEC = """
plant = "lipm"
[simulation]
duration = 3.5
[push]
magnitude = 100
duration = 0.1
phase = 0.3
{first}
[push.2]
magnitude = 50
onset = 2.2
direction = 90
{second}
[axes]
{axes}
"""


def _spec(first="", second="", axes="direction = {values = [0, 90]}", more=""):
    return sweep.load_spec(SPEC.format(first=first, second=second, axes=axes) + more)


def test_spec_with_a_second_push_and_points():
    s = _spec(first='point = "pelvis"\nheight = 0.8', axes="push.2.magnitude = {values = [0, 80]}\n"
              "point = {values = [\"torso\", \"pelvis\"]}")
    assert s.n_pushes == 2 and s.push["magnitude"] == 100.0 and s.pushes[1]["onset"] == 2.2
    g = s.grid()
    assert g.dims == ("push.2.magnitude", "point") and g.push_layout == (True, False)
    _, (q1, q2) = g.inputs(np.arange(4))
    np.testing.assert_array_equal(q2.magnitude, [0, 0, 80, 80])
    np.testing.assert_array_equal(q1.point, [0, 1, 0, 1])
    assert q2.point is None and np.all(q2.onset == 2.2) and np.allclose(q2.direction, np.pi / 2)
    assert g.coords()["push.2.magnitude"][2]["long_name"] == "peak push force (push 2)"
    # written and read back: the same spec
    assert sweep.load_spec(s.to_toml()) == s
    # axes written as a quoted name are the same axes
    s2 = _spec(axes='"push.2.magnitude" = {values = [0, 80]}')
    assert s2.grid().dims == ("push.2.magnitude",)


@pytest.mark.parametrize("kw, needle", [
    (dict(axes="push.3.magnitude = {values = [1, 2]}"),
     r"axes.push.3.magnitude: the spec has 2 pushes \(\[push\], \[push.2\]\): add a \[push.3\]"),
    (dict(axes="push.1.magnitude = {values = [1, 2]}"),
     r"first push's axes are the plain names \('magnitude'\)"),
    (dict(axes="push.2.mass = {values = [1, 2]}"), r"push.N.KEY with N = 2, 3"),
    (dict(more="[push.4]\nmagnitude = 3\n"), r"push.2, push.3, ... without gaps"),
    (dict(second="impulse = 3\nduration = 0.1"),
     r"push.2.magnitude, push.2.impulse and push.2.duration are all given"),
    (dict(axes="push.2.duration = {values = [0.1, 0.2]}", second="impulse = 3"),
     r"push 2 is over-determined: push.2.magnitude, push.2.impulse, axes.push.2.duration"),
    (dict(second="colour = 3"), r"unknown key push.2.colour"),
    (dict(second='point = "belly"'),
     r"push.2.point: 'belly' is not a push point of robot 'chidori': allowed points are "
     r"'torso', 'pelvis'"),
    (dict(axes='point = {values = ["torso", "hand"]}'), r"axes.point: 'hand' is not a push point"),
    (dict(second="phase = 0.2"), r"push.2.onset and push.2.phase exclude each other"),
    (dict(axes="push.2.onset = {values = [1, 2]}\npush.2.phase = {values = [0.1]}"),
     r"axes 'push.2.onset' and 'push.2.phase' exclude each other"),
    (dict(axes="push.2.phase = {values = [0.1]}"), r"push.2.onset conflicts with the axes "
                                                   r"\['push.2.phase'\]"),
    (dict(axes="push.2.onset = {values = [1, 4]}"),
     r"push 2 onset 4 s \(axes.push.2.onset = 4 s\) is not before the end"),
    (dict(axes="push.2.magnitude = {values = [-1, 2]}"),
     r"axes.push.2.magnitude: -1 N is negative"),
    (dict(axes="point = {values = [1, 2]}"), r"axes.point: push point 1 must be a name"),
])
def test_bad_multi_push_specs_are_errors_naming_the_field(kw, needle):
    with pytest.raises(ConfigError, match=needle):
        _spec(**kw)


def test_a_push_table_that_is_not_numbered_is_named():
    with pytest.raises(ConfigError, match=r"unknown key push.second.*numbered tables \[push.2\]"):
        sweep.load_spec('plant = "lipm"\n[push]\nmagnitude = 1\n[push.second]\nmagnitude = 2\n'
                        '[axes]\ndirection = {values = [0]}\n')


# ---- a sweep over the second push -----------------------------------------------------------

def test_lipm_sweep_over_the_second_push(tmp_path):
    """A zero second push is the lone push bit for bit (another program: a tuple of two);
    a big one during the recovery step makes it fall."""
    base = ('plant = "lipm"\n[simulation]\ndt = 0.01\nduration = 3.0\n[push]\nimpulse = 25\n'
            'duration = 0.1\nphase = 0.5\n[axes]\ndirection = {values = [0, 90]}\n')
    one = sweep.run_sweep(sweep.load_spec(base), progress=False)
    two = sweep.run_sweep(sweep.load_spec(
        base.replace("[axes]", "[push.2]\nduration = 0.1\nonset = 1.9\n[axes]")
        + "push.2.impulse = {values = [0, 200]}\n"), progress=False)
    assert two.margin.dims == ("direction", "push.2.impulse")
    for k in ("margin", "margin_after_push", "fell", "n_steps", "push_step"):
        np.testing.assert_array_equal(two[k].sel({"push.2.impulse": 0.0}).values,
                                      one[k].values, err_msg=k)
    assert not one.fell.any() and two.fell.sel({"push.2.impulse": 200.0}).all()
    np.testing.assert_allclose(two.push2_impulse.sel({"push.2.impulse": 200.0}), 200.0)


# ---- the one compiled full-body rollout -----------------------------------------------------

def test_full_body_sweep_with_two_pushes_and_a_point_axis():
    """Spec -> grid -> Runner (push_layout (True, True)) -> the MJX rollout: the batched
    point reaches the physics (the two cells differ only in it) and a second push runs."""
    spec = sweep.load_spec("""
robot = "chidori"
plant = "mjx"
[simulation]
duration = 1.0
standing_time = 0.9
[push]
magnitude = 150
duration = 0.1
onset = 0.3
height = 1.0
[push.2]
magnitude = 100
duration = 0.1
onset = 0.6
direction = 90
height = 0.78
point = "pelvis"
[axes]
point = {values = ["torso", "pelvis"]}
""")
    g = spec.grid()
    assert g.push_layout == (True, True)
    ds = sweep.run_sweep(spec, progress=False)
    assert not ds.diverged.any() and not ds.fell.any()
    assert np.all(np.isfinite(ds.margin)) and np.all(np.isfinite(ds.theta_max))
    np.testing.assert_array_equal(ds.push2_onset, [0.6, 0.6])
    # the same pushes but for the first one's body: the robot moved differently
    t, p = (ds.sel(point=k) for k in ("torso", "pelvis"))
    assert any(float(t[k]) != float(p[k]) for k in ("theta_max", "margin", "cmp_offset"))


def test_tune_refuses_several_pushes():
    from capjax.tune import load_tune_spec
    with pytest.raises(ConfigError, match=r"\[push.2\]: capjax tune trains on one push"):
        load_tune_spec('plant = "lipm"\n[push]\nimpulse = 10\n[push.2]\nimpulse = 5\n'
                       '[axes]\ndirection = {values = [0]}\n[tune]\nsteps = 1\n'
                       '[tune.params]\nt_min = {low = 0.3, high = 0.7}\n')


def test_a_bisection_sizes_the_first_push_and_keeps_the_second():
    s = sweep.load_spec('plant = "lipm"\n[simulation]\nduration = 3.5\n[push]\nduration = 0.1\n'
                        'phase = 0.5\n[push.2]\nimpulse = 12\nonset = 2.0\n'
                        '[boundary]\nover = "impulse"\nhigh = 60\n[boundary.axes]\n'
                        'push.2.direction = {values = [0, 90]}\n')
    g = s.boundary_grid()
    _, (q1, q2) = g.inputs(np.arange(2), np.array([10.0, 30.0]))
    np.testing.assert_allclose(q1.impulse, [10.0, 30.0])
    np.testing.assert_allclose(q2.impulse, [12.0, 12.0])
    np.testing.assert_allclose(np.rad2deg(q2.direction), [0.0, 90.0])


def test_a_point_index_beyond_the_robots_points_is_an_error(chidori):
    with pytest.raises(ConfigError, match=r"push\[1\]\.point = 2 must be an index into "
                                          r"chidori's push points: 0 to 1 for 0 'torso', 1 'pelvis'"):
        chidori._check_points((cj.Push(), cj.Push(point=2.0)))
    chidori._check_points(cj.Push(point=1.0))  # (in range: no error)


def test_set_overrides_reach_the_second_push():
    raw = sweep.read_spec(SPEC.format(first="", second="", axes="direction = {values = [0]}"))
    s = sweep.load_spec(sweep.apply_overrides(raw, ["push.2.magnitude=70", "push.2.point=pelvis"]))
    assert s.pushes[1]["magnitude"] == 70.0 and s.grid().push_layout == (False, True)


def test_a_robot_spec_with_bad_push_points_is_named(tmp_path):
    import shutil

    from capjax.errors import RobotModelError
    from capjax.robots import load_robot, push_point_names, resolve_robot
    src = resolve_robot("chidori").parent
    for text, needle in (('[push_points]\ntorso = "no_such_site"\n', r"push_points.torso"),
                         ("[push_points]\n", r"\[push_points\] is empty"),
                         ("[push_points]\ntorso = 3\n", r"push_points.torso = 3 must be a site")):
        d = tmp_path / "bot"
        shutil.rmtree(d, ignore_errors=True)
        shutil.copytree(src, d)
        spec = (d / "spec.toml").read_text()
        start = spec.index("[push_points]")
        end = spec.index("[sensors]")
        (d / "spec.toml").write_text(spec[:start] + text + "\n" + spec[end:])
        with pytest.raises(RobotModelError, match=needle):
            load_robot(d)
    # without the table: one point, "push", at sites.push
    (d / "spec.toml").write_text(spec[:start] + spec[end:])
    assert push_point_names(d) == ("push",)
