"""The help of the flags ``track`` and ``serve`` share (:func:`limbctl.cli.track.add_ground_contacts`): one
definition, its defaults quoted from the dataclasses that hold them, not copied as text."""

import dataclasses
import re

from limbctl.cli import _build_parser, track
from limbctl.control import contact_points, ground


def _help(parser, command, flag):
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return next(a for a in sub._actions if flag in a.option_strings).help


def test_contacts_help_quotes_point_contacts_defaults(monkeypatch):
    @dataclasses.dataclass(frozen=True)
    class Other(contact_points.PointContacts):
        height: float = 0.042
        speed: float = 0.65
        friction: float = 0.7
        edges: int = 6

    @dataclasses.dataclass(frozen=True)
    class OtherGround(ground.GroundParams):
        contact_track_weight: float = 37.0

    monkeypatch.setattr(contact_points, "PointContacts", Other)
    monkeypatch.setattr(ground, "GroundParams", OtherGround)
    p = _build_parser()
    for command in ("track", "serve"):
        text = _help(p, command, "--contacts")
        assert "within 0.042 m of the floor and slower than 0.65 m/s" in text
        assert "a 6-edge friction pyramid of mu 0.7" in text
        assert "default: 37" in _help(p, command, "--contact-smoothing")
    # past each command's prefix, and without track's note of the analysis configuration's value
    tail = lambda c, f: re.sub(r"; [^;:]*" + re.escape(track.ANALYSIS_NOTE), "", _help(p, c, f).split(": ", 1)[1])  # noqa: E731
    for flag in ("--contacts", "--residual-bound", "--contact-capacity", "--contact-smoothing", "--actuators"):
        assert tail("track", flag) == tail("serve", flag), flag  # one definition


def test_the_ground_flags_own_defaults_are_the_configs():
    """``GROUND_FLAGS`` is the one place the ground flags' own defaults are written: each, read as its flag is
    (``ground_value``), is :class:`ModelTrackConfig`'s default for the field the flag sets, and both commands register
    every flag with default None (the analysis configuration fills those not given, ``analysis_flags``)."""
    from limbctl.experiments.model_track import ModelTrackConfig

    fields = {f.name: f.default for f in dataclasses.fields(ModelTrackConfig)}
    to_field = {**{flag: k for k, flag in track.ANALYSIS_FLAGS.items()}, "--reserves": "reserves_nm"}
    # --wn and --mass are track's own flags (serve has neither; --mass is the avatar's too), the rest the ground's
    assert set(track.GROUND_FLAGS) | {"--wn", "--mass"} == set(to_field)
    for flag in to_field:
        assert track.ground_value(flag, track.own_default(flag)) == fields[to_field[flag]], flag
    p = _build_parser()
    for command in ("track", "serve"):
        sub = next(a for a in p._actions if a.dest == "command").choices[command]
        for flag, (attr, _) in track.GROUND_FLAGS.items():
            action = next(a for a in sub._actions if flag in a.option_strings)
            assert (action.dest, action.default) == (attr, None), (command, flag)
