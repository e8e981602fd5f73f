"""Bringing your own robot: the search path, robot paths in sweep specs, and
``capjax robot check`` on the shipped robots, a broken copy and a menagerie-style MJCF.

No rollouts: everything here loads MJCF files (well under a second each).
"""

import re
import shutil
from pathlib import Path

import mujoco
import numpy as np
import pytest

from capjax import cli, robots, sweep
from capjax.errors import ConfigError, RobotModelError

CHIDORI = robots.ROBOTS_DIR / "chidori"

LIPM_SPEC = """
name = "mine"
robot = "{robot}"
[simulation]
dt = 0.01
duration = 2.0
[axes]
impulse = {{values = [5.0]}}
"""


def _copy_chidori(dest: Path, name: str = "mybot") -> Path:
    """chidori's directory copied to ``dest/name`` (spec renamed): a user's robot."""
    d = dest / name
    shutil.copytree(CHIDORI, d)
    spec = d / "spec.toml"
    spec.write_text(spec.read_text().replace('name = "chidori"', f'name = "{name}"'))
    return d


def _check(capsys, path) -> tuple[int, str]:
    rc = cli.main(["robot", "check", str(path)])
    return rc, capsys.readouterr().out


def _line(out: str, item: str) -> str:
    pat = rf"(PASS|FAIL|WARN)\s+{re.escape(item)}\s"
    (line,) = [ln for ln in out.splitlines() if re.match(pat, ln)]
    return line


# ---- finding robots -------------------------------------------------------------------------

def test_robot_path_env_is_searched_before_the_packaged_robots(tmp_path, monkeypatch):
    extra = tmp_path / "mine"
    _copy_chidori(extra, "mybot")
    # a robot named like a packaged one shadows it
    _copy_chidori(extra, "jaxon")
    other = tmp_path / "empty"
    other.mkdir()
    monkeypatch.setenv("CAPJAX_ROBOT_PATH", f"{other}{robots.os.pathsep}{extra}")
    assert {"mybot", "chidori", "jaxon"} <= set(robots.available_robots())
    assert robots.resolve_robot("mybot") == extra / "mybot" / "spec.toml"
    assert robots.resolve_robot("jaxon") == extra / "jaxon" / "spec.toml"
    assert robots.resolve_robot("chidori") == CHIDORI / "spec.toml"
    assert robots.load_robot("mybot").name == "mybot"
    with pytest.raises(RobotModelError) as e:
        robots.load_robot("asimo")
    msg = str(e.value)  # says where it looked
    assert "CAPJAX_ROBOT_PATH" in msg and str(extra) in msg and str(other) in msg
    assert str(robots.ROBOTS_DIR) in msg and "mybot" in msg
    # a sweep spec names it like a packaged robot
    assert sweep.load_spec(LIPM_SPEC.format(robot="mybot")).robot == "mybot"


def test_sweep_spec_robot_by_path_relative_to_the_spec_file(tmp_path, monkeypatch):
    studies = tmp_path / "studies"
    studies.mkdir()
    bot = _copy_chidori(tmp_path, "mybot")
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # relative paths are the spec file's, not the cwd's
    for i, ref in enumerate(("../mybot", "../mybot/spec.toml", str(bot))):
        f = studies / f"s{i}.toml"
        f.write_text(LIPM_SPEC.format(robot=ref))
        s = sweep.load_spec(f)
        assert Path(s.robot).resolve() in (bot, bot / "spec.toml"), s.robot
        assert robots.load_robot(s.robot).name == "mybot"
    # a robot directory beside the spec, written as a bare name
    shutil.copytree(bot, studies / "bot2")
    f = studies / "s_bare.toml"
    f.write_text(LIPM_SPEC.format(robot="bot2"))
    assert Path(sweep.load_spec(f).robot) == studies / "bot2"
    # the full-body plant takes its model (and defaults) from the user's robot
    f = studies / "mjx.toml"
    f.write_text(LIPM_SPEC.format(robot="../mybot").replace("dt = 0.01\n", "").replace(
        'robot = "../mybot"', 'robot = "../mybot"\nplant = "mjx"'))
    s = sweep.load_spec(f)
    assert s.plant == "mjx" and Path(s.robot) == bot
    assert s.params.com_height == pytest.approx(robots.load_robot(bot).model_com_height, abs=1e-3)


def test_bad_robot_references_name_the_field_and_where_it_looked(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(LIPM_SPEC.format(robot="./nobot"))
    with pytest.raises(ConfigError, match=r"robot: robot path '.*nobot'.*does not exist") as e:
        sweep.load_spec(f)
    assert str(tmp_path / "nobot") in str(e.value)
    (tmp_path / "emptybot").mkdir()
    f.write_text(LIPM_SPEC.format(robot="./emptybot"))
    with pytest.raises(ConfigError, match="holds no spec.toml"):
        sweep.load_spec(f)
    f.write_text(LIPM_SPEC.format(robot="asimo"))
    with pytest.raises(ConfigError, match="unknown robot 'asimo'.*CAPJAX_ROBOT_PATH.*chidori"):
        sweep.load_spec(f)
    with pytest.raises(ConfigError, match="robot = 3 must be a robot name"):
        sweep.load_spec({"robot": 3, "axes": {"impulse": {"values": [1.0]}}})
    with pytest.raises(RobotModelError, match="is not a spec.toml"):
        robots.resolve_robot(CHIDORI / "chidori.xml")


# ---- capjax robot check ---------------------------------------------------------------------

@pytest.mark.parametrize("what", ["chidori", "jaxon", str(CHIDORI), str(CHIDORI / "chidori.xml")])
def test_check_passes_the_shipped_robots(capsys, what):
    rc, out = _check(capsys, what)
    assert rc == 0, out
    assert "FAIL" not in out and "WARN" not in out
    for item in ("left leg joints", "position servos", "left sole contacts", "sensors.gyro",
                 "floor-touching geoms", "mass", "load_robot"):
        assert _line(out, item).startswith("PASS")


def test_check_names_what_a_broken_copy_lacks(tmp_path, capsys):
    d = _copy_chidori(tmp_path)
    xml = d / "chidori.xml"
    s = xml.read_text()
    s = s.replace('<position name="l_knee" joint="l_knee" class="knee"/>',
                  '<motor name="l_knee" joint="l_knee" ctrlrange="-1 1" gear="300"/>')
    s = re.sub(r'\s*<geom name="r_sole_fl"[^>]*/>', "", s)             # 3 sole spheres
    s = s.replace('<accelerometer name="imu_acc" site="imu"/>', "")
    s = s.replace('<geom type="capsule" size="0.05" fromto="0 0 -0.03 0 0 -0.27" mass="5.0"/>',
                  '<geom name="l_thigh_col" type="capsule" size="0.05" fromto="0 0 -0.03 0 0 '
                  '-0.27" mass="5.0" contype="0" conaffinity="1"/>', 1)  # touches the floor
    xml.write_text(s)
    spec = d / "spec.toml"
    t = spec.read_text().replace('push = "push_point"', "").replace("mass = 67.0", "mass = 80.0")
    t = t.replace("l_knee = 0.55", "l_knee = 3.0")
    t = t.replace('"l_knee", "l_ankle_pitch", "l_ankle_roll"]',
                  '"l_ankle_pitch", "l_knee", "l_ankle_roll"]')
    spec.write_text(t)
    rc, out = _check(capsys, d)
    assert rc == 1, out
    ln = _line(out, "spec.toml fields")
    assert ln.startswith("FAIL") and "sites.push" in ln
    ln = _line(out, "position servos")
    assert ln.startswith("FAIL") and "motor (torque): l_knee" in ln
    assert '<position name="l_knee" joint="l_knee"' in out  # the replacement, as a hint
    ln = _line(out, "right sole contacts")
    assert ln.startswith("WARN") and "3 geoms" in ln
    ln = _line(out, "floor-touching geoms")
    assert ln.startswith("FAIL") and "l_thigh_col (l_thigh)" in ln
    assert _line(out, "sensors.accelerometer").startswith("FAIL")
    assert "'imu_acc' is not in the MJCF" in out
    ln = _line(out, "[nominal] posture")
    assert ln.startswith("FAIL") and "l_knee = 3.0 outside [0.1, 2.6]" in ln
    ln = _line(out, "mass")
    assert ln.startswith("FAIL") and "67.00 kg, spec 80 kg" in ln
    ln = _line(out, "left leg joints")  # knee and ankle pitch swapped in the list
    assert ln.startswith("WARN") and "knee=l_ankle_pitch" in ln
    assert _line(out, "right leg joints").startswith("PASS")
    assert not re.search(r"^\w+\s+load_robot", out, re.M)  # not tried while something fails
    assert out.strip().splitlines()[-1].startswith("FAIL: ")


MENAGERIE_STYLE = """
<mujoco model="mesh_bot">
  <compiler angle="radian"/>
  <asset>
    <mesh name="foot" vertex="-0.1 -0.05 -0.03  0.12 -0.05 -0.03  0.12 0.05 -0.03  -0.1 0.05 -0.03
                               -0.1 -0.05 0.0  0.12 -0.05 0.0  0.12 0.05 0.0  -0.1 0.05 0.0"/>
  </asset>
  <worldbody>
    <geom name="ground" type="plane" size="5 5 0.1"/>
    <body name="base" pos="0 0 0.9">
      <freejoint/>
      <geom type="box" size="0.1 0.15 0.1" mass="10"/>
      {legs}
    </body>
  </worldbody>
  <actuator>{motors}</actuator>
</mujoco>
"""
LEG = """
      <body name="{s}_hip_y" pos="0 {y} -0.1"><joint name="{s}_hip_yaw" axis="0 0 1" range="-1 1"/>
       <geom type="sphere" size="0.03" mass="1"/>
       <body name="{s}_hip_r"><joint name="{s}_hip_roll" axis="1 0 0" range="-1 1"/>
        <geom type="sphere" size="0.03" mass="1"/>
        <body name="{s}_thigh"><joint name="{s}_hip_pitch" axis="0 1 0" range="-2 1"/>
         <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.04" mass="4"/>
         <body name="{s}_shin" pos="0 0 -0.35"><joint name="{s}_knee" axis="0 1 0" range="0 2.5"/>
          <geom type="capsule" fromto="0 0 0 0 0 -0.35" size="0.035" mass="3"/>
          <body name="{s}_ankle" pos="0 0 -0.35">
           <joint name="{s}_ankle_pitch" axis="0 1 0" range="-1 1"/>
           <geom type="sphere" size="0.02" mass="0.5"/>
           <body name="{s}_foot_link"><joint name="{s}_ankle_roll" axis="1 0 0" range="-0.5 0.5"/>
            <geom type="mesh" mesh="foot" pos="0 0 -0.05" mass="1"/>
           </body></body></body></body></body></body>"""


def _menagerie_xml() -> str:
    joints = [f"{s}_{j}" for s in "lr" for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee",
                                                   "ankle_pitch", "ankle_roll")]
    return MENAGERIE_STYLE.format(
        legs=LEG.format(s="l", y=0.1) + LEG.format(s="r", y=-0.1),
        motors="".join(f'<motor name="{j}" joint="{j}" ctrlrange="-1 1" gear="100"/>'
                       for j in joints))


def test_check_guides_a_menagerie_style_model(tmp_path, capsys):
    xml = _menagerie_xml()
    f = tmp_path / "mesh_bot.xml"
    f.write_text(xml)
    rc, out = _check(capsys, f)
    assert rc == 1
    assert _line(out, "spec.toml").startswith("FAIL")            # capjax needs one
    assert "'l_foot_link'" in _line(out, "left foot")               # found by geometry
    assert "'r_foot_link'" in _line(out, "right foot")
    assert _line(out, "left leg joints").startswith("PASS")         # 6 hinges, z x y y y x
    ln = _line(out, "position servos")
    assert ln.startswith("FAIL") and "12 of 12" in ln and "motor (torque)" in ln
    assert out.count("<position name=") == 12 and 'forcerange="-100 100"' in out
    # mesh feet and every other geom collide by default (contype = conaffinity = 1)
    assert _line(out, "self-collision").startswith("FAIL")
    assert _line(out, "mesh collisions").startswith("WARN")
    ln = _line(out, "left sole contacts")
    assert ln.startswith("WARN") and "mesh" in ln
    # the hint: 4 spheres at the corners of the foot mesh's box, flush with its bottom
    m = mujoco.MjModel.from_xml_string(xml)
    hint = robots.sole_snippet(m, "l_foot_link")
    assert hint.count('type="sphere"') == 4 and 'name="l_sole"' in hint
    assert 'pos="0.1200 0.0500 -0.0700"' in hint and 'pos="-0.1000 -0.0500 -0.0700"' in hint
    assert 'pos="0.0100 0.0000 -0.0800"' in hint  # the sole site: bottom face centre
    assert _line(out, "IMU sensors").startswith("FAIL")
    assert _line(out, "floor").startswith("PASS")
    # a hip in the order pitch, roll, yaw from the pelvis (as some commercial robots): the
    # roles are told apart by the axes, the order warned about, the spec's list suggested
    swapped = xml.replace('_hip_yaw" axis="0 0 1"', '_hip_yaw" axis="0 1 0"').replace(
        '_hip_pitch" axis="0 1 0"', '_hip_pitch" axis="0 0 1"')
    f.write_text(swapped)
    rc, out = _check(capsys, f)
    ln = _line(out, "left leg joints")
    assert ln.startswith("WARN") and "hip_yaw=l_hip_pitch(+z)" in ln and "kinematic order" in ln
    assert 'joints.left_leg = ["l_hip_pitch", "l_hip_roll", "l_hip_yaw", "l_knee"' in out


def test_convert_drafts_a_robot_that_passes_the_check(tmp_path, capsys):
    # pitch-roll-yaw hips (as the G1), torque motors, mesh feet, no IMU, no site
    xml = _menagerie_xml().replace('_hip_yaw" axis="0 0 1"', '_hip_yaw" axis="0 1 0"').replace(
        '_hip_pitch" axis="0 1 0"', '_hip_pitch" axis="0 0 1"')
    f = tmp_path / "src" / "mesh_bot.xml"
    f.parent.mkdir()
    f.write_text(xml)
    out = tmp_path / "mybot"
    rc = cli.main(["robot", "convert", str(f), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "FAIL" not in text and _line(text, "load_robot").startswith("PASS")
    r = robots.load_robot(out)
    assert r.name == "mybot" and r.left_leg[:3] == ("l_hip_pitch", "l_hip_roll", "l_hip_yaw")
    m = r.mj_model
    # servos: kp = 150 Nm/rad/kg x mass x the role's share, the motors' force limits
    kp = {m.actuator(a).name: m.actuator_gainprm[a, 0] for a in range(m.nu)}
    assert kp["l_knee"] == 150 * 31 and kp["l_hip_pitch"] == 0.3 * 150 * 31  # a yaw joint
    assert np.allclose(m.actuator_forcerange[:, 1], 100.0)
    assert r.nominal_posture["l_knee"] == 0.5 and r.sole.front == pytest.approx(0.11)
    # the soles now stand on the floor: 4 contacts each at the nominal posture
    d = mujoco.MjData(m)
    d.qpos[:] = r.qpos0
    mujoco.mj_forward(m, d)
    feet = [m.geom_bodyid[d.contact.geom[i]].max() for i in range(d.ncon)]
    ids = [m.body(b).id for b in r.sole_bodies]
    assert sorted(feet) == sorted([ids[0]] * 4 + [ids[1]] * 4)
    # and a sweep spec takes it by path
    spec = tmp_path / "s.toml"
    spec.write_text(LIPM_SPEC.format(robot="./mybot"))
    assert Path(sweep.load_spec(spec).robot) == out


def test_readme_servo_gains_are_the_models(capsys):
    # robots/README.md lists kp/kv/force-limit triples; each must be one of the models'
    text = (robots.ROBOTS_DIR / "README.md").read_text()
    para = text[text.index("- Servos"):].split("\n\n")[0]
    triples = {tuple(int(x) for x in t) for t in re.findall(r"(\d+)/(\d+)/(\d+)", para)}
    have = set()
    for r in ("chidori", "jaxon"):
        m = robots.load_robot(r).mj_model
        have |= {(round(m.actuator_gainprm[a, 0]), round(-m.actuator_biasprm[a, 2]),
                  round(m.actuator_forcerange[a, 1])) for a in range(m.nu)}
    assert triples and triples <= have, sorted(triples - have)
    assert len(triples) >= 10
