"""limbctl.plants.floor: a free-root model's floor and contacts, read from the model (MuJoCo's
collision masks, <pair>, <exclude>)."""

import mujoco
import pytest

from limbctl.plants.floor import ground, ground_note


def _model(floor: str = '<geom name="floor" type="plane" size="5 5 0.1"/>', foot: str = "",
           extra: str = "", root: str = "<freejoint name='root'/>") -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(f"""
<mujoco><worldbody>{floor}
  <body name="pelvis" pos="0 0 1">{root}<geom name="trunk" type="capsule" size="0.1 0.3" {foot}/>
    <body name="leg"><joint name="hip" type="hinge"/><geom name="foot" type="sphere" size="0.05" pos="0 0 -0.9" {foot}/>
    </body></body>
</worldbody>{extra}</mujoco>""")


def test_a_free_body_over_a_floor_is_held():
    g = ground(_model())
    assert g.free_roots == ("root",) and g.floors == ("floor",) and g.touching == 2
    assert ground_note(_model()) is None


def test_no_floor_is_one_line():
    note = ground_note(_model(floor=""))
    assert note.startswith("no floor") and "'root'" in note and "\n" not in note


def test_a_floor_nothing_touches_is_one_line():
    note = ground_note(_model(foot='contype="0" conaffinity="0"'))
    assert note.startswith("no contacts") and "floor" in note and "\n" not in note
    # masks that never meet: the floor's contype 1 / conaffinity 1 against the body's 2 / 2
    assert ground_note(_model(foot='contype="2" conaffinity="2"')).startswith("no contacts")


def test_an_explicit_pair_or_an_exclude_decides():
    silent = 'contype="0" conaffinity="0"'
    assert ground_note(_model(foot=silent, extra='<contact><pair geom1="floor" geom2="foot"/></contact>')) is None
    # the world-pelvis and world-leg exclusions remove every contact with the floor
    excl = '<contact><exclude body1="world" body2="pelvis"/><exclude body1="world" body2="leg"/></contact>'
    assert ground(_model(extra=excl)).touching == 0


def test_a_welded_model_needs_no_floor():
    assert ground_note(_model(floor="", root="")) is None


@pytest.mark.parametrize("name", ["legs", "fullbody"])
def test_myosuite_free_root_models_stand_on_their_floor(name):
    pytest.importorskip("myo_sim")
    from limbctl.plants.mujoco_model import load_mjmodel

    m = load_mjmodel(f"myo:{name}")
    g = ground(m)
    assert g.free_roots == ("root",) and "floor" in g.floors and g.touching > 0
    assert ground_note(m) is None
