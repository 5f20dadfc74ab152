"""MyoSuite's models in the CLI: every one in --help, `limbctl model myo:fullbody`, and the one line a
free root with no floor or no contacts gets (issue 19, item 5)."""

from pathlib import Path

import pytest

from limbctl.cli import MYO_MODEL_NAMES, main

FIXTURES = Path(__file__).parent / "fixtures"
FREE_ROOT = (FIXTURES / "free_root_one_muscled_hinge.xml").read_text()


def test_help_names_match_the_model_table():
    pytest.importorskip("mujoco")
    from limbctl.plants.mujoco_model import MYO_MODELS

    assert MYO_MODEL_NAMES == tuple(MYO_MODELS)


@pytest.mark.parametrize("argv", [["animate", "--help"], ["model", "--help"]])
def test_help_lists_every_myosuite_model(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    for name in MYO_MODEL_NAMES:
        assert f"myo:{name}" in text, name


def test_model_says_when_a_free_root_has_no_floor(tmp_path, capsys):
    xml = tmp_path / "no_floor.xml"
    xml.write_text(FREE_ROOT.replace('<geom name="floor" type="plane" size="2 2 0.1"/>', ""))
    assert main(["model", str(xml)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("no floor")]
    assert len(lines) == 1 and "'root'" in lines[0]


def test_model_says_when_nothing_touches_the_floor(tmp_path, capsys):
    xml = tmp_path / "no_contacts.xml"
    xml.write_text(FREE_ROOT.replace('<option ', '<default><geom contype="0" conaffinity="0"/></default>\n  <option ')
                   .replace('type="plane" size="2 2 0.1"', 'type="plane" size="2 2 0.1" contype="1" conaffinity="1"'))
    assert main(["model", str(xml)]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("no contacts")]
    assert len(lines) == 1 and "floor" in lines[0]


def test_model_is_silent_when_the_free_root_stands(tmp_path, capsys):
    xml = tmp_path / "standing.xml"
    xml.write_text(FREE_ROOT)
    assert main(["model", str(xml)]) == 0
    out = capsys.readouterr().out
    assert "no floor" not in out and "no contacts" not in out


def test_model_lists_the_full_body(capsys):
    pytest.importorskip("myo_sim")
    assert main(["model", "myo:fullbody"]) == 0
    out = capsys.readouterr().out
    head = out.splitlines()[0]
    # myo_sim's myofullbody: 123 joints (the free root, 122 hinges and slides), 416 muscles
    assert head.startswith("myo:fullbody (limbctl animate --model): 123 joints") and "416 muscles" in head
    assert "root " in out and "no floor" not in out and "no contacts" not in out
