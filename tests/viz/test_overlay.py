"""The overlay video (paper Fig. 7) on a tiny synthetic flight + run folder."""

from __future__ import annotations

import argparse
import logging
import shutil
import struct
import sys

import cv2
import numpy as np
import pytest

from eyesky.errors import EyeskyError
from eyesky.records import Boxes
from eyesky.viz.colours import track_colour, track_colour_bgr
from eyesky.viz.overlay import draw_frame, render_overlay


def _decode(path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    assert cap.isOpened(), f"{path} does not open"
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def _cli(argv: list[str]) -> int:
    from eyesky.cli import overlay_cmd

    parser = argparse.ArgumentParser()
    parser.add_argument("-q", "--quiet", action="store_true")
    overlay_cmd.add_parser(parser.add_subparsers())
    args = parser.parse_args(argv)
    return args.func(args)


def test_video_has_every_frame_at_the_flight_size_and_rate(synth):
    calls = []
    out = render_overlay(synth.run, progress=lambda d, t, info: calls.append((d, t, info)))
    assert out == synth.run / "overlay.mp4" and out.is_file()
    cap = cv2.VideoCapture(str(out))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(synth.fps)
    cap.release()
    frames = _decode(out)
    assert len(frames) == synth.n_frames
    assert all(f.shape == (synth.height, synth.width, 3) for f in frames)
    assert [c[0] for c in calls] == list(range(1, synth.n_frames + 1))
    assert calls[-1][1] == synth.n_frames and calls[-1][2] == {"objects": 2}
    assert not list(synth.run.glob("*.partial*"))


def test_box_colour_at_its_edge_and_range_beneath(synth):
    out = render_overlay(synth.run, out_path=synth.run / "sub" / "o.mp4")
    decoded = _decode(out)[0].astype(int)
    raw = synth.frame_image(1).astype(int)
    l, t, w, h = (round(v) for v in synth.box3)
    # mp4 is lossy (and 4:2:0): compare the median of the box's left edge, not a pixel.
    edge = np.median(decoded[t + 5 : t + h - 5, l], axis=0)
    assert np.abs(edge - np.array(track_colour_bgr(3))).max() < 45, edge
    inside = np.median(decoded[t + 10 : t + h - 10, l + 10 : l + w - 10].reshape(-1, 3), axis=0)
    assert np.abs(inside - np.median(raw[t + 10 : t + h - 10, l + 10], axis=0)).max() < 15
    # The range tag beneath the box: dark with white text, far from the raw frame there.
    below = (slice(t + h + 2, t + h + 12), slice(l, l + 30))
    assert np.abs(decoded[below] - raw[below]).mean() > 25
    assert decoded[below].max() > 180  # the text
    # Far from every box and the header, the frame is untouched (up to compression).
    assert np.abs(decoded[100:, 100:] - raw[100:, 100:]).mean() < 6


def test_range_text_and_dash_drawn_losslessly(synth):
    boxes = Boxes.from_arrays(frame=[1, 1], id=[3, 8], ltwh=[synth.box3, synth.box8])
    with_range = draw_frame(synth.frame_image(1), 1, 0.0, boxes, {(1, 3): 31.4, (1, 8): 12.0})
    no_range = draw_frame(synth.frame_image(1), 1, 0.0, boxes, {(1, 3): 31.4})
    l, t, w, h = (round(v) for v in synth.box8)
    beneath8 = (slice(t + h + 1, t + h + 14), slice(l, l + 40))
    assert not np.array_equal(with_range[beneath8], no_range[beneath8])  # "12.0 m" vs "-"
    l, t, w, h = (round(v) for v in synth.box3)
    assert np.array_equal(with_range[t + h + 1 :, l : l + 20], no_range[t + h + 1 :, l : l + 20])
    colour = np.array(track_colour_bgr(3))
    assert (with_range[t + 10, l] == colour).all() and (with_range[t + 10, l + w] == colour).all()
    assert track_colour(3) != track_colour(8)


def test_explicit_flight_and_missing_summary(synth):
    (synth.run / "summary.json").unlink()
    with pytest.raises(EyeskyError, match=r"summary.json not found; give the flight"):
        render_overlay(synth.run)
    out = render_overlay(synth.run, flight_dir=synth.flight)
    assert len(_decode(out)) == synth.n_frames


def test_missing_tracks_is_a_clear_error(synth):
    (synth.run / "tracks.txt").unlink()
    with pytest.raises(EyeskyError, match=r"tracks.txt: tracks.txt not found"):
        render_overlay(synth.run)
    with pytest.raises(EyeskyError, match="run folder not found"):
        render_overlay(synth.run / "nowhere")


def test_missing_frames_are_a_clear_error(synth):
    for p in sorted((synth.flight / "frames").iterdir())[3:]:
        p.unlink()
    with pytest.raises(EyeskyError, match=r"frames: 3 frames, but .*tracks.txt has boxes up to "):
        render_overlay(synth.run)
    assert not (synth.run / "overlay.mp4").exists()
    shutil.rmtree(synth.flight / "frames")
    with pytest.raises(EyeskyError, match="frames: video or frames folder not found"):
        render_overlay(synth.run)


def test_without_objects_every_range_is_a_dash(synth, caplog):
    (synth.run / "objects.csv").unlink()
    with caplog.at_level(logging.WARNING):
        out = render_overlay(synth.run)
    assert "objects.csv not found" in caplog.text
    assert len(_decode(out)) == synth.n_frames


def test_falls_back_to_mjpg_avi_when_mp4_cannot_open(synth, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "av", None)  # no PyAV: OpenCV's writers
    real = cv2.VideoWriter
    mp4v = cv2.VideoWriter_fourcc(*"mp4v")

    def writer(path, fourcc, fps, size):
        return real() if fourcc == mp4v else real(path, fourcc, fps, size)  # unopened for mp4

    monkeypatch.setattr(cv2, "VideoWriter", writer)
    with caplog.at_level(logging.WARNING):
        out = render_overlay(synth.run)
    assert out == synth.run / "overlay.avi" and not (synth.run / "overlay.mp4").exists()
    assert "cannot write mp4" in caplog.text
    assert len(_decode(out)) == synth.n_frames


def test_cli_writes_the_video(synth, tmp_path, capsys):
    video = tmp_path / "v" / "fig7.mp4"
    assert _cli(["-q", "overlay", str(synth.run), "--video", str(video)]) == 0
    assert f"wrote {video}" in capsys.readouterr().out
    assert len(_decode(video)) == synth.n_frames
    assert _cli(["-q", "overlay", str(synth.run), "--flight", str(synth.flight)]) == 0
    assert (synth.run / "overlay.mp4").is_file()


def _top_level_boxes(path) -> list[bytes]:
    """The ISO-BMFF (mp4) top-level box types in file order."""
    data = path.read_bytes()
    types, i = [], 0
    while i + 8 <= len(data):
        size, kind = struct.unpack(">I4s", data[i : i + 8])
        if size == 1:  # a 64-bit size follows
            size = struct.unpack(">Q", data[i + 8 : i + 16])[0]
        types.append(kind)
        if size < 8:
            break
        i += size
    return types


def test_video_is_h264_that_browsers_play(synth):
    """H.264 in mp4, yuv420p, the moov index before the media data (+faststart: a browser
    starts playing before the whole file is there), every frame decoding back."""
    av = pytest.importorskip("av", reason="PyAV is a core dependency (make env installs it)")
    out = render_overlay(synth.run)
    assert out.suffix == ".mp4"
    boxes = _top_level_boxes(out)
    assert boxes[0] == b"ftyp" and boxes.index(b"moov") < boxes.index(b"mdat"), boxes
    with av.open(str(out)) as c:
        v = c.streams.video[0]
        assert v.codec_context.name == "h264"
        assert v.codec_context.pix_fmt == "yuv420p"
        assert (v.width, v.height) == (synth.width, synth.height)
        assert float(v.average_rate) == pytest.approx(synth.fps)
        frames = [f.to_ndarray(format="bgr24") for f in c.decode(video=0)]
    assert len(frames) == synth.n_frames
    raw = synth.frame_image(4).astype(int)
    assert np.abs(frames[3][100:, 100:].astype(int) - raw[100:, 100:]).mean() < 4
    assert b"avc1" in out.read_bytes()  # the sample entry of the H.264 track
    assert len(_decode(out)) == synth.n_frames  # OpenCV reads it back too


def test_odd_image_size_is_padded_to_even(synth):
    av = pytest.importorskip("av", reason="PyAV is a core dependency (make env installs it)")
    for p in sorted((synth.flight / "frames").iterdir()):
        cv2.imwrite(str(p), cv2.imread(str(p))[:119, :159])
    out = render_overlay(synth.run)
    with av.open(str(out)) as c:
        v = c.streams.video[0]
        assert (v.width, v.height) == (160, 120) and v.codec_context.name == "h264"
        last = [f.to_ndarray(format="bgr24") for f in c.decode(video=0)][-1].astype(int)
    # the padding repeats the last column and row
    assert np.abs(last[:119, 159] - last[:119, 158]).mean() < 6


def test_without_pyav_writes_mp4v_with_a_warning(synth, monkeypatch, caplog):
    monkeypatch.setitem(sys.modules, "av", None)
    with caplog.at_level(logging.WARNING):
        out = render_overlay(synth.run)
    assert out == synth.run / "overlay.mp4"
    assert "cannot write H.264 (PyAV (the av package) is not installed)" in caplog.text
    assert "browsers do not play" in caplog.text
    assert b"mp4v" in out.read_bytes() and b"avc1" not in out.read_bytes()
    assert len(_decode(out)) == synth.n_frames
    caplog.clear()
    monkeypatch.undo()
    with caplog.at_level(logging.WARNING):
        out = render_overlay(synth.run, codec="mp4v")  # asked for: no warning
    assert b"mp4v" in out.read_bytes() and "H.264" not in caplog.text
    with pytest.raises(ValueError, match="codec must be one of"):
        render_overlay(synth.run, codec="vp9")
