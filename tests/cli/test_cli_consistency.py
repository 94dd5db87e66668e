"""Issue 15, CLI consistency: every option has help and shows its default, ``-v``/``-q`` work
after the subcommand, old spellings still work with a warning."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

from eyesky.cli._args import Deprecated, subparsers
from eyesky.cli.main import build_parser, main

PARSER = build_parser()
EVERY = [("eyesky", PARSER), *((p.prog, p) for p in subparsers(PARSER))]


def _options(p: argparse.ArgumentParser) -> list[argparse.Action]:
    return [
        a
        for a in p._actions
        if not isinstance(a, argparse._HelpAction | argparse._VersionAction)
        and not isinstance(a, argparse._SubParsersAction)
    ]


def test_the_walk_reaches_every_subcommand_and_nested_ones():
    progs = {prog for prog, _ in EVERY}
    for name in ("run", "track", "eval", "simulate", "import", "export", "bench localization"):
        assert f"eyesky {name}" in progs


@pytest.mark.parametrize("prog, parser", EVERY, ids=[prog for prog, _ in EVERY])
def test_every_option_has_help_and_shows_its_default(prog, parser):
    formatter = parser._get_formatter()
    for action in _options(parser):
        name = "/".join(action.option_strings) or action.dest
        assert action.help and action.help is not argparse.SUPPRESS, f"{prog} {name}: no help"
        shown = formatter._expand_help(action)
        d = action.default
        if d is None or d is argparse.SUPPRESS or isinstance(d, bool) or d == []:
            continue
        text = " ".join(map(str, d)) if isinstance(d, list | tuple) else str(d)
        assert text in shown, f"{prog} {name}: help {shown!r} does not show its default {d!r}"


@pytest.mark.parametrize("prog, parser", EVERY, ids=[prog for prog, _ in EVERY])
def test_help_renders(prog, parser):
    assert "-v, --verbose" in parser.format_help()


@pytest.mark.parametrize(
    "argv",
    [
        ["-v", "run", "F", "--out", "R"],
        ["run", "F", "--out", "R", "-v"],
        ["run", "-v", "F", "--out", "R"],
        ["bench", "localization", "--verbose"],
        ["bench", "-v", "localization"],
    ],
)
def test_verbose_before_or_after_the_subcommand(argv):
    args = build_parser().parse_args(argv)
    assert args.verbose is True and args.quiet is False


def test_quiet_after_the_subcommand_and_defaults_without_either():
    args = build_parser().parse_args(["track", "d.txt", "--out", "t.txt", "-q"])
    assert args.quiet is True and args.verbose is False
    args = build_parser().parse_args(["track", "d.txt", "--out", "t.txt"])
    assert args.quiet is False and args.verbose is False


def test_deprecated_spellings_still_work_and_say_so(capsys):
    p = build_parser()
    args = p.parse_args(["track", "d.txt", "--out", "t.txt", "--frames", "video.mp4"])
    assert args.video == "video.mp4"
    assert "--frames is deprecated; use --video" in capsys.readouterr().err
    args = p.parse_args(["track", "d.txt", "--out", "t.txt", "--video", "v.mp4"])
    assert args.video == "v.mp4" and capsys.readouterr().err == ""
    args = p.parse_args(["track", "d.txt", "--out", "t.txt"])
    assert args.video is None  # the alias leaves the new option's default alone
    args = p.parse_args(["overlay", "RUN", "--video", "o.mp4"])
    assert args.out == "o.mp4" and "use --out" in capsys.readouterr().err
    kinds = [a for _, q in EVERY for a in q._actions if isinstance(a, Deprecated)]
    assert len(kinds) == 2


def test_one_name_per_thing():
    """A run folder is RUN, a flight folder FLIGHT, and --frames is always a count."""
    for prog, parser in EVERY:
        for a in _options(parser):
            if "--frames" in a.option_strings and not isinstance(a, Deprecated):
                assert a.type is int, f"{prog} --frames is not a frame count"
            if a.dest in ("run", "flight") and not a.option_strings:
                assert a.metavar == a.dest.upper(), f"{prog} {a.dest}: metavar {a.metavar}"


def test_verbose_after_the_subcommand_shows_the_traceback(tmp_path, capsys, monkeypatch):
    import eyesky.pipeline

    def boom(*a, **k):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(eyesky.pipeline, "run_flight", boom)
    code = main(["run", str(tmp_path), "--out", str(tmp_path / "r"), "-v"])
    err = capsys.readouterr().err
    assert code == 1 and "unexpected ZeroDivisionError" in err and "Traceback" in err


def test_track_width_height_check_the_boxes(tmp_path, capsys, caplog):
    """FORMATS.md's ``eyesky track ... --width W --height H``: the image size the boxes were
    made on; a box centred off it is warned about."""
    dets = tmp_path / "d.txt"
    dets.write_text(
        "1,-1,10,10,20,20,0.9,-1,-1,-1\n2,-1,11,10,20,20,0.9,-1,-1,-1\n"
        "3,-1,700,10,20,20,0.9,-1,-1,-1\n"
    )
    out = tmp_path / "t.txt"
    with caplog.at_level("WARNING", logger="eyesky"):
        code = main(["track", str(dets), "--out", str(out), "--width", "640", "--height", "480"])
    assert code == 0 and out.is_file()
    assert "1 of 3 boxes lie off the 640x480 image" in caplog.text and "frames 3" in caplog.text
    caplog.clear()
    argv = ["track", str(dets), "--out", str(out), "--force"]
    with caplog.at_level("WARNING", logger="eyesky"):
        assert main([*argv, "--width", "800", "--height", "480"]) == 0
    assert "off the" not in caplog.text
    capsys.readouterr()
    assert main([*argv, "--width", "640"]) == 1
    assert "--width/--height: give both" in capsys.readouterr().err


def test_track_size_must_match_the_video(tmp_path, capsys):
    import cv2

    frames = tmp_path / "frames"
    frames.mkdir()
    for k in (1, 2):
        cv2.imwrite(str(frames / f"{k:06d}.png"), np.zeros((48, 64, 3), np.uint8))
    dets = tmp_path / "d.txt"
    dets.write_text("1,-1,10,10,20,20,0.9,-1,-1,-1\n2,-1,11,10,20,20,0.9,-1,-1,-1\n")
    argv = ["track", str(dets), "--out", str(tmp_path / "t.txt"), "--video", str(frames), "--force"]
    assert main([*argv, "--fps", "10"]) == 0
    assert main([*argv, "--fps", "10", "--width", "64", "--height", "48"]) == 0
    capsys.readouterr()
    assert main([*argv, "--fps", "10", "--width", "640", "--height", "480"]) == 1
    assert "the video is 64x48 but --width/--height say 640x480" in capsys.readouterr().err
