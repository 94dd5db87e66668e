"""Detections from other tools (YOLO txt, COCO json, supervision's sinks): the same boxes read
through each give the same detections as through a MOT / VisDrone-MOT file, classes map to
eyesky's categories, and a bad file is one line naming it and the problem."""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from eyesky.errors import DetectionsError
from eyesky.io.classes import COCO80_NAMES, COCO_CATEGORY_IDS, category_of_name, class_table
from eyesky.io.detections import read_detection_file, read_detections
from eyesky.records import Category

W, H = 640, 360
#: VisDrone categories of the test boxes and their ids in the other tools' numbering.
CATS = np.array([1, 4, 6, 9, 10])
COCO80 = {1: 0, 4: 2, 6: 7, 9: 5, 10: 3}  # person, car, truck, bus, motorcycle
COCO91 = {1: 1, 4: 3, 6: 8, 9: 6, 10: 4}


@pytest.fixture
def boxes(rng):
    """40 boxes over frames 1..12, in pixels on a 0.25 px grid (exact in every format)."""
    n = 40
    frame = np.sort(rng.integers(1, 13, n))
    wh = np.round(rng.uniform(4, 90, (n, 2)) * 4) / 4
    lt = np.round(rng.uniform(0, 1, (n, 2)) * ([W, H] - wh) * 4) / 4
    score = np.round(rng.uniform(0.05, 1, n), 4)
    cat = rng.choice(CATS, n)
    return frame, np.c_[lt, wh], score, cat


def _mot(path: Path, boxes, visdrone: bool) -> Path:
    frame, ltwh, score, cat = boxes
    with open(path, "w") as f:
        for k, (l, t, w, h), s, c in zip(frame, ltwh, score, cat, strict=True):
            tail = f"{c},0,0" if visdrone else "-1,-1,-1"
            f.write(f"{k},-1,{l},{t},{w},{h},{s},{tail}\n")
    return path


def _yolo(folder: Path, boxes, ids: dict[int, int], name=lambda k: f"video_{k}") -> Path:
    frame, ltwh, score, cat = boxes
    folder.mkdir()
    for k in np.unique(frame):
        sel = frame == k
        lines = []
        for (l, t, w, h), s, c in zip(ltwh[sel], score[sel], cat[sel], strict=True):
            v = (float(l + w / 2) / W, float(t + h / 2) / H, float(w) / W, float(h) / H)
            lines.append(f"{ids[int(c)]} " + " ".join(repr(x) for x in v) + f" {s}")
        (folder / f"{name(int(k))}.txt").write_text("\n".join(lines) + "\n")
    return folder


def _same(a, b, atol=0.0):
    np.testing.assert_array_equal(a.frame, b.frame)
    np.testing.assert_allclose(a.ltwh, b.ltwh, atol=atol, rtol=0)
    np.testing.assert_array_equal(a.score, b.score)
    np.testing.assert_array_equal(a.category, b.category)
    assert np.all(a.id == -1) and np.all(b.id == -1)


def test_yolo_gives_the_mot_and_visdrone_detections(tmp_path, boxes):
    mot = read_detections(_mot(tmp_path / "d.txt", boxes, False), "mot")
    vis = read_detections(_mot(tmp_path / "v.txt", boxes, True), "visdrone")
    coco_ids = _yolo(tmp_path / "coco", boxes, COCO80)
    got = read_detections(coco_ids, "yolo", image_size=(W, H))  # default classes: coco
    _same(got, vis, atol=1e-9)
    none = read_detections(coco_ids, "yolo", image_size=(W, H), classes="none")
    _same(none, mot, atol=1e-9)
    vd = _yolo(tmp_path / "vd", boxes, {c: c - 1 for c in CATS})
    _same(read_detections(vd, "yolo", image_size=(W, H), classes="visdrone"), vis, atol=1e-9)


def test_yolo_of_an_image_folder_maps_by_image_name(tmp_path, boxes):
    """Labels named after 0-based images (000000.txt) are frame 1, as the images are."""
    vis = read_detections(_mot(tmp_path / "v.txt", boxes, True), "visdrone")
    labels = _yolo(tmp_path / "labels", boxes, COCO80, name=lambda k: f"{k - 1:06d}")
    names = {f"{k:06d}": k + 1 for k in range(20)}
    _same(read_detections(labels, "yolo", image_size=(W, H), frame_names=names), vis, atol=1e-9)
    with pytest.raises(DetectionsError, match="frames count from 1"):
        read_detections(labels, "yolo", image_size=(W, H))  # by number: 000000 is frame 0
    (labels / "frame_x.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    with pytest.raises(DetectionsError, match="no image named 'frame_x'") as e:
        read_detections(labels, "yolo", image_size=(W, H), frame_names=names)
    assert "frame_x.txt" in str(e.value)


def test_yolo_class_names_files(tmp_path, caplog):
    """classes.txt beside the labels, an ultralytics data.yaml (list or map), unknown names
    dropped with a warning, no confidence column: score 1; a run folder's labels/ found."""
    run = tmp_path / "predict"
    labels = run / "labels"
    labels.mkdir(parents=True)
    (labels / "clip_3.txt").write_text("0 0.5 0.5 0.1 0.2\n1 0.25 0.25 0.05 0.05\n2 .1 .1 .1 .1\n")
    (labels / "classes.txt").write_text("Car\nPerson\nboat\n")
    with caplog.at_level(logging.WARNING):
        b = read_detections(run, "yolo", image_size=(200, 100))
    assert list(b.category) == [Category.CAR, Category.PEDESTRIAN]
    assert list(b.frame) == [3, 3] and list(b.score) == [1.0, 1.0]
    np.testing.assert_allclose(b.ltwh[0], [90, 40, 20, 20])
    assert "boat: 1" in caplog.text
    for text in ("names: [van, bus, motorbike]\n", "names: {0: van, 1: bus, 2: motorbike}\n"):
        (tmp_path / "data.yaml").write_text(text)
        b = read_detections(labels, "yolo", image_size=(200, 100), classes=tmp_path / "data.yaml")
        assert list(b.category) == [Category.VAN, Category.BUS, Category.MOTOR]


def test_coco_dataset_and_results_give_the_visdrone_detections(tmp_path, boxes):
    vis = read_detections(_mot(tmp_path / "v.txt", boxes, True), "visdrone")
    frame, ltwh, score, cat = boxes
    images = [{"id": 100 + k, "file_name": f"frames/{k:06d}.jpg"} for k in range(1, 13)]
    anns = [
        {"id": i, "image_id": 100 + int(k), "bbox": list(b), "category_id": 7 + int(c),
         "score": float(s)}
        for i, (k, b, s, c) in enumerate(zip(frame, ltwh, score, cat, strict=True))
    ]  # fmt: skip
    cats = [{"id": 7 + int(c), "name": Category(int(c)).label} for c in CATS]
    crowd = {"id": 999, "image_id": 101, "bbox": [0, 0, 300, 300], "category_id": 11,
             "iscrowd": 1}  # fmt: skip
    ds = tmp_path / "instances.json"
    ds.write_text(json.dumps({"images": images, "annotations": anns + [crowd], "categories": cats}))
    _same(read_detections(ds, "coco"), vis)
    results = [
        {"image_id": int(k), "category_id": COCO91[int(c)], "bbox": list(b), "score": float(s)}
        for k, b, s, c in zip(frame, ltwh, score, cat, strict=True)
    ]
    rs = tmp_path / "results.json"
    rs.write_text(json.dumps(results))
    _same(read_detections(rs, "coco"), vis)


def test_supervision_sinks_give_the_visdrone_detections(tmp_path, boxes):
    """Files written by supervision's own CSVSink / JSONSink, as a user's script would."""
    sv = pytest.importorskip("supervision", reason="supervision is installed by make env")
    vis = read_detections(_mot(tmp_path / "v.txt", boxes, True), "visdrone")
    frame, ltwh, score, cat = boxes
    for sink_cls, name in ((sv.CSVSink, "d.csv"), (sv.JSONSink, "d.json")):
        with sink_cls(str(tmp_path / name)) as sink:
            for i in range(1, 13):  # the video's frames, 0-based as enumerate counts them
                sel = frame == i
                det = sv.Detections(
                    xyxy=np.c_[ltwh[sel, :2], ltwh[sel, :2] + ltwh[sel, 2:]],
                    confidence=score[sel],
                    class_id=np.array([COCO80[int(c)] for c in cat[sel]], dtype=int),
                )
                sink.append(det, custom_data={"frame_index": i - 1})
        _same(read_detections(tmp_path / name, "supervision"), vis, atol=1e-9)


def test_supervision_class_name_and_frame_column(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text(
        "x_min,y_min,x_max,y_max,class_id,confidence,tracker_id,class_name,frame\n"
        "10,20,30,60,99,0.5,,truck,4\n1,1,5,5,,,,,2\n"
    )
    b = read_detections(p, "supervision")
    assert list(b.frame) == [2, 4] and list(b.category) == [-1, Category.TRUCK]
    np.testing.assert_array_equal(b.ltwh[1], [10, 20, 20, 40])
    assert list(b.score) == [1.0, 0.5]
    with open(p, "a") as f:
        f.write("10,20,30,60,99,0.5,,truck,4\n")  # the detector's row written twice
    r = read_detection_file(p, "supervision")
    assert r.duplicates == 1 and len(r.boxes) == 2


def test_class_tables():
    assert category_of_name("Awning_Tricycle") is Category.AWNING_TRICYCLE
    assert category_of_name("ignored regions") is None and category_of_name("others") is None
    t = class_table("coco").categories
    assert t[0] is Category.PEDESTRIAN and t[2] is Category.CAR and t[41] is None  # cup
    t91 = class_table("coco", coco_ids=True).categories
    assert t91[3] is Category.CAR and t91[90] is None and 12 not in t91
    assert len(COCO80_NAMES) == len(COCO_CATEGORY_IDS) == 80


def _files(tmp_path: Path, kind: str, content: str) -> Path:
    if kind == "yolo":
        d = tmp_path / "labels"
        d.mkdir()
        (d / "video_1.txt").write_text(content)
        return d
    p = tmp_path / ("d.csv" if kind == "supervision" else "d.json")
    p.write_text(content)
    return p


@pytest.mark.parametrize(
    "kind, content, problem",
    [
        ("yolo", "0 0.5 0.5 0.1\n", "line 1: expected 'class cx cy w h"),
        ("yolo", "0 0.5 0.5 0.1 0.1 0.9 0.2 0.3\n", "segmentation polygon"),
        ("yolo", "0 320 180 64 36 0.9\n", "not normalised"),
        ("yolo", "car 0.5 0.5 0.1 0.1\n", "the class is not a number"),
        ("yolo", "1.5 0.5 0.5 0.1 0.1\n", "not an id"),
        ("yolo", "0 0.5 0.5 0 0.1\n", "width and height must be positive"),
        ("yolo", "0 0.5 nan 0.1 0.1\n", "is nan"),
        ("yolo", "80 0.5 0.5 0.1 0.1\n", "class 80 is not one of the 80 COCO classes"),
        ("coco", '{"images": []', "not valid JSON"),
        ("coco", '{"images": []}', "no 'annotations' list"),
        ("coco", '[{"image_id": 1}]', "annotation 1: no 'bbox'"),
        ("coco", '[{"image_id": 1, "bbox": [1, 2, 3]}]', r"\[x, y, width, height\]"),
        ("coco", '[{"image_id": 0, "bbox": [1, 2, 3, 4]}]', "frame 0 is not an integer"),
        (
            "coco",
            '{"images": [], "annotations": [{"image_id": 5, "bbox": [1,2,3,4]}]}',
            "image_id 5 is not in 'images'",
        ),  # fmt: skip
        ("coco", '[{"x_min": 1, "y_min": 1, "x_max": 2, "y_max": 2}]', "supervision"),
        ("supervision", "x,y\n1,2\n", "no x_min, y_min, x_max, y_max column"),
        ("supervision", "x_min,y_min,x_max,y_max\n1,1,5,5\n", "line 2: no frame_index"),
        ("supervision", "x_min,y_min,x_max,y_max,frame\n1,1,5,5,0\n", "frame 0"),
        ("supervision", "x_min,y_min,x_max,y_max,frame\n5,1,1,5,1\n", "must be positive"),
        ("supervision", "x_min,y_min,x_max,y_max,frame_index\n1,a,5,5,0\n", "y_min is not"),
    ],
)
def test_bad_files_are_one_line_naming_the_file(tmp_path, kind, content, problem):
    path = _files(tmp_path, kind, content)
    with pytest.raises(DetectionsError, match=problem) as e:
        read_detection_file(path, kind, image_size=(W, H))
    msg = str(e.value)
    assert "\n" not in msg and (str(path) in msg or msg.startswith(str(path)))


def test_wrong_shape_of_input(tmp_path):
    (tmp_path / "labels").mkdir()
    (tmp_path / "labels" / "video_1.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    with pytest.raises(DetectionsError, match="image size is needed"):
        read_detections(tmp_path / "labels", "yolo")
    with pytest.raises(DetectionsError, match="format yolo"):
        read_detections(tmp_path / "labels", "mot")
    (tmp_path / "one.txt").write_text("0 0.5 0.5 0.1 0.1\n")
    with pytest.raises(DetectionsError, match="folder of per-frame"):
        read_detections(tmp_path / "one.txt", "yolo", image_size=(W, H))
    with pytest.raises(DetectionsError, match=r"\.csv or \.json"):
        read_detections(tmp_path / "one.txt", "supervision")
    with pytest.raises(DetectionsError, match="names file not found"):
        read_detections(tmp_path / "labels", "yolo", image_size=(W, H), classes="cocco")
    with pytest.raises(ValueError, match="classes is for yolo"):
        read_detections(tmp_path / "one.txt", "mot", classes="coco")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DetectionsError, match="hold no boxes"):
        read_detections(tmp_path / "empty", "yolo", image_size=(W, H))
    assert len(read_detections(tmp_path / "empty", "yolo", True, image_size=(W, H))) == 0
