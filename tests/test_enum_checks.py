"""Every Enum check has one message (issue 18): ``NAME must be one of A, B, got VALUE``, from
:func:`limbctl.errors.check_enum` (members as users spell them: values, an ``IntEnum``'s lower-case names), one
line, naming the parameter and the allowed values. The older checks each had their own format (``['a', 'b']``
lists, member names in capitals, no value given, ``; got``)."""

import pytest

from limbctl import perturbations
from limbctl.control.controller import Allocation, Linearization
from limbctl.errors import LimbctlError, check_enum, enum_choices, parse_enum
from limbctl.loop.muscle_loop import LawParams, Weights
from limbctl.plants.limb import ElbowParams, ElbowPlant, Integrator
from limbctl.plants.muscle import CurveSet
from limbctl.experiments.mocap_track import TrackConfig
from limbctl.experiments.myo_elbow import MyoElbowConfig
from limbctl.experiments.osu2004 import OsuConfig
from limbctl.reference.fsm import Advance
from limbctl.reference.retarget import RootMode, retarget
from limbctl.reference.targets import ReferenceMode
from limbctl.serve.live import Group
from limbctl.serve.protocol import Op, Refused, parse_command


def test_the_choices_are_spelled_as_users_give_them():
    assert enum_choices(Weights) == "uniform, volume"
    assert enum_choices(Allocation) == "select, pinv"  # an IntEnum: its names, not its kernel codes
    assert parse_enum("allocation", "pinv", Allocation) is Allocation.PINV
    assert parse_enum("advance", "reached", Advance) is Advance.REACHED
    with pytest.raises(LimbctlError, match=r"^advance must be one of time, reached, got 'later'$"):
        parse_enum("advance", "later", Advance)
    with pytest.raises(Refused):  # the page's refusals are the same line
        check_enum("type", "fly", Op, Refused)


CASES = [
    (lambda: LawParams(weights="volumes"), "weights", "volumes", Weights),
    (lambda: LawParams(pair_allocation="pinv"), "pair_allocation", "pinv", Allocation),
    (lambda: LawParams(linearization="planned"), "linearization", "planned", Linearization),
    (lambda: ElbowParams(curves="thelen"), "curves", "thelen", CurveSet),
    (lambda: ElbowPlant(ElbowParams(), 0.5, integrator="euler"), "integrator", "euler", Integrator),
    (lambda: TrackConfig(bvh="clip.bvh", root="free"), "--root", "free", RootMode),
    (lambda: retarget(None, root="free"), "root", "free", RootMode),
    (lambda: MyoElbowConfig(reference="jerk"), "reference", "jerk", ReferenceMode),
    (lambda: OsuConfig(linearizations=(Linearization.MEASURED, "planned")), "linearizations[1]", "planned",
     Linearization),
    (lambda: parse_command('{"type": "fly"}', (), ()), "type", "fly", Op),
    (lambda: parse_command('{"type": "linearization", "mode": "exact"}', (), ()), "mode", "exact", Linearization),
    (lambda: parse_command('{"type": "stiffness", "group": "tail", "value": 1}', (), ()), "group", "tail", Group),
]


@pytest.mark.parametrize("make, name, value, kind", CASES, ids=[c[1] + "-" + c[2] for c in CASES])
def test_each_enum_check_has_check_enums_message(make, name, value, kind):
    with pytest.raises(LimbctlError) as ex:
        make()
    assert str(ex.value) == f"{name} must be one of {enum_choices(kind)}, got {value!r}"


def test_a_perturbation_kind_names_the_spec_the_kinds_and_the_usage():
    with pytest.raises(LimbctlError) as ex:
        perturbations.parse("fly:0.1:0.1:1", 1.0)
    assert str(ex.value) == (f"--perturb 'fly:0.1:0.1:1': kind must be one of pulse, step, push, got 'fly' "
                             f"({perturbations.USAGE})")
